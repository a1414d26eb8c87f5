"""The library functions behind ``trm`` and the nested settings (issue 25).

What ``trm`` does is public: far goals, spread nodes, start postures, the
first reachable goal, map files opened with their robot (and their postures
checked against its limits), console bars from the library's hooks. The
solver's settings come one object per concern; the keywords stay shorthands,
and the grower hands its objects to its solver with the fingerprint of its
checkpoints unchanged.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import ngik_jax as nj
from ngik_jax.errors import InvalidParameterError, PlanningError, RoadmapFileError, ShapeError, UnknownNameError
from roadmap import (
    GrowSettings,
    GrowStats,
    Roadmap,
    console,
    far_goals,
    far_nodes,
    open_map,
    plan_first,
    save,
    spread_points,
    start_posture,
)
from roadmap.planner import check_task_point


def line_map(n: int = 4, joined: bool = True) -> Roadmap:
    """A 1-D map: node i at posture (0.1 i, 0) and task point (i,), neighbours joined."""
    rm = Roadmap(["a", "b"])
    rm.add_map("line", task_dim=1)
    rm.add_nodes([[0.1 * i, 0.0] for i in range(n)], [[float(i)] for i in range(n)], [0.0] * n)
    if joined:
        rm.connect_knn(2, lambda qa, qb: np.ones(len(qa), bool))
    return rm


# ------------------------------------------------------------------ the roadmap's accessors


def test_task_points_are_the_nodes_task_vectors():
    rm = line_map()
    assert rm.task_point(2).tolist() == [2.0] and rm.task_points([3, 0]).tolist() == [[3.0], [0.0]]
    assert rm.node_id(np.int64(1)) == 1
    with pytest.raises(UnknownNameError):
        rm.task_point(9)
    rm.add_map("plane", task_dim=2)
    rm.add_node([0.0, 0.0], [1.0, 1.0], 0.0, map="plane")
    with pytest.raises(ShapeError, match="differ in dimension"):
        rm.task_points([0, 4])


# ------------------------------------------------------------------ planning helpers


def test_far_nodes_and_goals_start_from_the_node_nearest_home():
    rm = line_map(5)
    near, far = far_nodes(rm, "line", [0.31, 0.0], count=2)
    assert near == 3 and far.tolist() == [0, 1]
    assert far_goals(rm, "line", [0.0, 0.0], count=1).tolist() == [[4.0]]
    with pytest.raises(PlanningError, match="no edges"):
        far_nodes(line_map(3, joined=False), "line", [0.0, 0.0])
    with pytest.raises(PlanningError, match="1 node"):
        far_nodes(line_map(1), "line", [0.0, 0.0])


def test_start_postures_from_home_a_node_a_task_point_or_text():
    rm, home = line_map(), np.array([0.5, 0.5])
    for start, want in (("home", home), (2, rm.postures[2]), ("2", rm.postures[2]), ((2.9,), rm.postures[3])):
        np.testing.assert_array_equal(start_posture(rm, start, map="line", home=home), want)
    np.testing.assert_array_equal(start_posture(rm, " 0.2", map="line", home=home), rm.postures[0])
    with pytest.raises(UnknownNameError, match="--start node 7 is not in the roadmap"):
        start_posture(rm, "7", map="line", home=home, what="--start")
    with pytest.raises(InvalidParameterError, match="must be 'home', a node id or a task point"):
        start_posture(rm, "far", map="line", home=home)
    with pytest.raises(ShapeError, match="2 coordinates; the map's task space has 1"):
        check_task_point(rm, "line", (1.0, 2.0), "--goal")


def test_plan_first_tries_the_goals_in_order():
    tried, failed = [], []

    def plan(goal):
        if goal[0] < 2:
            raise PlanningError(f"no way to {goal[0]:g}")
        return f"plan to {goal[0]:g}"

    got = plan_first(plan, [[0.0], [1.0], [2.0], [3.0]], on_goal=tried.append, on_failure=failed.append)
    assert got[0] == "plan to 2" and got[1].tolist() == [2.0]
    assert len(tried) == 3 and [str(e) for e in failed] == ["no way to 0", "no way to 1"]
    with pytest.raises(PlanningError, match="no way to 1"):
        plan_first(plan, [[0.0], [1.0]])


def test_spread_points_starts_near_the_middle_and_spreads():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    pick = spread_points(pts, 3)
    assert pick[0] == 4 and len(set(pick.tolist())) == 3
    assert spread_points(np.zeros((0, 2)), 3).size == 0 and len(spread_points(pts, 10)) == 5


# ------------------------------------------------------------------ map files


def test_open_map_rebuilds_the_icub_and_checks_the_motor_limits(tmp_path):
    robot = nj.robots.icub("table")
    rm = Roadmap(robot.motor_names, model_name=robot.name, model_hash=robot.model_hash)
    rm.add_map("reach", task_dim=2, scene="table")
    rm.add_node(robot.home, [0.3, 0.1], 0.0)
    save(rm, tmp_path / "ok.trm")
    opened = open_map(tmp_path / "ok.trm")
    assert opened.map == "reach" and opened.maps == ["reach"] and opened.spec is None
    assert opened.robot.model_hash == robot.model_hash and len(opened.roadmap) == 1
    beyond = np.array(robot.home)
    beyond[0] = robot.upper[0] + 0.1
    rm.add_node(beyond, [0.3, 0.2], 0.0)
    save(rm, tmp_path / "beyond.trm")
    with pytest.raises(RoadmapFileError, match="must be within the motor limits"):
        open_map(tmp_path / "beyond.trm")
    with pytest.raises(RoadmapFileError, match="no such file"):
        open_map(tmp_path / "missing.trm")


# ------------------------------------------------------------------ settings


def test_grow_settings_fingerprints_are_those_of_earlier_checkpoints():
    """Computed by the code before the settings nested: a checkpoint written then still resumes."""
    assert GrowSettings().fingerprint() == "7288fe0337c0d326"
    assert GrowSettings.preset("cpu").fingerprint() == "b91e1064417db551"
    assert GrowSettings(sigma0=1, polish="none").fingerprint() == "ba7f88178a259b15"


def test_grow_settings_hold_the_solvers_settings_objects():
    s = GrowSettings.preset("cpu")
    assert s.search_settings == nj.SearchSettings(popsize=48, sigma0=0.1, eta_sigma=0.15, eta_B=0.15)
    assert s.stop_settings == nj.StopSettings(max_evals=2520, patience_evals=300)
    assert s.polish_settings == nj.polish_settings("lbfgs", steps=20, gradient="differences")
    assert dataclasses.replace(s, polish="none").polish_settings is None


def test_solver_keywords_are_shorthands_for_the_settings_objects(toy):
    cost = nj.compose(home=nj.costs.home_posture(toy))
    by_keywords = nj.Solver(toy, cost, popsize=16, max_evals=640, patience_evals=None, sigma0=0.2, eta=0.3)
    by_objects = nj.Solver(
        toy,
        cost,
        search=nj.SearchSettings(popsize=16, sigma0=0.2, eta_sigma=0.3, eta_B=0.3),
        stop=nj.StopSettings(max_evals=640, patience_evals=None),
    )
    assert by_keywords.settings == by_objects.settings and by_keywords.optimizer.popsize == 16
    assert by_keywords.search_settings == by_objects.search_settings
    for a, b in zip(by_keywords.optimizer_params, by_objects.optimizer_params, strict=True):
        np.testing.assert_array_equal(a, b)
    over = nj.Solver(toy, cost, stop=nj.StopSettings(max_evals=640), max_evals=800)  # the keyword wins
    assert over.settings["max_evals"] == 800 and over.stop_settings.patience_evals == 15_000
    polished = nj.Solver(toy, cost, popsize=16, polish=nj.polish_settings("lbfgs", steps=3), polish_trials=2)
    assert polished.polish_settings == nj.polish_settings("lbfgs", steps=3, trials=2)
    with pytest.raises(InvalidParameterError, match="search must be a ngik_jax.SearchSettings"):
        nj.Solver(toy, cost, search={"popsize": 16})
    with pytest.raises(InvalidParameterError, match="max_evals"):
        nj.StopSettings(max_evals=0)
    with pytest.raises(InvalidParameterError, match="runs L-BFGS"):
        nj.polish_settings("adam", gradient="differences")


def test_grow_stats_give_their_own_row():
    st = GrowStats(rounds=2, nodes=5, edges=4, stop_reason="covered", history=[{"time_s": 3.0}, {"time_s": 1.0}])
    row = st.row()
    assert row["nodes"] == 5 and row["stop"] == "covered" and row["first_round_s"] == 3.0
    assert "history" not in row and np.isnan(GrowStats().row()["first_round_s"])


# ------------------------------------------------------------------ console


def test_console_bars_report_through_the_library_hooks():
    class Checker:
        n_traces = 0

    calls = []

    def check(qa, qb, progress=None):
        progress(0, 2)
        progress(2, 2)
        calls.append(len(qa))
        return np.ones(len(qa), bool)

    run = console.with_bar(check, Checker(), True, "checking")
    assert run(np.zeros((2, 1)), np.zeros((2, 1))).all() and calls == [2]
    assert console.with_bar(check, Checker(), False, "checking") is check
    with console.reporting(False, "x", "y") as report:
        assert report is None
    hooks = console.build_hooks(False, message=None)
    assert hooks.rounds is False and hooks.message is None
    with hooks.first_round():
        pass
