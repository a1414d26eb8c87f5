"""Exponential natural evolution strategies (xNES), with a full shape matrix.

Reference: T. Glasmachers, T. Schaul, Y. Sun, D. Wierstra and J. Schmidhuber,
"Exponential Natural Evolution Strategies", GECCO 2010. The update follows the
authors' PyBrain implementation (``pybrain/optimization/distributionbased/
xnes.py``), with the step size ``sigma`` kept apart from the shape matrix ``B``
(``det B = 1``).

One generation with population ``lambda``:

1. ``z_k ~ N(0, I)``, ``x_k = mu + sigma * B @ z_k``.
2. Rank by cost (``k = 1`` the lowest; NaN/inf last; ties by index order) and
   give sample ``k`` the utility
   ``u_k = max(0, ln(lambda/2 + 1) - ln k) / sum_j max(0, ln(lambda/2 + 1) - ln j)
   - 1/lambda`` (they sum to 0).
3. ``g_delta = sum_k u_k z_k``, ``G_M = sum_k u_k (z_k z_k^T - I)``,
   ``g_sigma = tr(G_M) / d``, ``G_B = G_M - g_sigma I``.
4. ``mu += eta_mu sigma B g_delta``; ``sigma *= exp(eta_sigma / 2 g_sigma)``;
   ``B = B @ expm(eta_B / 2 G_B)``, a *matrix* exponential, computed to
   float32 rounding by scaling and squaring a Taylor series
   (:func:`expm_symmetric`).

``B`` is renormalised to ``|det B| = 1`` every ``renorm_every`` generations
(float32 drift) and ``sigma`` is clamped to ``[sigma_min, sigma_max]``.

With ``diagonal=True`` only the diagonal of ``G_B`` is used, so ``B`` stays
diagonal: this is separable NES (SNES, Schaul et al. 2011), with SNES's
learning rate ``(3 + ln d) / (5 sqrt d)`` for both ``eta_sigma`` and ``eta_B``.
It cannot learn correlations; it is the variant that evosax 0.3's "xNES"
(element-wise exp) silently is.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ngik_jax.checks import check_float, check_int
from ngik_jax.errors import InvalidParameterError
from ngik_jax.optimizers.base import (
    Optimizer,
    check_dim,
    float_dtype,
    sanitize_costs,
    update_best,
)

__all__ = [
    "XNESParams",
    "XNESState",
    "xnes",
    "default_popsize",
    "default_learning_rate",
    "snes_learning_rate",
    "population_learning_rate",
    "utility_weights",
    "rank_utilities",
    "expm_symmetric",
]

Array = jax.Array


class XNESParams(NamedTuple):
    """Dynamic hyperparameters of xNES (scalar arrays).

    Attributes:
      sigma0: initial step size (the paper: 0.4 rad).
      eta_mu: learning rate of the mean (1).
      eta_sigma: learning rate of the step size.
      eta_B: learning rate of the shape matrix.
      sigma_min: lower clamp of sigma.
      sigma_max: upper clamp of sigma.
    """

    sigma0: Array
    eta_mu: Array
    eta_sigma: Array
    eta_B: Array
    sigma_min: Array
    sigma_max: Array


class XNESState(NamedTuple):
    """State of xNES.

    Attributes:
      mean: (d,) search distribution mean ``mu``.
      sigma: () step size.
      B: (d, d) shape matrix, ``|det B| = 1``.
      z: (popsize, d) standard normal draws of the last ``ask``.
      gen: () int32, generations told so far.
      best_x: (d,) best candidate ever told.
      best_cost: () its cost.
    """

    mean: Array
    sigma: Array
    B: Array
    z: Array
    gen: Array
    best_x: Array
    best_cost: Array


def default_popsize(dim: int) -> int:
    """The xNES default population size ``4 + floor(3 ln d)`` (15 at d = 41)."""
    return 4 + int(math.floor(3.0 * math.log(dim)))


def default_learning_rate(dim: int) -> float:
    """xNES's ``eta_sigma = eta_B = (9 + 3 ln d) / (5 d sqrt d)`` (0.0153 at d = 41)."""
    return (9.0 + 3.0 * math.log(dim)) / (5.0 * dim * math.sqrt(dim))


def population_learning_rate(dim: int, popsize: int, cap: float = 0.3) -> float:
    """A learning rate for ``eta_sigma = eta_B`` that grows with the population.

    The published rate (:func:`default_learning_rate`) is derived for the
    default population (:func:`default_popsize`) and kept there; a larger
    population estimates the natural gradient with less noise and takes a
    larger rate: ``published * (popsize / default_popsize) ** 2``, between the
    published rate and ``cap``. At d = 41: 0.0153 at 15, 0.157 at 48, 0.3 from
    67 up.

    A fit to measurements on Table III (``benchmarks/learning_rates.py``,
    30 000 evaluations, 8 runs; ``docs/performance.md``): of 0.0153 (the
    paper's), 0.05, 0.15 and 0.3, the best was 0.15 at population 48, 0.15 to
    0.3 at 100 and 0.3 at 300, on both postures, and the paper's rate the
    worst at each of these. At the default population 15, 0.05 beat the
    paper's rate there, but larger rates stall on ill-conditioned costs at
    that population (``tests/test_optimizers.py``), so the published rate
    stays.
    """
    base = default_learning_rate(dim)
    return float(max(base, min(cap, base * (popsize / default_popsize(dim)) ** 2)))


def snes_learning_rate(dim: int) -> float:
    """SNES's step-size learning rate ``(3 + ln d) / (5 sqrt d)``."""
    return (3.0 + math.log(dim)) / (5.0 * math.sqrt(dim))


def utility_weights(popsize: int) -> np.ndarray:
    """The published rank-based utilities, best rank first.

    Args:
      popsize: population size ``lambda``.

    Returns:
      (popsize,) float64 utilities ``u_1 >= ... >= u_lambda`` summing to 0.
    """
    ranks = np.arange(1, popsize + 1)
    raw = np.maximum(0.0, np.log(popsize / 2.0 + 1.0) - np.log(ranks))
    return raw / raw.sum() - 1.0 / popsize


def rank_utilities(costs: Array, weights: Array) -> Array:
    """Assign rank utilities to samples: lowest cost gets ``weights[0]``.

    NaN ranks last (as +inf); ties are broken by index order (stable sort), so
    the utilities are a permutation of ``weights`` and still sum to 0.

    Args:
      costs: (n,) costs.
      weights: (n,) utilities by rank, best first.

    Returns:
      (n,) utility of each sample.
    """
    order = jnp.argsort(sanitize_costs(costs), stable=True)
    return jnp.zeros_like(weights).at[order].set(weights)


#: Taylor degree of :func:`expm_symmetric`, and the norm up to which it needs no squaring: the
#: series' remainder past that degree is under float32's unit roundoff, relative to ``expm``,
#: for every matrix of norm <= ``_EXPM_THETA`` (``sum_{k>12} t^k / k! <= 2^-24 e^-t`` at t = 1.4037).
_EXPM_DEGREE = 12
_EXPM_THETA = 1.4036
#: float32's exponential overflows beyond 88: more squarings than reach that are never needed
_EXPM_MAX_SQUARINGS = 7
_HIGHEST = jax.lax.Precision.HIGHEST


def _mm(a: Array, b: Array) -> Array:
    """A matrix product at full float32 precision (not TF32 / bf16 passes on GPUs)."""
    return jnp.matmul(a, b, precision=_HIGHEST)


def expm_symmetric(A: Array) -> Array:
    """Matrix exponential of a symmetric matrix, exact to float32 rounding, in matrix products.

    Scaling and squaring: ``A`` is halved ``s`` times until its infinity norm
    (a bound on its spectral radius) is under ``1.4036``, where the degree-12
    Taylor series is exact to float32's unit roundoff relative to the result;
    the series is summed by Paterson-Stockmeyer (six matrix products) and
    squared back ``s`` times (``s = 0`` for the matrices xNES makes at its
    default rates). Every product runs at full float32 precision. It replaces
    an eigendecomposition (``eigh``), which agrees with it to float32 rounding
    (``tests/test_optimizers.py``) but is most of a generation's time on a GPU
    (0.52 ms of 0.63 ms on an H200, for d = 41; ``benchmarks/latency.py``).

    Args:
      A: (d, d) symmetric matrix.

    Returns:
      (d, d) ``expm(A)``.
    """
    d = A.shape[-1]
    norm = jnp.max(jnp.sum(jnp.abs(A), axis=-1))
    s = jnp.ceil(jnp.log2(jnp.maximum(norm, 1e-30) / _EXPM_THETA))
    s = jnp.clip(jnp.where(jnp.isfinite(s), s, _EXPM_MAX_SQUARINGS), 0, _EXPM_MAX_SQUARINGS).astype(jnp.int32)
    X = A * jnp.exp2(-s.astype(A.dtype))
    eye = jnp.eye(d, dtype=A.dtype)
    X2 = _mm(X, X)
    X3 = _mm(X2, X)
    X4 = _mm(X2, X2)
    c = [1.0 / math.factorial(k) for k in range(_EXPM_DEGREE + 1)]

    def block(j: int) -> Array:  # sum_{i<4} c_{4j+i} X^i
        return c[4 * j] * eye + c[4 * j + 1] * X + c[4 * j + 2] * X2 + c[4 * j + 3] * X3

    E = c[12] * X4 + block(2)
    E = _mm(E, X4) + block(1)
    E = _mm(E, X4) + block(0)
    E = jax.lax.fori_loop(0, s, lambda _, M: _mm(M, M), E)
    return 0.5 * (E + E.T)


def _natural_gradients(z: Array, u: Array) -> tuple[Array, Array, Array]:
    """xNES gradients ``(g_delta (d,), g_sigma (), G_B (d, d))`` from z and u."""
    d = z.shape[1]
    eye = jnp.eye(d, dtype=z.dtype)
    g_delta = u @ z
    G_M = (z * u[:, None]).T @ z - jnp.sum(u) * eye
    g_sigma = jnp.trace(G_M) / d
    return g_delta, g_sigma, G_M - g_sigma * eye


def _renormalize(B: Array) -> Array:
    """Rescale ``B`` to ``|det B| = 1`` (left as is if det B is degenerate)."""
    _, logdet = jnp.linalg.slogdet(B)
    scale = jnp.exp(-logdet / B.shape[0])
    return jnp.where(jnp.isfinite(scale), B * scale, B)


def xnes(
    dim: int,
    popsize: int | None = None,
    *,
    diagonal: bool = False,
    renorm_every: int = 10,
    learning_rate: str | float = "population",
) -> Optimizer:
    """Build an xNES optimizer.

    Args:
      dim: search-space dimension ``d``.
      popsize: population ``lambda``; default ``4 + floor(3 ln d)`` (the paper
        uses 300).
      diagonal: keep ``B`` diagonal (SNES); see the module docstring.
      renorm_every: renormalise ``det B`` to 1 every this many generations.
      learning_rate: the default ``eta_sigma = eta_B``: ``"population"``
        (:func:`population_learning_rate`, grows with ``popsize``; the
        default), ``"paper"`` (the published :func:`default_learning_rate`,
        0.0153 at d = 41, what the paper's Table III used) or a number. SNES
        (``diagonal``) keeps its own published rate unless a number is given.

    Returns:
      The :class:`~ngik_jax.optimizers.base.Optimizer`. Its default params:
      ``sigma0 = 0.4``, ``eta_mu = 1``, ``eta_sigma = eta_B`` from
      ``learning_rate``, ``sigma_min = 1e-20``, ``sigma_max = 1e4``.

    Raises:
      InvalidParameterError: for a non-positive ``dim``, ``popsize < 2`` or
        ``renorm_every < 1``.
    """
    d = check_dim(dim)
    lam = check_int(default_popsize(d) if popsize is None else popsize, "popsize", minimum=2)
    renorm_every = check_int(renorm_every, "renorm_every", minimum=1)
    if isinstance(learning_rate, str):
        if learning_rate not in ("population", "paper"):
            raise InvalidParameterError(
                f"learning_rate must be 'population', 'paper' or a number, got {learning_rate!r}"
            )
        if diagonal:
            eta = snes_learning_rate(d)
        elif learning_rate == "paper":
            eta = default_learning_rate(d)
        else:
            eta = population_learning_rate(d, lam)
    else:
        eta = check_float(
            learning_rate, "learning_rate ('population', 'paper' or a number)", positive=True, maximum=10.0
        )
    weights_np = utility_weights(lam)

    def default_params() -> XNESParams:
        values = (0.4, 1.0, eta, eta, 1e-20, 1e4)
        return XNESParams(*(jnp.asarray(v, float_dtype()) for v in values))

    def init(key: Array, x0: Array, params: XNESParams) -> XNESState:
        del key
        x0 = jnp.asarray(x0, float_dtype())
        return XNESState(
            mean=x0,
            sigma=jnp.asarray(params.sigma0, x0.dtype),
            B=jnp.eye(d, dtype=x0.dtype),
            z=jnp.zeros((lam, d), x0.dtype),
            gen=jnp.zeros((), jnp.int32),
            best_x=x0,
            best_cost=jnp.asarray(jnp.inf, x0.dtype),
        )

    def ask(key: Array, state: XNESState, params: XNESParams):
        del params
        z = jax.random.normal(key, (lam, d), state.mean.dtype)
        X = state.mean + state.sigma * z @ state.B.T
        return X, state._replace(z=z)

    def tell(X: Array, costs: Array, state: XNESState, params: XNESParams):
        costs = sanitize_costs(costs)
        u = rank_utilities(costs, jnp.asarray(weights_np, X.dtype))
        g_delta, g_sigma, G_B = _natural_gradients(state.z, u)
        mean = state.mean + params.eta_mu * state.sigma * state.B @ g_delta
        sigma = state.sigma * jnp.exp(0.5 * params.eta_sigma * g_sigma)
        sigma = jnp.clip(sigma, params.sigma_min, params.sigma_max)
        if diagonal:
            B = state.B * jnp.exp(0.5 * params.eta_B * jnp.diagonal(G_B))[None, :]
        else:
            B = _mm(state.B, expm_symmetric(0.5 * params.eta_B * G_B))
        gen = state.gen + 1
        B = jax.lax.cond(gen % renorm_every == 0, _renormalize, lambda b: b, B)
        best_x, best_cost = update_best(state.best_x, state.best_cost, X, costs)
        return XNESState(mean, sigma, B, state.z, gen, best_x, best_cost)

    return Optimizer(
        name="snes" if diagonal else "xnes",
        dim=d,
        popsize=lam,
        default_params=default_params,
        init=init,
        ask=ask,
        tell=tell,
        spread=lambda state: state.sigma,
        best=lambda state: (state.best_x, state.best_cost),
        n_new_evals=lambda state: jnp.asarray(lam, jnp.int32),
    )
