"""How good a map is as a roadmap: are task-space neighbours posture neighbours?

A task-relevant roadmap exists to turn motion in task space into smooth joint
motion: two nodes a spacing apart in task space should hold postures a small
step apart, so that a path through task-space neighbours is a short, natural
motion. :func:`map_quality` measures that on a map of a roadmap:

- for every node, its nearest neighbour *in task space* and the joint-space
  distance to it (Euclidean over all motors, radians), and the largest
  single-motor change between the two;
- the same distances over random node pairs, so the neighbours' figures can be
  read against what unrelated postures give;
- the *smoothness index*: (neighbours' joint distance / random pairs' joint
  distance) / (neighbours' task distance / random pairs' task distance). It is
  1 when joint distances grow in proportion to task distances, and about the
  inverse of the task ratio (4 to 5 on a 2-D map of some 100 nodes) when the
  postures are unrelated to their places;
- the *affine index*: the smoothness index of the best affine map from task
  to joint space (least squares over the map's nodes) at the same task
  points. An affine map is as smooth as a map can be, yet it scores 1 only
  when it moves the joints alike per unit of every task direction: where a
  centimetre along one task axis turns the joints three times as far as one
  along the other, the nearest neighbours along the first make even the
  affine map score above 1. The smoothness index read against the affine
  index tells roughness from the task's own anisotropy;
- the correlation of task and joint distance over random pairs;
- the graph: the share of nodes joined by an edge to their task-space nearest
  neighbour, and the share of the map's edges that span more than 2.5 node
  spacings in task space (a mesh of local edges has none);
- the distance from the rest posture of the motors the map's terms leave free
  (``free_motors``, e.g. the idle arm of a one-hand map).

This module is pure NumPy and SciPy: it never imports jax.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from ngik_jax.errors import InvalidParameterError, ShapeError, UnknownNameError

from ..storing.graph import Roadmap

__all__ = [
    "LONG_EDGE_SPACINGS",
    "MapQuality",
    "PlanQuality",
    "map_plan_quality",
    "map_quality",
    "plan_quality",
    "plan_report",
    "spread_points",
    "task_frame_position",
    "task_mask",
]

LONG_EDGE_SPACINGS = 2.5
"""An edge spanning more than this many node spacings in task space is 'long'."""

_MAX_PAIRS = 20_000  # random node pairs sampled (all pairs when fewer)


@dataclass(frozen=True)
class MapQuality:
    """Figures of one map (see :func:`map_quality`).

    Attributes:
      map: the map's name.
      nodes: its node count.
      spacing: the map's nominal node spacing ``d`` (task units; NaN if unknown).
      coverage: fraction of a probe grid at spacing ``d`` over the map's
        task-space box lying within ``d`` of a node (NaN when the map has no
        recorded box).
      task_nn: median task distance between task-space nearest neighbours.
      joint_nn: median joint distance (rad, Euclidean over all motors) between
        task-space nearest neighbours; ``joint_nn_p90`` its 90th percentile.
      joint_random: median joint distance over random node pairs;
        ``task_random``: their median task distance.
      joint_ratio: ``joint_nn / joint_random`` (1: neighbours are as unrelated
        as random pairs).
      smoothness_index: ``joint_ratio / (task_nn / task_random)`` (1 ideal).
      affine_index: the smoothness index of the best affine map ``t -> A t +
        b`` (least squares over the nodes) at the same nodes and pairs: what
        the task's anisotropy alone gives on this node layout (NaN for fewer
        nodes than task dimensions + 2).
      correlation: Pearson correlation of task and joint distance over random
        pairs (1 ideal).
      max_motor_change_deg: median over nodes of the largest single-motor
        change (degrees) to the task-space nearest neighbour;
        ``max_motor_change_p90_deg`` its 90th percentile.
      nn_edge_share: share of nodes joined by an edge to their task-space
        nearest neighbour (NaN when the map has no edges).
      long_edge_share: share of the map's edges spanning more than
        :data:`LONG_EDGE_SPACINGS` spacings in task space (NaN without edges).
      edges: the map's edge count.
      free_motors: the motors counted as left free by the map's terms.
      free_from_rest: median over nodes of the Euclidean distance (rad) of the
        free motors from the rest posture (NaN when no free motors are named).
    """

    map: str
    nodes: int
    spacing: float
    coverage: float
    task_nn: float
    joint_nn: float
    joint_nn_p90: float
    task_random: float
    joint_random: float
    joint_ratio: float
    smoothness_index: float
    affine_index: float
    correlation: float
    max_motor_change_deg: float
    max_motor_change_p90_deg: float
    nn_edge_share: float
    long_edge_share: float
    edges: int
    free_motors: tuple[str, ...]
    free_from_rest: float

    def to_json(self) -> dict[str, Any]:
        """The figures as a JSON-able dict (NaN as None)."""
        out = asdict(self)
        out["free_motors"] = list(self.free_motors)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}

    def headline(self) -> str:
        """One line of the figures a user reads first."""
        parts = [
            f"smoothness index {self.smoothness_index:.2f} (1 ideal; an affine map of these nodes "
            f"{self.affine_index:.2f})",
            f"neighbours {self.joint_nn:.2f} rad apart (random pairs {self.joint_random:.2f})",
            f"largest motor step {self.max_motor_change_deg:.0f} deg",
        ]
        if math.isfinite(self.nn_edge_share):
            parts.append(f"{100 * self.nn_edge_share:.0f} % joined to their nearest neighbour")
            parts.append(f"{100 * self.long_edge_share:.0f} % long edges")
        if math.isfinite(self.free_from_rest):
            parts.append(f"free motors {self.free_from_rest:.2f} rad from rest")
        return "; ".join(parts)


def map_quality(
    roadmap: Roadmap,
    map: str,
    *,
    free_motors: Sequence[str] | None = None,
    rest: Any = None,
    seed: int = 0,
) -> MapQuality:
    """Measure how smoothly a map's postures follow its task space.

    Args:
      roadmap: the roadmap.
      map: the map's name.
      free_motors: names of the motors the map's terms leave free; default the
        map's recorded ``free_motors`` (the grower records those of its
        :class:`~roadmap.MapSpec`), else none.
      rest: (n,) rest posture the free motors should stay at; default the
        map's recorded ``rest`` posture (the grower records the robot's home).
      seed: seed of the random node pairs (figures are deterministic for it).

    Returns:
      A :class:`MapQuality`.

    Raises:
      UnknownNameError: unknown map or motor name.
      InvalidParameterError: a map with fewer than 3 nodes.
      ShapeError: a rest posture of the wrong size.

    Example:
      >>> rm = Roadmap(["j0", "j1"])
      >>> rm.add_map("line", task_dim=1, spacing=1.0)
      >>> _ = rm.add_nodes([[0.1 * i, 0.0] for i in range(6)], [[float(i)] for i in range(6)], [0.0] * 6)
      >>> q = map_quality(rm, "line")
      >>> round(q.joint_nn, 3), round(q.correlation, 3)
      (0.1, 1.0)
    """
    ids = roadmap.nodes_in_map(map)  # raises UnknownNameError for an unknown map
    desc = roadmap.meta.maps[map]
    n = len(ids)
    if n < 3:
        raise InvalidParameterError(f"map {map!r} has {n} node(s): its quality needs at least 3")
    Q = roadmap.postures[ids]
    T = roadmap.tasks[map]
    spacing = desc.get("spacing")
    d = float(spacing) if spacing else float("nan")

    # task-space nearest neighbours
    dist, nn = cKDTree(T).query(T, k=2)
    nn, task_nn = nn[:, 1], dist[:, 1]
    dq = Q[nn] - Q
    joint_nn = np.linalg.norm(dq, axis=1)
    step = np.degrees(np.max(np.abs(dq), axis=1))

    # random pairs (all of them for small maps)
    rng = np.random.default_rng(seed)
    if n * (n - 1) // 2 <= _MAX_PAIRS:
        a, b = np.triu_indices(n, 1)
    else:
        a = rng.integers(0, n, _MAX_PAIRS)
        b = (a + rng.integers(1, n, _MAX_PAIRS)) % n
    task_pairs = np.linalg.norm(T[a] - T[b], axis=1)
    joint_pairs = np.linalg.norm(Q[a] - Q[b], axis=1)
    task_random, joint_random = float(np.median(task_pairs)), float(np.median(joint_pairs))
    joint_ratio = _ratio(float(np.median(joint_nn)), joint_random)
    task_ratio = _ratio(float(np.median(task_nn)), task_random)
    corr = _correlation(task_pairs, joint_pairs)
    # the same index of the best affine map t -> A t + b over these nodes
    affine = float("nan")
    if n >= T.shape[1] + 2:
        X = np.hstack([T, np.ones((n, 1))])
        Qa = X @ np.linalg.lstsq(X, Q, rcond=None)[0]
        affine = _ratio(
            _ratio(
                float(np.median(np.linalg.norm(Qa[nn] - Qa, axis=1))),
                float(np.median(np.linalg.norm(Qa[a] - Qa[b], axis=1))),
            ),
            task_ratio,
        )

    # the graph of the map
    edges = _map_edges(roadmap, ids)
    if len(edges):
        index = {int(i): k for k, i in enumerate(ids.tolist())}
        joined = {(index[u], index[v]) for u, v in edges} | {(index[v], index[u]) for u, v in edges}
        nn_edge = float(np.mean([(k, int(nn[k])) in joined for k in range(n)]))
        span = np.linalg.norm(T[[index[u] for u, _ in edges]] - T[[index[v] for _, v in edges]], axis=1)
        long_edges = float(np.mean(span > LONG_EDGE_SPACINGS * d)) if math.isfinite(d) else float("nan")
    else:
        nn_edge = long_edges = float("nan")

    free, free_rest = _free_motors(roadmap, desc, Q, free_motors, rest)
    return MapQuality(
        map=map,
        nodes=n,
        spacing=d,
        coverage=_coverage(desc, T, d),
        task_nn=float(np.median(task_nn)),
        joint_nn=float(np.median(joint_nn)),
        joint_nn_p90=float(np.percentile(joint_nn, 90)),
        task_random=task_random,
        joint_random=joint_random,
        joint_ratio=joint_ratio,
        smoothness_index=_ratio(joint_ratio, task_ratio),
        affine_index=affine,
        correlation=corr,
        max_motor_change_deg=float(np.median(step)),
        max_motor_change_p90_deg=float(np.percentile(step, 90)),
        nn_edge_share=nn_edge,
        long_edge_share=long_edges,
        edges=len(edges),
        free_motors=free,
        free_from_rest=free_rest,
    )


def _ratio(x: float, y: float) -> float:
    return x / y if y > 0 and math.isfinite(x) else float("nan")


def _correlation(x: np.ndarray, y: np.ndarray) -> float:
    if len(x) < 2 or np.std(x) == 0 or np.std(y) == 0:
        return float("nan")
    return float(np.corrcoef(x, y)[0, 1])


def _map_edges(roadmap: Roadmap, ids: np.ndarray) -> list[tuple[int, int]]:
    """The edges with both ends in the map."""
    inside = set(ids.tolist())
    E = roadmap.edges
    return [(int(u), int(v)) for u, v in E.tolist() if u in inside and v in inside]


def _coverage(desc: dict[str, Any], T: np.ndarray, d: float) -> float:
    task = desc.get("task") or {}
    lo, hi = task.get("lower"), task.get("upper")
    if lo is None or hi is None or not math.isfinite(d) or d <= 0:
        return float("nan")
    from ..growing.grower import probe_points  # the grower's own coverage grid

    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    if lo.shape != (T.shape[1],) or hi.shape != lo.shape:
        return float("nan")
    probes = probe_points(lo, hi, d)
    dist, _ = cKDTree(T).query(probes, k=1, distance_upper_bound=d * (1 + 1e-9))
    return float(np.mean(np.isfinite(dist)))


def _free_motors(roadmap: Roadmap, desc: dict[str, Any], Q: np.ndarray, names: Any, rest: Any):
    names = desc.get("free_motors", []) if names is None else names
    if isinstance(names, str):
        names = [names]
    names = tuple(names)
    if not names:
        return (), float("nan")
    motors = roadmap.meta.motor_names
    unknown = [m for m in names if m not in motors]
    if unknown:
        raise UnknownNameError(f"unknown motor {unknown[0]!r} among the free motors (the roadmap has {len(motors)})")
    rest = desc.get("rest") if rest is None else rest
    if rest is None:
        raise InvalidParameterError("free motors were named but no rest posture: pass rest=")
    rest = np.asarray(rest, np.float64)
    if rest.shape != (len(motors),):
        raise ShapeError(f"rest posture must have shape ({len(motors)},), got {rest.shape}")
    idx = [motors.index(m) for m in names]
    return names, float(np.median(np.linalg.norm(Q[:, idx] - rest[idx], axis=1)))


@dataclass(frozen=True)
class PlanQuality:
    """Figures of a plan (see :func:`plan_quality`).

    Attributes:
      nodes: roadmap nodes the plan passes through.
      joint_length: joint-space length of the waypoint path (rad).
      max_motor_step_deg: the largest single-motor change between consecutive
        waypoints (degrees).
      path_ratio: length of the tracked point's path along the dense motion
        over the straight line between its ends (1 ideal; NaN without points).
    """

    nodes: int
    joint_length: float
    max_motor_step_deg: float
    path_ratio: float

    def headline(self) -> str:
        """One line of the figures."""
        ratio = "" if not math.isfinite(self.path_ratio) else f", path {self.path_ratio:.2f} x the straight line"
        return f"{self.nodes} nodes, largest motor step between waypoints {self.max_motor_step_deg:.1f} deg{ratio}"


def plan_quality(plan: Any, points: Any = None) -> PlanQuality:
    """Measure whether a plan is a short natural motion.

    Args:
      plan: a :class:`~roadmap.Plan`.
      points: (D, k) positions of a tracked point (e.g. the hand, in metres)
        at the plan's dense postures ``plan.path``, or None.

    Returns:
      A :class:`PlanQuality`.

    Raises:
      ShapeError: ``points`` not one row per dense posture.

    Example:
      >>> from types import SimpleNamespace
      >>> wp = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.2]])
      >>> plan = SimpleNamespace(nodes=(3, 4), waypoints=wp, path=wp)
      >>> q = plan_quality(plan, points=wp)
      >>> round(q.max_motor_step_deg, 2), round(q.path_ratio, 3)
      (11.46, 1.342)
    """
    W = np.asarray(plan.waypoints, np.float64)
    steps = np.abs(np.diff(W, axis=0))
    step = float(np.degrees(steps.max())) if steps.size else 0.0
    length = float(np.linalg.norm(np.diff(W, axis=0), axis=1).sum())
    ratio = float("nan")
    if points is not None:
        P = np.asarray(points, np.float64)
        if P.ndim != 2 or len(P) != len(plan.path):
            raise ShapeError(f"points must have one row per dense posture ({len(plan.path)}), got shape {P.shape}")
        straight = float(np.linalg.norm(P[-1] - P[0]))
        travelled = float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
        ratio = travelled / straight if straight > 0 else float("nan")
    return PlanQuality(nodes=len(plan.nodes), joint_length=length, max_motor_step_deg=step, path_ratio=ratio)


def task_frame_position(robot: Any, desc: Mapping[str, Any], q: Any) -> np.ndarray | None:
    """World position (3,) of a map's task frame at posture ``q`` (host MuJoCo), where
    the map's task is a world-frame position (``desc["task"]``: kind
    ``"position"``, no ``relative_to``); None for any other task.

    Args:
      robot: the map's robot.
      desc: the map's description (``roadmap.meta.maps[name]``).
      q: (n,) the posture.
    """
    task = desc.get("task", {})
    if task.get("kind") != "position" or task.get("relative_to"):
        return None
    return robot.frame_position(q, task["frame"])


def task_mask(desc: Mapping[str, Any]) -> np.ndarray:
    """The coordinates (indices into x, y, z) a position task keeps (its ``mask``; all three by default)."""
    return np.nonzero(np.asarray(desc["task"].get("mask", (1, 1, 1)), float))[0]


def map_plan_quality(robot: Any, desc: Mapping[str, Any], plan: Any) -> PlanQuality:
    """:func:`plan_quality` of a plan on a map, with the task frame's path along the
    motion where the map's task is a world-frame position (:func:`task_frame_position`)."""
    first = task_frame_position(robot, desc, plan.path[0])
    points = None if first is None else np.asarray([task_frame_position(robot, desc, q) for q in plan.path])
    return plan_quality(plan, points)


def spread_points(points: Any, k: int) -> np.ndarray:
    """Indices of up to ``k`` points spread out (farthest-point sampling from the one nearest their mean).

    Example:
      >>> spread_points([[0.0], [1.0], [2.0], [10.0]], 2).tolist()
      [2, 3]
    """
    points = np.asarray(points, np.float64)
    if len(points) == 0:
        return np.zeros(0, int)
    pick = [int(np.argmin(np.linalg.norm(points - points.mean(0), axis=1)))]
    d = np.linalg.norm(points - points[pick[0]], axis=1)
    while len(pick) < min(k, len(points)):
        pick.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(points - points[pick[-1]], axis=1))
    return np.array(pick)


def plan_report(roadmap: Roadmap, map: str, robot: Any, plan: Any) -> str:
    """What ``trm plan`` prints of a plan on a map: a line of its figures (nodes,
    joint-space length, duration, how far the goal node lies from the goal, edge
    checks) and one of its quality (:func:`map_plan_quality`)."""
    desc, err = roadmap.meta.maps[map], plan.goal_task_error
    q = map_plan_quality(robot, desc, plan)
    metres = desc.get("task", {}).get("kind") == "position"
    miss = (
        ""
        if err is None
        else (f", goal node {100 * err:.1f} cm from the goal" if metres else f", goal node {err:.3g} from the goal")
    )
    ratio = "" if not np.isfinite(q.path_ratio) else f"; hand path {q.path_ratio:.2f} x the straight line"
    return (
        f"plan: {_count(len(plan.nodes), 'roadmap node')}, joint-space length {plan.length:.2f} rad, "
        f"duration {plan.duration:.1f} s{miss}; {_count(plan.stats.edges_checked, 'edge')} checked "
        f"({plan.stats.edges_blocked} blocked, {plan.stats.replans} re-plans)\n"
        f"plan quality: largest motor step between waypoints {q.max_motor_step_deg:.1f} deg{ratio}"
    )


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"
