"""The contact distances' broad phase: bounds that enclose, exact distances within the range, overflow."""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from test_contacts import CONVEX_XML, _random_scene

import ngik_jax as nj
from ngik_jax.geometry import broadphase, contacts, convex
from ngik_jax.geometry.contacts import build_pair_table, pair_distances

GJK_TOL = 1e-5
"""GJK's relative tolerance: computed in another order (gathered lanes), a distance may differ by this much."""


def _capsule_distance(points, c, ax, half, r):
    """How far each point lies outside the capsule (negative inside)."""
    t = np.clip((points - c) @ ax, -half, half)
    return np.linalg.norm(points - (c + t[:, None] * ax), axis=1) - r


def test_bounding_capsules_enclose_every_shape():
    """Each shape's support points along 2000 directions lie inside its bounding sphere and capsule (the capsule
    not loose)."""
    m = mujoco.MjModel.from_xml_string(CONVEX_XML)
    rng = np.random.default_rng(3)
    u = rng.normal(size=(2000, 3))
    seen = set()
    for g in range(m.ngeom):
        shape = {
            int(mujoco.mjtGeom.mjGEOM_BOX): "box",
            int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
            int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
            int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
        }.get(int(m.geom_type[g]))
        if shape is None:
            continue
        seen.add(shape)
        size = m.geom_size[g : g + 1]
        hull = convex.hull_vertices(m, g) if shape == "mesh" else None
        p = {"size": size, "h": size[:, 1], "r": size[:, 0]}
        if shape == "mesh":
            p = {"verts": tuple(hull[None, :, i] for i in range(3))}
        sc, sr = broadphase.bounding_sphere(shape, p, 0, hull)  # the first, coarsest bound
        c, ax, half, r = broadphase.bounding_capsule(shape, p, 0, hull)
        s = convex.support(
            shape, p, tuple(jnp.asarray(u[None, :, i], jnp.float32) for i in range(3)), lambda x: x[:, None], 1
        )
        pts = np.stack([np.asarray(x)[0] for x in s], 1)
        assert np.linalg.norm(pts - sc, axis=1).max() <= sr, shape
        out = _capsule_distance(pts, c, ax, half, r)
        assert out.max() <= 0.0, (shape, out.max())
        # tight: some support point is within 2 mm of the capsule's surface (a box's corners, a cylinder's rim)
        assert out.max() > -2e-3, (shape, out.max())
    assert seen == {"box", "cylinder", "ellipsoid", "mesh"}


def _pairs(m, g1, g2):
    """The exact and the culled distances of these pairs (jitted), on 400 random scenes."""
    table = build_pair_table(m, g1, g2)
    exact = jax.jit(jax.vmap(lambda p, r: pair_distances(table, p, r)))
    culled = jax.jit(
        jax.vmap(lambda p, r, reach: pair_distances(table, p, r, contact_range=reach), in_axes=(0, 0, None))
    )
    rng = np.random.default_rng(17)
    pos, rot = _random_scene(m, rng, 400)
    pos, rot = jnp.asarray(pos * 0.8, jnp.float32), jnp.asarray(rot, jnp.float32)
    return table, exact, culled, pos, rot


@pytest.fixture(scope="module")
def convex_pairs():
    """Every pair of the non-plane geoms: every pair kind, several pairs of most."""
    m = mujoco.MjModel.from_xml_string(CONVEX_XML)
    nonplane = [g for g in range(m.ngeom) if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    pairs = [(a, b) for i, a in enumerate(nonplane) for b in nonplane[i + 1 :]]
    g1, g2 = (np.array(c, np.int32) for c in zip(*pairs))
    return _pairs(m, g1, g2)


# Four GJK kinds, two pairs of each, that between them take every support function (point, segment, box,
# cylinder, ellipsoid, mesh) on either side: the chunk loops and the gradients through the broad phase are one
# mechanism for every kind (broadphase.compute_where), and a program of four kinds compiles in a fraction of
# the time of all twenty. The tests that take it run on every kind too, under ``-m slow``.
FEW_PAIRS = [
    ("ball", "cyl1"),
    ("ball", "cyl2"),
    ("rock", "cap"),
    ("cap", "lmesh"),
    ("box1", "ell1"),
    ("ell2", "box2"),
    ("box2", "lmesh"),
    ("rock", "box1"),
]


@pytest.fixture(scope="module")
def few_pairs():
    m = mujoco.MjModel.from_xml_string(CONVEX_XML)
    g1, g2 = (np.array([m.geom(n).id for n in names], np.int32) for names in zip(*FEW_PAIRS))
    pairs = _pairs(m, g1, g2)
    assert set(pairs[0].kinds) == {"gjk_point_cylinder", "gjk_segment_mesh", "gjk_box_ellipsoid", "gjk_box_mesh"}
    return pairs


# the tests that compile a program of their own on these pairs: four kinds in the default run, every kind slow
PAIR_SETS = ["few_pairs", pytest.param("convex_pairs", marks=pytest.mark.slow)]


@pytest.mark.parametrize("pairs", PAIR_SETS)
@pytest.mark.parametrize("reach", [0.0, 0.02, 0.1])
def test_within_the_range_the_distances_are_exact(pairs, reach, request):
    """Every support function (every pair type under -m slow): the same distance where it is under the range,
    a lower bound at least the range elsewhere."""
    table, exact, culled, pos, rot = request.getfixturevalue(pairs)
    assert any(k.startswith("gjk_") for k in table.kinds)
    ref = np.asarray(exact(pos, rot))
    got = np.asarray(culled(pos, rot, reach))
    near = ref < reach
    assert near.sum() > 100 and (~near).sum() > 100
    np.testing.assert_allclose(got[near], ref[near], rtol=GJK_TOL, atol=1e-6)
    assert np.all(np.sign(got[near]) == np.sign(ref[near]))
    assert np.all(got[~near] >= reach - 1e-7)
    assert np.all(got <= ref + 1e-6)  # a bound is never above the true distance


@pytest.mark.parametrize("pairs", PAIR_SETS)
def test_an_overflowing_buffer_is_computed_exactly(pairs, request, monkeypatch):
    """With buffers far smaller than the survivors, the chunk loops compute every one of them."""
    table, exact, _, pos, rot = request.getfixturevalue(pairs)
    monkeypatch.setattr(broadphase, "CAPACITY", 1e-3)
    monkeypatch.setattr(broadphase, "SPHERE_CAPACITY", 1e-3)  # the capsule-and-box stage's buffer
    monkeypatch.setattr(contacts, "GJK_STAGES", ((4, 1.0), (4, 1e-3), (8, 1e-3)))  # and the later GJK stages'
    # one posture at a time (the buffer of a posture's pairs), and the whole batch batch-last
    one = jax.jit(jax.vmap(lambda p, r: pair_distances(table, p, r, contact_range=0.5)))
    ref = np.asarray(exact(pos, rot))
    got = np.asarray(one(pos, rot))
    near = ref < 0.5
    assert near.mean() > 0.5  # most lanes survive: many chunks of the small buffer
    np.testing.assert_allclose(got[near], ref[near], rtol=GJK_TOL, atol=1e-6)
    assert np.all(got[~near] >= 0.5 - 1e-7)


@pytest.mark.parametrize("pairs", PAIR_SETS)
def test_the_gradient_through_the_broad_phase_is_the_exact_one(pairs, request):
    """Within the range each distance has the exact path's gradient (to GJK's accuracy on curved shapes)."""
    table, exact, _, pos, rot = request.getfixturevalue(pairs)
    reach = 0.05
    n = 50 if pairs == "convex_pairs" else 150  # (fewer pairs: more postures, for as many near lanes)
    pos, rot = pos[:n], rot[:n]

    def jac(reach):
        return np.asarray(
            jax.jit(jax.vmap(jax.jacrev(lambda p, r: pair_distances(table, p, r, contact_range=reach))))(pos, rot)
        )

    J0, J1 = jac(None), jac(reach)  # (posture, pair, geom, 3)
    near = np.asarray(exact(pos, rot)) < reach
    curved = np.zeros(J0.shape[1], bool)
    for k, g in table.kinds.items():
        curved[g["idx"]] = "cylinder" in k or "ellipsoid" in k
    diff = np.abs(J0 - J1).reshape(J0.shape[:2] + (-1,)).max(-1)
    assert (near & ~curved).sum() > 50 and (near & curved).sum() > 50
    # polytopes: GJK ends exactly, the witness points agree
    assert diff[near & ~curved].max() < 1e-4
    # curved shapes: the witness normal converges more slowly than the distance (as in the finite-difference test)
    assert diff[near & curved].max() < 3e-3


@pytest.fixture(scope="module")
def jaco():
    dm_control = pytest.importorskip("dm_control")
    path = os.path.join(os.path.dirname(dm_control.__file__), "third_party", "kinova", "jaco_arm.xml")
    return nj.load_robot(path), nj.load_robot(path, broad_phase=False)


def test_a_mesh_arm_solves_the_same_with_and_without_the_broad_phase(jaco):
    """Dm_control's Jaco arm (mesh links, cylinder rings): same costs and feasibility over a population, both ways."""
    on, off = jaco
    assert on.broad_phase and not off.broad_phase
    cost = nj.compose(
        collision=nj.costs.collision(on, weight=10.0, margin=0.01, barrier=0.02),
        reach=nj.costs.position(on, "wristsite", (0.3, 0.2, 0.4), weight=1e3),
    )
    assert float(cost.contact_range()) == pytest.approx(0.03)
    X = on.random_postures(np.random.default_rng(4), 600)
    values = {robot.broad_phase: nj.Solver(robot, cost, popsize=8, max_evals=16).evaluate(X) for robot in (on, off)}
    assert 0.02 < float(np.mean(values[False].feasible)) < 0.98  # both kinds of posture
    np.testing.assert_array_equal(values[True].feasible, values[False].feasible)
    np.testing.assert_allclose(values[True].total, values[False].total, rtol=1e-6, atol=1e-6)


def test_the_policy_culls_only_its_kinds(few_pairs):
    """``"meshes"`` culls the kinds with a mesh side (the others exact), ``"none"`` none; True is a policy."""
    table, exact, _, pos, rot = few_pairs
    ref = np.asarray(exact(pos, rot))
    reach = 0.02
    got = {
        c: np.asarray(
            jax.jit(jax.vmap(lambda p, r: pair_distances(table, p, r, contact_range=reach, cull=c)))(pos, rot)
        )
        for c in ("meshes", "none")
    }
    mesh = np.zeros(ref.shape[1], bool)
    for k, g in table.kinds.items():
        if k.startswith("gjk_"):
            mesh[g["idx"]] = "mesh" in (g["shape_a"], g["shape_b"])
    assert mesh.any() and (~mesh).any()
    near = ref < reach
    for c, d in got.items():
        np.testing.assert_allclose(d[near], ref[near], rtol=GJK_TOL, atol=1e-6)
        exact_cols = ~mesh if c == "meshes" else np.ones_like(mesh)
        np.testing.assert_allclose(d[:, exact_cols], ref[:, exact_cols], rtol=GJK_TOL, atol=1e-6)
    assert np.any(got["meshes"][:, mesh] < ref[:, mesh] - 1e-3)  # culled: bounds below the far distances
    assert broadphase.policy(True, "cpu") in broadphase.POLICIES and broadphase.policy(False) == "none"
    with pytest.raises(ValueError):
        broadphase.policy("some")


@pytest.mark.parametrize("n", [1, 31, 32, 1001, 70000])
def test_the_packed_order_is_the_cumsum_order(n, monkeypatch):
    """Compacting by ranks counted in 32-bit words (``PACKED_ORDER``) lists the same lanes as one cumsum,
    for lane counts on and off a word's boundary, empty, sparse, dense and full masks, and buffers
    shorter than the true lanes (their first ``length`` only)."""
    platform = jax.default_backend()
    rng = np.random.default_rng(n)
    for density in (0.0, 0.05, 0.5, 0.95, 1.0):
        mask = jnp.asarray(rng.random(n) < density)
        want = np.flatnonzero(np.asarray(mask))
        for length in {n, max(1, n // 3)}:
            got = {}
            for packed in (False, True):
                monkeypatch.setattr(broadphase, "PACKED_ORDER", {platform: packed})
                order, count = broadphase._order(mask, length)
                got[packed] = np.asarray(order)
                assert int(count) == len(want)
                kept = want[:length]
                np.testing.assert_array_equal(got[packed][: len(kept)], kept)
                assert np.all(got[packed][len(kept) :] == n)  # the rest padded with the lane count
            np.testing.assert_array_equal(got[False], got[True])


def test_a_batch_of_problems_runs_one_broad_phase(jaco, monkeypatch):
    """``vmap`` over problems of ``vmap`` over postures, as ``Solver.solve_batch`` evaluates: the same distances
    as one flat batch, and the broad phase compacts every posture of every problem together (its lanes hold
    pairs x problems x postures), not one problem at a time."""
    on, _ = jaco
    lanes = []
    real = broadphase.for_lanes

    def recording(mask, k, body, carry, count=None):
        lanes.append(int(mask.shape[0]))
        return real(mask, k, body, carry, count)

    monkeypatch.setattr(broadphase, "for_lanes", recording)
    Q = jnp.asarray(on.random_postures(np.random.default_rng(8), 24), jnp.float32)
    one = lambda q: nj.forward(on, q, contact_range=0.03).contact_dist  # noqa: E731
    flat = np.asarray(jax.jit(jax.vmap(one))(Q))
    flat_lanes = max(lanes)
    lanes.clear()
    nested = np.asarray(jax.jit(jax.vmap(jax.vmap(one)))(Q.reshape(4, 6, -1))).reshape(flat.shape)
    np.testing.assert_allclose(nested, flat, rtol=1e-5, atol=1e-6)
    assert max(lanes) == flat_lanes  # the same lanes: 24 postures at once, not 6 per problem
