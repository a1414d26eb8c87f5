"""A* on a roadmap with lazy, batched, per-world edge checks.

Section IV of Stollenga et al., "Task-Relevant Roadmaps: A Framework for
Humanoid Motion Planning" (IROS 2013): a plan is a shortest path on the
roadmap between the start posture and a goal (a node, a posture, or a point
of a map's task space). The world changes (obstacles move) while the roadmap
does not, so edges are checked *online*, lazily (Bohlin and Kavraki,
"Path planning using lazy PRM", ICRA 2000): A* runs on the graph with every
unchecked edge assumed free; all unchecked edges of the path found are then
checked in ONE batched call (one device launch), the blocked ones are
removed for that world only, and A* runs again until the path is fully
valid or no path is left. Edge validity is cached per world key, so coming
back to a world seen before costs no check at all.

Edges weigh their joint-space Euclidean length and the heuristic is the
joint-space Euclidean distance to the goal posture: admissible and
consistent (triangle inequality), so A* returns a shortest path.
"""

from __future__ import annotations

import math
import numbers
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any

import networkx as nx
import numpy as np

from ngik_jax import checks
from ngik_jax.errors import InvalidParameterError, ShapeError, UnknownNameError

from ..errors import PlanningError
from ..storing.graph import Roadmap
from ..storing.validate import as_float_array, check_edge_result, check_postures
from .trajectory import (
    MAX_DENSE_POINTS,
    densify,
    joint_limits_vector,
    time_parameterize,
)
from .world_keys import world_key_from_arrays

__all__ = [
    "EdgeCheckFn",
    "Plan",
    "PlanStats",
    "Planner",
    "check_task_point",
    "far_goals",
    "far_nodes",
    "plan_first",
    "start_posture",
    "world_key_from_arrays",
]

EdgeCheckFn = Callable[[np.ndarray, np.ndarray, Hashable], np.ndarray]
"""``edge_checker(qa (E, n), qb (E, n), world_key) -> bool (E,)``: True where
the straight joint-space segment qa -> qb is collision-free in that world."""


@dataclass
class PlanStats:
    """What a query cost.

    Attributes:
      astar_calls: A* searches run (1 + the number of re-plans).
      replans: searches re-run because the path had a blocked edge.
      edges_checked: segments passed to the edge checker.
      edges_blocked: of those, the ones found in collision.
      checker_calls: calls to the edge checker (one per search at most).
      cache_hits: path edges whose validity was already known for the world.
      time_s: wall time of the query, seconds.
      checker_time_s: of which inside the edge checker.
    """

    astar_calls: int = 0
    replans: int = 0
    edges_checked: int = 0
    edges_blocked: int = 0
    checker_calls: int = 0
    cache_hits: int = 0
    time_s: float = 0.0
    checker_time_s: float = 0.0


@dataclass
class Plan:
    """A collision-free joint-space path and its timing.

    Attributes:
      nodes: roadmap node ids along the path (start and a posture goal are
        not roadmap nodes and do not appear).
      waypoints: (K, n) the start, the nodes' postures, the goal posture.
      path: (M, n) waypoints densified so no joint moves more than max_step
        between consecutive points.
      times: (M,) seconds, under the planner's velocity (and acceleration)
        limits.
      duration: times[-1], seconds.
      length: joint-space length of the path, radians.
      goal_node: the goal's roadmap node (None for a posture goal).
      goal_task_error: for a task-space goal, the task-space distance
        between the goal point and the goal node's task vector; else None.
      world_key: the world the path was checked in.
      stats: query statistics.
    """

    nodes: tuple[int, ...]
    waypoints: np.ndarray
    path: np.ndarray
    times: np.ndarray
    duration: float
    length: float
    goal_node: int | None
    goal_task_error: float | None
    world_key: Hashable
    stats: PlanStats = field(default_factory=PlanStats)


@dataclass
class _World:
    free: set[tuple[int, int]] = field(default_factory=set)
    blocked: set[tuple[int, int]] = field(default_factory=set)


@dataclass
class _Goal:
    q: np.ndarray
    node: int | None
    task_error: float | None
    task: np.ndarray | None = None  # a task-space goal's point
    map: str | None = None


_RESERVE = 1e9  # added to the weight of a reserve join edge: used only when the near ones are blocked


def _key(u: int, v: int) -> tuple[int, int]:
    return (u, v) if u < v else (v, u)


class Planner:
    """Shortest collision-free paths on a roadmap in a changing world.

    Not thread-safe: use one planner per thread. The roadmap may grow between
    queries (the planner notices and rebuilds its working graph; cached edge
    validity stays valid because node ids never change).

    Example:
      >>> rm = Roadmap(["j0", "j1"])
      >>> rm.add_map("line", task_dim=1)
      >>> for q in ([0.0, 0.0], [0.5, 0.1], [1.0, 0.0]):
      ...     _ = rm.add_node(q, q[:1], 0.0)
      >>> rm.connect_knn(2, lambda qa, qb: np.ones(len(qa), bool), max_length=0.6)
      2
      >>> free = lambda qa, qb, world_key: np.ones(len(qa), bool)
      >>> plan = Planner(rm, free, k_connect=1).plan([0.0, 0.0], 2)
      >>> plan.nodes
      (0, 1, 2)

      A world where the segment from node 1 to node 2 is blocked (its midpoint
      comes too close to an obstacle at (0.75, 0.05)); the goal is now a point
      of the map's task space, and there is no way round:

      >>> def checker(qa, qb, world_key):
      ...     mid = (qa + qb) / 2
      ...     return np.linalg.norm(mid - np.asarray(world_key), axis=1) > 0.05
      >>> Planner(rm, checker, k_connect=1).plan([0.0, 0.0], [1.0], map="line", world_key=(0.75, 0.05))
      Traceback (most recent call last):
      ...
      roadmap.errors.PlanningError: no collision-free path to node 2 in this world: ...
    """

    def __init__(
        self,
        roadmap: Roadmap,
        edge_checker: EdgeCheckFn,
        *,
        k_connect: int = 8,
        join_slack: float = 0.25,
        velocity_limits: Any = None,
        max_step: float = 0.05,
        accel_limits: Any = None,
        max_worlds: int = 16,
        max_points: int = MAX_DENSE_POINTS,
    ) -> None:
        """Create a planner.

        Args:
          roadmap: the roadmap to plan on.
          edge_checker: ``edge_checker(qa (E, n), qb (E, n), world_key) ->
            bool (E,)``, True where the straight segment is collision-free
            in the current world.
          k_connect: the start (and a posture goal) are joined to at most this
            many nearest roadmap nodes (joint space); a posture goal that
            would be among the start's k nearest (or the start among the
            goal's) is also joined to the start directly.
          join_slack: of those, the ones within ``(1 + join_slack)`` times
            the nearest one's distance are the joins; the others are a
            reserve, taken only where every near join is blocked. So the
            motion joins the roadmap at its nearest posture (or one about as
            near) instead of taking a long first step to a node further
            along; ``inf``: all k alike.
          velocity_limits: scalar or (n,) joint speed limits (rad/s) for the
            time stamps; None means 1 rad/s for every joint.
          max_step: densification step (radians, largest per-joint change
            between consecutive dense points).
          accel_limits: None, or scalar or (n,) joint acceleration limits
            (rad/s^2) for trapezoidal timing.
          max_worlds: how many worlds' edge validity to keep (least
            recently used ones are forgotten).
          max_points: most points of a plan's dense path (see
            :func:`roadmap.densify`); a plan that would need more is refused
            with the estimate (take a larger max_step).

        Raises:
          InvalidParameterError, ShapeError: bad settings.
        """
        if not isinstance(roadmap, Roadmap):
            raise InvalidParameterError("roadmap must be a roadmap.Roadmap")
        if not callable(edge_checker):
            raise InvalidParameterError("edge_checker must be callable")
        n = roadmap.n_dof
        self.roadmap = roadmap
        self.edge_checker = edge_checker
        self.k_connect = checks.check_int(k_connect, "k_connect", minimum=1)
        if not (isinstance(join_slack, numbers.Real) and join_slack >= 0 and not math.isnan(join_slack)):
            raise InvalidParameterError(f"join_slack must be a number >= 0, got {join_slack!r}")
        self.join_slack = float(join_slack)
        self.velocity_limits = joint_limits_vector(
            1.0 if velocity_limits is None else velocity_limits,
            n,
            "velocity_limits",
        )
        self.accel_limits = None if accel_limits is None else joint_limits_vector(accel_limits, n, "accel_limits")
        if not (isinstance(max_step, numbers.Real) and math.isfinite(max_step) and max_step > 0):
            raise InvalidParameterError(f"max_step must be > 0, got {max_step!r}")
        self.max_step = float(max_step)
        self.max_worlds = checks.check_int(max_worlds, "max_worlds", minimum=1)
        self.max_points = checks.check_int(max_points, "max_points", minimum=1)
        self._worlds: OrderedDict[Hashable, _World] = OrderedDict()
        self._graph = nx.Graph()  # the roadmap's structure + temporary nodes
        self._n_edges = 0
        self._synced = -1
        self._reserve: set[tuple[int, int]] = set()  # join edges beyond the slack (this query)

    # ---------------------------------------------------------------- cache
    def _world(self, world_key: Hashable) -> _World:
        try:
            hash(world_key)
        except TypeError:
            raise InvalidParameterError(
                f"world_key must be hashable, got {type(world_key).__name__}; use world_key_from_arrays()"
            ) from None
        w = self._worlds.pop(world_key, None) or _World()
        self._worlds[world_key] = w
        while len(self._worlds) > self.max_worlds:
            self._worlds.popitem(last=False)
        return w

    def edge_status(self, a: int, b: int, world_key: Hashable = None) -> bool | None:
        """What the cache knows of edge (a, b) in a world.

        Returns:
          True (checked free), False (checked blocked) or None (unchecked).
        """
        w = self._worlds.get(world_key)
        k = _key(int(a), int(b))
        if w is None or (k not in w.free and k not in w.blocked):
            return None
        return k in w.free

    def clear_cache(self, world_key: Hashable = ..., /) -> None:
        """Forget edge validity: of one world, or (no argument) of all."""
        if world_key is ...:
            self._worlds.clear()
        else:
            self._worlds.pop(world_key, None)

    @property
    def cached_worlds(self) -> tuple[Hashable, ...]:
        """World keys with cached edge validity, least recently used first."""
        return tuple(self._worlds)

    def _sync(self) -> None:
        """Bring the working graph up to date: roadmaps only ever grow, so
        only the nodes and edges added since the last query are copied."""
        rm = self.roadmap
        if self._synced == rm.version:
            return
        g = self._graph
        g.add_nodes_from(range(g.number_of_nodes(), len(rm)))
        pairs = rm.edges[self._n_edges :]
        lengths = rm.edge_lengths[self._n_edges :]
        g.add_weighted_edges_from(
            zip(pairs[:, 0].tolist(), pairs[:, 1].tolist(), lengths.tolist()),
            weight="length",
        )
        self._n_edges += len(pairs)
        self._synced = rm.version

    # ----------------------------------------------------------------- goals
    def _resolve_goal(self, goal: Any, map: str | None) -> _Goal:
        rm = self.roadmap
        if map is not None:
            t = as_float_array(goal, (rm.task_dim(map),), "task-space goal")
            ids, d = rm.nearest_task(t, 1, map)
            return _Goal(rm.postures[ids[0]], int(ids[0]), float(d[0]), t, map)
        if isinstance(goal, numbers.Integral) and not isinstance(goal, bool):
            node = rm.node_id(goal)
            return _Goal(rm.postures[node], node, None)
        if isinstance(goal, bool):
            raise UnknownNameError(f"node ids are ints, got {goal!r}")
        try:
            q = np.asarray(goal, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"goal must be a node id, a ({rm.n_dof},) posture, or a task point with map=...; got {goal!r}"
            ) from None
        if q.shape != (rm.n_dof,):
            raise ShapeError(
                f"goal must be a node id, a ({rm.n_dof},) posture, or a task point with map=...; got shape {q.shape}"
            )
        return _Goal(check_postures(as_float_array(q, (rm.n_dof,), "goal posture"), "goal posture"), None, None)

    # ------------------------------------------------------------------ plan
    def plan(
        self,
        start_q: Any,
        goal: Any,
        *,
        map: str | None = None,
        world_key: Hashable = None,
    ) -> Plan:
        """Plan a collision-free path from a posture to a goal.

        Args:
          start_q: (n,) start posture, radians (within +-POSTURE_BOUND).
          goal: a roadmap node id (int); or an (n,) goal posture; or, with
            ``map``, an (m,) point of that map's task space: the goal is the
            map's node nearest to it in task space among those the roadmap
            connects to the start (``Plan.goal_task_error`` says how far it
            is from the point).
          map: the map of a task-space goal.
          world_key: hashable token of the current world (see
            :func:`world_key_from_arrays`), passed to the edge checker and
            keying the validity cache; None for a static world.

        Returns:
          The plan.

        Raises:
          PlanningError: empty roadmap or map, goal (or, for a task-space
            goal, every node of its map) disconnected from the start, or
            every path blocked in this world.
          ShapeError, InvalidParameterError, UnknownNameError: bad input
            (including postures beyond the posture bound, and a path whose
            densification would exceed ``max_points``).
        """
        t0 = time.perf_counter()
        rm = self.roadmap
        start = check_postures(as_float_array(start_q, (rm.n_dof,), "start_q"), "start_q")
        target = self._resolve_goal(goal, map)
        if len(rm) == 0:
            raise PlanningError("cannot plan: the roadmap is empty")
        self._sync()
        stats = PlanStats()
        world = self._world(world_key)
        n = len(rm)
        s_id, g_id = n, (n + 1 if target.node is None else target.node)
        pts = np.vstack([rm.postures, start, target.q])
        try:
            self._join(s_id, start, target, g_id)
            if target.task is not None and not nx.has_path(self._graph, s_id, g_id):
                target = self._reachable_task_goal(s_id, target)
                g_id = target.node
            path = self._lazy_astar(s_id, g_id, pts, world, world_key, stats)
        finally:
            self._graph.remove_nodes_from([n, n + 1])
            self._reserve.clear()
        result = self._make_plan(path, pts, target, world_key, stats)
        stats.time_s = time.perf_counter() - t0
        return result

    def _reachable_task_goal(self, s_id: int, target: _Goal) -> _Goal:
        """The map's node nearest to a task point among those connected to the start."""
        rm = self.roadmap
        reach = nx.node_connected_component(self._graph, s_id)
        ids, d = rm.nearest_task(target.task, len(rm.tasks[target.map]), target.map)
        for i, x in zip(ids.tolist(), d.tolist()):
            if i in reach:
                return _Goal(rm.postures[i], int(i), float(x), target.task, target.map)
        raise PlanningError(
            f"no path: no node of map {target.map!r} is connected to the start's "
            f"{self.k_connect} nearest nodes in the roadmap (disconnected "
            "components; grow or connect the roadmap further)"
        )

    def _join(self, s_id: int, start: np.ndarray, target: _Goal, g_id: int) -> None:
        """Add the start (and a posture goal) to the working graph."""
        rm, g = self.roadmap, self._graph
        temps = [(s_id, start)]
        if target.node is None:
            temps.append((g_id, target.q))
        radius = 0.0
        for tid, q in temps:
            g.add_node(tid)
            ids, d = rm.nearest_config(q, self.k_connect)
            radius = max(radius, d[-1] if len(d) == self.k_connect else np.inf)
            near = d <= d[0] * (1.0 + self.join_slack) + 1e-12
            g.add_weighted_edges_from(
                ((tid, int(i), float(x)) for i, x in zip(ids, d)),
                weight="length",
            )
            # the farther ones are a reserve, taken only where the near ones are blocked
            self._reserve.update(_key(tid, int(i)) for i in ids[~near])
        if target.node is None:  # start and goal count as nodes when joining
            direct = float(np.linalg.norm(start - target.q))
            if direct <= radius:
                g.add_edge(s_id, g_id, length=direct)

    def _lazy_astar(
        self,
        s_id: int,
        g_id: int,
        pts: np.ndarray,
        world: _World,
        world_key: Hashable,
        stats: PlanStats,
    ) -> list[int]:
        """A* with every unchecked edge assumed free; check; repeat."""
        n = len(self.roadmap)
        q_free: set[tuple[int, int]] = set()  # start/goal edges, this query only
        q_blocked: set[tuple[int, int]] = set()
        h = np.linalg.norm(pts - pts[g_id], axis=1)

        def weight(u: int, v: int, d: dict[str, float]) -> float | None:
            k = _key(u, v)
            if k in world.blocked or k in q_blocked:
                return None
            return d["length"] + (_RESERVE if k in self._reserve else 0.0)

        while True:
            stats.astar_calls += 1
            try:
                path = nx.astar_path(
                    self._graph,
                    s_id,
                    g_id,
                    heuristic=lambda u, _: h[u],
                    weight=weight,
                )
            except nx.NetworkXNoPath:
                raise self._no_path(s_id, g_id, world, q_blocked, stats, pts) from None
            edges = [_key(u, v) for u, v in zip(path[:-1], path[1:])]
            todo = [e for e in edges if e not in (q_free if e[1] >= n else world.free)]
            stats.cache_hits += len(edges) - len(todo)
            if not todo:
                return path
            ok = self._check(todo, pts, world_key, stats)
            for e, free in zip(todo, ok.tolist()):
                if e[1] >= n:
                    (q_free if free else q_blocked).add(e)
                else:
                    (world.free if free else world.blocked).add(e)
            if ok.all():
                return path
            stats.replans += 1

    def _check(
        self,
        edges: list[tuple[int, int]],
        pts: np.ndarray,
        world_key: Hashable,
        stats: PlanStats,
    ) -> np.ndarray:
        e = np.array(edges, np.int64)
        t0 = time.perf_counter()
        answer = self.edge_checker(pts[e[:, 0]], pts[e[:, 1]], world_key)
        stats.checker_time_s += time.perf_counter() - t0
        ok = check_edge_result(answer, len(edges), "edge_checker")
        stats.checker_calls += 1
        stats.edges_checked += len(edges)
        stats.edges_blocked += int((~ok).sum())
        return ok

    def _no_path(
        self,
        s_id: int,
        g_id: int,
        world: _World,
        q_blocked: set[tuple[int, int]],
        stats: PlanStats,
        pts: np.ndarray,
    ) -> PlanningError:
        goal = f"node {g_id}" if g_id < len(self.roadmap) else "the goal posture"
        if not nx.has_path(self._graph, s_id, g_id):
            return PlanningError(
                f"no path: {goal} is not connected to the start's "
                f"{self.k_connect} nearest nodes in the roadmap (disconnected "
                "components; grow or connect the roadmap further)"
            )
        return PlanningError(
            f"no collision-free path to {goal} in this world: every path is "
            f"blocked ({len(world.blocked)} roadmap edges known blocked in this "
            f"world, {len(q_blocked)} start/goal edges blocked; "
            f"{stats.edges_checked} edges checked in {stats.astar_calls} searches)"
            + self._beyond_limits(pts, s_id, g_id)
        )

    def _beyond_limits(self, pts: np.ndarray, s_id: int, g_id: int) -> str:
        """A hint for a failed query: the start or goal posture beyond the motor limits of the
        edge checker's robot (when it has one), which no collision-free segment can reach."""
        robot = getattr(self.edge_checker, "robot", None)
        lower, upper = getattr(robot, "lower", None), getattr(robot, "upper", None)
        if lower is None or upper is None or np.shape(lower) != (self.roadmap.n_dof,):
            return ""
        motors = self.roadmap.meta.motor_names
        for node, what in ((s_id, "the start posture"), (g_id, "the goal posture")):
            if node < len(self.roadmap):  # a roadmap node: within the limits it was built in
                continue
            q = pts[node]
            bad = (q < lower) | (q > upper)
            if np.any(bad):
                j = int(np.argmax(bad))
                return (
                    f"; {what} is outside the robot's motor limits: motor {motors[j]!r} = {q[j]:.6g}, "
                    f"beyond [{lower[j]:.6g}, {upper[j]:.6g}]"
                )
        return ""

    def _make_plan(
        self,
        path: list[int],
        pts: np.ndarray,
        target: _Goal,
        world_key: Hashable,
        stats: PlanStats,
    ) -> Plan:
        n = len(self.roadmap)
        waypoints = pts[path]
        dense = densify(waypoints, self.max_step, max_points=self.max_points)
        times = time_parameterize(dense, self.velocity_limits, self.accel_limits)
        return Plan(
            nodes=tuple(int(u) for u in path if u < n),
            waypoints=waypoints,
            path=dense,
            times=times,
            duration=float(times[-1]),
            length=float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum()),
            goal_node=target.node,
            goal_task_error=target.task_error,
            world_key=world_key,
            stats=stats,
        )


def far_nodes(roadmap: Roadmap, map: str, home: Any, count: int = 5) -> tuple[int, np.ndarray]:
    """The far side of a map from a posture: where a plan across the map goes.

    Args:
      roadmap: the roadmap.
      map: the map.
      home: (n,) the posture to start from (e.g. ``robot.home``).
      count: how many far nodes.

    Returns:
      ``(near, far)``: the node of the map's largest connected component
      nearest to ``home`` (joint space), and up to ``count`` nodes of that
      component farthest from it in task space, farthest first.

    Raises:
      PlanningError: the map has fewer than two nodes, or no edges.

    Example:
      >>> rm = Roadmap(["j0"])
      >>> rm.add_map("line", task_dim=1)
      >>> ids = rm.add_nodes([[0.0], [0.1], [0.2]], [[0.0], [1.0], [2.0]], [0.0, 0.0, 0.0])
      >>> rm.connect_knn(2, lambda qa, qb: np.ones(len(qa), bool))
      3
      >>> near, far = far_nodes(rm, "line", [0.0], count=2)
      >>> near, far.tolist()
      (0, [2, 1])
    """
    count = checks.check_int(count, "count", minimum=1)
    ids = roadmap.nodes_in_map(map)
    if len(ids) < 2:
        raise PlanningError(f"map {map!r} has {len(ids)} node(s): nothing to plan across")
    comp = np.array(sorted(max(nx.connected_components(roadmap.graph.subgraph(ids.tolist())), key=len)))
    if len(comp) < 2:
        raise PlanningError(f"map {map!r} has no edges: its nodes could not be joined")
    home = as_float_array(home, (roadmap.n_dof,), "home")
    near = comp[int(np.argmin(np.linalg.norm(roadmap.postures[comp] - home, axis=1)))]
    dist = np.linalg.norm(roadmap.task_points(comp) - roadmap.task_point(int(near)), axis=1)
    return int(near), comp[np.argsort(-dist)[:count]]


def far_goals(roadmap: Roadmap, map: str, home: Any, count: int = 5) -> np.ndarray:
    """The task points (k, m) of :func:`far_nodes`' far nodes, farthest first: goals across the map."""
    return roadmap.task_points(far_nodes(roadmap, map, home, count)[1])


def start_posture(roadmap: Roadmap, start: Any, *, map: str, home: Any, what: str = "start") -> np.ndarray:
    """The posture a plan on a map starts from.

    Args:
      roadmap: the roadmap.
      start: ``"home"`` (``home``), a node id (its posture) or a task point of
        the map (the posture of its nearest node); or any of them as text
        (``"home"``, ``"12"``, ``"0.3,0.1"``).
      map: the map.
      home: (n,) the home posture.
      what: the argument's name, for messages.

    Returns:
      (n,) float64 posture.

    Raises:
      InvalidParameterError: text that is none of them.
      UnknownNameError: a node id not in the roadmap.
      ShapeError: a task point of another dimension than the map's.
    """
    if isinstance(start, str):  # "home", a node id or comma-separated coordinates, as on a command line
        text = start.strip()
        if text == "home":
            return np.asarray(home, np.float64)
        try:
            start = int(text) if text.isdigit() else tuple(float(v) for v in text.split(","))
        except ValueError:
            raise InvalidParameterError(f"{what} must be 'home', a node id or a task point, got {text!r}") from None
        if not np.all(np.isfinite(start)):
            raise InvalidParameterError(f"{what} must be 'home', a node id or a task point, got {text!r}")
    if isinstance(start, numbers.Integral) and not isinstance(start, bool):
        if not 0 <= int(start) < len(roadmap):
            raise UnknownNameError(f"{what} node {int(start)} is not in the roadmap (nodes 0..{len(roadmap) - 1})")
        return np.asarray(roadmap.postures[int(start)])
    ids, _ = roadmap.nearest_task(check_task_point(roadmap, map, start, what), 1, map=map)
    return np.asarray(roadmap.postures[int(ids[0])])


def check_task_point(roadmap: Roadmap, map: str, point: Any, what: str = "point") -> np.ndarray:
    """``point`` as a (m,) float64 point of the map's task space.

    Raises:
      ShapeError: another number of coordinates than the map's task dimension m.
    """
    point = np.asarray(point, np.float64).reshape(-1)
    m = roadmap.task_dim(map)
    if len(point) != m:
        raise ShapeError(f"{what} has {len(point)} coordinates; the map's task space has {m}")
    return point


def plan_first(
    plan: Callable[[np.ndarray], Plan],
    goals: Any,
    *,
    on_goal: Callable[[np.ndarray], Any] | None = None,
    on_failure: Callable[[PlanningError], Any] | None = None,
) -> tuple[Plan, np.ndarray]:
    """Plan to the first of several task-space goals that a plan reaches (e.g. :func:`far_goals`).

    Args:
      plan: ``plan(goal) -> Plan``, e.g. ``lambda g: planner.plan(start, g, map=name)``;
        a :class:`~ngik_jax.PlanningError` means the goal is not reached.
      goals: (k, m) task points, best first.
      on_goal: called with each goal before it is tried.
      on_failure: called with the error of each goal no plan reaches.

    Returns:
      ``(plan, goal)``.

    Raises:
      PlanningError: no goal is reached (the last goal's error), or no goals.
    """
    failure = PlanningError("no goals to plan to")
    for goal in np.asarray(goals, np.float64):
        if on_goal is not None:
            on_goal(goal)
        try:
            return plan(goal), goal
        except PlanningError as exc:
            failure = exc
            if on_failure is not None:
                on_failure(exc)
    raise failure
