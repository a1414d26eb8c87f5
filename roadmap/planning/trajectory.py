"""Joint-space trajectories from roadmap paths: densify, then time-parameterise.

A roadmap path is a polyline in joint space. :func:`densify` adds points so
that no joint moves more than ``max_step`` between consecutive points (what a
position-controlled robot, or a per-point collision check, wants), and
:func:`time_parameterize` gives every point a time stamp that respects the
joint velocity limits, and optionally acceleration limits.

With velocity limits only, each segment ``a -> b`` takes
``max_j |b_j - a_j| / vmax_j``: the slowest joint moves at its limit.
With acceleration limits, the path is split into its straight runs (the
original waypoint segments; densified sub-segments are collinear) and each
run follows a rest-to-rest trapezoidal (or triangular) speed profile along
the line: corners of a polyline cannot be passed at non-zero speed with
bounded acceleration without leaving the path, so the robot stops at each
waypoint. The path itself never changes, only its timing.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from ngik_jax.errors import InvalidParameterError, ShapeError, as_float64

from ..storing.validate import as_float_array

__all__ = ["MAX_DENSE_POINTS", "densify", "joint_limits_vector", "time_parameterize"]

MAX_DENSE_POINTS = 1_000_000
"""Default most points :func:`densify` makes (a plan's dense path): 330 MB
for the iCub's 41 motors, a thousand times what a plan of tens of waypoints
at the default 0.05 rad step needs. A request beyond it is refused with its
estimate instead of filling the memory."""

_COLLINEAR_COS = 1.0 - 1e-9


def joint_limits_vector(limits: Any, n: int, what: str) -> np.ndarray:
    """Broadcast a scalar or (n,) limit to a positive finite (n,) vector.

    Args:
      limits: scalar or (n,) array-like, > 0.
      n: number of joints.
      what: name of the argument, for error messages.

    Returns:
      (n,) float64.

    Raises:
      ShapeError: not scalar nor (n,).
      InvalidParameterError: non-positive, NaN or infinite entries.
    """
    a = as_float64(limits, what)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ShapeError(f"{what} must be a scalar or have shape ({n},), got {a.shape}")
    if not np.all(np.isfinite(a) & (a > 0)):
        raise InvalidParameterError(f"{what} must be positive and finite, got {a}")
    return a


def densify(waypoints: Any, max_step: float, *, max_points: int = MAX_DENSE_POINTS) -> np.ndarray:
    """Subdivide a joint-space polyline so no joint moves more than max_step.

    Each segment is split into ``ceil(max_j |dq_j| / max_step)`` equal parts;
    the waypoints are kept exactly; consecutive duplicate waypoints are
    dropped. The number of points is computed first: a path that would need
    more than ``max_points`` is refused before anything is allocated.

    Args:
      waypoints: (K, n) postures, radians, K >= 1.
      max_step: largest change of any joint between consecutive points
        (radians), > 0.
      max_points: most points the dense path may have (an int >= 1).

    Returns:
      (M, n) float64 dense path, 1 <= M <= max_points, starting at
      waypoints[0] and ending at waypoints[-1].

    Raises:
      ShapeError: waypoints not (K, n) with K >= 1.
      InvalidParameterError: max_step not > 0, NaN/inf in waypoints, or a
        path of more than max_points points (the message gives the estimate).
    """
    w = as_float_array(waypoints, (None, None), "waypoints")
    if w.shape[0] == 0:
        raise ShapeError("waypoints must hold at least one posture")
    if not (isinstance(max_step, numbers.Real) and math.isfinite(max_step) and max_step > 0):
        raise InvalidParameterError(f"max_step must be a finite number > 0, got {max_step!r}")
    if isinstance(max_points, bool) or not isinstance(max_points, numbers.Integral) or max_points < 1:
        raise InvalidParameterError(f"max_points must be an integer >= 1, got {max_points!r}")
    with np.errstate(over="ignore", invalid="ignore"):
        d = np.diff(w, axis=0)
        span = np.max(np.abs(d), axis=1) if w.shape[1] else np.zeros(len(d))
        steps = np.where(span > 0, np.maximum(np.ceil(span / max_step), 1.0), 0.0)  # inf, not an overflow
    total = 1.0 + float(np.sum(steps))
    if not total <= max_points:
        n = w.shape[1]
        size = f"{total:.3g} points ({total * max(n, 1) * 8 / 2**30:.3g} GiB for {n} joint{'s' * (n != 1)})"
        raise InvalidParameterError(
            f"densifying this path at max_step={max_step:g} would make "
            f"{size if math.isfinite(total) else 'more points than a float counts'}, more than "
            f"max_points={max_points}: "
            "take a larger max_step, or raise max_points if the memory is there"
        )
    out = [w[:1]]
    for a, b, k in zip(w[:-1], w[1:], steps.astype(np.int64).tolist()):
        if k == 0:
            continue
        frac = np.arange(1, k + 1, dtype=np.float64)[:, None] / k
        seg = a + frac * (b - a)
        seg[-1] = b  # exact endpoint
        out.append(seg)
    return np.concatenate(out)


def time_parameterize(path: Any, velocity_limits: Any, accel_limits: Any = None) -> np.ndarray:
    """Time stamps for a joint-space path under joint velocity/accel limits.

    Args:
      path: (M, n) postures, radians, M >= 1.
      velocity_limits: scalar or (n,) joint speed limits, rad/s.
      accel_limits: None, or scalar or (n,) joint acceleration limits,
        rad/s^2 (rest-to-rest trapezoidal profile on each straight run).

    Returns:
      (M,) float64 times in seconds, starting at 0, non-decreasing.

    Raises:
      ShapeError, InvalidParameterError: bad shapes or limits.
    """
    p = as_float_array(path, (None, None), "path")
    if p.shape[0] == 0:
        raise ShapeError("path must hold at least one posture")
    vmax = joint_limits_vector(velocity_limits, p.shape[1], "velocity_limits")
    d = np.diff(p, axis=0)
    if accel_limits is None:
        dt = np.max(np.abs(d) / vmax, axis=1, initial=0.0)
        return np.concatenate([[0.0], np.cumsum(dt)])
    amax = joint_limits_vector(accel_limits, p.shape[1], "accel_limits")
    times = np.zeros(p.shape[0])
    t0 = 0.0
    for lo, hi in _straight_runs(d):
        local = _trapezoid_times(d[lo:hi], vmax, amax)
        times[lo + 1 : hi + 1] = t0 + local
        t0 = times[hi]
    return times


def _straight_runs(d: np.ndarray) -> list[tuple[int, int]]:
    """Split segments into maximal runs [lo, hi) of collinear, same-direction
    segments; zero-length segments extend the current run."""
    norms = np.linalg.norm(d, axis=1)
    runs, lo, ref = [], 0, None
    for i, (seg, nrm) in enumerate(zip(d, norms)):
        if nrm == 0.0:
            continue
        u = seg / nrm
        if ref is not None and float(u @ ref) < _COLLINEAR_COS:
            runs.append((lo, i))
            lo = i
        ref = u
    runs.append((lo, len(d)))
    return [r for r in runs if r[1] > r[0]]


def _trapezoid_times(d: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> np.ndarray:
    """Times (from the run's start) of the ends of the run's segments d (R, n).

    The run is a straight line with total displacement D = sum(d); the path
    parameter s in [0, 1] moves with |ds/dt| <= min_j vmax_j / |D_j| and
    |d2s/dt2| <= min_j amax_j / |D_j|, rest to rest.
    """
    total = d.sum(axis=0)
    moving = np.abs(total) > 0
    if not np.any(moving):
        return np.zeros(len(d))
    v = float(np.min(vmax[moving] / np.abs(total[moving])))
    a = float(np.min(amax[moving] / np.abs(total[moving])))
    norms = np.linalg.norm(d, axis=1)
    s = np.minimum(np.cumsum(norms) / norms.sum(), 1.0)
    s_acc = v * v / (2 * a)
    if 2 * s_acc >= 1.0:  # triangular: never reaches the speed limit
        t_half = math.sqrt(1.0 / a)
        up = np.sqrt(2 * np.minimum(s, 0.5) / a)
        down = 2 * t_half - np.sqrt(2 * (1.0 - np.maximum(s, 0.5)) / a)
        return np.where(s <= 0.5, up, down)
    t_acc = v / a
    total_t = 1.0 / v + v / a
    up = np.sqrt(2 * np.minimum(s, s_acc) / a)
    cruise = t_acc + (s - s_acc) / v
    down = total_t - np.sqrt(2 * np.maximum(1.0 - s, 0.0) / a)
    return np.where(s <= s_acc, up, np.where(s <= 1.0 - s_acc, cruise, down))
