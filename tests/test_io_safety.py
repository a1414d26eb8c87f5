"""Writers that never lose a map, and requests bounded before they fill the memory.

* The output lock: a second process writing the same map or checkpoint (or
  a second ``trm build`` into the same output) is refused with a message
  naming the first; the lock dies with its process however it dies.
* Temporary files of a save killed before its rename are removed by the
  next save of the same file; names as long as ``open()`` accepts can be
  saved (their temporaries and locks are renamed to fit NAME_MAX).
* ``densify``, the planner and the edge checker refuse (or split) requests
  that would not fit, with the estimate, before allocating.

The holders of locks and the killed writers are real processes.
"""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

import ngik_jax as nj
from roadmap import (
    EdgeChecker,
    Planner,
    Roadmap,
    densify,
    load,
    load_checkpoint,
    save,
    save_checkpoint,
    segment_points,
)
from roadmap import io as rio
from roadmap.cli import main
from roadmap.storing import file_safety

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _grow_script import grower as make_grower

ROOT = Path(__file__).resolve().parent.parent


def small_roadmap(n: int = 6) -> Roadmap:
    rng = np.random.default_rng(0)
    rm = Roadmap(("j0", "j1", "j2"), model_name="toy", model_hash="h")
    rm.add_map("reach", task_dim=2, spacing=0.1)
    rm.add_nodes(rng.uniform(-1, 1, (n, 3)), rng.uniform(size=(n, 2)), rng.exponential(size=n))
    rm.connect_knn(2, lambda qa, qb: np.ones(len(qa), bool))
    return rm


def child(code: str, *args: str) -> subprocess.Popen:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        "JAX_PLATFORMS": "cpu",
    }
    return subprocess.Popen(
        [sys.executable, "-c", code, *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


# The children import roadmap.io without running the packages' __init__ (which import JAX and
# MuJoCo, seconds on a small CI machine): a lock holder or a writer needs only the file module.
LIGHT = """
import sys, types
for name in ("ngik_jax", "roadmap"):
    pkg = types.ModuleType(name)
    pkg.__path__ = [name]
    sys.modules[name] = pkg
"""

HOLD = (
    LIGHT
    + """
from roadmap.storing import io
lock = io.output_lock(sys.argv[1])
lock.__enter__()
print("held", flush=True)
sys.stdin.read()
"""
)


@pytest.fixture
def holder():
    """Start a process holding the output lock of a path; stop it at the end."""
    procs = []

    def start(path) -> subprocess.Popen:
        proc = child(HOLD, str(path))
        line = proc.stdout.readline()
        assert line == "held\n", (
            line,
            proc.stderr.read() if proc.poll() is not None else "",
        )
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=60)
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            pipe.close()


def others(folder: Path, *keep: str) -> list[str]:
    return sorted(set(os.listdir(folder)) - set(keep))


# ------------------------------------------------------------------ the lock
def test_a_second_writer_is_refused_naming_the_first(tmp_path, holder):
    path = tmp_path / "m.trm"
    save(small_roadmap(), path)
    before = path.read_bytes()
    proc = holder(path)
    pattern = rf"cannot write roadmap file '.*m\.trm': it is being written by another process \(pid {proc.pid} on host"
    with pytest.raises(nj.RoadmapFileError, match=pattern):
        save(small_roadmap(9), path)
    with (
        pytest.raises(nj.RoadmapFileError, match=f"pid {proc.pid}"),
        rio.output_lock(path),
    ):
        pass
    assert path.read_bytes() == before  # the first writer's file is untouched
    proc.stdin.close()  # the holder exits without releasing: the kernel drops its lock
    assert proc.wait(timeout=60) == 0
    save(small_roadmap(9), path)
    assert len(load(path)) == 9
    # the lock file left by the holder was taken over and removed
    assert others(tmp_path, "m.trm") == []


def test_a_killed_holder_s_lock_is_taken_over(tmp_path, holder):
    path = tmp_path / "c.ckpt"
    proc = holder(path)
    with pytest.raises(nj.RoadmapFileError, match=rf"checkpoint file .*\(pid {proc.pid}"):
        save_checkpoint(path, {"round": 1})
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    save_checkpoint(path, {"round": 2})
    assert load_checkpoint(path) == {"round": 2} and others(tmp_path, "c.ckpt") == []


def test_the_lock_is_reentrant_in_one_process_and_writes_are_serialised(tmp_path):
    path = tmp_path / "m.trm"
    with rio.output_lock(path) as key:
        assert os.path.exists(key) and f'"pid": {os.getpid()}' in Path(key).read_text()
        save(small_roadmap(), path)  # the holder itself may write
        save(small_roadmap(7), path)
    errors = []

    def writer(n):
        try:
            for _ in range(10):
                save(small_roadmap(n), path)
        except Exception as e:  # noqa: BLE001 - collected for the assertion
            errors.append(e)

    threads = [threading.Thread(target=writer, args=(n,)) for n in (5, 6, 7)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(load(path)) in (5, 6, 7)
    assert others(tmp_path, "m.trm") == []


def test_a_build_into_a_busy_checkpoint_is_refused_before_any_round(tmp_path, holder):
    path = tmp_path / "g.ckpt"
    proc = holder(path)
    grower = make_grower(1)
    with pytest.raises(nj.RoadmapFileError, match=f"checkpoint .*g.ckpt.*pid {proc.pid}"):
        grower.grow(seed=0, checkpoint=path)
    assert not path.exists()


def test_trm_build_into_an_output_another_build_writes_is_refused(tmp_path, holder, capsys):
    # what a running 'trm build reach --out tmp_path' holds
    proc = holder(tmp_path / "reach.trm")
    code = main(["build", "reach", "--out", str(tmp_path), "--nodes", "4", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert re.search(
        rf"trm: error: cannot write map file '.*reach\.trm': it is being written by another process "
        rf"\(pid {proc.pid}",
        err,
    ), err
    assert others(tmp_path, ".reach.trm.lock") == []  # refused before growing anything


# ------------------------------------------------------------------ temporary files
KILLED_SAVE = (
    LIGHT
    + """
import os, time
import numpy as np
from roadmap.storing import io
from roadmap.storing.graph import Roadmap
rm = Roadmap(("a", "b"))
rm.add_map("m", task_dim=1)
rm.add_nodes(np.zeros((1000, 2)), np.zeros((1000, 1)), np.zeros(1000))
def hang(fd):
    print("writing", flush=True)
    time.sleep(300)
io.os.fsync = hang
io.save(rm, sys.argv[1])
"""
)


def killed_save(path: Path) -> None:
    proc = child(KILLED_SAVE, str(path))
    assert proc.stdout.readline() == "writing\n", proc.stderr.read()
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)


@pytest.mark.parametrize("name", ["m.trm", "m" * 251 + ".trm"], ids=["short", "255 bytes"])
def test_a_killed_save_s_temporary_is_removed_by_the_next_save(tmp_path, name):
    path = tmp_path / name
    save(small_roadmap(), path)
    killed_save(path)
    left = [f for f in others(tmp_path, name) if f.endswith(".tmp")]
    # what nothing removed before
    assert len(left) == 1 and os.path.getsize(tmp_path / left[0]) > 10_000
    unrelated = [
        f
        for f in (
            f".{name}.backup.tmp",
            f"{name}.0123456789ab.tmp",
            ".other.trm.0123456789ab.tmp",
            ".trm-0123456789abcdef.0123456789ab.tmp",
        )
        if len(f) <= 255
    ]
    for f in unrelated:
        (tmp_path / f).write_bytes(b"not ours")
    assert len(load(path)) == 6  # the kill left the old file whole
    save(small_roadmap(8), path)
    assert len(load(path)) == 8
    # the killed save's temporary and lock file are gone
    assert others(tmp_path, name, *unrelated) == []


@pytest.mark.parametrize(
    "name",
    ["m" * 251 + ".trm", "é" * 120 + ".trm", "m" * 233 + ".trm"],
    ids=["255 ascii bytes", "244 utf-8 bytes", "237 bytes"],
)
def test_every_name_open_accepts_can_be_saved(tmp_path, name):
    path = tmp_path / name
    with open(path, "wb"):  # the name is legal
        pass
    os.unlink(path)
    rm = small_roadmap()
    assert save(rm, path) == path and len(load(path)) == len(rm)
    save_checkpoint(path, {"x": np.arange(3)})
    assert load_checkpoint(path)["x"].tolist() == [0, 1, 2]
    assert others(tmp_path, name) == []
    fits = len(os.fsencode(f".{name}.0123456789ab.tmp")) <= 255
    assert file_safety._temp_prefix(str(tmp_path), name) == (
        f".{name}." if fits else f".trm-{hashlib.sha256(os.fsencode(name)).hexdigest()[:16]}."
    )


def test_names_and_folders_open_refuses_are_library_errors(tmp_path):
    with pytest.raises(nj.RoadmapFileError, match="cannot write roadmap file .*too long"):
        save(small_roadmap(), tmp_path / ("m" * 252 + ".trm"))
    with pytest.raises(nj.RoadmapFileError, match="names a folder"):
        save(small_roadmap(), str(tmp_path) + os.sep)
    with pytest.raises(nj.RoadmapFileError, match="cannot write roadmap file"):
        save(small_roadmap(), tmp_path / "missing" / "m.trm")
    assert os.listdir(tmp_path) == []


def test_what_is_no_file_name_is_refused_naming_the_argument(tmp_path):
    """None, numbers, bytes and NUL bytes reached os.fspath, the lock table or open() (TypeError, KeyError,
    ValueError); now each is the library's error naming the function and its argument, before any file."""
    rm, nul = small_roadmap(), str(tmp_path / "a\0b.trm")
    cases = [
        (lambda: load(None), r"roadmap.io.load: path must be a file name \(a str or os.PathLike\), got None"),
        (lambda: load(3), r"roadmap.io.load: path must be a file name .*got 3 \(int\)"),
        (lambda: load(b"m.trm"), r"roadmap.io.load: path must be .*\(bytes\)"),
        (lambda: load(nul), r"roadmap.io.load: path '.*a\\x00b.trm' holds a NUL byte"),
        (lambda: save(rm, None), r"roadmap.io.save: path must be a file name"),
        (lambda: save(rm, nul), r"roadmap.io.save: path .* holds a NUL byte"),
        (lambda: load_checkpoint(None), r"roadmap.io.load_checkpoint: path must be"),
        (lambda: save_checkpoint(None, {}), r"roadmap.io.save_checkpoint: path must be"),
        (lambda: save_checkpoint(nul, {}), r"roadmap.io.save_checkpoint: path .* holds a NUL byte"),
        (lambda: rio.output_lock(4.5).__enter__(), r"roadmap.io.output_lock: path must be"),
    ]
    for fn, pattern in cases:
        with pytest.raises(nj.InvalidParameterError, match=pattern):
            fn()
    assert os.listdir(tmp_path) == []


def test_a_checkpoint_entry_nested_too_deeply_is_refused_naming_it(tmp_path):
    """10 000 nested lists were a RecursionError from the JSON encoder; 100 levels still write and read back."""
    deep = []
    for _ in range(10_000):
        deep = [deep]
    with pytest.raises(nj.InvalidParameterError, match=r"state\['extra'\] nests lists or dicts more than 100 levels"):
        save_checkpoint(tmp_path / "c.ckpt", {"extra": deep})
    cycle: list = []
    cycle.append(cycle)
    with pytest.raises(nj.InvalidParameterError, match=r"state\['loop'\] must be JSON-serialisable.*[Cc]ircular"):
        save_checkpoint(tmp_path / "c.ckpt", {"loop": cycle})
    assert os.listdir(tmp_path) == []
    fits: list = []
    for _ in range(99):
        fits = [fits]
    save_checkpoint(tmp_path / "c.ckpt", {"extra": fits})
    assert load_checkpoint(tmp_path / "c.ckpt")["extra"] == fits


# ------------------------------------------------------------------ memory
def test_densify_refuses_a_path_that_would_not_fit_with_the_estimate():
    # what tests/test_fuzz.py::test_planner_queries once found: 8.2e9 steps, 61 GiB, OOM-killed
    with pytest.raises(
        nj.InvalidParameterError,
        match=r"would make 8\.24e\+09 points \(123 GiB for 2 joints\), "
        r"more than max_points=1000000",
    ):
        densify([[0.0, 0.0], [0.0, 4.12e8]], 0.05)
    with pytest.raises(nj.InvalidParameterError, match=r"1e\+12 points"):
        densify([[0.0], [1.0]], 1e-12)
    with pytest.raises(nj.InvalidParameterError, match="more points than a float counts"):
        densify([[0.0], [1.0]], 5e-324)
    # the bound is exact
    assert len(densify([[0.0], [1.0]], 1e-3, max_points=1001)) == 1001
    with pytest.raises(nj.InvalidParameterError, match="max_points=1000"):
        densify([[0.0], [1.0]], 1e-3, max_points=1000)
    with pytest.raises(nj.InvalidParameterError, match="max_points must be an integer"):
        densify([[0.0], [1.0]], 0.1, max_points=1.5)


def test_the_planner_refuses_far_postures_and_tiny_steps_before_allocating():
    rm = small_roadmap()
    free = lambda qa, qb, key: np.ones(len(qa), bool)
    planner = Planner(rm, free, k_connect=2)
    with pytest.raises(
        nj.InvalidParameterError,
        match=r"start_q holds a coordinate of magnitude 4\.12e\+08",
    ):
        planner.plan([0.0, 4.12e8, 0.0], 0)
    with pytest.raises(nj.InvalidParameterError, match="goal posture .* posture bound"):
        planner.plan([0.0, 0.0, 0.0], [1e5, 0.0, 0.0])
    tiny = Planner(rm, free, k_connect=2, max_step=1e-12)
    with pytest.raises(
        nj.InvalidParameterError,
        match=r"max_step=1e-12 would make .* points .*max_points",
    ):
        tiny.plan(rm.postures[0], len(rm) - 1)
    plan = Planner(rm, free, k_connect=2, max_step=1e-3, max_points=10**7).plan(rm.postures[0], len(rm) - 1)
    assert len(plan.path) > 1000  # a larger bound lets it through


def test_segment_counts_never_overflow_into_a_one_point_check():
    """segment_points(..., 1e-300) used to say 1 (the int64 cast of inf): an edge checked at its start only."""
    qa, qb = np.zeros((2, 3)), np.array([[1.0, 0, 0], [0.02, 0, 0]])
    assert segment_points(qa, qb, 0.01).tolist() == [101, 3]
    with pytest.raises(nj.InvalidParameterError, match="sample points at max_step=1e-300"):
        segment_points(qa, qb, 1e-300)
    # counted exactly enough; the edge checker refuses it, below
    assert segment_points(qa, qb, 1e-18)[0] > 10**17


@pytest.fixture(scope="module")
def world(toy):
    return nj.move(toy, nj.default_world(toy), "ball", pos=(0.55, 0.1, 0.5))


def test_the_edge_checker_splits_long_segments_and_bounds_its_calls(toy, toy_fk, world):
    checker = EdgeChecker(toy, max_step=0.02, world=world, point_buckets=(64,))
    with pytest.raises(
        nj.InvalidParameterError,
        match=r"needs 1e\+16 sample points, more than max_points",
    ):
        EdgeChecker(toy, max_step=1e-16, world=world).check(np.zeros((1, 3)), [[1.0, 0, 0]])
    # straight arm swept about j0 through the ball (blocked) and away from it (free), 76 to 301 points each
    qa = np.array([[-3.0, 0, 0], [-0.6, 0, 0], [0.6, 0, 0], [-0.6, 0, 0]])
    qb = np.array([[3.0, 0, 0], [0.9, 0, 0], [1.2, 0, 0], [-0.2, 0, 0]])
    assert segment_points(qa, qb, 0.02).max() > 64  # longer than the only bucket
    ok = checker.check(qa, qb)
    s = np.linspace(0, 1, 1201)[None, :, None]
    dense = (qa[:, None] + s * (qb - qa)[:, None]).reshape(-1, 3)
    dist = np.asarray(toy_fk(np.asarray(dense, np.float32), world).contact_dist)
    np.testing.assert_array_equal(ok, np.all(dist.reshape(len(qa), -1) >= 0, axis=1))
    assert ok.tolist() == [False, False, True, True]
    # one program: the long segments went through the 64-point bucket in pieces
    assert checker.n_traces == 1
