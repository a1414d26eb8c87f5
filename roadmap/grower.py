"""Growing a task-relevant map: NGIK solves spread over a task space.

Section IV of Stollenga et al., "Task-Relevant Roadmaps: A Framework for
Humanoid Motion Planning", IROS 2013. A *map* covers a bounded region of a
task space (the values ``t = g(q)`` of a task function, e.g. the left palm's
position) with postures that each minimise the map's cost ``h``, about
``d`` apart in task space. The map grows from its nodes: each round picks
start nodes, and for each one NGIK minimises ``h`` plus a *map-building term*
(:func:`map_building_term`) whose minimum lies at distance ``d`` from the
start node's nearest neighbours in task space, starting from the start node's
posture. A result becomes a node when its task point lies inside the bounds,
away from every node already in the map, and it satisfies every hard
constraint. All solves of a round run in ONE :meth:`ngik_jax.Solver.solve_batch`
(problems x population on the device); the number of problems per round is
fixed, so the batch shape never changes and nothing recompiles after the first
round.

Growth stops when the bounds are covered (every probe point of a grid at
spacing ``d`` lies within ``cover_radius * d`` of a node), after a number of
nodes or rounds, after ``patience_rounds`` rounds without growth, or on a time
budget. Nodes are then joined to their nearest neighbours in configuration
space through a device-side :class:`~roadmap.checker.EdgeChecker`.

A build is deterministic for a seed (round ``r`` draws from
``numpy.random.default_rng([seed, r])`` and ``fold_in(key(seed), r)``), and
resumable: with a checkpoint path the map so far and the round index are
written atomically every round, and ``resume=True`` continues from there to
the same map an uninterrupted run gives.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import signal
import threading
import time
import weakref
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Self

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from ngik_jax import checks
from ngik_jax.costs import Cost, Term, compose
from ngik_jax.errors import InvalidParameterError, RoadmapFileError, ShapeError
from ngik_jax.kinematics import forward
from ngik_jax.optimizers import make_optimizer
from ngik_jax.optimizers.driver import _MAX_EVALS
from ngik_jax.solver import Problem, Solver
from ngik_jax.tasks import TaskFn
from ngik_jax.world import World, default_world

from .checker import EdgeChecker
from .graph import MAX_COUNT, TASK_BOUND, Roadmap, check_model
from .io import (
    check_counter,
    check_json_record,
    load_checkpoint,
    output_lock,
    roadmap_from_state,
    roadmap_to_state,
    save_checkpoint,
)
from .predict import extrapolate_postures, free_spots, lattice_targets

__all__ = [
    "BUILD_TERM",
    "MAX_NEIGHBOURS",
    "GrowInterrupted",
    "GrowSettings",
    "GrowStats",
    "Grower",
    "MapSpec",
    "grow",
    "map_building_params",
    "map_building_term",
    "probe_points",
    "select_starts",
    "selection_weights",
]

BUILD_TERM = "map_build"
"""Name of the map-building term in the grower's cost."""

_BOX_INSET = 0.05  # the map-building term's box is the map's, this many spacings inside
_BOX_WEIGHT = 100.0  # the map-building term's stay-in-the-box part: (0.1 d outside) ~ (d off the spacing)
MAX_NEIGHBOURS = 4096
"""Most neighbours a setting may ask for (``k``, ``k_repel``, ``connect_k``):
every solve of a round carries ``k + k_repel`` neighbour slots, and every
node's edge search ``connect_k`` candidates."""
_STOP_FIELDS = ("target_coverage", "max_nodes", "max_rounds", "patience_rounds", "time_budget_s")
_EDGE_FIELDS = ("connect_k", "connect_radius", "connect_max_length", "edge_step")


# --------------------------------------------------------------------------- #
# What to grow.
# --------------------------------------------------------------------------- #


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
        t = task(poses, q, world)
        dist = jnp.sqrt(jnp.sum((t - p["t"]) ** 2, axis=-1) + 1e-12)
        attract = jnp.sum(p["attract"] * ((dist - p["d"]) / p["d"]) ** 2)
        repel = jnp.sum(p["repel"] * jnp.maximum((p["d"] - dist) / p["d"], 0.0) ** 2)
        out = jnp.maximum(p["lower"] - t, 0.0) + jnp.maximum(t - p["upper"], 0.0)
        smooth = p["c"] * jnp.sum(p["s"] * jnp.sqrt(jnp.sum((q - p["qn"]) ** 2, axis=-1) + 1e-12))
        return attract + repel + _BOX_WEIGHT * jnp.sum(out**2) / p["d"] ** 2 + smooth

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


def selection_weights(successes: Any, trials: Any) -> np.ndarray:
    """Start-node selection probabilities ``(s + 1) / (t + 2)``, normalised.

    The posterior-mean success rate under a uniform prior: a fresh node gets
    1/2, a node that keeps failing (at the robot's limits, or surrounded by the
    map) fades towards 0 but is never excluded.

    Args:
      successes, trials: (N,) counts.

    Returns:
      (N,) probabilities summing to 1.
    """
    s, t = np.asarray(successes, np.float64), np.asarray(trials, np.float64)
    w = (s + 1.0) / (t + 2.0)
    return w / w.sum()


def select_starts(ids: np.ndarray, successes: Any, trials: Any, count: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``count`` start nodes by :func:`selection_weights`.

    Without replacement when there are at least ``count`` nodes (so one round
    explores different nodes), with replacement otherwise.

    Args:
      ids: (N,) candidate node ids.
      successes, trials: (N,) their counts.
      count: how many to draw.
      rng: the generator.

    Returns:
      (count,) node ids.
    """
    p = selection_weights(successes, trials)
    return rng.choice(np.asarray(ids), size=count, replace=len(ids) < count, p=p)


def probe_points(lower: np.ndarray, upper: np.ndarray, spacing: float, max_points: int = 200_000) -> np.ndarray:
    """Probe points for the coverage test: a grid at ``spacing`` over the box.

    The grid holds both bounds of every axis. When it would exceed
    ``max_points`` (high task dimensions) a fixed pseudo-random sample of the
    box is used instead.

    Returns:
      (P, m) float64 points.
    """
    counts = np.maximum(np.ceil((upper - lower) / spacing - 1e-9).astype(int), 1) + 1
    if np.prod(counts.astype(float)) > max_points:
        rng = np.random.default_rng(0)
        return lower + rng.random((max_points, len(lower))) * (upper - lower)
    axes = [np.linspace(lo, hi, c) for lo, hi, c in zip(lower, upper, counts)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(lower))


# --------------------------------------------------------------------------- #
# Settings and statistics.
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class GrowSettings:
    """How to grow a map.

    Solver (per problem):
      problems_per_round: solves per round, all in one device batch (fixed: no recompile).
      popsize: xNES population.
      max_evals: evaluation budget per solve, search and polish together
        (the polish's worst case is ``polish_steps`` times two populations,
        three where the population is smaller than the motor count + 1).
      patience_evals: stop a solve after this many evaluations without improvement.
      sigma0: xNES initial step size (rad) of the first solves, which start
        from the spec's start posture with no node near (the paper: 0.4, a
        global search; 0.1 finds the node nearest the start posture, which
        the rest of the map then continues).
      node_sigma0: xNES initial step size (rad) of the solves that start from
        a map node: a new node lies a spacing away, a small step in joint
        space, so the search starts local; None: ``sigma0`` (the paper).
      eta_sigma, eta_B: xNES learning rates; 0.15 suits large populations far
        better than the published (9 + 3 ln d) / (5 d sqrt d) = 0.0153 at d = 41.
      noise_std: robustness noise (rad) on evaluated postures.
      polish, polish_steps, polish_gradient: the solver's polish of each
        solve's best posture (see :class:`~ngik_jax.Solver`): it converges
        what the search leaves loose, above all the motors the task does
        not use, which is what makes neighbouring nodes neighbouring
        postures; ``"none"``: the search alone (the paper). ``max_evals``
        covers search and polish together.
      predict: start a solve from the posture the start node's neighbours
        predict at the new node's likely place (a local linear model of the
        map, :mod:`roadmap.predict`) instead of the start node's own; False:
        the paper's start.

    Every field is checked when the settings are made (an
    :class:`~ngik_jax.InvalidParameterError` naming it): counts are integers
    (``k``, ``k_repel`` and ``connect_k`` at most :data:`MAX_NEIGHBOURS`),
    numbers are finite, the choices are among those listed.

    Acceptance:
      k: attracting neighbours of the map-building term; None: the task dimension m (the paper).
      k_repel: further neighbours that only repel (closer than d); None:
        m (m + 1) (6 in 2-D: a triangular lattice's ring); 0: the paper's term.
      min_separation: a result is rejected when a node lies within
        ``min_separation * d`` of its task point (also between new nodes of one
        round: the lower-cost one is kept).
      max_cost: reject results whose cost ``h`` exceeds this; None: no limit.
      first_nodes: at most this many nodes from the first round (the solves
        from the spec's start posture, before the map has a node, lowest
        cost first); None: all that the separation admits (the paper's). The
        first round is a global search: its results often lie in different
        local optima (push_sideways: the right wrist pronated 12 to 26 deg
        in some, supinated -7 to -20 deg in others), each grows a patch of
        the map, and where patches meet the map has a seam of edges that
        turn a motor 30 to 56 deg. One seed grows one family of postures.

    Stopping:
      target_coverage: stop when this fraction of the probe points lies within
        ``cover_radius * d`` of a node.
      cover_radius: see above (fraction of d).
      max_nodes: stop at this many nodes in the map.
      max_rounds: stop after this many rounds in all (counting resumed ones); None: no limit.
      patience_rounds: stop after this many rounds in a row without a new node.
      time_budget_s: stop when this much wall time has passed in this call; None: no limit.

    Edges (:meth:`Grower.connect`):
      connect_k: join every node to at most this many nearest nodes in the
        map's task space (each edge checked); 0: no edges. The nearest is
        always tried; the others only within ``connect_radius``.
      connect_radius: task-space radius of the edges, in spacings ``d``:
        1.3 takes a grown map's first ring of neighbours, so the map becomes
        a mesh of local edges and a path through it moves from task-space
        neighbour to neighbour (a larger radius lets plans skip nodes with
        longer, less natural straight-line steps).
      connect_max_length: longest edge (rad, joint-space Euclidean); None: no limit.
      edge_step: the edge checker's largest per-motor step between samples (rad).
    """

    problems_per_round: int = 16
    popsize: int = 300
    max_evals: int = 15_000
    patience_evals: int | None = 1500
    sigma0: float = 0.1
    node_sigma0: float | None = 0.02
    eta_sigma: float = 0.15
    eta_B: float = 0.15
    noise_std: float = 0.0
    polish: str = "lbfgs"
    polish_steps: int = 20
    polish_gradient: str = "differences"
    predict: bool = False
    k: int | None = None
    k_repel: int | None = None
    min_separation: float = 0.6
    max_cost: float | None = None
    first_nodes: int | None = 1
    target_coverage: float = 0.99
    cover_radius: float = 1.0
    max_nodes: int = 10_000
    max_rounds: int | None = None
    patience_rounds: int = 10
    time_budget_s: float | None = None
    connect_k: int = 12
    connect_radius: float = 1.3
    connect_max_length: float | None = None
    edge_step: float = 0.05

    def __post_init__(self) -> None:
        c = checks

        def keep(what: str, value: Any) -> None:
            # a Python number stays as given (the fingerprint of checkpoints written before is unchanged);
            # a NumPy one becomes a Python one (it would not be JSON-able in the fingerprint)
            if type(getattr(self, what)) not in (int, float):
                object.__setattr__(self, what, value)

        for what in ("problems_per_round", "popsize", "max_evals", "max_nodes", "patience_rounds", "polish_steps"):
            keep(what, c.check_int(getattr(self, what), what, minimum=1))
        keep("connect_k", c.check_int(self.connect_k, "connect_k", minimum=0, maximum=MAX_NEIGHBOURS))
        for what, low, high in (
            ("k", 1, MAX_NEIGHBOURS),
            ("k_repel", 0, MAX_NEIGHBOURS),
            ("max_rounds", 1, 2**31 - 1),
            ("first_nodes", 1, None),
            ("patience_evals", 1, None),
        ):
            v = getattr(self, what)
            if v is not None:
                keep(what, c.check_int(v, f"{what} (None or an integer)", minimum=low, maximum=high))
        if self.patience_rounds > 2**31 - 1:  # the checkpoint's counters
            raise InvalidParameterError(f"patience_rounds must be <= 2**31 - 1, got {self.patience_rounds}")
        if self.max_evals > _MAX_EVALS:
            raise InvalidParameterError(f"max_evals must be <= {_MAX_EVALS} (int32 counters), got {self.max_evals}")
        if self.max_nodes > MAX_COUNT:
            raise InvalidParameterError(f"max_nodes must be <= 2**53, got {self.max_nodes}")
        c.check_choice(self.polish, "polish", ("none", "lbfgs", "adam", "newton"))
        c.check_choice(self.polish_gradient, "polish_gradient", ("autodiff", "differences"))
        keep("predict", c.check_bool(self.predict, "predict"))
        for what in ("sigma0", "eta_sigma", "eta_B", "min_separation", "cover_radius", "connect_radius", "edge_step"):
            keep(what, c.check_float(getattr(self, what), what, positive=True, float32=True))
        keep("noise_std", c.check_float(self.noise_std, "noise_std", minimum=0.0, float32=True))
        tc = c.check_float(self.target_coverage, "target_coverage", positive=True, maximum=1.0)
        keep("target_coverage", tc)
        for what in ("node_sigma0", "max_cost", "time_budget_s", "connect_max_length"):
            v = getattr(self, what)
            if v is not None:
                keep(
                    what, c.check_float(v, f"{what} (None or a number)", positive=True, float32=what != "time_budget_s")
                )

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> GrowSettings:
        """Measured settings for a kind of machine, with overrides.

        ``"gpu"``: the class defaults (the paper's population of 300, 16 solves
        a round, 3000 evaluations of search, then the polish). ``"cpu"``:
        sized for a laptop CPU (8 solves a round, population 48, 600
        evaluations of search, then the polish), what ``trm build`` uses on
        a CPU.

        Args:
          name: ``"cpu"`` or ``"gpu"``.
          **overrides: any other field.

        Returns:
          The settings.
        """
        presets = {
            "gpu": {},
            "cpu": dict(problems_per_round=8, popsize=48, max_evals=2520, patience_evals=300, patience_rounds=5),
        }
        if not isinstance(name, str) or name not in presets:
            raise InvalidParameterError(f"unknown preset {name!r}: use one of {sorted(presets)}")
        return cls(**(presets[name] | overrides))

    def fingerprint(self) -> str:
        """Hash of the settings that shape the grown nodes (not the stop rules, not the edges): resume checks it."""
        d = {k: v for k, v in dataclasses.asdict(self).items() if k not in _STOP_FIELDS + _EDGE_FIELDS}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class GrowStats:
    """What a build did.

    Attributes:
      rounds: rounds run in all (resumed ones included).
      nodes: nodes in the map.
      coverage: fraction of probe points within ``cover_radius * d`` of a node.
      success_rate: new nodes per solve over all rounds.
      solves: NGIK solves run; evals: their evaluations.
      edges: edges added by the connection step.
      wall_s: wall time of this call (s); solve_s, connect_s: of which solving / connecting.
      nonfinite: evaluations whose cost was NaN or infinite (a user's term, a
        degenerate direction...); they rank last, never become a node, and the
        solves go on.
      stop_reason: ``"covered"``, ``"max_nodes"``, ``"max_rounds"``,
        ``"no_growth"``, ``"time_budget"`` or ``"interrupted"`` (Ctrl-C or
        SIGTERM; see :class:`GrowInterrupted`).
      history: per round: ``{"round", "nodes", "added", "coverage", "time_s", "evals", "nonfinite"}``.
    """

    rounds: int = 0
    nodes: int = 0
    coverage: float = 0.0
    success_rate: float = 0.0
    solves: int = 0
    evals: int = 0
    nonfinite: int = 0
    edges: int = 0
    wall_s: float = 0.0
    solve_s: float = 0.0
    connect_s: float = 0.0
    stop_reason: str = ""
    history: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The statistics as a JSON-able dict."""
        return dataclasses.asdict(self)


# --------------------------------------------------------------------------- #
# The grower.
# --------------------------------------------------------------------------- #


class Grower:
    """A map spec and grow settings bound into compiled functions.

    Keep the grower to grow several times (seeds, resumed builds): it holds
    the compiled solver, the task evaluation and the edge checker.

    Args:
      spec: the :class:`MapSpec`.
      settings: the :class:`GrowSettings` (default ones when None).
      devices: where each round's batched solve and the edge checks run:
        ``"auto"`` (all devices), a count, a list of devices or a mesh (see
        :mod:`ngik_jax.sharding`). The map does not depend on it: the same
        seed gives the same map on 1 or N devices, and a checkpoint written
        on one resumes on the other. Keep ``problems_per_round`` a multiple
        of the device count (a batch is padded up to one).
    """

    def __init__(self, spec: MapSpec, settings: GrowSettings | None = None, *, devices: Any = "auto"):
        if not isinstance(spec, MapSpec):
            raise InvalidParameterError(f"spec must be a MapSpec, got {type(spec).__name__}")
        settings = GrowSettings() if settings is None else settings
        if not isinstance(settings, GrowSettings):
            raise InvalidParameterError(f"settings must be GrowSettings, got {type(settings).__name__}")
        self.spec, self.settings = spec, settings
        if settings.popsize > settings.max_evals:
            raise InvalidParameterError(
                f"max_evals ({settings.max_evals}) must allow one generation of the "
                f"population (popsize {settings.popsize})"
            )
        robot, s = spec.robot, settings
        m = spec.task_dim
        self.k = m if s.k is None else s.k
        self.k_repel = m * (m + 1) if s.k_repel is None else s.k_repel
        if self.k + self.k_repel > MAX_NEIGHBOURS:
            raise InvalidParameterError(
                f"k + k_repel = {self.k + self.k_repel} neighbour slots (task dimension {m}) "
                f"exceed {MAX_NEIGHBOURS}: set k and k_repel in the GrowSettings"
            )
        build = map_building_term(
            spec.task,
            k=self.k,
            k_repel=self.k_repel,
            n_motors=robot.n_motors,
            spacing=spec.spacing,
            smoothness=spec.smoothness,
            lower=spec.lower,
            upper=spec.upper,
            weight=spec.build_weight,
        )
        self.cost = spec.cost + compose({BUILD_TERM: build})
        opt = make_optimizer("xnes", robot.n_motors, popsize=s.popsize)
        f32 = jnp.float32
        oparams = opt.default_params()._replace(sigma0=f32(s.sigma0), eta_sigma=f32(s.eta_sigma), eta_B=f32(s.eta_B))
        node_sigma0 = s.sigma0 if s.node_sigma0 is None else s.node_sigma0
        self._oparams = {"first": oparams, "node": oparams._replace(sigma0=f32(node_sigma0))}
        self.solver = Solver(
            robot,
            self.cost,
            opt,
            optimizer_params=oparams,
            max_evals=s.max_evals,
            patience_evals=s.patience_evals,
            noise_std=s.noise_std,
            devices=devices,
            polish=s.polish,
            polish_steps=s.polish_steps,
            polish_gradient=s.polish_gradient,
        )
        # a round is one batch of problems_per_round solves: refuse one that cannot fit, before compiling
        self.solver.check_batch_memory(
            s.problems_per_round, f"a round of problems_per_round={s.problems_per_round} solves (popsize {s.popsize})"
        )
        self.devices = self.solver.placement.mesh
        self.world = default_world(robot) if spec.world is None else spec.world
        task = spec.task
        self._task = jax.jit(jax.vmap(lambda q, w: task(forward(robot, q, w, contacts=False), q, w), in_axes=(0, None)))
        self.probes = probe_points(spec.lower, spec.upper, spec.spacing)
        self._shared: dict[str, Any] = {}  # the edge checker and the frontier cache, shared with with_stops() copies
        P = s.problems_per_round
        tile = lambda x: np.broadcast_to(np.asarray(x), (P,) + np.shape(x))
        self._fixed = (
            jax.tree_util.tree_map(tile, self.world),
            {n: jax.tree_util.tree_map(tile, p) for n, p in spec.cost.params.items()},
            jax.tree_util.tree_map(tile, self.cost.weights),
        )

    def with_stops(self, **stops: Any) -> Grower:
        """A grower sharing this one's compiled functions, with other stop rules.

        Args:
          **stops: new values of ``target_coverage``, ``max_nodes``,
            ``max_rounds``, ``patience_rounds`` or ``time_budget_s``.

        Returns:
          The new :class:`Grower` (a resumed build may use it: stop rules are
          not part of the checkpoint's fingerprint).
        """
        bad = sorted(set(stops) - set(_STOP_FIELDS))
        if bad:
            raise InvalidParameterError(f"only the stop rules {list(_STOP_FIELDS)} can be changed, not {bad}")
        other = copy.copy(self)
        other.settings = dataclasses.replace(self.settings, **stops)
        return other

    @property
    def checker(self) -> EdgeChecker:
        """The edge checker of the map's hard terms (built on first use)."""
        if "checker" not in self._shared:
            has_hard = bool(self.spec.cost.hard_names)
            self._shared["checker"] = EdgeChecker(
                self.spec.robot,
                self.spec.cost if has_hard else None,
                max_step=self.settings.edge_step,
                check_pairs=self.spec.check_pairs or not has_hard,
                world=self.world,
                devices=self.devices,
            )
        return self._shared["checker"]

    def connect(self, roadmap: Roadmap, edge_ok: Any = None, *, k: int | None = None) -> int:
        """Join the map's nodes to their task-space neighbours (see the Edges settings).

        Args:
          roadmap: the roadmap holding the map.
          edge_ok: ``edge_ok(qa (E, n), qb (E, n)) -> bool (E,)``; default the
            grower's :attr:`checker` in the map's world.
          k: neighbours tried per node; default ``connect_k``.

        Returns:
          The number of edges added.
        """
        s, name = self.settings, self.spec.name
        if not isinstance(roadmap, Roadmap):
            raise InvalidParameterError(f"roadmap must be a roadmap.Roadmap, got {type(roadmap).__name__}")
        if edge_ok is not None and not callable(edge_ok):
            raise InvalidParameterError(
                f"edge_ok must be a function (qa, qb) -> bool array, got {type(edge_ok).__name__}"
            )
        k = s.connect_k if k is None else checks.check_int(k, "k", minimum=0)
        if k == 0 or len(roadmap.nodes_in_map(name)) < 2:
            return 0
        if edge_ok is None:
            edge_ok, _ = self.checker.for_world(self.world)
        return roadmap.connect_task_neighbours(
            k, edge_ok, name, radius=s.connect_radius * self.spec.spacing, max_length=s.connect_max_length
        )

    # ----------------------------------------------------------------- rounds
    def task_points(self, Q: Any) -> np.ndarray:
        """Task vectors (P, m) of postures (P, n_motors) in the map's world (P = problems_per_round reuses the compile)."""
        Q = self.spec.robot.check_posture(Q)
        if Q.ndim != 2:
            raise ShapeError(f"Q must have shape (P, {self.spec.robot.n_motors}), got {Q.shape}")
        return np.asarray(self._task(jnp.asarray(Q, jnp.float32), self.world), np.float64)

    def coverage(self, roadmap: Roadmap) -> float:
        """Fraction of the probe points within ``cover_radius * d`` of a node of the map."""
        if not isinstance(roadmap, Roadmap):
            raise InvalidParameterError(f"roadmap must be a roadmap.Roadmap, got {type(roadmap).__name__}")
        T = roadmap.tasks(self.spec.name)
        if len(T) == 0:
            return 0.0
        r = self.settings.cover_radius * self.spec.spacing
        d, _ = cKDTree(T).query(self.probes, k=1, distance_upper_bound=r * (1 + 1e-9))
        return float(np.mean(np.isfinite(d)))

    def _problems(self, roadmap: Roadmap, seed: int, rnd: int) -> tuple[np.ndarray, Problem, np.ndarray]:
        """Start postures (P, n), the batched problems, and the start node ids (P,) (-1: none)."""
        spec, P, k = self.spec, self.settings.problems_per_round, self.k
        slots = k + self.k_repel
        ids = roadmap.nodes_in_map(spec.name)
        m = spec.task_dim
        n = spec.robot.n_motors
        T_nb, real = np.zeros((P, slots, m)), np.zeros((P, slots))
        Q_nb, smooth = np.zeros((P, k, n)), np.zeros((P, k))
        if len(ids) == 0:
            starts = np.full(P, -1, np.int64)
            Q0 = np.tile(spec.start, (P, 1))
            Q_nb[:, 0], smooth[:, 0] = Q0, 1.0  # no neighbours yet: smooth towards the start posture
        else:
            rng = np.random.default_rng([seed, rnd])
            front = ids[self._frontier(roadmap)]
            pool = front if len(front) else ids  # none left: the stop rules end the build soon
            starts = select_starts(pool, roadmap.successes[pool], roadmap.trials[pool], P, rng)
            Q_all = roadmap.postures
            Q0 = Q_all[starts]
            task_of = lambda i: roadmap.graph.nodes[int(i)]["t"]
            T_start = np.asarray([task_of(i) for i in starts])
            nb, _ = roadmap.nearest_task(T_start, slots, map=spec.name)
            T_nb[:, : nb.shape[1]] = np.asarray([task_of(i) for i in nb.ravel()]).reshape(P, -1, m)
            real[:, : nb.shape[1]] = 1.0
            kk = min(k, nb.shape[1])
            Q_nb[:, :kk], smooth[:, :kk] = Q_all[nb[:, :kk]], 1.0
            if self.settings.predict:
                first = np.arange(slots) < k
                target = lattice_targets(
                    T_start, T_nb, real * first, real * ~first, spec.lower, spec.upper, spec.spacing
                )
                Q_slots = np.zeros((P, slots, n))
                Q_slots[:, : nb.shape[1]] = Q_all[nb]
                Q0 = extrapolate_postures(
                    Q0,
                    T_start,
                    Q_slots,
                    T_nb,
                    real,
                    target,
                    spec.spacing,
                    lower=spec.robot.lower,
                    upper=spec.robot.upper,
                )
        first = (np.arange(slots) < k)[None]
        # the term's box lies a little inside the map's: a converged solve whose optimum is pulled
        # outside (towards home) stops just inside the bounds, not just beyond them
        inset = np.minimum(_BOX_INSET * spec.spacing, 0.25 * (spec.upper - spec.lower))
        build = [
            map_building_params(
                T_nb[i],
                real[i] * first[0],
                real[i] * ~first[0],
                Q0[i],
                spec.spacing,
                spec.smoothness,
                spec.lower + inset,
                spec.upper - inset,
                q_neighbours=Q_nb[i],
                smooth=smooth[i],
            )
            for i in range(P)
        ]
        build = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *build)
        world, params, weights = self._fixed
        return Q0, Problem(world, {**params, BUILD_TERM: build}, weights), starts

    def _frontier(self, roadmap: Roadmap) -> np.ndarray:
        """(N,) bool over the map's nodes: which have room for a new neighbour
        (:func:`~roadmap.predict.free_spots`). Nodes only ever lose their room
        as the map grows, so each round tests only the new nodes and the
        frontier nodes near them; the result is the same as testing all."""
        spec, s = self.spec, self.settings
        T = roadmap.tasks(spec.name)
        ref, seen, flags = self._shared.get("frontier", (None, 0, np.zeros(0, bool)))
        if ref is None or ref() is not roadmap or seen > len(T):
            seen, flags = 0, np.zeros(0, bool)
        if seen == len(T):
            return flags
        flags = np.concatenate([flags, np.ones(len(T) - seen, bool)])
        near = np.arange(seen, len(T))
        if seen:
            hits = cKDTree(T[:seen]).query_ball_point(T[seen:], r=2.0 * spec.spacing)
            near = np.union1d(near, np.fromiter((j for h in hits for j in h), np.int64))
        near = near[flags[near]]
        flags[near] = free_spots(T, spec.lower, spec.upper, spec.spacing, s.min_separation, queries=near)
        self._shared["frontier"] = (weakref.ref(roadmap), len(T), flags)
        return flags

    def _accept(self, roadmap: Roadmap, res, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the round's results that become nodes (lowest cost first), and every result's cost h."""
        spec, s = self.spec, self.settings
        cost = np.asarray(res.cost, np.float64) - np.asarray(res.terms[BUILD_TERM], np.float64)
        ok = np.asarray(res.feasible, bool) & np.all(np.isfinite(T), axis=1) & np.isfinite(cost)
        ok &= np.all((T >= spec.lower) & (T <= spec.upper), axis=1)
        if s.max_cost is not None:
            ok &= cost <= s.max_cost
        sep = s.min_separation * spec.spacing
        first = len(roadmap.nodes_in_map(spec.name)) == 0
        if not first and ok.any():
            _, d = roadmap.nearest_task(T[ok], 1, map=spec.name)
            ok[np.nonzero(ok)[0][d[:, 0] < sep]] = False
        kept: list[int] = []
        for i in np.nonzero(ok)[0][np.argsort(cost[ok], kind="stable")]:
            if all(np.linalg.norm(T[i] - T[j]) >= sep for j in kept):
                kept.append(int(i))
        if first and s.first_nodes is not None:
            kept = kept[: s.first_nodes]
        return np.asarray(kept, np.int64), cost

    def step(self, roadmap: Roadmap, seed: int, rnd: int) -> tuple[int, int]:
        """Run round ``rnd``: one batched solve, accepted results added as nodes.

        Returns:
          ``(added, evals)``.
        """
        if not isinstance(roadmap, Roadmap):
            raise InvalidParameterError(f"roadmap must be a roadmap.Roadmap, got {type(roadmap).__name__}")
        seed, rnd = checks.check_seed(seed), checks.check_int(rnd, "rnd", minimum=0, maximum=2**31 - 1)
        self._register(roadmap)
        added, evals, _ = self._apply(roadmap, self._solve_round(roadmap, seed, rnd))
        return added, evals

    def _solve_round(self, roadmap: Roadmap, seed: int, rnd: int):
        """The round's solves (the roadmap is only read): what :meth:`_apply` needs."""
        P = self.settings.problems_per_round
        Q0, problems, starts = self._problems(roadmap, seed, rnd)
        base = jax.random.fold_in(jax.random.key(int(seed)), rnd)
        keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(P))
        oparams = self._oparams["first" if np.all(starts < 0) else "node"]
        res = self.solver.solve_batch(Q0, keys=keys, problems=problems, optimizer_params=oparams)
        T = self.task_points(res.q)
        kept, cost = self._accept(roadmap, res, T)
        return res, T, kept, cost, starts

    def _apply(self, roadmap: Roadmap, solved) -> tuple[int, int, int]:
        """Add a solved round's accepted results to the roadmap: ``(added, evals, nonfinite)``."""
        res, T, kept, cost, starts = solved
        room = self.settings.max_nodes - len(roadmap.nodes_in_map(self.spec.name))
        kept = kept[: max(room, 0)]
        if len(kept):
            roadmap.add_nodes(res.q[kept].astype(np.float64), T[kept], cost[kept], map=self.spec.name)
        won = set(kept.tolist())
        for i, node in enumerate(starts.tolist()):
            if node >= 0:
                roadmap.record_trial(node, i in won)
        return len(kept), int(np.sum(res.n_evals)), int(np.sum(res.n_nonfinite))

    # ------------------------------------------------------------------ grow
    def new_roadmap(self) -> Roadmap:
        """An empty roadmap for the spec's robot, with the map registered."""
        r = self.spec.robot
        rm = Roadmap(r.motor_names, model_name=r.name, model_hash=r.model_hash)
        self._register(rm)
        return rm

    def _register(self, rm: Roadmap) -> None:
        if self.spec.name not in rm.map_names:
            rm.add_map(self.spec.name, task_dim=self.spec.task_dim, spacing=self.spec.spacing, **self.spec.describe())
        elif rm.task_dim(self.spec.name) != self.spec.task_dim:
            raise InvalidParameterError(f"map {self.spec.name!r} of the roadmap has another task dimension")

    def grow(
        self,
        *,
        seed: int = 0,
        progress: bool | Callable[[dict[str, Any]], Any] = False,
        checkpoint: str | os.PathLike | None = None,
        resume: bool = False,
        roadmap: Roadmap | None = None,
    ) -> tuple[Roadmap, GrowStats]:
        """Grow the map until a stop rule holds, then connect its nodes.

        Args:
          seed: the build's seed (same seed, same map).
          progress: True: show a tqdm bar (nodes, coverage, success rate);
            False: nothing; a function: ``progress(row)`` called after every
            round (once the checkpoint holds it) with that round's
            :attr:`GrowStats.history` row (a copy) plus ``"success_rate"``
            (so far), ``"max_nodes"`` and ``"initial_nodes"`` (the map's
            nodes before this call's first round).
          checkpoint: file written atomically after every round (the roadmap,
            the round index, the statistics); None: no checkpoint. On several
            hosts only process 0 writes it (put it on a shared file system
            for every process to resume from it).
          resume: continue from ``checkpoint`` if it exists (same spec name,
            seed and map-shaping settings required; the stop rules may change).
          roadmap: grow into this roadmap (other maps are kept); default a new
            one. Ignored when resuming: the checkpoint holds the roadmap.

        Returns:
          ``(roadmap, stats)``.

        Interrupting (Ctrl-C / SIGINT, or SIGTERM when no other handler is
        installed) loses at most the round in flight: the checkpoint keeps the
        last completed round, and :class:`GrowInterrupted` (a
        ``KeyboardInterrupt``) is raised carrying the roadmap of the completed
        rounds and the statistics (``stop_reason == "interrupted"``).

        Raises:
          InvalidParameterError: a checkpoint from another build.
          RoadmapFileError: an unreadable, corrupt or foreign checkpoint.
          GrowInterrupted: on Ctrl-C or SIGTERM, after the checkpoint was saved.
        """
        t_start = time.perf_counter()
        seed = checks.check_seed(seed)
        if not (callable(progress) or isinstance(progress, bool | np.bool_)):
            raise InvalidParameterError(
                f"progress must be True, False or a function of a round's statistics, got {progress!r}"
            )
        checks.check_bool(resume, "resume")
        if checkpoint is not None and not isinstance(checkpoint, str | os.PathLike):
            raise InvalidParameterError(f"checkpoint must be a path or None, got {type(checkpoint).__name__}")
        if roadmap is not None and not isinstance(roadmap, Roadmap):
            raise InvalidParameterError(f"roadmap must be a roadmap.Roadmap or None, got {type(roadmap).__name__}")
        spec = self.spec
        mine = checkpoint if jax.process_index() == 0 else None  # process 0 writes it: a second build is refused
        with _Signals() as signals, output_lock(mine, what="checkpoint"):
            rm, rnd, idle, stats = self._start(seed, checkpoint, resume, roadmap)
            try:
                self._rounds(rm, seed, rnd, idle, stats, checkpoint, progress, signals, t_start)
                t0 = time.perf_counter()
                stats.edges = self.connect(rm)
                stats.connect_s = time.perf_counter() - t0
            except KeyboardInterrupt as exc:
                if isinstance(exc, GrowInterrupted):
                    raise
                stats.stop_reason = "interrupted"
                stats.nodes = len(rm.nodes_in_map(spec.name))
                stats.wall_s = time.perf_counter() - t_start
                raise GrowInterrupted(rm, stats, checkpoint, signals.received or "SIGINT") from None
        stats.wall_s = time.perf_counter() - t_start
        return rm, stats

    def _rounds(
        self,
        rm: Roadmap,
        seed: int,
        rnd: int,
        idle: int,
        stats: GrowStats,
        checkpoint,
        progress: bool | Callable[[dict[str, Any]], Any],
        signals: _Signals,
        t_start: float,
    ) -> None:
        """The growth loop. A round's solves may be interrupted (the round is
        lost); adding its nodes, updating the statistics and writing the
        checkpoint are not: a signal arriving then is raised once they are done,
        so the roadmap and the checkpoint always hold whole rounds."""
        s, spec = self.settings, self.spec
        initial = len(rm.nodes_in_map(spec.name))
        report, close = _progress(progress, s.max_nodes, initial, spec.name)
        try:
            while True:
                stats.nodes, stats.coverage = len(rm.nodes_in_map(spec.name)), self.coverage(rm)
                reason = self._stop(stats, rnd, idle, time.perf_counter() - t_start)
                if reason:
                    stats.stop_reason = reason
                    return
                t0 = time.perf_counter()
                solved = self._solve_round(rm, seed, rnd)
                with signals.deferred():
                    added, evals, bad = self._apply(rm, solved)
                    dt = time.perf_counter() - t0
                    rnd, idle = rnd + 1, 0 if added else idle + 1
                    stats.rounds, stats.solves = rnd, stats.solves + s.problems_per_round
                    stats.evals, stats.nonfinite = stats.evals + evals, stats.nonfinite + bad
                    stats.solve_s += dt
                    stats.history.append(
                        {
                            "round": rnd,
                            "nodes": len(rm.nodes_in_map(spec.name)),
                            "added": added,
                            "coverage": self.coverage(rm),
                            "time_s": dt,
                            "evals": evals,
                            "nonfinite": bad,
                        }
                    )
                    stats.success_rate = sum(h["added"] for h in stats.history) / max(stats.solves, 1)
                    if checkpoint is not None:
                        self._save(checkpoint, rm, seed, rnd, idle, stats)
                if report is not None:
                    row = dict(stats.history[-1], success_rate=stats.success_rate)
                    report(row | {"max_nodes": s.max_nodes, "initial_nodes": initial})
        finally:
            close()

    def _stop(self, stats: GrowStats, rnd: int, idle: int, elapsed: float) -> str:
        s = self.settings
        if stats.nodes and stats.coverage >= s.target_coverage:
            return "covered"
        if stats.nodes >= s.max_nodes:
            return "max_nodes"
        if s.max_rounds is not None and rnd >= s.max_rounds:
            return "max_rounds"
        if idle >= s.patience_rounds:
            return "no_growth"
        if s.time_budget_s is not None and elapsed >= s.time_budget_s:
            return "time_budget"
        return ""

    # ------------------------------------------------------------ checkpoints
    def _start(self, seed, checkpoint, resume, roadmap):
        if resume and checkpoint is not None and os.path.exists(checkpoint):
            st = load_checkpoint(checkpoint)
            where = f"checkpoint {os.fspath(checkpoint)!r}"
            missing = [k for k in _CHECKPOINT_KEYS if k not in st]
            if missing:
                raise RoadmapFileError(f"{where} is not a grower checkpoint: it has no {', '.join(missing)}")
            want = {
                "grower.map": self.spec.name,
                "grower.seed": int(seed),
                "grower.fingerprint": self.settings.fingerprint(),
            }
            for key, value in want.items():
                if st.get(key) != value:
                    raise InvalidParameterError(
                        f"{where} is from another build: {key} is {st.get(key)!r}, this build has {value!r}"
                    )
            rm = roadmap_from_state(
                {k[len("roadmap.") :]: v for k, v in st.items() if k.startswith("roadmap.")},
                source=os.fspath(checkpoint),
            )
            r = self.spec.robot
            check_model(rm.meta, model_name=r.name, model_hash=r.model_hash, motor_names=r.motor_names, context=where)
            if self.spec.name not in rm.map_names:
                raise RoadmapFileError(f"{where} holds no map {self.spec.name!r}")
            self._check_same_map(rm, where)
            stats, rnd, idle = _checkpoint_stats(st, where)
            stats.edges = stats.connect_s = 0
            return rm, rnd, idle, stats
        rm = self.new_roadmap() if roadmap is None else roadmap
        self._register(rm)
        return rm, 0, 0, GrowStats()

    def _check_same_map(self, rm: Roadmap, where: str) -> None:
        """Refuse a checkpoint whose map was grown with other map arguments
        (task dimension, spacing, box, cost): the settings' fingerprint covers
        the rest."""
        name = self.spec.name
        if rm.task_dim(name) != self.spec.task_dim:
            raise RoadmapFileError(
                f"{where}: map {name!r} has task dimension {rm.task_dim(name)}, this build's has {self.spec.task_dim}"
            )
        probe = Roadmap(rm.meta.motor_names)
        probe.add_map(name, task_dim=self.spec.task_dim, spacing=self.spec.spacing, **self.spec.describe())
        old, new = rm.meta.maps[name], probe.meta.maps[name]
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if diff:
            shown = ", ".join(f"{k} {old.get(k)!r} (now {new.get(k)!r})" for k in diff[:2] if k != "cost")
            raise InvalidParameterError(
                f"{where} was grown with other map arguments "
                f"({shown or 'another cost'}); use the same ones or start afresh"
            )

    def _save(self, path, rm: Roadmap, seed: int, rnd: int, idle: int, stats: GrowStats) -> None:
        if jax.process_index() != 0:
            return  # several hosts (jax.distributed): every process holds the same map; process 0 writes it
        state: dict[str, Any] = {f"roadmap.{k}": v for k, v in roadmap_to_state(rm).items()}
        state.update(
            {
                "grower.map": self.spec.name,
                "grower.seed": int(seed),
                "grower.round": int(rnd),
                "grower.idle": int(idle),
                "grower.fingerprint": self.settings.fingerprint(),
                "grower.stats": stats.to_json(),
            }
        )
        save_checkpoint(path, state)


_CHECKPOINT_KEYS = ("grower.map", "grower.seed", "grower.round", "grower.idle", "grower.fingerprint", "grower.stats")


def _checkpoint_stats(st: dict[str, Any], where: str) -> tuple[GrowStats, int, int]:
    """The statistics, round and idle count of a checkpoint, validated
    (:func:`roadmap.io.check_counter` and :func:`roadmap.io.check_json_record`)."""
    rnd = check_counter(st["grower.round"], "round", where)
    idle = check_counter(st["grower.idle"], "idle count", where)
    row = {"round": 0, "nodes": 0, "added": 0, "coverage": 0.0, "time_s": 0.0, "evals": 0, "nonfinite": 0}
    template = {**GrowStats().to_json(), "history": [row]}  # newer fields are dropped
    stats = GrowStats(**check_json_record(st["grower.stats"], template, "statistics", where))
    if stats.rounds != rnd or len(stats.history) != rnd or idle > rnd:
        raise RoadmapFileError(
            f"{where} is inconsistent: round {rnd} but statistics of {stats.rounds} rounds "
            f"({len(stats.history)} in the history), idle count {idle}"
        )
    return stats, rnd, idle


class GrowInterrupted(KeyboardInterrupt):
    """A build stopped by Ctrl-C (SIGINT) or SIGTERM; the completed rounds are kept.

    A ``KeyboardInterrupt``, so code that does not know it stops as on any
    Ctrl-C. When it is raised, the checkpoint (if the build has one) already
    holds the last completed round: ``grow(..., resume=True)`` continues from
    there to the map an uninterrupted build gives.

    Attributes:
      roadmap: the roadmap after the last completed round (with the edges made
        so far if the signal came while connecting the nodes).
      stats: the build's :class:`GrowStats`, ``stop_reason == "interrupted"``.
      checkpoint: the checkpoint path, or None.
      signal: ``"SIGINT"`` or ``"SIGTERM"``.
    """

    def __init__(self, roadmap: Roadmap, stats: GrowStats, checkpoint, signal_name: str):
        self.roadmap, self.stats, self.signal = roadmap, stats, signal_name
        self.checkpoint = None if checkpoint is None else os.fspath(checkpoint)
        where = f"; checkpoint {self.checkpoint!r} holds them" if self.checkpoint else ""
        super().__init__(
            f"map build interrupted by {signal_name} after {stats.rounds} completed "
            f"round(s), {stats.nodes} node(s){where}"
        )

    def __reduce__(self):
        return (KeyboardInterrupt, (str(self),))


class _Signals:
    """SIGINT and SIGTERM during a build: raised as KeyboardInterrupt, except
    inside :meth:`deferred`, where they are held until the block ends.

    Handlers are installed only in the main thread and only over the default
    ones (a handler the application installed is left alone); they are
    restored on exit.
    """

    def __init__(self) -> None:
        self.received = ""
        self._deferring = False
        self._pending: str = ""
        self._old: dict[int, Any] = {}

    def __enter__(self) -> Self:
        if threading.current_thread() is not threading.main_thread():
            return self
        defaults = {signal.SIGINT: signal.default_int_handler}
        if hasattr(signal, "SIGTERM"):
            defaults[signal.SIGTERM] = signal.SIG_DFL
        for sig, default in defaults.items():
            if signal.getsignal(sig) is default:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _handle(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        self.received = self.received or name
        if self._deferring:
            self._pending = self._pending or name
            return
        raise KeyboardInterrupt(name)

    @contextmanager
    def deferred(self):
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False
        if self._pending:
            name, self._pending = self._pending, ""
            raise KeyboardInterrupt(name)


def _progress(progress, total: int, initial: int, name: str):
    """The per-round report function of ``grow(progress=...)`` (None: none) and its closer."""
    if callable(progress):
        return progress, lambda: None
    if not progress:
        return None, lambda: None
    from tqdm.auto import tqdm

    bar = tqdm(total=total, initial=initial, desc=f"map {name}", unit="node")

    def report(row: dict[str, Any]) -> None:
        bar.update(row["added"])
        bar.set_postfix(cov=f"{row['coverage']:.2f}", succ=f"{row['success_rate']:.2f}")

    return report, bar.close


def grow(
    spec: MapSpec,
    settings: GrowSettings | None = None,
    *,
    seed: int = 0,
    progress: bool | Callable[[dict[str, Any]], Any] = False,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    roadmap: Roadmap | None = None,
) -> tuple[Roadmap, GrowStats]:
    """Grow one map (see :class:`Grower` and :meth:`Grower.grow`).

    Args:
      spec: the :class:`MapSpec` (e.g. ``roadmap.maps.MAPS["reach"]()``).
      settings: the :class:`GrowSettings`.
      seed, progress, checkpoint, resume, roadmap: see :meth:`Grower.grow`.

    Returns:
      ``(roadmap, stats)``.

    Example:
      >>> from roadmap import maps                              # doctest: +SKIP
      >>> rm, stats = grow(maps.reach(), GrowSettings(max_nodes=50), seed=0, progress=True)  # doctest: +SKIP
    """
    return Grower(spec, settings).grow(
        seed=seed, progress=progress, checkpoint=checkpoint, resume=resume, roadmap=roadmap
    )
