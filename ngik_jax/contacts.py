"""Signed distances between primitive geoms: the fast contact path.

MJX's general collision pipeline dominates the cost of a posture evaluation
(`shared/reference/performance.md`). The iCub and its scenes use only
spheres, capsules, boxes and planes, whose distances have short closed forms,
so the library computes the distances of the *declared* pairs directly from the
geom poses of the kinematics pass. The results are validated against C MuJoCo's
``mj_geomDistance`` in the tests; models with other geoms use MJX.

Conventions follow MuJoCo: a capsule has ``size = (radius, half_length)``
along its local z axis; a box has half-sizes ``size[:3]``; a plane is the
local z = 0 plane with normal +z. Distances are in meters, negative when the
geoms penetrate. For a capsule against a box the penetrating distance is
``min_t sdf_box(segment(t)) - radius``, the deepest point of the capsule's
core segment, which equals MuJoCo's value when the core is not inside the box.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

__all__ = ["PairTable", "build_pair_table", "pair_distances"]

_S, _C, _B, _P = (
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_PLANE),
)
# Each pair is reduced to one of these kinds (geom order normalised so the
# first geom is the "simpler" one): segment-segment covers sphere/capsule
# combinations (a sphere is a segment of length 0).
_KINDS = ("seg_seg", "seg_box", "seg_plane")


class PairTable(NamedTuple):
    """Static index tables for the primitive distance path (host NumPy).

    For each kind: the pair indices into the declared list, the two geom ids,
    and the geoms' sizes.
    """

    npair: int
    kinds: dict


def build_pair_table(m: mujoco.MjModel, geom1: np.ndarray, geom2: np.ndarray) -> PairTable:
    """Group the declared pairs by distance kind.

    Args:
      m: the MuJoCo model.
      geom1, geom2: (npair,) geom ids of the declared pairs.

    Returns:
      The :class:`PairTable`.

    Raises:
      ValueError: a pair the primitive path cannot handle (the caller checks first).
    """
    groups: dict[str, list[tuple[int, int, int]]] = {k: [] for k in _KINDS}
    for i, (a, b) in enumerate(zip(geom1, geom2)):
        ta, tb = int(m.geom_type[a]), int(m.geom_type[b])
        if ta in (_B, _P) and tb in (_S, _C):
            a, b, ta, tb = b, a, tb, ta
        if ta in (_S, _C) and tb in (_S, _C):
            groups["seg_seg"].append((i, a, b))
        elif ta in (_S, _C) and tb == _B:
            groups["seg_box"].append((i, a, b))
        elif ta in (_S, _C) and tb == _P:
            groups["seg_plane"].append((i, a, b))
        else:
            raise ValueError(f"pair of geom types {ta}, {tb} has no primitive distance")
    kinds = {}
    for k, rows in groups.items():
        if not rows:
            continue
        idx, ga, gb = (np.array(c, dtype=np.int32) for c in zip(*rows))
        kinds[k] = dict(
            idx=idx,
            ga=ga,
            gb=gb,
            # half-length along local z for segments (0 for spheres), radius
            half_a=np.where(m.geom_type[ga] == _C, m.geom_size[ga, 1], 0.0).astype(np.float32),
            rad_a=m.geom_size[ga, 0].astype(np.float32),
            half_b=np.where(m.geom_type[gb] == _C, m.geom_size[gb, 1], 0.0).astype(np.float32),
            rad_b=np.where(m.geom_type[gb] <= _C, m.geom_size[gb, 0], 0.0).astype(np.float32),
            box_b=m.geom_size[gb].astype(np.float32),
        )
    return PairTable(len(geom1), kinds)


def _segment(pos, rot, half):
    axis = rot[..., :, 2] * half[..., None]
    return pos - axis, pos + axis


def _seg_seg_dist(p1, q1, p2, q2):
    """Distance between segments [p1, q1] and [p2, q2] (batched over the first axis)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = jnp.sum(d1 * d1, -1)
    e = jnp.sum(d2 * d2, -1)
    f = jnp.sum(d2 * r, -1)
    c = jnp.sum(d1 * r, -1)
    b = jnp.sum(d1 * d2, -1)
    eps = 1e-12
    denom = a * e - b * b
    s = jnp.where(denom > eps, jnp.clip((b * f - c * e) / jnp.maximum(denom, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / jnp.maximum(e, eps)
    # clamp t and recompute s (Ericson, Real-Time Collision Detection, 5.1.9)
    s = jnp.where(t < 0.0, jnp.clip(-c / jnp.maximum(a, eps), 0.0, 1.0), s)
    s = jnp.where(t > 1.0, jnp.clip((b - c) / jnp.maximum(a, eps), 0.0, 1.0), s)
    t = jnp.clip(t, 0.0, 1.0)
    s = jnp.where(a > eps, s, 0.0)
    t = jnp.where(e > eps, t, 0.0)
    # degenerate second segment: closest point on the first to p2
    s = jnp.where((e <= eps) & (a > eps), jnp.clip(-c / jnp.maximum(a, eps), 0.0, 1.0), s)
    c1 = p1 + d1 * s[..., None]
    c2 = p2 + d2 * t[..., None]
    return _norm(c1 - c2)


def _norm(v):
    # safe norm: finite gradient at 0
    sq = jnp.sum(v * v, -1)
    return jnp.where(sq > 1e-20, jnp.sqrt(jnp.maximum(sq, 1e-20)), 0.0)


def _box_sdf(x, half):
    """Signed distance from local points x (..., 3) to a box of half sizes (..., 3)."""
    q = jnp.abs(x) - half
    outside = _norm(jnp.maximum(q, 0.0))
    inside = jnp.minimum(jnp.max(q, -1), 0.0)
    return outside + inside


def _seg_box_dist(p, q, box_pos, box_rot, half, iters: int = 24):
    """min over the segment of the box's signed distance (golden-section search).

    The signed distance to a convex set is convex, so its restriction to a
    segment is a convex function of the segment parameter.
    """
    to_local = lambda x: jnp.einsum("...ji,...j->...i", box_rot, x - box_pos)
    pl, ql = to_local(p), to_local(q)
    f = lambda t: _box_sdf(pl + (ql - pl) * t[..., None], half)
    g = 0.6180339887498949
    lo = jnp.zeros(p.shape[:-1])
    hi = jnp.ones(p.shape[:-1])

    def body(_, carry):
        lo, hi = carry
        m1 = hi - g * (hi - lo)
        m2 = lo + g * (hi - lo)
        left = f(m1) < f(m2)
        return jnp.where(left, lo, m1), jnp.where(left, m2, hi)

    lo, hi = jax.lax.fori_loop(0, iters, body, (lo, hi))
    best = jnp.minimum(jnp.minimum(f(lo), f(hi)), jnp.minimum(f(jnp.zeros_like(lo)), f(jnp.ones_like(lo))))
    return best


def pair_distances(table: PairTable, geom_pos, geom_rot, max_dist: float = 1.0):
    """Signed distances of the declared pairs for one posture.

    Args:
      table: from :func:`build_pair_table`.
      geom_pos: (ngeom, 3) geom positions.
      geom_rot: (ngeom, 3, 3) geom rotation matrices.
      max_dist: distances are clipped above at this value (meters).

    Returns:
      (npair,) signed distances (negative: penetration).
    """
    out = jnp.full((table.npair,), max_dist, dtype=geom_pos.dtype)
    for kind, g in table.kinds.items():
        pa, ra = geom_pos[g["ga"]], geom_rot[g["ga"]]
        pb, rb = geom_pos[g["gb"]], geom_rot[g["gb"]]
        a0, a1 = _segment(pa, ra, g["half_a"])
        if kind == "seg_seg":
            b0, b1 = _segment(pb, rb, g["half_b"])
            d = _seg_seg_dist(a0, a1, b0, b1) - g["rad_a"] - g["rad_b"]
        elif kind == "seg_box":
            d = _seg_box_dist(a0, a1, pb, rb, g["box_b"][:, :3]) - g["rad_a"]
        else:  # seg_plane: plane normal is the plane's local z
            n = rb[:, :, 2]
            h0 = jnp.sum((a0 - pb) * n, -1)
            h1 = jnp.sum((a1 - pb) * n, -1)
            d = jnp.minimum(h0, h1) - g["rad_a"]
        out = out.at[g["idx"]].set(jnp.minimum(d, max_dist))
    return out
