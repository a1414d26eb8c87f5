"""Ready robots: the iCub upper body in its scenes."""

from __future__ import annotations

import models
from models.icub import constants as icub_constants
from ngik_jax.errors import unknown_name
from ngik_jax.robot import Robot, load_robot

__all__ = ["icub", "ICUB_SCENES"]

ICUB_SCENES = tuple(icub_constants.SCENES)


def icub(scene: str = "table", *, contacts: str = "auto") -> Robot:
    """The 41-DOF iCub upper body with its motor coupling, limits and home posture.

    Args:
      scene: one of :data:`ICUB_SCENES` (``"empty"``, ``"table"``, ``"box"``,
        ``"loop"``, ``"obstacle"``).
      contacts: ``"auto"``, ``"primitive"`` or ``"mjx"`` (see :func:`load_robot`).

    Returns:
      The :class:`~ngik_jax.Robot`; its world objects are mocap bodies that can
      be moved with :func:`ngik_jax.move` without recompiling.
    """
    if scene not in icub_constants.SCENES:
        raise unknown_name("iCub scene", scene, icub_constants.SCENES)
    A, b = icub_constants.coupling()
    return load_robot(
        models.path(icub_constants.SCENES[scene]),
        coupling=(icub_constants.MOTOR_NAMES, A, b),
        lower=icub_constants.MOTOR_LOWER,
        upper=icub_constants.MOTOR_UPPER,
        home=icub_constants.HOME,
        home_weights=icub_constants.HOME_WEIGHTS,
        velocity_limits=icub_constants.VELOCITY_LIMITS,
        name=f"{icub_constants.MODEL_NAME}/{scene}",
        contacts=contacts,
    )
