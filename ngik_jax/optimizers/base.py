"""The contract every NGIK optimizer follows, and helpers they share.

An optimizer is a bundle of pure functions in the shape of optax's
``GradientTransformation`` and evosax's ask/tell interface:

* static settings (dimension, population size, variant switches) are closed
  over by the factory that builds the :class:`Optimizer`;
* dynamic hyperparameters (initial step sizes, learning rates, temperatures)
  live in a *params* pytree of arrays, so many instances can run under
  ``jax.vmap`` with different values and no recompilation;
* the optimizer state is a pytree (a ``NamedTuple``), threaded explicitly.

One generation is::

    X, state = opt.ask(key, state, params)        # (popsize, dim)
    costs = objective(X)                          # (popsize,), NaN -> +inf
    state = opt.tell(X, costs, state, params)

Only the first ``opt.n_new_evals(state)`` rows of ``X`` (read after ``ask``)
are real candidates; the remaining rows are padding that the caller need not
evaluate (their costs are ignored). Every optimizer except Nelder-Mead always
returns ``popsize`` real candidates.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ngik_jax.checks import check_int

__all__ = [
    "Optimizer",
    "Params",
    "State",
    "sanitize_costs",
    "update_best",
    "float_dtype",
]

Array = jax.Array
Params = Any
State = Any


class Optimizer(NamedTuple):
    """A population-based derivative-free optimizer as a bundle of pure functions.

    Attributes:
      name: registry name, e.g. ``"xnes"``.
      dim: dimension ``d`` of the search space (static).
      popsize: number of candidates every ``ask`` returns (static).
      default_params: ``() -> params``, the default dynamic hyperparameters, a
        pytree (NamedTuple) of scalar arrays.
      init: ``(key, x0 (d,), params) -> state``; ``x0`` is the start point.
      ask: ``(key, state, params) -> (X (popsize, d), state)``.
      tell: ``(X (popsize, d), costs (popsize,), state, params) -> state``.
        ``costs`` are expected to be sanitised already (NaN/inf -> +inf); every
        ``tell`` sanitises again, so a stray NaN never becomes the best.
      spread: ``state -> ()``, a scalar search width for the sigma-tolerance
        stop rule (xNES: sigma; SIR: particle std; MH: proposal sigma;
        Nelder-Mead: simplex diameter).
      best: ``state -> (x (d,), cost ())``, the best candidate ever passed to
        ``tell`` (unclipped, with the cost it was told) and its cost; ``+inf``
        before any finite cost was seen.
      n_new_evals: ``state -> ()`` int32, how many leading rows of the last
        ``ask`` are real candidates that need evaluating (``<= popsize``).
    """

    name: str
    dim: int
    popsize: int
    default_params: Callable[[], Params]
    init: Callable[[Array, Array, Params], State]
    ask: Callable[[Array, State, Params], tuple[Array, State]]
    tell: Callable[[Array, Array, State, Params], State]
    spread: Callable[[State], Array]
    best: Callable[[State], tuple[Array, Array]]
    n_new_evals: Callable[[State], Array]


def float_dtype() -> jnp.dtype:
    """The default JAX float dtype (float32, or float64 under ``jax_enable_x64``)."""
    return jnp.result_type(float)


def sanitize_costs(costs: Array) -> Array:
    """Map NaN and +-inf costs to +inf, so they rank last and are never the best.

    Args:
      costs: (n,) costs.

    Returns:
      (n,) costs with every non-finite entry replaced by ``+inf``.
    """
    return jnp.where(jnp.isfinite(costs), costs, jnp.inf)


def update_best(best_x: Array, best_cost: Array, X: Array, costs: Array) -> tuple[Array, Array]:
    """Fold one evaluated population into a best-so-far record.

    Args:
      best_x: (d,) current best point.
      best_cost: () its cost (``+inf`` if none yet).
      X: (n, d) evaluated points.
      costs: (n,) their sanitised costs (non-finite already ``+inf``).

    Returns:
      ``(best_x, best_cost)`` updated; ties keep the older record, and among
      equal costs in ``X`` the lowest index wins.
    """
    i = jnp.argmin(costs)
    better = costs[i] < best_cost
    return jnp.where(better, X[i], best_x), jnp.where(better, costs[i], best_cost)


def check_dim(dim: int) -> int:
    """Validate a search-space dimension on the host.

    Args:
      dim: the dimension.

    Returns:
      ``dim`` as an int.

    Raises:
      InvalidParameterError: if ``dim`` is not a positive integer.
    """
    return check_int(dim, "dim", minimum=1)
