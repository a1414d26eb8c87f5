"""The map grower and the edge checker on the toy arm (fast to compile).

One grower (one compiled solver) serves the module: the map-building term,
growth, determinism, resuming and the no-recompile guarantee are all checked
on it. The toy's ball is moved into the task-space box, so a region of the
map is blocked and the collision checks have something to find.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree

import ngik_jax as nj
from ngik_jax import costs, tasks
from roadmap.checker import EdgeChecker, segment_points
from roadmap.grower import Grower, probe_points, select_starts, selection_weights
from roadmap.settings import GrowSettings
from roadmap.spec import BUILD_TERM, MapSpec, map_building_params, map_building_term

D = 0.1  # spacing (m)
BALL = (0.55, 0.1, 0.5)  # the toy's ball (radius 0.05) moved into the box, at the tip's height
LOWER, UPPER = (0.3, -0.3), (0.8, 0.3)
TRACES = {"n": 0}


def counting_tip_xy(toy) -> tasks.TaskFn:
    """The tip's (x, y), counting how often JAX traces it (= compiles using it)."""
    base = tasks.position(toy, "tip", mask=(1, 1, 0))

    def fn(poses, q, world, p):
        TRACES["n"] += 1
        return base(poses, q, world)

    return tasks.task(fn, 2, labels=base.labels)


@pytest.fixture(scope="module")
def world(toy):
    return nj.move(toy, nj.default_world(toy), "ball", pos=BALL)


@pytest.fixture(scope="module")
def spec(toy, world):
    h = nj.compose(
        home=costs.home_posture(toy, weight=0.01),
        level=costs.position(toy, "tip", (0, 0, 0.5), mask=(0, 0, 1), weight=100.0),
        collision=costs.collision(toy),
    )
    return MapSpec("reach", toy, h, counting_tip_xy(toy), LOWER, UPPER, D, smoothness=0.01, world=world)


@pytest.fixture(scope="module")
def grower(spec):
    settings = GrowSettings(
        problems_per_round=8,
        popsize=32,
        max_evals=2780,
        patience_evals=600,
        sigma0=0.3,
        max_rounds=6,
        connect_k=4,
        first_nodes=None,  # every first-round result: more nodes in six rounds
    )
    return Grower(spec, settings)


@pytest.fixture(scope="module")
def grown(grower):
    """Round 1 alone (compiles), then the full 6-round build; trace counts after each."""
    grower.with_stops(max_rounds=1).grow(seed=0)
    after_first = TRACES["n"]
    rm, stats = grower.grow(seed=0)
    return rm, stats, after_first, TRACES["n"]


def fk_contacts(toy_fk, Q, world):
    return np.asarray(toy_fk(jnp.asarray(Q, jnp.float32), world).contact_dist)


# ------------------------------------------------------------ the term
def test_map_building_term_is_zero_at_distance_d_and_grows_away(toy, toy_eval):
    """At q = 0 the tip is at (0.9, 0, 0.5): place neighbours relative to it."""
    g = tasks.position(toy, "tip", mask=(1, 1, 0))
    term = map_building_term(g, k=2, k_repel=1, n_motors=3, spacing=D, smoothness=0.5, lower=(0, -1), upper=(1, 1))
    cost = nj.compose(b=term)
    q = np.zeros(3)
    tip = np.array([0.9, 0.0])

    def value(nb, attract, repel, q0=q, lower=(0, -1), upper=(1, 1)):
        p = map_building_params(np.asarray(nb), attract, repel, q0, D, 0.5, lower, upper)
        return float(toy_eval(cost, q, params={"b": p}).raw["b"])

    at_d = [tip - [D, 0], tip + [0, D], [0, 0]]
    assert value(at_d, [1, 1, 0], [0, 0, 0]) == pytest.approx(0, abs=1e-6)
    assert value([tip - [2 * D, 0], tip, tip], [1, 0, 0], [0, 0, 0]) == pytest.approx(1.0, rel=1e-4)
    assert value([tip - [D / 2, 0], tip, tip], [1, 0, 0], [0, 0, 0]) == pytest.approx(0.25, rel=1e-4)
    # a repelling slot: (d - r)/d squared when closer than d, nothing beyond
    assert value([tip, tip, tip - [D / 2, 0]], [0, 0, 0], [0, 0, 1]) == pytest.approx(0.25, rel=1e-4)
    assert value([tip, tip, tip - [2 * D, 0]], [0, 0, 0], [0, 0, 1]) == pytest.approx(0, abs=1e-6)
    # masked slots count for nothing, wherever they are
    assert value([tip, tip, tip], [0, 0, 0], [0, 0, 0]) == pytest.approx(0, abs=1e-6)
    # smoothness: c |q - q_s| with |(0.3, 0.4, 0)| = 0.5
    assert value(at_d, [1, 1, 0], [0, 0, 0], q0=[0.3, 0.4, 0.0]) == pytest.approx(0.25, rel=1e-4)
    # outside the box by 5 mm in x: 100 (0.005 / d)^2
    assert value(at_d, [1, 1, 0], [0, 0, 0], upper=(0.895, 1)) == pytest.approx(0.25, rel=1e-2)


def test_map_building_term_rejects_bad_sizes(toy):
    g = tasks.position(toy, "tip", mask=(1, 1, 0))
    with pytest.raises(nj.InvalidParameterError):
        map_building_term(g, k=0, n_motors=3, spacing=D, smoothness=0.0, lower=(0, 0), upper=(1, 1))
    with pytest.raises(nj.InvalidParameterError):
        map_building_term(g, k=2, k_repel=-1, n_motors=3, spacing=D, smoothness=0.0, lower=(0, 0), upper=(1, 1))


# ------------------------------------------------------------ selection
def test_selection_favours_nodes_that_succeed():
    s, t = np.array([0, 8, 0]), np.array([0, 10, 10])  # fresh, successful, failing
    w = selection_weights(s, t)
    np.testing.assert_allclose(w, np.array([1 / 2, 9 / 12, 1 / 12]) / (1 / 2 + 9 / 12 + 1 / 12))
    assert w[1] > w[0] > w[2] > 0
    picks = np.concatenate(
        [select_starts(np.array([10, 11, 12]), s, t, 1, np.random.default_rng(i)) for i in range(3000)]
    )
    freq = np.bincount(picks - 10, minlength=3) / len(picks)
    np.testing.assert_allclose(freq, w, atol=0.03)
    # one round never starts twice from a node while there are enough nodes
    many = select_starts(np.arange(20), np.zeros(20, int), np.zeros(20, int), 8, np.random.default_rng(0))
    assert len(set(many.tolist())) == 8


def test_probe_grid_spans_the_box():
    P = probe_points(np.array([0.0, 0.0]), np.array([0.5, 0.2]), 0.1)
    assert P.shape == (6 * 3, 2)
    np.testing.assert_allclose(P.min(0), [0, 0])
    np.testing.assert_allclose(P.max(0), [0.5, 0.2])


# ------------------------------------------------------------ growing
def test_grown_map_nodes_are_about_d_apart_in_the_box_and_collision_free(grown, toy, toy_fk, world):
    rm, stats, _, _ = grown
    T, Q = rm.tasks["reach"], rm.postures
    assert len(rm) >= 10 and stats.nodes == len(rm) and stats.rounds == 6
    assert np.all((T >= np.array(LOWER)) & (T <= np.array(UPPER)))
    nn = cKDTree(T).query(T, k=2)[0][:, 1]
    assert nn.min() >= 0.5 * D and nn.max() <= 1.5 * D, nn
    assert np.all(fk_contacts(toy_fk, Q, world) >= 0.0)
    # the stored task vectors are the postures' tip positions
    pos = np.asarray(toy_fk(jnp.asarray(Q, jnp.float32), world).frame_pos[:, toy.frame("tip")])
    np.testing.assert_allclose(pos[:, :2], T, atol=1e-5)
    np.testing.assert_allclose(pos[:, 2], 0.5, atol=0.02)
    assert np.all(np.linalg.norm(T - np.array(BALL[:2]), axis=1) > 0.06)
    assert stats.coverage > 0.3 and 0 < stats.success_rate <= 1
    assert [h["nodes"] for h in stats.history] == sorted(h["nodes"] for h in stats.history)
    # every start node's attempts were counted
    assert rm.trials.sum() == 8 * 5  # rounds 2..6 start from nodes; round 1 from home
    assert np.all(rm.successes <= rm.trials)


def test_grown_map_edges_are_collision_free(grown, toy_fk, world):
    rm, stats, _, _ = grown
    E = rm.edges
    assert stats.edges == len(E) > len(rm) // 2
    Q = rm.postures
    s = np.linspace(0, 1, 41)[None, :, None]
    dense = (Q[E[:, 0]][:, None] + s * (Q[E[:, 1]] - Q[E[:, 0]])[:, None]).reshape(-1, Q.shape[1])
    assert np.all(fk_contacts(toy_fk, dense, world) >= 0.0)


def test_no_recompilation_after_the_first_round(grown):
    _, _, after_first, after_all = grown
    assert after_first > 0 and after_all == after_first


def test_same_seed_same_map_other_seed_other_map(grower, grown):
    rm, _, _, _ = grown
    again, _ = grower.grow(seed=0)
    np.testing.assert_array_equal(again.postures, rm.postures)
    np.testing.assert_array_equal(again.tasks["reach"], rm.tasks["reach"])
    np.testing.assert_array_equal(again.edges, rm.edges)
    other, _ = grower.with_stops(max_rounds=3).grow(seed=1)
    n = min(len(other), len(rm))
    assert not np.array_equal(other.postures[:n], rm.postures[:n])


def test_checkpoint_and_resume_give_the_uninterrupted_map(grower, grown, tmp_path):
    rm, stats, _, _ = grown
    path = tmp_path / "reach.ckpt"
    part, s1 = grower.with_stops(max_rounds=3).grow(seed=0, checkpoint=path)
    assert s1.rounds == 3 and path.exists()
    full, s2 = grower.grow(seed=0, checkpoint=path, resume=True)
    assert s2.rounds == 6 and len(s2.history) == 6
    for a, b in (
        (full.postures, rm.postures),
        (full.tasks["reach"], rm.tasks["reach"]),
        (full.trials, rm.trials),
        (full.successes, rm.successes),
        (full.edges, rm.edges),
    ):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(nj.InvalidParameterError, match="another build"):
        grower.grow(seed=5, checkpoint=path, resume=True)


def test_the_first_round_keeps_one_seed(grower, spec):
    """By default a map grows from one node, the first round's lowest-cost result (``first_nodes=1``, issue 13)."""
    every, _ = grower.with_stops(max_rounds=1).grow(seed=0)  # the module's grower keeps all (first_nodes=None)
    one, _ = Grower(spec, dataclasses.replace(grower.settings, first_nodes=1, max_rounds=1)).grow(seed=0)
    assert len(one) == 1 and len(every) > 1
    np.testing.assert_array_equal(one.postures[0], every.postures[0])
    assert every.costs[0] == every.costs.min()
    assert GrowSettings().first_nodes == 1
    with pytest.raises(nj.InvalidParameterError, match="first_nodes"):
        GrowSettings(first_nodes=0)


def test_stop_rules(grower):
    rm, stats = grower.with_stops(max_nodes=4, max_rounds=None).grow(seed=0)
    assert len(rm) == 4 and stats.stop_reason == "max_nodes"
    rm, stats = grower.with_stops(target_coverage=0.05).grow(seed=0)
    assert stats.stop_reason == "covered" and stats.coverage >= 0.05
    with pytest.raises(nj.InvalidParameterError):
        grower.with_stops(popsize=8)


def test_settings_and_spec_are_validated(toy, spec):
    with pytest.raises(nj.InvalidParameterError):
        GrowSettings(popsize=0)
    with pytest.raises(nj.InvalidParameterError):
        GrowSettings(target_coverage=1.5)
    with pytest.raises(nj.InvalidParameterError):
        MapSpec("m", toy, spec.cost, spec.task, (0.5, 0), (0.4, 1), D)
    with pytest.raises(nj.ShapeError):
        MapSpec("m", toy, spec.cost, spec.task, (0, 0, 0), (1, 1, 1), D)
    with pytest.raises(nj.InvalidParameterError):
        MapSpec("m", toy, nj.compose({BUILD_TERM: costs.home_posture(toy)}), spec.task, (0, 0), (1, 1), D)


# ------------------------------------------------------------ edge checker
@pytest.fixture(scope="module")
def checker(toy, world):
    return EdgeChecker(toy, max_step=0.02, world=world, point_buckets=(64, 256))


def sweep_edges():
    """Straight arm (tip segment 0.6..0.9 m from the base) swept about j0.

    The ball lies at angle atan2(0.1, 0.55) = 0.18 rad, 0.559 m out: a sweep
    across that angle hits it, sweeps away from it do not. The last edge has
    the tip segment pitched down 0.6 rad and swings it from beside the table
    into the table top.
    """
    qa = np.array([[-0.6, 0, 0], [-0.6, 0, 0], [0.6, 0, 0], [-1.2, 0, 0.6]])
    qb = np.array([[0.9, 0, 0], [-0.2, 0, 0], [1.2, 0, 0], [-0.3, 0, 0.6]])
    return qa, qb


def test_checker_finds_the_blocked_segment_as_a_dense_check_does(checker, toy_fk, world):
    qa, qb = sweep_edges()
    ok = checker.check(qa, qb)
    s = np.linspace(0, 1, 401)[None, :, None]
    dense = (qa[:, None] + s * (qb - qa)[:, None]).reshape(-1, 3)
    ref = np.all(fk_contacts(toy_fk, dense, world).reshape(len(qa), -1) >= 0, axis=1)
    np.testing.assert_array_equal(ok, ref)
    np.testing.assert_array_equal(ok, [False, True, True, False])  # the last dips into the table
    assert segment_points(qa, qb, 0.02).tolist() == [76, 21, 31, 46]


def test_checker_adapters_worlds_and_no_recompile(checker, toy):
    qa, qb = sweep_edges()
    edge_ok, key = checker.for_world()  # the checker's world: ball in the way
    traces = checker.n_traces
    assert edge_ok(qa, qb).tolist() == [False, True, True, False]
    away = nj.move(toy, checker.default_world, "ball", pos=(0.0, 0.6, 0.5))
    edge_ok_away, key_away = checker.for_world(away)
    assert edge_ok_away(qa, qb).tolist() == [True, True, True, False]
    assert checker(qa, qb, key).tolist() == [False, True, True, False]
    assert checker(qa, qb, key_away).tolist() == [True, True, True, False]
    assert checker(qa, qb, None).tolist() == [False, True, True, False]
    assert checker.n_traces == traces  # moving the ball is data, not a new program
    with pytest.raises(nj.UnknownNameError):
        checker(qa, qb, b"not a registered world")
    with pytest.raises(nj.ShapeError):
        checker.check(qa, qb[:, :2])
    assert checker.check(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)


def test_a_warmed_checker_checks_without_compiling_and_counts_nothing(toy, world):
    import threading

    fresh = EdgeChecker(toy, max_step=0.02, world=world, point_buckets=(256,))
    warming = threading.Thread(target=fresh.warm)  # what build_map does while the map grows
    warming.start()
    warming.join()
    assert fresh.n_traces == 1
    assert (fresh.n_calls, fresh.n_points, fresh.n_edges, fresh.n_blocked) == (0, 0, 0, 0)
    qa, qb = sweep_edges()
    assert fresh.check(qa, qb).tolist() == [False, True, True, False]
    assert fresh.n_traces == 1 and fresh.n_points == 174  # the program warm made, no other


def test_checker_chunks_calls_larger_than_its_largest_bucket(checker):
    qa, qb = sweep_edges()
    reps = 6  # 6 x 174 points > 256: several chunks
    ok = checker.check(np.tile(qa, (reps, 1)), np.tile(qb, (reps, 1)))
    assert ok.tolist() == [False, True, True, False] * reps


def test_checker_reports_its_progress_chunk_by_chunk(checker, toy, world):
    qa, qb = np.tile(sweep_edges()[0], (6, 1)), np.tile(sweep_edges()[1], (6, 1))  # 6 x 174 points: chunks
    reports: list[tuple[int, int]] = []
    edges, blocked = checker.n_edges, checker.n_blocked
    ok = checker.check(qa, qb, progress=lambda done, total: reports.append((done, total)))
    assert ok.tolist() == [False, True, True, False] * 6
    assert reports[0] == (0, 24) and reports[-1] == (24, 24) and len(reports) >= 3
    assert all(b[0] > a[0] and b[1] == 24 for a, b in zip(reports, reports[1:]))
    assert (checker.n_edges - edges, checker.n_blocked - blocked) == (24, 12)
    # the planner's call form takes it too; segments split into pieces count once, when their last piece is done
    small = EdgeChecker(toy, max_step=0.02, world=world, point_buckets=(16,))
    reports.clear()
    key = small.register(world)
    ok = small(qa[:4], qb[:4], key, progress=lambda done, total: reports.append((done, total)))
    assert ok.tolist() == [False, True, True, False]
    assert reports[0] == (0, 4) and reports[-1] == (4, 4) and len(reports) > 5  # 174 points in 14-step pieces
    assert [d for d, _ in reports] == sorted(d for d, _ in reports)
    reports.clear()
    assert small.check(np.zeros((0, 3)), np.zeros((0, 3)), progress=reports.append).shape == (0,) and not reports
    with pytest.raises(nj.InvalidParameterError, match="progress"):
        checker.check(qa, qb, progress="yes")


def test_grow_reports_each_round_to_a_progress_function(grower):
    rows: list[dict] = []
    rm, stats = grower.with_stops(max_rounds=2).grow(seed=0, progress=rows.append)
    assert [r["round"] for r in rows] == [1, 2]
    for row, hist in zip(rows, stats.history):
        assert {k: row[k] for k in hist} == hist
        assert row["max_nodes"] == grower.settings.max_nodes and row["initial_nodes"] == 0
    assert rows[-1]["nodes"] == stats.nodes == len(rm)
    assert rows[-1]["success_rate"] == stats.success_rate
    with pytest.raises(nj.InvalidParameterError, match="progress"):
        grower.grow(seed=0, progress="yes")


def test_the_checker_traces_with_its_own_loop_mode(toy, world, monkeypatch):
    """The edge checker's program walks the depths its own way (``CHECKER_LOOP``) whatever the platform's default."""
    from ngik_jax.geometry import treefk
    from roadmap.planning import checker as checker_module

    seen = []
    original = treefk.default_loop
    monkeypatch.setattr(treefk, "PLATFORM_LOOP", {})  # every platform's default: the unrolled depths
    monkeypatch.setattr(treefk, "_LOOP", None)
    monkeypatch.setattr(treefk, "default_loop", lambda platform=None: seen.append(original(platform)) or seen[-1])
    chk = EdgeChecker(toy, max_step=0.02, world=world, point_buckets=(16,))
    qa, qb = sweep_edges()
    assert chk.check(qa[1:2], qb[1:2]).tolist() == [True]
    assert seen and set(seen) == {checker_module.CHECKER_LOOP}
    assert original() == "unroll"  # outside the checker's trace


def test_checker_with_a_hard_cost_term(toy, world):
    ignore_ball = costs.collision(toy, ignore=("ball",))
    chk = EdgeChecker(toy, ignore_ball, check_pairs=False, max_step=0.02, world=world, point_buckets=(256,))
    qa, qb = sweep_edges()
    assert chk.check(qa, qb).tolist() == [True, True, True, False]  # the ball no longer counts, the table does
    with pytest.raises(nj.InvalidParameterError):
        EdgeChecker(toy, nj.compose(home=costs.home_posture(toy)))
    with pytest.raises(nj.InvalidParameterError):
        EdgeChecker(toy, check_pairs=False)
