"""Argument checks shared by every public entry point of ``ngik_jax`` and ``roadmap``.

Each check validates one argument on the host, before anything is compiled
or run, and either returns it in a canonical form (a Python ``int`` or
``float``, a float64 NumPy array, a :class:`~ngik_jax.World` of float32
arrays) or raises the library's own exception naming the argument and what
was expected: :class:`~ngik_jax.InvalidParameterError` for a wrong type or an
out-of-range value (NaN, infinite, negative...), :class:`~ngik_jax.ShapeError`
for a wrong shape. Values traced by JAX (inside ``jax.jit`` or ``jax.vmap``)
get their shapes checked only: their values are not known yet.

The memory helpers estimate what a batched request needs and what the
device (or the host) has, so that a request far beyond the machine is split
into chunks or refused up front with the estimate, not killed half-way.

This module is the bottom layer: it imports only :mod:`ngik_jax.errors` and
NumPy (JAX inside the two functions that need it), so every other module,
:mod:`ngik_jax.robot` and :mod:`ngik_jax.world` included, can import it.
:func:`check_robot` and :func:`check_world` read the classes they check
against from those modules once imported (:func:`_loaded_class`), never
importing them.

>>> from ngik_jax import checks
>>> checks.check_int(3, "k", minimum=1), checks.check_float(0.5, "spacing", positive=True)
(3, 0.5)
>>> checks.check_int("3", "k")
Traceback (most recent call last):
...
ngik_jax.errors.InvalidParameterError: k must be an integer, got '3'
"""

from __future__ import annotations

import math
import numbers
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from ngik_jax.errors import InvalidParameterError, ShapeError, as_float64

__all__ = [
    "F32_MAX",
    "MAX_SEED",
    "available_memory_bytes",
    "check_array",
    "check_bool",
    "check_choice",
    "check_float",
    "check_instance",
    "check_int",
    "check_memory",
    "check_robot",
    "check_seed",
    "check_str",
    "check_world",
    "concrete",
    "format_bytes",
    "is_traced",
]

F32_MAX = float(np.finfo(np.float32).max)
"""Largest float32: device data beyond it would turn into inf."""

MAX_SEED = 2**32 - 1
"""Largest seed: JAX keys hold 32 bits of an integer seed (larger ones wrap
around onto smaller ones: two builds with different seeds would be the same),
and NumPy's generators take no negative ones."""


# --------------------------------------------------------------------------- scalars
def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)


def _scalar_array(value: Any) -> bool:
    """A 0-d NumPy or JAX array of a real dtype (not bool)."""
    dtype = getattr(value, "dtype", None)
    return (
        dtype is not None and np.ndim(value) == 0 and np.dtype(dtype).kind in "iuf"
        if not isinstance(value, str | bytes)
        else False
    )


def check_int(value: Any, name: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an ``int``, checking it is an integer (not a bool, not a float) within bounds.

    Args:
      value: the argument.
      name: its name, for the message.
      minimum, maximum: inclusive bounds (None: unbounded).

    Raises:
      InvalidParameterError: not an integer, or out of bounds.
    """
    if isinstance(value, bool | np.bool_) or not (
        isinstance(value, numbers.Integral) or (_scalar_array(value) and np.dtype(value.dtype).kind in "iu")
    ):
        raise InvalidParameterError(f"{name} must be an integer, got {_show(value)}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise InvalidParameterError(f"{name} must be an integer >= {minimum}, got {v}")
    if maximum is not None and v > maximum:
        raise InvalidParameterError(f"{name} must be an integer <= {maximum}, got {v}")
    return v


def check_float(
    value: Any,
    name: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    positive: bool = False,
    finite: bool = True,
    float32: bool = False,
) -> float:
    """``value`` as a ``float``, checking it is a real number (not a bool or a string) within bounds.

    Args:
      value: the argument (a Python or NumPy number, or a 0-d array).
      name: its name, for the message.
      minimum, maximum: inclusive bounds (None: unbounded).
      positive: it must be > 0.
      finite: NaN and infinities are refused (NaN always is).
      float32: it must stay finite once cast to float32 (device data).

    Raises:
      InvalidParameterError: not a number, NaN, infinite or out of bounds.
    """
    if not (_is_real(value) or _scalar_array(value)):
        raise InvalidParameterError(f"{name} must be a number, got {_show(value)}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):  # a traced value, an integer beyond float64
        raise InvalidParameterError(f"{name} must be a (known, finite) number, got {_show(value)}") from None
    if math.isnan(v):
        raise InvalidParameterError(f"{name} must be a number, got NaN")
    if finite and math.isinf(v):
        raise InvalidParameterError(f"{name} must be finite, got {v}")
    if float32 and math.isfinite(v) and abs(v) > F32_MAX:
        raise InvalidParameterError(f"{name} is beyond the float32 range (|x| <= {F32_MAX:.3g}), got {v:g}")
    if positive and not v > 0:
        raise InvalidParameterError(f"{name} must be > 0, got {v:g}")
    if minimum is not None and v < minimum:
        raise InvalidParameterError(f"{name} must be >= {minimum:g}, got {v:g}")
    if maximum is not None and v > maximum:
        raise InvalidParameterError(f"{name} must be <= {maximum:g}, got {v:g}")
    return v


def check_bool(value: Any, name: str) -> bool:
    """``value`` as a ``bool``, checking it is True or False (not 0, 1 or a string)."""
    if not isinstance(value, bool | np.bool_):
        raise InvalidParameterError(f"{name} must be True or False, got {_show(value)}")
    return bool(value)


def check_str(value: Any, name: str, *, nonempty: bool = True) -> str:
    """``value``, checking it is a (non-empty) ``str``."""
    if not isinstance(value, str) or (nonempty and not value):
        raise InvalidParameterError(f"{name} must be a {'non-empty ' if nonempty else ''}str, got {_show(value)}")
    return value


def check_choice(value: Any, name: str, choices: Sequence[str]) -> str:
    """``value``, checking it is one of the strings ``choices``."""
    if not isinstance(value, str) or value not in choices:
        shown = ", ".join(repr(c) for c in choices)
        raise InvalidParameterError(f"{name} must be one of {shown}, got {_show(value)}")
    return value


def check_instance(value: Any, cls: type | tuple[type, ...], name: str, what: str) -> Any:
    """``value``, checking it is an instance of ``cls`` (``what`` says what that is, e.g. "a ngik_jax.Robot")."""
    if not isinstance(value, cls):
        raise InvalidParameterError(f"{name} must be {what}, got {type(value).__name__}")
    return value


def _loaded_class(module: str, name: str) -> type | tuple[()]:
    """The class ``module.name`` once ``module`` is imported; before that, ``()`` (nothing is an instance of it).

    A value can be an instance of a class only after the class's module ran,
    so ``isinstance(value, _loaded_class(...))`` decides what an isinstance
    against the imported class would, without this module importing the
    modules that import it (:mod:`ngik_jax.robot`, :mod:`ngik_jax.world`).
    """
    return getattr(sys.modules.get(module), name, ())


def check_robot(robot: Any, name: str = "robot") -> Any:
    """``robot``, checking it is a :class:`~ngik_jax.Robot` (what :func:`~ngik_jax.load_robot` returns)."""
    return check_instance(
        robot, _loaded_class("ngik_jax.robot", "Robot"), name, "a ngik_jax.Robot (see ngik_jax.load_robot)"
    )


def check_seed(seed: Any, name: str = "seed") -> int:
    """A build or solve seed: an integer in ``[0, MAX_SEED]`` (:data:`MAX_SEED`)."""
    return check_int(seed, name, minimum=0, maximum=MAX_SEED)


def _show(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# --------------------------------------------------------------------------- arrays
def is_traced(value: Any) -> bool:
    """``value`` is (or holds) a JAX tracer: its shape is known, its values are not."""
    import jax

    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(value))


def concrete(value: Any) -> np.ndarray | None:
    """``value`` as a NumPy array if it is known on the host, else None (a tracer)."""
    return None if is_traced(value) else np.asarray(value)


def check_array(
    value: Any,
    name: str,
    shape: Sequence[int | None] | None = None,
    *,
    lead: bool = False,
    finite: bool = True,
    float32: bool = False,
) -> np.ndarray:
    """``value`` as a float64 NumPy array, checking its shape and values.

    Args:
      value: array-like (ragged lists, strings, None and complex numbers are refused).
      name: its name, for the message.
      shape: the expected shape; ``None`` entries match any size; None: any shape.
      lead: ``shape`` is the trailing part; any leading axes are allowed.
      finite: NaN and infinities are refused.
      float32: every value must stay finite once cast to float32 (device data).

    Raises:
      InvalidParameterError: not numeric, NaN or infinite values.
      ShapeError: the wrong shape.
    """
    arr = as_float64(value, name)
    if shape is not None:
        check_shape(arr.shape, name, shape, lead=lead)
    _check_values(arr, name, finite=finite, float32=float32)
    return arr


def check_shape(got: Sequence[int], name: str, shape: Sequence[int | None], *, lead: bool = False) -> None:
    """Raise a :class:`ShapeError` unless ``got`` matches ``shape`` (``None``: any size; ``lead``: trailing part)."""
    got, shape = tuple(got), tuple(shape)
    tail = got[len(got) - len(shape) :] if len(got) >= len(shape) else None
    ok = (tail is not None if lead else len(got) == len(shape)) and all(
        s is None or s == d for s, d in zip(shape, tail if lead else got)
    )
    if not ok:
        dims = ", ".join("any" if s is None else str(s) for s in shape)
        want = f"(..., {dims})" if lead else f"({dims}{',' if len(shape) == 1 else ''})"
        raise ShapeError(f"{name} must have shape {want}, got {got}")


def _check_values(arr: np.ndarray, name: str, *, finite: bool, float32: bool) -> None:
    if finite and not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} contains NaN or infinite values")
    if float32 and np.any(np.abs(np.where(np.isfinite(arr), arr, 0.0)) > F32_MAX):
        raise InvalidParameterError(f"{name} has values beyond the float32 range (the device's)")


# --------------------------------------------------------------------------- worlds
_QUAT_TOLERANCE = 1e-3


def check_world(robot: Any, world: Any, name: str = "world", *, lead: tuple[int, ...] = ()):
    """A :class:`~ngik_jax.World` of ``robot``: its arrays' shapes and (when known) values.

    Args:
      robot: the :class:`~ngik_jax.Robot` the world belongs to.
      world: the world; ``mocap_pos`` (``*lead``, n_objects, 3) positions and
        ``mocap_quat`` (``*lead``, n_objects, 4) unit quaternions, finite in float32.
      name: the argument's name, for the message.
      lead: leading (batch) axes the arrays must have, e.g. ``(P,)`` for a
        batch of problems.

    Returns:
      ``world`` itself (traced values pass with their shapes checked).

    Raises:
      InvalidParameterError: not a World, NaN or infinite poses, quaternions
        that are not unit quaternions.
      ShapeError: the wrong number of objects or batch size.
    """
    if not isinstance(world, _loaded_class("ngik_jax.world", "World")):
        raise InvalidParameterError(
            f"{name} must be a ngik_jax.World (see ngik_jax.default_world and ngik_jax.move), "
            f"got {type(world).__name__}"
        )
    k = robot.mj_model.nmocap
    lead = tuple(int(n) for n in lead)
    objects = f" ({k} world object(s): {', '.join(robot.mocap_names) or 'none'})"
    for field, width in (("mocap_pos", 3), ("mocap_quat", 4)):
        value = getattr(world, field)
        if value is None or isinstance(value, str | bytes):
            raise InvalidParameterError(f"{name}.{field} must be a numeric array, got {_show(value)}")
        got = np.shape(value) if hasattr(value, "shape") else _host_shape(value, f"{name}.{field}")
        if tuple(got) != lead + (k, width):
            raise ShapeError(f"{name}.{field} must have shape {lead + (k, width)}{objects}, got {tuple(got)}")
    if is_traced(world):
        return world
    pos = check_array(world.mocap_pos, f"{name}.mocap_pos", float32=True)
    quat = check_array(world.mocap_quat, f"{name}.mocap_quat", float32=True)
    del pos
    norm = np.sqrt(np.sum(quat * quat, axis=-1)) if quat.size else np.ones(0)
    if np.any(np.abs(norm - 1.0) > _QUAT_TOLERANCE):
        worst = float(norm.ravel()[np.argmax(np.abs(norm - 1.0).ravel())])
        raise InvalidParameterError(
            f"{name}.mocap_quat must hold unit quaternions (w, x, y, z); one has norm "
            f"{worst:.6g} (ngik_jax.move normalises them)"
        )
    return world


def _host_shape(value: Any, name: str) -> tuple[int, ...]:
    return as_float64(value, name).shape


def shape_of(value: Any, name: str) -> tuple[int, ...]:
    """``np.shape(value)``, for host values and JAX tracers alike, a ragged list refused by name.

    Raises:
      ShapeError: ``value`` is a ragged (inhomogeneous) sequence.
    """
    try:
        return np.shape(value)
    except ValueError:  # NumPy's "inhomogeneous shape" for a ragged list
        raise ShapeError(f"{name} must be a rectangular array, got a ragged {_show(value)}") from None


# --------------------------------------------------------------------------- memory
def format_bytes(n: float) -> str:
    """``n`` bytes in a readable unit (``"3.2 GiB"``)."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def host_memory_bytes() -> int | None:
    """The host's available memory (``MemAvailable``, else the physical memory), or None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def available_memory_bytes(devices: Sequence[Any] | None = None) -> tuple[int | None, str]:
    """``(bytes, where)``: the memory a batch spread over ``devices`` can use, and what it is.

    A GPU's own memory limit (``memory_stats()["bytes_limit"]``, times the
    device count), or for the CPU the host's available memory.
    """
    import jax

    devices = list(jax.devices()[:1] if devices is None else devices)
    limits = []
    for d in devices:
        try:
            stats = d.memory_stats()
        except Exception:  # noqa: BLE001 - a backend without memory statistics
            stats = None
        if not stats or not stats.get("bytes_limit"):
            break
        limits.append(int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0)))
    else:
        if limits:
            return sum(limits), f"memory of {len(limits)} {devices[0].platform.upper()} device(s)"
    return host_memory_bytes(), "host memory"


def check_memory(what: str, needed: float, available: tuple[int | None, str], hint: str) -> None:
    """Refuse a request whose estimate ``needed`` (bytes) exceeds ``available`` (``(bytes, where)``).

    Raises:
      InvalidParameterError: naming the request, the estimate, what is
        available and ``hint`` (what to do instead).
    """
    have, where = available
    if have is not None and needed > have:
        raise InvalidParameterError(
            f"{what} needs about {format_bytes(needed)}, more than the "
            f"{format_bytes(have)} of {where} available: {hint}"
        )
