"""Models as they come from other packages (issue 23, item 4): no name, no camera, unnamed geoms and keyframes.

``tests/assets/bare_arm.xml`` is such a model: a three-joint arm with an
unnamed block its zero posture passes through, and one unnamed keyframe
clear of it. Loading it (names, keyframes, the home posture's collision
warning) needs no compile; the end-to-end test runs ``trm build``, ``plan``
and ``render`` on a tiny map of it.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import ngik_jax as nj

BARE = Path(__file__).resolve().parent / "assets" / "bare_arm.xml"
KEYFRAME = [0.0, -0.6, 0.6]  # the model's only keyframe (unnamed)


def load(**kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = nj.load_robot(BARE, **kw)
    return robot, [w for w in caught if issubclass(w.category, nj.HomeCollisionWarning)]


# ------------------------------------------------------------------ names


def test_an_unnamed_model_is_named_after_its_file_and_unnamed_geoms_after_their_bodies():
    robot, _ = load()
    assert robot.mj_model.names.startswith(b"MuJoCo Model\0")  # MuJoCo's own default
    assert robot.name == "bare_arm"
    assert robot.geom_names == ("world:geom0", "world:geom1", "base:geom0", "upper:geom0", "fore:geom0")
    assert "fore:geom0|world:geom1" in robot.pairs.names  # the forearm against the block
    assert not any(part.isdigit() for name in robot.pairs.names for part in name.split("|"))
    assert robot.geom("upper:geom0") == 3 and robot.geom("fore:geom0") == 4
    with pytest.raises(nj.UnknownNameError, match="did you mean 'fore:geom0'"):
        robot.geom("fore:geom1")
    # a name the model gives wins, for the model and its geoms; an XML string without one is "model"
    xml = (
        BARE.read_text()
        .replace("<mujoco>", '<mujoco model="named">')
        .replace('<geom type="box"', '<geom name="block" type="box"')
    )
    named = nj.load_robot(xml, home=KEYFRAME)
    assert named.name == "named" and "fore:geom0|block" in named.pairs.names
    assert nj.load_robot(BARE.read_text(), home=KEYFRAME).name == "model"


# -------------------------------------------------------------- keyframes


def test_the_only_keyframe_is_home_when_none_is_given_and_the_summary_says_so():
    robot, caught = load()
    np.testing.assert_allclose(robot.home, KEYFRAME)
    assert robot.home_source == "keyframe #0, the model's only keyframe"
    assert "home: keyframe #0, the model's only keyframe" in robot.summary()
    assert robot.home_contacts == () and caught == []  # the keyframe is clear of the block


@pytest.mark.parametrize("ref", [0, np.int64(0), "#0"])
def test_hold_and_home_take_a_keyframe_by_index(ref):
    robot, _ = load(motors=["yaw", "elbow"], hold=ref, home=ref)
    np.testing.assert_allclose(robot.home, [0.0, 0.6])  # the motors' entries of the keyframe
    np.testing.assert_allclose(robot.coupling.b, [0.0, -0.6, 0.0])  # the shoulder held at the keyframe's
    assert robot.home_source == "keyframe #0"


def test_hold_and_home_take_a_keyframe_by_name():
    xml = BARE.read_text().replace("<key ", '<key name="ready" ')
    robot = nj.load_robot(xml, motors=["elbow"], hold="ready", home="ready")
    np.testing.assert_allclose(robot.home, [0.6])
    assert robot.home_source == "keyframe 'ready'"
    assert nj.load_robot(xml).home_source == "keyframe 'ready', the model's only keyframe"


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(hold=""), r"hold: unknown keyframe ''; valid names: '#0'"),
        (dict(home="home"), r"home: unknown keyframe 'home'; valid names: '#0'"),
        (dict(hold="#1"), r"hold: unknown keyframe '#1'; did you mean '#0'"),
        (dict(hold=1), r"hold: keyframe index 1 is out of range: the model has 1 \(0\.\.0: #0\)"),
        (dict(home=-1), r"home: keyframe index -1 is out of range"),
    ],
)
def test_unknown_keyframes_are_listed_by_index_when_unnamed(kw, match):
    with pytest.raises(nj.UnknownNameError, match=match) as exc:
        nj.load_robot(BARE, **kw)
    assert "''?" not in str(exc.value)  # no "did you mean ''?"


def test_a_keyframe_home_needs_joint_motors_and_a_model_with_keyframes():
    with pytest.raises(nj.InvalidParameterError, match="with a coupling the motors are no joints"):
        nj.load_robot(BARE, coupling=(["a"], np.ones((3, 1)), np.zeros(3)), home=0)
    with pytest.raises(nj.UnknownNameError, match="the model has no keyframe"):
        nj.load_robot(nj.robots.models.path(nj.robots.TWO_LINK_ARM), hold=0)


# --------------------------------------------------- home in collision


def test_a_home_in_collision_is_warned_about_with_the_penetrating_pairs():
    robot, caught = load(home=[0.0, 0.0, 0.0])  # the forearm through the block
    assert robot.home_contacts == ("fore:geom0|world:geom1",)
    assert len(caught) == 1
    message = str(caught[0].message)
    assert "robot 'bare_arm'" in message and "in collision" in message and "fore:geom0|world:geom1" in message
    assert "home: given; in collision: 1 contact pair penetrates (fore:geom0|world:geom1)" in robot.summary()
    # without keyframes the default home is the clipped zero posture: in collision here, and said so
    xml = BARE.read_text().replace('<key qpos="0 -0.6 0.6"/>', "")
    with pytest.warns(nj.HomeCollisionWarning, match="the zero posture, clipped to the motor limits"):
        nj.load_robot(xml)


MAP_TOML = f"""
[robot]
model = "{BARE}"
hold = 0
home = 0

[map]
name = "tip_xz"
lower = [0.25, 0.45]
upper = [0.40, 0.60]
spacing = 0.07

[task]
kind = "position"
frame = "tip"
mask = [1, 0, 1]

[cost.home]
kind = "home_posture"
weight = 2.0

[cost.collision]
kind = "collision"
"""


def test_a_map_file_takes_keyframes_by_index_for_hold_and_home():
    from roadmap import spec_file

    spec = spec_file.loads(MAP_TOML)
    np.testing.assert_allclose(spec.robot.home, KEYFRAME)
    assert spec.robot.home_source == "keyframe #0"
    with pytest.raises(nj.UnknownNameError, match="home: unknown keyframe 'ready'; valid names: '#0'"):
        spec_file.loads(MAP_TOML.replace("home = 0", 'home = "ready"'))
    with pytest.warns(nj.HomeCollisionWarning, match="fore:geom0|world:geom1"):
        spec_file.loads(MAP_TOML.replace("home = 0", "home = [0.0, 0.0, 0.0]"))


# ------------------------------------------------------------- pictures


def test_a_model_without_cameras_is_drawn_with_the_free_camera(tmp_path):
    from roadmap import render

    robot, _ = load()
    assert robot.mj_model.ncam == 0
    assert render.camera_names(robot.mj_model) == ("free",) and render.default_camera(robot.mj_model) == "free"
    q = np.stack([robot.home, [0.8, -1.4, 0.0]])  # the keyframe; turned, the arm raised
    for backend in ("auto", "matplotlib"):
        frames = render.render_frames(robot, q, size=(96, 72), backend=backend, quality="fast")
        assert frames.shape == (2, 72, 96, 3) and frames[0].std() > 10, backend
        changed = np.abs(frames[0].astype(int) - frames[1]).sum(-1) > 30
        assert changed.mean() > 0.01, backend  # the arm moved (one view for both postures)
    grid = render.render_postures(robot, q, tmp_path / "two.png", size=(96, 72), quality="fast")  # the default
    assert grid.shape == (72, 192, 3)
    with pytest.raises(nj.UnknownNameError, match=r"unknown camera 'front'; valid names: 'free'"):
        render.render_frames(robot, q, camera="front")
    with pytest.raises(nj.UnknownNameError, match=r"camera id 0 out of range: the model has 0 \(cameras: 'free'\)"):
        render.render_frames(robot, q, camera=0)


def test_camera_lists_name_the_models_own_cameras_and_free():
    from roadmap import render, spec_file

    robot, _ = load()
    assert spec_file.cameras(robot, "both") == ["free"] and spec_file.cameras(robot, "free") == ["free"]
    xml = BARE.read_text().replace("<worldbody>", '<worldbody><camera name="top" pos="0 0 2"/><camera pos="1 0 1"/>')
    one = nj.load_robot(xml)
    assert render.camera_names(one.mj_model) == ("top", "#1", "free")
    assert spec_file.cameras(one, "both") == ["top", 1] and spec_file.cameras(one, "#1") == ["#1"]
    assert render.camera_id(one.mj_model, "#1") == 1 and render.camera_id(one.mj_model, "free") == -1
    with pytest.raises(nj.UnknownNameError, match=r"did you mean 'top'"):
        spec_file.cameras(one, "tpo")
    icub = nj.robots.icub("table")
    assert spec_file.cameras(icub, "both") == ["front", "side"]
    with pytest.raises(nj.UnknownNameError, match=r"'front', 'free'|did you mean 'front'"):
        spec_file.cameras(icub, "frnt")


# ------------------------------------------------------ trm, end to end


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """``trm build`` of a tiny map of the bare arm (its zero posture in collision: home given as it)."""
    from roadmap.cli import main

    folder = tmp_path_factory.mktemp("bare")
    toml = folder / "bare.toml"
    toml.write_text(MAP_TOML.replace("home = 0", "home = [0.0, -0.6, 0.6]"))
    out = folder / "out"
    with pytest.MonkeyPatch.context() as mp:
        import io
        import sys

        err = io.StringIO()
        mp.setattr(sys, "stderr", err)
        code = main(["build", str(toml), "--out", str(out), "--nodes", "4", "--quiet", "--connect-k", "3"])
    return code, out, err.getvalue(), toml


def test_trm_build_on_a_model_without_cameras(built):
    code, out, err, _ = built
    assert code == 0, err
    assert (out / "tip_xz.trm").exists() and (out / "tip_xz_map.png").exists()
    from roadmap import load as load_map

    rm = load_map(out / "tip_xz.trm")
    assert rm.meta.model_name == "bare_arm" and len(rm) >= 2


def test_trm_build_prints_a_home_in_collision(tmp_path, capsys):
    from roadmap.cli import main

    toml = tmp_path / "bad_home.toml"
    toml.write_text(MAP_TOML.replace("home = 0", "home = [0.0, 0.0, 0.0]"))
    code = main(["build", str(toml), "--out", str(tmp_path), "--nodes", "1", "--quiet", "--connect-k", "1"])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("trm: warning:")]
    assert code == 0, err
    assert len(lines) == 1 and "home posture (given as home=) is in collision" in lines[0], err
    assert "fore:geom0|world:geom1" in lines[0] and "Traceback" not in err


def test_trm_plan_and_render_on_a_model_without_cameras(built, capsys, tmp_path, monkeypatch):
    import imageio.v3 as iio

    from roadmap import load as load_map
    from roadmap.cli import main

    _, out, _, _ = built
    mapfile = out / "tip_xz.trm"
    goal = load_map(mapfile).tasks["tip_xz"][-1]
    goal_arg = f"{goal[0]:.4f},{goal[1]:.4f}"
    capsys.readouterr()
    code = main(["plan", str(mapfile), "--goal", goal_arg, "--out", str(tmp_path), "--quiet"])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    assert "plan:" in stdout and str(tmp_path / "plan.gif") in stdout and "trm: " not in err
    assert iio.imread(tmp_path / "plan_postures.png").std() > 10  # drawn with the free camera

    code = main(["plan", str(mapfile), "--goal", goal_arg, "--out", str(tmp_path), "--quiet", "--camera", "front"])
    err = capsys.readouterr().err
    assert code == 2 and "unknown camera 'front'; valid names: 'free'" in err  # refused before planning

    def broken(*args, **kwargs):
        raise RuntimeError("no way to draw")

    monkeypatch.setattr("roadmap.render.render_postures", broken)
    code = main(["plan", str(mapfile), "--goal", goal_arg, "--out", str(tmp_path / "p2"), "--quiet"])
    stdout, err = capsys.readouterr()
    assert code == 0 and "plan:" in stdout  # the plan, whatever becomes of the pictures
    assert "trm: warning: cannot draw the postures along the plan: no way to draw" in err
    assert "postures along the plan" not in stdout and str(tmp_path / "p2" / "plan.gif") in stdout
    monkeypatch.undo()

    code = main(["render", str(mapfile), "--out", str(tmp_path), "--quiet", "--camera", "free"])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    assert iio.imread(tmp_path / "tip_xz_nodes.png").std() > 10 and "tip_xz_map.png" in stdout
