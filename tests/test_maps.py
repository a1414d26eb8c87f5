"""The paper's figure-6 maps on the iCub: every spec builds, and small maps grow.

Small builds (4 problems a round, population 32, 1000 evaluations of search a solve and the polish,
3 rounds, no edges) of maps (a) reach, (c) bimanual, (i) reach in the
obstacle scene and (j) unscrewing. Each compiles its own solver, which is
what this file's time goes to, so only (a) is in the default run (``-m slow``
runs the others). The nodes are checked with C MuJoCo: the task
vectors are what the postures give, no declared pair penetrates, and the
map's own constraint (hand height, hand gap, pinch) roughly holds.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from scipy.spatial import cKDTree

import ngik_jax as nj
from roadmap import maps
from roadmap.grower import Grower
from roadmap.settings import GrowSettings
from roadmap.spec import MapSpec

SMALL = GrowSettings(problems_per_round=4, popsize=32, max_evals=2920, patience_evals=500, max_rounds=3, connect_k=0)


def site_positions(robot, q: np.ndarray, world, names) -> dict[str, np.ndarray]:
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos(q)
    d.mocap_pos[:] = np.asarray(world.mocap_pos)
    d.mocap_quat[:] = np.asarray(world.mocap_quat)
    mujoco.mj_kinematics(m, d)
    dist = np.array(
        [mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a, b in zip(robot.pairs.geom1, robot.pairs.geom2)]
    )
    return {n: d.site(n).xpos.copy() for n in names} | {"_min_dist": dist.min()}


def test_every_map_of_the_registry_is_a_valid_spec():
    assert list(maps.MAPS) == [
        "reach",
        "hand_rotation",
        "bimanual",
        "box_vertical",
        "box_head",
        "box_horizontal",
        "push_forward",
        "push_sideways",
        "reach_obstacle",
        "unscrew",
    ]
    for name, make in maps.MAPS.items():
        spec = make()
        assert isinstance(spec, MapSpec) and spec.name == name
        assert spec.lower.shape == spec.upper.shape == (spec.task_dim,)
        assert np.all(spec.lower < spec.upper) and spec.spacing > 0
        assert spec.robot.name.endswith("/" + spec.scene) and spec.cost.hard_names == ("collision",)
        json.dumps(spec.describe())
    assert maps.reach(dims=3).task_dim == 3
    assert maps.reach_obstacle().robot.mocap_names == ("table", "obstacle")


def _check_reach(spec, q, t, sites):
    np.testing.assert_allclose(sites["l_palm"][:2], t, atol=1e-4)
    assert abs(sites["l_palm"][2] - 0.08) < 0.02


def _check_bimanual(spec, q, t, sites):
    np.testing.assert_allclose((sites["l_palm"] + sites["r_palm"]) / 2, t, atol=1e-4)
    assert abs(np.linalg.norm(sites["l_palm"] - sites["r_palm"]) - 0.2) < 0.03


def _check_unscrew(spec, q, t, sites):
    assert t[0] == pytest.approx(q[spec.robot.motor("l_index_proximal")], abs=1e-6)
    mid = (sites["l_thumb_tip"] + sites["l_index_tip"]) / 2
    assert np.linalg.norm(mid - np.array([0.30, 0.10, 0.12])) < 0.03


CASES = {
    "reach": (_check_reach, ("l_palm",)),
    "bimanual": (_check_bimanual, ("l_palm", "r_palm")),
    "reach_obstacle": (_check_reach, ("l_palm",)),
    "unscrew": (_check_unscrew, ("l_thumb_tip", "l_index_tip")),
}


# reach runs by default; the others compile a solver each (20 to 40 s on 2 cores) and
# notebook 04 (run by default, tests/test_notebooks.py) builds bimanual and unscrew maps too
@pytest.mark.parametrize("name", [n if n == "reach" else pytest.param(n, marks=pytest.mark.slow) for n in CASES])
def test_small_map_builds(name):
    spec = maps.MAPS[name]()
    rm, stats = Grower(spec, SMALL).grow(seed=0)
    T, Q = rm.tasks[name], rm.postures
    assert len(rm) >= 3 and stats.rounds == 3 and stats.stop_reason == "max_rounds"
    assert np.all((T >= spec.lower) & (T <= spec.upper))
    if len(T) > 1:
        assert cKDTree(T).query(T, k=2)[0][:, 1].min() >= SMALL.min_separation * spec.spacing
    check, names = CASES[name]
    world = nj.default_world(spec.robot) if spec.world is None else spec.world
    for q, t in zip(Q, T):
        sites = site_positions(spec.robot, q, world, names)
        assert sites["_min_dist"] > -1e-6
        check(spec, q, t, sites)


def test_the_reach_map_is_smooth():
    """Task-space neighbours hold neighbouring postures, the idle arm stays at home (issue 13).

    A small reach map at the CPU preset: before the grower was fixed, the
    smoothness index of such maps was 4 to 5 (neighbours as unrelated as
    random pairs) and the idle right arm sat 2 rad from home.
    """
    from roadmap.quality import map_quality

    spec = maps.reach(spacing=0.04, lower=(0.18, 0.02), upper=(0.38, 0.26))
    settings = GrowSettings.preset("cpu", max_nodes=60)
    rm, stats = Grower(spec, settings).grow(seed=0)
    q = map_quality(rm, "reach")
    assert q.nodes >= 25 and q.coverage > 0.95
    assert q.smoothness_index < 1.6 and q.joint_ratio < 0.4  # measured 1.38 and 0.31
    assert q.nn_edge_share >= 0.9 and q.long_edge_share == 0.0
    assert q.free_from_rest < 0.1 and q.max_motor_change_deg < 10  # measured 0.006 rad and 6.2 deg
