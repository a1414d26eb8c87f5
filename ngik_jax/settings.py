"""The solver's settings, one object per concern: the search, its stop rules, the polish.

:class:`~ngik_jax.Solver` takes them (``search=``, ``stop=``, ``polish=``),
and the roadmap grower hands its own to the solver as they are
(:attr:`GrowSettings.search_settings <roadmap.settings.GrowSettings.search_settings>`...). Each
is frozen and checked when made (an
:class:`~ngik_jax.InvalidParameterError` naming the field); the solver's
keywords (``popsize=``, ``max_evals=``, ``polish_steps=``...) remain as
shorthands that override a field.

>>> import ngik_jax as nj                                             # doctest: +SKIP
>>> nj.Solver(robot, cost, search=nj.SearchSettings(popsize=48, sigma0=0.1),
...           stop=nj.StopSettings(max_evals=2400), polish=nj.polish_settings("lbfgs", steps=10))  # doctest: +SKIP
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from ngik_jax import checks
from ngik_jax.errors import InvalidParameterError
from ngik_jax.optimizers.driver import MAX_EVALS
from ngik_jax.polish import PolishSettings, polish_settings

__all__ = [
    "DEFAULT",
    "PolishSettings",
    "SearchSettings",
    "StopSettings",
    "overridden",
    "polish_settings",
    "resolve_polish",
]


class _Default:
    """The value of a shorthand keyword that was not given (its settings object's field decides)."""

    _instance: _Default | None = None

    def __new__(cls) -> _Default:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "DEFAULT"

    def __reduce__(self) -> str:
        return "DEFAULT"


DEFAULT: Any = _Default()
"""A shorthand keyword left out: the settings object's field (or its default) applies."""


def _rate(value: Any, what: str) -> float | str | None:
    if value is None or (isinstance(value, str) and value == "paper"):
        return value
    if isinstance(value, str):
        raise InvalidParameterError(f"{what} must be a number or 'paper', got {value!r}")
    return checks.check_float(value, f"{what} (a number or 'paper')", positive=True, float32=True)


@dataclass(frozen=True)
class SearchSettings:
    """How the optimizer searches (each field checked when made).

    Attributes:
      popsize: population of the population optimizers (the paper: 300);
        None keeps the optimizer's default (MH and the simplex have their own).
      sigma0: the initial step size (rad), overriding the optimizer's
        parameters (xNES ``sigma0``, Nelder-Mead ``initial_step``, SIR/SIRD/MH
        proposal ``sigma``); None keeps them.
      eta_sigma, eta_B: xNES's learning rates: numbers, or ``"paper"`` for
        the published ``(9 + 3 ln d) / (5 d sqrt d)``; None keeps the
        optimizer's (which grow with the population).
      noise_std: robustness noise (rad) on evaluated postures (paper, sec. III).
      limit_penalty: weight of the squared excursion beyond the motor limits.
    """

    popsize: int | None = 300
    sigma0: float | None = None
    eta_sigma: float | str | None = None
    eta_B: float | str | None = None
    noise_std: float = 0.0
    limit_penalty: float = 1e3

    def __post_init__(self) -> None:
        c, put = checks, lambda k, v: object.__setattr__(self, k, v)
        if self.popsize is not None:
            put("popsize", c.check_int(self.popsize, "popsize", minimum=1))
        if self.sigma0 is not None:
            put("sigma0", c.check_float(self.sigma0, "sigma0 (rad)", positive=True))
        put("eta_sigma", _rate(self.eta_sigma, "eta_sigma"))
        put("eta_B", _rate(self.eta_B, "eta_B"))
        put("noise_std", c.check_float(self.noise_std, "noise_std", minimum=0.0, float32=True))
        put("limit_penalty", c.check_float(self.limit_penalty, "limit_penalty", minimum=0.0, float32=True))

    def with_eta(self, eta: Any) -> SearchSettings:
        """These settings with both learning rates set to ``eta`` (a number up to 10, or ``"paper"``)."""
        if eta is None:
            return self
        if isinstance(eta, str):
            if eta != "paper":
                raise InvalidParameterError(f"eta must be a number or 'paper', got {eta!r}")
        else:
            eta = checks.check_float(eta, "eta (a number or 'paper')", positive=True, maximum=10.0)
        return replace(self, eta_sigma=eta, eta_B=eta)


@dataclass(frozen=True)
class StopSettings:
    """When a solve stops (each field checked when made).

    Attributes:
      max_evals: evaluation budget per problem, search and polish together
        (with a polish, the search gets ``max_evals`` less the polish's
        worst case, :attr:`Solver.polish_budget <ngik_jax.Solver.polish_budget>`);
        at most :data:`~ngik_jax.optimizers.MAX_EVALS` (int32 counters).
      patience_evals: stop after this many evaluations without improvement; None: never.
      sigma_tol: stop when the search spread falls below this.
    """

    max_evals: int = 60_000
    patience_evals: int | None = 15_000
    sigma_tol: float = 1e-4

    def __post_init__(self) -> None:
        c, put = checks, lambda k, v: object.__setattr__(self, k, v)
        put("max_evals", c.check_int(self.max_evals, "max_evals", minimum=1, maximum=MAX_EVALS))
        if self.patience_evals is not None:
            put("patience_evals", c.check_int(self.patience_evals, "patience_evals", minimum=1))
        put("sigma_tol", c.check_float(self.sigma_tol, "sigma_tol", minimum=0.0, float32=True))


def overridden(settings: Any, cls: type, what: str, **shorthands: Any) -> Any:
    """``settings`` (None: the class defaults) with the shorthand keywords that were given
    (not :data:`DEFAULT`) in place of its fields."""
    if settings is None:
        settings = cls()
    elif not isinstance(settings, cls):
        raise InvalidParameterError(f"{what} must be a ngik_jax.{cls.__name__} or None, got {type(settings).__name__}")
    given = {k: v for k, v in shorthands.items() if v is not DEFAULT}
    names = {f.name for f in fields(cls)}
    return replace(settings, **{k: v for k, v in given.items() if k in names}) if given else settings


_POLISH_KEYWORDS = {"steps", "trials", "shrink", "lr", "memory", "gradient"}


def resolve_polish(polish: Any, **shorthands: Any) -> tuple[PolishSettings | None, dict[str, Any]]:
    """The solver's ``polish=`` (a method name or :class:`PolishSettings`) with the
    ``polish_*`` shorthands that were given (``steps=``, ``trials=``, ... not :data:`DEFAULT`).

    Returns:
      ``(settings, fields)``: the checked settings (None: no polish) and the
      fields they were made of (the method left out), for a polish of another method.
    """
    given = {k: v for k, v in shorthands.items() if v is not DEFAULT}
    unknown = set(given) - _POLISH_KEYWORDS
    if unknown:
        raise InvalidParameterError(f"unknown polish settings {sorted(unknown)}")
    if isinstance(polish, PolishSettings):
        base = polish._asdict()
        method = base.pop("method")
        base.update(given)
    else:
        method, base = polish, given  # a method name (polish_settings refuses anything else)
    return polish_settings(method, **base), dict(base)
