"""Where a map's next node goes, and the posture its solve starts from.

The grower places a new node at distance ``d`` from its start node's
neighbours (:func:`~roadmap.spec.map_building_term`). Two host-side
predictions make that solve local and smooth:

- :func:`lattice_targets`: the task point the map-building term's minimum
  most likely is (a point at distance ``d`` from the attracting neighbours,
  away from the others, inside the box), found by scoring a ring of
  candidates around the start node;
- :func:`extrapolate_postures`: the posture at that point predicted by a
  local linear model of the map, ``q = q_s + (t - t_s) M``, with ``M`` fitted
  by ridge least squares to the start node's neighbours (their task-point and
  posture differences). Where the map is smooth this is the posture a
  continuation of the map would take there, motors the task does not use
  included, so the solve only corrects it.

Both are pure NumPy, vectorized over the problems of a round.
"""

from __future__ import annotations

import math

import numpy as np

from ngik_jax.errors import InvalidParameterError

__all__ = ["extrapolate_postures", "free_spots", "lattice_targets", "ring_directions"]


def ring_directions(m: int, count: int = 64) -> np.ndarray:
    """``count`` unit vectors spread evenly over the sphere in ``m`` dimensions.

    1-D: ``[+1, -1]``; 2-D: a circle; 3-D: a Fibonacci sphere; higher: a fixed
    pseudo-random sample.

    Returns:
      (count', m) float64 (count' = 2 in 1-D).
    """
    if m == 1:
        return np.array([[1.0], [-1.0]])
    if m == 2:
        a = 2 * np.pi * np.arange(count) / count
        return np.stack([np.cos(a), np.sin(a)], -1)
    if m == 3:
        i = np.arange(count) + 0.5
        z = 1 - 2 * i / count
        phi = np.pi * (1 + 5**0.5) * i
        r = np.sqrt(1 - z**2)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
    u = np.random.default_rng(0).standard_normal((count, m))
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def free_spots(
    T: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    spacing: float,
    min_separation: float,
    *,
    queries: np.ndarray | None = None,
    count: int = 64,
) -> np.ndarray:
    """Which nodes still have room for a neighbour: the frontier of a growing map.

    Node ``i`` has a free spot when some point ``t_i + d u`` of its ring (see
    :func:`ring_directions`) lies inside the box and at least
    ``min_separation * d`` from every node: a solve started there can add a
    node. Interior nodes (surrounded) and nodes at the box's edge facing out
    have none, and starting solves from them only wastes a round.

    Args:
      T: (N, m) the map's task points.
      lower, upper: (m,) the box; spacing: ``d``.
      min_separation: the grower's acceptance distance, in spacings.
      queries: indices of the nodes to test; default all.
      count: directions on the ring (2-D and up).

    Returns:
      (len(queries),) bool.
    """
    from scipy.spatial import cKDTree

    idx = np.arange(len(T)) if queries is None else np.asarray(queries, np.int64)
    if len(idx) == 0:
        return np.zeros(0, bool)
    u = ring_directions(T.shape[1], count)
    C = T[idx, None, :] + spacing * u[None]  # (Q, C, m)
    inside = np.all((C >= lower - 1e-9) & (C <= upper + 1e-9), axis=-1)
    dist, _ = cKDTree(T).query(C.reshape(-1, T.shape[1]), k=1)
    room = dist.reshape(C.shape[:2]) >= min_separation * spacing
    return np.any(inside & room, axis=1)


def lattice_targets(
    t_start: np.ndarray,
    T_nb: np.ndarray,
    attract: np.ndarray,
    repel: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    spacing: float,
    *,
    count: int = 64,
) -> np.ndarray:
    """The most likely minimum of the map-building term's task part, per problem.

    Candidates ``t_s + d u`` on a ring of directions ``u`` around the start
    node are scored like the term (squared miss of ``d`` to the attracting
    neighbours, one-sided closeness to the repelling ones, the box) and the
    best is kept.

    Args:
      t_start: (P, m) the start nodes' task points.
      T_nb: (P, K, m) neighbour task points; attract, repel: (P, K) 0/1.
      lower, upper: (m,) the box; spacing: ``d``.
      count: directions on the ring (2-D and up).

    Returns:
      (P, m) target task points.
    """
    u = ring_directions(t_start.shape[1], count)
    C = t_start[:, None, :] + spacing * u[None]  # (P, C, m)
    dist = np.linalg.norm(C[:, :, None, :] - T_nb[:, None], axis=-1)  # (P, C, K)
    f = np.sum(attract[:, None] * ((dist - spacing) / spacing) ** 2, -1)
    f += np.sum(repel[:, None] * np.maximum((spacing - dist) / spacing, 0.0) ** 2, -1)
    out = np.maximum(lower - C, 0.0) + np.maximum(C - upper, 0.0)
    f += 100.0 * np.sum(out**2, -1) / spacing**2
    return C[np.arange(len(C)), np.argmin(f, axis=1)]


def extrapolate_postures(
    q_start: np.ndarray,
    t_start: np.ndarray,
    Q_nb: np.ndarray,
    T_nb: np.ndarray,
    real: np.ndarray,
    t_target: np.ndarray,
    spacing: float,
    *,
    ridge: float = 0.1,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> np.ndarray:
    """Postures at target task points predicted by the neighbours' local linear map.

    For each problem, ``M = argmin |dT M - dQ|^2 + ridge d^2 |M|^2`` over the
    real neighbours' differences ``dT = t_i - t_s``, ``dQ = q_i - q_s``; the
    prediction is ``q_s + (t* - t_s) M``, clipped to the limits. The ridge
    (relative to ``d^2``) shrinks the step where the neighbours span the task
    space poorly (a young map), down to ``q_s`` itself with no neighbour.

    Args:
      q_start: (P, n) and t_start: (P, m): the start nodes.
      Q_nb: (P, K, n) and T_nb: (P, K, m): neighbour postures and task points.
      real: (P, K) 1 for real neighbour slots (the start node itself may be
        one: its difference is zero and changes nothing).
      t_target: (P, m) where the new nodes should go.
      spacing: ``d``.
      ridge: the ridge weight, relative to ``d^2``.
      lower, upper: (n,) motor limits to clip to, or None.

    Returns:
      (P, n) predicted postures.
    """
    if not (math.isfinite(ridge) and ridge > 0):
        raise InvalidParameterError(f"ridge must be a finite number > 0, got {ridge!r}")
    w = real[..., None]
    dT = (T_nb - t_start[:, None]) * w  # (P, K, m)
    dQ = (Q_nb - q_start[:, None]) * w  # (P, K, n)
    m = t_start.shape[1]
    A = np.einsum("pki,pkj->pij", dT, dT) + ridge * spacing**2 * np.eye(m)[None]
    M = np.linalg.solve(A, np.einsum("pki,pkn->pin", dT, dQ))  # (P, m, n)
    q = q_start + np.einsum("pi,pin->pn", t_target - t_start, M)
    if lower is not None or upper is not None:
        q = np.clip(q, lower, upper)
    return q
