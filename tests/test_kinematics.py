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
    assert robot.kinematics == "mjx"  # it has a free joint
    fk = nj.make_forward(robot)
    Q = robot.random_postures(rng, 16)
    _check_against_mujoco(robot, fk, Q, nj.default_world(robot))


def test_penetration_count_matches_mj_collision(toy, toy_fk):
    q = np.array([[0.0, 0.0, 0.25]])  # the last link dips 1 cm into the table edge
    world = nj.default_world(toy)
    P = toy_fk(jnp.asarray(q, jnp.float32), world)
    m, d = _c_mujoco(toy, q[0], world)
    mujoco.mj_forward(m, d)
    penetrating = {(min(c.geom1, c.geom2), max(c.geom1, c.geom2)) for c in d.contact[: d.ncon] if c.dist < 0}
    assert len(penetrating) >= 1
    assert int(P.n_penetrating[0]) == len(penetrating)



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
    Q = jnp.asarray(prim.random_postures(rng, 32), jnp.float32)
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
