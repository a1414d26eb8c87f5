"""Host-side resolution of user arguments into static indices and device data.

A "point" argument is either the name of a frame (site or body) of the robot,
resolved once to an index, or a fixed 3-vector, which becomes data (so it can
change per problem without recompiling). Validation happens here, on the host.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from ngik_jax.errors import InvalidParameterError, ShapeError

__all__ = ["PointRef", "point", "vector", "mask3", "positive", "nonnegative", "F32_MAX"]

F32_MAX = float(np.finfo(np.float32).max)
"""Largest float32: device data beyond it would turn into inf."""


class PointRef(NamedTuple):
    """A point that is a frame of the robot (``frame``) or a fixed value (``value``)."""

    frame: int | None
    value: Any  # jnp (3,) or None
    label: Any  # JSON-able description


def point(robot, spec: Any, what: str) -> PointRef:
    """Resolve a frame name or a 3-vector."""
    if isinstance(spec, str):
        return PointRef(robot.frame(spec), None, spec)
    return PointRef(None, vector(spec, what), np.asarray(spec, float).tolist())


def vector(value: Any, what: str, n: int = 3, *, unit: bool = False) -> jnp.ndarray:
    """A finite float32 vector of length ``n`` (normalised when ``unit``)."""
    try:
        if value is None:  # NumPy would turn None into NaN
            raise TypeError
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{what} must be a numeric vector of length {n}, got {value!r}") from None
    if arr.shape != (n,):
        raise ShapeError(f"{what} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{what} contains NaN or infinite values: {arr.tolist()}")
    if np.any(np.abs(arr) > F32_MAX):
        raise InvalidParameterError(f"{what} is beyond the float32 range (|x| <= {F32_MAX:.3g}): {arr.tolist()}")
    if unit:
        norm = np.linalg.norm(arr)
        if norm < 1e-9:
            raise InvalidParameterError(f"{what} must be a nonzero direction")
        arr = arr / norm
    return jnp.asarray(arr, jnp.float32)


def mask3(mask: Any, what: str = "mask") -> jnp.ndarray:
    """A (3,) mask of zeros and ones selecting world axes."""
    arr = vector(mask, what)
    if not np.all(np.isin(np.asarray(arr), (0.0, 1.0))) or not np.any(np.asarray(arr)):
        raise InvalidParameterError(f"{what} must hold 0s and 1s with at least one 1, got {np.asarray(arr).tolist()}")
    return arr


def _scalar(value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{what} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise InvalidParameterError(f"{what} must be finite, got {v}")
    if abs(v) > F32_MAX:
        raise InvalidParameterError(f"{what} is beyond the float32 range (|x| <= {F32_MAX:.3g}), got {v}")
    return v


def positive(value: Any, what: str) -> float:
    """A finite number > 0."""
    v = _scalar(value, what)
    if v <= 0:
        raise InvalidParameterError(f"{what} must be positive, got {v}")
    return v


def nonnegative(value: Any, what: str) -> float:
    """A finite number >= 0."""
    v = _scalar(value, what)
    if v < 0:
        raise InvalidParameterError(f"{what} must be non-negative, got {v}")
    return v


def get_point(ref: PointRef, poses, params_value):
    """Device side: the point's position for one posture."""
    return poses.frame_pos[ref.frame] if ref.frame is not None else params_value
