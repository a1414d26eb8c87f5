"""The library's exceptions: every failure a user can cause is one of these.

All derive from :class:`NGIKError`, so ``except ngik_jax.NGIKError`` catches
everything the library raises on purpose (the roadmap's own errors, defined in
:mod:`roadmap.errors`, too). Each subclass also derives from the
closest built-in exception (``ValueError``, ``KeyError``...), so code written
against the built-ins keeps working.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = [
    "NGIKError",
    "ModelError",
    "UnknownNameError",
    "ShapeError",
    "InvalidParameterError",
    "RoadmapFileError",  # noqa: F822 - the roadmap's, served by __getattr__
    "ModelMismatchError",  # noqa: F822
    "PlanningError",  # noqa: F822
    "NGIKWarning",
    "SlowPathWarning",
    "HomeCollisionWarning",
    "unknown_name",
    "as_float64",
]


class NGIKError(Exception):
    """Base class of every error raised by ngik_jax and roadmap."""


class ModelError(NGIKError, ValueError):
    """A robot model (MJCF/URDF file or string) is malformed or unsupported."""


class UnknownNameError(NGIKError, KeyError):
    """A body, site, geom, joint, motor or term name does not exist."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable.
        return str(self.args[0]) if self.args else ""


class ShapeError(NGIKError, ValueError):
    """An array has the wrong shape."""


class InvalidParameterError(NGIKError, ValueError):
    """A parameter is out of range: NaN, infinite, negative where it must not be..."""


# the roadmap's errors live in roadmap.errors (roadmap depends on ngik_jax, not the reverse);
# these names stay importable from here (and as ngik_jax.X) for code written before they moved
_ROADMAP_ERRORS = frozenset({"RoadmapFileError", "ModelMismatchError", "PlanningError"})


def __getattr__(name: str):
    if name in _ROADMAP_ERRORS:
        from roadmap import errors

        return getattr(errors, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class NGIKWarning(UserWarning):
    """Base class of the library's warnings (``warnings.filterwarnings(..., category=NGIKWarning)``)."""


class SlowPathWarning(NGIKWarning):
    """Part of a robot model runs on MJX's general (slow to compile, slow to run) path.

    The message names the joints or geoms responsible and what they cost.
    """


class HomeCollisionWarning(NGIKWarning):
    """A robot's home posture is in collision (C MuJoCo's distances, world objects where the model puts them).

    The message names the penetrating contact pairs. The home posture starts
    every solve and the home-posture cost pulls towards it, so a home in
    collision slows every search that must leave it; give ``home=`` (a
    posture or a keyframe) clear of contacts.
    """


def unknown_name(kind: str, name: str, valid: Iterable[str]) -> UnknownNameError:
    """Build an :class:`UnknownNameError` that lists the closest valid names.

    Args:
      kind: what was looked up, e.g. ``"body or site"``.
      name: the name the user gave.
      valid: every valid name.

    Returns:
      The exception, to be raised by the caller.
    """
    valid = sorted(set(valid))
    close = difflib.get_close_matches(str(name), valid, n=5, cutoff=0.5)
    if close:
        hint = "did you mean " + ", ".join(repr(c) for c in close) + "?"
    else:
        shown = ", ".join(repr(v) for v in valid[:12])
        more = f" (and {len(valid) - 12} more)" if len(valid) > 12 else ""
        hint = f"valid names: {shown}{more}"
    return UnknownNameError(f"unknown {kind} {name!r}; {hint}")


def _holds_bool(value: object) -> bool:
    """A (nested) list or tuple holds a Python or NumPy bool, or an array of bools, somewhere."""
    import numpy as np

    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, bool | np.bool_):
            return True
        if isinstance(v, list | tuple):
            stack.extend(v)
        elif getattr(v, "dtype", None) == np.bool_:
            return True
    return False


def as_float64(value: object, what: str, *, bools: bool = True):
    """``value`` as a float64 NumPy array, or an :class:`InvalidParameterError` naming ``what``.

    Only the conversion is checked (strings, ``None``, complex numbers, ragged
    lists and objects are refused; booleans too with ``bools=False``: a bool,
    an array of bools or a list holding one, ``[True, 1.0]``, is no number);
    shapes and finiteness are the caller's.
    """
    import warnings

    import numpy as np

    def refuse(why: str = "") -> InvalidParameterError:
        shown = repr(value)
        shown = shown if len(shown) <= 80 else shown[:77] + "..."
        return InvalidParameterError(f"{what} must be numeric{why}, got {shown}")

    if value is None or isinstance(value, str | bytes):
        raise refuse()
    try:
        # np.iscomplexobj converts too: a ragged list raises there (NumPy's own ValueError)
        if np.iscomplexobj(value):
            raise refuse()
        if not bools and np.asarray(value).dtype == np.bool_:
            raise refuse(" (numbers, not booleans)")
        with warnings.catch_warnings():
            warnings.simplefilter("error", np.exceptions.ComplexWarning)
            arr = np.asarray(value, dtype=np.float64)
        # a list mixing booleans and numbers converts to float64 ([True, 1.0] -> [1.0, 1.0]): look inside it
        if not bools and isinstance(value, list | tuple) and _holds_bool(value):
            raise refuse(" (numbers, not booleans)")
        return arr
    except InvalidParameterError:
        raise
    except ValueError as exc:
        ragged = "inhomogeneous" in str(exc) or "sequence" in str(exc)
        raise refuse(" (a regular array, not a ragged list)" if ragged else "") from None
    except (TypeError, OverflowError, np.exceptions.ComplexWarning):
        raise refuse() from None
