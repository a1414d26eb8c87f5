"""The primitive contact path (``ngik_jax.contacts``) against C MuJoCo's ``mj_geomDistance``.

Oracles: C MuJoCo on geoms placed at random poses (every kind of pair, both geom
orders), the iCub table scene on random postures, and a float64 brute-force
minimum of the box's signed distance along the capsule core where MuJoCo and
this path differ by design (a capsule core that crosses into a box).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ngik_jax as nj
from ngik_jax.geometry.contacts import build_pair_table, pair_distances

# Free-floating geoms (their poses are written into MjData directly); every
# kind of pair, with boxes and planes sometimes named first.
GEOMS_XML = """
<mujoco>
  <worldbody>
    <geom name="cap_long" type="capsule" size="0.03 0.15"/>
    <geom name="cap_short" type="capsule" size="0.05 0.02"/>
    <geom name="cap_mid" type="capsule" size="0.02 0.08"/>
    <geom name="ball" type="sphere" size="0.06"/>
    <geom name="pebble" type="sphere" size="0.01"/>
    <geom name="slab" type="box" size="0.2 0.3 0.015"/>
    <geom name="cube" type="box" size="0.05 0.06 0.07"/>
    <geom name="floor" type="plane" size="1 1 0.1"/>
  </worldbody>
  <contact>
    <pair geom1="cap_long" geom2="cap_short"/>
    <pair geom1="slab" geom2="cap_long"/>
    <pair geom1="cap_long" geom2="ball"/>
    <pair geom1="ball" geom2="pebble"/>
    <pair geom1="cap_mid" geom2="cap_long"/>
    <pair geom1="floor" geom2="cap_mid"/>
    <pair geom1="cap_short" geom2="cube"/>
    <pair geom1="pebble" geom2="slab"/>
    <pair geom1="ball" geom2="floor"/>
    <pair geom1="cube" geom2="ball"/>
    <pair geom1="cap_mid" geom2="slab"/>
    <pair geom1="cap_mid" geom2="cube"/>
    <pair geom1="pebble" geom2="cap_short"/>
    <pair geom1="cap_long" geom2="cube"/>
  </contact>
</mujoco>
"""

_CAPSULE, _SPHERE, _BOX = mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_BOX


def _core(m, g, pos, rot):
    """Core segment (two endpoints) and radius of a sphere or capsule."""
    half = m.geom_size[g, 1] if m.geom_type[g] == _CAPSULE else 0.0
    axis = rot[:, 2] * half
    return pos - axis, pos + axis, m.geom_size[g, 0]


def _min_box_sdf_along(p0, p1, box_pos, box_rot, half, n=20001):
    """float64 brute force: min over the segment of the box's signed distance."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    x = ((p0 + t * (p1 - p0)) - box_pos) @ box_rot  # box coordinates
    q = np.abs(x) - half
    return np.min(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0))


def _random_scene(m, rng, n):
    """n random poses of all geoms, packed in a 0.5 m cube so that many pairs touch."""
    pos = rng.uniform(-0.25, 0.25, (n, m.ngeom, 3))
    rot = Rotation.random(n * m.ngeom, random_state=rng).as_matrix().reshape(n, m.ngeom, 3, 3)
    return pos, rot


@pytest.fixture(scope="module")
def geoms():
    m = mujoco.MjModel.from_xml_string(GEOMS_XML)
    table = build_pair_table(m, m.pair_geom1, m.pair_geom2)
    fn = jax.jit(jax.vmap(lambda p, r: pair_distances(table, p, r)))
    return m, table, fn


def test_every_pair_kind_against_mj_geomDistance(geoms):
    m, table, fn = geoms
    assert set(table.kinds) == {"seg_seg", "seg_box", "seg_plane"}
    rng = np.random.default_rng(7)
    pos, rot = _random_scene(m, rng, 400)
    ours = np.asarray(fn(jnp.asarray(pos, jnp.float32), jnp.asarray(rot, jnp.float32)))
    assert ours.shape == (400, m.npair)
    d = mujoco.MjData(m)
    n_sep = n_pen = n_core = 0
    for k in range(len(pos)):
        d.geom_xpos[:] = pos[k]
        d.geom_xmat[:] = rot[k].reshape(-1, 9)
        for i, (a, b) in enumerate(zip(m.pair_geom1, m.pair_geom2)):
            ref = min(mujoco.mj_geomDistance(m, d, a, b, 1.0, None), 1.0)
            box = a if m.geom_type[a] == _BOX else b if m.geom_type[b] == _BOX else None
            if box is not None:
                seg = b if box == a else a
                p0, p1, radius = _core(m, seg, pos[k, seg], rot[k, seg])
                core = _min_box_sdf_along(p0, p1, pos[k, box], rot[k, box], m.geom_size[box])
                assert ours[k, i] == pytest.approx(min(core - radius, 1.0), abs=1e-4)
                if core < 0:  # the core crosses into the box: MuJoCo's depth differs by design
                    n_core += 1
                    continue
            if ref >= 0:
                n_sep += 1
                assert ours[k, i] == pytest.approx(ref, abs=1e-4), (k, i)
            else:
                n_pen += 1
                assert ours[k, i] == pytest.approx(ref, abs=1e-3), (k, i)
    # the random scenes exercise all regimes
    assert n_sep > 1000 and n_pen > 200 and n_core > 20


def test_parallel_coincident_and_touching_segments(geoms):
    """Degenerate configurations: parallel, collinear, crossing and touching cores."""
    m, table, fn = geoms
    ngeom = m.ngeom
    eye = np.eye(3)
    cases = []
    # cap_long (id 0) and cap_mid (id 2): parallel along z, 0.1 m apart, overlapping
    p = np.zeros((ngeom, 3))
    p[:, 0] = np.arange(ngeom) * 2.0
    r = np.tile(eye, (ngeom, 1, 1))
    p[2] = p[0] + (0.1, 0.0, 0.05)
    cases.append((p.copy(), r.copy(), 0.1 - 0.03 - 0.02))
    # collinear, end to end with a 0.01 m gap between the caps
    p[2] = p[0] + (0.0, 0.0, 0.15 + 0.03 + 0.08 + 0.02 + 0.01)
    cases.append((p.copy(), r.copy(), 0.01))
    # crossing cores (perpendicular, through each other's middle)
    p[2] = p[0]
    r[2] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    cases.append((p.copy(), r.copy(), -0.05))
    P = jnp.asarray(np.stack([c[0] for c in cases]), jnp.float32)
    R = jnp.asarray(np.stack([c[1] for c in cases]), jnp.float32)
    i = [k for k, (a, b) in enumerate(zip(m.pair_geom1, m.pair_geom2)) if {a, b} == {0, 2}][0]
    out = np.asarray(fn(P, R))[:, i]
    np.testing.assert_allclose(out, [c[2] for c in cases], atol=1e-6)


def test_gradients_are_finite_at_contact_and_parallel_cores(geoms):
    m, table, _ = geoms
    p = np.zeros((m.ngeom, 3))
    p[:, 0] = np.arange(m.ngeom) * 2.0
    r = np.tile(np.eye(3), (m.ngeom, 1, 1))
    p[2] = p[0] + (0.05, 0.0, 0.0)  # parallel cores, capsules exactly touching
    p[3] = p[0]  # a sphere centred on a capsule's core
    grad = jax.grad(lambda p: jnp.sum(pair_distances(table, p, jnp.asarray(r, jnp.float32))))(
        jnp.asarray(p, jnp.float32)
    )
    assert np.all(np.isfinite(np.asarray(grad)))


def test_icub_table_scene_against_mj_geomDistance():
    """The library's own robot: all 193 declared pairs on random postures."""
    from mujoco_oracle import check_against_mujoco

    from ngik_jax.robots import icub

    robot = icub("table")
    assert robot.contacts == "primitive"
    Q = robot.random_postures(np.random.default_rng(3), 16)
    _, n_sep, n_pen = check_against_mujoco(robot, nj.make_forward(robot), Q, nj.default_world(robot))
    assert n_sep > 16 * 150 and n_pen > 0


# Every convex geom type MuJoCo has, two of each where a pair of the same
# type is possible, a convex mesh and a non-convex one (an L shape: both
# collided by their convex hulls, in MuJoCo as here), and a plane; one pair
# of every type combination, in both geom orders.
CONVEX_XML = """
<mujoco>
  <asset>
    <mesh name="rock" vertex="0.05 0 0  -0.03 0.04 0.01  -0.02 -0.05 0.02  0.01 0.01 0.06  0 0.02 -0.05
                              0.03 -0.03 -0.02  -0.04 -0.01 -0.03  0.02 0.05 0.03  -0.01 -0.02 0.045"/>
    <mesh name="ell" vertex="0 0 0  0.08 0 0  0.08 0.02 0  0.02 0.02 0  0.02 0.07 0  0 0.07 0
                             0 0 0.03  0.08 0 0.03  0.08 0.02 0.03  0.02 0.02 0.03  0.02 0.07 0.03  0 0.07 0.03"/>
  </asset>
  <worldbody>
    <geom name="ball" type="sphere" size="0.04"/>
    <geom name="cap" type="capsule" size="0.02 0.06"/>
    <geom name="box1" type="box" size="0.05 0.03 0.02"/>
    <geom name="box2" type="box" size="0.02 0.06 0.04"/>
    <geom name="cyl1" type="cylinder" size="0.04 0.03"/>
    <geom name="cyl2" type="cylinder" size="0.02 0.07"/>
    <geom name="ell1" type="ellipsoid" size="0.048 0.02 0.06"/>
    <geom name="ell2" type="ellipsoid" size="0.03 0.05 0.025"/>
    <geom name="rock" type="mesh" mesh="rock"/>
    <geom name="lmesh" type="mesh" mesh="ell"/>
    <geom name="floor" type="plane" size="1 1 0.1"/>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def convex_geoms():
    m = mujoco.MjModel.from_xml_string(CONVEX_XML)
    names = [m.geom(i).name for i in range(m.ngeom)]
    by_type: dict[int, list[int]] = {}
    for g in range(m.ngeom):
        by_type.setdefault(int(m.geom_type[g]), []).append(g)
    pairs = []
    types = sorted(by_type)
    for i, ta in enumerate(types):
        for tb in types[i:]:
            if ta == tb == mujoco.mjtGeom.mjGEOM_PLANE:
                continue
            if ta == tb and len(by_type[ta]) < 2:
                continue
            a = by_type[ta][0]
            b = by_type[tb][1] if ta == tb else by_type[tb][0]
            pairs.append((a, b) if len(pairs) % 2 else (b, a))  # both orders
    g1, g2 = (np.array(c, np.int32) for c in zip(*pairs))
    table = build_pair_table(m, g1, g2)
    fn = jax.jit(jax.vmap(lambda p, r: pair_distances(table, p, r)))
    return m, g1, g2, table, fn, names


def test_every_convex_pair_type_against_mj_geomDistance(convex_geoms):
    """Sphere, capsule, box, cylinder, ellipsoid, mesh and plane, pair type by pair type."""
    m, g1, g2, table, fn, names = convex_geoms
    kinds = set(table.kinds)
    assert {
        "gjk_box_box",
        "gjk_cylinder_mesh",
        "gjk_mesh_mesh",
        "segment_ellipsoid",
        "point_ellipsoid",
        "ellipsoid_ellipsoid",
        "gjk_point_cylinder",
        "plane_box",
        "plane_cylinder",
        "plane_ellipsoid",
        "plane_mesh",
        "seg_box",
        "seg_plane",
    } <= kinds
    rng = np.random.default_rng(11)
    pos, rot = _random_scene(m, rng, 300)
    pos *= 0.6  # a 30 cm cube: many touching pairs
    ours = np.asarray(fn(jnp.asarray(pos, jnp.float32), jnp.asarray(rot, jnp.float32)))
    d = mujoco.MjData(m)
    stats: dict[str, list[int]] = {}
    for k in range(len(pos)):
        d.geom_xpos[:] = pos[k]
        d.geom_xmat[:] = rot[k].reshape(-1, 9)
        for i, (a, b) in enumerate(zip(g1, g2)):
            ta, tb = sorted(
                (mujoco.mjtGeom(int(m.geom_type[a])).name[7:], mujoco.mjtGeom(int(m.geom_type[b])).name[7:])
            )
            label = f"{ta}-{tb}"
            box = "BOX" in (ta, tb) and ({"SPHERE", "CAPSULE"} & {ta, tb})
            ref = min(mujoco.mj_geomDistance(m, d, a, b, 1.0, None), 1.0)
            s = stats.setdefault(label, [0, 0])
            if ref >= 0:
                s[0] += 1
                assert ours[k, i] == pytest.approx(ref, abs=1e-4), (label, names[a], names[b], k)
            elif not box:  # (a capsule core crossing a box: see the test above)
                s[1] += 1
                assert ours[k, i] < 0, (label, names[a], names[b], k, ref)
    # every pair type was seen apart and touching
    assert len(stats) == len(g1) and all(sep > 50 for sep, _ in stats.values()), stats
    assert sum(pen for _, pen in stats.values()) > 300


def test_convex_distances_are_differentiable_where_apart(convex_geoms):
    """The gradient of every pair's distance (closed form for GJK pairs) matches finite differences."""
    m, g1, g2, table, _, _ = convex_geoms
    rng = np.random.default_rng(5)
    pos, rot = _random_scene(m, rng, 1)
    pos, rot = pos[0] * 2.5, rot[0]  # spread out: every pair separated
    floor = m.geom("floor").id
    pos[floor], rot[floor] = (0.0, 0.0, -1.0), np.eye(3)  # the plane below them all
    f = lambda p: pair_distances(table, p, jnp.asarray(rot, jnp.float32), max_dist=10.0)
    p0 = jnp.asarray(pos, jnp.float32)
    eps = 1e-2  # GJK stops at a relative error of 1e-5: smaller steps measure its noise
    steps = np.zeros((m.ngeom * 3, m.ngeom, 3), np.float32)
    steps[np.arange(m.ngeom * 3), np.repeat(np.arange(m.ngeom), 3), np.tile(np.arange(3), m.ngeom)] = eps
    # p0 and its steps in one batch: one program of the distances (each program of the whole table compiles long)
    out = np.asarray(jax.jit(jax.vmap(f))(jnp.concatenate([p0[None], p0 + steps, p0 - steps])))
    assert np.all(out[0] > 0.01)
    J = np.asarray(jax.jit(jax.jacrev(f))(p0))  # (npair, ngeom, 3)
    assert np.all(np.isfinite(J))
    out = out[1:]
    fd = (out[: len(steps)] - out[len(steps) :]) / (2 * eps)  # (ngeom * 3, npair)
    np.testing.assert_allclose(fd.T, J.reshape(len(g1), -1), atol=3e-3)


def test_ellipsoid_distances_follow_rotations(convex_geoms):
    """The ellipsoid kinds' closed-form gradient w.r.t. the geoms' orientations matches finite differences."""
    m, g1, g2, table, _, _ = convex_geoms
    ell = {"point_ellipsoid", "segment_ellipsoid", "ellipsoid_ellipsoid"}
    rows = np.concatenate([table.kinds[k]["idx"] for k in ell])
    # the ellipsoid pairs alone: the same closed forms as in the whole table, in a program a fraction of its size
    table = build_pair_table(m, g1[rows], g2[rows])
    assert set(table.kinds) == ell
    rng = np.random.default_rng(9)
    pos, rot = _random_scene(m, rng, 1)
    pos, rot = pos[0] * 1.2, rot[0]
    p0, r0 = jnp.asarray(pos, jnp.float32), jnp.asarray(rot, jnp.float32)

    def skew(w):
        z = jnp.zeros_like(w[..., 0])
        return jnp.stack(
            [
                jnp.stack([z, -w[..., 2], w[..., 1]], -1),
                jnp.stack([w[..., 2], z, -w[..., 0]], -1),
                jnp.stack([-w[..., 1], w[..., 0], z], -1),
            ],
            -2,
        )

    def f(w):  # each geom turned by the Cayley rotation of w[g] (about w[g] by 2 atan(|w[g]| / 2))
        K = skew(w) / 2
        R = jnp.linalg.solve(jnp.eye(3) - K, jnp.eye(3) + K)
        return pair_distances(table, p0, jnp.einsum("gij,gjk->gik", R, r0))

    w0 = jnp.zeros((m.ngeom, 3), jnp.float32)
    d0 = np.asarray(jax.jit(f)(w0))
    assert np.all(d0 > 0.005), d0
    J = np.asarray(jax.jit(jax.jacfwd(f))(w0)).reshape(len(rows), -1)
    eps = 1e-2
    steps = np.eye(m.ngeom * 3, dtype=np.float32).reshape(-1, m.ngeom, 3) * eps
    out = np.asarray(jax.jit(jax.vmap(f))(jnp.concatenate([w0 + steps, w0 - steps])))
    fd = (out[: len(steps)] - out[len(steps) :]) / (2 * eps)
    assert np.abs(J).max() > 0.01  # the orientations matter
    np.testing.assert_allclose(fd.T, J, atol=3e-3)


def _prism_xml(n=48, tilt=0.02):
    """A mesh with flat faces of many vertices: two 48-gon rings (a can), its axis tilted off z."""
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([0.04 * np.cos(ang), 0.03 * np.sin(ang), np.zeros(n)], 1)
    pts = np.concatenate([ring + (0, 0, -0.05), ring + (0.01, 0, 0.06), [(0.0, 0.0, 0.08)]])
    pts = pts @ Rotation.from_rotvec((tilt, 0.5 * tilt, 0.0)).as_matrix().T
    verts = "  ".join(" ".join(f"{x:.6f}" for x in p) for p in pts)
    return f"""
<mujoco>
  <asset><mesh name="can" vertex="{verts}"/></asset>
  <worldbody>
    <geom name="can1" type="mesh" mesh="can"/>
    <geom name="can2" type="mesh" mesh="can"/>
    <geom name="rock" type="mesh" mesh="rock"/>
    <geom name="lmesh" type="mesh" mesh="ell"/>
  </worldbody>
</mujoco>
""".replace("<asset>", CONVEX_XML[CONVEX_XML.index("<asset>") : CONVEX_XML.index("</asset>")])


@pytest.mark.parametrize("narrow", [None, 2])
@pytest.mark.parametrize("reduce", ["leading", "trailing"])
def test_mesh_support_tables_are_exact(reduce, narrow, monkeypatch):
    """The cube-map tables' support equals the largest u . v over all hull vertices, cell borders included
    (in either way of reducing over a cell's candidates, :data:`ngik_jax.geometry.convex.MESH_REDUCE`, and
    with every cell's candidates compared or a narrow width first and the wider cells' lanes compacted,
    :data:`ngik_jax.geometry.convex.MESH_NARROW`, with a buffer that overflows)."""
    from ngik_jax.geometry import contacts, convex

    platform = jax.default_backend()
    monkeypatch.setattr(convex, "MESH_REDUCE", {platform: reduce})
    monkeypatch.setattr(convex, "MESH_NARROW", {} if narrow is None else {platform: narrow})
    monkeypatch.setattr(convex, "MESH_WIDE_CAPACITY", 1 / 64)  # several passes over the wide lanes
    assert contacts.MESH_CUBE_SIDE > 0
    m = mujoco.MjModel.from_xml_string(_prism_xml())
    g1, g2 = np.array([0, 2], np.int32), np.array([1, 3], np.int32)
    kind = build_pair_table(m, g1, g2).kinds["gjk_mesh_mesh"]
    p, rows = kind["pa"], kind["idx"]  # (the rows past the two pairs repeat the first)
    n_side, width = p["cells"]
    verts = np.stack(p["verts"], -1).astype(np.float64)[:2]  # (2, V, 3)
    assert width < verts.shape[1]  # fewer candidates than vertices: the table is what is compared
    if narrow is not None:  # both paths taken: cells within the narrow width and wider ones
        assert p["count"].min() <= narrow < p["count"].max() <= width
    rng = np.random.default_rng(4)
    # random directions, the hull's face normals (ties), and directions on and beside cell borders
    dirs = [rng.normal(size=(2, 3000, 3))]
    from scipy.spatial import ConvexHull

    normals = [ConvexHull(v).equations[:, :3] for v in verts]
    k = min(len(x) for x in normals)
    dirs.append(np.stack([x[:k] for x in normals]))
    grid = -1.0 + 2.0 * np.arange(n_side + 1) / n_side
    s = rng.choice(grid, (2, 2000)) + rng.choice([0.0, 1e-7, -1e-7], (2, 2000))
    t = rng.uniform(-1, 1, (2, 2000))
    face = np.stack([np.ones_like(s), s, t], -1) * rng.choice([1.0, -1.0], (2, 2000, 1))
    dirs.append(np.stack([np.roll(face[i], rng.integers(3), axis=-1) for i in range(2)]))
    u = np.concatenate(dirs, 1)  # (2, n_dir, 3)
    fn = jax.jit(lambda u: convex.support("mesh", p, tuple(u[..., i] for i in range(3)), lambda c: c[:, None], 1))
    got = np.stack(fn(jnp.asarray(u[rows], jnp.float32)), -1).astype(np.float64)[:2]
    best = np.max(np.einsum("pdk,pvk->pdv", u, verts), axis=2)
    ours = np.einsum("pdk,pdk->pd", u, got)
    scale = np.linalg.norm(u, axis=2) * np.abs(verts).max()
    assert np.all(best - ours <= 1e-6 * scale), np.max((best - ours) / scale)
    # and every returned point is a hull vertex
    assert np.all(np.min(np.linalg.norm(got[:, :, None] - verts[:, None].astype(np.float32), axis=3), axis=2) < 1e-7)


def test_mesh_arm_against_mj_geomDistance():
    """dm_control's Kinova Jaco arm (mesh links, cylinder rings) on random postures, against C MuJoCo's GJK."""
    dm_control = pytest.importorskip("dm_control")
    import os

    path = os.path.join(os.path.dirname(dm_control.__file__), "third_party", "kinova", "jaco_arm.xml")
    robot = nj.load_robot(path)
    table = build_pair_table(robot.mj_model, robot.pairs.geom1, robot.pairs.geom2)
    assert all("cells" in g["pb"] for k, g in table.kinds.items() if k.endswith("_mesh"))
    # the model turns MuJoCo's native convex collision off (mjDSBL_NATIVECCD); the
    # older MPR code then answers, centimetres off for separated meshes: the oracle
    # is the native GJK, on a copy of the model
    m = mujoco.MjModel.from_xml_path(path)
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_NATIVECCD)
    d = mujoco.MjData(m)
    Q = robot.random_postures(np.random.default_rng(2), 12)
    P = nj.make_forward(robot)(jnp.asarray(Q, jnp.float32), nj.default_world(robot))
    n_sep = 0
    for i, q in enumerate(Q):
        d.qpos[:] = robot.qpos(q)
        mujoco.mj_kinematics(m, d)
        for j, (a, b) in enumerate(zip(robot.pairs.geom1, robot.pairs.geom2)):
            ref = min(mujoco.mj_geomDistance(m, d, a, b, 1.0, None), 1.0)
            ours = float(P.contact_dist[i, j])
            if ref >= 0:
                n_sep += 1
                assert ours == pytest.approx(ref, abs=1e-4), (i, m.geom(a).name, m.geom(b).name)
            else:
                assert ours < 0, (i, m.geom(a).name, m.geom(b).name, ref)
    assert n_sep > 12 * 30
