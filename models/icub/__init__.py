"""The 41-DOF iCub upper body: MJCF model, scenes and constants.

>>> from models.icub import MOTOR_NAMES, JOINT_NAMES, coupling
>>> len(MOTOR_NAMES), len(JOINT_NAMES), coupling()[0].shape
(41, 61, (61, 41))
"""

from .constants import (
    HAND_MOTORS,
    HOME,
    HOME_WEIGHTS,
    JOINT_NAMES,
    MOCAP_BODIES,
    MODEL_NAME,
    MODEL_XML,
    MOTOR_LOWER,
    MOTOR_NAMES,
    MOTOR_UPPER,
    SCENES,
    SITES,
    VELOCITY_LIMITS,
    coupling,
    joint_limits,
)

__all__ = [
    "HAND_MOTORS",
    "HOME",
    "HOME_WEIGHTS",
    "JOINT_NAMES",
    "MOCAP_BODIES",
    "MODEL_NAME",
    "MODEL_XML",
    "MOTOR_LOWER",
    "MOTOR_NAMES",
    "MOTOR_UPPER",
    "SCENES",
    "SITES",
    "VELOCITY_LIMITS",
    "coupling",
    "joint_limits",
]
