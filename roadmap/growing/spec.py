"""What map to grow: :class:`MapSpec` and the map-building term.

Section IV of Stollenga et al., "Task-Relevant Roadmaps: A Framework for
Humanoid Motion Planning", IROS 2013. A :class:`MapSpec` names one map: the
robot, its cost ``h``, the task function ``g``, the task-space box to cover
and the node spacing ``d``. The *map-building term*
(:func:`map_building_term`, parameters per problem from
:func:`map_building_params`) is what the grower (:mod:`roadmap.grower`) adds
to ``h`` for each solve: its minimum lies at distance ``d`` from the start
node's nearest neighbours in task space.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax.numpy as jnp
import numpy as np

from ngik_jax import checks
from ngik_jax.costs import Cost, Term
from ngik_jax.errors import InvalidParameterError, ShapeError
from ngik_jax.tasks import TaskFn
from ngik_jax.world import World

from ..storing.validate import TASK_BOUND

__all__ = [
    "BOX_INSET",
    "BUILD_TERM",
    "MapSpec",
    "map_building_params",
    "map_building_term",
]

BUILD_TERM = "map_build"
"""Name of the map-building term in the grower's cost."""

BOX_INSET = 0.05
"""The map-building term's box is the map's, this many spacings inside."""
_BOX_INSET = BOX_INSET  # the old private name
_BOX_WEIGHT = 100.0  # the map-building term's stay-in-the-box part: (0.1 d outside) ~ (d off the spacing)


@dataclass(frozen=True, eq=False)
class MapSpec:
    """One map to grow: the robot, its cost, the task function and the task-space box.

    Attributes:
      name: the map's name in the roadmap.
      robot: the :class:`~ngik_jax.Robot` (its scene holds the world objects).
      cost: ``h``, the composed :class:`~ngik_jax.Cost` every node minimises.
      task: ``g``, the :class:`~ngik_jax.TaskFn` (dimension m).
      lower, upper: (m,) the task-space box to cover.
      spacing: ``d``, the node spacing in task space (units of the task).
      smoothness: ``c``, weight of ``|q - q_start|`` (rad) in the map-building term.
      build_weight: weight of the map-building term against ``h``.
      world: the world the map is built in; default the model's.
      start: (n_motors,) posture the first solves start from; default ``robot.home``.
      scene: name of the robot's scene (informative).
      description: one line about the map.
      check_pairs: the edge checker also requires every declared contact pair
        to be free (turn off when ``h``'s collision term ignores a held object).
      free_motors: names of the motors no term of ``h`` but the home posture
        needs (e.g. the idle arm of a one-hand map); recorded with the map so
        that :func:`~roadmap.map_quality` reports how far they stray from
        the robot's home.
    """

    name: str
    robot: Any
    cost: Cost
    task: TaskFn
    lower: Any
    upper: Any
    spacing: float
    smoothness: float = 0.3
    build_weight: float = 1.0
    world: World | None = None
    start: Any = None
    scene: str = ""
    description: str = ""
    check_pairs: bool = True
    free_motors: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InvalidParameterError(f"map name must be a non-empty str, got {self.name!r}")
        checks.check_robot(self.robot)
        if not isinstance(self.cost, Cost):
            raise InvalidParameterError(f"cost must be a ngik_jax.Cost, got {type(self.cost).__name__}")
        if BUILD_TERM in self.cost.names:
            raise InvalidParameterError(f"the term name {BUILD_TERM!r} is reserved for the map-building term")
        if not isinstance(self.task, TaskFn):
            raise InvalidParameterError(f"task must be a ngik_jax.TaskFn, got {type(self.task).__name__}")
        m = self.task.dim
        lo, hi = _vec(self.lower, m, "lower bounds"), _vec(self.upper, m, "upper bounds")
        if np.any(lo >= hi):
            raise InvalidParameterError(f"every lower bound must be < its upper bound, got {lo} and {hi}")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        for what in ("spacing", "build_weight"):
            object.__setattr__(self, what, checks.check_float(getattr(self, what), what, positive=True, float32=True))
        object.__setattr__(
            self, "smoothness", checks.check_float(self.smoothness, "smoothness", minimum=0.0, float32=True)
        )
        if self.world is not None:
            checks.check_world(self.robot, self.world, "world")
        start = self.robot.home if self.start is None else self.start
        object.__setattr__(self, "start", self.robot.check_posture(start, batch=False).astype(np.float64))
        checks.check_str(self.scene, "scene", nonempty=False)
        checks.check_str(self.description, "description", nonempty=False)
        object.__setattr__(self, "check_pairs", checks.check_bool(self.check_pairs, "check_pairs"))
        if isinstance(self.free_motors, str):
            free = (self.free_motors,)
        elif isinstance(self.free_motors, list | tuple) and all(isinstance(m, str) for m in self.free_motors):
            free = tuple(self.free_motors)
        else:
            raise InvalidParameterError(
                f"free_motors must be a motor name or a list of them, got {self.free_motors!r}"[:200]
            )
        for m in free:
            self.robot.motor(m)  # raises UnknownNameError naming the motor
        object.__setattr__(self, "free_motors", free)

    @property
    def task_dim(self) -> int:
        """m, the task-space dimension."""
        return self.task.dim

    def describe(self) -> dict[str, Any]:
        """The JSON-able description stored with the roadmap's map."""
        return {
            "task": dict(
                self.task.spec, labels=list(self.task.labels), lower=self.lower.tolist(), upper=self.upper.tolist()
            ),
            "cost": self.cost.describe(),
            "smoothness": float(self.smoothness),
            "build_weight": float(self.build_weight),
            "scene": self.scene,
            "description": self.description,
            "free_motors": list(self.free_motors),
            "rest": np.asarray(self.robot.home, np.float64).tolist(),
        }


def _vec(x: Any, m: int, what: str) -> np.ndarray:
    a = checks.check_array(x, what, (m,))
    if np.any(np.abs(a) > TASK_BOUND):
        raise InvalidParameterError(f"{what} hold a coordinate beyond the task bound {TASK_BOUND:g}")
    return a


# --------------------------------------------------------------------------- #
# The map-building term.
# --------------------------------------------------------------------------- #


def map_building_term(
    task: TaskFn,
    *,
    k: int,
    n_motors: int,
    spacing: float,
    smoothness: float,
    lower: Any,
    upper: Any,
    k_repel: int = 0,
    weight: float = 1.0,
) -> Term:
    """The cost term that places a new node at distance ``d`` from its neighbours.

    For a task point ``t = g(q)``, neighbour task points ``t_i`` in ``k +
    k_repel`` slots (the ``k`` nearest map nodes to the start node attract,
    ``a_i = 1``; the next ``k_repel`` only repel, ``r_i = 1``; empty slots have
    both 0), the postures ``q_i`` of the ``k`` attracting slots with their
    smoothness weights ``s_i`` and the box ``[lower, upper]``::

        sum_i a_i ((|t - t_i| - d) / d)^2                    construction
        + sum_i r_i max(0, (d - |t - t_i|) / d)^2            keep d from the others
        + 100 |max(0, lower - t) + max(0, t - upper)|^2 / d^2    stay in the box
        + c sum_i s_i |q - q_i|                              smoothness (rad)

    The smoothness part is the paper's "c times the sum over the m nearest
    neighbours of |q - q'|": it keeps a new node's posture next to the
    postures of the nodes it is placed among, so that neighbours in task space
    are neighbours in joint space. A first solve, with no neighbours, puts its
    start posture in slot 0 (:func:`map_building_params` does).

    The paper writes the construction part ``{d - |t - t'|}``. Taken literally
    that is unbounded below (it rewards running away from the map); as a
    penalty with its minimum at ``d`` the squared form is the natural reading:
    zero exactly at distance ``d``, smooth, symmetric about it, and divided by
    ``d`` so it is dimensionless and weighs the same at any spacing. With
    ``k = m`` neighbours its minima are the lattice points at distance ``d``
    from all of them (the two apexes of an equilateral triangle in 2-D). One
    of those is often taken already; the one-sided repel part (beyond the
    paper, ``k_repel = 0`` switches it off) steers the solve to the free one.
    The box part only pulls solves that start near the edge (or a first solve
    whose optimum lies outside) back inside: zero within the bounds, as much as
    missing the spacing by ``d`` at ``0.1 d`` outside.

    Args:
      task: the map's task function ``g`` (dimension m).
      k: number of attracting neighbour slots (>= 1).
      n_motors: size of a posture.
      spacing: ``d`` (> 0).
      smoothness: ``c`` (>= 0).
      lower, upper: (m,) the task-space box.
      k_repel: number of repelling-only neighbour slots (>= 0).
      weight: the term's weight.

    Returns:
      A soft :class:`~ngik_jax.Term`; its params (a dict, see
      :func:`map_building_params`) are per-problem data.
    """
    if not isinstance(task, TaskFn):
        raise InvalidParameterError(f"task must be a ngik_jax.TaskFn, got {type(task).__name__}")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise InvalidParameterError(f"k must be an integer >= 1, got {k!r}")
    if isinstance(k_repel, bool) or not isinstance(k_repel, (int, np.integer)) or k_repel < 0:
        raise InvalidParameterError(f"k_repel must be an integer >= 0, got {k_repel!r}")
    slots = k + k_repel
    params = map_building_params(
        np.zeros((slots, task.dim)),
        np.zeros(slots),
        np.zeros(slots),
        np.zeros(n_motors),
        spacing,
        smoothness,
        lower,
        upper,
        q_neighbours=np.zeros((k, n_motors)),
    )

    def fn(poses, q, world, p):
        # one reciprocal, then products only: XLA may turn ``x / d`` into ``x * (1 / d)`` (a rounding apart) in
        # one compiled program and not in another (it did between the 1- and 2-device programs of a batch), and
        # the search amplifies that last bit into a different map
        inv_d = 1.0 / p["d"]
        t = task(poses, q, world)
        dist = jnp.sqrt(jnp.sum((t - p["t"]) ** 2, axis=-1) + 1e-12)
        attract = jnp.sum(p["attract"] * ((dist - p["d"]) * inv_d) ** 2)
        repel = jnp.sum(p["repel"] * jnp.maximum((p["d"] - dist) * inv_d, 0.0) ** 2)
        out = jnp.maximum(p["lower"] - t, 0.0) + jnp.maximum(t - p["upper"], 0.0)
        smooth = p["c"] * jnp.sum(p["s"] * jnp.sqrt(jnp.sum((q - p["qn"]) ** 2, axis=-1) + 1e-12))
        return attract + repel + _BOX_WEIGHT * jnp.sum(out**2) * inv_d**2 + smooth

    return Term(
        fn,
        params,
        float(weight),
        spec={
            "kind": "map_building",
            "k": int(k),
            "k_repel": int(k_repel),
            "spacing": float(spacing),
            "smoothness": float(smoothness),
        },
        differentiable=True,
    )


def map_building_params(
    t_neighbours: Any,
    attract: Any,
    repel: Any,
    q_start: Any,
    spacing: float,
    smoothness: float,
    lower: Any,
    upper: Any,
    *,
    q_neighbours: Any = None,
    smooth: Any = None,
) -> dict[str, np.ndarray]:
    """Parameters of :func:`map_building_term` for one problem (NumPy float32).

    Args:
      t_neighbours: (K, m) task points in the neighbour slots.
      attract: (K,) 1 where the slot attracts (construction part), else 0.
      repel: (K,) 1 where the slot only repels, else 0.
      q_start: (n_motors,) the start node's posture.
      spacing: ``d``; smoothness: ``c``.
      lower, upper: (m,) the task-space box.
      q_neighbours: (k, n_motors) postures of the attracting slots (the
        smoothness anchors); None: ``q_start`` alone (slot 0).
      smooth: (k,) smoothness weights of those slots; None: 1 on slot 0 and
        the other attracting slots, 0 on empty ones.

    Returns:
      ``{"t", "attract", "repel", "q0", "qn", "s", "d", "c", "lower", "upper"}``.
    """
    f = lambda x: np.asarray(x, np.float32)
    q_start = f(q_start)
    attract = f(attract)
    if q_neighbours is None:
        q_neighbours = q_start[None]
    qn = f(q_neighbours)
    if qn.ndim != 2 or qn.shape[1] != q_start.shape[-1]:
        raise ShapeError(f"q_neighbours must be (k, {q_start.shape[-1]}), got {qn.shape}")
    if smooth is None:
        smooth = np.zeros(len(qn), np.float32)
        smooth[0] = 1.0
        smooth[1:] = attract[1 : len(qn)] if len(attract) >= len(qn) else 0.0
    s = f(smooth)
    return {
        "t": f(t_neighbours),
        "attract": attract,
        "repel": f(repel),
        "q0": q_start,
        "qn": qn,
        "s": s,
        "d": f(spacing),
        "c": f(smoothness),
        "lower": f(lower),
        "upper": f(upper),
    }


# --------------------------------------------------------------------------- #
# Start-node selection and coverage.
# --------------------------------------------------------------------------- #
