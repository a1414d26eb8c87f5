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
geoms penetrate, and clipped above at ``max_dist``.

The pairs of spheres, capsules, boxes and planes reduce to three kinds, each
computed exactly in closed form (no iterations); the other convex geoms'
kinds are listed after them:

* ``seg_seg`` (sphere/capsule against sphere/capsule): the distance between
  the two core segments (a sphere's is a point) minus both radii.
* ``seg_box`` (sphere/capsule against box): ``min_t sdf_box(segment(t)) -
  radius``, the box's signed distance at the deepest point of the capsule's
  core segment. While the core stays outside the box this is the exact
  capsule-box distance (MuJoCo's value, penetrating or not); when the core
  crosses into the box, C MuJoCo's capsule-box routine reports no contact at
  all, while this path reports the (negative) depth of the core.
* ``seg_plane`` (sphere/capsule against plane): the lower endpoint's height
  above the plane minus the radius.
* ``plane_*`` (box, cylinder, ellipsoid, mesh against plane): closed form, the
  geom's support along the normal.
* ``point_ellipsoid``, ``segment_ellipsoid``, ``ellipsoid_ellipsoid``
  (sphere, capsule, ellipsoid against ellipsoid): a few unrolled Newton steps
  (:func:`ngik_jax.convex.point_ellipsoid` and its neighbours).
* ``gjk_A_B`` (every other pair): GJK on support functions
  (:func:`ngik_jax.convex.gjk`).

Speed: this runs for every posture of every population, batched with
``jax.vmap``. It is written structure-of-arrays (each quantity an array over
the pairs of one kind, with x, y and z as separate arrays), so everything is
elementwise and XLA fuses each kind into a few vectorized loops. The
arithmetic (:func:`distances`) is written once for any layout: on the tree
kinematics path it runs inside the tree pass's batch-last layout (each array
(n_pairs, batch), postures the fast axis), otherwise (:func:`pair_distances`,
vmapped) the geom gathers are written so that vmap batches them batch-major;
only the capsules' axes (third rotation columns) and
the boxes' rotations are read; each kind is padded to a whole number of SIMD
vectors; the output is assembled by one concatenation and one static
permutation. ``benchmarks/throughput.py`` measures it: on the iCub table scene
(193 pairs) about 2 us per posture on 2 CPU cores, 16 times less than the
previous golden-section version.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ngik_jax.geometry import broadphase, convex

__all__ = [
    "PairTable",
    "build_pair_table",
    "culled_kinds",
    "distances",
    "pair_distances",
    "pair_kind",
    "geom_supported",
]

_S, _C, _B, _P = (
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_PLANE),
)
_E, _Y, _M = (
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
    int(mujoco.mjtGeom.mjGEOM_MESH),
)
# Each pair is reduced to one kind (geom order normalised so that the first
# geom is the sphere or capsule, or the simpler shape; a plane comes second):
# segment-segment covers sphere/capsule combinations (a sphere is a segment of
# length 0); ``plane_*`` are the closed forms of convex geoms against planes;
# ``*_ellipsoid`` kinds are specialised iterations (ngik_jax.convex); the
# ``gjk_A_B`` pairs go through GJK on support functions (ngik_jax.convex).
_KINDS = ("seg_seg", "seg_box", "seg_plane")
_SHAPE = {_S: "point", _C: "segment", _B: "box", _Y: "cylinder", _E: "ellipsoid", _M: "mesh"}
_CURVED = ("cylinder", "ellipsoid")
# sphere, capsule and ellipsoid against an ellipsoid: specialised iterations
# (ngik_jax.convex.point_ellipsoid, segment_ellipsoid, ellipsoid_ellipsoid)
_ELL_KINDS = ("point_ellipsoid", "segment_ellipsoid", "ellipsoid_ellipsoid")
ELLIPSOID_ITERATIONS = {"point": 4, "line": 3, "ellipsoid": 6}
"""Newton steps of the ellipsoid kinds: ``point`` (the Lagrange multiplier of
a point's closest point on an ellipsoid), ``line`` (the same on the ellipse an
ellipsoid looks like along a capsule's axis), ``ellipsoid`` (the normal of two
ellipsoids' support functions, on the sphere)."""
GJK_ITERATIONS = {"flat": 16, "curved": 16}
"""GJK iterations of a pair kind: ``flat`` when both shapes are polytopes
(points, segments, boxes, meshes: GJK then ends exactly once it has the
right simplex), ``curved`` when one is a cylinder or an ellipsoid (the error
falls by a roughly constant factor each iteration; at 16, below 0.03 mm in
the tests). Polytopes with large hulls need as many: on the ALOHA's meshes
(up to 227 hull vertices) separated pairs within 5 cm were off C MuJoCo's
``mj_geomDistance`` by up to 0.48 mm after 10 iterations, 0.011 mm after 13
and 0.0003 mm after 16 (2 091 pairs over 400 random postures). With the
broad phase only the pairs near contact pay for them."""

MESH_CUBE_SIDE = 4
"""Cells per side of each cube face in the meshes' tables of support candidates
(:func:`ngik_jax.convex.support_cells`; 0: no table, every hull vertex is
compared). The widest cell sets the cost; on dm_control's Jaco arm it holds
the ring of a flat end face (some 50 vertices) whatever the side, and 4 keeps
the tables small."""

# Pairs of a kind are padded to a multiple of this (repeating the kind's first
# pair), so that XLA's CPU loops over the pair axis have no scalar remainder.
# The ellipsoid kinds are not padded: a padded pair costs as much as a real
# one, and on the tree path (batch-last layout) the loops run over the
# postures anyway. (GJK kinds still are: unpadded, XLA compiles their loop
# differently, and one mesh-mesh pair of the tests then needs more than
# GJK_ITERATIONS["flat"] iterations.)
_LANES = 16
# A segment whose squared length (m^2) is below this is a point.
_EPS_LEN2 = 1e-12


class PairTable(NamedTuple):
    """Static index tables for the primitive distance path (host NumPy).

    Attributes:
      npair: number of declared pairs.
      kinds: dict kind name -> dict of (n_kind,) arrays, n_kind padded to a
        multiple of 16: ``idx`` (the pairs' indices in the declared list),
        ``ga``/``gb`` (geom ids, the sphere or capsule first),
        ``half_a``/``half_b`` (half-lengths of the core segments, 0 for
        spheres, m), ``rad_a``/``rad_b`` (radii, m; 0 for other shapes)
        and ``box_b`` ((n_kind, 3) half-sizes of box geoms, m); GJK and plane
        kinds also hold ``shape_a``/``shape_b`` and the shapes' constants
        ``pa``/``pb`` (see :func:`ngik_jax.convex.support`). Kinds without
        pairs are absent; the dict's order is the order of the kinds' results
        in the concatenation that ``perm`` indexes.
      perm: (npair,) int32, each declared pair's position in that
        concatenation; None when the concatenation is already in declared order.
    """

    npair: int
    kinds: dict
    perm: np.ndarray | None = None


def geom_supported(t: int) -> bool:
    """True for a geom type some pair kind of this module handles (all but height fields and SDFs)."""
    return t in _SHAPE or t == _P


def _classify(ta: int, tb: int) -> tuple[str | None, bool]:
    """(the kind of a pair of geom types or None, whether to swap the two geoms)."""
    if ta == _P and tb == _P:
        return None, False
    if ta == _P or tb == _P:
        other, swap = (tb, True) if ta == _P else (ta, False)
        if other in (_S, _C):
            return "seg_plane", swap
        return (f"plane_{_SHAPE[other]}", swap) if other in _SHAPE else (None, False)
    if ta not in _SHAPE or tb not in _SHAPE:
        return None, False
    if ta in (_S, _C) and tb in (_S, _C):
        return "seg_seg", False
    if {ta, tb} & {_S, _C} and {ta, tb} & {_B} and len({ta, tb}) == 2:
        return "seg_box", ta == _B
    sa, sb = _SHAPE[ta], _SHAPE[tb]
    swap = convex.SHAPES.index(sa) > convex.SHAPES.index(sb)
    if swap:
        sa, sb = sb, sa
    if sb == "ellipsoid" and f"{sa}_{sb}" in _ELL_KINDS:
        return f"{sa}_{sb}", swap
    return f"gjk_{sa}_{sb}", swap


def pair_kind(ta: int, tb: int) -> str | None:
    """The distance kind of a pair of geom types (None: not handled here)."""
    return _classify(ta, tb)[0]


def _shape_params(m: mujoco.MjModel, geoms: np.ndarray, shape: str, hulls: dict, cells: dict) -> dict:
    size = m.geom_size[geoms]
    if shape == "segment":
        return {"h": size[:, 1].astype(np.float32)}
    if shape in ("box", "ellipsoid"):
        return {"size": size[:, :3].astype(np.float32)}
    if shape == "cylinder":
        return {"r": size[:, 0].astype(np.float32), "h": size[:, 1].astype(np.float32)}
    if shape == "mesh":
        for g in map(int, geoms):  # each mesh's hull (and table) once, however many pairs it is in
            if g not in hulls:
                hulls[g] = convex.hull_vertices(m, g)
        verts = [hulls[int(g)] for g in geoms]
        nv = max(len(v) for v in verts)
        pad = np.stack([np.concatenate([v, np.repeat(v[:1], nv - len(v), 0)]) for v in verts])
        out = {"verts": tuple(pad[:, :, i].astype(np.float32) for i in range(3))}
        n_side = MESH_CUBE_SIDE
        if n_side:  # the support candidates by cube-map cell, one table row of `width` per cell
            for g in map(int, geoms):
                if (g, n_side) not in cells:
                    cells[g, n_side] = convex.support_cells(hulls[g], n_side)
            lists = [cells[int(g), n_side] for g in geoms]
            width = max(len(c) for cl in lists for c in cl)
            first, base, rows, counts = {}, [], [], []
            for g, v, cl in zip(geoms, verts, lists):
                if int(g) not in first:  # each mesh geom once in the table
                    first[int(g)] = sum(len(r) for r in rows)
                    rows.append(np.concatenate([v[c + [c[0]] * (width - len(c))] for c in cl]))
                    counts += [len(c) for c in cl]
                base.append(first[int(g)])
            tab = np.concatenate(rows)
            out.update(
                cells=(n_side, width),
                base=np.asarray(base, np.int32),
                table=tuple(tab[:, i].astype(np.float32) for i in range(3)),
                count=np.asarray(counts, np.int32),  # each cell's own candidates (table row k: cell k)
            )
        return out
    return {}


def _capsule_table(g: dict, ga: np.ndarray, gb: np.ndarray, hulls: dict, fits: dict) -> dict:
    """The bounding capsules and boxes of a GJK kind's core shapes (:mod:`ngik_jax.broadphase`).

    Each capsule as a segment ``p0 + s d`` (s in [0, 1]) and a radius, A's and
    B's each in its own geom's frame: ``a0``, ``da``, ``b0``, ``db`` (n, 3),
    ``la``, ``lb`` (n,) the squared lengths, ``rad`` (n,) the two radii summed;
    each box as its centre ``ca``/``cb`` (n, 3), axes ``Ra``/``Rb`` (n, 3, 3)
    and half sizes ``ha``/``hb`` (n, 3). ``fits`` caches each geom's two
    fits (a geom is in many pairs).
    """
    out = {k: [] for k in ("a0", "da", "b0", "db", "rad", "ca", "Ra", "ha", "cb", "Rb", "hb")}
    for i in range(len(ga)):
        rad = 0.0
        for side, geom in (("a", ga[i]), ("b", gb[i])):
            shape, hull = g[f"shape_{side}"], hulls.get(int(geom))
            if int(geom) not in fits:
                p = g[f"p{side}"]
                fits[int(geom)] = (
                    broadphase.bounding_capsule(shape, p, i, hull),
                    broadphase.bounding_box(shape, p, i, hull),
                )
            (c, ax, half, r), box = fits[int(geom)]
            out[f"{side}0"].append(c - half * ax)
            out[f"d{side}"].append(2.0 * half * ax)
            rad += r
            for key, val in zip("cRh", box):
                out[f"{key}{side}"].append(val)
        out["rad"].append(rad)
    cap = {k: np.asarray(v, np.float32) for k, v in out.items()}
    cap["la"] = np.sum(cap["da"].astype(np.float64) ** 2, 1).astype(np.float32)
    cap["lb"] = np.sum(cap["db"].astype(np.float64) ** 2, 1).astype(np.float32)
    return cap


def _sphere_table(g: dict, ga: np.ndarray, gb: np.ndarray, hulls: dict) -> dict:
    """The bounding spheres of a GJK kind's core shapes, per geom (:func:`ngik_jax.broadphase.bounding_sphere`).

    ``geoms`` (u,) the kind's distinct geoms, ``centre`` (u, 3) their spheres'
    centres in their frames, ``ia``/``ib`` (n,) each pair's two geoms' rows
    in those, ``rad`` (n,) the two radii summed.
    """
    fit = {}
    for side, geoms in (("a", ga), ("b", gb)):
        for i, geom in enumerate(map(int, geoms)):
            if geom not in fit:
                fit[geom] = broadphase.bounding_sphere(g[f"shape_{side}"], g[f"p{side}"], i, hulls.get(geom))
    ids = np.array(sorted(fit), np.int32)
    row = {geom: k for k, geom in enumerate(ids.tolist())}
    ia = np.array([row[int(x)] for x in ga], np.int32)
    ib = np.array([row[int(x)] for x in gb], np.int32)
    return dict(
        geoms=ids,
        centre=np.array([fit[int(x)][0] for x in ids], np.float32).reshape(-1, 3),
        ia=ia,
        ib=ib,
        rad=np.array([fit[int(a)][1] + fit[int(b)][1] for a, b in zip(ga, gb)], np.float32),
    )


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
        a, b = int(a), int(b)
        ta, tb = int(m.geom_type[a]), int(m.geom_type[b])
        kind, swap = _classify(ta, tb)
        if kind is None:
            raise ValueError(f"pair of geom types {ta}, {tb} has no primitive distance")
        if swap:
            a, b = b, a
        groups.setdefault(kind, []).append((i, a, b))
    kinds = {}
    hulls: dict[int, np.ndarray] = {}
    cells: dict[tuple[int, int], list] = {}
    fits: dict[int, tuple] = {}
    for k, rows in groups.items():
        if not rows:
            continue
        if k not in _ELL_KINDS:
            rows = rows + [rows[0]] * (-len(rows) % _LANES)
        idx, ga, gb = (np.array(c, dtype=np.int32) for c in zip(*rows))
        ta, tb = int(m.geom_type[ga[0]]), int(m.geom_type[gb[0]])
        kinds[k] = dict(
            idx=idx,
            ga=ga,
            gb=gb,
            half_a=np.where(m.geom_type[ga] == _C, m.geom_size[ga, 1], 0.0).astype(np.float32),
            rad_a=np.where(np.isin(m.geom_type[ga], (_S, _C)), m.geom_size[ga, 0], 0.0).astype(np.float32),
            half_b=np.where(m.geom_type[gb] == _C, m.geom_size[gb, 1], 0.0).astype(np.float32),
            rad_b=np.where(np.isin(m.geom_type[gb], (_S, _C)), m.geom_size[gb, 0], 0.0).astype(np.float32),
            box_b=m.geom_size[gb, :3].astype(np.float32),
        )
        if k.startswith(("gjk_", "plane_")) or k in _ELL_KINDS:
            sa = _SHAPE[ta]
            kinds[k].update(shape_a=sa, pa=_shape_params(m, ga, sa, hulls, cells))
            if k in _ELL_KINDS:
                kinds[k].update(shape_b="ellipsoid", pb=_shape_params(m, gb, "ellipsoid", hulls, cells))
            elif k.startswith("gjk_"):
                sb = _SHAPE[tb]
                kinds[k].update(
                    shape_b=sb,
                    pb=_shape_params(m, gb, sb, hulls, cells),
                    iters=GJK_ITERATIONS["curved" if {sa, sb} & set(_CURVED) else "flat"],
                )
                kinds[k]["cap"] = _capsule_table(kinds[k], ga, gb, hulls, fits)
                kinds[k]["sph"] = _sphere_table(kinds[k], ga, gb, hulls)
                kinds[k]["real"] = np.arange(len(idx)) < len(groups[k])  # the rest pad to a whole number of lanes
    order = np.concatenate([g["idx"] for g in kinds.values()]) if kinds else np.zeros(0, np.int32)
    perm = np.zeros(len(geom1), np.int32)
    # reversed, so that a padded pair's first (real) position wins
    perm[order[::-1]] = np.arange(len(order), dtype=np.int32)[::-1]
    identity = len(order) == len(perm) and np.array_equal(perm, np.arange(len(perm)))
    return PairTable(len(geom1), kinds, None if identity else perm)


# --------------------------------------------------------------- vector helpers
# A vector is a tuple of three arrays (x, y, z) of the same shape.


def _sub(u, v):
    return (u[0] - v[0], u[1] - v[1], u[2] - v[2])


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _safe_sqrt(x):
    # sqrt with a finite gradient at 0
    return jnp.where(x > 1e-20, jnp.sqrt(jnp.maximum(x, 1e-20)), 0.0)


def _seg_seg(p1, d1, a, p2, d2, e):
    """Distance between segments ``p1 + s d1`` and ``p2 + t d2``, s, t in [0, 1].

    Ericson, Real-Time Collision Detection, 5.1.9, branch-free.

    Args:
      p1, d1, p2, d2: start points and directions, tuples of three (n,) arrays (m).
      a, e: (n,) host arrays, ``|d1|^2`` and ``|d2|^2`` (static: the geoms' lengths).

    Returns:
      (n,) distances (m).
    """
    r = _sub(p1, p2)
    b, c, f = _dot(d1, d2), _dot(d1, r), _dot(d2, r)
    host = isinstance(a, np.ndarray) and isinstance(e, np.ndarray)
    xp = np if host else jnp  # per-lane lengths (gathered by the broad phase) are traced
    a_pt, e_pt = a <= _EPS_LEN2, e <= _EPS_LEN2
    inv_a = xp.where(a_pt, 0.0, 1.0 / xp.maximum(a, _EPS_LEN2)).astype(np.float32)
    inv_e = xp.where(e_pt, 0.0, 1.0 / xp.maximum(e, _EPS_LEN2)).astype(np.float32)
    ae = (a * e).astype(np.float32)
    denom = ae - b * b  # = ae sin^2(angle): 0 for parallel segments (and points)
    ok = denom > 1e-7 * ae + 1e-20
    s = jnp.where(ok, jnp.clip((b * f - c * e) / jnp.where(ok, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) * inv_e
    s = jnp.where(t < 0.0, jnp.clip(-c * inv_a, 0.0, 1.0), s)
    s = jnp.where(t > 1.0, jnp.clip((b - c) * inv_a, 0.0, 1.0), s)
    t = jnp.clip(t, 0.0, 1.0)
    if not host or np.any(e_pt):  # second segment a point: closest point on the first to it
        s = jnp.where(e_pt, jnp.clip(-c * inv_a, 0.0, 1.0), s)
        t = jnp.where(e_pt, 0.0, t)
    v = tuple(r[i] + d1[i] * s - d2[i] * t for i in range(3))
    return _safe_sqrt(_dot(v, v))


def _outside(x, h):
    # the part of a coordinate outside the slab [-h, h]
    return x - jnp.clip(x, -h, h)


def _seg_box_sdf(p, dv, h):
    """Minimum over t in [0, 1] of a box's signed distance at ``p + t dv``.

    In box coordinates. Outside the box the squared distance
    ``D(t) = sum_i outside_i(t)^2`` is convex, piecewise quadratic and C1 in t,
    with breakpoints where a coordinate crosses a face plane; its derivative is
    piecewise linear and non-decreasing, so its root is bracketed exactly by
    the breakpoints (and 0 and 1) where the derivative changes sign, and found
    by linear interpolation. Where the segment reaches the box (``min D = 0``)
    the result is instead the minimum of the inside distance
    ``g(t) = max_i (|x_i(t)| - h_i)``: per axis the maximum of an increasing
    line ``u_i = s_i x_i - h_i`` and a decreasing one ``w_i = -s_i x_i - h_i``
    (``s_i = sign(dv_i)``), so the minimum is at t = 0, t = 1 or where some
    ``u_i`` crosses some ``w_j``.

    Args:
      p, dv: segment start and direction in box coordinates, tuples of three (n,) arrays (m).
      h: the box's half sizes, tuple of three (n,) host arrays (m).

    Returns:
      (n,) the minimum signed distance (m).
    """
    inv = tuple(1.0 / jnp.where(jnp.abs(dv[i]) > 1e-12, dv[i], 1e-12) for i in range(3))

    def half_dD(t):  # D'(t) / 2
        return sum(dv[i] * _outside(p[i] + t * dv[i], h[i]) for i in range(3))

    zero, one = jnp.zeros_like(p[0]), jnp.ones_like(p[0])
    cands = [zero, one] + [jnp.clip((sg * h[i] - p[i]) * inv[i], 0.0, 1.0) for i in range(3) for sg in (1.0, -1.0)]
    lo, hi = zero, one
    for t in cands:
        g = half_dD(t)
        lo = jnp.where(g <= 0.0, jnp.maximum(lo, t), lo)
        hi = jnp.where(g >= 0.0, jnp.minimum(hi, t), hi)
    glo, ghi = half_dD(lo), half_dD(hi)
    den = ghi - glo
    t = jnp.where(den > 0.0, lo - glo * (hi - lo) / jnp.where(den > 0.0, den, 1.0), lo)
    t = jnp.clip(t, 0.0, 1.0)
    o = tuple(_outside(p[i] + t * dv[i], h[i]) for i in range(3))
    d2 = _dot(o, o)

    sp = tuple(jnp.where(dv[i] >= 0.0, p[i], -p[i]) for i in range(3))
    adv = tuple(jnp.abs(dv[i]) for i in range(3))

    def inside(t):
        return jnp.maximum(
            jnp.maximum(jnp.abs(p[0] + t * dv[0]) - h[0], jnp.abs(p[1] + t * dv[1]) - h[1]),
            jnp.abs(p[2] + t * dv[2]) - h[2],
        )

    gmin = jnp.minimum(inside(0.0), inside(1.0))
    for i in range(3):
        gmin = jnp.minimum(gmin, inside(jnp.clip(-p[i] * inv[i], 0.0, 1.0)))  # u_i = w_i
        for j in range(i + 1, 3):
            inv_ij = 1.0 / jnp.maximum(adv[i] + adv[j], 1e-12)
            for a, b in ((i, j), (j, i)):  # u_a = w_b
                tc = (h[a] - h[b] - sp[a] - sp[b]) * inv_ij
                gmin = jnp.minimum(gmin, inside(jnp.clip(tc, 0.0, 1.0)))
    return jnp.where(d2 > 1e-20, _safe_sqrt(d2), jnp.minimum(gmin, 0.0))


def _plane_convex(g: dict, pos, zax, axes, take, cst, nb: int):
    """Signed distances of convex geoms (first) to planes (second), in closed form.

    The height above the plane of the geom's lowest point: its centre's
    height less its support along the plane's normal ``n``, which is
    ``sum_i b_i |n_i|`` for a box, ``r sqrt(1 - n_z^2) + h |n_z|`` for a
    cylinder, ``|diag(a) n|`` for an ellipsoid and ``max_v -n . v`` over a
    mesh's hull vertices (``n`` in the geom's frame).
    """
    ga, gb = g["ga"], g["gb"]
    n = tuple(take(c, gb) for c in zax)
    h0 = _dot(_sub(tuple(take(c, ga) for c in pos), tuple(take(c, gb) for c in pos)), n)
    shape, p = g["shape_a"], g["pa"]
    # the normal in the geom's frame: n_local[i] = (geom axis i) . n
    nl = [sum(take(axes(k, i), ga) * n[k] for k in range(3)) for i in range(3)]
    if shape == "box":
        reach = sum(cst(p["size"][:, i]) * jnp.abs(nl[i]) for i in range(3))
    elif shape == "cylinder":
        reach = cst(p["r"]) * _safe_sqrt(jnp.maximum(1.0 - nl[2] * nl[2], 0.0)) + cst(p["h"]) * jnp.abs(nl[2])
    elif shape == "ellipsoid":
        reach = _safe_sqrt(sum((cst(p["size"][:, i]) * nl[i]) ** 2 for i in range(3)))
    else:  # mesh: the support along -n
        s = convex.support("mesh", p, tuple(-x for x in nl), cst, nb)
        reach = -_dot(s, nl)
    return h0 - reach


def _relative_pose(g: dict, pos, axes, take):
    """B's pose in A's frame: ``(Rr, cr)``, ``Rr = R_A^T R_B`` (3 x 3 nested lists) and B's centre.

    A point has no orientation: world axes at its centre.
    """
    ga, gb = g["ga"], g["gb"]
    cA = tuple(take(c, ga) for c in pos)
    cB = tuple(take(c, gb) for c in pos)
    RB = [[take(axes(i, j), gb) for j in range(3)] for i in range(3)]
    diff = _sub(cB, cA)
    if g["shape_a"] == "point":
        return RB, diff
    RA = [[take(axes(i, j), ga) for j in range(3)] for i in range(3)]
    Rr = [[sum(RA[k][i] * RB[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    cr = tuple(sum(RA[k][i] * diff[k] for k in range(3)) for i in range(3))
    return Rr, cr


def _ellipsoid_kind(kind: str, g: dict, pos, zax, axes, take, cst):
    """Signed distances of sphere, capsule or ellipsoid (first) against ellipsoids (second).

    Sphere and capsule: their centre or core segment in the ellipsoid's frame,
    :func:`ngik_jax.convex.point_ellipsoid` or
    :func:`~ngik_jax.convex.segment_ellipsoid`, less the radius. Ellipsoid:
    :func:`~ngik_jax.convex.ellipsoid_ellipsoid` in the first one's frame.
    Differentiated in closed form, not through the iterations: the distance
    changes by the witness normal's component of the relative motion of the
    witness points (the points held fixed in their bodies).
    """
    b = tuple(cst(g["pb"]["size"][:, i]) for i in range(3))
    its = ELLIPSOID_ITERATIONS
    if kind == "ellipsoid_ellipsoid":
        a = tuple(cst(g["pa"]["size"][:, i]) for i in range(3))

        @jax.custom_jvp
        def ee(Rr, cr):
            return convex.ellipsoid_ellipsoid(a, b, Rr, cr, its["ellipsoid"])[0]

        @ee.defjvp
        def _ee_jvp(primals, tangents):
            (Rr, cr), (dRr, dcr) = primals, tangents
            dist, n, bl = convex.ellipsoid_ellipsoid(a, b, Rr, cr, its["ellipsoid"])
            move = tuple(dcr[i] + dRr[i][0] * bl[0] + dRr[i][1] * bl[1] + dRr[i][2] * bl[2] for i in range(3))
            return dist, _dot(n, move)

        return ee(*_relative_pose(g, pos, axes, take))
    ga, gb = g["ga"], g["gb"]
    cB = tuple(take(c, gb) for c in pos)
    RB = [[take(axes(i, j), gb) for j in range(3)] for i in range(3)]

    def local(v):  # a world vector in the ellipsoid's frame
        return tuple(RB[0][j] * v[0] + RB[1][j] * v[1] + RB[2][j] * v[2] for j in range(3))

    cA = tuple(take(c, ga) for c in pos)
    if kind == "point_ellipsoid":

        @jax.custom_jvp
        def pe(p):
            return convex.point_ellipsoid(p, b, its["point"])[0]

        @pe.defjvp
        def _pe_jvp(primals, tangents):
            dist, _, n = convex.point_ellipsoid(primals[0], b, its["point"])
            return dist, _dot(n, tangents[0])

        d = pe(local(_sub(cA, cB)))
    else:
        z = tuple(take(c, ga) * cst(g["half_a"]) for c in zax)

        @jax.custom_jvp
        def se(p0, dv):
            return convex.segment_ellipsoid(p0, dv, b, its["point"], its["line"])[0]

        @se.defjvp
        def _se_jvp(primals, tangents):
            (p0, dv), (dp0, ddv) = primals, tangents
            dist, _, n, t = convex.segment_ellipsoid(p0, dv, b, its["point"], its["line"])
            return dist, _dot(n, tuple(dp0[k] + t * ddv[k] for k in range(3)))

        d = se(local(_sub(_sub(cA, z), cB)), local(tuple(2.0 * x for x in z)))
    return d - cst(g["rad_a"])


def _relative_poses(groups: list[dict], pos, axes, take):
    """Each group's B pose in A's frame: lists of ``Rr`` (3 x 3 nested lists) and ``cr`` (3 arrays)."""
    Rrs, crs = [], []
    for g in groups:
        Rr, cr = _relative_pose(g, pos, axes, take)
        Rrs.append(Rr)
        crs.append(cr)
    return Rrs, crs


def _capsule_bound(cap: dict, Rr, cr, cst):
    """A lower bound on the core shapes' distance: the larger of their bounding capsules' and boxes' (in A's frame).

    Capsules: the segment-segment distance less the radii. Boxes: the largest
    gap between them along the six face normals (separating axes).
    """
    a0 = tuple(cst(cap["a0"][:, i]) for i in range(3))
    da = tuple(cst(cap["da"][:, i]) for i in range(3))
    bl0 = [cst(cap["b0"][:, j]) for j in range(3)]
    bld = [cst(cap["db"][:, j]) for j in range(3)]
    b0 = tuple(cr[i] + Rr[i][0] * bl0[0] + Rr[i][1] * bl0[1] + Rr[i][2] * bl0[2] for i in range(3))
    db = tuple(Rr[i][0] * bld[0] + Rr[i][1] * bld[1] + Rr[i][2] * bld[2] for i in range(3))
    capsules = _seg_seg(a0, da, cst(cap["la"]), b0, db, cst(cap["lb"])) - cst(cap["rad"])
    # B's box in A's box frame: axes C = Ra^T Rr Rb, centre T = Ra^T (cr + Rr cb - ca)
    Ra = [[cst(cap["Ra"][:, i, j]) for j in range(3)] for i in range(3)]
    Rb = [[cst(cap["Rb"][:, i, j]) for j in range(3)] for i in range(3)]
    M = [[Rr[i][0] * Rb[0][j] + Rr[i][1] * Rb[1][j] + Rr[i][2] * Rb[2][j] for j in range(3)] for i in range(3)]
    C = [[Ra[0][i] * M[0][j] + Ra[1][i] * M[1][j] + Ra[2][i] * M[2][j] for j in range(3)] for i in range(3)]
    cb = [cst(cap["cb"][:, j]) for j in range(3)]
    t = [cr[i] + Rr[i][0] * cb[0] + Rr[i][1] * cb[1] + Rr[i][2] * cb[2] - cst(cap["ca"][:, i]) for i in range(3)]
    T = [Ra[0][i] * t[0] + Ra[1][i] * t[1] + Ra[2][i] * t[2] for i in range(3)]
    ha = [cst(cap["ha"][:, i]) for i in range(3)]
    hb = [cst(cap["hb"][:, j]) for j in range(3)]
    A = [[jnp.abs(C[i][j]) for j in range(3)] for i in range(3)]
    boxes = None
    for i in range(3):  # A's face normals
        gap = jnp.abs(T[i]) - ha[i] - (A[i][0] * hb[0] + A[i][1] * hb[1] + A[i][2] * hb[2])
        boxes = gap if boxes is None else jnp.maximum(boxes, gap)
    for j in range(3):  # B's
        proj = C[0][j] * T[0] + C[1][j] * T[1] + C[2][j] * T[2]
        gap = jnp.abs(proj) - hb[j] - (A[0][j] * ha[0] + A[1][j] * ha[1] + A[2][j] * ha[2])
        boxes = jnp.maximum(boxes, gap)
    return jnp.maximum(capsules, boxes)


def _cat(parts):
    return parts[0] if len(parts) == 1 else jnp.concatenate(parts)


def _offsets(crs) -> np.ndarray:
    return np.concatenate([[0], np.cumsum([int(np.shape(cr[0])[0]) for cr in crs])]).astype(int)


def _gjk_supports(groups: list[dict], offsets: np.ndarray, cst, nb: int):
    """GJK's support functions of the groups' concatenated pairs (or lanes), each kind on its slice.

    ``data`` is ``(Rr, cr, lane)``: B's pose in A's frame and, per group, the
    per-lane constants ``(pa, pb)`` that override the kind's host ones.
    """

    def per_kind(lane_params, u, which):
        """Each kind's support along its slice of ``u``, concatenated."""
        side = 0 if which == "a" else 1
        out = []
        for k, g in enumerate(groups):
            sl = slice(int(offsets[k]), int(offsets[k + 1]))
            p = {**g[f"p{which}"], **lane_params[k][side]}
            out.append(convex.support(g[f"shape_{which}"], p, tuple(x[sl] for x in u), cst, nb))
        return tuple(_cat([o[i] for o in out]) for i in range(3))

    def support_a(data, u):
        return per_kind(data[2], u, "a")

    def support_b(data, u):
        Rr, cr, lane_params = data
        ub = tuple(Rr[0][j] * u[0] + Rr[1][j] * u[1] + Rr[2][j] * u[2] for j in range(3))
        s = per_kind(lane_params, ub, "b")
        return tuple(cr[i] + Rr[i][0] * s[0] + Rr[i][1] * s[1] + Rr[i][2] * s[2] for i in range(3)), s

    return support_a, support_b


def _gjk_run(groups: list[dict], Rrs, crs, cst, nb: int):
    """GJK on the groups' concatenated pairs, their host constants shaped by ``cst``: ``(dist, gap, v, b_local)``."""
    Rr = [[_cat([R[i][j] for R in Rrs]) for j in range(3)] for i in range(3)]
    cr = tuple(_cat([c[i] for c in crs]) for i in range(3))
    support_a, support_b = _gjk_supports(groups, _offsets(crs), cst, nb)
    iters = max(g["iters"] for g in groups)
    return convex.gjk(support_a, support_b, (Rr, cr, [({}, {}) for _ in groups]), tuple(-x for x in cr), iters)


GJK_STAGES = ((4, 1.0), (4, 3 / 8), (8, 1 / 8))
"""On the broad phase's survivors GJK runs in stages of ``(iterations, buffer)``:
the first stage's iterations on every lane, each later stage's only on the
lanes not done after the stages before, compacted into a buffer of that
fraction of the previous stage's lanes (in as many passes as they need). On
the ALOHA's survivors (a range of 0) 70 % of the lanes were done after 4
iterations, 92 % after 8 and 99 % after 11. The iterations add up to
:data:`GJK_ITERATIONS` (the rest are dropped)."""


def _split_state(state, offsets):
    """A concatenated GJK state as one state per group (its slice, and its lane constants)."""
    *arrays, (Rr, cr, lane) = state
    return [
        (jax.tree.map(lambda a, s=slice(int(a0), int(a1)): a[s], (tuple(arrays), Rr, cr)), lane[k])
        for k, (a0, a1) in enumerate(zip(offsets[:-1], offsets[1:]))
    ]


def _join_state(parts):
    """The inverse of :func:`_split_state`."""
    arrays, Rr, cr = jax.tree.map(lambda *xs: _cat(list(xs)), *[p[0] for p in parts])
    return (*arrays, (Rr, cr, [p[1] for p in parts]))


def _gjk_more(groups: list[dict], parts, stages):
    """Continue GJK states (one per group) through ``stages`` (see :data:`GJK_STAGES`) on the lanes not done."""
    if not stages:
        return parts
    (its, fraction), rest = stages[0], stages[1:]
    ident = lambda c: c  # noqa: E731
    todo = [~convex.gjk_done(_join_state([p])) for p in parts]
    shapes = [jax.tree.map(lambda a: jax.ShapeDtypeStruct(a.shape[1:], a.dtype), p) for p in parts]

    def more(got, _):
        offsets = _offsets([g[0][2] for g in got])
        sa, sb = _gjk_supports(groups, offsets, ident, 0)
        return _gjk_more(groups, _split_state(convex.gjk_iterate(sa, sb, _join_state(got), its), offsets), rest)

    done = broadphase.compute_where(todo, parts, [{} for _ in parts], [1] * len(parts), more, shapes, fraction)
    return [
        jax.tree.map(lambda new, old, t=t: jnp.where(t.reshape(t.shape + (1,) * (old.ndim - 1)), new, old), d, p)
        for d, p, t in zip(done, parts, todo)
    ]


def _gjk_stages(iters: int) -> list:
    """:data:`GJK_STAGES` cut to ``iters`` iterations in all."""
    out, left = [], iters
    for its, fraction in GJK_STAGES:
        if left > 0:
            out.append((min(its, left), fraction))
            left -= its
    if left > 0:  # the schedule is shorter than the kind's iterations: the last stage runs the rest
        out[-1] = (out[-1][0] + left, out[-1][1])
    return out


def _gjk_two_stage(groups: list[dict], Rrs, crs, lane):
    """GJK on gathered lanes in stages (:data:`GJK_STAGES`): each stage's iterations only where GJK is not done.

    The same result as :func:`_gjk_run` (a lane that is done no longer changes).
    """
    offsets = _offsets(crs)
    Rr = [[_cat([R[i][j] for R in Rrs]) for j in range(3)] for i in range(3)]
    cr = tuple(_cat([c[i] for c in crs]) for i in range(3))
    ident = lambda c: c  # noqa: E731
    support_a, support_b = _gjk_supports(groups, offsets, ident, 0)
    stages = _gjk_stages(max(g["iters"] for g in groups))
    state = convex.gjk_iterate(
        support_a,
        support_b,
        convex.gjk_start(support_a, support_b, (Rr, cr, list(lane)), tuple(-x for x in cr)),
        stages[0][0],
    )
    if len(stages) > 1:
        state = _join_state(_gjk_more(groups, _split_state(state, offsets), stages[1:]))
    return convex.gjk_result(state), offsets


def _distance_jvp(dist, v, bl, dRr, dcr):
    """The tangent of a GJK distance: the normal's component of B's witness point's motion (in A's frame).

    With the witness points held fixed in their bodies, the distance changes
    by ``-v . (dcr + dRr b_local) / |v|``: closed form, not differentiated
    through the iterations.
    """
    vv = _dot(v, v)
    inv = jnp.where(vv > 1e-30, 1.0 / jnp.sqrt(jnp.where(vv > 1e-30, vv, 1.0)), 0.0)
    move = tuple(dcr[i] + dRr[i][0] * bl[0] + dRr[i][1] * bl[1] + dRr[i][2] * bl[2] for i in range(3))
    return -_dot(v, move) * inv


def _lane_params(p: dict) -> dict:
    """A shape's constants that differ by pair, gathered per lane by the broad phase (the rest stays on the host)."""
    # a mesh with a table reads only the table (shared) and its row ``base``; without one, its vertices
    skip = {"cells", "table", "count"} | ({"verts"} if "cells" in p else set())
    return {n: v for n, v in p.items() if n not in skip}


def _pose_of_lanes(g: dict, P, R, lanes, per_pair: int):
    """B's pose in A's frame on the given lanes (lane ``l``: pair ``l // per_pair``), from the kind's geoms'
    poses ``P`` (3 arrays (u, *batch)) and ``R`` (3 x 3 nested lists of them): ``(Rr, cr)`` as in
    :func:`_relative_pose`, and the lanes' pairs."""
    n = int(np.shape(g["sph"]["ia"])[0]) * per_pair
    safe = jnp.minimum(lanes, n - 1)
    pair, b = safe // per_pair, safe % per_pair
    fa = jnp.asarray(g["sph"]["ia"])[pair] * per_pair + b
    fb = jnp.asarray(g["sph"]["ib"])[pair] * per_pair + b
    flat = lambda x, f: x.reshape(-1)[f]  # noqa: E731
    cA = tuple(flat(c, fa) for c in P)
    cB = tuple(flat(c, fb) for c in P)
    RB = [[flat(R[i][j], fb) for j in range(3)] for i in range(3)]
    diff = _sub(cB, cA)
    if g["shape_a"] == "point":
        return (RB, diff), pair
    RA = [[flat(R[i][j], fa) for j in range(3)] for i in range(3)]
    Rr = [[sum(RA[k][i] * RB[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    return (Rr, tuple(sum(RA[k][i] * diff[k] for k in range(3)) for i in range(3))), pair


def _gjk_culled(g: dict, pos, axes, take, cst, nb: int, contact_range):
    """One GJK kind's signed distances through the broad phase's three stages (:mod:`ngik_jax.broadphase`).

    1. Bounding spheres, on every (posture, pair) lane: their centres are put
       in the world once per geom, then one distance per lane.
    2. Bounding capsules and boxes (:func:`_capsule_bound`), only on the lanes
       whose spheres come within the contact range, compacted in passes of
       :data:`~ngik_jax.broadphase.SPHERE_CAPACITY` of the lanes; the lanes
       they leave within the range are appended to a list.
    3. GJK (:func:`_gjk_two_stage`) on that list, in passes of
       :data:`~ngik_jax.broadphase.CAPACITY` of the lanes.

    Each lane reports the result of the last stage it reached: a lower bound
    of at least the range, or the exact distance. Differentiated in closed
    form: the bounds by their own derivatives, GJK's distance by
    :func:`_distance_jvp`.
    """
    sph, cap = g["sph"], g["cap"]
    geoms = sph["geoms"]
    P = tuple(take(c, geoms) for c in pos)
    R = [[take(axes(i, j), geoms) for j in range(3)] for i in range(3)]
    batch = tuple(np.shape(P[0])[1:])
    per_pair = int(np.prod(batch, dtype=int))
    npairs = len(sph["ia"])
    n = npairs * per_pair
    radii = cst(g["rad_a"] + g["rad_b"])
    # one range for every lane: the largest where it varies over the batch (a solver's problems, merged into
    # one batch by the kinematics' batching rule): a lane within its own range is then computed exactly, and
    # one beyond it gets a bound of at least the largest range or its exact distance, at least its own
    rng = jnp.max(jnp.asarray(contact_range, jnp.float32))

    # 1. spheres (the world centres of the kind's geoms' spheres, then a distance per lane)
    cen = [cst(sph["centre"][:, j]) for j in range(3)]
    W = tuple(P[i] + R[i][0] * cen[0] + R[i][1] * cen[1] + R[i][2] * cen[2] for i in range(3))
    # every gathered value read once (squares of differences, d2 through one maximum): XLA's CPU backend
    # fuses a gather into its consumer only then, so the spheres take one pass over the lanes, not seven
    sq = [jnp.square(take(w, sph["ib"]) - take(w, sph["ia"])) for w in W]
    spheres = jnp.sqrt(jnp.maximum(sq[0] + sq[1] + sq[2], 1e-20)) - cst(sph["rad"])  # finite gradient at 0
    near = (spheres - radii < rng) & cst(g["real"])
    consts = (_lane_params(g["pa"]), _lane_params(g["pb"]))
    rad_of = jnp.asarray(g["rad_a"] + g["rad_b"])
    k1 = broadphase.capacity(n, broadphase.SPHERE_CAPACITY)
    k2 = broadphase.capacity(n)

    def stages(P, R, near, rng, grad=False):
        """The culled lanes' results (n,); with ``grad`` also each one's gradient with respect to its ``Rr``
        (3 x 3 nested lists of (n,) arrays) and ``cr`` (3 arrays), so that the tangent is linear in the
        poses' tangents outside the loops (and reverse mode can transpose it)."""
        zero = jnp.zeros((n,), jnp.float32)
        gR = [[zero] * 3 for _ in range(3)] if grad else None
        gc = [zero] * 3 if grad else None

        def put(arr, lanes, val):
            return arr.at[lanes].set(val.astype(arr.dtype), mode="drop", unique_indices=True)

        def put_grads(gR, gc, lanes, dR, dc):
            gR = [[put(gR[i][j], lanes, dR[i][j]) for j in range(3)] for i in range(3)]
            return gR, [put(gc[i], lanes, dc[i]) for i in range(3)]

        # 2. capsules and boxes on the spheres' survivors; the lanes they keep go on a list
        def bound(lanes, c):
            out, gR, gc, todo, count = c
            (Rr, cr), pair = _pose_of_lanes(g, P, R, lanes, per_pair)
            cp = {k: jnp.asarray(v)[pair] for k, v in cap.items()}
            ident = lambda x: x  # noqa: E731
            fine, back = jax.vjp(lambda Rr, cr: _capsule_bound(cp, Rr, cr, ident), Rr, cr)
            if grad:
                gR, gc = put_grads(gR, gc, lanes, *back(jnp.ones_like(fine)))
            out = put(out, lanes, fine)
            keep = (fine - rad_of[pair] < rng) & (lanes < n)
            todo, count = broadphase.append(todo, count, lanes, keep, n)
            return out, gR, gc, todo, count

        todo = jnp.full((n + k1,), n, jnp.int32)
        out, gR, gc, todo, count = broadphase.for_lanes(near.reshape(-1), k1, bound, (zero, gR, gc, todo, jnp.int32(0)))

        # 3. GJK on the list
        def exact(lanes, c):
            out, gR, gc = c
            (Rr, cr), pair = _pose_of_lanes(g, P, R, lanes, per_pair)
            lane = (jax.tree.map(lambda c: jnp.asarray(c)[pair], consts),)
            (dist, _, v, bl), _ = _gjk_two_stage([g], [Rr], [cr], lane)
            out = put(out, lanes, dist)
            if grad:  # the gradient of :func:`_distance_jvp`'s tangent
                vv = _dot(v, v)
                inv = jnp.where(vv > 1e-30, 1.0 / jnp.sqrt(jnp.where(vv > 1e-30, vv, 1.0)), 0.0)
                dc = tuple(-v[i] * inv for i in range(3))
                gR, gc = put_grads(gR, gc, lanes, [[dc[i] * bl[j] for j in range(3)] for i in range(3)], dc)
            return out, gR, gc

        return broadphase.for_lanes(todo, k2, exact, (out, gR, gc), count)

    def poses(P, R):  # every lane's Rr and cr (the tangents' path only)
        (Rr, cr), _ = _pose_of_lanes(g, P, R, jnp.arange(n, dtype=jnp.int32), per_pair)
        return Rr, cr

    @jax.custom_jvp
    def culled(P, R, near, rng):
        return stages(P, R, near, rng)[0]

    @culled.defjvp
    def _culled_jvp(primals, tangents):
        P, R, near, rng = primals
        out, gR, gc = stages(P, R, near, rng, grad=True)
        _, (dRr, dcr) = jax.jvp(poses, (P, R), (tangents[0], tangents[1]))
        dout = sum(gR[i][j] * dRr[i][j] for i in range(3) for j in range(3)) + sum(gc[i] * dcr[i] for i in range(3))
        return out, jnp.where(near.reshape(-1), dout, 0.0)

    d = culled(P, R, near, rng).reshape((npairs,) + batch)
    return jnp.where(near, d, spheres) - radii


def _gjk_kinds(groups: list[dict], pos, axes, take, cst, nb: int, contact_range=None) -> list:
    """Signed distances of GJK kinds: shape A against shape B, in A's frame.

    B's pose relative to A (rotation ``Rr = R_A^T R_B``, centre ``cr``) is
    computed once; A's support is then its local one and B's is
    ``cr + Rr s_B(Rr^T u)``. A sphere or capsule enters as its centre or core
    segment, its radius subtracted at the end. All the kinds given run in one
    GJK loop over their concatenated pairs (each kind's support functions on
    its slice): XLA compiles the loop once, not once per kind.

    With a ``contact_range`` (m, a scalar, may be traced) each kind goes
    through the broad phase's stages (:func:`_gjk_culled`): bounding spheres,
    then bounding capsules and boxes, then GJK only where the bound is under
    the range; elsewhere the bound is reported (a lower bound, at least the
    range).

    Returns:
      One (n_kind, *batch) array per group.
    """
    if contact_range is not None:
        return [_gjk_culled(g, pos, axes, take, cst, nb, contact_range) for g in groups]
    Rrs, crs = _relative_poses(groups, pos, axes, take)
    radii = [cst(g["rad_a"] + g["rad_b"]) for g in groups]

    @jax.custom_jvp
    def dist_fn(Rrs, crs):
        return _gjk_run(groups, Rrs, crs, cst, nb)[0]

    @dist_fn.defjvp
    def _dist_jvp(primals, tangents):
        dist, _, v, bl = _gjk_run(groups, *primals, cst, nb)
        dRrs, dcrs = tangents
        cat = lambda parts: parts[0] if len(parts) == 1 else jnp.concatenate(parts)
        dRr = [[cat([R[i][j] for R in dRrs]) for j in range(3)] for i in range(3)]
        dcr = tuple(cat([c[i] for c in dcrs]) for i in range(3))
        return dist, _distance_jvp(dist, v, bl, dRr, dcr)

    dist = dist_fn(Rrs, crs)
    offsets = np.concatenate([[0], np.cumsum([len(g["ga"]) for g in groups])])
    return [dist[int(offsets[k]) : int(offsets[k + 1])] - radii[k] for k in range(len(groups))]


def culled_kinds(table: PairTable, policy: str) -> list[str]:
    """The GJK kinds of ``table`` that the broad-phase ``policy`` culls (:func:`ngik_jax.broadphase.culls`)."""
    return [
        k
        for k, g in table.kinds.items()
        if k.startswith("gjk_") and broadphase.culls(policy, g["shape_a"], g["shape_b"])
    ]


def distances(
    table: PairTable, pos, zax, axes, take, max_dist: float = 1.0, nb: int = 0, contact_range=None, cull: str = "all"
):
    """Signed distances of the declared pairs, from geom poses in any layout.

    The arithmetic of :func:`pair_distances`, written once for both layouts:
    one posture (arrays (ngeom,)) or a batch laid out geom-first, batch-last
    (arrays (ngeom, *batch), ``nb`` batch axes), as :mod:`ngik_jax.treefk`
    produces under ``jax.vmap``.

    Args:
      table: from :func:`build_pair_table`.
      pos: geom positions, 3 arrays (ngeom, *batch) (x, y, z; m).
      zax: the geoms' z axes (third rotation columns), 3 arrays.
      axes: ``axes(i, j)`` -> entry (i, j) of the geoms' rotations (called
        for the geoms that need their whole orientation), an array (ngeom, *batch).
      take: ``take(a, ids)`` -> ``a[ids]`` along the geom axis.
      max_dist: distances are clipped above at this value (m).
      nb: number of batch axes (last).
      contact_range: None (every distance exact, up to ``max_dist``) or the
        distance (m; a scalar, may be traced, or one per posture, of which the
        largest is taken) beyond which the caller needs no
        exact value: the broad phase (:mod:`ngik_jax.broadphase`) then runs the
        GJK kinds' narrow phase only on pairs whose bounding capsules come
        closer than it, and reports a lower bound of at least the range for
        the others. The closed-form kinds are always exact.
      cull: the broad phase's policy (:data:`ngik_jax.broadphase.POLICIES`):
        which GJK kinds the contact range culls; the others are exact.

    Returns:
      (npair, *batch) signed distances (m), in declared order.
    """
    if not table.kinds:
        return jnp.full((table.npair,) + pos[0].shape[1:], max_dist, pos[0].dtype)

    def cst(c):  # a host constant (n,) shaped to broadcast against (n, *batch)
        c = np.asarray(c)
        return c.reshape(c.shape + (1,) * nb)

    def segment(ids, half):  # start points and directions of the core segments
        z = tuple(take(c, ids) * half for c in zax)
        c = tuple(take(c, ids) for c in pos)
        return tuple(c[i] - z[i] for i in range(3)), tuple(2.0 * z[i] for i in range(3))

    # GJK kinds: one loop per iteration count (the polytope pairs need fewer), the culled ones apart
    gjk_out = {}
    culled = set(culled_kinds(table, cull)) if contact_range is not None else set()
    for iters in sorted({g["iters"] for k, g in table.kinds.items() if k.startswith("gjk_")}):
        for cut in (False, True):
            names = [
                k
                for k, g in table.kinds.items()
                if k.startswith("gjk_") and g["iters"] == iters and (k in culled) == cut
            ]
            if names:
                groups = [table.kinds[k] for k in names]
                gjk_out.update(zip(names, _gjk_kinds(groups, pos, axes, take, cst, nb, contact_range if cut else None)))
    parts = []
    for kind, g in table.kinds.items():
        if kind in _KINDS:
            pa, da = segment(g["ga"], cst(g["half_a"]))
            rad_a = cst(g["rad_a"])
        if kind == "seg_seg":
            pb, db = segment(g["gb"], cst(g["half_b"]))
            a, e = cst((2.0 * g["half_a"]) ** 2), cst((2.0 * g["half_b"]) ** 2)
            d = _seg_seg(pa, da, a, pb, db, e) - (rad_a + cst(g["rad_b"]))
        elif kind == "seg_box":
            gb = g["gb"]
            cb = tuple(take(c, gb) for c in pos)
            box_axes = [[take(axes(j, i), gb) for j in range(3)] for i in range(3)]  # box_axes[i]: box axis i
            r = _sub(pa, cb)
            pl = tuple(_dot(box_axes[i], r) for i in range(3))
            dl = tuple(_dot(box_axes[i], da) for i in range(3))
            d = _seg_box_sdf(pl, dl, tuple(cst(g["box_b"][:, i]) for i in range(3))) - rad_a
        elif kind == "seg_plane":  # the plane's normal is its local z axis
            gb = g["gb"]
            n = tuple(take(c, gb) for c in zax)
            h0 = _dot(_sub(pa, tuple(take(c, gb) for c in pos)), n)
            d = h0 + jnp.minimum(_dot(da, n), 0.0) - rad_a
        elif kind.startswith("plane_"):
            d = _plane_convex(g, pos, zax, axes, take, cst, nb)
        elif kind in _ELL_KINDS:
            d = _ellipsoid_kind(kind, g, pos, zax, axes, take, cst)
        else:
            d = gjk_out[kind]
        parts.append(jnp.minimum(d, max_dist))
    out = jnp.concatenate(parts) if len(parts) > 1 else parts[0]
    return out if table.perm is None else out[table.perm]


def pair_distances(table: PairTable, geom_pos, geom_rot, max_dist: float = 1.0, contact_range=None, cull: str = "all"):
    """Signed distances of the declared pairs for one posture.

    Args:
      table: from :func:`build_pair_table`.
      geom_pos: (ngeom, 3) geom positions (m).
      geom_rot: (ngeom, 3, 3) geom rotation matrices (columns: the geom's axes).
      max_dist: distances are clipped above at this value (m).
      contact_range, cull: see :func:`distances`.

    Returns:
      (npair,) signed distances (m, negative: penetration), in declared order.
    """
    dtype = geom_pos.dtype
    # Under vmap, a gather with constant indices puts the batch axis last and
    # XLA then reads the gathered arrays transposed, which defeats
    # vectorization (seg_box ran 2.4x slower on the CPU). Indices that depend
    # on the posture (``+ zero``, always 0: XLA converts NaN * 0 to 0) make
    # vmap emit batched gathers, laid out batch-major. Each gather gets a zero
    # of its own so that XLA does not share (and materialize) one big index
    # array between them but fuses each index computation into its gather
    # (measured: 15 % faster on a 2-core CPU, 45 % on an H100, for the whole
    # posture evaluation). The tree kinematics path does not come here: it
    # calls :func:`distances` batch-last (see ``ngik_jax.treefk``).
    flat = geom_pos.reshape(-1)
    counter = itertools.count()

    def take(x, ids):
        zero = (flat[next(counter) % flat.shape[0]] * 0.0).astype(jnp.int32)
        return x[ids + zero]

    pos = tuple(geom_pos[:, i] for i in range(3))
    zax = tuple(geom_rot[:, i, 2] for i in range(3))
    return distances(table, pos, zax, lambda i, j: geom_rot[:, i, j], take, max_dist, 0, contact_range, cull).astype(
        dtype
    )
