"""Posture terms: the distance to a home posture and linear inequalities on the motors."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np

from ngik_jax import checks
from ngik_jax.costs.core import Term, check_weight, finite_as
from ngik_jax.errors import InvalidParameterError, ShapeError
from ngik_jax.geometry import _frames as fr

__all__ = ["home_posture", "joint_inequalities"]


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
        check_weight(weight, "home_posture"),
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
        check_weight(weight, "joint_inequalities"),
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
