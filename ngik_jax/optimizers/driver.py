"""Run any :class:`~ngik_jax.optimizers.base.Optimizer` to a stop, on device.

:func:`minimize` runs the whole ask / evaluate / tell loop inside one
``jax.lax.while_loop``: no host round trip per generation. It is a pure JAX
function of its array arguments, so it composes with ``jax.jit`` and
``jax.vmap`` (over keys, start points, objective data, optimizer params, noise
levels, limits); a batch of problems stops when its last member stops, the
others keeping their final state.

>>> import jax, jax.numpy as jnp
>>> from ngik_jax.optimizers import make_optimizer, minimize
>>> opt = make_optimizer("xnes", 2)
>>> sphere = lambda X, data: jnp.sum((X - data) ** 2, axis=-1)
>>> res = minimize(opt, sphere, jnp.zeros(2), jax.random.key(0),
...                data=jnp.array([0.3, -0.2]), max_evals=600)
>>> bool(res.cost < 1e-6), stop_reason_name(res.stop_reason)
(True, 'sigma_tol')
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ngik_jax.checks import check_int, shape_of
from ngik_jax.errors import InvalidParameterError, ShapeError
from ngik_jax.optimizers import refine as _refine
from ngik_jax.optimizers.base import Optimizer, Params, sanitize_costs
from ngik_jax.optimizers.refine import Refine

__all__ = [
    "MAX_EVALS",
    "MinimizeResult",
    "minimize",
    "STOP_REASONS",
    "STOP_RUNNING",
    "STOP_MAX_EVALS",
    "STOP_PATIENCE",
    "STOP_SIGMA_TOL",
    "stop_reason_name",
]

Array = jax.Array
Objective = Callable[[Array, Any], Array]

STOP_RUNNING = 0
STOP_MAX_EVALS = 1
STOP_PATIENCE = 2
STOP_SIGMA_TOL = 3
#: Host-side names of the ``stop_reason`` codes.
STOP_REASONS: dict[int, str] = {
    STOP_RUNNING: "running",
    STOP_MAX_EVALS: "max_evals",
    STOP_PATIENCE: "patience",
    STOP_SIGMA_TOL: "sigma_tol",
}


MAX_EVALS = 2**31 - 2**21
"""Most evaluations one run may be given (the counters are int32; room for one more generation)."""
_MAX_EVALS = MAX_EVALS  # the old private name
_MAX_HISTORY = 65_536  # default history slots at most (the last slot then holds the final value)


class MinimizeResult(NamedTuple):
    """Outcome of :func:`minimize` (a pytree; batched under ``vmap``).

    Attributes:
      x: (d,) best posture found, inside ``[lower, upper]``.
      cost: () objective at ``x``; re-evaluated without noise if
        ``noise_std`` may be non-zero. ``+inf`` if no finite cost was seen.
      n_evals: () int32, objective evaluations spent (padding rows excluded).
      best_eval: () int32, the evaluation count (1-based) at which ``x`` was
        evaluated.
      n_gens: () int32, generations run.
      history_cost: (history_len,) best cost after each generation (the noisy
        one under robustness noise), padded with the final value; if there
        were more generations than slots, the last slot holds the final one.
      history_evals: (history_len,) int32, ``n_evals`` after each generation,
        padded the same way.
      n_nonfinite: () int32, evaluations that returned NaN or +-inf.
      stop_reason: () int32 code, see :data:`STOP_REASONS`.
      aux: with ``has_aux``, the objective's auxiliary output for ``x`` (the
        row of the generation that found it; re-evaluated without noise like
        ``cost``); NaN (False for booleans) if no finite cost was seen.
        None without ``has_aux``.
      search_cost, search_evals, refine_steps: with a refinement phase
        (``refine=``), the best cost and the evaluations when the search
        stopped, and the refinement's successful line searches; None without.
      history_aux: with ``history_aux=True``, the aux of the best-so-far
        after each generation: each leaf with a leading ``(history_len,)``
        axis, padded like ``history_cost`` (and like it, the noisy values
        under robustness noise); None without.
    """

    x: Array
    cost: Array
    n_evals: Array
    best_eval: Array
    n_gens: Array
    history_cost: Array
    history_evals: Array
    n_nonfinite: Array
    stop_reason: Array
    aux: Any = None
    search_cost: Any = None
    search_evals: Any = None
    refine_steps: Any = None
    history_aux: Any = None


class _Loop(NamedTuple):
    """Carry of the generation loop."""

    opt_state: Any
    key: Array
    n_evals: Array
    n_gens: Array
    best_x: Array
    best_cost: Array
    best_eval: Array
    last_improve: Array
    n_nonfinite: Array
    history_cost: Array
    history_evals: Array
    stop_reason: Array
    best_aux: Any
    ref: Any = None  # RefineState, with a refinement phase
    search_stop: Any = None  # the search's stop code, once the refinement has begun
    search_cost: Any = None
    search_evals: Any = None
    history_aux: Any = None  # with history_aux: the best's aux after each generation


def stop_reason_name(code: int | Array) -> str:
    """Name of a ``stop_reason`` code (host side).

    Args:
      code: a scalar code from :class:`MinimizeResult`.

    Returns:
      ``"running"``, ``"max_evals"``, ``"patience"`` or ``"sigma_tol"``.
    """
    return STOP_REASONS[int(code)]


def _concrete(value: Any) -> np.ndarray | None:
    """``value`` as a NumPy array if it is known on the host, else None (a tracer)."""
    try:
        return np.asarray(value)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _check_scalar(name: str, value: Any) -> None:
    """Reject a known negative, non-finite or non-numeric scalar setting."""
    if value is None or isinstance(value, str | bytes | bool) or shape_of(value, name) != ():
        if isinstance(value, str | bytes | bool) or value is None:
            raise InvalidParameterError(f"{name} must be a number, got {value!r}")
        raise ShapeError(f"{name} must be a scalar, got shape {np.shape(value)}")
    v = _concrete(value)
    if v is not None and v.dtype.kind not in "iuf":
        raise InvalidParameterError(f"{name} must be a number, got {value!r}")
    if v is not None and not (np.isfinite(v) and v >= 0):
        raise InvalidParameterError(f"{name} must be finite and >= 0, got {v}")


def _check_limits(lower: Any, upper: Any, dim: int) -> None:
    """Check the joint-limit shapes and, when known, that they are numbers (not NaN) and ``lower <= upper``."""
    for name, bound in (("lower", lower), ("upper", upper)):
        if bound is not None and (isinstance(bound, str | bytes) or shape_of(bound, name) not in ((), (dim,))):
            raise ShapeError(f"{name} must have shape ({dim},), got {np.shape(bound)}")
        b = None if bound is None else _concrete(bound)
        if b is not None and (b.dtype.kind not in "iuf" or np.any(np.isnan(b))):
            raise InvalidParameterError(f"{name} must be numbers (infinite for no limit), not NaN: {b.tolist()}")
    lo, hi = _concrete(lower), _concrete(upper)
    known = lower is not None and upper is not None and lo is not None and hi is not None
    if known and np.any(lo > hi):
        raise InvalidParameterError("lower must be <= upper everywhere")


def _check_params(optimizer: Optimizer, params: Params | None) -> Params:
    """Default params, or the given ones if they have the default's structure."""
    default = optimizer.default_params()
    if params is None:
        return default
    if jax.tree.structure(params) != jax.tree.structure(default):
        raise InvalidParameterError(
            f"params for {optimizer.name!r} must have the structure of "
            f"default_params() ({type(default).__name__}), got {type(params).__name__}"
        )
    return params


class _Static(NamedTuple):
    """Settings fixed at trace time (hashable: part of the jit cache key)."""

    max_evals: int
    patience_evals: int | None
    horizon: int
    use_noise: bool
    bounded: bool
    improve_rtol: float
    has_aux: bool
    refine: Refine | None = None
    history_aux: bool = False


class _Dynamic(NamedTuple):
    """Array arguments of a run (traced; may be batched by ``vmap``)."""

    data: Any
    params: Params
    lower: Array | None
    upper: Array | None
    sigma_tol: Array
    noise_std: Array
    limit_penalty: Array


def _clip(X: Array, dyn: _Dynamic, cfg: _Static) -> Array:
    """Clip to the joint limits, if any."""
    return jnp.clip(X, dyn.lower, dyn.upper) if cfg.bounded else X


def _call(objective: Objective, X: Array, dyn: _Dynamic, cfg: _Static) -> tuple[Array, Any]:
    """``(costs (n,), aux)``: the objective's output, aux None without ``has_aux``."""
    out = objective(X, dyn.data)
    if not cfg.has_aux:
        return out, None
    if not (isinstance(out, tuple) and len(out) == 2):
        raise InvalidParameterError(f"with has_aux the objective must return (costs, aux), got {type(out).__name__}")
    return out


def _evaluate(objective: Objective, key: Array, X: Array, dyn: _Dynamic, cfg: _Static) -> tuple[Array, Array, Any]:
    """``(raw (n,), penalised (n,), aux)`` of a population.

    ``raw`` is the objective at the clipped (and, with noise, perturbed and
    clipped) sample; ``penalised`` adds ``limit_penalty * |X - clip(X)|^2``;
    ``aux`` is the objective's auxiliary output (None without ``has_aux``).
    """
    Xc = _clip(X, dyn, cfg)
    if cfg.use_noise:
        noise = jax.random.normal(key, X.shape, X.dtype)
        Xc_eval = _clip(X + dyn.noise_std * noise, dyn, cfg)
    else:
        Xc_eval = Xc
    raw, aux = _call(objective, Xc_eval, dyn, cfg)
    if not cfg.bounded:
        return raw, raw, aux
    return raw, raw + dyn.limit_penalty * jnp.sum((X - Xc) ** 2, axis=-1), aux


def _stop_code(optimizer: Optimizer, state: Any, c: _Loop, dyn: _Dynamic, cfg: _Static) -> Array:
    """Stop-rule code after a generation (0 = keep going)."""
    narrow = optimizer.spread(state) < dyn.sigma_tol
    if cfg.patience_evals is None:
        stalled = jnp.asarray(False)
    else:
        stalled = c.n_evals - c.last_improve >= cfg.patience_evals
    over = c.n_evals + optimizer.popsize > cfg.max_evals
    codes = [STOP_SIGMA_TOL, STOP_PATIENCE, STOP_MAX_EVALS]
    return jnp.select([narrow, stalled, over], codes, STOP_RUNNING)


def _generation(optimizer: Optimizer, objective: Objective, cfg: _Static, dyn: _Dynamic, c: _Loop) -> _Loop:
    """One ask / evaluate / tell round and the bookkeeping of the best.

    With a refinement phase the same round serves it: the batch is the
    refinement's (:mod:`ngik_jax.optimizers.refine`) once the search has
    stopped, so the objective is evaluated at one place in the program.
    """
    key, k_ask, k_noise = jax.random.split(c.key, 3)
    X, state = optimizer.ask(k_ask, c.opt_state, dyn.params)
    n_new = optimizer.n_new_evals(state)
    refining = jnp.asarray(False) if cfg.refine is None else c.ref.active
    if cfg.refine is not None:
        X = jnp.where(refining, _refine.refine_points(cfg.refine, c.ref, optimizer.popsize, dyn.lower, dyn.upper), X)
        n_new = jnp.where(refining, optimizer.popsize, n_new)
    real = jnp.arange(optimizer.popsize) < n_new
    quiet = dyn if cfg.refine is None else dyn._replace(noise_std=jnp.where(refining, 0.0, dyn.noise_std))
    raw, penalised, aux = _evaluate(objective, k_noise, X, quiet, cfg)
    told = jnp.where(real, sanitize_costs(penalised), jnp.inf)
    state = optimizer.tell(X, told, state, dyn.params)
    found = jnp.where(real, sanitize_costs(raw), jnp.inf)
    i = jnp.argmin(found)
    better = found[i] < c.best_cost
    ref = c.ref
    if cfg.refine is not None:
        state = jax.tree_util.tree_map(lambda old, new: jnp.where(refining, old, new), c.opt_state, state)
        ref_new, took, j = _refine.refine_update(cfg.refine, c.ref, X, found, aux, dyn.lower, dyn.upper)
        ref = jax.tree_util.tree_map(lambda a, b: jnp.where(refining, a, b), ref_new, c.ref)
        # while refining, only an accepted (guarded) step becomes the best
        i = jnp.where(refining, j, i)
        better = jnp.where(refining, took & (found[j] < c.best_cost), better)
    gain = c.best_cost - found[i] > cfg.improve_rtol * jnp.abs(c.best_cost)
    at = c.n_evals + i.astype(jnp.int32) + 1
    best_cost = jnp.where(better, found[i], c.best_cost)
    n_evals = c.n_evals + n_new
    slot = jnp.minimum(c.n_gens, cfg.horizon - 1)
    best_aux = jax.tree_util.tree_map(lambda new, old: jnp.where(better, new[i], old), aux, c.best_aux)
    c = c._replace(
        opt_state=state,
        key=key,
        n_evals=n_evals,
        n_gens=c.n_gens + 1,
        best_x=jnp.where(better, _clip(X[i], dyn, cfg), c.best_x),
        best_cost=best_cost,
        best_eval=jnp.where(better, at, c.best_eval),
        last_improve=jnp.where(better & (gain | ~jnp.isfinite(c.best_cost)), at, c.last_improve),
        n_nonfinite=c.n_nonfinite + jnp.sum(real & ~jnp.isfinite(penalised)).astype(jnp.int32),
        history_cost=c.history_cost.at[slot].set(best_cost),
        history_evals=c.history_evals.at[slot].set(n_evals),
        best_aux=best_aux,
        history_aux=None
        if c.history_aux is None
        else jax.tree_util.tree_map(lambda h, a: h.at[slot].set(a), c.history_aux, best_aux),
        ref=ref,
    )
    if cfg.refine is None:
        return c._replace(stop_reason=_stop_code(optimizer, state, c, dyn, cfg))
    # the search's stop starts the refinement; the refinement's end stops the run
    code = _stop_code(optimizer, state, c, dyn, cfg)
    start = ~refining & (code != STOP_RUNNING)
    fresh = _refine.refine_start(cfg.refine, c.best_x, c.best_cost, c.best_aux, c.best_x.shape[0])
    fresh = fresh._replace(active=jnp.asarray(True))
    ref = jax.tree_util.tree_map(lambda a, b: jnp.where(start, a, b), fresh, c.ref)
    search_stop = jnp.where(start, code, c.search_stop)
    search_cost = jnp.where(start, c.best_cost, c.search_cost)
    search_evals = jnp.where(start, c.n_evals, c.search_evals)
    ended = (refining & c.ref.done) | (start & fresh.done)
    return c._replace(
        ref=ref,
        search_stop=search_stop,
        search_cost=search_cost,
        search_evals=search_evals,
        stop_reason=jnp.where(ended, search_stop, STOP_RUNNING),
    )


def _aux_template(optimizer: Optimizer, objective: Objective, cfg: _Static, x0: Array, dyn: _Dynamic) -> Any:
    """One row of the objective's aux output, NaN-filled (False for booleans); None without aux.

    Only shapes are traced (:func:`jax.eval_shape`): nothing is evaluated.
    """
    if not cfg.has_aux:
        return None
    X = jax.ShapeDtypeStruct((optimizer.popsize, x0.shape[0]), x0.dtype)
    _, aux = jax.eval_shape(lambda X: _call(objective, X, dyn, cfg), X)

    def fill(leaf):
        if not leaf.shape or leaf.shape[0] != optimizer.popsize:
            raise InvalidParameterError(
                f"with has_aux, every aux leaf needs a leading population axis of {optimizer.popsize}, got {leaf.shape}"
            )
        dtype = leaf.dtype
        value = jnp.nan if jnp.issubdtype(dtype, jnp.inexact) else 0
        return jnp.full(leaf.shape[1:], value, dtype)

    return jax.tree_util.tree_map(fill, aux)


def _start(optimizer: Optimizer, objective: Objective, cfg: _Static, x0: Array, key: Array, dyn: _Dynamic) -> _Loop:
    """Initial loop carry."""
    key, k_init = jax.random.split(key)
    zero = jnp.zeros((), jnp.int32)
    return _Loop(
        opt_state=optimizer.init(k_init, x0, dyn.params),
        key=key,
        n_evals=zero,
        n_gens=zero,
        best_x=_clip(x0, dyn, cfg),
        best_cost=jnp.asarray(jnp.inf, x0.dtype),
        best_eval=zero,
        last_improve=zero,
        n_nonfinite=zero,
        history_cost=jnp.full((cfg.horizon,), jnp.inf, x0.dtype),
        history_evals=jnp.zeros((cfg.horizon,), jnp.int32),
        stop_reason=zero,
        best_aux=(aux := _aux_template(optimizer, objective, cfg, x0, dyn)),
        ref=None
        if cfg.refine is None
        else _refine.refine_start(cfg.refine, _clip(x0, dyn, cfg), jnp.asarray(jnp.inf, x0.dtype), aux, x0.shape[0]),
        search_stop=None if cfg.refine is None else zero,
        search_cost=None if cfg.refine is None else jnp.asarray(jnp.inf, x0.dtype),
        search_evals=None if cfg.refine is None else zero,
        history_aux=None
        if not cfg.history_aux
        else jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (cfg.horizon,) + a.shape), aux),
    )


def _finish(end: _Loop, objective: Objective, cfg: _Static, dyn: _Dynamic) -> MinimizeResult:
    """Pad the histories and, under noise, re-evaluate the returned point."""
    filled = jnp.arange(cfg.horizon) < end.n_gens
    cost, aux = end.best_cost, end.best_aux
    if cfg.use_noise:
        costs, aux = _call(objective, end.best_x[None], dyn, cfg)
        cost = sanitize_costs(costs)[0]
        aux = jax.tree_util.tree_map(lambda a: a[0], aux)
    history_aux = None
    if end.history_aux is not None:  # padded with the final best, as history_cost

        def pad(h, best):
            return jnp.where(filled.reshape((-1,) + (1,) * best.ndim), h, best)

        history_aux = jax.tree_util.tree_map(pad, end.history_aux, end.best_aux)
    return MinimizeResult(
        x=end.best_x,
        cost=cost,
        n_evals=end.n_evals,
        best_eval=end.best_eval,
        n_gens=end.n_gens,
        history_cost=jnp.where(filled, end.history_cost, end.best_cost),
        history_evals=jnp.where(filled, end.history_evals, end.n_evals),
        n_nonfinite=end.n_nonfinite,
        stop_reason=end.stop_reason,
        aux=aux,
        search_cost=end.search_cost,
        search_evals=end.search_evals,
        refine_steps=None if end.ref is None else end.ref.steps,
        history_aux=history_aux,
    )


@partial(jax.jit, static_argnums=(0, 1, 2))
def _run(
    optimizer: Optimizer,
    objective: Objective,
    cfg: _Static,
    x0: Array,
    key: Array,
    dyn: _Dynamic,
) -> MinimizeResult:
    """The whole run as one program (inlined when called under an outer jit)."""
    # one jit of the objective: the aux template's shape trace and the loop's call share
    # its trace (the cost's Python runs once, not twice); XLA inlines the call
    objective = jax.jit(objective)
    end = jax.lax.while_loop(
        lambda c: c.stop_reason == STOP_RUNNING,
        lambda c: _generation(optimizer, objective, cfg, dyn, c),
        _start(optimizer, objective, cfg, x0, key, dyn),
    )
    return _finish(end, objective, cfg, dyn)


def _hashable(objective: Objective) -> Objective:
    """``objective`` if hashable (so compiled runs are reused), else a wrapper."""
    try:
        hash(objective)
    except TypeError:
        return lambda X, data: objective(X, data)
    return objective


def minimize(
    optimizer: Optimizer,
    objective: Objective,
    x0: Array,
    key: Array,
    *,
    data: Any = None,
    params: Params | None = None,
    lower: Array | None = None,
    upper: Array | None = None,
    max_evals: int = 100_000,
    patience_evals: int | None = None,
    sigma_tol: float | Array = 1e-6,
    noise_std: float | Array = 0.0,
    limit_penalty: float | Array = 1e3,
    history_len: int | None = None,
    improve_rtol: float = 1e-6,
    has_aux: bool = False,
    refine: Refine | None = None,
    history_aux: bool = False,
) -> MinimizeResult:
    """Minimise ``objective`` with ``optimizer``, entirely on device.

    Each generation: ``ask`` a population ``X``; evaluate
    ``objective(clip(X [+ noise]), data) + limit_penalty * |X - clip(X)|^2``;
    map NaN/inf to +inf (counted in ``n_nonfinite``); ``tell``. The optimizer
    learns from the unclipped samples; the best-so-far is the sample of lowest
    *objective* (penalty excluded) and is returned clipped.

    Stop rules, checked after every generation (first matching wins):
    ``sigma_tol`` (``optimizer.spread(state) < sigma_tol``), ``patience``
    (``patience_evals`` evaluations without the best cost improving by more
    than ``improve_rtol`` relative), ``max_evals`` (the next generation would
    exceed the budget, which is therefore never exceeded).

    The run is one jitted program, cached on ``(optimizer, objective, static
    settings)``: calling again with the same optimizer and objective objects
    and the same static settings reuses it (arrays may change freely). Under
    an outer ``jax.jit`` / ``jax.vmap`` it is simply inlined.

    Args:
      optimizer: from :func:`~ngik_jax.optimizers.make_optimizer`.
      objective: ``(X (n, d), data) -> costs (n,)``, a JAX function.
      x0: (d,) start point.
      key: PRNG key; the result is a deterministic function of it.
      data: any pytree passed through to ``objective`` (e.g. targets).
      params: optimizer params; default ``optimizer.default_params()``.
      lower: (d,) or scalar lower limits, or None.
      upper: (d,) or scalar upper limits, or None.
      max_evals: evaluation budget (static), at least ``optimizer.popsize``.
      patience_evals: stop after this many evaluations without improvement
        (static presence; None disables the rule).
      sigma_tol: stop when the optimizer's spread falls below this (may be
        traced).
      noise_std: robustness noise: each sample is evaluated at
        ``clip(X + noise_std * N(0, I))``, and the returned ``x`` is
        re-evaluated without noise for ``cost``. May be traced; a Python 0
        skips the noise and the re-evaluation.
      limit_penalty: weight of the squared distance outside the limits.
      history_len: length of the history buffers (static); default
        ``ceil(max_evals / popsize)``, at most 65536.
      improve_rtol: relative improvement that resets the patience counter.
      has_aux: the objective returns ``(costs (n,), aux)``, ``aux`` a pytree
        whose leaves have a leading axis n (e.g. per-term values); the
        result's ``aux`` holds the row of the returned ``x``, so nothing
        needs evaluating again after the run (static).
      refine: a :class:`~ngik_jax.optimizers.refine.Refine` (static): when
        the search stops (any stop rule), the same loop refines its best
        point with finite-difference L-BFGS on the smooth part of the
        objective, guarded by the whole objective (see
        :mod:`ngik_jax.optimizers.refine`); needs ``has_aux``. Its
        generations are counted in ``n_evals`` but not held to
        ``max_evals``, which budgets the search; at most ``refine.steps``
        line searches, two generations each (more where the population has
        fewer than ``d + 1`` rows). None: no refinement.
      history_aux: also keep the best-so-far's aux after every generation
        (``MinimizeResult.history_aux``; static; needs ``has_aux``): one
        write of the best's row per generation, no extra evaluation. Off,
        the compiled program is the one without the option.

    Returns:
      A :class:`MinimizeResult`.

    Raises:
      ShapeError: if ``x0``, ``lower`` or ``upper`` has the wrong shape.
      InvalidParameterError: for a bad budget, tolerance, noise, penalty,
        history length or params structure.
    """
    if not isinstance(optimizer, Optimizer):
        raise InvalidParameterError(
            f"optimizer must be an Optimizer (see make_optimizer), got {type(optimizer).__name__}"
        )
    if not callable(objective):
        raise InvalidParameterError(f"objective must be a function (X, data) -> costs, got {type(objective).__name__}")
    if not isinstance(has_aux, bool):
        raise InvalidParameterError(f"has_aux must be True or False, got {has_aux!r}")
    if not isinstance(history_aux, bool):
        raise InvalidParameterError(f"history_aux must be True or False, got {history_aux!r}")
    if history_aux and not has_aux:
        raise InvalidParameterError("history_aux records the objective's aux: pass has_aux=True")
    d, pop = optimizer.dim, optimizer.popsize
    if isinstance(x0, str | bytes) or shape_of(x0, "x0") != (d,):
        raise ShapeError(f"x0 must have shape ({d},), got {np.shape(x0)}")
    x = _concrete(x0)
    if x is not None and (x.dtype.kind not in "iuf" or not np.all(np.isfinite(x))):
        raise InvalidParameterError(f"x0 must be finite numbers, got {x.tolist()}")
    kd = getattr(key, "dtype", None)
    typed = kd is not None and jax.dtypes.issubdtype(kd, jax.dtypes.prng_key) and shape_of(key, "key") == ()
    raw = kd is not None and not typed and np.dtype(kd) == np.uint32 and shape_of(key, "key") == (2,)
    if not (typed or raw):
        raise InvalidParameterError(
            f"key must be one PRNG key (jax.random.key(seed)), got {type(key).__name__} of shape {shape_of(key, 'key')}"
        )
    _check_limits(lower, upper, d)
    max_evals = check_int(max_evals, "max_evals", minimum=pop)
    if max_evals > MAX_EVALS:
        raise InvalidParameterError(f"max_evals must be <= {MAX_EVALS} (int32 counters), got {max_evals}")
    if patience_evals is not None:
        patience_evals = check_int(patience_evals, "patience_evals", minimum=1)
    horizon = check_int(
        min(math.ceil(max_evals / pop), _MAX_HISTORY) if history_len is None else history_len,
        "history_len",
        minimum=1,
    )
    for name, value in (
        ("sigma_tol", sigma_tol),
        ("noise_std", noise_std),
        ("limit_penalty", limit_penalty),
        ("improve_rtol", improve_rtol),
    ):
        _check_scalar(name, value)
    params = _check_params(optimizer, params)
    _refine.check(refine, pop)
    if refine is not None and not has_aux:
        raise InvalidParameterError("a refinement phase reads the objective's aux: pass has_aux=True")
    use_noise = not (isinstance(noise_std, int | float) and noise_std == 0)
    cfg = _Static(
        max_evals,
        patience_evals,
        horizon,
        use_noise,
        lower is not None or upper is not None,
        float(improve_rtol),
        bool(has_aux),
        refine,
        history_aux,
    )
    lower, upper = (None if b is None else jnp.asarray(b) for b in (lower, upper))
    dyn = _Dynamic(data, params, lower, upper, sigma_tol, noise_std, limit_penalty)
    x0 = jnp.asarray(x0, jnp.result_type(float))
    return _run(optimizer, _hashable(objective), cfg, x0, key, dyn)
