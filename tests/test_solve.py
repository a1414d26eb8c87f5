"""Tests of ngik_jax.Solver: NGIK solves, one and batched, on the toy arm and the iCub.

Every Solver is built once per module (fixtures) and reused: each one jits its
own programs, and compiles are the slow part on a small CPU.
"""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest

import ngik_jax as nj
from ngik_jax import costs
from ngik_jax.optimizers import OPTIMIZERS

# Postures of the toy arm (3 hinges) whose tip positions are reachable targets.
TOY_POSTURES = np.array([[0.4, -0.6, 0.5], [-0.7, 0.9, -0.4], [0.2, 0.3, 0.8]])


def within_limits(robot, q) -> bool:
    """``q`` inside the motor limits, up to float32 rounding of the limits (1e-6 rad)."""
    q = np.asarray(q, np.float64)
    return bool(np.all(q >= robot.lower - 1e-6) and np.all(q <= robot.upper + 1e-6))


def site_position(robot, q, site: str) -> np.ndarray:
    """Oracle: a site's world position at motor posture ``q``, by C MuJoCo."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos(np.asarray(q, float))
    mujoco.mj_kinematics(m, d)
    return d.site_xpos[m.site(site).id].copy()


@pytest.fixture(scope="module")
def toy_targets(toy):
    return np.stack([site_position(toy, q, "tip") for q in TOY_POSTURES])


@pytest.fixture(scope="module")
def reach(toy):
    """Toy cost: the tip to a point (m^2 x 100); the point is data."""
    return nj.compose(reach=costs.position(toy, "tip", (0.9, 0.0, 0.5), weight=100.0))


@pytest.fixture(scope="module")
def toy_solver(toy, reach):
    return nj.Solver(toy, reach, popsize=16, max_evals=2400, patience_evals=None, sigma_tol=1e-6)


def reach_params(reach, target) -> dict:
    return {"reach": dict(reach.params["reach"], target=np.asarray(target, np.float32))}


def tip_error(toy, q, target) -> float:
    return float(np.linalg.norm(site_position(toy, q, "tip") - target))


def test_same_seed_same_result_other_seed_differs(toy_solver, reach, toy_targets):
    p = reach_params(reach, toy_targets[0])
    a = toy_solver.solve(np.zeros(3), seed=7, params=p)
    b = toy_solver.solve(np.zeros(3), seed=7, params=p)
    c = toy_solver.solve(np.zeros(3), seed=8, params=p)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.cost == b.cost and a.best_eval == b.best_eval
    assert not np.array_equal(a.q, c.q)


def test_terms_are_weighted_and_raw_is_the_unweighted_value(toy, toy_solver, reach, toy_targets):
    target = toy_targets[1]
    res = toy_solver.solve(np.zeros(3), seed=3, params=reach_params(reach, target))
    squared = float(np.sum((site_position(toy, res.q, "tip") - target) ** 2))  # the term itself, m^2
    np.testing.assert_allclose(res.raw["reach"], squared, rtol=1e-3, atol=1e-9)
    np.testing.assert_allclose(res.terms["reach"], 100.0 * res.raw["reach"], rtol=1e-6)
    # at weight 0 the weighted term is 0; the raw value is still the tip's squared distance
    off = toy_solver.solve(np.zeros(3), seed=3, params=reach_params(reach, target), weights={"reach": 0.0})
    assert float(off.terms["reach"]) == 0.0 and float(off.cost) == 0.0
    far = float(np.sum((site_position(toy, off.q, "tip") - target) ** 2))
    assert far > 1e-3 and np.isclose(off.raw["reach"], far, rtol=1e-4)
    batch = toy_solver.solve_batch(np.zeros((2, 3)), seed=0)
    assert set(batch.raw) == {"reach"} and batch.raw["reach"].shape == (2,)
    np.testing.assert_allclose(batch.terms["reach"], 100.0 * batch.raw["reach"], rtol=1e-6)


def test_batch_with_a_target_per_problem_reaches_each(toy, toy_solver, reach, toy_targets):
    problems = toy_solver.stack([toy_solver.problem(params=reach_params(reach, t)) for t in toy_targets])
    res = toy_solver.solve_batch(np.zeros((3, 3)), seed=1, problems=problems)
    assert res.q.shape == (3, 3) and res.cost.shape == (3,)
    for i, target in enumerate(toy_targets):
        assert tip_error(toy, res.q[i], target) < 2e-3
    # each problem went to its own target, not to a shared one
    assert len({tuple(np.round(site_position(toy, q, "tip"), 2)) for q in res.q}) == 3
    assert np.all(res.n_evals <= 2400) and np.all(res.best_eval <= res.n_evals)


def test_batched_and_single_solve_agree_for_the_same_key(toy_solver, reach, toy_targets):
    keys = jax.vmap(jax.random.key)(np.arange(3, dtype=np.uint32) + 11)
    problems = toy_solver.stack([toy_solver.problem(params=reach_params(reach, t)) for t in toy_targets])
    Q0 = np.zeros((3, 3))
    batch = toy_solver.solve_batch(Q0, keys=keys, problems=problems)
    for i in range(3):
        one = toy_solver.solve(Q0[i], key=keys[i], params=reach_params(reach, toy_targets[i]))
        np.testing.assert_allclose(one.q, batch.q[i], atol=1e-4)
        np.testing.assert_allclose(one.cost, batch.cost[i], rtol=1e-3, atol=1e-7)


def test_every_registry_optimizer_optimizes_through_the_solver(toy, reach, toy_targets):
    p = reach_params(reach, toy_targets[2])
    # the cost at the start q = 0, where the tip is at (0.9, 0, 0.5)
    home_cost = 100.0 * float(np.sum((np.array([0.9, 0.0, 0.5]) - toy_targets[2]) ** 2))
    for name in OPTIMIZERS:
        solver = nj.Solver(toy, reach, name, popsize=16, max_evals=1600, patience_evals=None)
        res = solver.solve(np.zeros(3), seed=0, params=p)
        assert np.isfinite(res.cost), name
        assert res.cost < 0.05 * home_cost, (name, float(res.cost), home_cost)
        assert res.n_evals <= 1600, name
        assert within_limits(toy, res.q), name


def test_terms_are_those_of_the_returned_posture(toy, toy_solver, reach, toy_targets):
    # The terms come from the generation that found q (the optimizer's aux),
    # not from a second evaluation: they must still be q's own.
    p = reach_params(reach, toy_targets[2])
    res = toy_solver.solve(np.zeros(3), seed=1, params=p)
    again = toy_solver.evaluate(res.q[None], toy_solver.problem(params=p))
    np.testing.assert_allclose(res.terms["reach"], again.terms["reach"][0], rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(res.cost, sum(res.terms.values()), rtol=1e-6)
    assert bool(res.feasible) == bool(again.feasible[0])


def test_noise_changes_samples_but_reported_cost_is_noise_free(toy, reach, toy_targets):
    p = reach_params(reach, toy_targets[1])
    noisy = nj.Solver(toy, reach, popsize=16, max_evals=1600, patience_evals=None, noise_std=0.05)
    res = noisy.solve(np.zeros(3), seed=3, params=p)
    problem = noisy.problem(params=p)
    clean_cost = float(noisy.evaluate(res.q[None], problem).total[0])
    np.testing.assert_allclose(res.cost, clean_cost, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(res.terms["reach"], clean_cost, rtol=1e-5, atol=1e-9)
    # the best-so-far was ranked on noisy costs: its recorded (noisy) value is
    # not the posture's noise-free cost
    assert abs(float(res.history_cost[-1]) - clean_cost) > 1e-6
    # the noisy run still solved the task to about the noise level
    assert tip_error(toy, res.q, toy_targets[1]) < 0.05


def test_nan_region_is_never_the_best_and_is_counted(toy):
    # lower cost for larger q0, but NaN beyond q0 = 0.5: the best must stay at q0 <= 0.5
    def slope_with_nan(poses, q, world, params):
        return jax.numpy.where(q[0] > 0.5, jax.numpy.nan, (q[0] - 1.0) ** 2 + q[1] ** 2 + q[2] ** 2)

    cost = nj.compose(slope=costs.term(slope_with_nan))
    solver = nj.Solver(toy, cost, popsize=16, max_evals=1600, patience_evals=None)
    res = solver.solve(np.zeros(3), seed=0)
    assert np.isfinite(res.cost) and np.isfinite(res.history_cost).all()
    assert res.q[0] <= 0.5
    assert res.n_nonfinite > 0
    assert res.cost < 0.26  # close to the boundary optimum (0.5 - 1)^2 = 0.25


def test_bad_inputs(toy_solver):
    with pytest.raises(nj.ShapeError):
        toy_solver.solve(np.zeros(4))
    with pytest.raises(nj.ShapeError):
        toy_solver.solve_batch(np.zeros(3))
    with pytest.raises(nj.InvalidParameterError):
        toy_solver.solve(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(nj.UnknownNameError):
        toy_solver.solve(np.zeros(3), params={"no_such_term": {}})
    with pytest.raises(nj.InvalidParameterError, match="must be a ngik_jax.World"):
        toy_solver.solve(world={})  # used to reach JAX
    with pytest.raises(nj.InvalidParameterError, match="seed"):
        toy_solver.solve(seed=-1)


def test_evaluate_splits_a_batch_beyond_the_device_into_chunks_of_one_size(toy_solver, monkeypatch):
    """A batch larger than the device takes is evaluated in equal chunks (the last one padded): same values."""
    rng = np.random.default_rng(0)
    Q = rng.uniform(-1, 1, size=(11, 3))
    whole = toy_solver.evaluate(Q)
    monkeypatch.setattr(toy_solver, "evaluation_chunk", lambda: 4)
    sizes = []
    real = toy_solver._eval
    monkeypatch.setattr(toy_solver, "_eval", lambda q, p: sizes.append(q.shape[0]) or real(q, p))
    parts = toy_solver.evaluate(Q)
    assert sizes == [4, 4, 4]
    np.testing.assert_allclose(parts.total, whole.total, rtol=1e-6)
    for k in whole.terms:
        np.testing.assert_allclose(parts.terms[k], whole.terms[k], rtol=1e-6)
    assert parts.total.shape == (11,)


def test_requests_beyond_the_machine_are_refused_with_the_estimate(toy_solver, monkeypatch):
    from ngik_jax import checks

    with pytest.raises(nj.InvalidParameterError, match=r"a batch of 10000000000 problems .* needs about .* TiB"):
        toy_solver.check_batch_memory(10**10)
    monkeypatch.setattr(checks, "available_memory_bytes", lambda devices=None: (10_000, "memory of 1 test device"))
    with pytest.raises(nj.InvalidParameterError, match=r"a batch of 4 problems .* 1 test device available"):
        toy_solver.solve_batch(np.zeros((4, 3)))  # refused before anything compiles
    monkeypatch.setattr(checks, "host_memory_bytes", lambda: 10_000)
    with pytest.raises(
        nj.InvalidParameterError, match=r"Solver.evaluate on 1000 postures .*needs about .* host memory"
    ):
        toy_solver.evaluate(np.zeros((1000, 3)))


# ------------------------------------------------------------------ iCub
@pytest.fixture(scope="module")
def icub_reach():
    """One iCub Solver: right palm to a point (data), collision-free, near home."""
    robot = nj.robots.icub("table")
    cost = nj.compose(
        reach=costs.position(robot, "r_palm", (0.25, -0.15, 0.15), weight=1e4),
        collision=costs.collision(robot, weight=30.0),
        home=costs.home_posture(robot),
    )
    opt = nj.make_optimizer("xnes", robot.n_motors, popsize=200)
    fast = opt.default_params()._replace(eta_sigma=np.float32(0.15), eta_B=np.float32(0.15))
    solver = nj.Solver(robot, cost, opt, optimizer_params=fast, max_evals=24_000, patience_evals=None)
    return robot, cost, solver


def test_icub_hand_within_1cm_of_a_reachable_target_without_contacts(icub_reach):
    robot, cost, solver = icub_reach
    # a target the hand reaches at a collision-free posture near home: the
    # right palm there, by C MuJoCo
    q_goal = robot.home.copy()
    q_goal[robot.motor("r_shoulder_pitch")] -= 0.35
    q_goal[robot.motor("r_elbow")] -= 0.3
    target = site_position(robot, q_goal, "r_palm")
    assert target[2] > 0.1  # well above the table top (z = 0)
    p = {"reach": dict(cost.params["reach"], target=target.astype(np.float32))}
    res = solver.solve(robot.home, seed=0, params=p)
    assert np.linalg.norm(site_position(robot, res.q, "r_palm") - target) < 0.01
    assert bool(res.feasible) and float(res.terms["collision"]) == 0.0
    assert within_limits(robot, res.q)
    assert res.n_nonfinite == 0


def test_step_size_and_learning_rate_are_keywords_of_the_solver(toy, reach):
    from ngik_jax.optimizers.xnes import default_learning_rate, population_learning_rate

    default = nj.Solver(toy, reach, popsize=16)
    assert float(default.optimizer_params.eta_B) == pytest.approx(population_learning_rate(3, 16), rel=1e-6)
    tuned = nj.Solver(toy, reach, popsize=16, sigma0=0.2, eta=0.05)
    assert float(tuned.optimizer_params.sigma0) == pytest.approx(0.2)
    assert float(tuned.optimizer_params.eta_sigma) == float(tuned.optimizer_params.eta_B) == pytest.approx(0.05)
    paper = nj.Solver(toy, reach, popsize=16, eta="paper")
    assert float(paper.optimizer_params.eta_B) == pytest.approx(default_learning_rate(3), rel=1e-6)
    assert float(nj.Solver(toy, reach, "nelder_mead", sigma0=0.1).optimizer_params.initial_step) == pytest.approx(0.1)
    assert float(nj.Solver(toy, reach, "sir", sigma0=0.01).optimizer_params.sigma) == pytest.approx(0.01)
    for bad, match in (
        (dict(eta="fast"), "eta"),
        (dict(eta=0.0), "eta"),
        (dict(eta=float("nan")), "eta"),
        (dict(sigma0=-1.0), "sigma0"),
        (dict(sigma0="0.1"), "sigma0"),
    ):
        with pytest.raises(nj.InvalidParameterError, match=match):
            nj.Solver(toy, reach, popsize=16, **bad)
    with pytest.raises(nj.InvalidParameterError, match="only xNES"):
        nj.Solver(toy, reach, "nelder_mead", eta=0.1)


def test_ragged_keys_are_refused_by_name(toy_solver):
    with pytest.raises(nj.ShapeError, match="keys must be a rectangular array"):
        toy_solver.solve_batch(np.zeros((2, 3)), keys=[[1, 2], [3]])


def test_a_solve_records_each_term_per_generation_when_asked(toy, toy_solver, reach, toy_targets):
    cost = nj.compose(
        reach=costs.position(toy, "tip", (0.9, 0.0, 0.5), weight=100.0), home=costs.home_posture(toy, weight=0.01)
    )
    solver = nj.Solver(toy, cost, popsize=16, max_evals=1600, patience_evals=None, sigma_tol=1e-6, history_terms=True)
    params = {
        "reach": dict(cost.params["reach"], target=toy_targets[0].astype(np.float32)),
        "home": cost.params["home"],
    }
    problems = solver.stack([solver.problem(params=params)] * 2)
    res = solver.solve_batch(np.zeros((2, 3)), seed=2, problems=problems)
    assert set(res.history_terms) == set(res.history_raw) == {"reach", "home"}
    for k in ("reach", "home"):
        assert res.history_terms[k].shape == res.history_raw[k].shape == res.history_cost.shape == (2, 100)
        np.testing.assert_array_equal(res.history_terms[k][:, -1], res.terms[k])  # ends at the result's terms
        np.testing.assert_array_equal(res.history_raw[k][:, -1], res.raw[k])
    total = res.history_terms["reach"] + res.history_terms["home"]
    # the terms of the best so far, generation by generation: they sum to the best cost
    np.testing.assert_allclose(total, res.history_cost, rtol=1e-5)
    assert np.all(np.diff(res.history_cost, axis=1) <= 0) and np.all(res.history_cost[:, -1] == res.cost)
    assert np.all(res.history_terms["reach"][:, 0] > 1e3 * res.terms["reach"])  # the search made progress
    # when the tip came within 1 mm of the target, and how many evaluations that took
    reached = res.history_raw["reach"] < 1e-6
    assert reached[:, -1].all() and not reached[:, 0].any()
    first = np.argmax(reached, axis=1)
    assert np.all(res.history_evals[np.arange(2), first] < res.n_evals)
    one = solver.solve(np.zeros(3), seed=2, params=params)  # one problem: (H,) per term
    assert one.history_terms["reach"].shape == (100,) and one.history_terms["reach"][-1] == one.terms["reach"]
    # the polish alone: the start's and the final terms
    pol = solver.polish(np.zeros((2, 3)), problems=problems)
    assert pol.history_terms["reach"].shape == (2, 2)
    np.testing.assert_array_equal(pol.history_terms["reach"][:, -1], pol.terms["reach"])
    # off by default; refused when not a bool
    assert toy_solver.solve(np.zeros(3)).history_terms is None
    with pytest.raises(nj.InvalidParameterError, match="history_terms"):
        nj.Solver(toy, cost, popsize=16, history_terms=1)
    with pytest.raises(nj.InvalidParameterError, match="history_aux"):
        nj.optimizers.minimize(
            solver.optimizer, lambda X, d: X.sum(1), np.zeros(3), jax.random.key(0), max_evals=32, history_aux=True
        )
