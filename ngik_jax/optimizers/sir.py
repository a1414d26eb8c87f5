"""Sequential importance resampling (SIR and SIRD) used as optimizers.

These are the particle-filter baselines of Stollenga et al.'s Table III
("Task-relevant roadmaps", IROS 2013); the filter itself is the bootstrap
filter of N. Gordon, D. Salmond and A. Smith, "Novel approach to
nonlinear/non-Gaussian Bayesian state estimation", IEE Proc. F, 1993, with the
systematic resampling of G. Kitagawa, J. Comput. Graph. Stat. 5(1), 1996.

One generation with ``N`` particles ``x_i`` and normalised log weights
``log w_i``:

1. ``ask``: move every particle by a Gaussian random walk,
   ``x_i <- x_i + s * N(0, I)`` (``s = 0.005`` by default).
2. ``tell``: ``log w_i <- log w_i - cost(x_i) / T``, normalised in log space;
   ``ESS = 1 / sum_i w_i^2``. If ``ESS < ess_fraction * N`` (0.75) the particles
   are resampled systematically (one uniform ``u``, positions ``(i + u) / N``
   searched in the cumulative weights) and the weights reset to ``1 / N``.
   SIRD resamples at every generation.

Particles start at ``x0 + init_sigma * N(0, I)`` (``init_sigma = 0``: all at
``x0``). The temperature has no value in the paper; the default is ``T = 0.001``
(tune it to the scale of the cost differences between nearby particles).
Non-finite costs get weight 0; if every particle of non-zero weight gets a
non-finite cost the weights are left as they were.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ngik_jax.checks import check_int
from ngik_jax.optimizers.base import (
    Optimizer,
    check_dim,
    float_dtype,
    sanitize_costs,
    update_best,
)

__all__ = [
    "SIRParams",
    "SIRState",
    "sir",
    "sird",
    "effective_sample_size",
    "systematic_resample",
]

Array = jax.Array


class SIRParams(NamedTuple):
    """Dynamic hyperparameters of SIR / SIRD (scalar arrays).

    Attributes:
      sigma: random-walk proposal standard deviation ``s`` (paper: 0.005).
      temperature: ``T`` of the weights ``exp(-cost / T)``.
      ess_fraction: resample when ``ESS < ess_fraction * N`` (0.75; SIRD
        ignores it).
      init_sigma: spread of the initial particles around ``x0`` (0).
    """

    sigma: Array
    temperature: Array
    ess_fraction: Array
    init_sigma: Array


class SIRState(NamedTuple):
    """State of SIR / SIRD.

    Attributes:
      particles: (N, d) particle positions (after the last resampling).
      log_weights: (N,) normalised log weights.
      sigma: () proposal standard deviation (copied from params at init).
      resample_key: PRNG key that the next ``tell`` resamples with.
      ess: () effective sample size computed by the last ``tell``.
      resampled: () bool, whether the last ``tell`` resampled.
      n_resamples: () int32, resamplings so far.
      best_x: (d,) best candidate ever told.
      best_cost: () its cost.
    """

    particles: Array
    log_weights: Array
    sigma: Array
    resample_key: Array
    ess: Array
    resampled: Array
    n_resamples: Array
    best_x: Array
    best_cost: Array


def effective_sample_size(log_weights: Array) -> Array:
    """Effective sample size ``1 / sum w_i^2`` of (possibly unnormalised) log weights.

    Args:
      log_weights: (N,) log weights; ``-inf`` means weight 0.

    Returns:
      () ESS in ``[1, N]``.
    """
    w = jax.nn.softmax(log_weights)
    return 1.0 / jnp.sum(w * w)


def systematic_resample(key: Array, log_weights: Array) -> Array:
    """Systematic resampling: indices of the particles that survive.

    Particle ``i`` of normalised weight ``w_i`` is drawn ``floor(N w_i)`` or
    ``ceil(N w_i)`` times; particles of weight 0 never.

    Args:
      key: PRNG key (one uniform draw).
      log_weights: (N,) log weights (normalised or not).

    Returns:
      (N,) int32 indices, sorted.
    """
    n = log_weights.shape[0]
    cdf = jnp.cumsum(jax.nn.softmax(log_weights))
    u = jax.random.uniform(key, (), cdf.dtype)
    positions = (jnp.arange(n, dtype=cdf.dtype) + u) / n
    idx = jnp.searchsorted(cdf, positions, side="right")
    return jnp.minimum(idx, n - 1).astype(jnp.int32)


def _reweight(log_weights: Array, costs: Array, temperature: Array) -> Array:
    """Multiply the weights by ``exp(-cost / T)`` and renormalise, in log space."""
    new = log_weights - costs / temperature
    total = jax.nn.logsumexp(new)
    # Every weighted particle got a non-finite cost: nothing learned, keep w.
    return jnp.where(jnp.isfinite(total), new - total, log_weights)


def _make_sir(dim: int, popsize: int, always_resample: bool, name: str) -> Optimizer:
    """Shared builder of SIR (``always_resample=False``) and SIRD."""
    d = check_dim(dim)
    n = check_int(popsize, "popsize", minimum=2)

    def default_params() -> SIRParams:
        values = (0.005, 0.001, 0.75, 0.0)
        return SIRParams(*(jnp.asarray(v, float_dtype()) for v in values))

    def init(key: Array, x0: Array, params: SIRParams) -> SIRState:
        x0 = jnp.asarray(x0, float_dtype())
        k_init, k_resample = jax.random.split(key)
        noise = jax.random.normal(k_init, (n, d), x0.dtype)
        return SIRState(
            particles=x0 + params.init_sigma * noise,
            log_weights=jnp.full((n,), -math.log(n), x0.dtype),
            sigma=jnp.asarray(params.sigma, x0.dtype),
            resample_key=k_resample,
            ess=jnp.asarray(n, x0.dtype),
            resampled=jnp.zeros((), bool),
            n_resamples=jnp.zeros((), jnp.int32),
            best_x=x0,
            best_cost=jnp.asarray(jnp.inf, x0.dtype),
        )

    def ask(key: Array, state: SIRState, params: SIRParams):
        del params
        k_move, k_resample = jax.random.split(key)
        step = jax.random.normal(k_move, (n, d), state.particles.dtype)
        X = state.particles + state.sigma * step
        return X, state._replace(resample_key=k_resample)

    def tell(X: Array, costs: Array, state: SIRState, params: SIRParams):
        costs = sanitize_costs(costs)
        log_w = _reweight(state.log_weights, costs, params.temperature)
        ess = effective_sample_size(log_w)
        do = jnp.asarray(True) if always_resample else ess < params.ess_fraction * n
        idx = systematic_resample(state.resample_key, log_w)
        best_x, best_cost = update_best(state.best_x, state.best_cost, X, costs)
        return state._replace(
            particles=jnp.where(do, X[idx], X),
            log_weights=jnp.where(do, jnp.full_like(log_w, -math.log(n)), log_w),
            ess=ess,
            resampled=do,
            n_resamples=state.n_resamples + do.astype(jnp.int32),
            best_x=best_x,
            best_cost=best_cost,
        )

    def spread(state: SIRState) -> Array:
        # Width of the next generation's cloud: particle spread plus the walk.
        var = jnp.max(jnp.var(state.particles, axis=0))
        return jnp.sqrt(var + state.sigma**2)

    return Optimizer(
        name=name,
        dim=d,
        popsize=n,
        default_params=default_params,
        init=init,
        ask=ask,
        tell=tell,
        spread=spread,
        best=lambda state: (state.best_x, state.best_cost),
        n_new_evals=lambda state: jnp.asarray(n, jnp.int32),
    )


def sir(dim: int, popsize: int = 300) -> Optimizer:
    """Build SIR: resample when the effective sample size drops below 0.75 N.

    Args:
      dim: search-space dimension ``d``.
      popsize: number of particles ``N`` (paper: 300).

    Returns:
      The :class:`~ngik_jax.optimizers.base.Optimizer`; default params
      ``sigma = 0.005``, ``temperature = 0.001``, ``ess_fraction = 0.75``,
      ``init_sigma = 0``. ``spread`` is ``sqrt(max_j var_j(particles) + s^2)``.

    Raises:
      InvalidParameterError: for a non-positive ``dim`` or ``popsize < 2``.
    """
    return _make_sir(dim, popsize, always_resample=False, name="sir")


def sird(dim: int, popsize: int = 300) -> Optimizer:
    """Build SIRD: SIR that resamples at every generation.

    Args:
      dim: search-space dimension ``d``.
      popsize: number of particles ``N`` (paper: 300).

    Returns:
      The :class:`~ngik_jax.optimizers.base.Optimizer`, with the params of
      :func:`sir` (``ess_fraction`` unused).

    Raises:
      InvalidParameterError: for a non-positive ``dim`` or ``popsize < 2``.
    """
    return _make_sir(dim, popsize, always_resample=True, name="sird")
