"""Tests of ngik_jax.optimizers: the ask/tell contract, the algorithms, the driver.

Small dimensions and budgets; every jitted program is built once per module
(fixtures) and reused across assertions.
"""

from __future__ import annotations

import doctest

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from ngik_jax.errors import (
    InvalidParameterError,
    ShapeError,
    UnknownNameError,
)
from ngik_jax.optimizers import (
    OPTIMIZERS,
    STOP_PATIENCE,
    STOP_SIGMA_TOL,
    make_optimizer,
    minimize,
    nelder_mead,
    sir,
    sird,
    stop_reason_name,
    xnes,
)
from ngik_jax.optimizers import driver as driver_module
from ngik_jax.optimizers.sir import effective_sample_size, systematic_resample
from ngik_jax.optimizers.xnes import expm_symmetric, rank_utilities, utility_weights

D = 3
SETTINGS = {
    "xnes": {"popsize": 8},
    "sir": {"popsize": 16},
    "sird": {"popsize": 16},
    "mh": {"popsize": 2},
    "nelder_mead": {},
}
BUDGET = {"xnes": 800, "sir": 3200, "sird": 3200, "mh": 2000, "nelder_mead": 800}
DETERMINISTIC = {"nelder_mead"}  # its ask ignores the key (documented)
TARGETS = jnp.array([[0.3, -0.2, 0.1], [-0.1, 0.25, 0.0], [0.2, 0.1, -0.3]])
STARTS = TARGETS + jnp.array([-0.1, 0.1, 0.1])


def sphere(X, target):
    """Shifted sphere, (n, d) -> (n,)."""
    return jnp.sum((X - target) ** 2, axis=-1)


def sphere_with_nan_half(X, target):
    """Shifted sphere that returns NaN on the half-space ``x_0 > target_0``.

    The minimum sits on the NaN region's boundary, so every optimizer samples
    into it near convergence.
    """
    return jnp.where(X[:, 0] > target[0], jnp.nan, sphere(X, target))


def test_registry_names():
    assert set(OPTIMIZERS) == {"xnes", "sir", "sird", "mh", "nelder_mead"}
    for name in OPTIMIZERS:
        opt = make_optimizer(name, D, **SETTINGS[name])
        assert opt.dim == D
        assert opt.name == name


def test_make_optimizer_rejects_bad_input():
    with pytest.raises(UnknownNameError, match="xnes"):
        make_optimizer("xnse", D)
    with pytest.raises(InvalidParameterError, match="popsze"):
        make_optimizer("sir", D, popsze=10)
    with pytest.raises(InvalidParameterError):
        make_optimizer("xnes", 0)
    with pytest.raises(InvalidParameterError):
        make_optimizer("xnes", D, popsize=1)
    with pytest.raises(InvalidParameterError):
        make_optimizer("nelder_mead", D, initial_step=-1.0)


# --------------------------------------------------------------------------
# Conformance over the registry.
# --------------------------------------------------------------------------


class Solver:
    """One optimizer with its jitted run over a batch of 3 problems, built once."""

    def __init__(self, name: str):
        self.name = name
        self.opt = make_optimizer(name, D, **SETTINGS[name])
        self.budget = BUDGET[name]
        stacked = jax.tree.map(lambda a: jnp.stack([a] * 3), self.opt.default_params())
        self.params = stacked

        def one(key, x0, target, params):
            return minimize(
                self.opt,
                sphere_with_nan_half,
                x0,
                key,
                data=target,
                params=params,
                max_evals=self.budget,
            )

        self.run = jax.jit(jax.vmap(one))

    def solve(self, seed: int):
        keys = jax.random.split(jax.random.key(seed), 3)
        return self.run(keys, STARTS, TARGETS, self.params)


@pytest.fixture(scope="module", params=sorted(OPTIMIZERS))
def solver(request):
    s = Solver(request.param)
    s.result = s.solve(0)
    return s


def test_result_shapes_and_counts(solver):
    r, opt = solver.result, solver.opt
    horizon = -(-solver.budget // opt.popsize)
    assert r.x.shape == (3, D)
    for field in (
        "cost",
        "n_evals",
        "best_eval",
        "n_gens",
        "n_nonfinite",
        "stop_reason",
    ):
        assert getattr(r, field).shape == (3,), field
    assert r.history_cost.shape == r.history_evals.shape == (3, horizon)
    assert np.all(r.n_evals <= solver.budget)
    assert np.all((r.best_eval >= 1) & (r.best_eval <= r.n_evals))
    assert np.all(r.history_evals[:, -1] == r.n_evals)
    assert np.all(np.diff(r.history_evals, axis=1) >= 0)
    assert np.all(np.diff(r.history_cost, axis=1) <= 0)
    np.testing.assert_array_equal(r.history_cost[:, -1], r.cost)
    assert all(stop_reason_name(c) in ("max_evals", "sigma_tol") for c in r.stop_reason)


def test_optimizes_each_problem_and_never_keeps_nan(solver):
    r = solver.result
    assert np.all(np.isfinite(r.x)) and np.all(np.isfinite(r.cost))
    start = jax.vmap(lambda x, t: sphere(x[None], t)[0])(STARTS, TARGETS)
    # Each problem is solved towards its own target (vmap over data works) ...
    assert np.all(r.cost < 1e-2 * start), (r.cost, start)
    assert np.all(np.abs(r.x - TARGETS) < 0.01)
    # ... and NaN samples were met, counted, and never became the best.
    assert np.all(r.n_nonfinite > 0)
    assert np.all(r.x[:, 0] <= TARGETS[:, 0])
    np.testing.assert_allclose(
        r.cost,
        jax.vmap(lambda x, t: sphere(x[None], t)[0])(r.x, TARGETS),
        rtol=1e-5,
        atol=1e-12,
    )


def test_same_key_same_result_other_key_other_result(solver):
    again = solver.solve(0)
    for a, b in zip(solver.result, again, strict=True):
        np.testing.assert_array_equal(a, b)
    other = solver.solve(1)
    if solver.name in DETERMINISTIC:
        np.testing.assert_array_equal(other.x, solver.result.x)
    else:
        assert np.all(np.any(other.x != solver.result.x, axis=1))


def _contract_trace(opt, p):
    """Two told generations (the first all NaN), then two asks with other keys.

    Returns per-generation ``(X, n_new, best_x, best_cost, spread)`` and the two
    final populations, computed in one jitted program.
    """
    state = opt.init(jax.random.key(0), STARTS[0], p)
    trace = []
    for gen in range(2):  # two: MH evaluates x0 itself first
        X, state = opt.ask(jax.random.key(10 + gen), state, p)
        n_new = opt.n_new_evals(state)
        costs = sphere(X, TARGETS[0]) if gen else jnp.full(opt.popsize, jnp.nan)
        state = opt.tell(X, costs, state, p)
        best_x, best_cost = opt.best(state)
        trace.append((X, n_new, best_x, best_cost, opt.spread(state)))
    X1, _ = opt.ask(jax.random.key(1), state, p)
    X2, _ = opt.ask(jax.random.key(2), state, p)
    return trace, X1, X2


def test_ask_tell_contract(solver):
    opt = solver.opt
    trace, X1, X2 = jax.jit(lambda p: _contract_trace(opt, p))(opt.default_params())
    for gen, (X, n_new, best_x, best_cost, spread) in enumerate(trace):
        assert X.shape == (opt.popsize, D) and best_x.shape == (D,)
        assert n_new.dtype == jnp.int32 and 1 <= int(n_new) <= opt.popsize
        assert spread.shape == () and np.isfinite(float(spread))
        # All-NaN costs never make a best; real costs do.
        assert np.isfinite(float(best_cost)) == (gen == 1)
    assert X1.shape == (opt.popsize, D) and np.all(np.isfinite(X1))
    if solver.name in DETERMINISTIC:
        np.testing.assert_array_equal(X1, X2)
    else:
        assert np.all(np.any(X1 != X2, axis=1))


# --------------------------------------------------------------------------
# xNES.
# --------------------------------------------------------------------------


def test_utilities_published_shape():
    u = utility_weights(300)
    assert abs(u.sum()) < 1e-12
    assert np.all(np.diff(u) <= 0)
    assert u[150:].max() == pytest.approx(-1 / 300)  # only the top half is rewarded
    costs = jnp.array([1.0, jnp.nan, 1.0, 0.0, jnp.inf])
    w = jnp.asarray(utility_weights(5), jnp.float32)
    got = rank_utilities(costs, w)
    # ranks: idx3 (0.0), idx0, idx2 (tie, index order), idx4 (inf), idx1 (NaN)
    np.testing.assert_allclose(got, w[jnp.array([1, 4, 2, 0, 3])])
    assert abs(float(got.sum())) < 1e-6


def test_expm_symmetric_matches_scipy():
    a = np.random.default_rng(0).normal(size=(6, 6))
    a = (a + a.T) / 4
    np.testing.assert_allclose(expm_symmetric(jnp.asarray(a)), scipy.linalg.expm(a), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("radius", [1e-5, 0.05, 0.7, 1.4, 3.0, 20.0, 60.0])
def test_expm_symmetric_exact_to_float32_at_every_scale(radius):
    """The series with scaling and squaring is as exact as the eigendecomposition it replaced.

    At d = 41 (the iCub's motors), from matrices far inside the no-squaring
    range to ones needing six squarings; the reference is float64 scipy of
    the same float32 input, the error relative to the result's norm.
    """
    rng = np.random.default_rng(int(radius * 1000))
    m = rng.normal(size=(41, 41))
    m = (m + m.T) / 2
    a = jnp.asarray(m * radius / np.abs(np.linalg.eigvalsh(m)).max(), jnp.float32)
    ref = scipy.linalg.expm(np.asarray(a, np.float64))
    scale = np.linalg.norm(ref, 2)
    got = np.asarray(jax.jit(expm_symmetric)(a), np.float64)
    w, v = np.linalg.eigh(np.asarray(a))
    by_eigh = (v * np.exp(w)) @ v.T  # float32 eigh, the former route
    err, err_eigh = np.abs(got - ref).max() / scale, np.abs(by_eigh - ref).max() / scale
    assert err < max(4 * err_eigh, 1e-6), (err, err_eigh)
    np.testing.assert_allclose(got, got.T)  # symmetric


def _rotated_ellipsoid(d: int, condition: float):
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    h = q @ np.diag(condition ** (np.arange(d) / (d - 1))) @ q.T
    h = jnp.asarray(h, jnp.float32)
    return lambda X, _: jnp.einsum("ni,ij,nj->n", X, h, X)


def test_xnes_learns_correlations_that_diagonal_nes_cannot():
    d = 8
    f = _rotated_ellipsoid(d, 1e6)
    x0 = jnp.ones(d)
    costs = {}
    for diagonal in (False, True):
        opt = xnes(d, diagonal=diagonal)
        run = jax.jit(lambda k, opt=opt: minimize(opt, f, x0, k, max_evals=5000, sigma_tol=0.0))
        costs[diagonal] = float(run(jax.random.key(1)).cost)
    start = float(f(x0[None], None)[0])
    assert costs[False] < 1e-9 * start
    assert costs[False] * 100 < costs[True], costs


def test_xnes_keeps_det_b_one_and_vmaps_over_params():
    d = 4
    opt = xnes(d)
    f = _rotated_ellipsoid(d, 1e3)

    def generations(key, params):
        def gen(state, k):
            X, state = opt.ask(k, state, params)
            return opt.tell(X, f(X, None), state, params), None

        state = opt.init(key, jnp.ones(d), params)
        return jax.lax.scan(gen, state, jax.random.split(key, 95))[0]

    sigma0 = jnp.array([0.4, 0.05])
    params = jax.tree.map(lambda a: jnp.stack([a, a]), opt.default_params())
    params = params._replace(sigma0=sigma0)
    states = jax.jit(jax.vmap(generations))(jax.random.split(jax.random.key(0)), params)
    np.testing.assert_allclose(np.abs(np.linalg.det(states.B)), 1.0, rtol=1e-4)
    assert not np.allclose(states.B[0], np.eye(d), atol=1e-2)  # B really adapted
    assert states.sigma[0] != states.sigma[1]
    assert np.all(states.best_cost < float(f(jnp.ones((1, d)), None)[0]))


# --------------------------------------------------------------------------
# SIR / SIRD.
# --------------------------------------------------------------------------


_SIR_TELLS = [
    (opt, jax.jit(opt.tell), always) for opt, always in ((sir(2, popsize=8), False), (sird(2, popsize=8), True))
]


@pytest.mark.parametrize(
    "weights",
    [
        [1, 1, 1, 1, 1, 1, 0.02, 0.02],  # ESS 6.08 > 6: keep
        [1, 1, 1, 1, 1, 0.7, 0.0, 0.0],  # ESS 5.92 < 6: resample
        [1, 1, 1, 1, 1, 1, 1, 1],  # ESS 8: keep
        [1, 0, 0, 0, 0, 0, 0, 0],  # ESS 1: resample
    ],
)
def test_sir_resamples_exactly_below_three_quarters_ess(weights):
    n = 8
    w = np.asarray(weights, np.float64) / np.sum(weights)
    ess = 1.0 / np.sum(w**2)
    assert abs(ess - 6.0) > 0.05  # each case is clearly on one side
    for opt, tell, always in _SIR_TELLS:
        p = opt.default_params()
        state = opt.init(jax.random.key(0), jnp.zeros(2), p)
        X = jnp.arange(2 * n, dtype=jnp.float32).reshape(n, 2)
        with np.errstate(divide="ignore"):
            state = state._replace(log_weights=jnp.asarray(np.log(w), jnp.float32))
        out = tell(X, jnp.zeros(n), state, p)  # equal costs: weights unchanged
        assert float(out.ess) == pytest.approx(ess, rel=1e-5)
        assert bool(out.resampled) == (always or ess < 0.75 * n)
        if bool(out.resampled):
            np.testing.assert_allclose(out.log_weights, np.full(n, -np.log(n)), rtol=1e-6)
            picked = np.asarray(out.particles[:, 0] // 2, int)
            assert np.all(w[picked] > 0)
        else:
            np.testing.assert_array_equal(out.particles, X)
            np.testing.assert_allclose(np.exp(out.log_weights), w, atol=1e-6)


def test_sir_weights_follow_costs_and_temperature():
    n = 8
    opt, tell, _ = _SIR_TELLS[0]
    p = opt.default_params()._replace(temperature=jnp.float32(0.5))
    state = opt.init(jax.random.key(0), jnp.zeros(2), p)
    costs = jnp.linspace(0.0, 0.3, n)
    out = tell(jnp.zeros((n, 2)), costs, state, p)
    expected = np.exp(-np.asarray(costs) / 0.5)
    expected /= expected.sum()
    assert not bool(out.resampled)  # ESS of these weights is above 6
    np.testing.assert_allclose(np.exp(out.log_weights), expected, rtol=1e-5)
    assert float(out.ess) == pytest.approx(1 / np.sum(expected**2), rel=1e-5)


def test_systematic_resampling_counts_are_floor_or_ceil():
    rng = np.random.default_rng(3)
    resample = jax.jit(systematic_resample)
    for trial in range(5):
        w = rng.dirichlet(np.ones(20) * 0.5)
        idx = resample(jax.random.key(trial), jnp.log(jnp.asarray(w, jnp.float32)))
        counts = np.bincount(np.asarray(idx), minlength=20)
        assert counts.sum() == 20
        assert np.all(counts >= np.floor(20 * w) - 1e-6)
        assert np.all(counts <= np.ceil(20 * w) + 1e-6)
    assert float(effective_sample_size(jnp.zeros(5))) == pytest.approx(5.0)


# --------------------------------------------------------------------------
# Nelder-Mead against scipy.
# --------------------------------------------------------------------------

_A = np.array([[3.0, 0.5, 0.2], [0.5, 2.0, 0.3], [0.2, 0.3, 1.0]])
_C = np.array([0.3, -0.2, 0.5])


def _nm_quadratic(X):
    """``(x - c)^T A (x - c)`` per row, in the dtype of ``X``."""
    a, c = jnp.asarray(_A, X.dtype), jnp.asarray(_C, X.dtype)
    return jnp.einsum("ni,ij,nj->n", X - c, a, X - c)


_NM3 = nelder_mead(3)


@jax.jit
def _nm3_generation(state, params):
    X, state = _NM3.ask(jax.random.key(0), state, params)
    return _NM3.tell(X, _nm_quadratic(X), state, params)


def _nm_iterate(params, n_iter):
    """Run 3-D Nelder-Mead from 0 with ``params`` for ``n_iter`` iterations.

    The coefficients are params, so one compiled generation serves both sets.
    """
    state = _NM3.init(jax.random.key(0), jnp.zeros(3), params)
    while int(state.n_iter) < n_iter:
        state = _nm3_generation(state, params)
    return state


@pytest.mark.parametrize("adaptive", [True, False])
def test_nelder_mead_follows_scipy_iteration_by_iteration(adaptive):
    n_iter = 40
    sim0 = np.vstack([np.zeros(3), 0.4 * np.eye(3)])
    ref = scipy.optimize.minimize(
        lambda x: float((x - _C) @ _A @ (x - _C)),
        np.zeros(3),
        method="Nelder-Mead",
        # scipy counts iterations from 1, so maxiter = n + 1 runs n of them.
        options={
            "adaptive": adaptive,
            "initial_simplex": sim0,
            "maxiter": n_iter + 1,
            "xatol": 0.0,
            "fatol": 0.0,
            "maxfev": 10**6,
        },
    )
    with jax.enable_x64(True):
        params = nelder_mead(3, adaptive=adaptive).default_params()
        state = _nm_iterate(params, n_iter)
        assert state.simplex.dtype == jnp.float64
        np.testing.assert_allclose(state.simplex, ref.final_simplex[0], atol=1e-12)
        np.testing.assert_allclose(state.costs, ref.final_simplex[1], rtol=1e-10)
        assert int(state.n_sequential_evals) == ref.nfev
        assert int(state.n_iter) == ref.nit - 1
    assert ref.nfev > 4 + n_iter  # expansions/contractions were exercised


def test_nelder_mead_minimum_matches_scipy_in_float32():
    f = lambda X, _: _nm_quadratic(X)
    r = jax.jit(lambda k: minimize(nelder_mead(3), f, jnp.zeros(3), k, max_evals=2000, sigma_tol=1e-5))(
        jax.random.key(0)
    )
    ref = scipy.optimize.minimize(
        lambda x: float((x - _C) @ _A @ (x - _C)),
        np.zeros(3),
        method="Nelder-Mead",
        options={"adaptive": True, "xatol": 1e-8, "fatol": 1e-14},
    )
    assert stop_reason_name(r.stop_reason) == "sigma_tol"
    np.testing.assert_allclose(r.x, ref.x, atol=1e-4)
    np.testing.assert_allclose(r.x, _C, atol=1e-4)


def test_nelder_mead_pads_vertex_evaluations():
    opt = nelder_mead(5)  # 6 vertices: one chunk of 4, one of 2 real rows
    p = opt.default_params()
    state = opt.init(jax.random.key(0), jnp.zeros(5), p)
    ask, tell = jax.jit(opt.ask), jax.jit(opt.tell)
    seen = []
    for _ in range(3):
        X, state = ask(jax.random.key(0), state, p)
        seen.append(int(opt.n_new_evals(state)))
        state = tell(X, jnp.sum(X**2, axis=1), state, p)
    assert seen == [4, 2, 4]
    assert int(state.n_iter) == 1 and int(state.phase) == 1


# --------------------------------------------------------------------------
# Driver: limits, noise, stop rules, validation.
# --------------------------------------------------------------------------


BOX = 0.1
DRIVER_TARGET = jnp.array([0.3, -0.2, 0.05])  # outside the box in x0 and x1


@pytest.fixture(scope="module")
def driver_runs():
    """Three xNES problems in one compiled batch, vmapped over limits and noise.

    0: inside the box [-0.1, 0.1]^3, no noise; 1: unbounded, no noise;
    2: unbounded, robustness noise 0.05.
    """
    opt = xnes(D)
    inf = jnp.inf

    def one(lower, upper, noise_std):
        return minimize(
            opt,
            sphere,
            jnp.zeros(D),
            jax.random.key(0),
            data=DRIVER_TARGET,
            lower=lower,
            upper=upper,
            noise_std=noise_std,
            max_evals=1000,
        )

    lower = jnp.array([[-BOX] * D, [-inf] * D, [-inf] * D])
    return jax.jit(jax.vmap(one))(lower, -lower, jnp.array([0.0, 0.0, 0.05]))


def test_limits_clip_the_result_and_penalise_outside(driver_runs):
    r = jax.tree.map(lambda a: a[0], driver_runs)
    assert np.all((r.x >= -BOX) & (r.x <= BOX))
    np.testing.assert_allclose(r.x, [BOX, -BOX, 0.05], atol=1e-3)
    np.testing.assert_allclose(r.cost, sphere(r.x[None], DRIVER_TARGET)[0], rtol=1e-5)
    # Unbounded, the same problem goes to the target itself.
    np.testing.assert_allclose(driver_runs.x[1], DRIVER_TARGET, atol=1e-4)


def test_noise_changes_samples_but_reported_cost_is_noise_free(driver_runs):
    r = driver_runs
    np.testing.assert_allclose(r.cost, sphere(r.x, DRIVER_TARGET), rtol=1e-5, atol=1e-9)
    # Noise-free: the history's best is the reported cost; noisy: it is not,
    # and the noisy run saw other costs altogether.
    assert r.history_cost[1, -1] == r.cost[1]
    assert r.history_cost[2, -1] != r.cost[2]
    assert np.any(r.history_cost[1] != r.history_cost[2])
    assert r.cost[2] < 0.01  # still a good posture for the expected cost


def test_aux_is_the_returned_points_own_without_and_with_noise():
    # has_aux: the objective's per-member output for x comes back with it;
    # under noise it is the noise-free re-evaluation, like cost.
    def with_aux(X, target):
        c = sphere(X, target)
        return c, {"offset": X - target, "close": c < 1e-3}

    def one(noise_std):
        return minimize(
            xnes(D),
            with_aux,
            jnp.zeros(D),
            jax.random.key(1),
            data=DRIVER_TARGET,
            noise_std=noise_std,
            max_evals=600,
            has_aux=True,
        )

    r = jax.jit(jax.vmap(one))(jnp.array([0.0, 0.05]))
    np.testing.assert_allclose(r.aux["offset"], r.x - DRIVER_TARGET, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(r.aux["close"], np.asarray(r.cost) < 1e-3)
    assert r.aux["close"].dtype == bool
    assert minimize(xnes(D), sphere, jnp.zeros(D), jax.random.key(1), data=DRIVER_TARGET, max_evals=60).aux is None


def test_aux_must_be_per_member():
    bad = lambda X, t: (sphere(X, t), jnp.zeros(3))
    with pytest.raises(InvalidParameterError, match="leading population axis"):
        minimize(xnes(D), bad, jnp.zeros(D), jax.random.key(0), data=DRIVER_TARGET, max_evals=60, has_aux=True)
    with pytest.raises(InvalidParameterError, match=r"\(costs, aux\)"):
        minimize(xnes(D), sphere, jnp.zeros(D), jax.random.key(0), data=DRIVER_TARGET, max_evals=60, has_aux=True)


def test_sigma_tol_stops_a_converged_run(driver_runs):
    assert int(driver_runs.stop_reason[1]) == STOP_SIGMA_TOL
    assert int(driver_runs.n_evals[1]) < 1000


def test_patience_stops_on_a_plateau():
    opt = xnes(D, popsize=10)
    flat = lambda X, _: jnp.ones(X.shape[0])
    r = minimize(
        opt,
        flat,
        jnp.zeros(D),
        jax.random.key(0),
        max_evals=10_000,
        patience_evals=95,
        sigma_tol=0.0,
        history_len=4,
    )
    assert int(r.stop_reason) == STOP_PATIENCE
    # The first evaluation sets the best; the rule fires at the end of the first
    # generation with n_evals - 1 >= 95, the 10th.
    assert int(r.best_eval) == 1 and int(r.n_evals) == 100 and int(r.n_gens) == 10
    # More generations than history slots: the last slot holds the final one.
    np.testing.assert_array_equal(r.history_evals, [10, 20, 30, 100])
    np.testing.assert_array_equal(r.history_cost, np.ones(4))


def test_minimize_validates_on_the_host():
    opt = xnes(D)
    key, x0 = jax.random.key(0), jnp.zeros(D)
    with pytest.raises(ShapeError):
        minimize(opt, sphere, jnp.zeros(D + 1), key)
    with pytest.raises(ShapeError):
        minimize(opt, sphere, x0, key, lower=jnp.zeros(2))
    with pytest.raises(InvalidParameterError):
        minimize(opt, sphere, x0, key, lower=jnp.ones(D), upper=jnp.zeros(D))
    with pytest.raises(InvalidParameterError):
        minimize(opt, sphere, x0, key, max_evals=opt.popsize - 1)
    with pytest.raises(InvalidParameterError):
        minimize(opt, sphere, x0, key, noise_std=-0.1)
    with pytest.raises(InvalidParameterError):
        minimize(opt, sphere, x0, key, params=sir(D).default_params())


def test_docstring_examples_run():
    import ngik_jax.optimizers as package

    for module in (driver_module, package):
        failures, _ = doctest.testmod(module)
        assert failures == 0, module.__name__


def test_xnes_default_rate_grows_with_the_population_and_converges_faster():
    from ngik_jax.optimizers.xnes import default_learning_rate, population_learning_rate

    d = 30
    assert float(xnes(d).default_params().eta_B) == pytest.approx(population_learning_rate(d, xnes(d).popsize))
    assert population_learning_rate(d, 10**6) == pytest.approx(0.3)  # capped
    big = xnes(d, popsize=120)
    assert float(big.default_params().eta_B) == pytest.approx(population_learning_rate(d, 120), rel=1e-6)
    assert float(big.default_params().eta_B) > 3 * default_learning_rate(d)
    paper = xnes(d, popsize=120, learning_rate="paper")
    assert float(paper.default_params().eta_B) == pytest.approx(default_learning_rate(d), rel=1e-6)
    f = _rotated_ellipsoid(d, 1e3)
    x0 = jnp.ones(d)
    run = jax.jit(lambda p: minimize(big, f, x0, jax.random.key(2), params=p, max_evals=12_000, sigma_tol=0.0))
    fast, slow = float(run(big.default_params()).cost), float(run(paper.default_params()).cost)
    assert fast < 0.1 * slow, (
        fast,
        slow,
    )  # measured: 2.6 against 69  # same budget, same compiled program: the rate alone


def test_xnes_rejects_a_bad_learning_rate():
    for bad in ("fast", -0.1, float("nan"), True):
        with pytest.raises(InvalidParameterError, match="learning_rate"):
            xnes(4, learning_rate=bad)


def test_minimize_refuses_ragged_input_by_name():
    """A ragged list used to reach NumPy's own ValueError in np.shape (found by test_fuzz in a fresh venv)."""
    opt = xnes(2)

    def f(X, _):
        return jnp.sum(X**2, axis=-1)

    for kw, name in ((dict(x0=[0.0, []]), "x0"), (dict(lower=[0.0, []]), "lower"), (dict(key=[1, [2]]), "key")):
        args = dict(x0=jnp.zeros(2), key=jax.random.key(0)) | kw
        x0, key = args.pop("x0"), args.pop("key")
        with pytest.raises(ShapeError, match=f"{name} must be a rectangular array"):
            minimize(opt, f, x0, key, **args)
