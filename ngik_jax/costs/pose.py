"""Task terms on the frames' poses (the paper's Table I): position, orientation, pointing and repel.

Orientation and pointing are ``(1 - u . v) / 2`` (zero when aligned, one when
opposite), repel ``max(0, d - |v1 - v2|) / d`` (zero beyond ``d``); see
:mod:`ngik_jax.costs` for the departures from the paper's printed formulas.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from ngik_jax import checks
from ngik_jax.costs.core import Term, check_weight
from ngik_jax.errors import InvalidParameterError
from ngik_jax.geometry import _frames as fr

__all__ = ["position", "orientation", "pointing", "repel"]


# ----------------------------------------------------------------- geometry
_NEAR = 1e-4  # m: below this distance a pointing direction is undefined


def _axis(poses, frame: int, axis):
    return poses.frame_rot[frame] @ axis


def _align(u, v):
    """(1 - u.v)/2 for unit vectors: 0 aligned, 1 opposite."""
    return jnp.clip((1.0 - jnp.dot(u, v)) * 0.5, 0.0, 1.0)


def position(
    robot, frame: str, target: Any, *, mask: Any = (1, 1, 1), shape: str = "point", size: Any = 0.0, weight: float = 1.0
) -> Term:
    """A body part to a point, a box or a sphere (zero cost inside), or to another body part.

    Cost: ``|e|^2`` (m^2) where ``e`` is the offset from ``mask * (frame - target)``
    to the target volume (zero inside it). Masked-out world axes are ignored:
    keeping one axis attracts to a plane, two axes to a line; a masked box or
    sphere becomes a slab or a cylinder.

    Args:
      robot: the robot.
      frame: the site or body to move.
      target: a fixed point (3,) in meters or the name of another frame.
      mask: (3,) 0/1 selection of world axes.
      shape: ``"point"``, ``"box"`` (half sizes ``size`` (3,), world-aligned) or
        ``"sphere"`` (radius ``size``).
      size: see ``shape``.
      weight: the term's weight.

    Returns:
      A soft :class:`Term` (m^2); its params ``{"target", "mask", "half"}``
      are data (a new target needs no recompile).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> point = nj.costs.position(arm, "tip", (0.5, 0.0, 0.0))
      >>> round(float(point.fn(poses, q, None, point.params)), 4)              # (0.1 m)^2
      0.01
      >>> box = nj.costs.position(arm, "tip", (0.5, 0, 0), shape="box", size=(0.15, 0.1, 0.1))
      >>> float(box.fn(poses, q, None, box.params))                            # inside the box
      0.0
      >>> plane = nj.costs.position(arm, "tip", (0.0, 0.0, 0.1), mask=(0, 0, 1))   # only the height
      >>> round(float(plane.fn(poses, q, None, plane.params)), 4)
      0.01
    """
    checks.check_robot(robot)
    f = robot.frame(frame)
    tgt = fr.point(robot, target, "position target")
    m = fr.mask3(mask, "position mask")
    if not isinstance(shape, str):
        raise InvalidParameterError(f"position shape must be 'point', 'box' or 'sphere', got {shape!r}")
    if shape == "point":
        half = jnp.zeros(3, jnp.float32)
    elif shape == "box":
        half = fr.vector(size, "box half sizes")
        if np.any(np.asarray(half) < 0):
            raise InvalidParameterError("box half sizes must be >= 0")
    elif shape == "sphere":
        half = jnp.full(3, fr.nonnegative(size, "sphere radius"), jnp.float32)
    else:
        raise InvalidParameterError(f"position shape must be 'point', 'box' or 'sphere', got {shape!r}")
    sphere = shape == "sphere"

    def fn(poses, q, world, p):
        # masked-out axes are ignored before the volume is applied, so a masked
        # sphere is a cylinder (two axes kept) or a slab (one axis kept)
        e = p["mask"] * (poses.frame_pos[f] - fr.get_point(tgt, poses, p["target"]))
        if sphere:
            r = jnp.sqrt(jnp.sum(e * e) + 1e-12)
            e = e * jnp.maximum(0.0, 1.0 - p["half"][0] / r)
        else:
            e = e - jnp.clip(e, -p["half"], p["half"])
        return jnp.sum(e * e)

    params = {"target": tgt.value if tgt.value is not None else jnp.zeros(3, jnp.float32), "mask": m, "half": half}
    return Term(
        fn,
        params,
        check_weight(weight, "position"),
        spec={
            "kind": "position",
            "frame": frame,
            "target": tgt.label,
            "shape": shape,
            "mask": np.asarray(m).tolist(),
            "size": np.asarray(size, float).tolist(),
        },
        differentiable=True,
    )


def orientation(
    robot,
    frame: str,
    *,
    axis: Any = (0, 0, 1),
    target: Any = (0, 0, 1),
    target_axis: Any = (0, 0, 1),
    weight: float = 1.0,
) -> Term:
    """A body axis toward a fixed direction, or toward another body's axis.

    Cost ``(1 - u . v) / 2``: 0 aligned, 1 opposite.

    Args:
      robot: the robot.
      frame: the site or body whose axis is steered.
      axis: (3,) the axis in the frame's local coordinates.
      target: a fixed world direction (3,) or the name of another frame.
      target_axis: (3,) that frame's local axis, when ``target`` is a frame.
      weight: the term's weight.

    Returns:
      A soft :class:`Term`, in [0, 1].

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> along = nj.costs.orientation(arm, "tip", axis=(1, 0, 0), target=(1, 0, 0))
      >>> across = nj.costs.orientation(arm, "tip", axis=(1, 0, 0), target=(0, 1, 0))
      >>> float(along.fn(poses, q, None, along.params)), float(across.fn(poses, q, None, across.params))
      (0.0, 0.5)
    """
    checks.check_robot(robot)
    f = robot.frame(frame)
    ax = fr.vector(axis, "orientation axis", unit=True)
    if isinstance(target, str):
        other, direction = robot.frame(target), jnp.zeros(3, jnp.float32)
        tax = fr.vector(target_axis, "orientation target_axis", unit=True)
    else:
        other, direction, tax = None, fr.vector(target, "orientation target", unit=True), jnp.zeros(3, jnp.float32)

    def fn(poses, q, world, p):
        u = _axis(poses, f, p["axis"])
        v = _axis(poses, other, p["target_axis"]) if other is not None else p["direction"]
        return _align(u, v)

    return Term(
        fn,
        {"axis": ax, "direction": direction, "target_axis": tax},
        check_weight(weight, "orientation"),
        spec={
            "kind": "orientation",
            "frame": frame,
            "axis": np.asarray(ax).tolist(),
            "target": target if isinstance(target, str) else np.asarray(direction).tolist(),
            "target_axis": np.asarray(tax).tolist() if other is not None else None,
        },
        differentiable=True,
    )


def pointing(
    robot,
    frame: str,
    target: Any,
    *,
    axis: Any = (0, 0, 1),
    distance: float | None = None,
    distance_weight: float = 100.0,
    weight: float = 1.0,
) -> Term:
    """A body axis pointing at a point or another body part, optionally at a distance.

    Cost ``(1 - u . w) / 2`` with ``w`` the unit vector from the frame to the
    target, plus ``distance_weight * (|target - frame| - distance)^2`` when
    ``distance`` is given (m^2). Within 0.1 mm of the frame ``w`` fades
    linearly to zero, so a target at the frame itself gives the cost 1/2
    (no NaN, in value or gradient).

    Args:
      robot: the robot.
      frame: the pointing site or body (e.g. ``"gaze"``).
      target: a fixed point (3,) or another frame's name.
      axis: (3,) pointing axis in the frame's local coordinates.
      distance: hold this distance (m) to the target, or None.
      distance_weight: weight of the distance part.
      weight: the term's weight.

    Returns:
      A soft :class:`Term`: in [0, 1], plus the distance part (m^2) when
      ``distance`` is given.

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> ahead = nj.costs.pointing(arm, "tip", (1.0, 0.0, 0.0), axis=(1, 0, 0))
      >>> float(ahead.fn(poses, q, None, ahead.params))                     # the tip's x axis points at it
      0.0
      >>> near = nj.costs.pointing(arm, "tip", (1.0, 0.0, 0.0), axis=(1, 0, 0), distance=0.2)
      >>> round(float(near.fn(poses, q, None, near.params)), 4)             # 100 * (0.4 - 0.2)^2
      4.0
    """
    checks.check_robot(robot)
    f = robot.frame(frame)
    tgt = fr.point(robot, target, "pointing target")
    ax = fr.vector(axis, "pointing axis", unit=True)
    use_dist = distance is not None
    dist = fr.nonnegative(distance, "pointing distance") if use_dist else 0.0
    dw = fr.nonnegative(distance_weight, "pointing distance_weight")

    def fn(poses, q, world, p):
        w = fr.get_point(tgt, poses, p["target"]) - poses.frame_pos[f]
        # within _NEAR of the frame the direction fades linearly to zero: float32
        # round-off (~1e-7 m) then cannot turn a target at the frame into a direction
        n = jnp.sqrt(jnp.maximum(jnp.sum(w * w), _NEAR**2))
        c = _align(_axis(poses, f, p["axis"]), w / n)
        if use_dist:
            c = c + p["distance_weight"] * (n - p["distance"]) ** 2
        return c

    params = {
        "target": tgt.value if tgt.value is not None else jnp.zeros(3, jnp.float32),
        "axis": ax,
        "distance": jnp.float32(dist),
        "distance_weight": jnp.float32(dw),
    }
    return Term(
        fn,
        params,
        check_weight(weight, "pointing"),
        spec={
            "kind": "pointing",
            "frame": frame,
            "target": tgt.label,
            "axis": np.asarray(ax).tolist(),
            "distance": distance,
        },
        differentiable=True,
    )


def repel(robot, a: str, b: Any, *, min_distance: float, mask: Any = (1, 1, 1), weight: float = 1.0) -> Term:
    """Two body parts kept apart: ``max(0, d - |mask * (p_a - p_b)|) / d``.

    Zero beyond ``d = min_distance``, rising linearly to 1 at contact.

    Args:
      robot: the robot.
      a: a frame name.
      b: another frame name or a fixed point (3,).
      min_distance: ``d`` (m), > 0.
      mask: (3,) 0/1 world axes the distance is measured along.
      weight: the term's weight.

    Returns:
      A soft :class:`Term`, in [0, 1].

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> t = nj.costs.repel(arm, "tip", (0.5, 0.0, 0.0), min_distance=0.2)
      >>> round(float(t.fn(poses, q, None, t.params)), 4)                   # 0.1 m apart: (0.2 - 0.1) / 0.2
      0.5
    """
    checks.check_robot(robot)
    fa = robot.frame(a)
    pb = fr.point(robot, b, "repel point")
    d = fr.positive(min_distance, "repel min_distance")
    m = fr.mask3(mask, "repel mask")

    def fn(poses, q, world, p):
        v = p["mask"] * (poses.frame_pos[fa] - fr.get_point(pb, poses, p["point"]))
        n = jnp.sqrt(jnp.sum(v * v) + 1e-12)
        return jnp.maximum(0.0, p["d"] - n) / p["d"]

    params = {"point": pb.value if pb.value is not None else jnp.zeros(3, jnp.float32), "d": jnp.float32(d), "mask": m}
    return Term(
        fn,
        params,
        check_weight(weight, "repel"),
        spec={"kind": "repel", "a": a, "b": pb.label, "min_distance": d, "mask": np.asarray(m).tolist()},
        differentiable=True,
    )
