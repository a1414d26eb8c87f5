"""Cost terms (the paper's Table I) and their weighted composition.

A cost term is a pure function ``fn(poses, q, world, params) -> scalar >= 0``
of one kinematics pass (:class:`~ngik_jax.Poses`), the motor posture ``q``, the
:class:`~ngik_jax.World`, and the term's own parameters (a pytree of arrays:
targets, masks, distances). The constructors below resolve names on the host,
validate everything, and return a :class:`Term`; :func:`compose` sums named
terms with weights passed as data, so weights and targets change without
recompiling. A user's own term is any JAX function with the same signature,
wrapped with :func:`term`.

Conventions (documented departures from the paper's printed formulas):

* orientation and pointing: ``(1 - u . v) / 2`` -- zero when aligned, one when
  opposite (the paper prints ``(u^T R v + 1) / 2``, which is zero when
  anti-aligned);
* repel: ``max(0, d - |v1 - v2|) / d`` -- zero beyond ``d``, rising to one at
  contact (the paper prints ``min(0, ...)``, which is never positive);
* position: squared distance in m^2 outside the target volume (a point, a
  box or a sphere), with optional masking of world axes;
* home posture: weighted mean of squared motor offsets (rad^2);
* collision: number of penetrating declared pairs (hard), plus an optional
  penetration-depth part.

The examples use the shipped two-link planar arm
(:func:`ngik_jax.robots.two_link_arm`; a robot of one's own is loaded from its
MJCF with :func:`ngik_jax.load_robot`, the iCub with
:func:`ngik_jax.robots.icub`) and call
a term's function directly, ``term.fn(poses, q, world, term.params)``; in
practice terms are composed with :func:`compose` and evaluated by a
:class:`~ngik_jax.Solver`. ``tests/test_doctests.py`` runs them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ngik_jax import _frames as fr
from ngik_jax import checks
from ngik_jax.errors import InvalidParameterError, ShapeError, unknown_name

__all__ = [
    "Term",
    "Cost",
    "CostValue",
    "finite_as",
    "term",
    "compose",
    "home_posture",
    "collision",
    "joint_inequalities",
    "position",
    "orientation",
    "pointing",
    "repel",
]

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

    Build terms with the constructors of this module or :func:`term`, not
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


_finite_as = finite_as  # the old private name


def _weight(value: Any, name: str) -> float:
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
        _weight(weight, getattr(fn, "__name__", "term")),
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
            out[name] = jnp.float32(_weight(w, name))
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
        from ngik_jax.kinematics import Poses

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
            all_terms[name] = replace(all_terms[name], weight=_weight(w, name))
        cost = Cost(all_terms)
    return cost


# ----------------------------------------------------------------- geometry
_NEAR = 1e-4  # m: below this distance a pointing direction is undefined


def _axis(poses, frame: int, axis):
    return poses.frame_rot[frame] @ axis


def _align(u, v):
    """(1 - u.v)/2 for unit vectors: 0 aligned, 1 opposite."""
    return jnp.clip((1.0 - jnp.dot(u, v)) * 0.5, 0.0, 1.0)


# ----------------------------------------------------------------- Table I
def home_posture(robot, *, home: Any = None, weights: Any = None, weight: float = 1.0) -> Term:
    """Weighted distance to a home posture.

    ``sum_i w_i (q_i - home_i)^2 / sum_i w_i`` (rad^2), so the torso can be
    penalised more than the arms.

    Args:
      robot: the robot.
      home: (n_motors,) home posture; default ``robot.home``.
      weights: (n_motors,) per-motor weights >= 0; default ``robot.home_weights``.
      weight: the term's weight.

    Returns:
      A soft :class:`Term` (rad^2).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> t = nj.costs.home_posture(arm, home=[0.0, 0.0], weights=[1.0, 3.0])
      >>> round(float(t.fn(poses, np.array([0.2, 0.1]), None, t.params)), 4)   # (0.04 + 3 * 0.01) / 4
      0.0175
    """
    checks.check_robot(robot)
    n = robot.n_motors
    h = fr.vector(robot.home if home is None else home, "home posture", n)
    try:
        w = np.asarray(robot.home_weights if weights is None else weights, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"home-posture weights must be numbers, got {weights!r}") from None
    if w.shape != (n,):
        raise ShapeError(f"home-posture weights must have shape ({n},), got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise InvalidParameterError("home-posture weights must be finite, >= 0 and not all zero")

    def fn(poses, q, world, p):
        return jnp.sum(p["w"] * (q - p["home"]) ** 2) / jnp.sum(p["w"])

    return Term(
        fn,
        {"home": h, "w": jnp.asarray(w, jnp.float32)},
        _weight(weight, "home_posture"),
        spec={"kind": "home_posture"},
        differentiable=True,
    )


def joint_inequalities(
    robot,
    motors: Sequence[str],
    A: Any,
    lower: Any = None,
    upper: Any = None,
    *,
    weight: float = 1.0,
    hard: bool = True,
) -> Term:
    """Linear inequalities on motor values: ``lower <= A @ q[motors] <= upper``.

    For couplings that a box of joint limits cannot express, such as the
    iCub shoulder's cable-length constraints
    (:func:`ngik_jax.robots.icub_shoulder_cables`). The value is the summed
    violation ``sum_r max(0, lower_r - a_r q) + max(0, a_r q - upper_r)``
    (rad, or the rows' units), zero exactly where every row holds.

    Args:
      robot: the robot.
      motors: names of the k motors the rows read.
      A: (r, k) coefficients.
      lower: (r,) lower bounds (radians for rows of angles); -inf or None
        for none.
      upper: (r,) upper bounds; +inf or None for none.
      weight: the term's weight.
      hard: a pass/fail constraint (the default) or a soft penalty.

    Returns:
      A :class:`Term` (hard by default).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> t = nj.costs.joint_inequalities(arm, ["shoulder", "elbow"], [[1.0, 1.0]], upper=[1.0])
      >>> q = np.array([0.8, 0.5])                          # shoulder + elbow = 1.3 > 1
      >>> round(float(t.fn(None, q, None, t.params)), 4), t.hard
      (0.3, True)
    """
    checks.check_robot(robot)
    if isinstance(motors, str) or not isinstance(motors, Sequence) or not motors:
        raise InvalidParameterError(f"joint_inequalities needs a non-empty list of motor names, got {motors!r}")
    idx = np.array([robot.motor(m) for m in motors], np.int32)
    if len(set(idx.tolist())) != len(idx):
        raise InvalidParameterError(f"joint_inequalities motors repeat: {list(motors)}")
    try:
        A = np.asarray(A, np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"joint_inequalities A must be numbers, got {A!r}") from None
    if A.ndim != 2 or A.shape[1] != len(idx) or A.shape[0] == 0:
        raise ShapeError(
            f"joint_inequalities A must have shape (rows, {len(idx)}) for {len(idx)} motors, got {A.shape}"
        )
    if not finite_as(A, np.float32):
        raise InvalidParameterError("joint_inequalities A must be finite")
    r = A.shape[0]

    def bound(b, what, fill):
        if b is None:
            return np.full(r, fill)
        try:
            b = np.asarray(b, np.float64)
        except (TypeError, ValueError):
            raise InvalidParameterError(f"joint_inequalities {what} must be numbers, got {b!r}") from None
        if b.shape != (r,):
            raise ShapeError(f"joint_inequalities {what} must have shape ({r},) (one per row of A), got {b.shape}")
        if np.any(np.isnan(b)) or np.any(b == -fill):
            raise InvalidParameterError(f"joint_inequalities {what} must not be NaN or {-fill}")
        return b

    lo, hi = bound(lower, "lower", -np.inf), bound(upper, "upper", np.inf)
    if np.any(lo > hi):
        raise InvalidParameterError(
            f"joint_inequalities lower must be <= upper, rows {np.nonzero(lo > hi)[0].tolist()}"
        )
    big = float(fr.F32_MAX)
    params = {
        "A": jnp.asarray(A, jnp.float32),
        "lower": jnp.asarray(np.clip(lo, -big, big), jnp.float32),
        "upper": jnp.asarray(np.clip(hi, -big, big), jnp.float32),
    }

    def fn(poses, q, world, p):
        v = p["A"] @ q[idx]
        return jnp.sum(jnp.maximum(p["lower"] - v, 0.0) + jnp.maximum(v - p["upper"], 0.0))

    return Term(
        fn,
        params,
        _weight(weight, "joint_inequalities"),
        hard=bool(hard),
        spec={
            "kind": "joint_inequalities",
            "motors": list(motors),
            "A": A.tolist(),
            "lower": [None if not np.isfinite(x) else float(x) for x in lo],
            "upper": [None if not np.isfinite(x) else float(x) for x in hi],
        },
        differentiable=True,
    )


def _pair_mask(robot, ignore: Sequence[str]) -> np.ndarray:
    """1 for declared pairs that involve none of the ignored geoms/bodies."""
    m = robot.mj_model
    bad_geoms: set[int] = set()
    body_names = {m.body(i).name: i for i in range(m.nbody)}
    geom_names = {m.geom(i).name: i for i in range(m.ngeom) if m.geom(i).name}
    for name in ignore:
        if name in geom_names:
            bad_geoms.add(geom_names[name])
        elif name in body_names:
            root = body_names[name]
            for g in range(m.ngeom):
                b = int(m.geom_bodyid[g])
                while b != 0 and b != root:
                    b = int(m.body_parentid[b])
                if b == root:
                    bad_geoms.add(g)
        else:
            raise unknown_name("geom or body", name, list(body_names) + list(geom_names))
    keep = [not (int(a) in bad_geoms or int(b) in bad_geoms) for a, b in zip(robot.pairs.geom1, robot.pairs.geom2)]
    return np.asarray(keep, dtype=np.float32)


def collision(
    robot,
    *,
    depth_weight: float = 0.0,
    margin: float = 0.0,
    ignore: Sequence[str] = (),
    weight: float = 1.0,
    barrier: float = 0.0,
) -> Term:
    """Number of penetrating contact pairs: a hard, discrete term.

    ``#{pairs: dist < margin} + depth_weight * sum(max(0, margin - dist))``
    over the declared pairs.

    The count is not differentiable. For the gradient polish of
    :class:`~ngik_jax.Solver` the term has a smooth surrogate when
    ``depth_weight > 0`` or ``barrier > 0``: the depth part plus, with a
    barrier ``b``, ``sum((max(0, b - (dist - margin)) / b)^2)`` (zero for
    pairs farther than ``b`` beyond the margin, one at contact). Without one
    (the default) the polish does not differentiate through the contacts at
    all (on the CPU that gradient costs some hundred evaluations) and relies
    on its check: no step that adds a contact is ever taken.

    Args:
      robot: the robot.
      depth_weight: weight of the summed penetration depth (1/m), >= 0.
      margin: safety margin (m), >= 0: pairs closer than this count as contacts.
      ignore: names of geoms or bodies (with their subtrees) whose pairs are
        left out, e.g. ``("box",)`` while holding the box (one name may be
        given as a plain string).
      weight: the term's weight.
      barrier: width (m) of the surrogate's barrier, >= 0 (0: none).

    Returns:
      A hard :class:`Term` that reads ``poses.contact_dist``.

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> t, q, world = nj.costs.collision(arm), np.zeros(2), nj.default_world(arm)
      >>> float(t.fn(nj.forward(arm, q, world), q, world, t.params))
      0.0
      >>> world = nj.move(arm, world, "ball", pos=(0.2, 0.0, 0.0))     # onto the upper link
      >>> float(t.fn(nj.forward(arm, q, world), q, world, t.params))
      1.0
      >>> free = nj.costs.collision(arm, ignore="upper")               # its pairs left out
      >>> float(free.fn(nj.forward(arm, q, world), q, world, free.params))
      0.0
    """
    checks.check_robot(robot)
    if robot.npair == 0:
        raise InvalidParameterError(f"robot {robot.name!r} declares no contact pairs")
    ignore = (ignore,) if isinstance(ignore, str) else ignore
    if not isinstance(ignore, Sequence | set | frozenset) or not all(isinstance(n, str) for n in ignore):
        raise InvalidParameterError(f"collision ignore must be a geom or body name or a list of them, got {ignore!r}")
    ignore = tuple(ignore)
    mask = _pair_mask(robot, ignore)
    params = {
        "mask": jnp.asarray(mask),
        "margin": jnp.float32(fr.nonnegative(margin, "collision margin")),
        "depth_weight": jnp.float32(fr.nonnegative(depth_weight, "collision depth_weight")),
    }

    width = fr.nonnegative(barrier, "collision barrier")

    def fn(poses, q, world, p):
        d = poses.contact_dist
        count = jnp.sum(p["mask"] * (d < p["margin"]))
        depth = jnp.sum(p["mask"] * jnp.maximum(p["margin"] - d, 0.0))
        return count + p["depth_weight"] * depth

    def surrogate(poses, q, world, p):
        d = poses.contact_dist
        out = p["depth_weight"] * jnp.sum(p["mask"] * jnp.maximum(p["margin"] - d, 0.0))
        if width > 0:
            out = out + jnp.sum(p["mask"] * (jnp.maximum(width - (d - p["margin"]), 0.0) / width) ** 2)
        return out

    spec = {"kind": "collision", "ignore": list(ignore), "margin": float(margin), "depth_weight": float(depth_weight)}
    if width > 0:
        spec["barrier"] = float(width)
    return Term(
        fn,
        params,
        _weight(weight, "collision"),
        hard=True,
        needs_contacts=True,
        spec=spec,
        surrogate=surrogate if (width > 0 or float(params["depth_weight"]) > 0) else None,
        # count, depth and barrier are all flat for pairs farther than margin + width
        contact_range=lambda p: p["margin"] + width,
    )


def position(
    robot, frame: str, target: Any, *, mask: Any = (1, 1, 1), shape: str = "point", size: Any = 0.0, weight: float = 1.0
) -> Term:
    """A body part to a point, a box or a sphere (zero cost inside), or to another body part.

    Cost: ``|e|^2`` (m^2) where ``e`` is the offset from ``mask * (frame - target)``
    to the target volume (zero inside it). Masked-out world axes are ignored:
    keeping one axis attracts to a plane, two axes to a line; a masked box or
    sphere becomes a slab or a cylinder.

    Args:
      robot: the robot.
      frame: the site or body to move.
      target: a fixed point (3,) in meters or the name of another frame.
      mask: (3,) 0/1 selection of world axes.
      shape: ``"point"``, ``"box"`` (half sizes ``size`` (3,), world-aligned) or
        ``"sphere"`` (radius ``size``).
      size: see ``shape``.
      weight: the term's weight.

    Returns:
      A soft :class:`Term` (m^2); its params ``{"target", "mask", "half"}``
      are data (a new target needs no recompile).

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> point = nj.costs.position(arm, "tip", (0.5, 0.0, 0.0))
      >>> round(float(point.fn(poses, q, None, point.params)), 4)              # (0.1 m)^2
      0.01
      >>> box = nj.costs.position(arm, "tip", (0.5, 0, 0), shape="box", size=(0.15, 0.1, 0.1))
      >>> float(box.fn(poses, q, None, box.params))                            # inside the box
      0.0
      >>> plane = nj.costs.position(arm, "tip", (0.0, 0.0, 0.1), mask=(0, 0, 1))   # only the height
      >>> round(float(plane.fn(poses, q, None, plane.params)), 4)
      0.01
    """
    checks.check_robot(robot)
    f = robot.frame(frame)
    tgt = fr.point(robot, target, "position target")
    m = fr.mask3(mask, "position mask")
    if not isinstance(shape, str):
        raise InvalidParameterError(f"position shape must be 'point', 'box' or 'sphere', got {shape!r}")
    if shape == "point":
        half = jnp.zeros(3, jnp.float32)
    elif shape == "box":
        half = fr.vector(size, "box half sizes")
        if np.any(np.asarray(half) < 0):
            raise InvalidParameterError("box half sizes must be >= 0")
    elif shape == "sphere":
        half = jnp.full(3, fr.nonnegative(size, "sphere radius"), jnp.float32)
    else:
        raise InvalidParameterError(f"position shape must be 'point', 'box' or 'sphere', got {shape!r}")
    sphere = shape == "sphere"

    def fn(poses, q, world, p):
        # masked-out axes are ignored before the volume is applied, so a masked
        # sphere is a cylinder (two axes kept) or a slab (one axis kept)
        e = p["mask"] * (poses.frame_pos[f] - fr.get_point(tgt, poses, p["target"]))
        if sphere:
            r = jnp.sqrt(jnp.sum(e * e) + 1e-12)
            e = e * jnp.maximum(0.0, 1.0 - p["half"][0] / r)
        else:
            e = e - jnp.clip(e, -p["half"], p["half"])
        return jnp.sum(e * e)

    params = {"target": tgt.value if tgt.value is not None else jnp.zeros(3, jnp.float32), "mask": m, "half": half}
    return Term(
        fn,
        params,
        _weight(weight, "position"),
        spec={
            "kind": "position",
            "frame": frame,
            "target": tgt.label,
            "shape": shape,
            "mask": np.asarray(m).tolist(),
            "size": np.asarray(size, float).tolist(),
        },
        differentiable=True,
    )


def orientation(
    robot,
    frame: str,
    *,
    axis: Any = (0, 0, 1),
    target: Any = (0, 0, 1),
    target_axis: Any = (0, 0, 1),
    weight: float = 1.0,
) -> Term:
    """A body axis toward a fixed direction, or toward another body's axis.

    Cost ``(1 - u . v) / 2``: 0 aligned, 1 opposite.

    Args:
      robot: the robot.
      frame: the site or body whose axis is steered.
      axis: (3,) the axis in the frame's local coordinates.
      target: a fixed world direction (3,) or the name of another frame.
      target_axis: (3,) that frame's local axis, when ``target`` is a frame.
      weight: the term's weight.

    Returns:
      A soft :class:`Term`, in [0, 1].

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> along = nj.costs.orientation(arm, "tip", axis=(1, 0, 0), target=(1, 0, 0))
      >>> across = nj.costs.orientation(arm, "tip", axis=(1, 0, 0), target=(0, 1, 0))
      >>> float(along.fn(poses, q, None, along.params)), float(across.fn(poses, q, None, across.params))
      (0.0, 0.5)
    """
    checks.check_robot(robot)
    f = robot.frame(frame)
    ax = fr.vector(axis, "orientation axis", unit=True)
    if isinstance(target, str):
        other, direction = robot.frame(target), jnp.zeros(3, jnp.float32)
        tax = fr.vector(target_axis, "orientation target_axis", unit=True)
    else:
        other, direction, tax = None, fr.vector(target, "orientation target", unit=True), jnp.zeros(3, jnp.float32)

    def fn(poses, q, world, p):
        u = _axis(poses, f, p["axis"])
        v = _axis(poses, other, p["target_axis"]) if other is not None else p["direction"]
        return _align(u, v)

    return Term(
        fn,
        {"axis": ax, "direction": direction, "target_axis": tax},
        _weight(weight, "orientation"),
        spec={
            "kind": "orientation",
            "frame": frame,
            "axis": np.asarray(ax).tolist(),
            "target": target if isinstance(target, str) else np.asarray(direction).tolist(),
            "target_axis": np.asarray(tax).tolist() if other is not None else None,
        },
        differentiable=True,
    )


def pointing(
    robot,
    frame: str,
    target: Any,
    *,
    axis: Any = (0, 0, 1),
    distance: float | None = None,
    distance_weight: float = 100.0,
    weight: float = 1.0,
) -> Term:
    """A body axis pointing at a point or another body part, optionally at a distance.

    Cost ``(1 - u . w) / 2`` with ``w`` the unit vector from the frame to the
    target, plus ``distance_weight * (|target - frame| - distance)^2`` when
    ``distance`` is given (m^2). Within 0.1 mm of the frame ``w`` fades
    linearly to zero, so a target at the frame itself gives the cost 1/2
    (no NaN, in value or gradient).

    Args:
      robot: the robot.
      frame: the pointing site or body (e.g. ``"gaze"``).
      target: a fixed point (3,) or another frame's name.
      axis: (3,) pointing axis in the frame's local coordinates.
      distance: hold this distance (m) to the target, or None.
      distance_weight: weight of the distance part.
      weight: the term's weight.

    Returns:
      A soft :class:`Term`: in [0, 1], plus the distance part (m^2) when
      ``distance`` is given.

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> ahead = nj.costs.pointing(arm, "tip", (1.0, 0.0, 0.0), axis=(1, 0, 0))
      >>> float(ahead.fn(poses, q, None, ahead.params))                     # the tip's x axis points at it
      0.0
      >>> near = nj.costs.pointing(arm, "tip", (1.0, 0.0, 0.0), axis=(1, 0, 0), distance=0.2)
      >>> round(float(near.fn(poses, q, None, near.params)), 4)             # 100 * (0.4 - 0.2)^2
      4.0
    """
    checks.check_robot(robot)
    f = robot.frame(frame)
    tgt = fr.point(robot, target, "pointing target")
    ax = fr.vector(axis, "pointing axis", unit=True)
    use_dist = distance is not None
    dist = fr.nonnegative(distance, "pointing distance") if use_dist else 0.0
    dw = fr.nonnegative(distance_weight, "pointing distance_weight")

    def fn(poses, q, world, p):
        w = fr.get_point(tgt, poses, p["target"]) - poses.frame_pos[f]
        # within _NEAR of the frame the direction fades linearly to zero: float32
        # round-off (~1e-7 m) then cannot turn a target at the frame into a direction
        n = jnp.sqrt(jnp.maximum(jnp.sum(w * w), _NEAR**2))
        c = _align(_axis(poses, f, p["axis"]), w / n)
        if use_dist:
            c = c + p["distance_weight"] * (n - p["distance"]) ** 2
        return c

    params = {
        "target": tgt.value if tgt.value is not None else jnp.zeros(3, jnp.float32),
        "axis": ax,
        "distance": jnp.float32(dist),
        "distance_weight": jnp.float32(dw),
    }
    return Term(
        fn,
        params,
        _weight(weight, "pointing"),
        spec={
            "kind": "pointing",
            "frame": frame,
            "target": tgt.label,
            "axis": np.asarray(ax).tolist(),
            "distance": distance,
        },
        differentiable=True,
    )


def repel(robot, a: str, b: Any, *, min_distance: float, mask: Any = (1, 1, 1), weight: float = 1.0) -> Term:
    """Two body parts kept apart: ``max(0, d - |mask * (p_a - p_b)|) / d``.

    Zero beyond ``d = min_distance``, rising linearly to 1 at contact.

    Args:
      robot: the robot.
      a: a frame name.
      b: another frame name or a fixed point (3,).
      min_distance: ``d`` (m), > 0.
      mask: (3,) 0/1 world axes the distance is measured along.
      weight: the term's weight.

    Returns:
      A soft :class:`Term`, in [0, 1].

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> q = np.zeros(2)                                   # the tip at (0.6, 0, 0)
      >>> poses = nj.forward(arm, q, contacts=False)
      >>> t = nj.costs.repel(arm, "tip", (0.5, 0.0, 0.0), min_distance=0.2)
      >>> round(float(t.fn(poses, q, None, t.params)), 4)                   # 0.1 m apart: (0.2 - 0.1) / 0.2
      0.5
    """
    checks.check_robot(robot)
    fa = robot.frame(a)
    pb = fr.point(robot, b, "repel point")
    d = fr.positive(min_distance, "repel min_distance")
    m = fr.mask3(mask, "repel mask")

    def fn(poses, q, world, p):
        v = p["mask"] * (poses.frame_pos[fa] - fr.get_point(pb, poses, p["point"]))
        n = jnp.sqrt(jnp.sum(v * v) + 1e-12)
        return jnp.maximum(0.0, p["d"] - n) / p["d"]

    params = {"point": pb.value if pb.value is not None else jnp.zeros(3, jnp.float32), "d": jnp.float32(d), "mask": m}
    return Term(
        fn,
        params,
        _weight(weight, "repel"),
        spec={"kind": "repel", "a": a, "b": pb.label, "min_distance": d, "mask": np.asarray(m).tolist()},
        differentiable=True,
    )
