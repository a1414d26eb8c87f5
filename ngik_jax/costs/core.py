"""The cost machinery: :class:`Term`, :func:`term`, :class:`Cost` and :func:`compose`.

A cost term is a pure function ``fn(poses, q, world, params) -> scalar >= 0``
of one kinematics pass (:class:`~ngik_jax.Poses`), the motor posture ``q``, the
:class:`~ngik_jax.World`, and the term's own parameters (a pytree of arrays).
:func:`compose` sums named terms with weights passed as data, so weights and
targets change without recompiling; :meth:`Cost.with_weights` and
:meth:`Cost.with_params` are the checks of new weights and parameters
(:func:`check_weight` is the one check of every weight). The terms of the
paper's Table I are built on these in :mod:`ngik_jax.costs.posture`,
:mod:`ngik_jax.costs.contact` and :mod:`ngik_jax.costs.pose`; import them all
from :mod:`ngik_jax.costs`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ngik_jax import checks
from ngik_jax.errors import InvalidParameterError, ShapeError, unknown_name

__all__ = ["Term", "Cost", "CostValue", "TermFn", "finite_as", "check_weight", "term", "compose"]

TermFn = Callable[[Any, jax.Array, Any, Any], jax.Array]


@dataclass(frozen=True)
class Term:
    """One cost term: a pure function plus its parameters and default weight.

    Attributes:
      fn: ``fn(poses, q, world, params) -> ()`` non-negative cost.
      params: pytree of arrays passed to ``fn`` (data: vmappable, no recompile).
      weight: default weight in the composed cost.
      hard: a pass/fail constraint: a posture is feasible only where this term is 0.
      needs_contacts: the term reads ``poses.contact_dist``.
      spec: JSON-able description (kind and arguments), stored with roadmaps.
      differentiable: ``fn`` is differentiable in ``q`` (almost everywhere:
        piecewise smooth, like a squared distance outside a box) and its
        gradient is meaningful, so the gradient polish of
        :class:`~ngik_jax.Solver` (``polish=``) may follow it.
      surrogate: for a term that is not differentiable, an optional smooth
        stand-in with ``fn``'s signature that the polish follows instead
        (e.g. the collision term's penetration depth); the polish still
        judges every step by ``fn`` itself.
      contact_range: for a term that reads contact distances, the distance
        (m) beyond which its value (and its surrogate's) no longer depends on
        a pair's distance, as ``contact_range(params) -> scalar`` (params may
        be traced), e.g. the collision term's margin plus its barrier width.
        The kinematics then computes exact distances only up to the largest
        range of a cost's terms (:mod:`ngik_jax.broadphase`); farther pairs
        report a lower bound that is itself beyond the range. None (the
        default for a user's term): every distance exact.

    Build terms with the constructors of :mod:`ngik_jax.costs` or :func:`term`, not
    directly.
    """

    fn: TermFn
    params: Any = None
    weight: float = 1.0
    hard: bool = False
    needs_contacts: bool = False
    spec: dict = field(default_factory=dict)
    differentiable: bool = False
    surrogate: TermFn | None = None
    contact_range: Callable[[Any], Any] | None = None

    @property
    def gradient_fn(self) -> TermFn | None:
        """The function the gradient polish differentiates: ``fn`` if differentiable, else the surrogate (or None)."""
        return self.fn if self.differentiable else self.surrogate


class CostValue(NamedTuple):
    """A composed cost evaluated at one posture.

    Attributes:
      total: () the weighted sum.
      terms: dict name -> () weighted contribution (they sum to ``total``).
      raw: dict name -> () unweighted term value.
      feasible: () bool, every hard term is zero.
    """

    total: jax.Array
    terms: dict
    raw: dict
    feasible: jax.Array


def _is_bool(a: Any) -> bool:
    """``a`` is a bool or an array of bools (NumPy, JAX or a list of them)."""
    dtype = getattr(a, "dtype", None)
    if dtype is None:
        try:
            dtype = np.asarray(a).dtype
        except (TypeError, ValueError):
            return False
    return np.dtype(dtype) == np.bool_


def finite_as(a: Any, dtype: Any) -> bool:
    """``a`` is numeric (not strings: ``"10"`` is no number) and stays finite once cast to ``dtype``
    (float32 overflows at 3.4e38)."""
    try:
        raw = np.asarray(a)
        if raw.dtype.kind not in "biuf":  # str, bytes, objects, complex
            return False
        x = raw.astype(np.float64)
    except (TypeError, ValueError):
        return False
    if not np.all(np.isfinite(x)):
        return False
    if np.issubdtype(dtype, np.floating):
        return bool(np.all(np.abs(x) <= np.finfo(dtype).max))
    return True


def check_weight(value: Any, name: str) -> float:
    """A term's weight as a float: a real number (not a bool, not a string), finite in float32, >= 0.

    The one check of every weight (the constructors' ``weight=``, ``compose(weights=...)``,
    :meth:`Cost.with_weights`, hence ``Solver.solve(weights=...)``): :func:`~ngik_jax.checks.check_float`.
    """
    return checks.check_float(value, f"weight of term {name!r}", minimum=0.0, float32=True)


def term(
    fn: TermFn,
    params: Any = None,
    *,
    weight: float = 1.0,
    hard: bool = False,
    needs_contacts: bool = False,
    spec: dict | None = None,
    differentiable: bool = False,
    surrogate: TermFn | None = None,
    contact_range: float | Callable[[Any], Any] | None = None,
) -> Term:
    """Wrap a user's function as a cost term.

    Args:
      fn: ``fn(poses, q, world, params) -> scalar``; must be a JAX function
        returning a non-negative value (it can be non-smooth or discrete).
      params: pytree of arrays handed to ``fn``.
      weight: default weight; hard: a pass/fail constraint; needs_contacts:
        ``fn`` (or ``surrogate``) reads contact distances.
      spec: JSON-able description.
      differentiable: ``fn`` has a meaningful gradient in ``q`` (default
        False: a user's term is a black box until it says otherwise). Only
        differentiable terms (and surrogates) steer the gradient polish of
        :class:`~ngik_jax.Solver`; every other term is only checked, never
        allowed to get worse.
      surrogate: a smooth stand-in for a non-differentiable ``fn`` (same
        signature) that the polish differentiates instead; not with
        ``differentiable=True``.
      contact_range: with ``needs_contacts``, the distance (m, >= 0) beyond
        which ``fn`` no longer depends on a pair's distance, or a function of
        ``params`` giving it (see :attr:`Term.contact_range`); None: ``fn``
        reads every distance exactly.

    Example:
      >>> import jax.numpy as jnp, ngik_jax as nj
      >>> lift = nj.costs.term(lambda poses, q, world, p: jnp.abs(q[0] - p), 0.3)
      >>> cost = nj.costs.compose(lift=lift)
      >>> float(cost.evaluate(None, jnp.zeros(3), None).total)  # doctest: +ELLIPSIS
      0.3...
    """
    if not callable(fn):
        raise InvalidParameterError(f"a cost term needs a callable, got {type(fn).__name__}")
    if not isinstance(differentiable, bool | np.bool_):
        raise InvalidParameterError(f"differentiable must be True or False, got {differentiable!r}")
    if surrogate is not None and not callable(surrogate):
        raise InvalidParameterError(f"a term's surrogate must be a callable, got {type(surrogate).__name__}")
    if surrogate is not None and differentiable:
        raise InvalidParameterError("a differentiable term needs no surrogate: give one or the other")
    if contact_range is not None and not callable(contact_range):
        reach = checks.check_float(contact_range, "contact_range", minimum=0.0)
        contact_range = lambda params: reach  # noqa: E731
    return Term(
        fn,
        params,
        check_weight(weight, getattr(fn, "__name__", "term")),
        bool(hard),
        bool(needs_contacts),
        spec or {"kind": "custom", "fn": getattr(fn, "__qualname__", repr(fn))},
        bool(differentiable),
        surrogate,
        contact_range,
    )


class Cost:
    """A weighted sum of named cost terms, see :func:`compose`.

    Args:
      terms: dict name -> :class:`Term` (non-empty, names non-empty strings).

    Costs add up (``cost_a + cost_b``, term names must differ); weights and
    parameters are validated data (:meth:`with_weights`, :meth:`with_params`)
    that change without recompiling.

    Example:
      >>> import jax.numpy as jnp, ngik_jax as nj
      >>> a = nj.compose(small=nj.costs.term(lambda poses, q, w, p: jnp.sum(q ** 2)))
      >>> b = nj.compose(big=nj.costs.term(lambda poses, q, w, p: jnp.abs(q[0]), weight=5.0))
      >>> cost = a + b
      >>> cost
      Cost(small*1, big*5)
      >>> weights = cost.with_weights(big=0.5)
      >>> float(cost.evaluate(None, jnp.array([2.0]), None, weights=weights).total)   # 4 + 0.5 * 2
      5.0
    """

    def __init__(self, terms: Mapping[str, Term]):
        if not terms:
            raise InvalidParameterError("a cost needs at least one term")
        for name, t in terms.items():
            if not isinstance(name, str) or not name:
                raise InvalidParameterError(f"term names must be non-empty strings, got {name!r}")
            if not isinstance(t, Term):
                raise InvalidParameterError(
                    f"term {name!r} must be a ngik_jax.costs.Term (wrap functions with costs.term), got {type(t).__name__}"
                )
        self._terms = dict(terms)

    @property
    def names(self) -> tuple[str, ...]:
        """Term names, in order."""
        return tuple(self._terms)

    @property
    def terms(self) -> dict[str, Term]:
        """The terms: dict name -> :class:`Term` (a copy)."""
        return dict(self._terms)

    @property
    def hard_names(self) -> tuple[str, ...]:
        """Names of the hard (pass/fail) terms."""
        return tuple(n for n, t in self._terms.items() if t.hard)

    @property
    def needs_contacts(self) -> bool:
        """Whether some term reads contact distances (the kinematics must compute them)."""
        return any(t.needs_contacts for t in self._terms.values())

    def contact_range(self, params: Mapping[str, Any] | None = None):
        """The largest contact distance (m) any term reads exactly, for these params (default the cost's own).

        What :func:`~ngik_jax.forward` needs as its ``contact_range``: the
        maximum of the terms' :attr:`Term.contact_range` over the terms that
        read contacts (a scalar, traced where the params are), or None when
        one of them declares none (every distance must then be exact) or no
        term reads contacts.
        """
        params = self.params if params is None else params
        reading = [(n, t) for n, t in self._terms.items() if t.needs_contacts]
        if not reading or any(t.contact_range is None for _, t in reading):
            return None
        out = None
        for n, t in reading:
            r = jnp.asarray(t.contact_range(params[n]), jnp.float32)
            out = r if out is None else jnp.maximum(out, r)
        return out

    @property
    def differentiable_names(self) -> tuple[str, ...]:
        """Names of the terms with a gradient: the differentiable ones and those with a surrogate."""
        return tuple(n for n, t in self._terms.items() if t.gradient_fn is not None)

    @property
    def nondifferentiable_names(self) -> tuple[str, ...]:
        """Names of the terms that are not differentiable themselves (with a surrogate or not)."""
        return tuple(n for n, t in self._terms.items() if not t.differentiable)

    def differentiable_part(self) -> Cost | None:
        """The cost's differentiable part, or None if it has none.

        A :class:`Cost` of the terms of :attr:`differentiable_names`, each
        with its :attr:`Term.gradient_fn` (a surrogate standing in for a
        non-differentiable term), none of them hard. It takes this cost's
        params and weights dicts unchanged (it reads only its own names), so
        ``part.evaluate(poses, q, world, params, weights).total`` is what the
        gradient polish of :class:`~ngik_jax.Solver` differentiates.

        Example:
          >>> import jax, jax.numpy as jnp, ngik_jax as nj
          >>> smooth = nj.costs.term(lambda poses, q, w, p: jnp.sum(q ** 2), differentiable=True)
          >>> gate = nj.costs.term(lambda poses, q, w, p: (q[0] > 0.5).astype(float), hard=True)
          >>> cost = nj.compose(smooth=smooth, gate=gate)
          >>> part = cost.differentiable_part()
          >>> part, cost.nondifferentiable_names
          (Cost(smooth*1), ('gate',))
          >>> jax.grad(lambda q: part.evaluate(None, q, None, cost.params, cost.weights).total)(jnp.ones(2))
          Array([2., 2.], dtype=float32)
        """
        part = {
            n: replace(t, fn=t.gradient_fn, hard=False, differentiable=True, surrogate=None)
            for n, t in self._terms.items()
            if t.gradient_fn is not None
        }
        return Cost(part) if part else None

    @property
    def params(self) -> dict:
        """Default parameters: dict term name -> params pytree."""
        return {n: t.params for n, t in self._terms.items()}

    @property
    def weights(self) -> dict:
        """Default weights: dict term name -> float32 scalar array."""
        return {n: jnp.float32(t.weight) for n, t in self._terms.items()}

    def with_weights(self, weights: Mapping[str, float] | None = None, **kw: float) -> dict:
        """Validated weights (defaults updated with the given ones), as data for :meth:`evaluate`.

        Args:
          weights: dict term name -> weight (>= 0, finite); or pass them as keywords.

        Returns:
          dict name -> float32 scalar for every term (the defaults where not given).

        Raises:
          UnknownNameError: a name that is not a term of this cost.
          InvalidParameterError: a NaN, infinite or negative weight.
        """
        if weights is not None and not isinstance(weights, Mapping):
            raise InvalidParameterError(f"weights must be a dict term name -> weight, got {type(weights).__name__}")
        new = dict(weights or {}, **kw)
        out = self.weights
        for name, w in new.items():
            if name not in self._terms:
                raise unknown_name("cost term", name, self.names)
            out[name] = jnp.float32(check_weight(w, name))
        return out

    def with_params(self, params: Mapping[str, Any] | None = None, **kw: Any) -> dict:
        """Parameters with some terms' pytrees replaced (same structure and shapes).

        Args:
          params: dict term name -> new params for that term: a whole pytree
            of the same structure and shapes as :attr:`params`, or, for a
            term whose params are a dict, a dict of just the entries to change
            (``{"reach": {"target": new_target}}``); or keywords.

        Returns:
          dict name -> params for every term, cast to the defaults' dtypes.

        Raises:
          UnknownNameError: not a term of this cost; ShapeError: another structure or shape.
          InvalidParameterError: NaN or infinite values, or booleans where the
            defaults are numbers (a bool is no number; the parameter is named).
        """
        if params is not None and not isinstance(params, Mapping):
            raise InvalidParameterError(f"params must be a dict term name -> params, got {type(params).__name__}")
        new = dict(params or {}, **kw)
        out = self.params
        for name, p in new.items():
            if name not in self._terms:
                raise unknown_name("cost term", name, self.names)
            if isinstance(p, Mapping) and isinstance(out[name], Mapping) and set(p) < set(out[name]):
                p = {**out[name], **p}  # a partial update of a dict of params
            elif isinstance(p, Mapping) and isinstance(out[name], Mapping) and not set(p) <= set(out[name]):
                bad = sorted(set(p) - set(out[name]), key=str)[0]
                raise unknown_name(f"parameter of term {name!r}", bad, tuple(out[name]))
            ref = jax.tree_util.tree_structure(out[name])
            if jax.tree_util.tree_structure(p) != ref:
                raise ShapeError(f"parameters of term {name!r} must have structure {ref}")
            leaves = jax.tree_util.tree_flatten_with_path(p)[0]
            for (path, a), b in zip(leaves, jax.tree_util.tree_leaves(out[name])):
                if np.shape(a) != np.shape(b):
                    raise ShapeError(f"parameter of term {name!r} must have shape {np.shape(b)}, got {np.shape(a)}")
                if _is_bool(a) and not _is_bool(b):  # True is no number (as weights and postures refuse it)
                    raise InvalidParameterError(
                        f"parameter {jax.tree_util.keystr(path) or '(the whole pytree)'} of term {name!r} "
                        f"must be numbers ({np.asarray(b).dtype}), not booleans: got bools of shape {np.shape(a)}"
                    )
                if not finite_as(a, np.asarray(b).dtype):
                    raise InvalidParameterError(
                        f"parameter of term {name!r} contains NaN or inf "
                        f"(or values beyond its {np.asarray(b).dtype} range)"
                    )
            out[name] = jax.tree_util.tree_map(lambda a, b: jnp.asarray(a, jnp.asarray(b).dtype), p, out[name])
        return out

    def evaluate(self, poses, q, world, params: Mapping | None = None, weights: Mapping | None = None) -> CostValue:
        """Evaluate at one posture (a JAX function; jit and vmap it).

        Args:
          poses: the :class:`~ngik_jax.Poses` of ``q``.
          q: (n_motors,) the posture.
          world: the :class:`~ngik_jax.World`.
          params: dict name -> params (default :attr:`params`).
          weights: dict name -> weight (default :attr:`weights`).

        Returns:
          A :class:`CostValue`.
        """
        from ngik_jax.geometry.kinematics import Poses

        if poses is not None and not isinstance(poses, Poses):  # None: for terms that read q alone
            raise InvalidParameterError(
                f"poses must be the ngik_jax.Poses of a kinematics pass (ngik_jax.forward) "
                f"or None, got {type(poses).__name__}"
            )
        params = self.params if params is None else params
        weights = self.weights if weights is None else weights
        for what, value in (("params", params), ("weights", weights)):
            if not isinstance(value, Mapping):
                raise InvalidParameterError(
                    f"{what} must be a dict term name -> {what[:-1]}, got {type(value).__name__}"
                )
            missing = [n for n in self._terms if n not in value]
            if missing:
                raise InvalidParameterError(f"{what} has no entry for term(s) {missing} (see Cost.with_{what})")
        raw, contrib = {}, {}
        for name, t in self._terms.items():
            raw[name] = jnp.asarray(t.fn(poses, q, world, params[name]), jnp.float32)
            contrib[name] = weights[name] * raw[name]
        total = sum(contrib.values())
        hard = [raw[n] <= 0.0 for n in self.hard_names]
        feasible = jnp.all(jnp.stack(hard)) if hard else jnp.bool_(True)
        return CostValue(total, contrib, raw, feasible)

    __call__ = evaluate

    def describe(self) -> dict:
        """JSON-able description (kinds, arguments, weights), stored with roadmaps."""
        return {n: dict(t.spec, weight=t.weight, hard=t.hard) for n, t in self._terms.items()}

    def __add__(self, other: Cost) -> Cost:
        """The cost with the terms of both (names must not clash: InvalidParameterError)."""
        if not isinstance(other, Cost):
            return NotImplemented
        clash = set(self.names) & set(other.names)
        if clash:
            raise InvalidParameterError(f"both costs have terms named {sorted(clash)}")
        return Cost({**self._terms, **other._terms})

    def __repr__(self) -> str:
        body = ", ".join(f"{n}{'!' if t.hard else ''}*{t.weight:g}" for n, t in self._terms.items())
        return f"Cost({body})"


def compose(
    terms: Mapping[str, Term] | None = None, /, *, weights: Mapping[str, float] | None = None, **named: Term
) -> Cost:
    """Combine named terms into one weighted cost.

    Args:
      terms: dict name -> :class:`Term` (or pass them as keyword arguments).
      weights: optional dict name -> weight overriding the terms' defaults.

    Returns:
      A :class:`Cost`; ``cost.evaluate(poses, q, world)`` gives the total and
      the per-term values.

    Example:
      >>> import jax.numpy as jnp, ngik_jax as nj
      >>> a = nj.costs.term(lambda poses, q, w, p: jnp.sum(q ** 2))
      >>> b = nj.costs.term(lambda poses, q, w, p: (q[0] > 0.5).astype(float), hard=True)
      >>> cost = nj.costs.compose(smooth=a, gate=b, weights={"gate": 10.0})
      >>> v = cost.evaluate(None, jnp.array([1.0, 0.0]), None)
      >>> float(v.total), float(v.terms["gate"]), bool(v.feasible)
      (11.0, 10.0, False)
    """
    if terms is not None and not isinstance(terms, Mapping):
        raise InvalidParameterError(f"terms must be a dict name -> Term, got {type(terms).__name__}")
    if weights is not None and not isinstance(weights, Mapping):
        raise InvalidParameterError(f"weights must be a dict term name -> weight, got {type(weights).__name__}")
    all_terms = dict(terms or {})
    for name, t in named.items():
        if name in all_terms:
            raise InvalidParameterError(f"term {name!r} given twice")
        all_terms[name] = t
    for name, t in list(all_terms.items()):
        if callable(t) and not isinstance(t, Term):
            all_terms[name] = term(t)
    cost = Cost(all_terms)
    if weights:
        for name, w in weights.items():
            if name not in all_terms:
                raise unknown_name("cost term", name, all_terms)
            all_terms[name] = replace(all_terms[name], weight=check_weight(w, name))
        cost = Cost(all_terms)
    return cost
