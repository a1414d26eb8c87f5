"""The paper's task maps (figure 6 of Stollenga et al., IROS 2013) on the iCub.

Each function returns a :class:`~roadmap.spec.MapSpec`: the scene, the cost
``h`` every node minimises, the task function ``g`` whose values the map
covers, the task-space box, the node spacing ``d`` and the smoothness ``c``.
:data:`MAPS` maps the short names to the functions::

    >>> from roadmap import grower, maps, settings            # doctest: +SKIP
    >>> rm, stats = grower.grow(maps.MAPS["reach"](), settings.GrowSettings(max_nodes=40))  # doctest: +SKIP

World frame: x forward, y to the robot's left, z up; the table top is at z = 0
with its front edge at x = 0.16 m; at home the palms are at (0.29, +-0.15,
0.07) facing each other. Palm sites: z is the palm normal, x points to the
fingers; for the left palm +y is the thumb side, for the right palm -y (so
"upright", thumb up, is left +y up and right -y up).

The held-box maps (d, e, f) use the box scene: the box (centre (0.26, 0,
0.23), 24 cm wide) sits between the palms and is left out of the collision
checks, since the hands hold it; the edge checker then relies on the cost's
collision term alone (``check_pairs=False``).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np

from ngik_jax import costs, tasks
from ngik_jax.costs import Term, compose
from ngik_jax.errors import InvalidParameterError, unknown_name
from ngik_jax.robots import icub, icub_constants

from .spec import MapSpec

__all__ = [
    "MapSpec",
    "MAPS",
    "map_spec",
    "clearance",
    "reach",
    "hand_rotation",
    "bimanual",
    "box_vertical",
    "box_head",
    "box_horizontal",
    "push_forward",
    "push_sideways",
    "reach_obstacle",
    "unscrew",
]

BOX_CENTRE = np.array([0.26, 0.0, 0.23])
"""Centre of the box scene's box (m)."""
BOX_HALF_WIDTH = 0.12
"""Half its width along y (m): the palms hold it there."""


@functools.lru_cache(maxsize=None)
def _robot(scene: str):
    """The iCub in a scene, loaded once per process."""
    return icub(scene)


# --------------------------------------------------------------- helper terms
def _pair_point(robot, a: str, b: str, fn: Callable, target, weight: float, kind: str) -> Term:
    """A term ``fn(p_a, p_b, target) -> ()`` of two frames' positions."""
    fa, fb = robot.frame(a), robot.frame(b)
    tgt = jnp.asarray(np.asarray(target, np.float32))

    def term_fn(poses, q, world, p):
        return fn(poses.frame_pos[fa], poses.frame_pos[fb], p)

    return costs.term(
        term_fn,
        tgt,
        weight=weight,
        spec={"kind": kind, "a": a, "b": b, "target": np.asarray(target, float).tolist()},
        differentiable=True,
    )


def midpoint_position(robot, a: str, b: str, target, *, weight: float = 1e4) -> Term:
    """The midpoint of frames ``a`` and ``b`` at a point: ``|(p_a + p_b)/2 - target|^2`` (m^2)."""
    return _pair_point(
        robot, a, b, lambda pa, pb, t: jnp.sum(((pa + pb) / 2 - t) ** 2), target, weight, "midpoint_position"
    )


def offset(robot, a: str, b: str, target, *, weight: float = 1e4) -> Term:
    """Frame ``a`` at a fixed world offset from frame ``b``: ``|p_a - p_b - target|^2`` (m^2)."""
    return _pair_point(robot, a, b, lambda pa, pb, t: jnp.sum((pa - pb - t) ** 2), target, weight, "offset")


def separation(robot, a: str, b: str, distance: float, *, weight: float = 1e4) -> Term:
    """Frames ``a`` and ``b`` a fixed distance apart: ``(|p_a - p_b| - distance)^2`` (m^2)."""
    return _pair_point(
        robot,
        a,
        b,
        lambda pa, pb, t: (jnp.sqrt(jnp.sum((pa - pb) ** 2) + 1e-12) - t) ** 2,
        distance,
        weight,
        "separation",
    )


def midpoint_task(robot, a: str, b: str, *, mask=(1, 1, 1)) -> tasks.TaskFn:
    """Task: the midpoint of two frames (m), masked world coordinates."""
    fa, fb = robot.frame(a), robot.frame(b)
    sel = np.nonzero(np.asarray(mask))[0]

    def fn(poses, q, world, p):
        return ((poses.frame_pos[fa] + poses.frame_pos[fb]) / 2)[sel]

    return tasks.task(
        fn,
        len(sel),
        labels=[f"mid({a},{b}).{'xyz'[i]}" for i in sel],
        spec={"kind": "midpoint", "a": a, "b": b, "mask": list(map(int, mask))},
    )


def direction_angles(robot, frame: str, axis, relative_to: str) -> tasks.TaskFn:
    """Task: azimuth and elevation (rad) of a frame's axis in another frame's coordinates.

    ``v = R_ref^T R_frame axis``; azimuth ``atan2(v_y, v_x)``, elevation ``asin(v_z)``.
    """
    f, ref = robot.frame(frame), robot.frame(relative_to)
    ax = jnp.asarray(np.asarray(axis, np.float32) / np.linalg.norm(axis))

    def fn(poses, q, world, p):
        v = poses.frame_rot[ref].T @ (poses.frame_rot[f] @ ax)
        return jnp.stack([jnp.arctan2(v[1], v[0]), jnp.arcsin(jnp.clip(v[2], -1.0, 1.0))])

    return tasks.task(
        fn,
        2,
        labels=[f"{frame}.azimuth in {relative_to}", f"{frame}.elevation in {relative_to}"],
        spec={
            "kind": "direction_angles",
            "frame": frame,
            "axis": np.asarray(axis, float).tolist(),
            "relative_to": relative_to,
        },
    )


def clearance(robot, *, distance: float = 0.01, ignore=(), weight: float = 0.1) -> Term:
    """Soft clearance: ``sum over pairs of (max(0, distance - dist) / distance)^2`` (one per pair at contact).

    The collision term only forbids penetration, so an optimum often lies
    exactly at contact (the idle hand on the table once the torso leans), and
    the straight joint-space edge between two such neighbours grazes through
    it. A little clearance keeps nodes a centimetre off where it costs little.
    It is differentiable (a squared hinge on the contact distances), so the
    grower's polish pushes nodes off near contacts instead of being blocked by
    them; measured with the CPU preset at 100 nodes against checking it only:
    the reach map's smoothness index 1.37 against 1.76 and its idle arm 0.03
    against 0.06 rad from home, unscrew's idle arm 0.25 against 0.55 rad (its
    index 1.67 against 1.31), bimanual and push_forward unchanged.
    """
    mask = costs.collision(robot, ignore=ignore).params["mask"]

    def fn(poses, q, world, p):
        return jnp.sum(mask * (jnp.maximum(p - poses.contact_dist, 0.0) / p) ** 2)

    return costs.term(
        fn,
        jnp.float32(distance),
        weight=weight,
        needs_contacts=True,
        differentiable=True,
        contact_range=lambda p: p,  # flat beyond the clearance distance
        spec={"kind": "clearance", "distance": float(distance), "ignore": list(ignore)},
    )


HAND_HOME_WEIGHT = 1.0
"""The fingers' weight in the maps' home term (the robot's own is 0.1)."""


def _is_finger(motor: str) -> bool:
    return motor[:2] in ("l_", "r_") and motor[2:] in icub_constants.HAND_MOTORS


def _base(robot, *, ignore=(), home_weight: float = 20.0) -> dict[str, Term]:
    """Home posture, collisions and a soft clearance: the part of every map's cost.

    The home term is a weighted *mean* over the 41 motors (weights sum to about
    68), so its weight of 20 makes one arm joint 1 rad off home cost about 0.3,
    on the scale of the orientation and pointing terms; at 1 the joints the task
    does not need (the other arm, the torso) drift freely. The fingers weigh
    :data:`HAND_HOME_WEIGHT` here, as much as an arm joint, not the robot's
    0.1: at 0.1 a finger 0.3 rad off home costs 0.003, far below what the
    search can resolve, so the idle hand's fingers random-walk from node to
    node (measured, CPU preset, 60 nodes: the idle right arm and hand of the
    unscrew map 0.32 rad from home against 0.14, of the reach map 0.03 against
    0.006).
    """
    weights = np.asarray(robot.home_weights, np.float64).copy()
    weights[[robot.motor(m) for m in robot.motor_names if _is_finger(m)]] = HAND_HOME_WEIGHT
    return {
        "home": costs.home_posture(robot, weights=weights, weight=home_weight),
        "collision": costs.collision(robot, ignore=ignore),
        "clearance": clearance(robot, ignore=ignore),
    }


def _arm(robot, side: str) -> tuple[str, ...]:
    """The motors of one arm and hand (``"l"`` or ``"r"``): those a one-hand map leaves free."""
    return tuple(m for m in robot.motor_names if m.startswith(f"{side}_"))


def _upright(robot, side: str, weight: float) -> Term:
    """Thumb side up: left palm +y up, right palm -y up."""
    axis = (0, 1, 0) if side == "l" else (0, -1, 0)
    return costs.orientation(robot, f"{side}_palm", axis=axis, target=(0, 0, 1), weight=weight)


# --------------------------------------------------------------------- maps
def reach(
    *,
    dims: int = 2,
    height: float = 0.08,
    spacing: float = 0.03,
    scene: str = "table",
    name: str = "reach",
    lower=None,
    upper=None,
) -> MapSpec:
    """(a) Left-hand reach over the table, hand upright, gaze on the hand.

    Task: the left palm's (x, y) at ``height`` m above the table (``dims=2``)
    or its (x, y, z) (``dims=3``, 0.04..0.20 m). ``lower``/``upper`` replace
    the task-space bounds (m; default x 0.14..0.40, y -0.02..0.30).
    """
    if dims not in (2, 3):
        raise InvalidParameterError(f"reach map dims must be 2 or 3, got {dims!r}")
    r = _robot(scene)
    terms = _base(r) | {"upright": _upright(r, "l", 2.0), "gaze": costs.pointing(r, "gaze", "l_palm", weight=1.0)}
    lo, hi = [0.14, -0.02], [0.40, 0.30]
    if dims == 2:
        terms["height"] = costs.position(r, "l_palm", (0.0, 0.0, height), mask=(0, 0, 1), weight=1e4)
        task = tasks.position(r, "l_palm", mask=(1, 1, 0))
    else:
        task = tasks.position(r, "l_palm")
        lo, hi = lo + [0.04], hi + [0.20]
    lower = lo if lower is None else lower
    upper = hi if upper is None else upper
    return MapSpec(
        name,
        r,
        compose(terms),
        task,
        lower,
        upper,
        spacing,
        smoothness=0.3,
        scene=scene,
        description=f"left palm reach ({dims}-D), hand upright, gaze on the hand",
        free_motors=_arm(r, "r"),
    )


def reach_obstacle(**kw) -> MapSpec:
    """(i) The reach map of (a) in the obstacle scene (a block on the table at (0.3, 0.27))."""
    kw.setdefault("name", "reach_obstacle")
    return reach(scene="obstacle", **kw)


def hand_rotation(*, position=(0.28, -0.12, 0.12), spacing: float = 0.2) -> MapSpec:
    """(b) Right hand held at a point, free to rotate; task: the palm normal's angles in the head frame."""
    r = _robot("table")
    terms = _base(r) | {
        "hold": costs.position(r, "r_palm", position, weight=1e4),
        "gaze": costs.pointing(r, "gaze", "r_palm", weight=1.0),
    }
    task = direction_angles(r, "r_palm", (0, 0, 1), "head")
    return MapSpec(
        "hand_rotation",
        r,
        compose(terms),
        task,
        (-2.5, -1.0),
        (2.5, 1.0),
        spacing,
        smoothness=0.3,
        scene="table",
        description="right palm fixed in space, its normal's azimuth/elevation seen from the head",
        free_motors=_arm(r, "l"),
    )


def bimanual(*, width: float = 0.2, spacing: float = 0.03) -> MapSpec:
    """(c) Both hands together: palms facing each other ``width`` m apart; task: their midpoint (x, y, z)."""
    r = _robot("table")
    terms = _base(r) | {
        "l_face": costs.pointing(r, "l_palm", "r_palm", weight=2.0),
        "r_face": costs.pointing(r, "r_palm", "l_palm", weight=2.0),
        "width": separation(r, "l_palm", "r_palm", width, weight=1e4),
    }
    task = midpoint_task(r, "l_palm", "r_palm")
    return MapSpec(
        "bimanual",
        r,
        compose(terms),
        task,
        (0.18, -0.1, 0.06),
        (0.36, 0.1, 0.22),
        spacing,
        smoothness=0.3,
        scene="table",
        description="midpoint of two palms facing each other",
    )


def _held_box(r) -> dict[str, Term]:
    """The box held between the palms: palms facing each other across its width, centred on it."""
    terms = _base(r, ignore=("box",)) | {
        "l_face": costs.pointing(r, "l_palm", "r_palm", weight=2.0),
        "r_face": costs.pointing(r, "r_palm", "l_palm", weight=2.0),
        "width": separation(r, "l_palm", "r_palm", 2 * BOX_HALF_WIDTH, weight=1e4),
    }
    return terms


def _box_rotation(name: str, axes: tuple[int, int], description: str, spacing: float) -> MapSpec:
    """The held box rotated in one plane: the box maps (d) and (f), which differ in the plane only.

    The task is the angle of the rod ``r_palm -> l_palm`` in the plane of
    world ``axes`` (``atan2(v[axes[1]], v[axes[0]])``, rad, in [-0.8, 0.8]),
    with the box held (:func:`_held_box`) and its centre at :data:`BOX_CENTRE`.
    """
    r = _robot("box")
    terms = _held_box(r) | {"centre": midpoint_position(r, "l_palm", "r_palm", BOX_CENTRE)}
    return MapSpec(
        name,
        r,
        compose(terms),
        tasks.angle(r, "r_palm", "l_palm", axes=axes),
        (-0.8,),
        (0.8,),
        spacing,
        smoothness=0.3,
        scene="box",
        check_pairs=False,
        description=description,
    )


def box_vertical(*, spacing: float = 0.1) -> MapSpec:
    """(d) Rotating the held box vertically: task = angle of the rod r_palm -> l_palm in the y-z plane (rad).

    ``atan2(v_z, v_y)``: 0 with the box level, positive with the left hand higher.
    """
    return _box_rotation("box_vertical", (1, 2), "held box rotated about the forward axis", spacing)


def box_horizontal(*, spacing: float = 0.1) -> MapSpec:
    """(f) Rotating the held box horizontally: angle of the rod r_palm -> l_palm in the x-y plane (rad).

    ``atan2(v_x, v_y)``: 0 with the box square to the robot, positive with the left hand forward.
    """
    return _box_rotation("box_horizontal", (1, 0), "held box rotated about the vertical axis", spacing)


def box_head(*, spacing: float = 0.02) -> MapSpec:
    """(e) The head moving around the box held between fixed hands; task: the gaze point's (y, z) (m).

    The palms stay on the box's sides, the gaze on its centre; the torso and
    neck carry the head sideways and up/down.
    """
    r = _robot("box")
    side = np.array([0.0, BOX_HALF_WIDTH, 0.0])
    terms = _held_box(r) | {
        "l_hold": costs.position(r, "l_palm", BOX_CENTRE + side, weight=1e4),
        "r_hold": costs.position(r, "r_palm", BOX_CENTRE - side, weight=1e4),
        "gaze": costs.pointing(r, "gaze", BOX_CENTRE, weight=1.0),
    }
    return MapSpec(
        "box_head",
        r,
        compose(terms),
        tasks.position(r, "gaze", mask=(0, 1, 1)),
        (-0.12, 0.28),
        (0.12, 0.38),
        spacing,
        smoothness=0.3,
        scene="box",
        check_pairs=False,
        description="head moving around a box held in fixed hands",
    )


def _push(normal, gap) -> tuple:
    """Both palm normals along ``normal``, the left palm at ``gap`` (m) from the right one."""
    r = _robot("table")
    terms = _base(r) | {
        "l_normal": costs.orientation(r, "l_palm", axis=(0, 0, 1), target=normal, weight=2.0),
        "r_normal": costs.orientation(r, "r_palm", axis=(0, 0, 1), target=normal, weight=2.0),
        "parallel": offset(r, "l_palm", "r_palm", gap, weight=1e4),
    }
    return r, terms


def push_forward(*, height: float = 0.12, spacing: float = 0.03) -> MapSpec:
    """(g) Pushing forward with parallel hands: both palm normals +x, hands side by side 0.2 m apart.

    Task: the palms' midpoint (x, y) at ``height`` m.
    """
    r, terms = _push((1, 0, 0), (0.0, 0.2, 0.0))
    terms["height"] = costs.position(r, "l_palm", (0.0, 0.0, height), mask=(0, 0, 1), weight=1e4)
    return MapSpec(
        "push_forward",
        r,
        compose(terms),
        midpoint_task(r, "l_palm", "r_palm", mask=(1, 1, 0)),
        (0.16, -0.1),
        (0.34, 0.1),
        spacing,
        smoothness=0.3,
        scene="table",
        description="both palms facing forward, side by side",
    )


def push_sideways(*, height: float = 0.12, spacing: float = 0.03) -> MapSpec:
    """(h) Pushing sideways (to the right) with parallel hands: both palm normals -y, left palm 0.1 m above the right.

    Task: the palms' midpoint (x, y), the right palm at ``height`` m.
    """
    r, terms = _push((0, -1, 0), (0.0, 0.0, 0.1))
    terms["height"] = costs.position(r, "r_palm", (0.0, 0.0, height), mask=(0, 0, 1), weight=1e4)
    return MapSpec(
        "push_sideways",
        r,
        compose(terms),
        midpoint_task(r, "l_palm", "r_palm", mask=(1, 1, 0)),
        (0.18, -0.12),
        (0.34, 0.12),
        spacing,
        smoothness=0.3,
        scene="table",
        description="both palms facing right, the left above the right",
    )


def unscrew(
    *, point=(0.30, 0.10, 0.12), grip: float = 0.02, finger: str = "l_index_proximal", spacing: float = 0.1
) -> MapSpec:
    """(j) Unscrewing: a thumb-index pinch held at a point; task: one finger motor angle (rad).

    The thumb and index tips stay ``grip`` m apart around ``point`` (a cap
    held between them) while the map spans the angle of ``finger``.
    """
    r = _robot("table")
    terms = _base(r) | {
        "pinch": midpoint_position(r, "l_thumb_tip", "l_index_tip", point, weight=1e4),
        "grip": separation(r, "l_thumb_tip", "l_index_tip", grip, weight=1e4),
        "gaze": costs.pointing(r, "gaze", point, weight=1.0),
    }
    lo, hi = r.lower[r.motor(finger)], r.upper[r.motor(finger)]
    return MapSpec(
        "unscrew",
        r,
        compose(terms),
        tasks.motor(r, finger),
        (lo + 0.1,),
        (min(hi, 1.4),),
        spacing,
        smoothness=0.3,
        scene="table",
        description=f"pinch held at a point while {finger} turns",
        free_motors=_arm(r, "r"),
    )


MAPS: dict[str, Callable[..., MapSpec]] = {
    "reach": reach,
    "hand_rotation": hand_rotation,
    "bimanual": bimanual,
    "box_vertical": box_vertical,
    "box_head": box_head,
    "box_horizontal": box_horizontal,
    "push_forward": push_forward,
    "push_sideways": push_sideways,
    "reach_obstacle": reach_obstacle,
    "unscrew": unscrew,
}
"""Figure 6's maps by name, in the figure's order (a) to (j)."""


def map_spec(name: str, map_args: Mapping[str, Any] | None = None) -> MapSpec:
    """A map by name: one of :data:`MAPS` called with ``map_args``, or a map
    file (``.toml``, any robot: :func:`roadmap.spec_file.load`, which takes
    only ``spacing``).

    Args:
      name: a key of :data:`MAPS`, or a map file's path.
      map_args: keyword arguments of the map function (a map file: ``spacing``).

    Raises:
      UnknownNameError: an unknown map (the message lists them).
      InvalidParameterError: an argument the map function does not take, or a bad map file.
    """
    from . import spec_file

    kwargs = dict(map_args or {})
    if spec_file.is_spec_file(name):  # a map file for any robot (docs/map_files.md)
        return spec_file.load(name, spacing=kwargs.get("spacing"))
    if name not in MAPS:
        raise unknown_name("map", name, MAPS)
    fn = MAPS[name]
    accepted = inspect.signature(fn).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepted.values())
    bad = [k for k in kwargs if k not in accepted and not takes_any]
    if bad:
        raise InvalidParameterError(f"map {name!r} has no parameter {bad[0]!r}")
    return fn(**kwargs)
