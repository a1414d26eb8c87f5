"""Task functions (the paper's Table II): postures to task-space vectors.

A task function maps one kinematics pass to a vector ``t`` (its dimension
``dim`` is the task space's ``m``); roadmaps cover a user-defined task space
with postures. Several concatenate into one task space with :func:`concat`.
Like cost terms, each is a pure function ``fn(poses, q, world, params)``;
calling a :class:`TaskFn` gives its (dim,) float32 vector.

The examples use the shipped two-link planar arm
(:func:`ngik_jax.robots.two_link_arm`), bent at the elbow; ``tests/test_doctests.py`` runs them. The ``+ 0.0`` only turns a
printed ``-0.0`` into ``0.0``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ngik_jax import checks
from ngik_jax.errors import InvalidParameterError, ShapeError
from ngik_jax.geometry import _frames as fr

__all__ = ["TaskFn", "task", "position", "rotation", "distance", "angle", "motor", "concat"]


@dataclass(frozen=True)
class TaskFn:
    """A task function.

    Attributes:
      fn: ``fn(poses, q, world, params) -> (dim,)``.
      dim: the task-space dimension ``m``.
      params: pytree of arrays handed to ``fn``.
      labels: one name per task coordinate.
      spec: JSON-able description, stored with roadmaps.

    Calling it, ``task(poses, q, world, params=None)``, returns the (dim,)
    float32 task vector (``params`` defaults to :attr:`params`).
    """

    fn: Callable[..., jax.Array]
    dim: int
    params: Any = None
    labels: tuple[str, ...] = ()
    spec: dict = field(default_factory=dict)

    def __call__(self, poses, q, world, params: Any = None) -> jax.Array:
        """The (dim,) float32 task vector at one posture (a JAX function).

        Args:
          poses: the :class:`~ngik_jax.Poses` of ``q``; q: (n_motors,) the posture;
          world: the :class:`~ngik_jax.World`; params: default :attr:`params`.

        Raises:
          ShapeError: ``fn`` returned another number of coordinates than ``dim``
            (checked on the shapes, so once per trace), naming the task.
        """
        out = self.fn(poses, q, world, self.params if params is None else params)
        arr = None  # shapes are static: checked once, when traced
        if out is not None and not isinstance(out, str | bytes | dict):
            try:  # a list of scalars (or of tracers) stacks; a ragged list does not
                arr = out if hasattr(out, "shape") and hasattr(out, "dtype") else jnp.asarray(out, jnp.float32)
            except (TypeError, ValueError):
                arr = None
        size = None if arr is None else int(np.prod(np.shape(arr)))
        if size != self.dim:
            got = f"shape {tuple(np.shape(arr))}" if arr is not None else f"a {type(out).__name__}"
            raise ShapeError(
                f"task function {self._describe()} declares dimension {self.dim} but returned {got}; "
                f"it must return a ({self.dim},) vector (or declare dim={size if size else '...'})"
            )
        return jnp.reshape(jnp.asarray(arr, jnp.float32), (self.dim,))

    def _describe(self) -> str:
        """The task named for messages: its kind, the function's name and its labels (``"custom 'f' (t0, t1)"``)."""
        kind = self.spec.get("kind", "custom") if isinstance(self.spec, dict) else "custom"
        fn = getattr(self.fn, "__qualname__", getattr(self.fn, "__name__", type(self.fn).__name__))
        labels = ", ".join(self.labels[:4]) + (", ..." if len(self.labels) > 4 else "")
        return f"{kind} {fn!r} ({labels})"


def task(
    fn: Callable[..., jax.Array], dim: int, params: Any = None, *, labels: Sequence[str] = (), spec: dict | None = None
) -> TaskFn:
    """Wrap a user's JAX function ``fn(poses, q, world, params) -> (dim,)`` as a task function.

    Args:
      fn: the function (JAX, pure); ``params`` is handed to it.
      dim: the task dimension m (>= 1).
      params: pytree of arrays for ``fn``.
      labels: one name per coordinate; default ``t0, t1, ...``.
      spec: JSON-able description; default ``{"kind": "custom"}``.

    Returns:
      The :class:`TaskFn`.

    Example:
      >>> import jax.numpy as jnp, numpy as np, ngik_jax as nj
      >>> twice = nj.tasks.task(lambda poses, q, w, p: p * q, 2, 2.0, labels=["a", "b"])
      >>> np.asarray(twice(None, jnp.array([0.5, 1.0]), None)).tolist(), twice.labels
      ([1.0, 2.0], ('a', 'b'))
    """
    if not callable(fn):
        raise InvalidParameterError(f"a task function needs a callable, got {type(fn).__name__}")
    if not isinstance(dim, (int, np.integer)) or dim < 1:
        raise InvalidParameterError(f"task dimension must be a positive integer, got {dim!r}")
    labels = tuple(labels) or tuple(f"t{i}" for i in range(dim))
    if len(labels) != dim:
        raise InvalidParameterError(f"{len(labels)} labels for a task of dimension {dim}")
    return TaskFn(fn, int(dim), params, labels, spec or {"kind": "custom"})


def _relative(poses, ref: int | None, v):
    """Express a world vector in frame ``ref`` (identity when None)."""
    return v if ref is None else poses.frame_rot[ref].T @ v


def _ref(robot, relative_to):
    return None if relative_to is None else robot.frame(relative_to)


def _labels(names, relative_to: str | None) -> tuple[str, ...]:
    """Coordinate labels, naming the reference frame when there is one (``"tip.x in upper"``)."""
    return tuple(names if relative_to is None else (f"{n} in {relative_to}" for n in names))


def _select(mask) -> np.ndarray:
    return np.nonzero(np.asarray(fr.mask3(mask)))[0]


def position(robot, frame: str, *, mask: Any = (1, 1, 1), relative_to: str | None = None) -> TaskFn:
    """Position of a body part (m), optionally in another frame's coordinates, masked.

    Args:
      robot: the robot.
      frame: a site or body name.
      mask: (3,) 0/1: which coordinates form the task vector.
      relative_to: express the position relative to this frame (origin and axes).

    Returns:
      A :class:`TaskFn` of dimension ``sum(mask)`` (m), its labels
      ``"<frame>.x"``... (``"<frame>.x in <relative_to>"`` with a reference
      frame).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.array([0.0, np.pi / 2])                    # elbow bent: the tip at (0.3, 0.3, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> xy = nj.tasks.position(arm, "tip", mask=(1, 1, 0))
      >>> np.asarray(xy(poses, q, None), float).round(3).tolist(), xy.labels
      ([0.3, 0.3], ('tip.x', 'tip.y'))
      >>> in_fore = nj.tasks.position(arm, "tip", relative_to="fore")   # the forearm's origin and axes
      >>> (np.asarray(in_fore(poses, q, None), float).round(3) + 0.0).tolist(), in_fore.labels
      ([0.3, 0.0, 0.0], ('tip.x in fore', 'tip.y in fore', 'tip.z in fore'))
    """
    checks.check_robot(robot)
    f, ref, sel = robot.frame(frame), _ref(robot, relative_to), _select(mask)

    def fn(poses, q, world, p):
        v = poses.frame_pos[f] - (0.0 if ref is None else poses.frame_pos[ref])
        return _relative(poses, ref, v)[sel]

    return TaskFn(
        fn,
        len(sel),
        None,
        _labels([f"{frame}.{'xyz'[i]}" for i in sel], relative_to),
        {"kind": "position", "frame": frame, "mask": np.asarray(mask, float).tolist(), "relative_to": relative_to},
    )


def rotation(
    robot, frame: str, *, axis: Any = (0, 0, 1), mask: Any = (1, 1, 1), relative_to: str | None = None
) -> TaskFn:
    """A body axis as a unit vector (world or another frame's coordinates), masked.

    Args:
      robot: the robot.
      frame: a site or body name.
      axis: (3,) the axis in the frame's local coordinates.
      mask: (3,) 0/1: which coordinates of the unit vector form the task vector.
      relative_to: express it in this frame's axes; None: world axes.

    Returns:
      A :class:`TaskFn` of dimension ``sum(mask)`` (unitless, in [-1, 1]), its
      labels ``"<frame>.axis.x"``... (``"<frame>.axis.x in <relative_to>"``
      with a reference frame).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.array([0.0, np.pi / 2])                    # elbow bent: the tip at (0.3, 0.3, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> pointing = nj.tasks.rotation(arm, "tip", axis=(1, 0, 0))
      >>> (np.asarray(pointing(poses, q, None), float).round(3) + 0.0).tolist()   # the forearm points along +y
      [0.0, 1.0, 0.0]
    """
    checks.check_robot(robot)
    f, ref, sel = robot.frame(frame), _ref(robot, relative_to), _select(mask)
    ax = fr.vector(axis, "rotation axis", unit=True)

    def fn(poses, q, world, p):
        return _relative(poses, ref, poses.frame_rot[f] @ p)[sel]

    return TaskFn(
        fn,
        len(sel),
        ax,
        _labels([f"{frame}.axis.{'xyz'[i]}" for i in sel], relative_to),
        {"kind": "rotation", "frame": frame, "axis": np.asarray(ax).tolist(), "relative_to": relative_to},
    )


def distance(robot, a: str, b: Any) -> TaskFn:
    """Distance (m) between two body parts, or a body part and a point or world object.

    ``b`` may be a frame name (world objects are mocap bodies, hence frames) or a
    fixed (3,) point.

    Args:
      robot: the robot.
      a: a frame name.
      b: another frame name, or a (3,) point in meters.

    Returns:
      A :class:`TaskFn` of dimension 1 (m).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.array([0.0, np.pi / 2])                    # elbow bent: the tip at (0.3, 0.3, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> reach = nj.tasks.distance(arm, "tip", (0.0, 0.0, 0.0))
      >>> np.asarray(reach(poses, q, None), float).round(3).tolist()                # |(0.3, 0.3)|
      [0.424]
    """
    checks.check_robot(robot)
    fa, pb = robot.frame(a), fr.point(robot, b, "distance point")

    def fn(poses, q, world, p):
        v = poses.frame_pos[fa] - fr.get_point(pb, poses, p)
        return jnp.sqrt(jnp.sum(v * v) + 1e-12)[None]

    return TaskFn(fn, 1, pb.value, (f"|{a}-{pb.label}|",), {"kind": "distance", "a": a, "b": pb.label})


def angle(robot, a: Any, b: Any, *, axes: tuple[int, int] = (0, 1), relative_to: str | None = None) -> TaskFn:
    """Angle (rad) of the vector from point ``a`` to point ``b`` projected on a plane.

    ``atan2(v[axes[1]], v[axes[0]])`` with ``v = p_b - p_a``, in world
    coordinates or those of ``relative_to``.

    Args:
      robot: the robot.
      a, b: frame names or fixed (3,) points.
      axes: two distinct axis indices (0=x, 1=y, 2=z) spanning the plane.
      relative_to: optional frame whose axes are used.

    Returns:
      A :class:`TaskFn` of dimension 1 (rad, in (-pi, pi]), labelled
      ``"angle(<a>-><b>, <plane>)"``, the plane named by its axes (``"xy"``,
      ``"zx"``...: the angle runs from the first towards the second), and
      ``" in <relative_to>"`` added with a reference frame.

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.array([0.0, np.pi / 2])                    # elbow bent: the tip at (0.3, 0.3, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> bearing = nj.tasks.angle(arm, (0.0, 0.0, 0.0), "tip", axes=(0, 1))
      >>> np.asarray(bearing(poses, q, None), float).round(3).tolist(), bearing.labels   # 45 degrees
      ([0.785], ('angle([0.0, 0.0, 0.0]->tip, xy)',))
    """
    checks.check_robot(robot)
    try:
        given = tuple(axes)
        pair = tuple(int(i) for i in given)
        ok = len(pair) == 2 and pair == given and len(set(pair)) == 2 and set(pair) <= {0, 1, 2}
    except (TypeError, ValueError, OverflowError):  # not a pair; NaN or inf indices
        ok = False
    if not ok:
        raise InvalidParameterError(f"angle axes must be two distinct indices in 0..2, got {axes!r}")
    pa, pb = fr.point(robot, a, "angle point a"), fr.point(robot, b, "angle point b")
    ref = _ref(robot, relative_to)
    i, j = pair

    def fn(poses, q, world, p):
        v = _relative(poses, ref, fr.get_point(pb, poses, p["b"]) - fr.get_point(pa, poses, p["a"]))
        return jnp.arctan2(v[j], v[i])[None]

    params = {
        "a": pa.value if pa.value is not None else jnp.zeros(3, jnp.float32),
        "b": pb.value if pb.value is not None else jnp.zeros(3, jnp.float32),
    }
    return TaskFn(
        fn,
        1,
        params,
        _labels([f"angle({pa.label}->{pb.label}, {'xyz'[i]}{'xyz'[j]})"], relative_to),
        {"kind": "angle", "a": pa.label, "b": pb.label, "axes": [i, j], "relative_to": relative_to},
    )


def motor(robot, names: Sequence[str] | str) -> TaskFn:
    """Motor values themselves as task coordinates (e.g. one finger angle), radians.

    Args:
      robot: the robot.
      names: one motor name or a list of them.

    Returns:
      A :class:`TaskFn` of dimension ``len(names)`` (rad, or m for slides).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.array([0.0, np.pi / 2])                    # elbow bent: the tip at (0.3, 0.3, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> elbow = nj.tasks.motor(arm, "elbow")
      >>> np.asarray(elbow(poses, q, None), float).round(3).tolist(), elbow.labels
      ([1.571], ('elbow',))
    """
    checks.check_robot(robot)
    names = [names] if isinstance(names, str) else names
    if not isinstance(names, list | tuple) or not all(isinstance(n, str) for n in names):
        raise InvalidParameterError(f"motor task needs a motor name or a list of them, got {names!r}")
    names = list(names)
    if not names:
        raise InvalidParameterError("motor task needs at least one motor name")
    idx = np.array([robot.motor(n) for n in names])

    def fn(poses, q, world, p):
        return q[idx]

    return TaskFn(fn, len(idx), None, tuple(names), {"kind": "motor", "names": names})


def concat(*tasks: TaskFn) -> TaskFn:
    """Concatenate task functions into one task space.

    Args:
      *tasks: one or more :class:`TaskFn`.

    Returns:
      A :class:`TaskFn` of the summed dimension; its params are the tuple of
      the parts' params, its labels the parts' labels in order.

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.array([0.0, np.pi / 2])                    # elbow bent: the tip at (0.3, 0.3, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> both = nj.tasks.concat(nj.tasks.position(arm, "tip", mask=(1, 1, 0)), nj.tasks.motor(arm, "elbow"))
      >>> both.dim, both.labels
      (3, ('tip.x', 'tip.y', 'elbow'))
      >>> np.asarray(both(poses, q, None), float).round(3).tolist()
      [0.3, 0.3, 1.571]
    """
    if not tasks or not all(isinstance(t, TaskFn) for t in tasks):
        raise InvalidParameterError("concat needs one or more TaskFn")
    dims = [t.dim for t in tasks]

    def fn(poses, q, world, p):
        return jnp.concatenate([t(poses, q, world, pi) for t, pi in zip(tasks, p)])

    return TaskFn(
        fn,
        sum(dims),
        tuple(t.params for t in tasks),
        sum((t.labels for t in tasks), ()),
        {"kind": "concat", "parts": [t.spec for t in tasks]},
    )
