"""The gradient polish: terms' differentiability, Solver(polish=...), Solver.polish.

Everything runs on the shipped two-link arm (two hinges, a ball it can hit):
each Solver compiles in seconds and is built once per module.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ngik_jax as nj
from ngik_jax import costs
from ngik_jax.polish import GRADIENT_EVALS, polish_settings, worst_case_evals

TARGET = (0.25, 0.4, 0.0)  # reachable by the tip, clear of the ball at (0.5, 0.3, 0)
SEARCH_EVALS = 160  # xNES stops well short on purpose


def settings(polish: str = "none", steps: int = 30) -> dict:
    """Solver settings: the same short search whatever the polish (its budget on top)."""
    extra = worst_case_evals(polish_settings(polish, steps=steps), 2)
    return dict(popsize=8, max_evals=SEARCH_EVALS + extra, patience_evals=None, polish=polish, polish_steps=steps)


GATE = 0.2  # the hard gate's shoulder limit (rad); TARGET's optimum needs the shoulder at 0.35


@pytest.fixture(scope="module")
def arm():
    return nj.robots.two_link_arm()


def tip(arm, q) -> np.ndarray:
    return np.asarray(nj.forward(arm, np.asarray(q, np.float32), contacts=False).pos(arm.frame("tip")))


@pytest.fixture(scope="module")
def smooth_cost(arm):
    # home's weight is small, so the optimum is within microns of the target
    return nj.compose(home=costs.home_posture(arm, weight=0.01), reach=costs.position(arm, "tip", TARGET, weight=1e4))


@pytest.fixture(scope="module")
def solvers(arm, smooth_cost):
    return {p: nj.Solver(arm, smooth_cost, **settings(p)) for p in ("none", "lbfgs")}


@pytest.fixture(scope="module")
def solved(solvers):
    return {p: s.solve(seed=3) for p, s in solvers.items()}


def gate_term():
    """Hard pass/fail: shoulder <= GATE (a black box: not differentiable)."""
    return costs.term(lambda poses, q, w, p: (q[0] > p).astype(jnp.float32), jnp.float32(GATE), hard=True, weight=1e3)


# --------------------------------------------------------------------- terms
def test_library_terms_know_they_are_differentiable_and_a_users_term_opts_in(arm):
    for t in (
        costs.home_posture(arm),
        costs.position(arm, "tip", TARGET),
        costs.orientation(arm, "tip"),
        costs.pointing(arm, "tip", TARGET),
        costs.repel(arm, "tip", TARGET, min_distance=0.1),
        costs.joint_inequalities(arm, ["shoulder", "elbow"], [[1.0, 1.0]], upper=[1.0]),
    ):
        assert t.differentiable and t.gradient_fn is t.fn
    count = costs.collision(arm)
    assert not count.differentiable and count.gradient_fn is None
    assert costs.collision(arm, depth_weight=100.0).gradient_fn is not None
    assert costs.collision(arm, barrier=0.01).gradient_fn is not None
    user = costs.term(lambda poses, q, w, p: jnp.sum(q**2))
    assert not user.differentiable and user.gradient_fn is None
    assert costs.term(lambda poses, q, w, p: jnp.sum(q**2), differentiable=True).differentiable


def test_differentiable_part_keeps_the_smooth_terms_and_the_surrogates(arm):
    cost = nj.compose(home=costs.home_posture(arm), gate=gate_term(), collision=costs.collision(arm, barrier=0.05))
    part = cost.differentiable_part()
    assert part.names == ("home", "collision") and part.hard_names == ()
    assert cost.nondifferentiable_names == ("gate", "collision")
    assert nj.compose(gate=gate_term(), collision=costs.collision(arm)).differentiable_part() is None
    # the barrier: zero beyond its width, ((width - gap) / width)^2 per pair within it
    q, world = np.zeros(2, np.float32), nj.default_world(arm)
    far = nj.move(arm, world, "ball", pos=(0.3, 0.3, 0.0))
    near = nj.move(arm, world, "ball", pos=(0.3, 0.08, 0.0))  # 0.01 m from both links (at the elbow)
    value = lambda w: float(part.evaluate(nj.forward(arm, q, w), q, w, cost.params, cost.weights).terms["collision"])
    assert value(far) == 0.0
    assert value(near) == pytest.approx(2 * (0.04 / 0.05) ** 2, rel=1e-3)


def test_term_rejects_bad_differentiability_settings():
    f = lambda poses, q, w, p: jnp.sum(q)
    with pytest.raises(nj.InvalidParameterError, match="differentiable must be True or False"):
        costs.term(f, differentiable="yes")
    with pytest.raises(nj.InvalidParameterError, match="surrogate must be a callable"):
        costs.term(f, surrogate=3.0)
    with pytest.raises(nj.InvalidParameterError, match="needs no surrogate"):
        costs.term(f, differentiable=True, surrogate=f)


# --------------------------------------------------------------------- solver
def test_polish_finishes_what_the_search_leaves_and_counts_its_evaluations(arm, solvers, solved):
    plain, polished = solved["none"], solved["lbfgs"]
    err = lambda r: float(np.linalg.norm(tip(arm, r.q) - TARGET))
    assert err(plain) > 5e-4  # the short search stops most of a millimetre away
    assert err(polished) < 2e-5 and err(polished) < 0.01 * err(plain)
    assert polished.cost < 0.6 * plain.cost and polished.terms["reach"] < 1e-3 * plain.terms["reach"]
    # the search part is the same run: polish only comes after
    assert polished.search_cost == plain.cost
    np.testing.assert_array_equal(polished.history_cost, plain.history_cost)
    assert polished.polish_steps > 0 and polished.polish_evals > 0
    assert polished.n_evals == plain.n_evals + polished.polish_evals
    assert polished.polish_evals <= solvers["lbfgs"].polish_budget == 30 * (8 + GRADIENT_EVALS)
    assert plain.n_evals < polished.best_eval <= polished.n_evals
    # each step: `trials` evaluations, each accepted step's gradient GRADIENT_EVALS (the start's too)
    trials = 8
    assert polished.polish_evals >= polished.polish_steps * (trials + GRADIENT_EVALS)


def test_none_is_exactly_the_search_alone(arm, smooth_cost, solvers, solved):
    default = nj.Solver(arm, smooth_cost, popsize=8, max_evals=SEARCH_EVALS, patience_evals=None).solve(seed=3)
    plain = solved["none"]
    for field in ("q", "cost", "n_evals", "best_eval", "history_cost", "history_evals", "stop_reason"):
        np.testing.assert_array_equal(getattr(default, field), getattr(plain, field))
    assert plain.search_cost == plain.cost and plain.polish_steps == 0 and plain.polish_evals == 0


def test_batched_polish_has_per_problem_targets_and_matches_single_solves(arm, smooth_cost, solvers):
    solver = solvers["lbfgs"]
    targets = np.array([TARGET, (0.1, -0.45, 0.0), (-0.3, 0.3, 0.0)], np.float32)
    problems = solver.stack([solver.problem(params={"reach": {"target": t}}) for t in targets])
    batch = solver.solve_batch(np.zeros((3, 2)), seed=5, problems=problems)
    for i, t in enumerate(targets):
        assert np.linalg.norm(tip(arm, batch.q[i]) - t) < 2e-5
    key = jax.random.fold_in(jax.random.key(5), 1)  # problem 1's key in the batch
    one = solver.solve(np.zeros(2), key=key, params={"reach": {"target": targets[1]}})
    np.testing.assert_allclose(one.q, batch.q[1], atol=1e-5)
    np.testing.assert_allclose(one.cost, batch.cost[1], rtol=1e-3, atol=1e-7)
    # a batched program rounds its matrix products in another order than a single one (xNES's
    # exponential is matrix products), so the search ends a few ulps apart and L-BFGS may take
    # a few steps more or fewer to the same posture
    assert abs(int(one.polish_steps) - int(batch.polish_steps[1])) <= 3


def test_polish_holds_the_joint_limits(arm, smooth_cost, solvers):
    # a target beyond the shoulder's limit (2 rad): the optimum sits on the limit
    solver = solvers["lbfgs"]
    target = np.array([0.6 * np.cos(2.3), 0.6 * np.sin(2.3), 0.0], np.float32)
    res = solver.solve(seed=1, params={"reach": {"target": target}})
    assert res.polish_steps > 0 and res.cost <= res.search_cost
    assert -2.0 <= res.q[0] <= 2.0
    assert res.q[0] == pytest.approx(2.0, abs=1e-4)


def test_a_hard_black_box_constraint_is_never_broken(arm, smooth_cost, solvers):
    gated = smooth_cost + nj.compose(gate=gate_term())
    res = nj.Solver(arm, gated, **settings("lbfgs")).solve(seed=3)
    assert bool(res.feasible) and res.q[0] <= GATE
    assert res.cost <= res.search_cost
    # the gradient of the smooth part alone would take the shoulder past the gate
    free = solvers["lbfgs"].polish(res.q[None])
    assert free.q[0, 0] > GATE + 0.05


@pytest.mark.parametrize("method", ["lbfgs", "newton"])
def test_the_polish_never_adds_a_contact(arm, method):
    # the target is inside the ball: the smooth part pulls the tip into it
    world = nj.default_world(arm)
    inside = (0.5, 0.3, 0.0)
    smooth = nj.compose(home=costs.home_posture(arm), reach=costs.position(arm, "tip", inside, weight=1e4))
    cost = smooth + nj.compose(collision=costs.collision(arm, weight=1e3))
    res = nj.Solver(arm, cost, **settings(method)).solve(seed=2)
    assert bool(res.feasible) and res.terms["collision"] == 0.0
    assert res.cost <= res.search_cost
    free = nj.Solver(arm, smooth, polish="lbfgs").polish(res.q[None])
    assert float(nj.forward(arm, free.q[0], world).contact_dist.min()) < 0.0  # unchecked, it would touch


def test_a_cost_without_differentiable_terms_is_left_as_the_search_found_it(arm):
    black_box = costs.term(
        lambda poses, q, w, p: jnp.sum((poses.pos(arm.frame("tip")) - p) ** 2),
        jnp.asarray(TARGET, jnp.float32),
        weight=1e4,
    )
    cost = nj.compose(reach=black_box, gate=gate_term())
    # no differentiable part: no polish budget, the same search budget as without polish
    plain, polished = (
        nj.Solver(arm, cost, popsize=8, max_evals=SEARCH_EVALS, patience_evals=None, polish=p).solve(seed=3)
        for p in ("none", "lbfgs")
    )
    for field in ("q", "cost", "n_evals", "best_eval", "feasible"):
        np.testing.assert_array_equal(getattr(plain, field), getattr(polished, field))
    assert polished.polish_evals == 0
    with pytest.raises(nj.InvalidParameterError, match="no differentiable part"):
        nj.Solver(arm, cost, polish="lbfgs").polish(np.zeros((1, 2)))


@pytest.mark.parametrize("method", ["lbfgs", "newton", "adam"])
def test_every_method_polishes_from_afar_and_never_ends_above_its_start(arm, smooth_cost, solvers, method):
    solver = solvers["lbfgs"] if method == "lbfgs" else nj.Solver(arm, smooth_cost, **settings(method))
    starts = np.array([[0.0, 0.0], [0.5, 1.0], [-1.0, -0.5]])
    res = solver.polish(starts)
    assert np.all(res.cost <= res.search_cost)
    # Adam's steps are about its learning rate (0.01 rad): 30 of them only start the way from afar
    assert np.all(res.cost < {"lbfgs": 1e-3, "newton": 1e-3, "adam": 0.8}[method] * res.search_cost)
    assert np.all(res.n_evals == 1 + res.polish_evals)
    assert set(res.stop_reason_name()) <= {"max_evals", "patience"}


def test_bad_polish_settings_fail_clearly(arm, smooth_cost):
    with pytest.raises(nj.UnknownNameError, match="lbfgs"):
        nj.Solver(arm, smooth_cost, polish="bfgs")
    with pytest.raises(nj.InvalidParameterError, match="polish must be one of"):
        nj.Solver(arm, smooth_cost, polish=None)
    with pytest.raises(nj.InvalidParameterError, match="polish_steps must be an integer >= 1"):
        nj.Solver(arm, smooth_cost, polish="lbfgs", polish_steps=0)
    with pytest.raises(nj.InvalidParameterError, match="polish_trials must be an integer"):
        nj.Solver(arm, smooth_cost, polish="lbfgs", polish_trials=2.5)
    with pytest.raises(nj.InvalidParameterError, match="polish_shrink must be > 1"):
        nj.Solver(arm, smooth_cost, polish="lbfgs", polish_shrink=1.0)
    with pytest.raises(nj.InvalidParameterError, match="polish_lr must be > 0"):
        nj.Solver(arm, smooth_cost, polish="adam", polish_lr=-0.1)
    with pytest.raises(nj.InvalidParameterError, match="less than one generation"):
        nj.Solver(arm, smooth_cost, popsize=8, max_evals=300, polish="lbfgs")  # 30 steps need 330
    with pytest.raises(nj.ShapeError, match=r"\(P, 2\)"):
        nj.Solver(arm, smooth_cost).polish(np.zeros(2))
