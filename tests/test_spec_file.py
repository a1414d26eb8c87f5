"""Map files (roadmap.spec_file): a task map for any robot in a small TOML file.

The loader on a small arm written to a temporary folder (what each table and
key becomes, and the one-line errors), the example shipped in docs/ (a robot
from a registry package), and ``trm build`` / ``plan`` / ``render`` end to end
on a map file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ngik_jax as nj
from roadmap import load, spec_file
from roadmap.cli import main

ROOT = Path(__file__).resolve().parents[1]

ARM_XML = """
<mujoco model="toml_arm">
  <compiler angle="radian"/>
  <worldbody>
    <camera name="overview" pos="0.4 -1.2 0.9" xyaxes="1 0 0 0 0.6 0.8"/>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="base" pos="0 0 0.3">
      <joint name="yaw" axis="0 0 1" range="-2 2"/>
      <geom name="l0" type="capsule" fromto="0 0 0 0.25 0 0" size="0.03"/>
      <body name="elbow" pos="0.25 0 0">
        <joint name="pitch" axis="0 1 0" range="-2 2"/>
        <joint name="spare" axis="1 0 0" range="-1 1"/>
        <geom name="l1" type="cylinder" fromto="0 0 0 0.2 0 0" size="0.025"/>
        <site name="tip" pos="0.2 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

ARM_TOML = """
[robot]
model = "arm.xml"
motors = ["yaw", "pitch"]
home = {pitch = 0.3}

[map]
name = "tip_xy"
lower = [0.1, -0.3]
upper = [0.4, 0.3]
spacing = 0.12
description = "the tip over the floor"

[task]
kind = "position"
frame = "tip"
mask = [1, 1, 0]

[cost.home]
kind = "home_posture"
weight = 2.0

[cost.height]
kind = "position"
frame = "tip"
target = [0.0, 0.0, 0.24]
mask = [0, 0, 1]
weight = 1000.0

[cost.collision]
kind = "collision"
"""


@pytest.fixture()
def arm_dir(tmp_path):
    (tmp_path / "arm.xml").write_text(ARM_XML)
    (tmp_path / "arm.toml").write_text(ARM_TOML)
    return tmp_path


def test_a_map_file_becomes_a_map_spec(arm_dir):
    spec = spec_file.load(arm_dir / "arm.toml")
    assert spec.name == "tip_xy" and spec.spacing == 0.12 and spec.description == "the tip over the floor"
    np.testing.assert_allclose(spec.lower, [0.1, -0.3])
    np.testing.assert_allclose(spec.upper, [0.4, 0.3])
    robot = spec.robot
    assert robot.motor_names == ("yaw", "pitch") and robot.kinematics == "tree"  # "spare" is held
    np.testing.assert_allclose(robot.home, [0.0, 0.3])  # a table sets single motors
    assert spec.cost.names == ("home", "height", "collision")
    assert spec.cost.terms["home"].weight == 2.0 and spec.cost.terms["height"].weight == 1000.0
    assert spec.task.dim == 2 and spec.scene.endswith("arm.xml")
    # --spacing replaces the file's
    assert spec_file.load(arm_dir / "arm.toml", spacing=0.05).spacing == 0.05


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda t: t.replace("[map]", "[mapp]"), r"no table \[mapp\]"),
        (lambda t: t.replace('name = "tip_xy"', 'name = "tip_xy"\nspeed = 2'), r"\[map\] has no key 'speed'"),
        (lambda t: t.replace('kind = "home_posture"', 'kind = "home_pose"'), r"did you mean 'home_posture'"),
        (lambda t: t.replace("weight = 2.0", "weigth = 2.0"), r"'home' \(home_posture\) takes no argument 'weigth'"),
        (
            lambda t: t.replace('frame = "tip"\nmask = [1, 1, 0]', 'frame = "tpi"\nmask = [1, 1, 0]'),
            r"did you mean 'tip'",
        ),
        (lambda t: t.replace("spacing = 0.12\n", ""), r"\[map\] needs 'spacing'"),
        (lambda t: t.replace('"pitch"]', '"pitch", "roll"]'), r"no joint named 'roll'|joint 'roll'"),
        (lambda t: t.replace('model = "arm.xml"', 'model = "nowhere.xml"'), r"not found"),
        (
            lambda t: t.replace('model = "arm.xml"', 'model = "arm.xml"\npackage = "no_such_package_here"'),
            r"package 'no_such_package_here' is not installed",
        ),
        (lambda t: t + "\n[cost.bad\n", r"not valid TOML"),
    ],
)
def test_mistakes_are_one_clear_error(arm_dir, edit, match):
    (arm_dir / "bad.toml").write_text(edit(ARM_TOML))
    with pytest.raises(nj.NGIKError, match=match):
        spec_file.load(arm_dir / "bad.toml")


@pytest.mark.parametrize(
    "edit, error, match",
    [
        (lambda t: t.replace("weight = 2.0", 'weight = "2.0"'), nj.InvalidParameterError, "weight of term"),
        (lambda t: t.replace("spacing = 0.12", 'spacing = "wide"'), nj.InvalidParameterError, "spacing"),
        (lambda t: t.replace("upper = [0.4, 0.3]", "upper = [0.4]"), nj.ShapeError, "upper"),
        (lambda t: t.replace("home = {pitch = 0.3}", 'home = {pitch = "up"}'), nj.InvalidParameterError, "home.pitch"),
        (lambda t: t.replace("home = {pitch = 0.3}", "home = [9.0, 0.0]"), nj.InvalidParameterError, "home"),
        (lambda t: t.replace("mask = [0, 0, 1]", 'mask = "z"'), nj.NGIKError, "mask"),
    ],
    ids=["weight", "spacing", "bounds", "home table", "home beyond", "mask"],
)
def test_value_errors_name_the_file(arm_dir, edit, error, match):
    """Issue 26: a wrong value the constructors refuse (load_robot, the costs, MapSpec) did not name the file."""
    (arm_dir / "bad.toml").write_text(edit(ARM_TOML))
    with pytest.raises(error, match=match) as info:
        spec_file.load(arm_dir / "bad.toml")
    assert str(info.value).startswith("map file ") and "bad.toml" in str(info.value), info.value


def test_the_documented_example_loads_a_registry_robot():
    """docs/examples/humanoid_cmu_reach.toml: dm_control's CMU humanoid, unedited."""
    pytest.importorskip("dm_control")
    spec = spec_file.load(ROOT / "docs" / "examples" / "humanoid_cmu_reach.toml")
    robot = spec.robot
    assert robot.name == "humanoid_CMU" and robot.n_motors == 21
    assert robot.kinematics == "tree" and robot.contacts == "primitive"  # the free root is held
    assert len(robot.dropped_pairs.geom1) > 200  # pairs the torso and right arm cannot move
    assert spec.task.dim == 2 and spec.cost.names == ("home", "collision")
    text = (ROOT / "docs" / "map_files.md").read_text()
    assert "humanoid_cmu_reach.toml" in text


def test_trm_builds_plans_and_draws_a_map_file(arm_dir, capsys):
    out = arm_dir / "out"
    assert (
        main(["build", str(arm_dir / "arm.toml"), "--out", str(out), "--nodes", "4", "--quiet", "--connect-k", "3"])
        == 0
    )
    mapfile = out / "tip_xy.trm"
    assert mapfile.exists() and (out / "tip_xy_map.png").exists()
    rm = load(mapfile)
    assert rm.map_names == ("tip_xy",) and len(rm) >= 2
    info = rm.meta.info["trm"]
    assert info["spec_toml"] == ARM_TOML  # the file is stored: plan and render rebuild the spec from it
    goal = np.asarray(rm.tasks["tip_xy"])[-1]
    capsys.readouterr()
    assert main(["plan", str(mapfile), "--goal", f"{goal[0]:.3f},{goal[1]:.3f}", "--quiet"]) == 0
    assert (out / "plan_map.png").exists() and (out / "plan.gif").exists()
    assert main(["render", str(mapfile), "--quiet"]) == 0
    assert (out / "tip_xy_nodes.png").exists()
    assert "plan:" in capsys.readouterr().out
