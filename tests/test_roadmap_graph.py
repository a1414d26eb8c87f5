"""The Roadmap object: nodes, nearest-neighbour queries, k-NN edges, merging."""

from __future__ import annotations

import os

import networkx as nx
import numpy as np
import pytest

from ngik_jax.errors import (
    InvalidParameterError,
    ModelMismatchError,
    PlanningError,
    ShapeError,
    UnknownNameError,
)
from roadmap import CROSS, Roadmap

MOTORS = ("j0", "j1", "j2")


class CountingOk:
    """edge_ok that records its calls and rejects segments crossing x = wall."""

    def __init__(self, wall: float | None = None):
        self.calls: list[tuple[np.ndarray, np.ndarray]] = []
        self.wall = wall

    def __call__(self, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        self.calls.append((qa.copy(), qb.copy()))
        if self.wall is None:
            return np.ones(len(qa), bool)
        return ~((qa[:, 0] - self.wall) * (qb[:, 0] - self.wall) < 0)


def random_roadmap(n_nodes=30, seed=0, maps=("a",), model_hash="h1") -> Roadmap:
    rng = np.random.default_rng(seed)
    rm = Roadmap(MOTORS, model_name="toy", model_hash=model_hash)
    for i, m in enumerate(maps):
        rm.add_map(m, task_dim=2 + i, task={"site": f"s{i}"}, cost={"w": 1.0})
    for i in range(n_nodes):
        m = maps[i % len(maps)]
        rm.add_node(rng.uniform(-1, 1, 3), rng.normal(size=rm.task_dim(m)), i, map=m)
    return rm


def knn_pairs_brute(P: np.ndarray, k: int) -> set[tuple[int, int]]:
    d = np.linalg.norm(P[:, None] - P[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    out = set()
    for i in range(len(P)):
        for j in np.argsort(d[i])[:k]:
            out.add((min(i, int(j)), max(i, int(j))))
    return out


def edge_set(rm: Roadmap) -> set[tuple[int, int]]:
    return {(min(a, b), max(a, b)) for a, b in rm.graph.edges()}


# ------------------------------------------------------------------ nodes


def test_nodes_get_contiguous_ids_and_their_attributes():
    rm = Roadmap(MOTORS, model_name="toy", model_hash="h")
    rm.add_map("reach", task_dim=2)
    ids = [rm.add_node([0.1 * i, 0, 0], [i, -i], 0.5 * i) for i in range(4)]
    assert ids == [0, 1, 2, 3] and len(rm) == 4
    batch = rm.add_nodes(np.ones((2, 3)), np.zeros((2, 2)), [7.0, 8.0])
    assert batch.tolist() == [4, 5]
    attrs = rm.graph.nodes[2]
    assert attrs["q"].dtype == np.float64 and attrs["q"].tolist() == [0.2, 0, 0]
    assert attrs["t"].tolist() == [2.0, -2.0] and attrs["cost"] == 1.0
    assert attrs["map"] == "reach" and attrs["successes"] == attrs["trials"] == 0
    assert rm.postures.shape == (6, 3) and rm.tasks["reach"].shape == (6, 2)
    np.testing.assert_array_equal(rm.costs, [0, 0.5, 1.0, 1.5, 7, 8])
    with pytest.raises(ValueError):  # stored postures are read-only
        attrs["q"][0] = 5.0


def test_record_trial_counts_successes_and_trials():
    rm = random_roadmap(3)
    rm.record_trial(1, True)
    rm.record_trial(1, False)
    rm.record_trial(2, False)
    assert rm.successes.tolist() == [0, 1, 0]
    assert rm.trials.tolist() == [0, 2, 1]
    with pytest.raises(UnknownNameError, match="unknown node id 9"):
        rm.record_trial(9, True)


@pytest.mark.parametrize(
    "q, t, cost, err",
    [
        ([0, 0], [0, 0], 0.0, ShapeError),
        ([[0, 0, 0]], [0, 0], 0.0, ShapeError),
        ([0, 0, 0], [0, 0, 0], 0.0, ShapeError),
        ([0, np.nan, 0], [0, 0], 0.0, InvalidParameterError),
        ([0, 0, 0], [np.inf, 0], 0.0, InvalidParameterError),
        ([0, 0, 0], [0, 0], np.nan, InvalidParameterError),
        ([0, 0, 0], [0, 0], np.inf, InvalidParameterError),
        (["a", 0, 0], [0, 0], 0.0, InvalidParameterError),
    ],
)
def test_bad_nodes_are_refused(q, t, cost, err):
    rm = Roadmap(MOTORS)
    rm.add_map("reach", task_dim=2)
    with pytest.raises(err):
        rm.add_node(q, t, cost)
    assert len(rm) == 0


def test_pick_map_names_the_maps_and_how_to_choose():
    rm = Roadmap(MOTORS)
    with pytest.raises(InvalidParameterError, match="no map"):
        rm.pick_map()
    rm.add_map("reach_left", task_dim=3)
    assert rm.pick_map() == "reach_left" == rm.pick_map("reach_left")
    rm.add_map("reach_right", task_dim=3)
    with pytest.raises(InvalidParameterError, match=r"\['reach_left', 'reach_right'\]: pick one with --map"):
        rm.pick_map(how="pick one with --map")
    with pytest.raises(UnknownNameError, match="reach_left"):
        rm.pick_map("reach_lft")


def test_map_registration_errors():
    rm = Roadmap(MOTORS)
    with pytest.raises(InvalidParameterError, match="add_map"):
        rm.add_node([0, 0, 0], [0], 0.0)
    rm.add_map("reach_left", task_dim=3)
    rm.add_map("reach_right", task_dim=3)
    with pytest.raises(InvalidParameterError, match="several maps"):
        rm.add_node([0, 0, 0], [0, 0, 0], 0.0)
    with pytest.raises(UnknownNameError, match="reach_left"):
        rm.add_node([0, 0, 0], [0, 0, 0], 0.0, map="reach_lft")
    with pytest.raises(InvalidParameterError, match="already exists"):
        rm.add_map("reach_left", task_dim=3)
    with pytest.raises(InvalidParameterError, match="reserved"):
        rm.add_map(CROSS, task_dim=3)
    with pytest.raises(InvalidParameterError):
        rm.add_map("x", task_dim=0)
    with pytest.raises(InvalidParameterError, match="JSON"):
        rm.add_map("y", task_dim=1, task={"f": object()})
    with pytest.raises(InvalidParameterError):
        Roadmap(["a", "a"])
    with pytest.raises(InvalidParameterError):
        Roadmap([])


def test_map_description_is_stored_as_json():
    rm = Roadmap(MOTORS)
    rm.add_map("reach", task_dim=3, task={"box": (0, 1)}, cost={"w": 2}, spacing=0.05)
    desc = rm.meta.maps["reach"]
    assert desc == {
        "task": {"box": [0, 1]},
        "cost": {"w": 2},
        "spacing": 0.05,
        "task_dim": 3,
    }


# ------------------------------------------------------------- nearest


def test_nearest_config_matches_brute_force_and_sees_new_nodes():
    rm = random_roadmap(40, seed=1)
    q = np.array([0.2, -0.1, 0.4])
    ids, d = rm.nearest_config(q, 5)
    brute = np.linalg.norm(rm.postures - q, axis=1)
    assert ids.tolist() == np.argsort(brute)[:5].tolist()
    np.testing.assert_allclose(d, np.sort(brute)[:5])
    new = rm.add_node(q + 1e-3, [0, 0], 0.0)  # the KD-tree is rebuilt
    assert rm.nearest_config(q, 1)[0].tolist() == [new]
    batch_ids, batch_d = rm.nearest_config(np.stack([q, -q]), 3)
    assert batch_ids.shape == batch_d.shape == (2, 3)
    assert rm.nearest_config(q, 1000)[0].shape == (len(rm),)  # k clipped


def test_tasks_is_a_property_mapping_maps_to_their_task_vectors_and_calling_it_warns():
    rm = random_roadmap(20, seed=2, maps=("a", "b"))
    rm.add_map("flat", task_dim=1)
    assert list(rm.tasks) == ["a", "b", "flat"] and len(rm.tasks) == 3 and "a" in rm.tasks and "c" not in rm.tasks
    ids = rm.nodes_in_map("b")
    assert rm.tasks["b"].shape == (len(ids), rm.task_dim("b")) and rm.tasks["flat"].shape == (0, 1)
    np.testing.assert_array_equal(rm.tasks["b"], [rm.graph.nodes[int(i)]["t"] for i in ids])
    assert not rm.tasks["b"].flags.writeable
    with pytest.raises(UnknownNameError, match="did you mean 'a'"):
        rm.tasks["aa"]
    with pytest.raises(TypeError, match=r"rm.tasks\[map\]"):
        np.asarray(rm.tasks)
    # the method spelling of earlier versions: the same arrays, with a DeprecationWarning naming the new one
    with pytest.warns(DeprecationWarning, match=r"use rm.tasks\['b'\]"):
        old = rm.tasks("b")
    assert old is rm.tasks["b"]  # the cached array
    one = random_roadmap(5, seed=3, maps=("a",))
    with pytest.warns(DeprecationWarning, match="is a property now"):
        np.testing.assert_array_equal(one.tasks(), one.tasks["a"])


def test_nearest_task_per_map_and_empty_map():
    rm = random_roadmap(20, seed=2, maps=("a", "b"))
    t = np.array([0.3, -0.2, 0.1])
    ids, d = rm.nearest_task(t, 3, map="b")
    b_ids = rm.nodes_in_map("b")
    brute = np.linalg.norm(rm.tasks["b"] - t, axis=1)
    assert ids.tolist() == b_ids[np.argsort(brute)[:3]].tolist()
    np.testing.assert_allclose(d, np.sort(brute)[:3])
    assert all(rm.graph.nodes[int(i)]["map"] == "b" for i in ids)
    ids_q, _ = rm.nearest_config(np.zeros(3), 4, map="a")
    assert set(ids_q.tolist()) <= set(rm.nodes_in_map("a").tolist())
    with pytest.warns(DeprecationWarning), pytest.raises(InvalidParameterError, match="task dimensions"):
        rm.tasks()
    with pytest.raises(ShapeError):
        rm.nearest_task([0.0, 0.0], 1, map="b")
    rm.add_map("empty", task_dim=2)
    with pytest.raises(PlanningError, match="empty"):
        rm.nearest_task([0.0, 0.0], 1, map="empty")
    with pytest.raises(PlanningError, match="empty"):
        Roadmap(MOTORS).nearest_config(np.zeros(3), 1)


# ----------------------------------------------------------- k-NN edges


def test_connect_knn_adds_the_knn_graph_in_one_batched_call():
    rm = random_roadmap(25, seed=3)
    ok = CountingOk()
    added = rm.connect_knn(4, ok)
    expected = knn_pairs_brute(rm.postures, 4)
    assert len(ok.calls) == 1
    assert edge_set(rm) == expected and added == len(expected)
    assert ok.calls[0][0].shape == (len(expected), 3)
    P = rm.postures
    for a, b, d in rm.graph.edges(data=True):
        assert d["length"] == pytest.approx(np.linalg.norm(P[a] - P[b]), rel=1e-15)
        assert d["map"] == "a"
    assert rm.connect_knn(4, ok) == 0  # nothing new to check
    assert len(ok.calls) == 1  # no candidates: no call


def test_connect_knn_keeps_only_accepted_short_edges():
    rm = random_roadmap(40, seed=4)
    ok = CountingOk(wall=0.0)
    rm.connect_knn(6, ok, max_length=0.8)
    assert rm.num_edges > 0
    P = rm.postures
    for a, b, d in rm.graph.edges(data=True):
        assert d["length"] <= 0.8
        assert P[a, 0] * P[b, 0] >= 0  # never across the wall
    qa, qb = ok.calls[0]
    crossing = (qa[:, 0] * qb[:, 0] < 0).sum()
    assert crossing > 0 and rm.num_edges == len(qa) - crossing


def test_connect_knn_on_given_nodes_and_within_a_map():
    rm = random_roadmap(30, seed=5, maps=("a", "b"))
    ok = CountingOk()
    rm.connect_knn(3, ok, map="a", nodes=[0, 2])
    assert all(0 in e or 2 in e for e in edge_set(rm))
    assert {d["map"] for *_, d in rm.graph.edges(data=True)} == {"a"}
    with pytest.raises(InvalidParameterError, match="not in map"):
        rm.connect_knn(3, ok, map="a", nodes=[1])
    rm.connect_knn(3, ok)  # all nodes, across maps
    assert CROSS in {d["map"] for *_, d in rm.graph.edges(data=True)}


def test_edge_arrays_follow_the_graph():
    rm = random_roadmap(12, seed=11, maps=("a", "b"))
    rm.add_edge(3, 1)
    rm.add_edge(1, 3)  # already there: no duplicate
    rm.connect_knn(2, CountingOk(), map="b")
    rm.connect_maps(1, CountingOk())
    e, lengths, labels = rm.edges, rm.edge_lengths, rm.edge_map_ids
    assert e.shape == (rm.num_edges, 2) and np.all(e[:, 0] < e[:, 1])
    assert e[0].tolist() == [1, 3]  # insertion order
    names = rm.map_names
    for (a, b), w, m in zip(e.tolist(), lengths, labels):
        assert rm.graph.edges[a, b]["length"] == w
        assert rm.graph.edges[a, b]["map"] == (CROSS if m < 0 else names[m])
    with pytest.raises(InvalidParameterError, match="self-loop"):
        rm.add_edge(2, 2)
    with pytest.raises(UnknownNameError):
        rm.add_edge(2, 99)


def test_edge_ok_with_a_wrong_answer_is_refused():
    rm = random_roadmap(10)
    with pytest.raises(ShapeError, match="edge_ok"):
        rm.connect_knn(2, lambda qa, qb: np.ones(3, bool))
    with pytest.raises(InvalidParameterError, match="booleans"):
        rm.connect_knn(2, lambda qa, qb: np.full(len(qa), 0.5))
    assert rm.num_edges == 0


def test_connect_maps_adds_cross_edges_only_in_one_call():
    rm = random_roadmap(30, seed=6, maps=("a", "b", "c"))
    ok = CountingOk()
    added = rm.connect_maps(1, ok)
    assert len(ok.calls) == 1 and added == rm.num_edges > 0
    P = rm.postures
    for a, b, d in rm.graph.edges(data=True):
        assert d["map"] == CROSS
        assert rm.graph.nodes[a]["map"] != rm.graph.nodes[b]["map"]
    for a in rm.nodes_in_map("a"):  # each node reaches its nearest node of b
        b_ids = rm.nodes_in_map("b")
        nearest = b_ids[np.argmin(np.linalg.norm(P[b_ids] - P[a], axis=1))]
        assert rm.graph.has_edge(int(a), int(nearest))


# ---------------------------------------------------- merge / subgraph


def test_merge_appends_maps_nodes_and_edges():
    left = random_roadmap(10, seed=7, maps=("a",))
    right = random_roadmap(8, seed=8, maps=("a",))
    right.meta.maps["a"]["task"] = {"site": "other"}  # same name, other task
    left.connect_knn(2, CountingOk())
    right.connect_knn(2, CountingOk())
    right.record_trial(3, True)
    before = left.num_edges
    with pytest.raises(InvalidParameterError, match="rename"):
        left.merge(right)
    assert len(left) == 10
    ids = left.merge(right, rename={"a": "b"})
    assert ids.tolist() == list(range(10, 18)) and left.map_names == ("a", "b")
    np.testing.assert_array_equal(left.postures[10:], right.postures)
    np.testing.assert_array_equal(left.tasks["b"], right.tasks["a"])
    assert left.successes[13] == 1 and left.trials[13] == 1
    assert left.num_edges == before + right.num_edges
    for a, b in edge_set(right):
        assert left.graph.edges[a + 10, b + 10]["map"] == "b"


def test_merge_and_validate_refuse_another_model():
    rm = random_roadmap(4, model_hash="h1")
    other = random_roadmap(4, model_hash="h2")
    other.meta.model_name = "icub_v2"
    with pytest.raises(ModelMismatchError, match=r"'toy'.*'icub_v2'"):
        rm.merge(other)
    renamed = Roadmap(("j0", "j1", "jX"), model_name="toy", model_hash="h1")
    with pytest.raises(ModelMismatchError, match="jX"):
        rm.merge(renamed)
    rm.validate_against("toy", "h1", MOTORS)
    with pytest.raises(ModelMismatchError, match=r"'toy'.*'icub'.*'h1'.*'h9'"):
        rm.validate_against("icub", "h9", MOTORS)


def test_subgraph_renumbers_nodes_and_keeps_induced_edges():
    rm = random_roadmap(20, seed=9)
    rm.connect_knn(4, CountingOk())
    keep = [15, 3, 7, 8, 3]
    sub = rm.subgraph(keep)
    old = sorted(set(keep))
    assert len(sub) == 4 and sub.meta == rm.meta
    np.testing.assert_array_equal(sub.postures, rm.postures[old])
    expected = {(old.index(a), old.index(b)) for a, b in edge_set(rm) if a in old and b in old}
    assert edge_set(sub) == expected
    relabel = {o: i for i, o in enumerate(old)}
    reference = nx.relabel_nodes(rm.graph.subgraph(old), relabel)
    assert nx.utils.edges_equal(sub.graph.edges(), reference.edges)


def test_host_side_modules_do_not_import_jax():
    """The graph, its files, the planner and trajectories are host code: they
    load maps and plan without importing jax themselves (the grower and the
    edge checker are the device side)."""
    import ast

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    host = ("storing/graph", "storing/connect", "storing/io", "storing/state", "storing/file_format")
    for name in (*host, "storing/file_safety", "storing/validate", "planning/planner", "planning/trajectory"):
        tree = ast.parse(open(os.path.join(root, "roadmap", f"{name}.py")).read())
        imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        imported |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert "jax" not in imported, f"roadmap/{name}.py imports jax"
