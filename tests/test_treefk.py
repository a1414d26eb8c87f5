"""The level-parallel tree kinematics (ngik_jax.treefk): its batched layout,
its gradient and the corner cases of its reduced tree, against C MuJoCo."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco_oracle import check_against_mujoco

import ngik_jax as nj
from ngik_jax.geometry import kinematics, treefk

# Bodies with several joints (hinge + slide + hinge), joints off the body
# origin, a fixed body between jointed ones, a mocap body with a child body,
# sites and geoms on fixed bodies, and contacts between all of them.
CORNERS_XML = """
<mujoco model="corners">
  <compiler angle="radian"/>
  <worldbody>
    <body name="fixed0" pos="0.1 0 0.3" quat="0.9 0.1 0.3 0.2">
      <geom name="g0" type="sphere" size="0.03" contype="0" conaffinity="0"/>
      <body name="multi" pos="0 0.1 0.1" euler="0.3 -0.2 0.5">
        <joint name="h1" type="hinge" axis="0.3 0.4 0.87" pos="0.02 0 0.01" range="-2 2"/>
        <joint name="s1" type="slide" axis="1 0 0" range="-0.1 0.2"/>
        <joint name="h2" type="hinge" axis="0 1 0" pos="0 0.03 0" range="-2 2"/>
        <geom name="g1" type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" contype="0" conaffinity="0"/>
        <body name="fixed1" pos="0.2 0 0" euler="0 0.4 0">
          <site name="s_fixed1" pos="0.01 0.02 0.03" euler="0.1 0.2 0.3"/>
          <body name="last" pos="0.05 0 0">
            <joint name="h3" type="hinge" axis="0 0 1" range="-2 2"/>
            <geom name="g2" type="capsule" fromto="0 0 0 0 0.2 0" size="0.015" contype="0" conaffinity="0"/>
            <site name="tip" pos="0 0.2 0"/>
          </body>
        </body>
      </body>
    </body>
    <body name="box" mocap="true" pos="0.3 0.1 0.2" quat="0.96 0 0 0.28">
      <geom name="gbox" type="box" size="0.1 0.1 0.02" contype="0" conaffinity="0"/>
      <body name="on_box" pos="0 0 0.1" euler="0.2 0 0">
        <geom name="gon" type="sphere" size="0.04" pos="0.02 0 0" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair geom1="g2" geom2="gbox"/>
    <pair geom1="g1" geom2="gbox"/>
    <pair geom1="g2" geom2="gon"/>
    <pair geom1="g2" geom2="g0"/>
  </contact>
</mujoco>
"""


def test_reduced_tree_structure():
    robot = nj.load_robot(CORNERS_XML)
    assert robot.kinematics == "tree"
    tree = treefk.build(robot.mj_model, robot.coupling.A, robot.coupling.b)
    # 4 joint nodes (h1, s1, h2 on one body, then h3), 1 mocap node, the world
    assert tree.n_nodes == 6 and tree.reads == "motors"
    assert [lv["n_joint"] for lv in tree.levels] == [1, 1, 1, 1]
    assert tree.levels[0]["n_mocap"] == 1


def test_corner_cases_against_c_mujoco(rng):
    """Batched (vmap, batch-last rule) poses and distances match C MuJoCo."""
    robot = nj.load_robot(CORNERS_XML)
    world = nj.move(robot, nj.default_world(robot), "box", pos=(0.25, 0.05, 0.25))
    check_against_mujoco(robot, nj.make_forward(robot), robot.random_postures(rng, 24), world)


def test_unbatched_equals_batched(rng):
    """One posture (the plain path) gives the same poses as the vmapped rule."""
    robot = nj.load_robot(CORNERS_XML)
    world = nj.default_world(robot)
    Q = jnp.asarray(robot.random_postures(rng, 5), jnp.float32)
    batched = nj.make_forward(robot)(Q, world)
    one = jax.jit(lambda q: nj.forward(robot, q, world))
    for i in range(len(Q)):
        single = one(Q[i])
        for a, b in zip(single, batched):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b[i]), atol=1e-6)


def test_nested_vmap_with_batched_worlds(rng):
    """vmap over problems (each its own world) of vmap over postures, as solve_batch does."""
    robot = nj.load_robot(CORNERS_XML)
    worlds = [nj.move(robot, nj.default_world(robot), "box", pos=(0.2 + 0.05 * i, 0.1, 0.2)) for i in range(3)]
    W = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *worlds)
    Q = jnp.asarray(robot.random_postures(rng, 12).reshape(3, 4, -1), jnp.float32)
    inner = lambda Qp, w: jax.vmap(lambda q: nj.forward(robot, q, w))(Qp)
    P = jax.jit(jax.vmap(inner))(Q, W)
    m = robot.mj_model
    d = mujoco.MjData(m)
    for i in range(3):
        for j in range(4):
            d.qpos[:] = robot.qpos(np.asarray(Q[i, j], np.float64))
            d.mocap_pos[:] = np.asarray(worlds[i].mocap_pos)
            d.mocap_quat[:] = np.asarray(worlds[i].mocap_quat)
            mujoco.mj_kinematics(m, d)
            np.testing.assert_allclose(P.geom_pos[i, j], d.geom_xpos, atol=2e-5)
            np.testing.assert_allclose(P.frame_pos[i, j, m.nsite :], d.xpos, atol=2e-5)
            ref = [mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a, b in zip(robot.pairs.geom1, robot.pairs.geom2)]
            np.testing.assert_allclose(P.contact_dist[i, j], np.minimum(ref, 1.0), atol=1e-4)


def test_gradient_matches_finite_differences(rng):
    """The tree pass is differentiable (its JVP runs the unbatched arithmetic)."""
    robot = nj.load_robot(CORNERS_XML)
    world = nj.default_world(robot)
    tip = robot.frame("tip")
    f = lambda q: nj.forward(robot, q, world, contacts=False).frame_pos[tip]
    q = jnp.asarray(robot.random_postures(rng, 1)[0] * 0.5, jnp.float32)
    J = np.asarray(jax.jacfwd(f)(q))
    Jr = np.asarray(jax.jacrev(f)(q))
    eps = 1e-3
    fd = np.stack(
        [(np.asarray(f(q.at[k].add(eps))) - np.asarray(f(q.at[k].add(-eps)))) / (2 * eps) for k in range(len(q))], -1
    )
    np.testing.assert_allclose(J, fd, atol=2e-3)
    np.testing.assert_allclose(Jr, J, atol=1e-5)
    # batched gradient (vmap of grad) too
    Jb = jax.vmap(jax.jacfwd(f))(jnp.stack([q, q]))
    np.testing.assert_allclose(np.asarray(Jb[1]), J, atol=1e-5)


# A floating base, two branches of hinges (a ball joint in one), for the loop modes.
CHAIN_XML = """
<mujoco model="chain">
  <compiler angle="radian" inertiafromgeom="true"/>
  <default><geom type="sphere" size="0.02"/></default>
  <worldbody>
    <body name="base" pos="0 0 0.5">
      <freejoint name="root"/>
      <geom name="gb" type="sphere" size="0.05"/>
      <body name="a1" pos="0.1 0 0" euler="0.1 0.2 0.3"><joint name="a1" axis="0 0 1"/>
        <geom name="ga1" type="capsule" fromto="0 0 0 0.1 0 0" size="0.02"/>
        <body name="a2" pos="0.1 0 0"><joint name="a2" axis="0 1 0" pos="0.01 0 0"/><geom/>
          <body name="a3" pos="0.1 0 0" euler="0.3 0 0"><joint name="a3" axis="1 0 0"/><geom/>
            <body name="a4" pos="0.1 0 0"><joint name="a4" type="slide" axis="1 0 0"/>
              <geom name="ga4" type="sphere" size="0.03"/><site name="tip_a" pos="0.02 0 0"/>
            </body>
          </body>
        </body>
      </body>
      <body name="b1" pos="-0.1 0 0"><joint name="b1" axis="0 0 1"/><geom/>
        <body name="b2" pos="-0.1 0 0"><joint name="b2" type="ball"/><geom/>
          <body name="b3" pos="-0.1 0 0"><joint name="b3" axis="0 1 0"/><geom/>
            <body name="b4" pos="-0.1 0 0"><joint name="b4" axis="1 0 0"/>
              <geom name="gb4" type="sphere" size="0.03"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("xml", ["corners", "chain"])
def test_loop_modes_agree(xml, rng):
    """The depths written out, in one scan, or in the "auto" split: the same poses (and JVPs) to rounding."""
    if xml == "corners":
        robot = nj.load_robot(CORNERS_XML)
    else:
        robot = nj.load_robot(CHAIN_XML, motors=["root", "a1", "a2", "a3", "a4", "b1", "b2", "b3", "b4"])
    tree = kinematics._state(robot)["tree"]
    assert treefk._runs(tree, "unroll") == []
    assert treefk._runs(tree, "scan")  # something loops
    w = nj.default_world(robot)
    mp, mq = jnp.asarray(w.mocap_pos, jnp.float32), jnp.asarray(w.mocap_quat, jnp.float32)
    Q = jnp.asarray(robot.random_postures(rng, 7), jnp.float32)
    V = jnp.asarray(rng.normal(size=Q.shape), jnp.float32)
    got = {}
    for mode in treefk.LOOP_MODES:
        fk = lambda q, mode=mode: treefk.kinematics(tree, q, mp, mq, loop=mode)  # noqa: E731
        got[mode] = (jax.vmap(fk)(Q), fk(Q[0]), jax.jvp(fk, (Q[1],), (V[1],))[1])
    for mode in ("scan", "auto"):
        for a, b in zip(jax.tree_util.tree_leaves(got["unroll"]), jax.tree_util.tree_leaves(got[mode])):
            np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=2e-6)
    with pytest.raises(ValueError, match="loop"):
        treefk.kinematics(tree, Q[0], mp, mq, loop="fast")


def test_icub_tree_reads_motors():
    """The iCub's coupling is folded into the tree (it reads the motor vector)."""
    robot = nj.robots.icub("table")
    tree = kinematics._state(robot)["tree"]
    assert tree.reads == "motors"
    assert len(tree.levels) == 14  # 15 body depths, a fixed body folded away
    # "auto" loops over the narrow depths (1 to 4 nodes) and the wide ones (8 to 10, the hands) apart
    assert treefk._runs(tree, "auto") == [(1, 10), (10, 14)]


# A floating base (free joint) carrying a ball joint off its origin after a
# hinge in the same body, and a second free-floating body; sites and
# contacts between all of them.
FLOATING_XML = """
<mujoco model="floating">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0.1 -0.2 0.8" quat="0.9 0.2 0.3 -0.1">
      <freejoint name="root"/>
      <geom name="gbase" type="box" size="0.1 0.08 0.05"/>
      <body name="arm" pos="0.12 0 0.05" euler="0.2 0.1 -0.3">
        <joint name="twist" type="hinge" axis="1 0 0" pos="0 0.01 0" range="-2 2"/>
        <joint name="shoulder" type="ball" pos="0.01 0.02 0" range="0 1.2"/>
        <geom name="garm" type="capsule" fromto="0 0 0 0.25 0 0" size="0.03"/>
        <body name="hand" pos="0.25 0 0">
          <joint name="wrist" type="hinge" axis="0 0 1" range="-2 2"/>
          <geom name="ghand" type="sphere" size="0.04" pos="0.05 0 0"/>
          <site name="tip" pos="0.09 0 0"/>
        </body>
      </body>
    </body>
    <body name="puck" pos="0.4 0.3 0.5">
      <freejoint name="puck"/>
      <geom name="gpuck" type="sphere" size="0.06"/>
    </body>
  </worldbody>
</mujoco>
"""


def _random_qpos(m, rng, n):
    """Random joint positions with random unit quaternions for ball and free joints."""
    Q = np.tile(m.qpos0, (n, 1)) + rng.uniform(-1.0, 1.0, (n, m.nq))
    for j in range(m.njnt):
        t, adr = int(m.jnt_type[j]), int(m.jnt_qposadr[j])
        if t in (mujoco.mjtJoint.mjJNT_BALL, mujoco.mjtJoint.mjJNT_FREE):
            a = adr + (3 if t == mujoco.mjtJoint.mjJNT_FREE else 0)
            Q[:, a : a + 4] = rng.normal(size=(n, 4)) * rng.uniform(0.5, 2.0, (n, 1))  # not normalised
    return Q


def test_ball_and_free_joints_read_from_qpos(rng):
    """Without a coupling the tree reads ball and free quaternions from qpos (normalised)."""
    m = mujoco.MjModel.from_xml_string(FLOATING_XML)
    tree = treefk.build(m)
    assert tree.reads == "qpos" and tree.levels[0]["n_sph"] == 2  # both free joints at depth 1
    Q = _random_qpos(m, rng, 6)
    fk = jax.jit(jax.vmap(lambda x: treefk.kinematics(tree, x, jnp.zeros((0, 3)), jnp.zeros((0, 4)))))
    out = fk(jnp.asarray(Q, jnp.float32))
    d = mujoco.MjData(m)
    for i, q in enumerate(Q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(out[0][i], d.xpos, atol=2e-5)
        np.testing.assert_allclose(np.asarray(out[1][i]).reshape(-1, 9), d.xmat, atol=2e-5)
        np.testing.assert_allclose(out[2][i], d.site_xpos, atol=2e-5)
        np.testing.assert_allclose(out[4][i], d.geom_xpos, atol=2e-5)


def test_floating_base_and_ball_motors_against_c_mujoco(rng):
    """Free and ball joints as rotation-vector motors: poses and distances match C MuJoCo."""
    robot = nj.load_robot(FLOATING_XML, motors=["root", "shoulder", "twist", "wrist"])
    assert robot.motor_names == (
        "root:x",
        "root:y",
        "root:z",
        "root:rx",
        "root:ry",
        "root:rz",
        "shoulder:rx",
        "shoulder:ry",
        "shoulder:rz",
        "twist",
        "wrist",
    )
    assert robot.kinematics == "tree"
    np.testing.assert_allclose(robot.upper[6:9], 1.2)  # the ball joint's range bounds each component
    # the puck is held where the model puts it; the rest moves
    Q = robot.random_postures(rng, 24)
    check_against_mujoco(robot, nj.make_forward(robot), Q, nj.default_world(robot))


def test_held_joints_fold_into_fixed_offsets(rng):
    """Joints that are no motors are held (at ``hold``) and cost no tree node."""
    m = mujoco.MjModel.from_xml_string(FLOATING_XML)
    hold = _random_qpos(m, rng, 1)[0]
    robot = nj.load_robot(FLOATING_XML, motors=["wrist"], hold=hold)
    tree = kinematics._state(robot)["tree"]
    assert tree.n_nodes == 2 and len(tree.levels) == 1  # the world and the wrist
    Q = robot.random_postures(rng, 8)
    base = hold[:7].copy()
    base[3:7] /= np.linalg.norm(base[3:7])  # held quaternions are normalised
    np.testing.assert_allclose(robot.qpos(Q)[:, :7], np.tile(base, (8, 1)))
    check_against_mujoco(robot, nj.make_forward(robot), Q, nj.default_world(robot))


def test_rotation_vector_gradient_is_finite_at_zero(rng):
    """The floating base's rotation motors are differentiable at the held pose (r = 0)."""
    robot = nj.load_robot(FLOATING_XML, motors=["root", "wrist"])
    tip = robot.frame("tip")
    world = nj.default_world(robot)
    f = lambda q: nj.forward(robot, q, world, contacts=False).frame_pos[tip]
    J = np.asarray(jax.jacfwd(f)(jnp.zeros(robot.n_motors)))
    assert np.all(np.isfinite(J))
    eps = 1e-3
    fd = np.stack(
        [
            (np.asarray(f(jnp.zeros(7).at[k].set(eps))) - np.asarray(f(jnp.zeros(7).at[k].set(-eps)))) / (2 * eps)
            for k in range(7)
        ],
        -1,
    )
    np.testing.assert_allclose(J, fd, atol=2e-3)
    np.testing.assert_allclose(J[:, :3], np.eye(3), atol=1e-5)  # the position motors move the tip 1:1


def test_the_loop_mode_defaults_by_platform(monkeypatch):
    """Scans on the CPU (smaller programs, faster there), the unrolled depths on GPUs; the variable overrides."""
    monkeypatch.setattr(treefk, "_LOOP", None)
    assert treefk.default_loop("cpu") == "auto" and treefk.default_loop("gpu") == "unroll"
    monkeypatch.setattr(treefk, "_LOOP", "scan")
    assert treefk.default_loop("cpu") == treefk.default_loop("gpu") == "scan"


def test_a_program_can_choose_its_loop_mode(monkeypatch):
    """``loop_mode`` sets the mode of what is traced inside it (over the variable and the platform), and only there."""
    monkeypatch.setattr(treefk, "_LOOP", "unroll")
    with treefk.loop_mode("scan"):
        assert treefk.default_loop("gpu") == "scan"
        with treefk.loop_mode("auto"):
            assert treefk.default_loop("cpu") == "auto"
        assert treefk.default_loop("cpu") == "scan"
    assert treefk.default_loop("cpu") == "unroll"
    with pytest.raises(ValueError, match="loop must be one of"):
        with treefk.loop_mode("sideways"):
            pass
