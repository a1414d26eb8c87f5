"""Roadmap and checkpoint files: exact round trips, refusals, versions."""

from __future__ import annotations

import hashlib
import io as _io
import os
import struct
import tempfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ngik_jax.errors import InvalidParameterError, ModelMismatchError, RoadmapFileError
from roadmap import (
    CROSS,
    SCHEMA_VERSION,
    Roadmap,
    load,
    load_checkpoint,
    roadmap_from_state,
    roadmap_to_state,
    save,
    save_checkpoint,
)
from roadmap import io as rio
from roadmap.storing import file_format
from roadmap.storing import state as roadmap_state

MOTORS = ("torso_yaw", "l_shoulder", "l_elbow")


def free(qa, qb):
    return np.ones(len(qa), bool)


def sample_roadmap(seed: int = 0, n_left: int = 12, n_right: int = 9) -> Roadmap:
    rng = np.random.default_rng(seed)
    rm = Roadmap(MOTORS, model_name="icub_upper", model_hash="ab12", info={"k": [1, 2]})
    rm.add_map("left", task_dim=3, task={"site": "l_hand"}, cost={"w": 0.5}, spacing=0.04)
    rm.add_map("right", task_dim=2, task={"site": "r_hand"}, cost={}, note="x")
    rm.add_nodes(rng.normal(size=(n_left, 3)), rng.normal(size=(n_left, 3)), rng.exponential(size=n_left), map="left")
    rm.add_nodes(
        rng.normal(size=(n_right, 3)), rng.normal(size=(n_right, 2)), -rng.exponential(size=n_right), map="right"
    )
    rm.connect_knn(3, free, map="left")
    rm.connect_knn(3, free, map="right")
    rm.connect_maps(1, free)
    rm.record_trial(2, True)
    rm.record_trial(2, False)
    return rm


def assert_identical(a: Roadmap, b: Roadmap) -> None:
    assert a.meta == b.meta and len(a) == len(b)
    for i in range(len(a)):
        x, y = a.graph.nodes[i], b.graph.nodes[i]
        assert set(x) == set(y)
        for key in ("q", "t"):
            assert x[key].dtype == y[key].dtype == np.float64
            assert x[key].tobytes() == y[key].tobytes()
        assert struct.pack("<d", x["cost"]) == struct.pack("<d", y["cost"])
        assert (x["map"], x["successes"], x["trials"]) == (y["map"], y["successes"], y["trials"])
    ea = {frozenset(e[:2]): e[2] for e in a.graph.edges(data=True)}
    eb = {frozenset(e[:2]): e[2] for e in b.graph.edges(data=True)}
    assert ea.keys() == eb.keys()
    for k, d in ea.items():
        assert d["map"] == eb[k]["map"]
        assert struct.pack("<d", d["length"]) == struct.pack("<d", eb[k]["length"])


# ------------------------------------------------------------- round trip


def test_save_then_load_is_the_identity(tmp_path):
    rm = sample_roadmap()
    assert CROSS in {d["map"] for *_, d in rm.graph.edges(data=True)}
    path = tmp_path / "two_maps.trm"
    assert save(rm, path) == path  # the written file's Path
    back = load(path, model_hash="ab12", motor_names=MOTORS)
    assert_identical(rm, back)
    assert back.meta.schema_version == SCHEMA_VERSION
    np.testing.assert_array_equal(
        back.nearest_task([0, 0], 2, map="right")[0], rm.nearest_task([0, 0], 2, map="right")[0]
    )
    again = save(back, str(tmp_path / "again.trm"))  # a str path gives a Path too
    assert isinstance(again, Path) and again == tmp_path / "again.trm"
    assert again.read_bytes() == path.read_bytes()  # deterministic bytes


def test_empty_roadmap_round_trips(tmp_path):
    rm = Roadmap(MOTORS, model_name="m", model_hash="h")
    save(rm, tmp_path / "e.trm")
    assert_identical(rm, load(tmp_path / "e.trm"))


roadmaps = st.builds(
    lambda n, dims, seed, k: _random_map(n, dims, seed, k),
    st.integers(1, 5),
    st.lists(st.integers(1, 4), min_size=1, max_size=3),
    st.integers(0, 2**32 - 1),
    st.integers(1, 4),
)


def _random_map(n_dof, dims, seed, k) -> Roadmap:
    rng = np.random.default_rng(seed)
    rm = Roadmap([f"m{i}" for i in range(n_dof)], model_hash=str(seed), model_name="r")
    for j, m in enumerate(dims):
        rm.add_map(f"map{j}", task_dim=m, spacing=float(rng.uniform()))
        count = int(rng.integers(0, 6))
        scale = 10.0 ** rng.integers(-300, 100)  # extreme magnitudes too
        q_scale = 10.0 ** rng.integers(-300, 4)  # postures: up to the posture bound (1e4)
        rm.add_nodes(
            np.clip(rng.normal(size=(count, n_dof)) * q_scale, -1e4, 1e4),
            rng.normal(size=(count, m)),
            rng.normal(size=count) * scale**3,
            map=f"map{j}",
            successes=rng.integers(0, 9, count),
            trials=rng.integers(9, 20, count),
        )
    if len(rm) > 1:
        rm.connect_knn(k, lambda qa, qb: rng.uniform(size=len(qa)) < 0.7)
    return rm


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(roadmaps)
def test_property_save_load_identity(rm):
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "r.trm")
        save(rm, path)
        assert_identical(rm, load(path))


# --------------------------------------------------------------- refusals


@pytest.fixture(scope="module")
def good_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("good") / "good.trm"
    save(sample_roadmap(n_left=4, n_right=3), path)
    return path.read_bytes()


def write(tmp_path, data: bytes, name="x.trm"):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_flipped_bytes_are_detected_anywhere(tmp_path, good_file):
    p = tmp_path / "flip.trm"
    # every byte of the header and JSON, then every 3rd byte of the payload
    for i in list(range(300)) + list(range(300, len(good_file), 3)):
        bad = bytearray(good_file)
        bad[i] ^= 0x01 << (i % 8)
        p.write_bytes(bytes(bad))
        with pytest.raises(RoadmapFileError, match="magic|checksum|truncated|trailing"):
            load(p)


def test_every_truncation_is_detected(tmp_path, good_file):
    p = tmp_path / "cut.trm"
    for n in list(range(0, 100)) + list(range(100, len(good_file), 7)):
        p.write_bytes(good_file[:n])
        with pytest.raises(RoadmapFileError, match="truncated|empty"):
            load(p)


def test_appended_bytes_are_detected(tmp_path, good_file):
    with pytest.raises(RoadmapFileError, match="trailing"):
        load(write(tmp_path, good_file + b"\x00"))


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=400), st.booleans())
def test_property_random_bytes_never_load(tmp_path, data, with_magic):
    data = (rio.ROADMAP_MAGIC + data) if with_magic else data
    p = tmp_path / "random.trm"
    p.write_bytes(data)
    with pytest.raises(RoadmapFileError):
        load(p)
    with pytest.raises(RoadmapFileError):
        load_checkpoint(p)


def _png() -> bytes:
    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    ihdr = struct.pack(">IIBBBBB", 1, 1, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00\x00")) + chunk(b"IEND", b"")
    )


def test_foreign_files_are_refused_with_a_clear_message(tmp_path):
    with pytest.raises(RoadmapFileError, match="not an ngik-jax roadmap.*PNG"):
        load(write(tmp_path, _png(), "img.png"))
    buf = _io.BytesIO()
    np.savez(buf, postures=np.zeros((3, 3)))
    with pytest.raises(RoadmapFileError, match="not an ngik-jax roadmap.*npz"):
        load(write(tmp_path, buf.getvalue(), "plain.npz"))
    with pytest.raises(RoadmapFileError, match="empty"):
        load(write(tmp_path, b"", "empty.trm"))
    with pytest.raises(RoadmapFileError, match="cannot read"):
        load(tmp_path / "missing.trm")
    save_checkpoint(tmp_path / "c.ckpt", {"a": 1})
    with pytest.raises(RoadmapFileError, match="checkpoint file: use load_checkpoint"):
        load(tmp_path / "c.ckpt")
    save(Roadmap(MOTORS), tmp_path / "r.trm")
    with pytest.raises(RoadmapFileError, match=r"roadmap file: use load\(\)"):
        load_checkpoint(tmp_path / "r.trm")


def test_another_model_is_refused(tmp_path):
    path = tmp_path / "m.trm"
    save(sample_roadmap(), path)
    names = r"'icub_upper'.*'other'.*'ab12'.*'ff00'"
    with pytest.raises(ModelMismatchError, match=names):
        load(path, model_hash="ff00", model_name="other")
    with pytest.raises(ModelMismatchError, match="l_elbow"):
        load(path, model_hash="ab12", motor_names=("torso_yaw", "l_shoulder", "x"))


def test_valid_checksum_but_inconsistent_content_is_refused(tmp_path):
    state = roadmap_to_state(sample_roadmap())
    state["edges"] = state["edges"].copy()
    state["edges"][0, 1] = 10_000  # no such node
    p = tmp_path / "bad_edges.trm"
    file_format.write_state(p, rio.ROADMAP_MAGIC, SCHEMA_VERSION, state)
    with pytest.raises(
        RoadmapFileError, match=r"bad_edges.trm'.*invalid roadmap content: edges\[0\] = \[0, 10000\] must be node ids"
    ):
        load(p)
    state = roadmap_to_state(sample_roadmap())
    del state["costs"]
    file_format.write_state(p, rio.ROADMAP_MAGIC, SCHEMA_VERSION, state)
    with pytest.raises(RoadmapFileError, match="invalid roadmap content: missing entry 'costs'"):
        load(p)


def test_an_array_header_overrunning_the_payload_is_refused(tmp_path):
    payload = _io.BytesIO()
    np.lib.format.write_array_header_1_0(payload, {"descr": "<f8", "fortran_order": False, "shape": (10**15,)})
    doc = b'{"entries": [{"key": "a", "kind": "array"}]}'
    n_payload = len(payload.getvalue())
    header = file_format.HEADER.pack(rio.CHECKPOINT_MAGIC, 1, 0, len(doc), n_payload)
    body = doc + payload.getvalue()
    data = header + hashlib.sha256(header + body).digest() + body
    with pytest.raises(RoadmapFileError, match="overruns"):
        load_checkpoint(write(tmp_path, data, "huge.ckpt"))


# ------------------------------------------------------------ versions


def _versioned_file(tmp_path, version: int, state=None):
    state = dict(state or roadmap_to_state(sample_roadmap()))
    state["meta"] = {**state["meta"], "schema_version": version}
    p = tmp_path / f"v{version}.trm"
    file_format.write_state(p, rio.ROADMAP_MAGIC, version, state)
    return p


def test_newer_and_older_schema_versions_are_refused_by_name(tmp_path):
    newer = r"schema version 2 .*newer.*reads schema version\(s\) 1$"
    with pytest.raises(RoadmapFileError, match=newer):
        load(_versioned_file(tmp_path, 2))
    older = r"schema version 0 .*no migration.*version\(s\) 1$"
    with pytest.raises(RoadmapFileError, match=older):
        load(_versioned_file(tmp_path, 0))


def test_an_older_schema_is_migrated_when_a_migration_exists(tmp_path, monkeypatch):
    # Pretend schema 0 stored the postures under "q" and had no trial counts.
    rm = sample_roadmap()
    v0 = roadmap_to_state(rm)
    v0["q"] = v0.pop("postures")
    del v0["successes"], v0["trials"]
    path = _versioned_file(tmp_path, 0, v0)

    def migrate_0_to_1(state):
        state["postures"] = state.pop("q")
        n = len(state["postures"])
        state["successes"] = np.zeros(n, np.int64)
        state["trials"] = np.zeros(n, np.int64)
        return state

    monkeypatch.setitem(roadmap_state.MIGRATIONS, 0, migrate_0_to_1)
    back = load(path)
    assert back.meta.schema_version == SCHEMA_VERSION
    np.testing.assert_array_equal(back.postures, rm.postures)
    assert back.trials.sum() == 0 and back.num_edges == rm.num_edges


# ------------------------------------------------------------- atomicity


def test_a_failed_write_leaves_the_old_file_and_no_temp_file(tmp_path, monkeypatch):
    path = tmp_path / "map.trm"
    old = sample_roadmap(seed=1)
    save(old, path)
    before = path.read_bytes()

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rio.os, "fsync", broken_fsync)
    with pytest.raises(RoadmapFileError, match="cannot write.*No space"):
        save(sample_roadmap(seed=2), path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["map.trm"]
    with pytest.raises(InvalidParameterError, match="JSON"):
        rm = sample_roadmap(seed=3)
        rm.meta.info["bad"] = float("nan")
        save(rm, path)
    assert path.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["map.trm"]


def test_saved_files_get_the_usual_permissions(tmp_path):
    save(Roadmap(MOTORS), tmp_path / "r.trm")
    (tmp_path / "plain").write_bytes(b"")
    mode = os.stat(tmp_path / "r.trm").st_mode & 0o777
    assert mode == os.stat(tmp_path / "plain").st_mode & 0o777


# ------------------------------------------------------------ checkpoints


def test_checkpoint_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    state = {
        "mu": rng.normal(size=(4, 41)).astype(np.float32),
        "counts": np.arange(5, dtype=np.int8),
        "mask": np.array([True, False]),
        "z": np.array([1 + 2j]),
        "big_endian": np.arange(3, dtype=">f8"),
        "empty": np.empty((0, 3)),
        "view": rng.normal(size=(3, 4)).T[::2],
        "scalar": np.float64(0.1),
        "step": np.int64(7),
        "rng": {"seed": 3, "name": "pcg64", "list": [1, None, "x"], "ü": True},
        "note": "résumé",
        "nothing": None,
    }
    assert save_checkpoint(str(tmp_path / "g.ckpt"), state) == tmp_path / "g.ckpt"
    back = load_checkpoint(tmp_path / "g.ckpt")
    assert list(back) == list(state)
    for k, v in state.items():
        if isinstance(v, (np.ndarray, np.generic)):
            assert type(back[k]) is type(v) and back[k].dtype == v.dtype
            assert np.asarray(back[k]).shape == np.shape(v)
            assert np.asarray(back[k]).tobytes() == np.ascontiguousarray(v).tobytes()
        else:
            assert back[k] == v


def test_checkpoint_can_embed_a_roadmap(tmp_path):
    rm = sample_roadmap()
    state = {f"roadmap.{k}": v for k, v in roadmap_to_state(rm).items()}
    state["generation"] = 12
    save_checkpoint(tmp_path / "c.ckpt", state)
    back = load_checkpoint(tmp_path / "c.ckpt")
    sub = {k[len("roadmap.") :]: v for k, v in back.items() if k.startswith("roadmap.")}
    assert_identical(rm, roadmap_from_state(sub))
    assert back["generation"] == 12


def test_checkpoint_refusals(tmp_path):
    with pytest.raises(InvalidParameterError, match="object array"):
        save_checkpoint(tmp_path / "a", {"x": np.array([{}, 1], dtype=object)})
    with pytest.raises(InvalidParameterError, match="keys must be str"):
        save_checkpoint(tmp_path / "a", {1: 2})
    with pytest.raises(InvalidParameterError, match="JSON"):
        save_checkpoint(tmp_path / "a", {"x": float("inf")})
    with pytest.raises(InvalidParameterError, match="JSON"):
        save_checkpoint(tmp_path / "a", {"x": object()})
    assert not (tmp_path / "a").exists()
    save_checkpoint(tmp_path / "c", {"x": np.ones(3)})
    data = bytearray((tmp_path / "c").read_bytes())
    data[-1] ^= 0xFF
    with pytest.raises(RoadmapFileError, match="checksum"):
        load_checkpoint(write(tmp_path, bytes(data), "c2"))
    with pytest.raises(RoadmapFileError, match="truncated"):
        load_checkpoint(write(tmp_path, bytes(data[:-3]), "c3"))
    header = file_format.HEADER.pack(rio.CHECKPOINT_MAGIC, 9, 0, 2, 0)
    body = b"{}"
    p = write(tmp_path, header + hashlib.sha256(header + body).digest() + body, "v9")
    with pytest.raises(RoadmapFileError, match="checkpoint format version 9"):
        load_checkpoint(p)
