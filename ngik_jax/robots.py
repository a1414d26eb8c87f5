"""Ready robots: the iCub upper body in its scenes, and a two-link example arm."""

from __future__ import annotations

import importlib

from ngik_jax import checks
from ngik_jax.costs import Term, joint_inequalities
from ngik_jax.errors import unknown_name
from ngik_jax.loading import load_robot
from ngik_jax.robot import Robot

__all__ = ["ICUB_SCENES", "TWO_LINK_ARM", "icub", "icub_shoulder_cables", "two_link_arm"]

try:  # installed: the repository's models/ folder ships as the package ngik_jax.models
    import ngik_jax.models as models  # noqa: PLR0402 - names the missing module in the error
except ModuleNotFoundError as exc:  # a source checkout: models/ beside ngik_jax/
    if exc.name != "ngik_jax.models":
        raise
    import models
icub_constants = importlib.import_module(f"{models.__name__}.icub.constants")

ICUB_SCENES = tuple(icub_constants.SCENES)

TWO_LINK_ARM = "toy/two_link_arm.xml"
"""The two-link arm's MJCF file, relative to the models folder (``robots.models.path`` gives its path)."""


def icub(scene: str = "table", *, contacts: str = "auto", broad_phase: bool | str = True) -> Robot:
    """The 41-DOF iCub upper body with its motor coupling, limits and home posture.

    Args:
      scene: one of :data:`ICUB_SCENES` (``"empty"``, ``"table"``, ``"box"``,
        ``"loop"``, ``"obstacle"``).
      contacts: ``"auto"``, ``"primitive"`` or ``"mjx"`` (see :func:`load_robot`).
      broad_phase: see :func:`load_robot`.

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
        broad_phase=broad_phase,
    )


def icub_shoulder_cables(robot: Robot, *, weight: float = 100.0) -> Term:
    """The iCub shoulders' cable-length constraints: a hard cost term.

    The shoulder's three motors are coupled by its tendons: besides the box
    limits, ``1.71 (pitch - roll) >= -347 deg``, ``-366.57 deg <= 1.71 (pitch -
    roll - yaw) <= 112.42 deg`` and ``-66.6 deg <= roll + yaw <= 213.3 deg`` on
    each arm (iKin's ``iCubShoulderConstr``). The rows cut corners of the box
    (e.g. roll 160 deg with yaw 80 deg), never the home posture. Add the term
    to a cost for postures the real robot can take::

        cost = nj.compose(reach=..., cables=nj.robots.icub_shoulder_cables(robot))

    Args:
      robot: an iCub from :func:`icub`.
      weight: the term's weight (the value is the summed violation in rad).

    Returns:
      A hard :class:`~ngik_jax.Term` (see :func:`ngik_jax.costs.joint_inequalities`).
    """
    checks.check_robot(robot)
    motors, A, lower, upper = icub_constants.shoulder_cables()
    return joint_inequalities(robot, motors, A, lower, upper, weight=weight, hard=True)


def two_link_arm(*, contacts: str = "auto") -> Robot:
    """A planar two-link arm and a movable ball: the model of the docstring examples.

    Two 0.3 m capsule links (bodies and geoms ``"upper"`` and ``"fore"``) turn
    about +z at the joints ``"shoulder"`` (range [-2, 2] rad) and ``"elbow"``
    (unlimited, so [-pi, pi]); at ``q = 0`` both lie along +x and the site
    ``"tip"`` is at (0.6, 0, 0). The ball (a mocap body, radius 0.05 m) starts
    at (0.5, 0.3, 0), clear of the arm at ``q = 0``, and is paired with both
    links. It compiles in seconds, so it suits examples and quick experiments;
    the MJCF is the shipped file :data:`TWO_LINK_ARM`.

    Args:
      contacts: ``"auto"``, ``"primitive"`` or ``"mjx"`` (see :func:`load_robot`).

    Returns:
      The :class:`~ngik_jax.Robot` (named ``"two_link_arm"``).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> arm.name, arm.motor_names, arm.mocap_names, arm.pairs.names
      ('two_link_arm', ('shoulder', 'elbow'), ('ball',), ('ball|upper', 'ball|fore'))
      >>> q = np.array([0.0, np.pi / 2])                    # elbow bent: the tip at (0.3, 0.3, 0)
      >>> np.asarray(nj.forward(arm, q, contacts=False).frame_pos[arm.frame("tip")], float).round(3).tolist()
      [0.3, 0.3, 0.0]
    """
    return load_robot(models.path(TWO_LINK_ARM), contacts=contacts)
