"""Content-level fuzzing of map files and grower checkpoints.

A saved file is decoded into its entries (JSON values and arrays), changed
where only a crafted file can change it (a field retyped, deleted or set to
NaN, a huge or fractional size, an array of another dtype or shape, an entry
renamed, duplicated or of another kind...), re-encoded with a *valid*
checksum, and loaded. Either it is refused with the library's own
:class:`~ngik_jax.RoadmapFileError` naming the file, or what loads is whole
and usable: it saves and loads back identically, the planner and the quality
figures run on it, a checkpoint resumes and grows. Never a raw ``KeyError``,
``TypeError``, ``MemoryError`` or an attempt to allocate what the file does
not hold.

Nothing compiles here but the small toy grower (one round, served by the
persistent compilation cache); ``max_examples`` is modest.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ngik_jax as nj
from ngik_jax.errors import NGIKError
from roadmap import Planner, Roadmap, load, load_checkpoint, map_quality, save
from roadmap import io as rio
from roadmap.storing import file_format
from roadmap.validate import POSTURE_BOUND

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _grow_script import grower as make_grower

FUZZ = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
MOTORS = ("j0", "j1", "j2")


# ------------------------------------------------------------------ the container, by hand
def decode(data: bytes) -> tuple[bytes, int, list[list]]:
    """(magic, version, [[key, kind, value], ...]) of a file: what a crafted file can change."""
    magic, version, _flags, n_doc, _n_pay = file_format.HEADER.unpack_from(data)
    body = data[file_format.PREFIX :]
    doc = json.loads(body[:n_doc])
    payload = io.BytesIO(body[n_doc:])
    entries = []
    for e in doc["entries"]:
        value = e["value"] if e["kind"] == "json" else np.lib.format.read_array(payload, allow_pickle=False)
        entries.append([e["key"], e["kind"], value])
    return magic, version, entries


def encode(magic: bytes, version: int, entries: list[list]) -> bytes:
    """The file of these entries, with a valid checksum (NaN allowed in the JSON: a crafted file may hold it)."""
    doc, payload = [], io.BytesIO()
    for key, kind, value in entries:
        if kind == "json":
            doc.append({"key": key, "kind": kind, "value": value})
        else:
            doc.append({"key": key, "kind": kind})
            a = np.asarray(value) if isinstance(value, np.ndarray | int | float) else None
            if a is None or a.dtype.hasobject:  # a JSON value made an array: its text
                a = np.array(str(value))
            np.lib.format.write_array(payload, a, allow_pickle=False)
    text = json.dumps({"entries": doc}, allow_nan=True).encode()
    header = file_format.HEADER.pack(magic, version, 0, len(text), len(payload.getvalue()))
    return header + hashlib.sha256(header + text + payload.getvalue()).digest() + text + payload.getvalue()


# ------------------------------------------------------------------ mutations
JUNK = [
    None,
    True,
    False,
    0,
    1,
    -1,
    2,
    3,
    2.5,
    -0.5,
    1e-300,
    1e300,
    float("nan"),
    float("inf"),
    2**31,
    2**63,
    10**30,
    "",
    "cross",
    "reach",
    "x",
    [],
    [0],
    [1, 2, 3],
    [0.0, 0.0, 0.0],
    ["j0"],
    {},
    {"kind": "position"},
    [["reach", {}]],
    {"task": {}, "cost": {}, "spacing": None, "task_dim": 10**9},
]
SPECIAL = [
    np.nan,
    np.inf,
    -np.inf,
    1e300,
    -1e300,
    1e5,
    -1.0,
    0.0,
    2.0**31,
    2.0**62,
    0.5,
]
DTYPES = ["<f8", ">f8", "<f4", "<i8", "<i4", "<u1", "?", "<c16", "<i2", "<f2"]


def json_paths(obj, path=()):
    """Every node of a JSON tree (containers too), as key paths."""
    yield path
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        yield from json_paths(v, (*path, k))


def replaced(obj, path, new, delete=False):
    if not path:
        return new
    k, rest = path[0], path[1:]
    if isinstance(obj, dict):
        out = dict(obj)
        if delete and not rest:
            del out[k]
        else:
            out[k] = replaced(obj[k], rest, new, delete)
        return out
    out = list(obj)
    if delete and not rest:
        del out[k]
    else:
        out[k] = replaced(obj[k], rest, new, delete)
    return out


def mutate(entries: list[list], op: str, seed: int, junk) -> None:
    rng = np.random.default_rng(seed)
    arrays = [e for e in entries if isinstance(e[2], np.ndarray)]
    jsons = [e for e in entries if e[1] == "json"]
    if op == "json" and jsons:
        e = jsons[rng.integers(len(jsons))]
        paths = list(json_paths(e[2]))
        path = paths[rng.integers(len(paths))]
        e[2] = replaced(e[2], path, junk, delete=bool(path) and rng.random() < 0.2)
    elif op == "value" and arrays:
        e = arrays[rng.integers(len(arrays))]
        a = np.array(e[2])
        if a.size and a.dtype.kind in "biufc":
            with np.errstate(invalid="ignore", over="ignore"):
                flat = a.reshape(-1)
                v = SPECIAL[rng.integers(len(SPECIAL))]
                if np.issubdtype(a.dtype, np.integer):
                    v = int(
                        np.clip(
                            np.nan_to_num(v, nan=-1, posinf=2**62, neginf=-(2**62)),
                            np.iinfo(a.dtype).min,
                            np.iinfo(a.dtype).max,
                        )
                    )
                    v = [v, -1, int(a.max()) + 1, a.size][rng.integers(4)]
                    v = int(np.clip(v, np.iinfo(a.dtype).min, np.iinfo(a.dtype).max))
                flat[rng.integers(flat.size)] = v
            e[2] = a
    elif op == "shape" and arrays:
        e = arrays[rng.integers(len(arrays))]
        a = np.asarray(e[2])
        choice = rng.integers(6)
        if choice == 0 and a.ndim and len(a):
            e[2] = a[: rng.integers(len(a))]
        elif choice == 1 and a.ndim:
            e[2] = np.concatenate([a, a[:1]]) if len(a) else a
        elif choice == 2:
            e[2] = a.reshape(-1) if a.ndim != 1 else a.reshape(-1, 1)
        elif choice == 3:
            e[2] = a.T.copy()
        elif choice == 4:
            e[2] = np.zeros((0, 10**9) if a.ndim == 2 else (0,), a.dtype)
        else:
            e[2] = np.asarray(a.reshape(-1)[0] if a.size else 0)
    elif op == "dtype" and arrays:
        e = arrays[rng.integers(len(arrays))]
        with np.errstate(invalid="ignore", over="ignore"):
            e[2] = np.asarray(e[2]).astype(DTYPES[rng.integers(len(DTYPES))])
    elif op == "entry" and entries:
        i = int(rng.integers(len(entries)))
        choice = rng.integers(6)
        if choice == 0:
            del entries[i]
        elif choice == 1:
            entries.append(list(entries[i]))
        elif choice == 2:  # another kind: the payload no longer lines up
            entries[i][1] = ["json", "array", "scalar", "pickle"][rng.integers(4)]
            if entries[i][1] == "json" and not isinstance(entries[i][2], (list, dict, str, int, float)):
                entries[i][2] = np.asarray(entries[i][2]).tolist()
        elif choice == 3:
            entries[i][0] = [junk if isinstance(junk, str) else "renamed", 7, None][rng.integers(3)]
        elif choice == 4 and len(arrays) > 1:
            a, b = rng.choice(len(arrays), 2, replace=False)
            arrays[a][2], arrays[b][2] = arrays[b][2], arrays[a][2]
        else:
            entries[i], entries[-1] = entries[-1], entries[i]


OPS = st.lists(
    st.tuples(
        st.sampled_from(["json", "json", "value", "shape", "dtype", "entry"]),
        st.integers(0, 2**32 - 1),
        st.sampled_from(JUNK),
    ),
    min_size=1,
    max_size=3,
)


# ------------------------------------------------------------------ map files
def rich_roadmap() -> Roadmap:
    """Two maps (one described as the grower describes a position map), cross edges, counts, info."""
    rng = np.random.default_rng(0)
    rm = Roadmap(
        MOTORS,
        model_name="toy_arm",
        model_hash="h0",
        info={"trm": {"map": "x", "map_args": {}}},
    )
    rm.add_map(
        "reach",
        task_dim=2,
        spacing=0.1,
        scene="table",
        free_motors=["j2"],
        rest=[0.0, 0.0, 0.0],
        task={
            "kind": "position",
            "frame": "tip",
            "mask": [1.0, 1.0, 0.0],
            "relative_to": None,
            "labels": ["x", "y"],
            "lower": [0.3, -0.3],
            "upper": [0.8, 0.3],
        },
        cost={"w": 1.0},
    )
    rm.add_map("angle", task_dim=1, spacing=None, task={"kind": "motor", "names": ["j0"]})
    rm.add_nodes(
        rng.uniform(-1, 1, (7, 3)),
        rng.uniform(0.3, 0.8, (7, 2)),
        rng.exponential(size=7),
        map="reach",
        successes=np.arange(7) % 2,
        trials=np.full(7, 2),
    )
    rm.add_nodes(
        rng.uniform(-1, 1, (4, 3)),
        rng.uniform(-1, 1, (4, 1)),
        rng.exponential(size=4),
        map="angle",
    )
    rm.connect_knn(3, lambda qa, qb: np.ones(len(qa), bool))
    rm.connect_maps(1, lambda qa, qb: np.ones(len(qa), bool))
    return rm


@pytest.fixture(scope="module")
def map_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("map") / "m.trm"
    save(rich_roadmap(), p)
    return p.read_bytes()


def free(qa, qb, world_key):
    return np.ones(len(qa), bool)


def same_roadmap(a: Roadmap, b: Roadmap) -> None:
    assert a.meta == b.meta and len(a) == len(b)
    for x, y in (
        (a.postures, b.postures),
        (a.costs, b.costs),
        (a.edges, b.edges),
        (a.edge_lengths, b.edge_lengths),
        (a.successes, b.successes),
        (a.trials, b.trials),
    ):
        assert x.tobytes() == y.tobytes()
    for m in a.map_names:
        assert a.tasks[m].tobytes() == b.tasks[m].tobytes()


def assert_usable(rm: Roadmap, tmp_path) -> None:
    """What loads is whole: it saves and loads back identically, and the library's users run on it."""
    P = rm.postures
    assert P.shape == (len(rm), rm.n_dof) and np.all(np.isfinite(P)) and np.all(np.abs(P) <= POSTURE_BOUND)
    assert len(rm.edges) == rm.num_edges
    for m in rm.map_names:
        assert rm.tasks[m].shape == (len(rm.nodes_in_map(m)), rm.task_dim(m))
    same_roadmap(rm, load(save(rm, tmp_path / "again.trm")))
    if len(rm) >= 2:
        try:
            plan = Planner(rm, free, k_connect=2).plan(P[0], len(rm) - 1)
            assert np.all(np.isfinite(plan.path)) and plan.nodes[-1] == len(rm) - 1
        except nj.PlanningError:
            pass  # a mutated file may hold a disconnected map
    for m in rm.map_names:
        if len(rm.nodes_in_map(m)) >= 3:
            try:
                map_quality(rm, m)
            except nj.InvalidParameterError as e:
                assert "rest" in str(e)  # free motors named without a rest posture


def load_or_refuse(path, tmp_path):
    """The file loads and is usable, or it is refused by name as a RoadmapFileError."""
    try:
        rm = load(path)
    except nj.RoadmapFileError as e:
        assert str(path) in str(e), e
        return None
    assert_usable(rm, tmp_path)
    return rm


@FUZZ
@given(ops=OPS)
def test_content_mutations_of_a_map_file_load_whole_or_are_refused(map_file, tmp_path, ops):
    magic, version, entries = decode(map_file)
    for op, seed, junk in ops:
        mutate(entries, op, seed, junk)
    p = tmp_path / "mutated.trm"
    p.write_bytes(encode(magic, version, entries))
    load_or_refuse(p, tmp_path)


def test_the_unmutated_file_round_trips(map_file, tmp_path):
    p = tmp_path / "same.trm"
    p.write_bytes(encode(*decode(map_file)))
    # decode/encode are exact: the mutations are the only change
    assert p.read_bytes() == map_file
    same_roadmap(load_or_refuse(p, tmp_path), rich_roadmap())


def field_file(map_file, tmp_path, path, value, *, delete=False):
    magic, version, entries = decode(map_file)
    meta = next(e for e in entries if e[0] == "meta")
    meta[2] = replaced(meta[2], path, value, delete)
    p = tmp_path / "crafted.trm"
    p.write_bytes(encode(magic, version, entries))
    return p


@pytest.mark.parametrize(
    "path, value, message",
    [
        (
            ("maps", 0, 1, "task_dim"),
            10**9,
            r"task_dim must be an int in 1\.\.1024, got 1000000000",
        ),
        (("maps", 0, 1, "task_dim"), 2.5, "task_dim must be an int"),
        (("maps", 0, 1, "task_dim"), True, "task_dim must be an int"),
        (("maps", 0, 1, "spacing"), float("nan"), "NaN is not a JSON number"),
        (
            ("maps", 0, 1, "spacing"),
            -0.1,
            "spacing must be None or a finite number >= 0",
        ),
        (("maps", 0, 1, "spacing"), "0.1", "spacing must be None or a finite number"),
        (
            ("maps", 0, 1, "task", "lower"),
            [0.3],
            r"task.lower must be a list of 2 finite numbers",
        ),
        (
            ("maps", 0, 1, "task", "upper"),
            [0.0, 0.0],
            r"task.lower must be <= task.upper",
        ),
        (
            ("maps", 0, 1, "task", "mask"),
            [1, 1, 1],
            "task.mask must be three 0/1 numbers with 2 ones",
        ),
        (("maps", 0, 1, "task", "frame"), 3, "task.frame must be a str"),
        (
            ("maps", 0, 1, "free_motors"),
            ["elbow"],
            "free_motors must be a list of distinct motor names",
        ),
        (("maps", 0, 1, "rest"), [0.0, 0.0], "rest must be a list of 3 finite numbers"),
        (("maps", 0, 0), "cross", "name must be a non-empty str other than 'cross'"),
        (("maps", 1, 0), "reach", "name must be unique"),
        (("motor_names",), ["j0", "j0", "j2"], "motor_names must be distinct names"),
        (("motor_names",), "j0j1j2", "motor_names must be a non-empty list"),
        (("model_hash",), 12, "model_hash must be a str"),
        (("info",), [], "info must be a dict"),
        (("schema_version",), 1.0, "schema_version must be an int"),
        (
            ("maps",),
            {"reach": {}},
            r"maps must be a list of \[name, description\] pairs",
        ),
    ],
)
def test_crafted_metadata_is_refused_naming_the_field(map_file, tmp_path, path, value, message):
    p = field_file(map_file, tmp_path, path, value)
    with pytest.raises(nj.RoadmapFileError, match=message) as info:
        load(p)
    assert str(p) in str(info.value)


def array_file(map_file, tmp_path, key, change):
    magic, version, entries = decode(map_file)
    e = next(e for e in entries if e[0] == key)
    e[2] = change(np.array(e[2]))
    p = tmp_path / "crafted.trm"
    p.write_bytes(encode(magic, version, entries))
    return p


def _set(index, value):
    def change(a):
        a[index] = value
        return a

    return change


@pytest.mark.parametrize(
    "key, change, message",
    [
        (
            "postures",
            _set((2, 1), 4.12e8),
            r"postures\[2, 1\] = 412000000.0 must be within \+-10000",
        ),
        ("postures", _set((0, 0), np.nan), r"postures\[0, 0\] = nan must be finite"),
        (
            "postures",
            lambda a: a.astype(">f8"),
            "postures must be a float64 array of rank 2, got a >f8",
        ),
        (
            "postures",
            lambda a: a[:, :2].copy(),
            r"postures must have shape \(nodes, motors\)",
        ),
        ("postures", lambda a: np.zeros((0, 10**9)), r"postures must have shape"),
        (
            "tasks",
            lambda a: a[:-1].copy(),
            r"tasks must have shape \(sum of the nodes' task_dim,\)",
        ),
        ("costs", _set(3, np.inf), r"costs\[3\] = inf must be finite"),
        (
            "map_ids",
            _set(0, 2),
            r"map_ids\[0\] = 2 must be an index into meta.maps \(0..1\)",
        ),
        ("trials", _set(1, 0), r"trials\[1\] = 0 must be >= successes"),
        ("successes", _set(0, -1), r"successes\[0\] = -1 must be >= 0"),
        (
            "trials",
            _set(0, 2**63 - 1),
            r"trials\[0\] = 9223372036854775807 must be <= 2\*\*53",
        ),
        (
            "edges",
            _set((0, 1), 11),
            r"edges\[0\] = \[\d+, 11\] must be node ids \(0..10\)",
        ),
        (
            "edges",
            lambda a: np.concatenate([a[:1], a[:1, ::-1], a[2:]]),
            r"edges\[1\] = .* is a duplicate edge",
        ),
        ("edge_lengths", lambda a: a * 0.5, "must be the joint-space distance"),
        (
            "edge_lengths",
            _set(0, -1.0),
            r"edge_lengths\[0\] = -1.0 must be finite and >= 0",
        ),
        (
            "edge_maps",
            lambda a: np.full_like(a, -1),
            "edge_maps.*must be the map index",
        ),
        (
            "successes",
            lambda a: a.astype(np.float64),
            "successes must be a int64 array",
        ),
    ],
)
def test_crafted_arrays_are_refused_naming_the_entry(map_file, tmp_path, key, change, message):
    p = array_file(map_file, tmp_path, key, change)
    with pytest.raises(nj.RoadmapFileError, match=message) as info:
        load(p)
    assert str(p) in str(info.value)


def test_crafted_entries_and_documents_are_refused(map_file, tmp_path):
    magic, version, entries = decode(map_file)
    p = tmp_path / "crafted.trm"

    def refused(entries, message, doc=None):
        data = encode(magic, version, entries)
        if doc is not None:  # a whole document of our own
            payload = data[file_format.PREFIX + file_format.HEADER.unpack_from(data)[3] :]
            header = file_format.HEADER.pack(magic, version, 0, len(doc), len(payload))
            data = header + hashlib.sha256(header + doc + payload).digest() + doc + payload
        p.write_bytes(data)
        with pytest.raises(nj.RoadmapFileError, match=message):
            load(p)

    refused(entries + [["extra", "json", 1]], "unexpected entry 'extra'")
    refused(entries + [list(entries[0])], r"entries\[10\].key must be unique")
    refused([[7, *entries[0][1:]], *entries[1:]], r"entries\[0\].key must be a str")
    refused(
        [[entries[0][0], "pickle", entries[0][2]], *entries[1:]],
        r"entries\[0\].kind must be",
    )
    refused(
        [*entries[:-1], [entries[-1][0], "scalar", entries[-1][2]]],
        "must be a 0-d array",
    )
    refused(entries, "undecodable content", doc=b'{"entries": [], "more": 1}')
    refused(
        entries,
        "Infinity is not a JSON number",
        doc=b'{"entries": [{"key": "a", "kind": "json", "value": -Infinity}]}',
    )
    refused(
        entries,
        "overflows a float",
        doc=b'{"entries": [{"key": "a", "kind": "json", "value": 1e999}]}',
    )
    header_v2 = [[k, kind, {**v, "schema_version": 2} if k == "meta" else v] for k, kind, v in entries]
    refused(header_v2, "schema_version 2 differs from the header's version 1")


def test_a_header_announcing_petabytes_is_refused_without_reading_them(tmp_path):
    header = file_format.HEADER.pack(rio.ROADMAP_MAGIC, 1, 0, 2**50, 2**50)
    p = tmp_path / "huge.trm"
    p.write_bytes(header + bytes(32) + b"{}")
    with pytest.raises(
        nj.RoadmapFileError,
        match=f"is truncated: 74 bytes where the header announces {2**51 + 72}",
    ):
        load(p)


def test_save_refuses_what_load_would_refuse(tmp_path):
    """A description changed in place after add_map: refused before the disk is touched."""
    rm = rich_roadmap()
    rm.meta.maps["angle"]["task_dim"] = 3
    with pytest.raises(nj.InvalidParameterError, match="cannot be saved.*tasks must have shape"):
        save(rm, tmp_path / "x.trm")
    rm = rich_roadmap()
    rm.meta.maps["reach"]["rest"] = [0.0]
    with pytest.raises(nj.InvalidParameterError, match="cannot be saved.*rest must be a list of 3"):
        save(rm, tmp_path / "x.trm")
    assert os.listdir(tmp_path) == []
    with pytest.raises(nj.InvalidParameterError, match="posture bound"):
        rm.add_node([0.0, 4.12e8, 0.0], [0.5, 0.0], 0.0, map="reach")
    with pytest.raises(nj.InvalidParameterError, match="task_dim must be <= 1024"):
        rm.add_map("wide", task_dim=10**6)
    with pytest.raises(nj.InvalidParameterError, match="task.lower must be a list of 2"):
        rm.add_map("boxed", task_dim=2, task={"lower": [0.0], "upper": [1.0]})


# ------------------------------------------------------------------ grower checkpoints
@pytest.fixture(scope="module")
def grower():
    return make_grower(2)


@pytest.fixture(scope="module")
def checkpoint_file(grower, tmp_path_factory):
    p = tmp_path_factory.mktemp("ckpt") / "g.ckpt"
    grower.with_stops(max_rounds=1).grow(seed=0, checkpoint=p)
    return p.read_bytes()


def resume_or_refuse(grower, path):
    """A crafted checkpoint resumes (one more round and the connection run) or is refused by the library."""
    try:
        rm, stats = grower.with_stops(max_rounds=2).grow(seed=0, checkpoint=path, resume=True)
    except nj.RoadmapFileError as e:
        assert str(path) in str(e), e
        return None
    except nj.ModelMismatchError:  # its motor names or model hash were changed
        return None
    # a checkpoint of another build (map, seed, settings)
    except nj.InvalidParameterError as e:
        assert "is from another build" in str(e) or "was grown with other map arguments" in str(e), e
        assert str(path) in str(e), e
        return None
    assert stats.rounds == 2 and len(stats.history) == 2
    assert rio.load_checkpoint(path)["grower.round"] == 2
    # issue 26: what resumes holds nothing a map file loaded for the robot and its map would refuse
    robot, spec = grower.spec.robot, grower.spec
    assert np.all((rm.postures >= robot.lower) & (rm.postures <= robot.upper))
    T = rm.tasks[spec.name]
    assert np.all((T >= spec.lower) & (T <= spec.upper))
    assert stats.history[-1]["nodes"] == len(T)
    return rm


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(ops=OPS)
def test_content_mutations_of_a_checkpoint_resume_or_are_refused(grower, checkpoint_file, tmp_path, ops):
    magic, version, entries = decode(checkpoint_file)
    for op, seed, junk in ops:
        mutate(entries, op, seed, junk)
    p = tmp_path / "mutated.ckpt"
    p.write_bytes(encode(magic, version, entries))
    resume_or_refuse(grower, p)


def checkpoint_with(checkpoint_file, tmp_path, key, value):
    magic, version, entries = decode(checkpoint_file)
    e = next(e for e in entries if e[0] == key)
    e[2] = value(e[2]) if callable(value) else value
    p = tmp_path / "crafted.ckpt"
    p.write_bytes(encode(magic, version, entries))
    return p


@pytest.mark.parametrize(
    "key, value, message",
    [
        (
            "grower.round",
            2**40,
            r"invalid round: an int in 0..2147483647 is expected, got 1099511627776",
        ),
        ("grower.round", 1.5, "invalid round"),
        ("grower.round", True, "invalid round"),
        ("grower.idle", -1, "invalid idle count"),
        ("grower.idle", 5, "inconsistent: round 1.*idle count 5"),
        ("grower.stats", [], "invalid statistics: statistics must be a dict"),
        (
            "grower.stats",
            lambda s: {**s, "solves": "4"},
            r"statistics.solves must be an int >= 0, got '4'",
        ),
        (
            "grower.stats",
            lambda s: {**s, "coverage": -0.5},
            r"statistics.coverage must be a finite number >= 0",
        ),
        (
            "grower.stats",
            lambda s: {**s, "history": {}},
            r"statistics.history must be a list",
        ),
        (
            "grower.stats",
            lambda s: {**s, "history": [{"round": 1}]},
            r"statistics.history\[0\].nodes must be present",
        ),
        (
            "grower.stats",
            lambda s: {**s, "history": []},
            r"inconsistent: round 1 .*\(0 in the history\)",
        ),
        (
            "grower.stats",
            lambda s: {**s, "stop_reason": 3},
            "statistics.stop_reason must be a str",
        ),
        (
            # found by the fuzzer: it loaded, then the next trial overflowed the count (int64) in the next save
            "roadmap.trials",
            lambda a: np.full_like(a, 2**63 - 1),
            r"trials\[0\] = 9223372036854775807 must be <= 2\*\*53",
        ),
        (
            "roadmap.postures",
            lambda a: a + 1e5,
            r"roadmap.*postures\[0, 0\] = .* must be within",
        ),
        (
            "roadmap.meta",
            lambda m: {
                **m,
                "maps": [[m["maps"][0][0], {**m["maps"][0][1], "task_dim": 2.0}]],
            },
            "task_dim must be an int",
        ),
        # issue 26: what a map file loaded for the checkpoint's robot would refuse resumed and grew on
        (
            "roadmap.postures",
            lambda a: np.full_like(a, 5.0),
            r"postures\[0, 0\] = 5 \(node 0, motor 'j0'\) must be within the motor limits \[-3, 3\]",
        ),
        (
            "roadmap.postures",
            lambda a: np.where(np.arange(a.shape[1]) == 2, -2.5000001, a),
            r"postures\[0, 2\] = -2.5 \(node 0, motor 'j2'\) must be within the motor limits \[-2.5, 2.5\]",
        ),
        (
            "roadmap.tasks",
            lambda a: a + 10.0,
            r"the task vector .* of node 0 \(map 'reach'\) must be inside the map's box task.lower \[0.3, -0.3\]",
        ),
        (
            "grower.stats",
            lambda s: {**s, "history": [{**s["history"][0], "nodes": 0, "added": 5}]},
            r"inconsistent: statistics.history\[0\] added 5 nodes but ends with 0",
        ),
        (
            "grower.stats",
            lambda s: {
                **s,
                "history": [
                    {**s["history"][0], "nodes": s["history"][0]["nodes"] + 3, "added": s["history"][0]["added"] + 3}
                ],
            },
            r"inconsistent: its statistics end with \d+ nodes in map 'reach', its roadmap holds \d+",
        ),
        (
            "grower.stats",
            lambda s: {**s, "history": [{**s["history"][0], "round": 7}]},
            r"inconsistent: statistics.history\[0\] is of round 7, not 1",
        ),
        (  # issue 26, left over: statistics.nodes was not checked
            "grower.stats",
            lambda s: {**s, "nodes": s["nodes"] + 3},
            r"inconsistent: its statistics count \d+ nodes, its roadmap holds \d+ in map 'reach'",
        ),
    ],
)
def test_crafted_checkpoint_fields_are_refused_before_anything_is_grown(
    grower, checkpoint_file, tmp_path, key, value, message
):
    p = checkpoint_with(checkpoint_file, tmp_path, key, value)
    with pytest.raises(nj.RoadmapFileError, match=message) as info:
        grower.grow(seed=0, checkpoint=p, resume=True)
    assert str(p) in str(info.value)


def test_an_emptied_roadmap_under_statistics_that_count_its_nodes_is_refused(grower, checkpoint_file, tmp_path):
    """Issue 26: a checkpoint whose roadmap has 0 nodes (every array emptied consistently: the map file rules
    hold) while its statistics say it grew some resumed and saved an empty map."""
    magic, version, entries = decode(checkpoint_file)
    stats = next(e[2] for e in entries if e[0] == "grower.stats")
    assert stats["history"][-1]["nodes"] > 0  # the round grew something
    for e in entries:
        if e[0].startswith("roadmap.") and e[1] == "array":
            e[2] = e[2][:0]
    p = tmp_path / "emptied.ckpt"
    p.write_bytes(encode(magic, version, entries))
    message = rf"inconsistent: its statistics end with {stats['history'][-1]['nodes']} nodes in map 'reach', its roadmap holds 0"
    with pytest.raises(nj.RoadmapFileError, match=message) as info:
        grower.grow(seed=0, checkpoint=p, resume=True)
    assert str(p) in str(info.value)
    assert rio.load_checkpoint(p)["grower.round"] == 1  # nothing was grown or saved


def test_load_applies_the_robot_s_limits_and_the_map_s_box_when_asked(map_file, tmp_path, grower):
    """The checks a resumed build applies are load's (roadmap.io.check_nodes): with the robot's limits and
    the map's box, a map file with postures beyond the limits or task vectors outside the box is refused."""
    toy = grower.spec.robot
    p = tmp_path / "m.trm"
    p.write_bytes(map_file)
    rm = load(p, lower=np.full(3, -1.0), upper=np.full(3, 1.0))  # rich_roadmap's postures are uniform in [-1, 1]
    with pytest.raises(nj.RoadmapFileError, match=r"m.trm.*postures\[\d+, \d+\] = .* must be within the motor limits"):
        load(p, lower=np.full(3, -0.5), upper=np.full(3, 0.5))
    # rich_roadmap's 'reach' nodes have y in [0.3, 0.8], its box [-0.3, 0.3]: loadable, but not "in the box"
    with pytest.raises(nj.RoadmapFileError, match=r"node \d+ \(map 'reach'\) must be inside the map's box"):
        load(p, in_box=True)
    assert len(load(p, in_box=["angle"])) == len(rm)  # a map without a box: nothing to check
    with pytest.raises(nj.UnknownNameError, match="nope"):
        load(p, in_box="nope")
    with pytest.raises(nj.ShapeError, match="lower"):
        load(p, lower=toy.lower[:2], upper=toy.upper[:2])


def test_grow_into_another_robot_s_roadmap_names_the_motor_count(grower):
    """Issue 26: it complained about the map description's rest instead."""
    with pytest.raises(nj.ModelMismatchError, match="grow.*2 motors against 3"):
        grower.grow(roadmap=Roadmap(("a", "b")))
    beyond = grower.new_roadmap()
    beyond.add_nodes(np.full((1, 3), 2.9), np.array([[0.5, 0.0]]), np.zeros(1), map="reach")
    with pytest.raises(nj.InvalidParameterError, match=r"grow\(roadmap=...\).*motor 'j1'.*\[-2.5, 2.5\]"):
        grower.grow(roadmap=beyond)


def test_a_checkpoint_s_statistics_count_its_roadmap_s_nodes(grower, checkpoint_file, tmp_path):
    """statistics.nodes is the count after the checkpoint's last round; one written before that (the count at
    the round's start, as builds then wrote it) still resumes; any other count is refused (above)."""
    _, _, entries = decode(checkpoint_file)
    stats = next(e[2] for e in entries if e[0] == "grower.stats")
    assert stats["nodes"] == stats["history"][-1]["nodes"] > 0
    assert stats["coverage"] == stats["history"][-1]["coverage"]
    old = checkpoint_with(checkpoint_file, tmp_path, "grower.stats", lambda s: {**s, "nodes": 0, "coverage": 0.0})
    assert resume_or_refuse(grower, old) is not None


def test_a_checkpoint_with_newer_statistics_fields_still_resumes(grower, checkpoint_file, tmp_path):
    p = checkpoint_with(
        checkpoint_file,
        tmp_path,
        "grower.stats",
        lambda s: {
            **s,
            "from_the_future": [1],
            "history": [{**s["history"][0], "new": "x"}],
        },
    )
    assert resume_or_refuse(grower, p) is not None


def test_every_refusal_is_the_library_s(map_file, tmp_path):
    """The refusals above are NGIKErrors (and OSErrors, as RoadmapFileError is one), never bare built-ins."""
    assert issubclass(nj.RoadmapFileError, NGIKError) and issubclass(nj.RoadmapFileError, OSError)
    with pytest.raises(NGIKError):
        load_checkpoint(field_file(map_file, tmp_path, ("maps",), None))
