"""Gradient polish: optax steps on a cost's differentiable part, checked against the whole cost.

NGIK (xNES) takes any cost, but a population method closes the last
millimetre slowly. Most of the library's terms are differentiable (see
:attr:`Term.differentiable <ngik_jax.Term>`), so after the search a few
gradient steps on the cost's differentiable part
(:meth:`Cost.differentiable_part <ngik_jax.Cost.differentiable_part>`) finish
the job. :func:`polish` runs them on the device, for one posture (``vmap`` it
for many), inside the solver's compiled program
(:class:`~ngik_jax.Solver` ``polish="lbfgs"``).

One polish step from ``x`` (inside the joint limits):

1. the gradient ``g`` of the differentiable part at ``x``, with the
   components that push against an active joint limit zeroed (projected);
2. a direction ``d`` from an optax transformation of ``g``: L-BFGS
   (``optax.scale_by_lbfgs``) or Adam (``optax.adam``); where it is not a
   descent direction, the capped steepest descent ``-g min(1, 1 / |g|)``;
3. ``trials`` trial postures ``clip(x + s^-k d)``, ``k = 0 .. trials - 1``
   (``s = shrink``), evaluated together under the WHOLE cost (a batched
   line search over several decades of step length);

   or, for ``"newton"``, the trials are damped Newton steps
   ``-(M + lam_k I)^-1 g`` with ``lam_k = max|eig M| s^-k`` (a batched
   Levenberg-Marquardt search from a gradient step to the full Newton
   step), where ``M`` is the Hessian with absolute eigenvalues, taken by
   forward differences of the gradient (``d`` more gradients in one batch),
   plus a stiff term for each contact closer than :data:`CLEARANCE_ACTIVE`
   (its distance's gradient, by the same differences), so that the step
   slides along a near contact rather than into it (optax has no
   second-order method);
4. the best trial is taken only if the whole cost is lower than at ``x`` and
   no hard term and no non-differentiable term got worse (its raw value not
   larger): a step never adds a contact, never breaks a constraint, never
   worsens a black-box term. If no trial passes, the optimizer's memory is
   reset and the next step starts from steepest descent; a second failure in
   a row ends the polish.

So the polished posture's whole cost is never higher than the start's, and
is lower only where some step passed the check.

Counting: a trial is one evaluation; a gradient of the differentiable part
counts as :data:`GRADIENT_EVALS` evaluations (reverse mode costs 2 to 4
times its function; measured on the iCub without contacts, one gradient
costs 1.25 evaluations of the whole cost on the CPU, see ``docs/hybrid.md``),
the Newton polish's derivatives as ``d + 1`` gradients. Derivatives are
counted where the posture changed (a failed step reuses those in hand).

>>> import jax, jax.numpy as jnp
>>> from ngik_jax.costs import CostValue
>>> from ngik_jax.polish import polish, polish_settings
>>> def evaluate(X):                       # the whole cost of (K, 2) postures
...     f = jnp.sum((X - 0.3) ** 2, axis=-1)
...     return CostValue(f, {"f": f}, {"f": f}, jnp.ones(X.shape[0], bool))
>>> smooth = lambda x: evaluate(x[None]).total[0]      # here all of the cost is smooth
>>> x0 = jnp.zeros(2)
>>> start = jax.tree_util.tree_map(lambda a: a[0], evaluate(x0[None]))
>>> out = polish(polish_settings("lbfgs"), evaluate, smooth, (), x0, start, -1.0, 1.0)
>>> bool(out.value.total < 1e-10), int(out.n_steps) > 0
(True, True)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ngik_jax.checks import check_float, check_int
from ngik_jax.errors import InvalidParameterError, unknown_name

__all__ = [
    "GRADIENT_EVALS",
    "POLISH_METHODS",
    "PolishResult",
    "PolishSettings",
    "polish",
    "polish_settings",
    "worst_case_evals",
]

#: Polish methods: ``"none"`` (no polish), ``"lbfgs"``, ``"adam"``, ``"newton"``.
POLISH_METHODS = ("none", "lbfgs", "adam", "newton")

GRADIENT_EVALS = 3
_FD_STEP = 1e-3  # rad: the finite-difference step of the Newton polish's Hessian

CLEARANCE_ACTIVE = 0.005
"""Clearances (contact distances, m) below this are near: the Newton polish slides along them."""
CLEARANCE_PAIRS = 8
"""The Newton polish follows this many of the smallest clearances (the nearest contacts)."""
CLEARANCE_STIFFNESS = 100.0
"""How stiff a near clearance is in the Newton polish's model, relative to its largest curvature."""
"""Evaluations one gradient of the differentiable part is counted as."""


class PolishSettings(NamedTuple):
    """Static settings of :func:`polish` (hashable; part of the compiled program).

    Attributes:
      method: ``"lbfgs"`` or ``"adam"``.
      steps: most polish steps.
      trials: trial step lengths per step (evaluated in one batch).
      shrink: ratio between successive trial step lengths (> 1).
      lr: Adam's learning rate (rad); unused by L-BFGS.
      memory: L-BFGS memory (pairs of past steps and gradients).
      gradient: how a :class:`~ngik_jax.Solver`'s L-BFGS polish gets its
        gradient: ``"autodiff"`` or ``"differences"`` (see the solver's
        ``polish_gradient``); :func:`polish` itself differentiates.
    """

    method: str
    steps: int
    trials: int
    shrink: float
    lr: float
    memory: int
    gradient: str = "autodiff"


def polish_settings(
    method: str = "lbfgs",
    *,
    steps: int = 30,
    trials: int = 8,
    shrink: float | None = None,
    lr: float = 0.01,
    memory: int = 10,
    gradient: str = "autodiff",
) -> PolishSettings | None:
    """Validated :class:`PolishSettings`, or None for ``method="none"``.

    Args:
      method: one of :data:`POLISH_METHODS`.
      steps: most polish steps (>= 1).
      trials: trial step lengths per step (>= 1): ``shrink^-k``, k = 0 .. trials - 1,
        times the optimizer's step.
      shrink: ratio between successive trial lengths, or the Newton
        polish's dampings (> 1; default 4, Newton 10: its trials span 7
        decades of damping).
      lr: Adam's learning rate (> 0).
      memory: L-BFGS memory (>= 1).
      gradient: ``"autodiff"`` or ``"differences"`` (the solver's ``polish_gradient``;
        differences run L-BFGS only).

    Raises:
      UnknownNameError: an unknown method (the message lists them).
      InvalidParameterError: a bad count or number.
    """
    if not isinstance(method, str):
        raise InvalidParameterError(f"polish must be one of {list(POLISH_METHODS)}, got {method!r}")
    if method not in POLISH_METHODS:
        raise unknown_name("polish method", method, POLISH_METHODS)
    steps = check_int(steps, "polish_steps", minimum=1)
    trials = check_int(trials, "polish_trials", minimum=1)
    if shrink is None:
        shrink = 10.0 if method == "newton" else 4.0
    shrink = check_float(shrink, "polish_shrink", positive=True)
    if shrink <= 1:
        raise InvalidParameterError(f"polish_shrink must be > 1, got {shrink}")
    lr = check_float(lr, "polish_lr", positive=True)
    memory = check_int(memory, "polish_memory", minimum=1)
    if not isinstance(gradient, str) or gradient not in ("autodiff", "differences"):
        raise unknown_name("polish gradient", str(gradient), ("autodiff", "differences"))
    if method == "none":
        return None
    if gradient == "differences" and method != "lbfgs":
        raise InvalidParameterError(f"polish_gradient='differences' runs L-BFGS, not {method!r}")
    return PolishSettings(method, steps, trials, shrink, lr, memory, gradient)


def worst_case_evals(settings: PolishSettings | None, dim: int) -> int:
    """The most evaluations a polish can spend on one posture of ``dim`` motors (0 for None).

    Each step: ``trials`` evaluations and, where the posture moved, its
    derivatives (a gradient, counted as :data:`GRADIENT_EVALS`; the Newton
    polish: ``dim + 1`` gradients).
    """
    if settings is None:
        return 0
    grad = GRADIENT_EVALS * (dim + 1 if settings.method == "newton" else 1)
    return settings.steps * (settings.trials + grad)


class PolishResult(NamedTuple):
    """Outcome of :func:`polish` (a pytree; batched under ``vmap``).

    Attributes:
      x: (d,) the polished posture (the start where no step passed).
      value: its :class:`~ngik_jax.CostValue` under the whole cost.
      n_steps: () int32, steps taken (that passed the check).
      n_evals: () int32, evaluations spent (trials, plus gradients counted
        as :data:`GRADIENT_EVALS` each).
      found_at: () int32, the evaluation count (1-based, within the polish)
        of the trial that became ``x``; 0 if no step passed.
    """

    x: jax.Array
    value: Any
    n_steps: jax.Array
    n_evals: jax.Array
    found_at: jax.Array


class _Carry(NamedTuple):
    x: jax.Array
    value: Any
    g: jax.Array  # the projected gradient at x (valid where not stale)
    h: jax.Array  # the Newton polish's model matrix at x, else (0, 0)
    stale: jax.Array  # x moved: its derivatives are still to be computed (and counted)
    damping: jax.Array  # the Newton polish's damping offset (negative after failures)
    opt_state: Any
    it: jax.Array
    n_steps: jax.Array
    fails: jax.Array
    done: jax.Array
    n_evals: jax.Array
    found_at: jax.Array


def _direction(settings: PolishSettings) -> optax.GradientTransformation:
    """The optax transformation that turns a gradient into a step."""
    if settings.method in ("lbfgs", "newton"):  # newton: unused (no state)
        return optax.chain(optax.scale_by_lbfgs(memory_size=settings.memory), optax.scale(-1.0))
    return optax.adam(settings.lr)


def _newton_model(H: jax.Array, J: jax.Array, c: jax.Array, free: jax.Array) -> jax.Array:
    """The Newton polish's model matrix: ``|H|`` plus stiff rows for the clearances close to zero.

    ``|H|`` is the Hessian with absolute eigenvalues (saddle-free Newton), on
    the free coordinates only; each clearance ``c_i`` below
    :data:`CLEARANCE_ACTIVE` adds ``rho_i j_i j_i^T`` (``j_i`` its gradient,
    ``rho_i = CLEARANCE_STIFFNESS max|w| / |j_i|^2``), so a step barely moves
    along ``j_i``: it slides along a near contact instead of into it.
    """
    mask = free[:, None] & free[None, :]
    H = jnp.where(mask & jnp.isfinite(H), H, 0.0)
    w, V = jnp.linalg.eigh(0.5 * (H + H.T))
    a = jnp.abs(w)
    M = (V * a[None, :]) @ V.T
    if J.shape[0]:
        J = jnp.where(free[None, :] & jnp.isfinite(J), J, 0.0)
        n2 = jnp.sum(J * J, axis=1)
        near = (c < CLEARANCE_ACTIVE) & (n2 > 0)
        rho = jnp.where(near, CLEARANCE_STIFFNESS * jnp.max(a) / jnp.where(n2 > 0, n2, 1.0), 0.0)
        M = M + (J * rho[:, None]).T @ J
    return jnp.where(mask, M, 0.0)


def _newton_directions(
    g: jax.Array,
    M: jax.Array,
    free: jax.Array,
    trials: int,
    shrink: float,
    offset: jax.Array,
) -> jax.Array:
    """(trials, d) damped Newton steps ``-(M + lam_k I)^-1 g``, ``lam_k = max|w| shrink^-(k + offset)``.

    ``M`` from :func:`_newton_model` (positive semidefinite); blocked
    coordinates do not move. ``offset`` < 0 damps more (after a failed step).
    """
    w, V = jnp.linalg.eigh(M)
    a = jnp.maximum(w, 0.0)
    k = jnp.arange(trials, dtype=g.dtype) + offset
    lam = jnp.maximum(jnp.max(a), 1e-12) * jnp.asarray(shrink, g.dtype) ** -k
    gv = V.T @ g
    D = -(gv[None, :] / (a[None, :] + lam[:, None])) @ V.T
    return jnp.where(free[None, :], D, 0.0)


def _blocked(g: jax.Array, x: jax.Array, lower: jax.Array, upper: jax.Array) -> jax.Array:
    """Coordinates whose descent would push out through an active limit."""
    return ((x <= lower) & (g > 0)) | ((x >= upper) & (g < 0))


def _project(g: jax.Array, x: jax.Array, lower: jax.Array, upper: jax.Array) -> jax.Array:
    """Zero the gradient's non-finite components and those pushing out through an active limit."""
    g = jnp.where(jnp.isfinite(g), g, 0.0)
    return jnp.where(_blocked(g, x, lower, upper), 0.0, g)


def polish(
    settings: PolishSettings,
    evaluate: Callable[[jax.Array], Any],
    gradient_fn: Callable[[jax.Array], jax.Array],
    guard: Sequence[str],
    x0: jax.Array,
    value0: Any,
    lower: Any,
    upper: Any,
    clearances: Callable[[jax.Array], jax.Array] | None = None,
) -> PolishResult:
    """Polish one posture with gradient steps, each checked against the whole cost.

    A pure JAX function (jit and vmap it); the steps run in one
    ``jax.lax.while_loop``.

    Args:
      settings: from :func:`polish_settings`.
      evaluate: ``X (K, d) -> CostValue`` with a leading axis K: the WHOLE
        cost of K postures (total, per-term contributions and raw values).
      gradient_fn: ``x (d,) -> ()``, the differentiable part's total.
      guard: names of the terms (keys of ``CostValue.raw``) whose raw value
        a step may never increase: the hard and the non-differentiable terms.
      x0: (d,) the start, inside ``[lower, upper]``.
      value0: ``x0``'s CostValue (no leading axis).
      lower, upper: (d,) or scalar joint limits.
      clearances: ``x (d,) -> (n_c,)``, values (e.g. contact distances, m)
        that the Newton polish slides along where they are below
        :data:`CLEARANCE_ACTIVE` (the :data:`CLEARANCE_PAIRS` smallest; their
        gradients by forward differences, at the same postures as the
        Hessian's); None: none.

    Returns:
      A :class:`PolishResult`.
    """
    tx = _direction(settings)
    x0 = jnp.asarray(x0)
    d_ = x0.shape[0]
    lower = jnp.broadcast_to(jnp.asarray(lower, x0.dtype), x0.shape)
    upper = jnp.broadcast_to(jnp.asarray(upper, x0.dtype), x0.shape)
    alphas = jnp.asarray(settings.shrink ** -np.arange(settings.trials), x0.dtype)

    grad = jax.grad(lambda x: jnp.asarray(gradient_fn(x), x0.dtype))
    newton = settings.method == "newton"
    if newton:
        # the Hessian (and the clearances' Jacobian) by forward differences:
        # d more gradients in the same batch as the gradient itself
        shifts = jnp.concatenate([jnp.zeros((1, d_), x0.dtype), _FD_STEP * jnp.eye(d_, dtype=x0.dtype)])

        def derivatives(x):
            X = x + shifts
            G = jax.vmap(grad)(X)
            g = _project(G[0], x, lower, upper)
            H = (G[1:] - G[0][None, :]) / _FD_STEP
            if clearances is None:
                c, J = jnp.zeros((0,), x0.dtype), jnp.zeros((0, d_), x0.dtype)
            else:
                # the CLEARANCE_PAIRS smallest clearances at x, and at the shifted
                # postures: one plain batched pass over x and them (not inside the
                # gradient's: much cheaper on the CPU; one trace of the contacts)
                C_all = jax.vmap(lambda y: jnp.asarray(clearances(y), x0.dtype))(X)
                c_all = C_all[0]
                _, near = jax.lax.top_k(-c_all, min(CLEARANCE_PAIRS, c_all.shape[0]))
                C = C_all[1:, near]
                c = c_all[near]
                J = ((C - c[None, :]) / _FD_STEP).T  # (k, d)
            return g, _newton_model(H, J, c, g != 0)
    else:

        def derivatives(x):
            return _project(grad(x), x, lower, upper), jnp.zeros((0, 0), x0.dtype)

    grad_cost = GRADIENT_EVALS * (d_ + 1 if newton else 1)
    zero = jnp.zeros((), jnp.int32)

    def step(c: _Carry) -> _Carry:
        # the derivatives at x, once per posture (the program has one copy of
        # the gradient graph; a failed step keeps the ones in hand)
        g_new, h_new = derivatives(c.x)
        g, h = jnp.where(c.stale, g_new, c.g), jnp.where(c.stale, h_new, c.h)
        n_evals = c.n_evals + jnp.where(c.stale, grad_cost, 0)
        flat = ~jnp.any(g != 0)
        upd, state = tx.update(g, c.opt_state, c.x)
        if newton:
            D = _newton_directions(g, h, g != 0, settings.trials, settings.shrink, c.damping)
        else:
            slope = jnp.dot(upd, g)
            steepest = -g * jnp.minimum(1.0, 1.0 / jnp.linalg.norm(g))
            d = jnp.where((slope < 0) & jnp.all(jnp.isfinite(upd)), upd, steepest)
            D = alphas[:, None] * d
        X = jnp.clip(c.x + D, lower, upper)
        V = evaluate(X)
        ok = jnp.isfinite(V.total) & (V.total < c.value.total) & ~flat
        for name in guard:
            ok &= V.raw[name] <= c.value.raw[name]
        j = jnp.argmin(jnp.where(ok, V.total, jnp.inf))
        took = ok[j]
        x = jnp.where(took, X[j], c.x)
        value = jax.tree_util.tree_map(lambda new, old: jnp.where(took, new[j], old), V, c.value)
        # after a failure the optimizer's memory is dropped (the next step
        # starts afresh) and the Newton polish damps harder
        state = jax.tree_util.tree_map(lambda a, b: jnp.where(took, a, b), state, tx.init(x))
        fails = jnp.where(took, 0, c.fails + 1)
        return _Carry(
            x=x,
            value=value,
            g=g,
            h=h,
            stale=took,
            damping=jnp.where(took, 0.0, c.damping - settings.trials).astype(x0.dtype),
            opt_state=state,
            it=c.it + 1,
            n_steps=c.n_steps + took.astype(jnp.int32),
            fails=fails,
            done=(fails >= 2) | flat,
            n_evals=(n_evals + jnp.where(flat, 0, settings.trials)).astype(jnp.int32),
            found_at=jnp.where(took, n_evals + j.astype(jnp.int32) + 1, c.found_at),
        )

    start = _Carry(
        x=x0,
        value=value0,
        g=jnp.zeros_like(x0),
        h=jnp.zeros((d_, d_) if newton else (0, 0), x0.dtype),
        stale=jnp.asarray(True),
        damping=jnp.zeros((), x0.dtype),
        opt_state=tx.init(x0),
        it=zero,
        n_steps=zero,
        fails=zero,
        done=~jnp.isfinite(value0.total),
        n_evals=zero,
        found_at=zero,
    )
    end = jax.lax.while_loop(lambda c: ~c.done & (c.it < settings.steps), step, start)
    return PolishResult(end.x, end.value, end.n_steps, end.n_evals, end.found_at)
