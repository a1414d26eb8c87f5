"""Metropolis-Hastings random-walk sampling used as an optimizer.

Reference: N. Metropolis, A. Rosenbluth, M. Rosenbluth, A. Teller and
E. Teller, J. Chem. Phys. 21, 1953; W. K. Hastings, Biometrika 57(1), 1970.
It is the MH baseline of Stollenga et al.'s Table III, which notes that it
behaves like SIR with a single particle.

``K`` independent chains (``popsize = K``, default 1). Each generation every
chain proposes ``x' = x + s * N(0, I)`` (``s = 0.005``) and accepts it with
probability ``min(1, exp(-(c(x') - c(x)) / T))``. The first generation
evaluates ``x0`` itself (no move) so every chain starts from a known cost.
A non-finite proposal cost is always rejected. The temperature has no value in
the paper; the default ``T = 0.001`` (as for :func:`~ngik_jax.optimizers.sir.sir`)
keeps the chain's stationary excess cost near ``d T / 2`` on a quadratic.
"""

from __future__ import annotations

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

__all__ = ["MHParams", "MHState", "metropolis_hastings"]

Array = jax.Array


class MHParams(NamedTuple):
    """Dynamic hyperparameters of Metropolis-Hastings (scalar arrays).

    Attributes:
      sigma: random-walk proposal standard deviation ``s`` (paper: 0.005).
      temperature: ``T`` of the acceptance rule.
    """

    sigma: Array
    temperature: Array


class MHState(NamedTuple):
    """State of K Metropolis-Hastings chains.

    Attributes:
      x: (K, d) current chain positions.
      cost: (K,) their costs (``+inf`` before the first ``tell``).
      sigma: () proposal standard deviation (copied from params at init).
      accept_key: PRNG key that the next ``tell`` draws acceptances with.
      started: () bool, whether ``x0`` has been evaluated.
      n_accepted: () int32, accepted moves over all chains.
      best_x: (d,) best candidate ever told.
      best_cost: () its cost.
    """

    x: Array
    cost: Array
    sigma: Array
    accept_key: Array
    started: Array
    n_accepted: Array
    best_x: Array
    best_cost: Array


def metropolis_hastings(dim: int, popsize: int = 1) -> Optimizer:
    """Build Metropolis-Hastings with ``popsize`` independent chains.

    Args:
      dim: search-space dimension ``d``.
      popsize: number of chains ``K`` (1 in the paper).

    Returns:
      The :class:`~ngik_jax.optimizers.base.Optimizer`; default params
      ``sigma = 0.005``, ``temperature = 0.001``. ``spread`` is the proposal
      sigma, which does not shrink, so the sigma-tolerance rule only fires if
      ``sigma`` itself is below it.

    Raises:
      InvalidParameterError: for a non-positive ``dim`` or ``popsize``.
    """
    d = check_dim(dim)
    k = check_int(popsize, "popsize", minimum=1)

    def default_params() -> MHParams:
        return MHParams(*(jnp.asarray(v, float_dtype()) for v in (0.005, 0.001)))

    def init(key: Array, x0: Array, params: MHParams) -> MHState:
        x0 = jnp.asarray(x0, float_dtype())
        return MHState(
            x=jnp.broadcast_to(x0, (k, d)),
            cost=jnp.full((k,), jnp.inf, x0.dtype),
            sigma=jnp.asarray(params.sigma, x0.dtype),
            accept_key=key,
            started=jnp.zeros((), bool),
            n_accepted=jnp.zeros((), jnp.int32),
            best_x=x0,
            best_cost=jnp.asarray(jnp.inf, x0.dtype),
        )

    def ask(key: Array, state: MHState, params: MHParams):
        del params
        k_move, k_accept = jax.random.split(key)
        step = jax.random.normal(k_move, (k, d), state.x.dtype)
        scale = jnp.where(state.started, state.sigma, 0.0)
        return state.x + scale * step, state._replace(accept_key=k_accept)

    def tell(X: Array, costs: Array, state: MHState, params: MHParams):
        costs = sanitize_costs(costs)
        log_u = jnp.log(jax.random.uniform(state.accept_key, (k,), X.dtype))
        # (inf - inf) is NaN and compares False: a non-finite proposal is rejected.
        accept = log_u < -(costs - state.cost) / params.temperature
        accept = jnp.where(state.started, accept, jnp.isfinite(costs))
        best_x, best_cost = update_best(state.best_x, state.best_cost, X, costs)
        return state._replace(
            x=jnp.where(accept[:, None], X, state.x),
            cost=jnp.where(accept, costs, state.cost),
            started=jnp.ones((), bool),
            n_accepted=state.n_accepted + jnp.sum(accept & state.started).astype(jnp.int32),
            best_x=best_x,
            best_cost=best_cost,
        )

    return Optimizer(
        name="mh",
        dim=d,
        popsize=k,
        default_params=default_params,
        init=init,
        ask=ask,
        tell=tell,
        spread=lambda state: state.sigma,
        best=lambda state: (state.best_x, state.best_cost),
        n_new_evals=lambda state: jnp.asarray(k, jnp.int32),
    )
