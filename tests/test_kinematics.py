"""Kinematics and contacts against C MuJoCo (the oracle), and model loading."""

from __future__ import annotations

import os

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco_oracle import c_mujoco as _c_mujoco
from mujoco_oracle import check_against_mujoco as _check_against_mujoco

import ngik_jax as nj


def test_toy_known_pose(toy, toy_fk):
    P = toy_fk(jnp.zeros((1, 3)), nj.default_world(toy))
    np.testing.assert_allclose(P.frame_pos[0, toy.frame("tip")], [0.9, 0.0, 0.5], atol=1e-6)
    # the tip site's z axis points along the last link
    np.testing.assert_allclose(P.frame_rot[0, toy.frame("tip")][:, 2], [1, 0, 0], atol=1e-6)


def test_toy_against_c_mujoco(toy, toy_fk, rng):
    Q = toy.random_postures(rng, 48)
    world = nj.move(toy, nj.default_world(toy), "ball", pos=(0.5, 0.2, 0.45))
    P, _, _ = _check_against_mujoco(toy, toy_fk, Q, world)
    assert np.any(np.asarray(P.n_penetrating) > 0), "random postures should hit the table sometimes"


def test_third_party_humanoid_against_c_mujoco(rng):
    """A model nobody here wrote: dm_control's humanoid (free joint, capsules, spheres, plane)."""
    dm_control = pytest.importorskip("dm_control")
    path = os.path.join(os.path.dirname(dm_control.__file__), "suite", "humanoid.xml")
    robot = nj.load_robot(path)
    assert robot.name == "humanoid" and robot.n_motors == 21 and robot.contacts == "primitive"
    assert robot.kinematics == "tree"  # its free joint held at qpos0
    fk = nj.make_forward(robot)
    Q = robot.random_postures(rng, 16)
    _check_against_mujoco(robot, fk, Q, nj.default_world(robot))


def test_floating_base_motors_against_c_mujoco(rng):
    """The humanoid's free root as six motors (position offset + rotation vector) on the tree path."""
    dm_control = pytest.importorskip("dm_control")
    path = os.path.join(os.path.dirname(dm_control.__file__), "suite", "humanoid.xml")
    robot = nj.load_robot(path, motors=["root", "abdomen_z", "right_hip_y", "left_shoulder1"])
    assert robot.motor_names[:6] == ("root:x", "root:y", "root:z", "root:rx", "root:ry", "root:rz")
    assert robot.kinematics == "tree" and robot.coupling.rotations[0].qpos_adr == 3
    np.testing.assert_allclose(robot.lower[:6], [-1, -1, -1, -np.pi, -np.pi, -np.pi])
    # the home posture is the held pose (qpos0)
    np.testing.assert_allclose(robot.qpos(robot.home)[:7], robot.mj_model.qpos0[:7], atol=1e-12)
    Q = robot.random_postures(rng, 12)
    Q[0, 3:6] = 0.0  # no rotation (the small-angle branch)
    Q[1, 3:6] = [1e-4, -2e-4, 5e-5]
    _check_against_mujoco(robot, nj.make_forward(robot), Q, nj.default_world(robot))


def test_penetration_count_matches_mj_collision(toy, toy_fk):
    q = np.array([[0.0, 0.0, 0.25]])  # the last link dips 1 cm into the table edge
    world = nj.default_world(toy)
    P = toy_fk(jnp.asarray(q, jnp.float32), world)
    m, d = _c_mujoco(toy, q[0], world)
    mujoco.mj_forward(m, d)
    penetrating = {(min(c.geom1, c.geom2), max(c.geom1, c.geom2)) for c in d.contact[: d.ncon] if c.dist < 0}
    assert len(penetrating) >= 1
    assert int(P.n_penetrating[0]) == len(penetrating)


def test_host_frame_position_matches_the_batched_kinematics(toy, toy_fk, rng):
    """``Robot.frame_position`` (C MuJoCo, one posture, no JAX) gives what ``forward`` gives, site or body."""
    Q = toy.random_postures(rng, 8)
    P = toy_fk(jnp.asarray(Q, jnp.float32), nj.default_world(toy))
    for i, q in enumerate(Q):
        for name in ("tip", "link2"):  # a site, a body
            np.testing.assert_allclose(toy.frame_position(q, name), P.frame_pos[i, toy.frame(name)], atol=1e-6)
    with pytest.raises(nj.ShapeError):
        toy.frame_position(Q[:2], "tip")  # one posture, not a batch
    with pytest.raises(nj.UnknownNameError):
        toy.frame_position(Q[0], "tpi")


def test_frame_lookup_errors(toy):
    assert toy.frame("tip") == toy.frame("site:tip")
    with pytest.raises(nj.UnknownNameError, match="did you mean 'tip'"):
        toy.frame("tpi")
    with pytest.raises(nj.UnknownNameError, match="world object"):
        toy.mocap("chair")
    with pytest.raises(nj.UnknownNameError):
        toy.motor("j9")


def test_posture_validation(toy):
    with pytest.raises(nj.ShapeError, match=r"\(\.\.\., 3\)"):
        toy.check_posture(np.zeros(4))
    with pytest.raises(nj.InvalidParameterError, match="NaN"):
        toy.check_posture([0.0, np.nan, 0.0])
    np.testing.assert_allclose(toy.clip([9.0, 0.0, -9.0]), [3.0, 0.0, -2.5])


@pytest.mark.parametrize(
    "source, match",
    [
        ("<mujoco><worldbody><body><geom type='sphere'/></body></worldbody>", "malformed"),
        ("/nonexistent/robot.xml", "not found"),
        ("<mujoco><worldbody><geom type='sphere' size='1'/></worldbody></mujoco>", "no hinge or slide"),
        (42, "path, an XML string"),
    ],
)
def test_bad_models(source, match):
    with pytest.raises(nj.ModelError, match=match):
        nj.load_robot(source)


def test_bad_coupling_and_limits():
    xml = "<mujoco><worldbody><body><joint name='a'/><geom size='.1'/></body></worldbody></mujoco>"
    with pytest.raises(nj.ShapeError, match="coupling"):
        nj.load_robot(xml, coupling=(("m0", "m1"), np.zeros((1, 1)), np.zeros(1)))
    with pytest.raises(nj.InvalidParameterError, match="lower > upper"):
        nj.load_robot(xml, lower=[1.0], upper=[0.0])
    with pytest.raises(nj.InvalidParameterError, match="contacts"):
        nj.load_robot(xml, contacts="bullet")


def test_model_hash_changes_with_kinematics():
    xml = "<mujoco><worldbody><body pos='0 0 {z}'><joint name='a'/><geom size='.1'/></body></worldbody></mujoco>"
    h1 = nj.load_robot(xml.format(z=0)).model_hash
    assert h1 == nj.load_robot(xml.format(z=0)).model_hash
    assert h1 != nj.load_robot(xml.format(z=0.1)).model_hash


def test_mjx_contact_path_agrees_with_primitive(rng):
    """MJX's general collision pipeline and the primitive path agree on who touches.

    MJX reports a pair's distance only below its margin (0 here; 1.0 m above), so the
    comparison is on penetration, away from grazing contacts and crossing cores (the
    depth of a penetrating capsule-box pair is defined differently by the two).
    """
    from conftest import TOY_XML

    prim = nj.load_robot(TOY_XML, contacts="primitive")
    mjxr = nj.load_robot(TOY_XML, contacts="mjx")
    assert mjxr.contacts == "mjx"
    Q = jnp.asarray(prim.random_postures(np.random.default_rng(5), 64), jnp.float32)  # its own stream
    a = np.asarray(nj.make_forward(prim)(Q, nj.default_world(prim)).contact_dist)
    b = np.asarray(nj.make_forward(mjxr)(Q, nj.default_world(mjxr)).contact_dist)
    clear = (np.abs(a) > 2e-3) & (a > -0.04 + 1e-4)  # radii sum 0.04: cores apart
    assert np.any(clear & (a < 0)) and np.any(clear & (a > 0))
    np.testing.assert_array_equal(a[clear] < 0, b[clear] < 0)


def test_mjx_kinematics_path_agrees_with_c_mujoco(rng):
    """The MJX kinematics path (used for free and ball joints) also matches C MuJoCo."""
    from conftest import TOY_XML

    robot = nj.load_robot(TOY_XML, kinematics="mjx")
    assert robot.kinematics == "mjx"
    _check_against_mujoco(robot, nj.make_forward(robot), robot.random_postures(rng, 8), nj.default_world(robot))


# A two-motor arm, a static post and stub in the world, a mocap ball, a crate
# on a free joint and a body two held hinges away from the first link: the
# held joints are no motors, so the crate stays fixed in the world and that
# body fixed on the first link.
CONSTANT_PAIRS_XML = """
<mujoco model="constant_pairs">
  <worldbody>
    <geom name="post" type="capsule" fromto="0.3 0.3 0 0.3 0.3 0.5" size="0.02"/>
    <geom name="stub" type="sphere" pos="-0.3 0.3 0.2" size="0.03"/>
    <body name="l1" pos="0 0 0.3">
      <joint name="j1" axis="0 0 1"/>
      <geom name="g1" type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
      <body name="l1b" pos="0.2 0 0">
        <geom name="g1b" type="capsule" fromto="0 0 0 0.1 0 0" size="0.02"/>
        <body name="l2" pos="0.1 0 0">
          <joint name="j2" axis="0 1 0"/>
          <geom name="g2" type="capsule" fromto="0 0 0 0.2 0 0" size="0.02"/>
        </body>
      </body>
      <body name="l3" pos="0 0.1 0">
        <joint name="held1" axis="0 0 1"/>
        <geom name="g3" type="sphere" size="0.03"/>
        <body name="l4" pos="0 0.1 0">
          <joint name="held2" axis="1 0 0"/>
          <geom name="g4" type="sphere" size="0.03"/>
        </body>
      </body>
    </body>
    <body name="ball" mocap="true" pos="0.4 0 0.3">
      <geom name="gball" type="sphere" size="0.05"/>
    </body>
    <body name="crate" pos="-0.4 0 0.1">
      <freejoint name="crate"/>
      <geom name="gcrate" type="box" size="0.05 0.05 0.05"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_pairs_the_motors_cannot_move_are_dropped(rng):
    robot = nj.load_robot(CONSTANT_PAIRS_XML, motors=["j1", "j2"])
    m = robot.mj_model
    kept = set(robot.pairs.names)
    dropped = set(robot.dropped_pairs.names)
    # all MuJoCo's pairs are accounted for, once
    from ngik_jax.loading import _pairs

    assert not kept & dropped and kept | dropped == set(_pairs(m).names)
    # carried by the same moving body, or both fixed in the world
    assert dropped == {"g4|g1", "g4|g1b", "post|gcrate", "stub|gcrate"}
    assert "gball|g1" in kept and "gball|post" in kept  # a world object moves with the World
    assert "g2|gcrate" in kept and "g3|g2" in kept
    # with every hinge a motor (the default) only the crate's pairs with the world stay fixed
    assert set(nj.load_robot(CONSTANT_PAIRS_XML).dropped_pairs.names) == {"post|gcrate", "stub|gcrate"}
    d = mujoco.MjData(m)
    dist = []
    for q in robot.random_postures(rng, 6):
        d.qpos[:] = robot.qpos(q)
        mujoco.mj_kinematics(m, d)
        dist.append(
            [
                [mujoco.mj_geomDistance(m, d, a, b, 10.0, None) for a, b in zip(p.geom1, p.geom2)]
                for p in (robot.pairs, robot.dropped_pairs)
            ]
        )
    kept_d = np.array([k for k, _ in dist])
    drop_d = np.array([x for _, x in dist])
    np.testing.assert_allclose(drop_d, np.tile(drop_d[0], (len(drop_d), 1)), atol=1e-9)  # constant
    # every pair kept moves with the motors, but for world object vs. world geoms (the World moves those)
    robot_pairs = [
        i
        for i, nm in enumerate(robot.pairs.names)
        if not ("gball" in nm and ("post" in nm or "stub" in nm or "gcrate" in nm))
    ]
    assert len(robot_pairs) == robot.npair - 3
    assert np.all(np.ptp(kept_d[:, robot_pairs], axis=0) > 1e-6)
    assert "dropped" in robot.summary()


def test_no_silent_slow_path():
    """A geom the library cannot handle sends contacts to MJX with a warning naming it."""
    xml = """<mujoco><asset><hfield name="h" nrow="3" ncol="3" size="1 1 0.1 0.1"/></asset>
      <worldbody><geom name="terrain" type="hfield" hfield="h"/>
      <body pos="0 0 1"><joint name="z" type="slide" axis="0 0 1"/><geom name="ball" size=".1"/></body>
      </worldbody></mujoco>"""
    with pytest.warns(nj.SlowPathWarning, match=r"terrain \(hfield\).*MJX.*compile"):
        robot = nj.load_robot(xml)
    assert robot.contacts == "mjx" and robot.kinematics == "tree" and "terrain (hfield)" in robot.summary()
    with pytest.raises(nj.ModelError, match=r"terrain \(hfield\)"):
        nj.load_robot(xml, contacts="primitive")
    # without contacts, MJX is never set up (the tree path does the kinematics)
    P = nj.make_forward(robot, contacts=False)(jnp.zeros((2, 1)), nj.default_world(robot))
    np.testing.assert_allclose(P.frame_pos[:, -1, 2], 1.0)
    cache = robot._device_cache
    assert cache["mx"] is None and "mjx_pair_of_contact" not in cache


def test_motor_and_hold_errors():
    with pytest.raises(nj.UnknownNameError, match="joint"):
        nj.load_robot(CONSTANT_PAIRS_XML, motors=["j1", "j9"])
    with pytest.raises(nj.InvalidParameterError, match="twice"):
        nj.load_robot(CONSTANT_PAIRS_XML, motors=["j1", "j1"])
    with pytest.raises(nj.InvalidParameterError, match="not both"):
        nj.load_robot(CONSTANT_PAIRS_XML, motors=["j1"], coupling=(["a"], np.zeros((3, 1)), np.zeros(3)))
    with pytest.raises(nj.ShapeError, match="hold"):
        nj.load_robot(CONSTANT_PAIRS_XML, hold=[0.0])
    with pytest.raises(nj.UnknownNameError, match="keyframe"):
        nj.load_robot(CONSTANT_PAIRS_XML, hold="stand")
    hold = np.r_[0.0, 0.5, 0.25, -0.5, -0.4, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0]
    held = nj.load_robot(CONSTANT_PAIRS_XML, motors=["j1"], hold=hold)
    np.testing.assert_allclose(held.qpos(np.array([0.1])), np.r_[0.1, hold[1:]])
