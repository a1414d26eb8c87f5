"""Reliability: killed and interrupted builds, checkpoints, NaN costs, determinism.

The subprocess tests run ``tests/_grow_script.py`` (a small toy-arm map,
checkpointed every round) in real processes: uninterrupted, SIGKILLed with a
round in flight and resumed, and stopped by SIGINT / SIGTERM. The in-process
tests build the same grower (same programs: the persistent compilation cache
serves both) and interrupt it at chosen points.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ngik_jax as nj
from ngik_jax import costs
from ngik_jax.errors import RoadmapFileError
from ngik_jax.optimizers import make_optimizer, minimize
from roadmap import io as rio
from roadmap.grower import Grower, GrowInterrupted
from roadmap.spec import MapSpec

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _grow_script import grower as make_grower

SCRIPT = Path(__file__).with_name("_grow_script.py")
ROOT = SCRIPT.parent.parent
ROUNDS = 6


def same_map(a, b) -> None:
    """Nodes (postures, task points, costs, counts) and edges bit-equal."""
    assert len(a) == len(b)
    for x, y in (
        (a.postures, b.postures),
        ([a.tasks[m] for m in a.tasks], [b.tasks[m] for m in b.tasks]),
        (a.costs, b.costs),
        (a.successes, b.successes),
        (a.trials, b.trials),
        (a.edges, b.edges),
        (a.edge_lengths, b.edge_lengths),
    ):
        np.testing.assert_array_equal(x, y)


def ckpt_round(path) -> int:
    return int(rio.load_checkpoint(path)["grower.round"])


def ckpt_roadmap(path):
    st = rio.load_checkpoint(path)
    return rio.roadmap_from_state({k[8:]: v for k, v in st.items() if k.startswith("roadmap.")})


# ------------------------------------------------------------------ subprocesses
def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(ROOT), e.get("PYTHONPATH", "")])
    e.setdefault("JAX_COMPILATION_CACHE_DIR", "/tmp/jaxcache")
    e["JAX_PLATFORMS"] = "cpu"
    return e


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(SCRIPT), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env(),
        cwd=ROOT,
    )


def finish(proc: subprocess.Popen, timeout: float = 300) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def wait_for_line(proc: subprocess.Popen, prefix: str, timeout: float = 300) -> str:
    """Read the child's stdout until a line starts with ``prefix``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 1.0)
        if ready:
            line = proc.stdout.readline()
            if line.startswith(prefix):
                return line
            if line == "" and proc.poll() is not None:
                break
    proc.kill()
    _, err = proc.communicate()
    raise AssertionError(f"no line {prefix!r} from the child (rc {proc.returncode}); stderr:\n{err[-3000:]}")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted build, in its own process."""
    d = tmp_path_factory.mktemp("ref")
    rc, out, err = finish(start(str(d / "ref.ckpt"), str(d / "ref.trm"), "--rounds", str(ROUNDS)))
    assert rc == 0, err[-3000:]
    assert f"rounds={ROUNDS}" in out
    return rio.load(d / "ref.trm")


def test_sigkill_mid_build_then_resume_gives_the_uninterrupted_map(reference, tmp_path):
    ckpt, out = tmp_path / "b.ckpt", tmp_path / "b.trm"
    proc = start(str(ckpt), str(out), "--rounds", str(ROUNDS), "--pause-round", "3")
    wait_for_line(proc, "in-flight 3")  # rounds 0..2 are done and checkpointed, round 3 is solving
    proc.send_signal(signal.SIGKILL)
    rc, _, _ = finish(proc)
    assert rc == -signal.SIGKILL and not out.exists()
    assert ckpt_round(ckpt) == 3  # only the round in flight is lost
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # no temp file left behind
    rc, stdout, err = finish(start(str(ckpt), str(out), "--rounds", str(ROUNDS), "--resume"))
    assert rc == 0, err[-3000:]
    assert f"rounds={ROUNDS}" in stdout
    same_map(rio.load(out), reference)


@pytest.mark.parametrize(
    "sig",
    [
        pytest.param(signal.SIGINT, id="SIGINT"),  # SIGTERM: in process below
        pytest.param(signal.SIGTERM, id="SIGTERM", marks=pytest.mark.slow),
    ],
)
def test_ctrl_c_and_sigterm_save_and_exit_cleanly(reference, tmp_path, sig):
    ckpt, out = tmp_path / "c.ckpt", tmp_path / "c.trm"
    proc = start(str(ckpt), str(out), "--rounds", str(ROUNDS), "--pause-round", "2")
    wait_for_line(proc, "in-flight 2")
    proc.send_signal(sig)
    rc, _, err = finish(proc, timeout=120)
    assert rc == 128 + sig, err[-3000:]
    assert "Traceback" not in err
    assert f"interrupted by {sig.name} after 2 completed round(s)" in err
    assert ckpt_round(ckpt) == 2 and not out.exists()
    if sig == signal.SIGINT:  # the checkpoint resumes to the uninterrupted map
        rc, _, err = finish(start(str(ckpt), str(out), "--rounds", str(ROUNDS), "--resume"))
        assert rc == 0, err[-3000:]
        same_map(rio.load(out), reference)


# ------------------------------------------------------------------ in process
@pytest.fixture(scope="module")
def grower():
    return make_grower(ROUNDS)


@pytest.fixture(scope="module")
def uninterrupted(grower):
    return grower.grow(seed=0)


def test_the_same_seed_gives_the_same_map_in_another_process(uninterrupted, reference):
    same_map(uninterrupted[0], reference)


def failing_solve(grower, monkeypatch, at: int, action):
    """Make the solve of round ``at`` (0-based) call ``action`` first."""
    solve, calls = grower.solver.solve_batch, [0]

    def patched(*a, **k):
        calls[0] += 1
        if calls[0] == at + 1:
            action()
        return solve(*a, **k)

    monkeypatch.setattr(grower.solver, "solve_batch", patched)


def raise_interrupt():
    raise KeyboardInterrupt


def test_keyboard_interrupt_in_a_round_keeps_the_completed_rounds(grower, uninterrupted, monkeypatch, tmp_path):
    ckpt = tmp_path / "k.ckpt"
    failing_solve(grower, monkeypatch, 3, raise_interrupt)
    with pytest.raises(GrowInterrupted) as info:
        grower.grow(seed=0, checkpoint=ckpt)
    e = info.value
    assert isinstance(e, KeyboardInterrupt) and e.signal == "SIGINT" and e.checkpoint == str(ckpt)
    assert e.stats.stop_reason == "interrupted" and e.stats.rounds == 3 and len(e.stats.history) == 3
    assert "3 completed round(s)" in str(e)
    assert ckpt_round(ckpt) == 3
    same_map(e.roadmap, ckpt_roadmap(ckpt))  # the roadmap in hand is the checkpointed one
    assert e.stats.nodes == len(e.roadmap) > 0 and e.roadmap.num_edges == 0
    monkeypatch.undo()
    rm, stats = grower.grow(seed=0, checkpoint=ckpt, resume=True)
    assert stats.rounds == ROUNDS and stats.stop_reason == "max_rounds"
    same_map(rm, uninterrupted[0])


def test_a_signal_during_the_checkpoint_write_waits_for_it(grower, monkeypatch, tmp_path):
    """SIGINT arriving while round 2's nodes are added and saved: the round completes, then the build stops."""
    ckpt = tmp_path / "s.ckpt"
    save, calls = grower._save, [0]

    def save_with_signal(*a, **k):
        calls[0] += 1
        if calls[0] == 2:
            os.kill(os.getpid(), signal.SIGINT)  # handled (deferred) at once, in the main thread
        return save(*a, **k)

    monkeypatch.setattr(grower, "_save", save_with_signal)
    with pytest.raises(GrowInterrupted) as info:
        grower.grow(seed=0, checkpoint=ckpt)
    assert info.value.stats.rounds == 2 and ckpt_round(ckpt) == 2
    same_map(info.value.roadmap, ckpt_roadmap(ckpt))
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


def test_sigterm_in_process_and_handlers_restored(grower, monkeypatch):
    failing_solve(grower, monkeypatch, 1, lambda: os.kill(os.getpid(), signal.SIGTERM))
    with pytest.raises(GrowInterrupted) as info:
        grower.grow(seed=0)
    assert info.value.signal == "SIGTERM" and info.value.stats.rounds == 1 and info.value.checkpoint is None
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_an_application_sigterm_handler_is_left_alone(grower, monkeypatch):
    seen = []
    old = signal.signal(signal.SIGTERM, lambda s, f: seen.append(s))
    try:
        failing_solve(grower, monkeypatch, 0, lambda: os.kill(os.getpid(), signal.SIGTERM))
        _rm, stats = grower.with_stops(max_rounds=1).grow(seed=0)
        assert seen == [signal.SIGTERM] and stats.rounds == 1 and stats.stop_reason == "max_rounds"
    finally:
        signal.signal(signal.SIGTERM, old)


def test_bad_checkpoints_are_refused_before_anything_is_grown(grower, uninterrupted, tmp_path):
    path = tmp_path / "x.ckpt"
    rio.save(uninterrupted[0], path)  # a roadmap file where a checkpoint belongs
    with pytest.raises(RoadmapFileError, match="roadmap file: use load"):
        grower.grow(seed=0, checkpoint=path, resume=True)
    rio.save_checkpoint(path, {"something": 1})  # a checkpoint of something else
    with pytest.raises(RoadmapFileError, match="not a grower checkpoint.*grower.map"):
        grower.grow(seed=0, checkpoint=path, resume=True)
    grower.with_stops(max_rounds=1).grow(seed=0, checkpoint=path)
    st = rio.load_checkpoint(path)
    rio.save_checkpoint(path, {**st, "grower.stats": {**st["grower.stats"], "rounds": 7}})
    with pytest.raises(RoadmapFileError, match="inconsistent: round 1"):
        grower.grow(seed=0, checkpoint=path, resume=True)
    rio.save_checkpoint(path, {**st, "grower.round": "one"})
    with pytest.raises(RoadmapFileError, match="invalid round"):
        grower.grow(seed=0, checkpoint=path, resume=True)
    rio.save_checkpoint(path, {**st, "grower.stats": {**st["grower.stats"], "from_the_future": 1}})
    _, stats = grower.with_stops(max_rounds=1).grow(seed=0, checkpoint=path, resume=True)  # newer fields dropped
    assert stats.rounds == 1
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # a checkpoint cut short (a full disk)
    with pytest.raises(RoadmapFileError, match="truncated"):
        grower.grow(seed=0, checkpoint=path, resume=True)


# ------------------------------------------------------------------ numerical faults
def test_nan_and_inf_costs_never_become_nodes_and_are_reported(grower):
    """A user's term that is NaN where the tip's y > 0.1 and +inf where y < -0.15."""
    spec = grower.spec

    def broken(poses, q, world, params):
        y = poses.frame_pos[spec.robot.frame("tip"), 1]
        return jnp.where(y > 0.1, jnp.nan, jnp.where(y < -0.15, jnp.inf, 0.0))

    h = spec.cost + nj.compose(broken=costs.term(broken))
    bad = MapSpec("reach", spec.robot, h, spec.task, spec.lower, spec.upper, spec.spacing, world=spec.world)
    rm, stats = Grower(bad, grower.settings).grow(seed=0)
    assert stats.rounds == ROUNDS and stats.stop_reason == "max_rounds"  # nothing stopped the build
    assert stats.nonfinite > 0 and stats.nonfinite == sum(h["nonfinite"] for h in stats.history)
    T = rm.tasks["reach"]
    # most of the task box lies where the term is NaN or inf, so how many nodes a 6-round build
    # places depends on where its first one falls (1 to 8 over seeds 0-3, before and after xNES's
    # exponential changed): what holds for every seed is that each node is in the finite band
    assert len(T) >= 1 and np.all(T[:, 1] <= 0.1) and np.all(T[:, 1] >= -0.15)
    assert np.all(np.isfinite(rm.costs))
    assert uninterrupted_nonfinite(grower) == 0


def uninterrupted_nonfinite(grower) -> int:
    return grower.with_stops(max_rounds=1).grow(seed=0)[1].nonfinite


@pytest.mark.parametrize("name", ["xnes", "sir", "sird", "mh", "nelder_mead"])
def test_an_always_nan_objective_runs_to_its_budget_and_never_has_a_best(name):
    opt = make_optimizer(name, 2)
    res = minimize(
        opt,
        lambda X, data: jnp.full(X.shape[0], jnp.nan),
        jnp.array([0.2, -0.1]),
        jax.random.key(0),
        max_evals=40 * opt.popsize if opt.popsize < 10 else 4 * opt.popsize,
        lower=jnp.full(2, -1.0),
        upper=jnp.full(2, 1.0),
    )
    assert int(res.n_nonfinite) == int(res.n_evals) > 0
    assert np.isposinf(float(res.cost))
    np.testing.assert_allclose(np.asarray(res.x), [0.2, -0.1], rtol=1e-6)  # the start, never a NaN sample


# ------------------------------------------------------------------ determinism
def test_the_same_seed_gives_the_same_posture(toy):
    cost = nj.compose(
        home=costs.home_posture(toy, weight=0.01), reach=costs.position(toy, "tip", (0.5, 0.3, 0.6), weight=10.0)
    )
    a = nj.Solver(toy, cost, popsize=16, max_evals=640).solve(seed=3)
    b = nj.Solver(toy, cost, popsize=16, max_evals=640).solve(seed=3)
    c = nj.Solver(toy, cost, popsize=16, max_evals=640).solve(seed=4)
    np.testing.assert_array_equal(a.q, b.q)
    assert float(a.cost) == float(b.cost) and int(a.n_evals) == int(b.n_evals)
    assert not np.array_equal(a.q, c.q)


# ------------------------------------------------------------------ the command line
@pytest.mark.parametrize(("sig", "rc"), [("SIGINT", 130), ("SIGTERM", 143)])
def test_the_cli_reports_an_interrupted_build_in_one_line(grower, monkeypatch, capsys, sig, rc):
    from roadmap import cli

    rm = grower.new_roadmap()
    stats = grower.with_stops(max_rounds=1).grow(seed=0)[1]

    def interrupted_build(args):
        raise GrowInterrupted(rm, stats, "out/reach.ckpt", sig)

    monkeypatch.setattr(cli, "_cmd_build", interrupted_build)
    assert cli.main(["build", "reach"]) == rc
    err = capsys.readouterr().err.strip()
    assert err == f"trm: interrupted by {sig}; round 1 is saved in out/reach.ckpt (continue with --resume)"


def test_a_second_ctrl_c_while_the_build_stops_is_ignored(grower, monkeypatch):
    """Issue 26: a second Ctrl-C while the first unwound the build replaced GrowInterrupted (and its
    roadmap and statistics) with a bare KeyboardInterrupt."""
    rm, fired = grower.new_roadmap(), []

    def first():
        fired.append("first")
        raise KeyboardInterrupt

    failing_solve(grower, monkeypatch, 1, first)
    nodes_in_map = rm.nodes_in_map

    def second_ctrl_c_then(map):
        if fired == ["first"]:  # the build is handling the first interrupt
            fired.append("second")
            os.kill(os.getpid(), signal.SIGINT)
        return nodes_in_map(map)

    monkeypatch.setattr(rm, "nodes_in_map", second_ctrl_c_then)
    with pytest.raises(GrowInterrupted) as info:
        grower.grow(seed=0, roadmap=rm)
    assert fired == ["first", "second"] and info.value.stats.rounds == 1
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_second_ctrl_c_while_the_cli_reports_the_first_prints_no_traceback(grower, monkeypatch):
    """Issue 26: a Ctrl-C arriving while trm said where the round is saved was a KeyboardInterrupt traceback."""
    import io

    from roadmap import cli

    rm = grower.new_roadmap()
    stats = grower.with_stops(max_rounds=1).grow(seed=0)[1]

    armed = []

    def interrupted_build(args):
        armed.append(True)
        raise GrowInterrupted(rm, stats, "out/reach.ckpt", "SIGINT")

    class Stderr(io.StringIO):
        def write(self, text):
            if armed:
                os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C, while the first is reported
            return super().write(text)

    err = Stderr()
    monkeypatch.setattr(cli, "_cmd_build", interrupted_build)
    monkeypatch.setattr(sys, "stderr", err)
    assert cli.main(["build", "reach"]) == 130
    assert "interrupted by SIGINT; round 1 is saved in out/reach.ckpt" in err.getvalue()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
