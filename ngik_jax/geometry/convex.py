"""Distances between convex shapes: support functions and a fixed-iteration GJK.

The contact pairs whose geoms have no short closed-form distance (boxes
against boxes, cylinders, ellipsoids, convex meshes, and spheres and capsules
against cylinders and meshes) go through the Gilbert-Johnson-Keerthi distance
algorithm on the shapes' *support functions* (the point of a shape farthest
along a direction). It runs a fixed number of iterations, so it batches under
``jax.vmap`` and inside the tree kinematics' batch-last layout like every
other pair kind (:mod:`ngik_jax.contacts`): every array is ``(n_pairs,
*batch)``, vectors are tuples of three such arrays, and host constants are
``(n_pairs,)`` arrays shaped to broadcast by the caller (``cst``). Spheres,
capsules and ellipsoids against ellipsoids have specialised iterations of
their own (:func:`point_ellipsoid`, :func:`segment_ellipsoid`,
:func:`ellipsoid_ellipsoid`, at the end of this module), unrolled and
quadratically convergent: the GJK loop costs some 50 times more per pair on
the CPU.

Shapes (in the geom's own frame, MuJoCo's sizes):

* ``point``: a sphere's centre (its radius is added back by the caller);
* ``segment``: a capsule's core, ``z`` in ``[-h, h]`` (radius added back);
* ``box``: half sizes ``(bx, by, bz)``;
* ``cylinder``: radius ``r``, half height ``h`` along ``z``;
* ``ellipsoid``: semi-axes ``(a, b, c)``;
* ``mesh``: a convex mesh, by the vertices of its convex hull -- what MuJoCo
  collides (non-convex meshes are replaced by their hulls, there as here);
  its support compares only the candidates of the direction's cell in a cube
  map of the hull's normal cones (:func:`support_cells`), exactly.

GJK keeps a simplex of at most three points of the Minkowski difference
``D = A - B`` and its point ``v`` closest to the origin; each iteration adds
the support point ``w`` of ``D`` along ``-v`` and keeps the face of the
tetrahedron through ``w`` closest to the origin (closest points on triangles
in closed form, branch-free). When ``v . v - v . w`` (a bound on the error of
``|v|``) falls below a relative tolerance the pair stops changing; when the
tetrahedron holds the origin the shapes overlap. The result is ``|v|`` when
they are apart (differentiable there: the simplex's points are smooth in the
poses between combinatorial changes), and when they overlap the best lower
bound ``max_k v_k . w_k / |v_k|``, which is negative: its sign is right, its
magnitude bounds the penetration depth from above.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import broadphase

__all__ = [
    "MESH_NARROW",
    "MESH_REDUCE",
    "MESH_WIDE_CAPACITY",
    "SHAPES",
    "closest_on_triangle",
    "ellipsoid_ellipsoid",
    "gjk",
    "gjk_done",
    "gjk_iterate",
    "gjk_result",
    "gjk_start",
    "hull_vertices",
    "point_ellipsoid",
    "segment_ellipsoid",
    "support",
    "support_cells",
]

SHAPES = ("point", "segment", "box", "cylinder", "ellipsoid", "mesh")
"""Shape kinds, in the order used to put a pair's simpler shape first."""


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _sub(u, v):
    return (u[0] - v[0], u[1] - v[1], u[2] - v[2])


def _sgn(x):
    return jnp.where(x >= 0.0, 1.0, -1.0).astype(x.dtype)


def _where3(c, u, v):
    return tuple(jnp.where(c, a, b) for a, b in zip(u, v))


def support(shape: str, p: dict, u, cst, nb: int):
    """A shape's support point along direction ``u`` (local frame; ``u`` need not be unit).

    Args:
      shape: one of :data:`SHAPES`.
      p: the shape's host constants: ``h`` (segment, cylinder), ``size`` ((n, 3):
        box half sizes, ellipsoid semi-axes), ``r`` (cylinder), ``verts`` (mesh:
        three (n, V) arrays, the hull vertices, padded by repetition) and,
        optionally, the mesh's cube-map table of support candidates
        (:func:`support_cells`): ``cells`` (``(n_side, width)``), ``table``
        (three flat arrays of the candidates' coordinates, ``width`` per
        cell, ``6 n_side^2`` cells per mesh) and ``base`` ((n,) int32: each
        pair's mesh's first row in it). With the table only a cell's
        candidates are compared (some 50 on dm_control's Jaco arm, against
        its 130 to 230 hull vertices), without it every hull vertex.
      u: the direction, three arrays (n, *batch).
      cst: shapes an (n,) host constant to broadcast against (n, *batch).
      nb: the number of batch axes.

    Returns:
      The support point, three arrays (n, *batch).
    """
    zero = jnp.zeros_like(u[0])
    if shape == "point":
        return (zero, zero, zero)
    if shape == "segment":
        return (zero, zero, cst(p["h"]) * _sgn(u[2]))
    if shape == "box":
        return tuple(cst(p["size"][:, i]) * _sgn(u[i]) for i in range(3))
    if shape == "cylinder":
        rho2 = u[0] * u[0] + u[1] * u[1]
        ok = rho2 > 1e-24
        s = cst(p["r"]) / jnp.sqrt(jnp.where(ok, rho2, 1.0))
        s = jnp.where(ok, s, 0.0)
        return (s * u[0], s * u[1], cst(p["h"]) * _sgn(u[2]))
    if shape == "ellipsoid":
        a2 = [cst(p["size"][:, i] ** 2) for i in range(3)]
        q = [a2[i] * u[i] for i in range(3)]
        n2 = q[0] * u[0] + q[1] * u[1] + q[2] * u[2]
        ok = n2 > 1e-30
        inv = jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)
        return tuple(qi * inv for qi in q)
    if shape == "mesh":
        if "cells" in p:
            return _mesh_support_cells(p, u, nb)
        # the vertex with the largest u . v (the first of ties), read back by its index
        vs = [c.reshape(c.shape + (1,) * nb) for c in p["verts"]]  # (n, V, 1, ...)
        ue = [x[:, None] for x in u]  # (n, 1, *batch)
        dots = vs[0] * ue[0] + vs[1] * ue[1] + vs[2] * ue[2]
        n, nv = p["verts"][0].shape
        row = np.arange(n, dtype=np.int32) * nv
        idx = jnp.argmax(dots, axis=1).astype(jnp.int32) + row.reshape(row.shape + (1,) * nb)
        return tuple(jnp.asarray(c.reshape(-1)).at[idx].get(mode="promise_in_bounds") for c in p["verts"])
    raise ValueError(f"unknown shape {shape!r}")


def _cube_cell(u, n_side: int):
    """The cube-map cell of direction ``u``: ``(face * n + i) * n + j`` (int32 arrays).

    The face is the axis of ``u``'s largest component and its sign (``2 k`` for
    +k, ``2 k + 1`` for -k); ``(s, t)`` in ``[-1, 1]^2`` are the two other
    components (in increasing axis order) over that largest one, and ``(i, j)``
    their cells in an ``n x n`` grid. The zero vector gets a cell of the +x
    face (every point of a shape is a support point along it).
    """
    ax = [jnp.abs(x) for x in u]
    k0 = (ax[0] >= ax[1]) & (ax[0] >= ax[2])
    k1 = ~k0 & (ax[1] >= ax[2])
    big = jnp.where(k0, ax[0], jnp.where(k1, ax[1], ax[2]))
    neg = jnp.where(k0, u[0], jnp.where(k1, u[1], u[2])) < 0.0
    inv = 1.0 / jnp.where(big > 0.0, big, 1.0)
    s = jnp.where(k0, u[1], u[0]) * inv
    t = jnp.where(k0 | k1, u[2], u[1]) * inv
    half = 0.5 * n_side
    i = jnp.clip(jnp.floor((s + 1.0) * half), 0, n_side - 1).astype(jnp.int32)
    j = jnp.clip(jnp.floor((t + 1.0) * half), 0, n_side - 1).astype(jnp.int32)
    face = 2 * jnp.where(k0, 0, jnp.where(k1, 1, 2)) + neg.astype(jnp.int32)
    return (face * n_side + i) * n_side + j


MESH_REDUCE = {"cpu": "leading"}
"""How a mesh's support picks the best of its cell's candidates, by JAX platform: ``"leading"``
gathers them onto a leading axis and reduces elementwise across the lanes (max, then the first
within rounding of it), ``"trailing"`` (where unlisted) takes an ``argmax`` over a trailing
candidate axis. Both give the support exactly (``tests/test_contacts.py`` checks each against
every hull vertex). On the 2-core CPU the leading form ran the
whole full cost 16 % (ALOHA) to 24 % (Jaco) faster: XLA:CPU runs a trailing argmax lane by lane.
On one H200 the trailing form ran the ALOHA's full cost at batch 3000 at 1.15e6 postures/s,
the leading one at 0.97e6 and 0.80e6 in two other calls on the same kind of machine (a
reduction and then a second pass over the candidates, where the GPU fuses one ``argmax``;
``benchmarks/results/aloha_gpu_ab_405cde3.txt``)."""


MESH_NARROW = {"cpu": 16}
"""Candidates every lane of a mesh's support compares, by JAX platform (unlisted: all of a cell's).

A mesh's table pads every cell to its widest (on the ALOHA's shoulder 71 candidates, where the
mean cell holds 11: a near-flat patch's vertices all touch one cell). With a narrow width ``w``,
every lane compares its cell's first ``w`` candidates; the lanes whose cell holds more are
gathered into a buffer of :data:`MESH_WIDE_CAPACITY` of the lanes (in as many passes as they
need, so never dropped) and compare all of theirs. The support is the same point either way (a
cell's padding repeats its first candidate, which the first-of-ties rule already picks first)."""

MESH_WIDE_CAPACITY = 1 / 8
"""The buffer of the lanes whose cell is wider than :data:`MESH_NARROW`, as a fraction of the lanes."""


def _best_candidate(table, vmax: float, start, u, width: int, mode: str):
    """The table index of the best of the ``width`` candidates from ``start`` along ``u`` (ties: the first);
    ``vmax`` is the table's largest coordinate magnitude."""
    if mode == "trailing":
        idx = start[:, None] + jnp.arange(width, dtype=jnp.int32).reshape((1, width) + (1,) * (start.ndim - 1))
        vs = [c.at[idx].get(mode="promise_in_bounds") for c in table]  # (n, C, *batch)
        dots = vs[0] * u[0][:, None] + vs[1] * u[1][:, None] + vs[2] * u[2][:, None]
        k = jnp.argmax(dots, axis=1).astype(jnp.int32)[:, None]
        return jnp.take_along_axis(idx, k, axis=1)[:, 0]
    ar = jnp.arange(width, dtype=jnp.int32).reshape((width,) + (1,) * start.ndim)
    vs = [c.at[start[None] + ar].get(mode="promise_in_bounds") for c in table]  # (C, n, *batch)
    dots = vs[0] * u[0][None] + vs[1] * u[1][None] + vs[2] * u[2][None]
    top = jnp.max(dots, axis=0)
    # the first candidate within rounding of the max (XLA may compute ``dots`` twice, in two
    # fusions that round differently): off the support by at most 3e-7 |u|_1 max|v|
    tol = (3e-7 * vmax) * (jnp.abs(u[0]) + jnp.abs(u[1]) + jnp.abs(u[2]))
    first = jnp.min(jnp.where(dots >= (top - tol)[None], ar, width), axis=0)
    return start + jnp.minimum(first, width - 1)


def _mesh_support_cells(p: dict, u, nb: int):
    """A mesh's support point from its cube-map table (see :func:`support_cells`).

    The direction's cell gives the start of its row of candidates in the
    table; the candidates are gathered and the best picked in the platform's
    way (:data:`MESH_REDUCE`): onto a leading axis, so that their largest
    ``u . v`` and the first candidate reaching it are plain reductions over
    that axis, elementwise across the lanes, or onto a trailing axis reduced by
    one ``argmax``. Where the platform has a narrow width (:data:`MESH_NARROW`)
    and the table is wider, every lane compares that many and only the lanes
    whose cell holds more compare all of theirs (compacted). The winner's point
    is read back by its index.
    """
    n_side, width = p["cells"]
    cell = _cube_cell(u, n_side)
    base = p["base"].reshape(p["base"].shape + (1,) * nb)
    start = base + cell * width
    table = [jnp.asarray(c) for c in p["table"]]
    vmax = float(max(np.abs(np.asarray(c)).max() for c in p["table"]))
    platform = jax.default_backend()
    mode = MESH_REDUCE.get(platform, "trailing")
    narrow = MESH_NARROW.get(platform)
    if narrow is None or narrow >= width or "count" not in p:
        best = _best_candidate(table, vmax, start, u, width, mode)
        return tuple(c.at[best].get(mode="promise_in_bounds") for c in table)
    best = _best_candidate(table, vmax, start, u, narrow, mode)
    shape = best.shape
    flat_start = start.reshape(-1)
    flat_u = [jnp.broadcast_to(x, shape).reshape(-1) for x in u]
    wide = jnp.asarray(p["count"]).at[flat_start // width].get(mode="promise_in_bounds") > narrow
    n = int(flat_start.shape[0])

    def more(lanes, best):
        safe = jnp.minimum(lanes, n - 1)
        got = _best_candidate(table, vmax, flat_start[safe], [x[safe] for x in flat_u], width, mode)
        return best.at[lanes].set(got, mode="drop", unique_indices=True)

    best = broadphase.for_lanes(wide, broadphase.capacity(n, MESH_WIDE_CAPACITY), more, best.reshape(-1))
    return tuple(c.at[best.reshape(shape)].get(mode="promise_in_bounds") for c in table)


def _clip_polygon(poly, a, b, c, tol):
    """The part of a convex polygon (list of (s, t)) where ``a + b s + c t >= -tol``."""
    out = []
    for k in range(len(poly)):
        p, q = poly[k], poly[(k + 1) % len(poly)]
        fp, fq = a + b * p[0] + c * p[1], a + b * q[0] + c * q[1]
        if fp >= -tol:
            out.append(p)
        if (fp >= -tol) != (fq >= -tol):
            x = (-tol - fp) / (fq - fp)
            out.append((p[0] + x * (q[0] - p[0]), p[1] + x * (q[1] - p[1])))
    return out


def support_cells(verts: np.ndarray, n_side: int, margin: float = 1e-4) -> list[list[int]]:
    """A cube map of a convex polytope's support vertices: for each cell, every vertex that is the support there.

    The directions are split as :func:`_cube_cell` does (6 faces of ``n_side x
    n_side`` cells); a vertex ``v`` is the support along ``u`` exactly when
    ``u . (v - w) >= 0`` for its neighbours ``w`` on the hull, a convex cone
    (its normal cone). On each cube face that cone is a convex polygon in
    ``(s, t)``, clipped from the face's square by those half-planes; the
    vertex is listed in every cell its bounding box, grown by ``margin``,
    touches. Each list is thus a superset of the vertices that are the
    support somewhere in the cell (or within ``margin`` of it, which covers
    the rounding of the cell index), so the largest ``u . v`` over a cell's
    list is the support: exact, not an approximation.

    Args:
      verts: (V, 3) the points (their convex hull is the polytope).
      n_side: cells per face side.

    Returns:
      ``6 n_side^2`` lists of vertex indices, by cell.
    """
    from scipy.spatial import ConvexHull

    verts = np.asarray(verts, np.float64)
    hull = ConvexHull(verts)
    nbrs: dict[int, set] = {int(v): set() for v in hull.vertices}
    for tri in hull.simplices:
        for v in tri:
            nbrs[int(v)].update(int(w) for w in tri if w != v)
    cells: list[set] = [set() for _ in range(6 * n_side * n_side)]
    square = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
    for v, ws in nbrs.items():
        D = verts[v] - verts[sorted(ws)]
        tol = 1e-9 * np.linalg.norm(D, axis=1)
        for k in range(3):
            a_, b_ = [x for x in range(3) if x != k]
            for neg, sg in enumerate((1.0, -1.0)):
                poly = square
                for d, e in zip(D, tol):
                    poly = _clip_polygon(poly, sg * d[k], d[a_], d[b_], e)
                    if not poly:
                        break
                if not poly:
                    continue
                P = np.asarray(poly)
                lo = np.clip(np.floor((P.min(0) - margin + 1.0) * n_side / 2), 0, n_side - 1).astype(int)
                hi = np.clip(np.floor((P.max(0) + margin + 1.0) * n_side / 2), 0, n_side - 1).astype(int)
                f = 2 * k + neg
                for i in range(lo[0], hi[0] + 1):
                    for j in range(lo[1], hi[1] + 1):
                        cells[(f * n_side + i) * n_side + j].add(v)
    return [sorted(c) for c in cells]


def _closest_on_segment(a, b):
    """The point of segment ``ab`` closest to the origin, its squared norm and its parameter."""
    ab = _sub(b, a)
    den = _dot(ab, ab)
    ok = den > 1e-30
    t = jnp.clip(jnp.where(ok, -_dot(a, ab) / jnp.where(ok, den, 1.0), 0.0), 0.0, 1.0)
    p = tuple(a[i] + t * ab[i] for i in range(3))
    return p, _dot(p, p), t


def closest_on_triangle(a, b, c):
    """The point of triangle ``abc`` closest to the origin, and its barycentric coordinates.

    Branch-free: the origin's projection on the triangle's plane when it falls
    inside the triangle, else the closest of the three edges' closest points.
    Degenerate (flat) triangles, whose plane is rounding noise, use the edges only.

    Returns:
      ``(p, (la, lb, lc))`` with ``p = la a + lb b + lc c``.
    """
    ab, ac = _sub(b, a), _sub(c, a)
    n = _cross(ab, ac)
    area2 = _dot(n, n)
    flat = area2 <= 1e-8 * _dot(ab, ab) * _dot(ac, ac)
    inv = jnp.where(flat, 0.0, 1.0 / jnp.where(flat, 1.0, area2))
    k = _dot(n, a) * inv
    p_face = tuple(n[i] * k for i in range(3))  # the origin's projection on the plane
    ap = _sub(p_face, a)
    u = _dot(_cross(ap, ac), n) * inv  # barycentric coordinates of the projection
    w = _dot(_cross(ab, ap), n) * inv
    in_face = ~flat & (u >= 0.0) & (w >= 0.0) & (u + w <= 1.0)
    zero = jnp.zeros_like(u)
    p, d, t = _closest_on_segment(a, b)
    lam = (1.0 - t, t, zero)
    q, dq, t = _closest_on_segment(b, c)
    closer = dq < d
    p, d, lam = _where3(closer, q, p), jnp.where(closer, dq, d), _where3(closer, (zero, 1.0 - t, t), lam)
    q, dq, t = _closest_on_segment(c, a)
    closer = dq < d
    p, lam = _where3(closer, q, p), _where3(closer, (t, zero, 1.0 - t), lam)
    return _where3(in_face, p_face, p), _where3(in_face, (1.0 - u - w, u, w), lam)


def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def _origin_in_tetrahedron(a, b, c, d):
    """True where the tetrahedron ``abcd`` holds the origin (False where it is flat).

    The four signed volumes with the origin in place of one vertex all have
    the sign of the tetrahedron's own volume.
    """
    ab, ac, ad = _sub(b, a), _sub(c, a), _sub(d, a)
    na = tuple(-x for x in a)
    vol = _dot(ab, _cross(ac, ad))
    s0 = _dot(b, _cross(c, d))  # (o, b, c, d)
    s1 = _dot(na, _cross(ac, ad))  # (a, o, c, d)
    s2 = _dot(ab, _cross(na, ad))  # (a, b, o, d)
    s3 = _dot(ab, _cross(ac, na))  # (a, b, c, o)
    inside = (s0 * vol >= 0.0) & (s1 * vol >= 0.0) & (s2 * vol >= 0.0) & (s3 * vol >= 0.0)
    # degenerate (flat) tetrahedra say nothing: their volume is rounding noise,
    # which depends on how XLA fuses (and contracts into FMAs) the arithmetic
    scale2 = _dot(ab, ab) * _dot(ac, ac) * _dot(ad, ad)
    return inside & (vol * vol > 1e-10 * scale2)


def gjk(support_a, support_b, data, d0, iters: int, rel_tol: float = 1e-5):
    """Signed distance between convex shapes A and B by GJK on their support functions.

    Args:
      support_a: ``support_a(data, u) -> point`` (three arrays), in the frame
        GJK works in.
      support_b: ``support_b(data, u) -> (point, local)``: B's support point in
        that frame and the same point in B's own frame (tracked to give B's
        witness point).
      data: a pytree of the arrays the support functions read (the poses):
        it is carried through the loop (a loop body that closes over batched
        arrays under ``jax.vmap`` gave wrong results with jax 0.10).
      d0: an initial direction (three arrays), e.g. from B's centre to A's.
      iters: the fixed number of iterations.
      rel_tol: a pair stops when ``v.v - v.w <= rel_tol * v.v`` or when ``|v|``
        is within ``rel_tol * |v|`` of the best lower bound (relative error of
        the distance: about ``rel_tol / 2``).

    Returns:
      ``(dist, gap, v, b_local)``: the distance (negative where the shapes
      overlap, see the module docstring), ``v.v - v.w`` at the last iteration
      (a bound on the error of ``dist^2``; 0 where overlapping), the closest
      point ``v`` of ``A - B`` and B's witness point in B's frame (``v`` is
      A's witness point less B's).
    """

    return gjk_result(gjk_iterate(support_a, support_b, gjk_start(support_a, support_b, data, d0), iters, rel_tol))


def _support_difference(support_a, support_b):
    def sup_d(data, u):  # support of D = A - B along u, and B's local point
        sa = support_a(data, u)
        sb, local = support_b(data, tuple(-x for x in u))
        return _sub(sa, sb), local

    return sup_d


def gjk_start(support_a, support_b, data, d0):
    """GJK's state before its first iteration (see :func:`gjk`): a pytree of arrays, ``data`` its last entry."""
    v, b0 = _support_difference(support_a, support_b)(data, d0)
    inside = _dot(v, v) < 1e-30
    one, zero = jnp.ones_like(v[0]), jnp.zeros_like(v[0])
    return ((v, v, v), (b0, b0, b0), (one, zero, zero), v, jnp.full_like(v[0], -jnp.inf), inside, inside, zero, data)


def gjk_done(state):
    """Where GJK has stopped changing (converged, or the shapes overlap): later iterations leave those lanes as they are."""
    return state[6]


def gjk_iterate(support_a, support_b, state, iters: int, rel_tol: float = 1e-5):
    """``iters`` more GJK iterations from ``state`` (:func:`gjk_start`, or an earlier call's result)."""
    sup_d = _support_difference(support_a, support_b)

    def step(_, state):
        (W1, W2, W3), (B1, B2, B3), lam, v, best_lb, inside, done, gap, data = state
        w, bw = sup_d(data, tuple(-x for x in v))
        vv, vw = _dot(v, v), _dot(v, w)
        nv = jnp.sqrt(jnp.where(vv > 1e-30, vv, 1.0))
        best_lb = jnp.where(done, best_lb, jnp.maximum(best_lb, vw / nv))
        gap = jnp.where(done, gap, vv - vw)
        # converged: |v| is within the tolerance of the certified lower bound
        # (float32 rounding keeps ``v.v - v.w`` from ever reaching 0)
        conv = ((vv - vw) <= rel_tol * vv + 1e-12) | (nv - best_lb <= rel_tol * nv + 1e-7)
        # the faces of the tetrahedron through w, and the one closest to the origin
        faces = (((W1, B1), (W2, B2)), ((W2, B2), (W3, B3)), ((W3, B3), (W1, B1)))
        best = None
        for (X, BX), (Y, BY) in faces:
            p, lm = closest_on_triangle(w, X, Y)
            d2 = _dot(p, p)
            if best is None:
                best = (p, d2, lm, X, Y, BX, BY)
                continue
            closer = d2 < best[1]
            best = (
                _where3(closer, p, best[0]),
                jnp.minimum(d2, best[1]),
                _where3(closer, lm, best[2]),
                *(_where3(closer, new, old) for new, old in zip((X, Y, BX, BY), best[3:])),
            )
        best_p, best_d2, best_lam, X, Y, BX, BY = best
        enclosed = _origin_in_tetrahedron(w, W1, W2, W3) | (best_d2 < 1e-30)
        # a point closer than the lower bound is rounding noise (a near-flat face): stop there
        lb = jnp.maximum(best_lb, 0.0)
        noise = ~enclosed & (best_d2 < lb * lb * (1.0 - 1e-4) - 1e-12)
        stop = done | conv | noise
        inside = inside | (~stop & enclosed)
        keep = stop | enclosed

        def upd(new, old):
            return _where3(keep, old, new)

        W = (upd(w, W1), upd(X, W2), upd(Y, W3))
        B = (upd(bw, B1), upd(BX, B2), upd(BY, B3))
        return W, B, upd(best_lam, lam), upd(best_p, v), best_lb, inside, stop | enclosed, gap, data

    # a loop (not unrolled): XLA compiles the body once
    return jax.lax.fori_loop(0, iters, step, state)


def gjk_result(state):
    """``(dist, gap, v, b_local)`` of a GJK state (see :func:`gjk`)."""
    _, (B1, B2, B3), lam, v, best_lb, inside, _, gap, _ = state
    b_local = tuple(lam[0] * B1[i] + lam[1] * B2[i] + lam[2] * B3[i] for i in range(3))
    vv = _dot(v, v)
    dist = jnp.sqrt(jnp.where(vv > 1e-30, vv, 1.0)) * (vv > 1e-30)
    out = jnp.where(inside, jnp.minimum(best_lb, 0.0), dist)
    return out.astype(v[0].dtype), jnp.where(inside, 0.0, gap), v, b_local


def hull_vertices(m, g: int) -> np.ndarray:
    """(V, 3) the vertices of a mesh geom's convex hull, in the geom's frame.

    MuJoCo's own hull (``mesh_graph``) when the model has it, else scipy's.
    """
    mid = int(m.geom_dataid[g])
    adr, num = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
    verts = np.asarray(m.mesh_vert[adr : adr + num], np.float64)
    gadr = int(m.mesh_graphadr[mid])
    if gadr >= 0:
        nv = int(m.mesh_graph[gadr])
        ids = np.asarray(m.mesh_graph[gadr + 2 + nv : gadr + 2 + 2 * nv], dtype=int)
        return verts[ids]
    from scipy.spatial import ConvexHull

    return verts[ConvexHull(verts).vertices]


# ------------------------------------------------------- ellipsoids in closed-form iterations
# Sphere, capsule and ellipsoid against an ellipsoid (most of the GJK pairs of
# humanoid models) have short specialised iterations, unrolled (no loop: XLA
# fuses them with the rest of the pass), each converging quadratically.


def _lagrange(p, a2, lam, iters: int):
    """The point of an axis-aligned ellipsoid (or ellipse) closest to ``p``.

    The closest point is ``x_i = a_i^2 p_i / (a_i^2 + lam)`` where
    ``s(lam)^2 = sum_i (a_i p_i / (a_i^2 + lam))^2 = 1``. ``1 / s`` is concave
    and increasing in ``lam`` (a power mean of the ``a_i^2 + lam``) and nearly
    linear, so Newton on ``1 / s - 1`` from a ``lam`` left of the root climbs
    to it monotonically and fast; from the right (a point inside) it steps
    left of it first. The result is scaled radially onto the surface.

    Args:
      p: the point, k arrays (k = 2 or 3).
      a2: the squared semi-axes, k arrays broadcasting against ``p``.
      lam: the start, left of the root where the point is outside.
      iters: Newton steps.

    Returns:
      The closest point (on the surface), k arrays.
    """
    w = [ai * pi * pi for ai, pi in zip(a2, p)]
    lo = -a2[0]
    for ai in a2[1:]:
        lo = jnp.maximum(lo, -ai)
    lo = lo * (1.0 - 1e-3)
    for _ in range(iters):
        inv = [1.0 / (ai + lam) for ai in a2]
        s2 = sum(wi * v * v for wi, v in zip(w, inv))
        t3 = sum(wi * v * v * v for wi, v in zip(w, inv))
        ok = t3 > 1e-30
        step = jnp.where(ok, s2 * (jnp.sqrt(s2) - 1.0) / jnp.where(ok, t3, 1.0), 0.0)
        lam = jnp.maximum(lam + step, lo)
    x = [ai * pi / (ai + lam) for ai, pi in zip(a2, p)]
    m2 = sum(xi * xi / ai for xi, ai in zip(x, a2))
    k = jnp.where(m2 > 1e-30, 1.0 / jnp.sqrt(jnp.where(m2 > 1e-30, m2, 1.0)), 1.0)
    return [xi * k for xi in x]


def _lagrange_start(p, a_min, a_max):
    """A start left of the Lagrange root for a point outside: ``a_min (|p| - a_max)``, at least 0."""
    return jnp.maximum(a_min * (jnp.sqrt(sum(x * x for x in p)) - a_max), 0.0)


def point_ellipsoid(p, a, iters: int = 6):
    """Signed distance from points to an axis-aligned ellipsoid (its own frame).

    Args:
      p: the points, three arrays.
      a: the semi-axes, three arrays broadcasting against them.

    Returns:
      ``(dist, x, n)``: the signed distance (negative inside: the distance to
      the nearest surface point, up to the iteration's tolerance), the nearest
      surface point and the surface's outward unit normal there.
    """
    a2 = [ai * ai for ai in a]
    inside = sum(pi * pi / ai for pi, ai in zip(p, a2)) < 1.0
    a_min = jnp.minimum(jnp.minimum(a[0], a[1]), a[2])
    a_max = jnp.maximum(jnp.maximum(a[0], a[1]), a[2])
    lam0 = jnp.where(inside, 0.0, _lagrange_start(p, a_min, a_max))
    x = _lagrange(p, a2, lam0, iters)
    d = tuple(pi - xi for pi, xi in zip(p, x))
    dd = _dot(d, d)
    dist = jnp.sqrt(jnp.where(dd > 1e-30, dd, 1.0)) * (dd > 1e-30)
    g = [xi / ai for xi, ai in zip(x, a2)]  # the surface's normal direction
    gn = jnp.sqrt(jnp.maximum(sum(gi * gi for gi in g), 1e-30))
    return jnp.where(inside, -dist, dist), tuple(x), tuple(gi / gn for gi in g)


def _tangent_basis(u):
    """Two unit vectors completing the unit vector ``u`` to an orthonormal basis (Duff et al. 2017)."""
    s = jnp.where(u[2] >= 0.0, 1.0, -1.0).astype(u[2].dtype)
    a = -1.0 / (s + u[2])
    b = u[0] * u[1] * a
    return (1.0 + s * u[0] * u[0] * a, s * b, -s * u[0]), (b, s + u[1] * u[1] * a, -u[1])


def segment_ellipsoid(p0, dv, a, iters: int = 6, line_iters: int = 5):
    """Signed distance from segments ``p0 + t dv`` (t in [0, 1]) to an axis-aligned ellipsoid.

    The distance along the segment is convex in ``t``; its minimiser is found
    as the line's closest point, clipped to the segment (where the line misses
    the ellipsoid) or as the point deepest in the ellipsoid's own metric
    (where it hits it); the distance is then the point-ellipsoid distance
    there (so errors in ``t`` enter only to second order). The line's closest
    point: seen along the segment, the ellipsoid is an ellipse (its 2 x 2
    shape matrix ``E^T diag(a^2) E`` over a basis ``E`` of the plane normal to
    the segment) and the line a point; the closest point of that ellipse (on
    its principal axes, :func:`_lagrange`) gives the normal ``n``, the
    ellipsoid's support point along ``n`` is its witness, and ``t`` is that
    point's foot on the line.

    Args:
      p0, dv: start points and directions, three arrays each (``dv`` not zero).
      a: the semi-axes, three arrays.

    Returns:
      ``(dist, x, n, t)``: as :func:`point_ellipsoid`, and the segment's
      parameter of its witness point.
    """
    q0 = [pi / ai for pi, ai in zip(p0, a)]
    qd = [di / ai for di, ai in zip(dv, a)]
    qq = sum(x * x for x in qd)
    t_line = -sum(x * y for x, y in zip(q0, qd)) / jnp.maximum(qq, 1e-30)
    m_line = sum((x + t_line * y) ** 2 for x, y in zip(q0, qd))
    hits = m_line < 1.0
    # the ellipsoid seen along the segment
    dd = _dot(dv, dv)
    inv_len = 1.0 / jnp.sqrt(jnp.maximum(dd, 1e-30))
    u = tuple(x * inv_len for x in dv)
    e1, e2 = _tangent_basis(u)
    a2 = [ai * ai for ai in a]
    al = sum(a2[k] * e1[k] * e1[k] for k in range(3))
    be = sum(a2[k] * e1[k] * e2[k] for k in range(3))
    ga = sum(a2[k] * e2[k] * e2[k] for k in range(3))
    mean, dif = 0.5 * (al + ga), 0.5 * (al - ga)
    rad = jnp.sqrt(dif * dif + be * be)
    l1, l2 = mean + rad, jnp.maximum(mean - rad, 1e-30)
    v1 = (jnp.where(dif >= 0.0, rad + dif, be), jnp.where(dif >= 0.0, be, rad - dif))
    nv = jnp.sqrt(v1[0] * v1[0] + v1[1] * v1[1])
    okv = nv > 1e-30 * l1 + 1e-30
    v1 = (jnp.where(okv, v1[0] / jnp.where(okv, nv, 1.0), 1.0), jnp.where(okv, v1[1] / jnp.where(okv, nv, 1.0), 0.0))
    v2 = (-v1[1], v1[0])
    q2 = (_dot(p0, e1), _dot(p0, e2))
    y = [q2[0] * v1[0] + q2[1] * v1[1], q2[0] * v2[0] + q2[1] * v2[1]]
    s1, s2 = jnp.sqrt(l1), jnp.sqrt(l2)
    xe = _lagrange(y, [l1, l2], _lagrange_start(y, s2, s1), line_iters)
    ne = (y[0] - xe[0], y[1] - xe[1])  # the ellipse's normal at its closest point, in its axes
    npl = (ne[0] * v1[0] + ne[1] * v2[0], ne[0] * v1[1] + ne[1] * v2[1])
    n3 = tuple(npl[0] * e1[k] + npl[1] * e2[k] for k in range(3))
    an = jnp.sqrt(sum(a2[k] * n3[k] * n3[k] for k in range(3)))
    ok = an > 1e-12 * s1
    sup = tuple(a2[k] * n3[k] / jnp.where(ok, an, 1.0) for k in range(3))
    t_sup = _dot(_sub(sup, p0), dv) / jnp.maximum(dd, 1e-30)
    t = jnp.clip(jnp.where(hits | ~ok, t_line, t_sup), 0.0, 1.0)
    p = tuple(p0[k] + t * dv[k] for k in range(3))
    dist, x, n = point_ellipsoid(p, a, iters)
    return dist, x, n, t


def ellipsoid_ellipsoid(a, b, Rr, cr, iters: int = 8):
    """Signed distance between ellipsoid A (semi-axes ``a``, at the origin, axis-aligned) and B.

    B has semi-axes ``b``, rotation ``Rr`` (its axes in A's frame) and
    centre ``cr``. The signed distance is ``-min_{|n| = 1} h(n)``, ``h(n) =
    |a n| + |b Rr^T n| - cr . n`` (the support function of ``A - B``),
    which holds both apart and overlapping; every ``n`` gives a lower bound,
    so the sign is right wherever they overlap. Newton on the sphere
    (Riemannian: the tangent Hessian of the 1-homogeneous ``h`` less ``h``
    times the identity, positive definite where ``h < 0``, i.e. where they are
    apart), from ``n`` along ``cr``, damped where it is not positive and with
    steps capped at one radian.

    Returns:
      ``(dist, n, b_local)``: the distance (the best bound met), the normal
      (from A towards B) and B's witness point in B's frame.
    """
    nrm = jnp.sqrt(jnp.maximum(_dot(cr, cr), 1e-30))
    n = tuple(c / nrm for c in cr)
    a2 = [ai * ai for ai in a]
    b2 = [bi * bi for bi in b]
    best = jnp.full_like(cr[0], -jnp.inf)
    best_n = n

    def evaluate(n):
        m = tuple(Rr[0][j] * n[0] + Rr[1][j] * n[1] + Rr[2][j] * n[2] for j in range(3))  # n in B's frame
        sa = jnp.sqrt(sum(a2[k] * n[k] * n[k] for k in range(3)))
        sb = jnp.sqrt(sum(b2[k] * m[k] * m[k] for k in range(3)))
        return m, sa, sb, sa + sb - _dot(cr, n)

    scale = a[0] + b[0]
    for _ in range(iters):
        m, sa, sb, h = evaluate(n)
        better = -h > best
        best, best_n = jnp.where(better, -h, best), _where3(better, n, best_n)
        e1, e2 = _tangent_basis(n)
        ga = tuple(a2[k] * n[k] / sa for k in range(3))  # gradient of |a n|
        gbl = tuple(b2[k] * m[k] / sb for k in range(3))  # gradient of |b m|, B's frame
        gb = tuple(Rr[k][0] * gbl[0] + Rr[k][1] * gbl[1] + Rr[k][2] * gbl[2] for k in range(3))
        G = tuple(ga[k] + gb[k] - cr[k] for k in range(3))
        E = (e1, e2)
        El = [tuple(Rr[0][j] * e[0] + Rr[1][j] * e[1] + Rr[2][j] * e[2] for j in range(3)) for e in E]
        g = [_dot(e, G) for e in E]

        def hess(i, j):
            ha = (sum(a2[k] * E[i][k] * E[j][k] for k in range(3)) - _dot(ga, E[i]) * _dot(ga, E[j])) / sa
            hb = (sum(b2[k] * El[i][k] * El[j][k] for k in range(3)) - _dot(gbl, El[i]) * _dot(gbl, El[j])) / sb
            return ha + hb

        k11, k12, k22 = hess(0, 0) - h, hess(0, 1), hess(1, 1) - h
        lmin = 0.5 * (k11 + k22) - jnp.sqrt(0.25 * (k11 - k22) ** 2 + k12 * k12)
        mu = jnp.maximum(1e-4 * scale - lmin, 0.0)
        k11, k22 = k11 + mu, k22 + mu
        det = k11 * k22 - k12 * k12
        d1 = -(k22 * g[0] - k12 * g[1]) / det
        d2 = -(k11 * g[1] - k12 * g[0]) / det
        ln = jnp.sqrt(d1 * d1 + d2 * d2)
        cap = jnp.where(ln > 1.0, 1.0 / jnp.maximum(ln, 1e-30), 1.0)
        n = tuple(n[k] + cap * (d1 * e1[k] + d2 * e2[k]) for k in range(3))
        inv = 1.0 / jnp.sqrt(_dot(n, n))
        n = tuple(x * inv for x in n)
    m, sa, sb, h = evaluate(n)
    better = -h > best
    best, n = jnp.where(better, -h, best), _where3(better, n, best_n)
    m = tuple(Rr[0][j] * n[0] + Rr[1][j] * n[1] + Rr[2][j] * n[2] for j in range(3))
    sb = jnp.sqrt(sum(b2[k] * m[k] * m[k] for k in range(3)))
    b_local = tuple(-b2[k] * m[k] / sb for k in range(3))  # B's support point along -n
    return best, n, b_local
