"""Derivative-free population optimizers behind one ask/tell interface.

Every optimizer is an :class:`Optimizer` (a NamedTuple of pure functions) built
by a factory that closes over its static settings; :data:`OPTIMIZERS` maps
registry names to factories and :func:`minimize` runs any of them to a stop in
one on-device loop.

| name | algorithm | popsize |
|---|---|---|
| ``"xnes"`` | xNES, full shape matrix (``diagonal=True``: SNES) | 4 + 3 ln d |
| ``"sir"`` | sequential importance resampling, ESS < 0.75 N | 300 |
| ``"sird"`` | SIR resampling every generation | 300 |
| ``"mh"`` | Metropolis-Hastings, K independent chains | 1 |
| ``"nelder_mead"`` | batched Nelder-Mead, Gao & Han coefficients | 4 |
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

from ngik_jax.errors import InvalidParameterError, unknown_name
from ngik_jax.optimizers.base import (
    Optimizer,
    Params,
    State,
    sanitize_costs,
    update_best,
)
from ngik_jax.optimizers.driver import (
    MAX_EVALS,
    STOP_MAX_EVALS,
    STOP_PATIENCE,
    STOP_REASONS,
    STOP_RUNNING,
    STOP_SIGMA_TOL,
    MinimizeResult,
    minimize,
    stop_reason_name,
)
from ngik_jax.optimizers.mh import MHParams, MHState, metropolis_hastings
from ngik_jax.optimizers.nelder_mead import (
    NelderMeadParams,
    NelderMeadState,
    nelder_mead,
)
from ngik_jax.optimizers.sir import SIRParams, SIRState, sir, sird
from ngik_jax.optimizers.xnes import XNESParams, XNESState, xnes

__all__ = [
    "Optimizer",
    "Params",
    "State",
    "OPTIMIZERS",
    "make_optimizer",
    "xnes",
    "sir",
    "sird",
    "metropolis_hastings",
    "nelder_mead",
    "XNESParams",
    "XNESState",
    "SIRParams",
    "SIRState",
    "MHParams",
    "MHState",
    "NelderMeadParams",
    "NelderMeadState",
    "minimize",
    "MinimizeResult",
    "MAX_EVALS",
    "STOP_REASONS",
    "STOP_RUNNING",
    "STOP_MAX_EVALS",
    "STOP_PATIENCE",
    "STOP_SIGMA_TOL",
    "stop_reason_name",
    "sanitize_costs",
    "update_best",
]

MAX_DIM = 4096
"""Largest search-space dimension :func:`make_optimizer` accepts (xNES keeps a dim x dim matrix)."""
MAX_POPSIZE = 2**20
"""Largest population :func:`make_optimizer` accepts (a generation is popsize x dim on the device)."""

#: Registry: name -> factory ``(dim, **static_settings) -> Optimizer``.
OPTIMIZERS: dict[str, Callable[..., Optimizer]] = {
    "xnes": xnes,
    "sir": sir,
    "sird": sird,
    "mh": metropolis_hastings,
    "nelder_mead": nelder_mead,
}


def make_optimizer(name: str, dim: int, **static: Any) -> Optimizer:
    """Build a registered optimizer by name.

    Args:
      name: a key of :data:`OPTIMIZERS`.
      dim: search-space dimension.
      **static: static settings of that factory (e.g. ``popsize=300``).

    Returns:
      The :class:`Optimizer`.

    Raises:
      UnknownNameError: if ``name`` is not registered (lists close names).
      InvalidParameterError: for a setting the factory does not take, or a bad
        value.

    >>> make_optimizer("xnes", 41, popsize=300).popsize
    300
    """
    if not isinstance(name, str) or name not in OPTIMIZERS:
        raise unknown_name("optimizer", str(name), OPTIMIZERS)
    factory = OPTIMIZERS[name]
    accepted = set(inspect.signature(factory).parameters) - {"dim"}
    unknown = sorted(set(static) - accepted)
    if unknown:
        raise InvalidParameterError(f"optimizer {name!r} takes no setting(s) {unknown}; valid: {sorted(accepted)}")
    if isinstance(dim, int | np.integer) and not isinstance(dim, bool) and dim > MAX_DIM:
        raise InvalidParameterError(f"dim must be <= {MAX_DIM}, got {dim}")
    pop = static.get("popsize")
    if isinstance(pop, int | np.integer) and not isinstance(pop, bool) and pop > MAX_POPSIZE:
        raise InvalidParameterError(f"popsize must be <= {MAX_POPSIZE}, got {pop}")
    return factory(dim, **static)
