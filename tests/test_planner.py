"""A* with lazy per-world edge checks, goals, and the trajectory helpers."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ngik_jax.errors import (
    InvalidParameterError,
    PlanningError,
    ShapeError,
    UnknownNameError,
)
from roadmap import (
    CROSS,
    Planner,
    Roadmap,
    densify,
    time_parameterize,
    world_key_from_arrays,
)


def always_free(qa, qb):
    return np.ones(len(qa), bool)


def segment_disc_distance(qa, qb, c):
    """Distance from point c (2,) to each segment qa -> qb, (E,)."""
    d = qb - qa
    dd = np.einsum("ij,ij->i", d, d)
    s = np.clip(np.einsum("ij,ij->i", c - qa, d) / np.where(dd > 0, dd, 1), 0, 1)
    return np.linalg.norm(qa + s[:, None] * d - c, axis=1)


class DiscChecker:
    """Blocks segments through a disc; world_key = (cx, cy, r) or None."""

    def __init__(self):
        self.calls: list[int] = []

    def __call__(self, qa, qb, world_key):
        self.calls.append(len(qa))
        if world_key is None:
            return np.ones(len(qa), bool)
        cx, cy, r = world_key
        return segment_disc_distance(qa, qb, np.array([cx, cy])) > r


def grid_roadmap(n=7, lo=0.0, hi=1.0, map="grid") -> Roadmap:
    """Square grid of spacing 1 / (n - 1) over [lo, hi] x [0, 1], 8-connected;
    task = the posture itself. Node x_index * n_y + y_index."""
    h = 1.0 / (n - 1)
    rm = Roadmap(("x", "y"), model_name="plane", model_hash="p1")
    rm.add_map(map, task_dim=2)
    for x in np.arange(lo, hi + h / 2, h):
        for y in np.arange(0.0, 1.0 + h / 2, h):
            rm.add_node([x, y], [x, y], 0.0)
    rm.connect_knn(8, always_free, max_length=h * math.sqrt(2) * 1.001)
    return rm


# -------------------------------------------------------------- shortest


def test_astar_finds_the_dijkstra_shortest_path_on_a_random_graph():
    rng = np.random.default_rng(0)
    rm = Roadmap(("a", "b", "c"))
    rm.add_map("m", task_dim=1)
    rm.add_nodes(rng.uniform(0, 1, (80, 3)), np.zeros((80, 1)), np.zeros(80))
    rm.connect_knn(4, always_free)
    planner = Planner(rm, DiscChecker(), k_connect=1)
    comps = max(nx.connected_components(rm.graph), key=len)
    nodes = sorted(comps)
    for a, b in [(nodes[0], nodes[-1]), (nodes[3], nodes[40]), (nodes[10], nodes[20])]:
        plan = planner.plan(rm.postures[a], b)
        ref = nx.dijkstra_path(rm.graph, a, b, weight="length")
        assert list(plan.nodes) == ref
        assert plan.length == pytest.approx(nx.path_weight(rm.graph, ref, weight="length"), rel=1e-12)


def test_astar_on_a_hand_built_graph_prefers_the_longer_hop_count():
    #   0 -- 1 -- 2 -- 3 is shorter than the 2-hop route 0 -- 4 -- 3.
    rm = Roadmap(("x", "y"))
    rm.add_map("m", task_dim=1)
    pts = [[0, 0], [1, 0.1], [2, 0.1], [3, 0], [1.5, 2.0]]
    for p in pts:
        rm.add_node(p, [0.0], 0.0)
    for a, b in [(0, 1), (1, 2), (2, 3), (0, 4), (4, 3)]:
        rm.add_edge(a, b)
    plan = Planner(rm, DiscChecker(), k_connect=1).plan([0.0, 0.0], 3)
    assert plan.nodes == (0, 1, 2, 3)
    assert plan.nodes == tuple(nx.dijkstra_path(rm.graph, 0, 3, weight="length"))
    np.testing.assert_array_equal(plan.waypoints[0], [0, 0])
    np.testing.assert_array_equal(plan.waypoints[-1], [3, 0])


# ----------------------------------------------------- worlds and laziness


def test_routes_around_a_moved_obstacle_and_back_with_a_per_world_cache():
    rm = grid_roadmap(9)
    checker = DiscChecker()
    planner = Planner(rm, checker, k_connect=4, max_step=0.02)
    start, goal = np.array([0.0, 0.5]), np.array([1.0, 0.5])

    free = planner.plan(start, goal)
    assert free.length == pytest.approx(1.0)
    assert free.stats.edges_checked < rm.num_edges / 10  # lazy
    assert free.stats.checker_calls == 1 and free.stats.replans == 0

    disc = (0.5, 0.5, 0.15)
    blocked = planner.plan(start, goal, world_key=disc)
    assert blocked.length > 1.05
    assert blocked.stats.replans >= 1 and blocked.stats.edges_blocked >= 1
    assert blocked.stats.checker_calls <= blocked.stats.astar_calls
    assert blocked.stats.edges_checked < rm.num_edges
    centre = np.array([0.5, 0.5])
    gaps = segment_disc_distance(blocked.path[:-1], blocked.path[1:], centre)
    assert gaps.min() > 0.15

    # Obstacle gone: the short path again, its roadmap edges from the cache;
    # only the two start/goal joins (not roadmap edges) are checked again.
    again = planner.plan(start, goal)
    np.testing.assert_array_equal(again.waypoints, free.waypoints)
    assert again.stats.edges_checked == 2 and again.stats.checker_calls == 1
    assert again.stats.cache_hits == len(again.nodes) - 1
    back = planner.plan(start, goal, world_key=disc)
    np.testing.assert_array_equal(back.waypoints, blocked.waypoints)
    assert back.stats.edges_checked == 2 and back.stats.replans == 0
    assert set(planner.cached_worlds) == {None, disc}


def test_every_check_is_one_batched_call_of_unchecked_edges_only():
    rm = grid_roadmap(9)
    segments = []

    def recording(qa, qb, world_key):
        pairs = zip(qa.tolist(), qb.tolist())
        segments.extend(tuple(sorted((tuple(a), tuple(b)))) for a, b in pairs)
        return DiscChecker()(qa, qb, world_key)

    planner = Planner(rm, recording, k_connect=4)
    disc = (0.5, 0.5, 0.3)
    plan = planner.plan([0.0, 0.5], [1.0, 0.5], world_key=disc)
    assert plan.stats.replans >= 2
    # one batched call per search (the last search may find a cached path)
    calls, searches = plan.stats.checker_calls, plan.stats.astar_calls
    assert searches - 1 <= calls <= searches
    assert len(segments) == plan.stats.edges_checked
    assert len(set(segments)) == len(segments)  # no segment checked twice
    known = [planner.edge_status(a, b, disc) for a, b in rm.graph.edges()]
    n_known = sum(k is not None for k in known)
    assert 0 < n_known <= plan.stats.edges_checked < rm.num_edges
    assert sum(k is False for k in known) <= plan.stats.edges_blocked


def test_lru_forgets_old_worlds():
    rm = grid_roadmap(5)
    planner = Planner(rm, DiscChecker(), max_worlds=2)
    for r in (0.01, 0.02, 0.03):
        planner.plan([0.0, 0.0], 24, world_key=(0.9, 0.1, r))
    assert planner.cached_worlds == ((0.9, 0.1, 0.02), (0.9, 0.1, 0.03))
    planner.clear_cache()
    assert planner.cached_worlds == ()


def test_a_blocked_start_edge_uses_another_neighbour():
    rm = grid_roadmap(5)  # nodes every 0.25
    checker = DiscChecker()
    start = np.array([0.3, 0.3])  # nearest node (0.25, 0.25)
    disc = (0.27, 0.27, 0.01)  # blocks only the segment start -> (0.25, 0.25)
    plan = Planner(rm, checker, k_connect=4).plan(start, 24, world_key=disc)
    first = rm.postures[plan.nodes[0]]
    assert not np.allclose(first, [0.25, 0.25])
    assert np.linalg.norm(first - start) < 0.3  # one of the 4 nearest
    np.testing.assert_array_equal(plan.waypoints[0], start)


# ----------------------------------------------------------------- goals


def two_link_task(q):
    q = np.atleast_2d(q)
    x = np.cos(q[:, 0]) + np.cos(q[:, 0] + q[:, 1])
    y = np.sin(q[:, 0]) + np.sin(q[:, 0] + q[:, 1])
    return np.stack([x, y], axis=1)


def arm_roadmap():
    rng = np.random.default_rng(3)
    rm = Roadmap(("shoulder", "elbow"), model_name="arm", model_hash="a1")
    rm.add_map("hand", task_dim=2, task={"site": "hand"}, spacing=0.1)
    q = rng.uniform(-1.5, 1.5, (150, 2))
    rm.add_nodes(q, two_link_task(q), np.zeros(150))
    rm.connect_knn(6, always_free)
    return rm


def test_goal_by_node_posture_and_task_point():
    rm = arm_roadmap()
    planner = Planner(rm, DiscChecker(), k_connect=5)
    start = np.array([0.1, 0.2])

    by_node = planner.plan(start, 17)
    assert by_node.nodes[-1] == 17 and by_node.goal_node == 17
    assert by_node.goal_task_error is None
    np.testing.assert_array_equal(by_node.path[-1], rm.postures[17])

    goal_q = np.array([-1.2, 1.0])
    by_posture = planner.plan(start, goal_q)
    np.testing.assert_array_equal(by_posture.path[-1], goal_q)
    assert by_posture.goal_node is None
    assert by_posture.nodes[-1] in rm.nearest_config(goal_q, 5)[0]

    point = np.array([0.4, 1.3])
    by_task = planner.plan(start, point, map="hand")
    errs = np.linalg.norm(rm.tasks["hand"] - point, axis=1)
    assert by_task.goal_node == int(np.argmin(errs)) == by_task.nodes[-1]
    assert by_task.goal_task_error == pytest.approx(errs.min())
    reached = two_link_task(by_task.path[-1])[0]
    assert np.linalg.norm(reached - point) == pytest.approx(errs.min())
    np.testing.assert_array_equal(by_task.waypoints[0], start)


def test_bad_queries_raise_clear_errors():
    rm = arm_roadmap()
    planner = Planner(rm, DiscChecker())
    with pytest.raises(UnknownNameError, match="unknown node id 999"):
        planner.plan([0, 0], 999)
    with pytest.raises(UnknownNameError, match="hand"):
        planner.plan([0, 0], [0.5, 0.5], map="hnd")
    with pytest.raises(ShapeError, match="map="):
        planner.plan([0, 0], [0.5, 0.5, 0.5])
    with pytest.raises(ShapeError):
        planner.plan([0, 0, 0], 3)
    with pytest.raises(InvalidParameterError):
        planner.plan([0, np.nan], 3)
    with pytest.raises(InvalidParameterError, match="hashable"):
        planner.plan([0, 0], 3, world_key=np.zeros(3))
    bad = Planner(rm, lambda qa, qb, w: np.ones(len(qa) + 1, bool))
    with pytest.raises(ShapeError, match="edge_checker"):
        bad.plan([0.1, 0.1], 50)
    with pytest.raises(InvalidParameterError):
        Planner(rm, DiscChecker(), velocity_limits=[1.0, -1.0])
    with pytest.raises(ShapeError):
        Planner(rm, DiscChecker(), velocity_limits=[1.0, 1.0, 1.0])


def test_unreachable_goals_and_empty_maps_raise_planning_error():
    rm = grid_roadmap(5)
    island = rm.add_node([5.0, 5.0], [5.0, 5.0], 0.0)
    planner = Planner(rm, DiscChecker(), k_connect=2)
    with pytest.raises(PlanningError, match="not connected"):
        planner.plan([0.0, 0.0], island)
    with pytest.raises(PlanningError, match="blocked"):  # encloses the start
        planner.plan([0.0, 0.0], 24, world_key=(0.5, 0.5, 0.7))
    # a task-space goal nearest to the island goes to the nearest node the
    # start can reach, and says how far that is from the point
    plan = planner.plan([0.0, 0.0], [4.0, 4.0], map="grid")
    assert plan.goal_node == 24 and plan.nodes[-1] == 24  # the grid's corner (1, 1)
    np.testing.assert_allclose(plan.goal_task_error, 3.0 * math.sqrt(2))
    rm.add_map("islands", task_dim=2)
    rm.add_nodes([[7.0, 7.0], [8.0, 8.0]], [[0.5, 0.5], [0.6, 0.6]], [0.0, 0.0], map="islands")
    with pytest.raises(PlanningError, match="no node of map 'islands' is connected"):
        planner.plan([0.0, 0.0], [0.5, 0.5], map="islands")
    rm.add_map("empty", task_dim=2)
    with pytest.raises(PlanningError, match="empty"):
        Planner(rm, DiscChecker()).plan([0.0, 0.0], [0.5, 0.5], map="empty")
    empty = Roadmap(("x", "y"))
    with pytest.raises(PlanningError, match="empty"):
        Planner(empty, DiscChecker()).plan([0.0, 0.0], [1.0, 1.0])


def test_the_planner_sees_nodes_added_after_it_was_built():
    rm = grid_roadmap(5)
    planner = Planner(rm, DiscChecker(), k_connect=2)
    planner.plan([0.0, 0.0], 24)
    new = rm.add_node([1.25, 1.0], [1.25, 1.0], 0.0)
    rm.connect_knn(2, always_free, nodes=[new])
    plan = planner.plan([0.0, 0.0], new)
    assert plan.nodes[-1] == new and len(plan.nodes) >= 2


def test_a_path_through_two_merged_maps():
    left = grid_roadmap(11, lo=0.0, hi=0.4, map="left")
    right = grid_roadmap(11, lo=0.6, hi=1.0, map="right")
    left.merge(right)
    planner = Planner(left, DiscChecker(), k_connect=2)
    goal = len(left) - 1  # right map, corner (1, 1)
    with pytest.raises(PlanningError, match="not connected"):
        planner.plan([0.0, 0.0], goal)
    assert left.connect_maps(1, always_free, max_length=0.25) > 0
    plan = planner.plan([0.0, 0.0], goal)
    maps = {left.graph.nodes[u]["map"] for u in plan.nodes}
    assert maps == {"left", "right"}
    labels = {left.graph.edges[a, b]["map"] for a, b in zip(plan.nodes, plan.nodes[1:])}
    assert CROSS in labels


# -------------------------------------------------------------- world key


def test_world_key_from_arrays():
    a = np.array([[0.1, 0.2, 0.3]])
    k1 = world_key_from_arrays(a, np.array([0.5]))
    assert k1 == world_key_from_arrays(a.copy(), [0.5]) and hash(k1) is not None
    assert k1 != world_key_from_arrays(a + 1e-12, np.array([0.5]))
    assert k1 != world_key_from_arrays(a.astype(np.float32), np.array([0.5]))
    assert k1 != world_key_from_arrays(a.reshape(3, 1), np.array([0.5]))
    assert k1 != world_key_from_arrays(np.array([0.5]), a)


# ----------------------------------------------------- trajectory helpers


def test_plan_timing_respects_the_velocity_limits():
    rm = arm_roadmap()
    vmax = np.array([0.5, 2.0])
    planner = Planner(rm, DiscChecker(), velocity_limits=vmax, max_step=0.03)
    plan = planner.plan([0.0, 0.0], 40)
    step = np.abs(np.diff(plan.path, axis=0))
    assert step.max() <= 0.03 + 1e-12
    dt = np.diff(plan.times)
    assert np.all(dt > 0)
    assert np.all(step / dt[:, None] <= vmax * (1 + 1e-9))
    seg = np.abs(np.diff(plan.waypoints, axis=0))
    assert plan.duration == pytest.approx(np.sum(np.max(seg / vmax, axis=1)))


@settings(max_examples=40, deadline=None)
@given(
    st.integers(1, 6),
    st.integers(1, 4),
    st.floats(0.01, 1.0),
    st.integers(0, 2**32 - 1),
)
def test_densify_max_step_and_waypoints(k, n, max_step, seed):
    w = np.random.default_rng(seed).uniform(-2, 2, (k, n))
    dense = densify(w, max_step)
    assert np.abs(np.diff(dense, axis=0)).max(initial=0) <= max_step * (1 + 1e-12)
    np.testing.assert_array_equal(dense[0], w[0])
    np.testing.assert_array_equal(dense[-1], w[-1])
    for p in w:  # every waypoint is kept exactly
        assert np.any(np.all(dense == p, axis=1))
    spans = np.abs(np.diff(w, axis=0)).max(axis=1)
    assert len(dense) == 1 + sum(math.ceil(s / max_step) for s in spans if s > 0)


def test_densify_drops_duplicates_and_validates():
    dense = densify([[0.0, 0.0], [0.0, 0.0], [0.1, 0.0]], 0.05)
    np.testing.assert_allclose(dense, [[0, 0], [0.05, 0], [0.1, 0]])
    assert densify([[1.0, 2.0]], 0.1).shape == (1, 2)
    with pytest.raises(InvalidParameterError):
        densify([[0.0], [1.0]], 0.0)
    with pytest.raises(ShapeError):
        densify(np.zeros((0, 2)), 0.1)
    with pytest.raises(ShapeError):
        densify([0.0, 1.0], 0.1)


def test_trapezoidal_timing_matches_the_closed_form():
    vmax, amax = np.array([1.0, 4.0]), np.array([2.0, 100.0])
    # long move of joint 0: trapezoid, T = D / v + v / a
    path = densify([[0.0, 0.0], [3.0, 0.0]], 0.01)
    times = time_parameterize(path, vmax, amax)
    assert times[-1] == pytest.approx(3.0 / 1.0 + 1.0 / 2.0)
    # short move: triangle, T = 2 sqrt(D / a)
    short = densify([[0.0, 0.0], [0.2, 0.0]], 0.01)
    assert time_parameterize(short, vmax, amax)[-1] == pytest.approx(2 * math.sqrt(0.1))
    # without acceleration limits: D / v
    assert time_parameterize(path, vmax)[-1] == pytest.approx(3.0)


def test_trapezoidal_timing_respects_velocity_and_acceleration():
    rng = np.random.default_rng(5)
    vmax, amax = np.array([1.0, 0.5, 2.0]), np.array([3.0, 1.0, 5.0])
    path = densify(rng.uniform(-1, 1, (5, 3)), 0.005)
    times = time_parameterize(path, vmax, amax)
    dt = np.diff(times)
    assert np.all(dt > 0)
    vel = np.diff(path, axis=0) / dt[:, None]
    assert np.all(np.abs(vel) <= vmax * (1 + 1e-9))
    # |v_avg(i+1) - v_avg(i)| <= amax * (dt_i + dt_{i+1}) for |q''| <= amax
    dv = np.abs(np.diff(vel, axis=0))
    assert np.all(dv <= amax * (dt[:-1] + dt[1:])[:, None] * (1 + 1e-6))
    # it starts and stops at rest: the first and last steps are slow
    assert np.all(np.abs(vel[0]) < 0.2 * vmax) and np.all(np.abs(vel[-1]) < 0.2 * vmax)
    assert times[-1] > time_parameterize(path, vmax)[-1]


def test_planner_with_acceleration_limits():
    rm = grid_roadmap(5)
    plan = Planner(rm, DiscChecker(), velocity_limits=1.0, accel_limits=2.0).plan([0.0, 0.0], 24)
    slow = Planner(rm, DiscChecker(), velocity_limits=1.0).plan([0.0, 0.0], 24)
    assert plan.duration > slow.duration
    np.testing.assert_array_equal(plan.path, slow.path)


def test_a_near_posture_goal_is_joined_to_the_start_directly():
    rm = grid_roadmap(5)  # spacing 0.25
    checker = DiscChecker()
    planner = Planner(rm, checker, k_connect=2)
    near = planner.plan([0.1, 0.1], [0.12, 0.1])
    assert near.nodes == () and near.length == pytest.approx(0.02)
    far = planner.plan([0.1, 0.1], [0.9, 0.9])
    assert len(far.nodes) >= 2  # goes through the roadmap
    blocked = planner.plan([0.1, 0.1], [0.12, 0.1], world_key=(0.11, 0.1, 0.005))
    assert len(blocked.nodes) >= 1  # the direct segment is blocked
