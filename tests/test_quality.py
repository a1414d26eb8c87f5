"""Map and plan quality figures (roadmap.quality) on roadmaps whose answers are known.

A lattice whose postures are a linear function of the task point is the ideal
roadmap (smoothness index 1, correlation 1); the same nodes with their
postures shuffled are unrelated to their places (index near 1 / task ratio).
The figures must tell the two apart, whatever the scale.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ngik_jax.errors import InvalidParameterError, ShapeError, UnknownNameError
from roadmap import Roadmap, map_quality, plan_quality
from roadmap.planner import Planner

D = 0.03
FREE = lambda qa, qb: np.ones(len(qa), bool)  # noqa: E731


def lattice(n_side=9, shuffle=False, seed=0, free_offset=0.0):
    """A square lattice of task points, postures linear in them (4 motors, the last two 'free')."""
    g = np.arange(n_side) * D
    T = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    A = np.array([[1.6, -1.2], [1.2, 1.6]])  # 2 x a rotation: joint distances are twice the task distances
    Q = np.zeros((len(T), 4))
    Q[:, :2] = T @ A.T
    Q[:, 2:] = free_offset
    if shuffle:
        Q = Q[np.random.default_rng(seed).permutation(len(Q))]
    rm = Roadmap(["a", "b", "c", "d"])
    rm.add_map(
        "m",
        task_dim=2,
        spacing=D,
        task={"lower": [0.0, 0.0], "upper": [g[-1], g[-1]]},
        free_motors=["c", "d"],
        rest=[0.0] * 4,
    )
    rm.add_nodes(Q, T, np.zeros(len(T)), map="m")
    return rm


def test_an_ideal_lattice_scores_one_and_shuffled_postures_do_not():
    good = lattice()
    good.connect_task_neighbours(8, FREE, "m", radius=1.5 * D)
    q = map_quality(good, "m")
    assert q.nodes == 81 and q.coverage == pytest.approx(1.0)
    assert q.smoothness_index == pytest.approx(1.0, abs=0.05)
    assert q.affine_index == pytest.approx(q.smoothness_index)  # the postures are affine already
    assert q.correlation > 0.99
    assert q.nn_edge_share == 1.0 and q.long_edge_share == 0.0
    assert q.free_motors == ("c", "d") and q.free_from_rest == 0.0
    assert q.task_nn == pytest.approx(D)

    bad = map_quality(lattice(shuffle=True), "m")
    assert bad.smoothness_index > 3.0 and abs(bad.correlation) < 0.3
    assert bad.joint_ratio > 0.7 and bad.max_motor_change_deg > 5 * q.max_motor_change_deg
    assert math.isnan(bad.nn_edge_share) and bad.edges == 0


def test_the_affine_index_tells_anisotropy_from_roughness():
    # a smooth map that turns the joints 4 times as far per metre along x as along y, on nodes whose
    # nearest neighbours lie along x (1 spacing) rather than y (1.5 spacings)
    gx, gy = np.arange(12) * D, np.arange(8) * 1.5 * D
    T = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    Q = np.stack([4.0 * T[:, 0], T[:, 1], np.zeros(len(T))], -1)
    rm = Roadmap(["a", "b", "c"])
    rm.add_map("m", task_dim=2, spacing=D)
    rm.add_nodes(Q, T, np.zeros(len(T)), map="m")
    q = map_quality(rm, "m")
    assert q.smoothness_index > 1.3  # anisotropy alone lifts the index above 1 (measured 1.52) ...
    assert q.affine_index == pytest.approx(q.smoothness_index, rel=1e-9)  # ... and the affine map scores the same
    # the same nodes, postures rough: the index rises far above the affine map's
    rough = Roadmap(["a", "b", "c"])
    rough.add_map("m", task_dim=2, spacing=D)
    noise = np.random.default_rng(0).normal(0.0, 0.3, Q.shape)
    rough.add_nodes(Q + noise, T, np.zeros(len(T)), map="m")
    r = map_quality(rough, "m")
    assert r.smoothness_index > 1.5 * r.affine_index
    assert r.affine_index == pytest.approx(q.affine_index, rel=0.3)  # the fit sees through the noise


def test_the_free_motors_distance_from_rest_and_the_long_edges():
    rm = lattice(free_offset=0.3)
    rm.connect_knn(12, FREE, map="m")  # joint-space neighbours: some span the lattice's diagonals
    q = map_quality(rm, "m")
    assert q.free_from_rest == pytest.approx(0.3 * math.sqrt(2))
    assert 0 < q.long_edge_share < 1
    assert map_quality(rm, "m", free_motors=["a"], rest=np.zeros(4)).free_from_rest > 0
    assert math.isnan(map_quality(rm, "m", free_motors=[]).free_from_rest)
    js = q.to_json()
    assert js["free_motors"] == ["c", "d"] and isinstance(js["smoothness_index"], float)


def test_bad_input_is_named():
    rm = lattice()
    with pytest.raises(UnknownNameError):
        map_quality(rm, "nope")
    with pytest.raises(UnknownNameError, match="zz"):
        map_quality(rm, "m", free_motors=["zz"])
    with pytest.raises(ShapeError):
        map_quality(rm, "m", rest=np.zeros(3))
    small = Roadmap(["a"])
    small.add_map("m", task_dim=1)
    small.add_nodes([[0.0], [1.0]], [[0.0], [1.0]], [0.0, 0.0])
    with pytest.raises(InvalidParameterError, match="at least 3"):
        map_quality(small, "m")


def test_task_neighbour_edges_make_a_local_mesh_and_plans_walk_it():
    rm = lattice()
    added = rm.connect_task_neighbours(8, FREE, "m", radius=1.5 * D)
    T = rm.tasks["m"]
    E = rm.edges
    span = np.linalg.norm(T[E[:, 0]] - T[E[:, 1]], axis=1)
    assert added == len(E) and span.max() <= 1.5 * D + 1e-12
    assert len(E) == 2 * 8 * 9 + 2 * 8 * 8  # the 4-neighbour grid plus both diagonals of every cell
    # a blocked checker adds nothing; the nearest neighbour is tried even beyond the radius
    assert lattice().connect_task_neighbours(8, lambda a, b: np.zeros(len(a), bool), "m", radius=D) == 0
    assert lattice().connect_task_neighbours(1, FREE, "m", radius=1e-6) > 0
    with pytest.raises(InvalidParameterError):
        rm.connect_task_neighbours(4, FREE, "m", radius=-1.0)

    corner, far = 0, len(T) - 1
    plan = Planner(rm, lambda qa, qb, key: np.ones(len(qa), bool), k_connect=1).plan(rm.postures[corner], far)
    A = np.array([[1.6, -1.2], [1.2, 1.6]])  # 2 x a rotation: joint distances are twice the task distances
    points = plan.path[:, :2] @ np.linalg.inv(A).T  # the task point along the dense motion
    pq = plan_quality(plan, points)
    assert pq.nodes >= 8 and 1.0 <= pq.path_ratio < 1.1  # the diagonal, through neighbours
    assert math.isnan(plan_quality(plan).path_ratio)
    step = np.degrees(np.abs(np.diff(plan.waypoints, axis=0)).max())
    assert pq.max_motor_step_deg == pytest.approx(step)
    with pytest.raises(ShapeError):
        plan_quality(plan, np.zeros((2, 2)))
