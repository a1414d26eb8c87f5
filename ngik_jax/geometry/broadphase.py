"""Broad phase of the contact distances: exact distances only where they matter.

Most declared pairs of a real robot are far apart in most postures (on a
16-motor ALOHA's meshes 3.1 % of random (posture, pair) distances are
under 5 cm), and a cost needs a pair's exact distance only near contact: the
collision term counts pairs under its margin, a barrier or clearance term
reads distances up to its width, and beyond that every term is flat. So the
distances of the expensive pair kinds (GJK on support functions) are computed
in two phases, in one mechanism for every geom type:

1. **Bound.** Every geom's core shape is enclosed in a *bounding sphere*
   (:func:`bounding_sphere`): one distance per (posture, pair) between the
   spheres' centres, placed in the world once per geom, is the first, cheapest
   bound (on the ALOHA at a range of 0 some 15 % of the lanes pass it). The
   lanes it keeps are bounded again, finer, in passes of
   :data:`SPHERE_CAPACITY` of the lanes (:func:`for_lanes`): the shape is
   also enclosed in a *bounding capsule*
   (:func:`bounding_capsule`, fitted once on the host: the shape itself for
   points and segments, the exact enclosing capsule of a cylinder or an
   ellipsoid, a fitted one around a box's corners or a mesh's hull) and an
   oriented *bounding box* (:func:`bounding_box`: a box is its own). The
   distance between two capsules (segment-segment distance less the radii)
   and the largest gap between the two boxes along their six face normals
   are both lower bounds on the shapes' distance; their maximum is the bound
   of every lane the spheres keep, at about a hundred flops. Capsules fit long
   links and cylinders, boxes the flat and wide parts (a gripper, a base):
   on the 16-motor ALOHA (meshes), at a range of 0 (penetration only),
   capsules alone kept 7.4 % of the (posture, pair) lanes of 500 random
   postures, capsules and boxes 1.2 % (0.6 % really penetrate).
2. **Narrow phase on the survivors.** Only the (posture, pair) lanes whose
   bound is under the *contact range* (the largest distance any term of the
   cost reads exactly) go through the exact narrow phase. They are compacted
   on the device into a buffer of fixed capacity (:data:`CAPACITY` of the
   lanes, :func:`capacity`), gathered with their pairs' constants, computed,
   and scattered back; when more lanes survive than the buffer holds the
   next chunk of survivors is computed, and so on (a ``while_loop``), so an
   overflow costs time, never exactness. The other lanes report their bound:
   at least the contact range, and never more than the true distance.

Within the contact range the distances are therefore exactly those of the
full narrow phase; beyond it they are lower bounds that are themselves beyond
the range, so every term that declares its range (and the hard terms'
feasibility) has the same value with and without the broad phase.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "CAPACITY",
    "POLICIES",
    "PACKED_ORDER",
    "PLATFORM_DEFAULT",
    "policy",
    "SPHERE_CAPACITY",
    "bounding_box",
    "bounding_capsule",
    "bounding_sphere",
    "capacity",
    "compute_where",
    "culls",
    "for_lanes",
    "append",
]

CAPACITY = 1 / 256
"""The narrow phase's buffer, as a fraction of the (posture, pair) lanes of a pair kind.

A batch runs as many passes of this many lanes as its survivors fill (none
when none survive); each GJK pair kind runs its own loop of passes
(:func:`ngik_jax.contacts.distances`). Measured on the 2-core CPU at batch
3000, full cost of a cost with no margin, when all kinds shared one loop
(as many passes as the fullest kind needed): 1/64 was the fastest of 1/8 to
1/256 on dm_control's Jaco arm (some 0.4 % of lanes survive) and on the
16-motor ALOHA (1.1 %). With a loop per kind, 1/256 against 1/64 in one
loop, in one run: Jaco 76 900 against 59 800 postures/s (1/128: 70 400),
the ALOHA 12 100 against 12 000 (a loaded machine)."""

SPHERE_CAPACITY = 1 / 16
"""The buffer of the bounding-capsule-and-box stage, as a fraction of a pair kind's lanes.

The lanes whose bounding spheres come within the contact range (on the
ALOHA's meshes at a range of 0 some 15 %) are bounded again, finer, in
passes of this many lanes (:func:`for_lanes`)."""

POLICIES = ("all", "meshes", "none")
"""Which GJK pair kinds the broad phase culls: ``"all"`` of them, only those with a mesh side
(``"meshes"``: their narrow phase is the expensive one), or ``"none"`` (every pair exact)."""

PLATFORM_DEFAULT = {"cpu": "all"}
"""The policy of ``broad_phase=True`` (``load_robot``'s default) by JAX platform; ``"all"`` where unlisted.

Measured on the 2-core CPU, batch 3000: culling every GJK kind is the fastest
there (the ALOHA's meshes, the Jaco's meshes and cylinders). Robots without
GJK kinds (the iCub: capsules, spheres and boxes, all closed forms) pass no
contact range at all, whatever the policy."""


def policy(broad_phase, platform: str | None = None) -> str:
    """The broad-phase policy (one of :data:`POLICIES`) of a robot's ``broad_phase`` on ``platform``
    (default: JAX's default backend): True gives :data:`PLATFORM_DEFAULT`'s, False ``"none"``, a policy itself."""
    if broad_phase is True:
        platform = jax.default_backend() if platform is None else platform
        return PLATFORM_DEFAULT.get(platform, "all")
    if broad_phase is False:
        return "none"
    if broad_phase not in POLICIES:
        raise ValueError(f"unknown broad-phase policy {broad_phase!r}; valid: True, False, {', '.join(POLICIES)}")
    return broad_phase


def culls(policy: str, shape_a: str, shape_b: str) -> bool:
    """Whether ``policy`` culls a GJK kind of these two shapes."""
    return policy == "all" or (policy == "meshes" and "mesh" in (shape_a, shape_b))


_SLACK = 1e-5
"""Bounding radii are grown by this (m) and by the same fraction, so float32 rounding never makes a bound too high."""


def capacity(n_lanes: int, fraction: float | None = None) -> int:
    """Lanes a chunk of the narrow phase computes, for ``n_lanes`` lanes: a multiple of 8, at least 8, at most all."""
    fraction = CAPACITY if fraction is None else fraction
    if n_lanes <= 8:
        return max(n_lanes, 1)
    k = 8 * math.ceil(math.ceil(fraction * n_lanes) / 8)
    return int(min(max(k, 8), n_lanes))


def _fit_points(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """A capsule enclosing ``points`` (V, 3): ``(centre, unit axis, half length, radius)``.

    For each candidate axis (the points' principal axes and the coordinate
    axes) the radius is the largest distance from the axis line through the
    centre of the points' bounding box across it; the segment is then as
    short as that radius allows (each point ``v`` at axial coordinate ``t``
    and distance ``p`` from the line is inside when the segment reaches
    ``t -+ sqrt(r^2 - p^2)``). The capsule of least volume is kept.
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    centre0 = 0.5 * (P.max(0) + P.min(0))
    X = P - centre0
    axes = [np.eye(3)[i] for i in range(3)]
    if len(P) >= 3:
        _, _, vt = np.linalg.svd(X - X.mean(0), full_matrices=False)
        axes += [vt[i] / np.linalg.norm(vt[i]) for i in range(len(vt))]
    best = None
    for ax in axes:
        t = X @ ax
        perp = X - np.outer(t, ax)
        # the line's offset across the axis: the middle of the points' extent there
        e1 = np.cross(ax, [1.0, 0.0, 0.0] if abs(ax[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(ax, e1)
        u, w = perp @ e1, perp @ e2
        off = 0.5 * (u.max() + u.min()) * e1 + 0.5 * (w.max() + w.min()) * e2
        rad = np.linalg.norm(perp - off, axis=1)
        r = float(rad.max())
        s = np.sqrt(np.maximum(r * r - rad * rad, 0.0))
        t_hi = float(np.max(t - s))  # the segment's upper end must reach this
        t_lo = float(np.min(t + s))  # and its lower end this
        if t_lo >= t_hi:  # a sphere suffices (any centre in [t_hi, t_lo] holds every point)
            mid, half = 0.5 * (t_lo + t_hi), 0.0
        else:
            mid, half = 0.5 * (t_lo + t_hi), 0.5 * (t_hi - t_lo)
        vol = math.pi * r * r * 2.0 * half + 4.0 / 3.0 * math.pi * r**3
        if best is None or vol < best[0]:
            best = (vol, centre0 + off + mid * ax, ax, half, r)
    _, c, ax, half, r = best
    return c, ax, half, r


def bounding_capsule(shape: str, p: dict, i: int, hull: np.ndarray | None = None):
    """A capsule enclosing one geom's core shape, in the geom's frame.

    Args:
      shape: one of :data:`ngik_jax.convex.SHAPES`.
      p: the shapes' host constants (see :func:`ngik_jax.convex.support`).
      i: the geom's row in ``p``.
      hull: a mesh's hull vertices (V, 3) in the geom's frame.

    Returns:
      ``(centre (3,), unit axis (3,), half length, radius)`` (m), the radius
      grown by :data:`_SLACK` so that rounding keeps the bound conservative.
      Points and segments are their own capsules (radius 0 before the slack:
      a sphere's or capsule's radius is subtracted by the caller).
    """
    z = np.array([0.0, 0.0, 1.0])
    zero = np.zeros(3)
    if shape == "point":
        c, ax, half, r = zero, z, 0.0, 0.0
    elif shape == "segment":
        c, ax, half, r = zero, z, float(p["h"][i]), 0.0
    elif shape == "cylinder":  # the capsule of the same radius and half length holds it
        c, ax, half, r = zero, z, float(p["h"][i]), float(p["r"][i])
    elif shape == "ellipsoid":  # semi-axes a >= b >= c: radius b, half length a - b
        size = np.asarray(p["size"][i], np.float64)
        order = np.argsort(-size)
        ax = np.eye(3)[order[0]]
        a, b = float(size[order[0]]), float(size[order[1]])
        c, half, r = zero, a - b, b
    elif shape == "box":
        size = np.asarray(p["size"][i], np.float64)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size
        c, ax, half, r = _fit_points(corners)
    elif shape == "mesh":
        c, ax, half, r = _fit_points(hull)
    else:
        raise ValueError(f"unknown shape {shape!r}")
    return np.asarray(c, np.float64), np.asarray(ax, np.float64), float(half), float(r) * (1.0 + _SLACK) + _SLACK


def _fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """A sphere enclosing ``points`` (V, 3): ``(centre, radius)``, near the smallest.

    Candidate centres (the bounding box's centre, the points' mean, and a few
    hundred steps of Badoiu and Clarkson's iteration towards the smallest
    enclosing ball's centre); each gets the radius of its farthest point, so
    every candidate encloses the points, and the smallest is kept.
    """
    P = np.asarray(points, np.float64).reshape(-1, 3)
    cands = [0.5 * (P.max(0) + P.min(0)), P.mean(0)]
    c = cands[0].copy()
    for k in range(1, 400):
        far = P[np.argmax(np.sum((P - c) ** 2, 1))]
        c = c + (far - c) / (k + 1)
    cands.append(c)
    best = min(((float(np.sqrt(np.max(np.sum((P - x) ** 2, 1)))), i) for i, x in enumerate(cands)))
    return cands[best[1]], best[0]


def bounding_sphere(shape: str, p: dict, i: int, hull: np.ndarray | None = None):
    """A sphere enclosing one geom's core shape, in the geom's frame: ``(centre (3,), radius)`` (m).

    The broad phase's first, cheapest test (one distance per (posture, pair)
    between the geoms' sphere centres, placed in the world once per geom).
    The radius is grown like :func:`bounding_capsule`'s.
    """
    zero = np.zeros(3)
    if shape == "point":
        c, r = zero, 0.0
    elif shape == "segment":
        c, r = zero, float(p["h"][i])
    elif shape == "cylinder":
        c, r = zero, math.hypot(float(p["r"][i]), float(p["h"][i]))
    elif shape == "ellipsoid":
        c, r = zero, float(np.max(p["size"][i]))
    elif shape == "box":
        c, r = zero, float(np.linalg.norm(np.asarray(p["size"][i], np.float64)))
    elif shape == "mesh":
        c, r = _fit_sphere(hull)
    else:
        raise ValueError(f"unknown shape {shape!r}")
    return np.asarray(c, np.float64), float(r) * (1.0 + _SLACK) + _SLACK


def _fit_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box enclosing ``points`` (V, 3): ``(centre, axes (3, 3) as columns, half sizes)``, the smaller of the
    points' principal frame and the coordinate frame."""
    P = np.asarray(points, np.float64).reshape(-1, 3)
    frames = [np.eye(3)]
    if len(P) >= 3:
        _, _, vt = np.linalg.svd(P - P.mean(0), full_matrices=False)
        if len(vt) == 3:
            frames.append(vt.T)
    best = None
    for R in frames:
        L = P @ R
        lo, hi = L.min(0), L.max(0)
        vol = float(np.prod(hi - lo))
        if best is None or vol < best[0]:
            best = (vol, R @ (0.5 * (lo + hi)), R, 0.5 * (hi - lo))
    return best[1], best[2], best[3]


def bounding_box(shape: str, p: dict, i: int, hull: np.ndarray | None = None):
    """An oriented box enclosing one geom's core shape, in the geom's frame.

    Returns:
      ``(centre (3,), axes (3, 3) as columns, half sizes (3,))`` (m), the
      sizes grown like :func:`bounding_capsule`'s radius. A box is its own.
    """
    eye, zero = np.eye(3), np.zeros(3)
    if shape == "point":
        c, R, h = zero, eye, np.zeros(3)
    elif shape == "segment":
        c, R, h = zero, eye, np.array([0.0, 0.0, float(p["h"][i])])
    elif shape == "cylinder":
        r = float(p["r"][i])
        c, R, h = zero, eye, np.array([r, r, float(p["h"][i])])
    elif shape in ("box", "ellipsoid"):
        c, R, h = zero, eye, np.asarray(p["size"][i], np.float64)
    elif shape == "mesh":
        c, R, h = _fit_box(hull)
    else:
        raise ValueError(f"unknown shape {shape!r}")
    return np.asarray(c, np.float64), np.asarray(R, np.float64), np.asarray(h, np.float64) * (1.0 + _SLACK) + _SLACK


PACKED_ORDER = {"cpu": True}
"""Platforms whose compaction counts the true lanes in 32-bit words (unlisted: one ``cumsum``).

Compacting a mask's true lanes needs each lane's rank among them, an exclusive prefix count.
A ``cumsum`` over every lane (576 000 of them in the ALOHA's sphere stage at batch 3000) is a
serial pass on the CPU; packing 32 lanes into a word by bits, a ``cumsum`` over the words' bit
counts and each lane's count of set bits below it give the same ranks with a 32 times shorter
scan. On the 2-core CPU the ALOHA's full cost ran 1.15 to 1.2 times faster for it (median of
fresh processes, batch 3000); on the GPU XLA's ``cumsum`` is a parallel scan, kept until
measured there."""


def _packed_ranks(mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Each lane's count of true lanes before it, and the count of all (int32), by 32-lane words."""
    n = mask.shape[0]
    bits = jnp.arange(32, dtype=jnp.uint32)
    words = jnp.sum(jnp.pad(mask, (0, -n % 32)).reshape(-1, 32).astype(jnp.uint32) << bits, axis=1, dtype=jnp.uint32)
    count = jax.lax.population_count(words).astype(jnp.int32)
    before = jnp.cumsum(count) - count  # true lanes in the words before
    below = jax.lax.population_count(words[:, None] & ((jnp.uint32(1) << bits) - jnp.uint32(1)))
    return (before[:, None] + below.astype(jnp.int32)).reshape(-1)[:n], before[-1] + count[-1]


def _order(mask: jax.Array, length: int) -> tuple[jax.Array, jax.Array]:
    """The indices of ``mask``'s true lanes, first, padded with ``n`` (the lane count) to ``length``; their count."""
    n = mask.shape[0]
    if PACKED_ORDER.get(jax.default_backend(), False):
        pos, total = _packed_ranks(mask)
    else:
        pos, total = jnp.cumsum(mask.astype(jnp.int32)) - 1, None  # a true lane's rank
    dest = jnp.where(mask, pos, length)  # false lanes go nowhere
    order = jnp.full((length,), n, jnp.int32).at[dest].set(jnp.arange(n, dtype=jnp.int32), mode="drop")
    return order, pos[-1] + 1 if total is None else total


def compute_where(masks, inputs, consts, per_pair, narrow, outputs, fraction: float | None = None):
    """Run ``narrow`` on the true lanes of ``masks`` only, in chunks of a fixed capacity.

    Several groups of lanes (one per pair kind) are computed together, each
    with a buffer of its own: each pass of one loop takes the next
    :func:`capacity` survivors of each group, for as many passes as the group
    with the most survivors needs (none when no lane survives). ``narrow`` is
    traced once (one copy of it in the compiled program).

    Args:
      masks: per group a (n_lanes,) bool array, the lanes to compute.
      inputs: per group a pytree of (n_lanes,) arrays, the lanes' data.
      consts: per group a pytree of host arrays (n_pairs, ...), the pairs' constants.
      per_pair: per group the lanes of one pair: lane ``l`` belongs to pair ``l // per_pair``.
      narrow: ``narrow(inputs, consts) -> outputs``: the lists of the groups'
        gathered inputs and constants (leading axis the chunk's lanes) to the
        list of their results (pytrees of arrays with that leading axis).
      outputs: per group a pytree of ``jax.ShapeDtypeStruct`` of one lane's results.
      fraction: the buffer, as a fraction of each group's lanes (default :data:`CAPACITY`).

    Returns:
      Per group a pytree of (n_lanes, ...) arrays: ``narrow``'s results on the
      true lanes, zeros elsewhere.
    """
    ns = [int(m.shape[0]) for m in masks]
    ks = [capacity(n, fraction) for n in ns]
    orders, counts = zip(*(_order(m, k * (-(-n // k))) for m, n, k in zip(masks, ns, ks)))
    passes = jnp.max(jnp.stack([(c + k - 1) // k for c, k in zip(counts, ks)]))

    def body(state):
        j, outs = state
        lanes = [jax.lax.dynamic_slice(o, (j * k,), (k,)) for o, k in zip(orders, ks)]
        safe = [jnp.minimum(ln, n - 1) for ln, n in zip(lanes, ns)]
        got = [jax.tree.map(lambda a, s=s: a[s], inp) for inp, s in zip(inputs, safe)]
        pairs = [s // int(b) for s, b in zip(safe, per_pair)]
        cons = [jax.tree.map(lambda c, pr=pr: jnp.asarray(c)[pr], con) for con, pr in zip(consts, pairs)]
        res = narrow(got, cons)
        # padded lanes (index n_lanes) are dropped by the scatter
        outs = [
            jax.tree.map(lambda o, r, ln=ln: o.at[ln].set(r.astype(o.dtype), mode="drop", unique_indices=True), o, r)
            for o, r, ln in zip(outs, res, lanes)
        ]
        return j + 1, outs

    init = [jax.tree.map(lambda s, n=n: jnp.zeros((n,) + tuple(s.shape), s.dtype), out) for n, out in zip(ns, outputs)]
    _, outs = jax.lax.while_loop(lambda s: s[0] < passes, body, (jnp.zeros((), jnp.int32), init))
    return outs


def for_lanes(mask: jax.Array, k: int, body, carry, count=None):
    """Call ``body(lanes, carry) -> carry`` on the true lanes of ``mask`` in passes of ``k`` lanes.

    ``lanes`` is a (k,) int32 array of lane indices, the last pass padded with
    ``mask.shape[0]`` (one past the last lane: mask the results with ``lanes
    < n`` or scatter them with ``mode="drop"``). ``mask`` may also be given as
    ``(order, count)``, lane indices in a buffer padded with ``n`` and how many
    are real (``count`` then given too).
    """
    if count is None:
        n = int(mask.shape[0])
        order, count = _order(mask, k * (-(-n // k)))
    else:
        order = mask
    passes = (count + k - 1) // k

    def step(state):
        j, c = state
        return j + 1, body(jax.lax.dynamic_slice(order, (j * k,), (k,)), c)

    return jax.lax.while_loop(lambda s: s[0] < passes, step, (jnp.zeros((), jnp.int32), carry))[1]


def append(buf: jax.Array, count, lanes: jax.Array, keep: jax.Array, n: int):
    """``buf`` with ``lanes[keep]`` written from position ``count`` on; the new count.

    ``buf`` must hold ``len(lanes)`` entries past the last real one (its
    length at least the lanes there can ever be plus ``len(lanes)``), so the
    write is never clamped; entries past the count are padding (``n``).
    """
    k = int(lanes.shape[0])
    idx, got = _order(keep, k)
    picked = jnp.where(jnp.arange(k) < got, lanes[jnp.minimum(idx, k - 1)], n)
    return jax.lax.dynamic_update_slice(buf, picked.astype(buf.dtype), (count,)), count + got
