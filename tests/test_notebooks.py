"""The tutorial notebooks (``notebooks/*.ipynb``): committed clean, and they run.

Every notebook is executed top to bottom with nbclient at the tiny size
(``NGIK_NOTEBOOK_SIZE=tiny``), on the CPU, in a fresh kernel that imports this
checkout (``PYTHONPATH``) and shares the persistent JAX compilation cache with
the rest of the test run (00, 01 and 06 compile the same solver, so the cache
serves the later ones). A failing cell fails the test with that cell's source
and error. Every notebook runs in the default test run (about 7 minutes cold
on 2 CPU cores for all seven), so a notebook that breaks fails CI.

Running is not enough: after its own cells, each notebook's kernel runs the
checks of :data:`CLAIMS` on the notebook's variables (what it says it shows:
a solve that improves on its start, a plan found, a re-plan in the moved
world, a map file that reads back), so a notebook that runs but no longer does
what its text says fails too.

Memory: one kernel runs at a time, and each reports its peak resident memory, which must stay within
:data:`PEAK_RSS_HEADROOM` times what was measured (:data:`PEAK_RSS_MIB`). A kernel that dies is named
with how it ended (its signal), its last resident memory and the machine's available memory; one killed
from outside (SIGKILL, as the OOM killer of a loaded machine does, or SIGTERM) is run once more, with a
warning.
"""

from __future__ import annotations

import os
import re
import resource
import signal
import threading
import time
import warnings
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
SLOW: set[str] = set()  # every notebook runs in the default test run
CELL_TIMEOUT_S = 900
# nbclient's defaults (60 s to start a kernel, 4 s for a cell's last outputs) are short for a 2-core machine
# that other heavy processes load: the imports alone can take minutes there
STARTUP_TIMEOUT_S = 600
IOPUB_TIMEOUT_S = 60

# Each kernel's peak resident memory (VmHWM, MiB) at the tiny size, measured from a cold compilation cache
# on 2026-12-24 (docs/development.md); the test fails past PEAK_RSS_HEADROOM times it, so a notebook whose
# memory grows is noticed before it makes a loaded machine kill its kernel.
PEAK_RSS_MIB = {
    "00_quickstart": 1053,
    "01_costs_and_tasks": 934,
    "02_optimizers": 1211,
    "03_roadmaps": 1232,
    "04_bimanual_and_beyond": 1401,
    "05_your_robot": 1397,  # 1662 before it let the humanoid's compiled programs go (jax.clear_caches())
    "06_scaling": 980,
}
PEAK_RSS_HEADROOM = 1.5

# Run in each kernel after its claims: where ngik_jax came from (this checkout) and the kernel's peak memory.
# (VmHWM, not getrusage's ru_maxrss: on Linux that counts the pytest process the kernel was started from)
REPORT = """
import os as _os, re as _re, resource as _resource, sys as _sys, ngik_jax as _nj
if _os.path.exists("/proc/self/status"):
    _peak = int(_re.search(r"VmHWM:\\s+(\\d+) kB", open("/proc/self/status").read())[1]) / 2**10
else:
    _peak = _resource.getrusage(_resource.RUSAGE_SELF).ru_maxrss / (2**20 if _sys.platform == "darwin" else 2**10)
print(f"NGIK_KERNEL_REPORT {_peak:.0f} {_nj.__file__}")
"""

# What each notebook claims, checked in its kernel after its last cell (at the tiny size).
CLAIMS = {
    "00_quickstart": """
assert float(res.cost) < float(value.total[0]), ("the solve did not improve on home", res.cost, value.total)
assert np.all(np.diff(res.history_cost) <= 0) and res.history_cost[-1] == res.cost
moved = solver.problem(params={"reach": dict(cost.params["reach"], target=new_target)})
assert float(res2.cost) < float(solver.evaluate(robot.home[None], moved).total[0])
assert png.is_file() and png.stat().st_size > 0
""",
    "01_costs_and_tasks": """
assert not bool(values.feasible[0]) and values.raw["above_table"][0] > 0   # infeasible even at home, as it says
assert T.shape == (2, task.dim) and np.isfinite(T).all()
assert set(results) == set(runs) and all(np.isfinite(r.cost) for r in results.values())
assert float(results["collision off (weight 0)"].terms["collision"]) == 0.0   # weight 0: the count costs nothing
""",
    "02_optimizers": """
assert set(results) == set(S["algorithms"])
for name, r in results.items():
    assert np.all(np.diff(r["curve"], axis=1) <= 0), name          # best-so-far curves never rise
    assert np.all(r["curve"][:, -1] <= r["curve"][:, 0]), name
    assert np.allclose(r["curve"][:, -1], r["cost"]), name
""",
    "03_roadmaps": """
assert stats.nodes >= 2 and rm.num_edges >= 1
assert plan.nodes and np.linalg.norm(rm.tasks["reach"][plan.nodes[-1]] - goal) < 1e-9   # the far node, reached
assert plan2.nodes and plan2.path.shape[1] == robot.n_motors                      # re-planned in the moved world
assert checker(plan2.path[:-1], plan2.path[1:], key2).all()                       # its path is free there
assert len(again) == len(rm) and again.num_edges == rm.num_edges and gif.is_file()
""",
    "04_bimanual_and_beyond": """
assert {m for m in specs} <= set(rm.map_names) and added >= 1
assert plan.nodes and plan.nodes[-1] == goal
assert set(maps_on_path) == {"bimanual", "unscrew"}, maps_on_path                 # the plan crosses the maps
assert png.is_file()
""",
    "05_your_robot": """
assert human.n_motors == len(torso + right_arm) and np.isfinite(res.cost)
assert batch.cost.shape == (P,) and np.isfinite(batch.cost).all()
assert stats.nodes >= 2 and plan.nodes and np.isfinite(plan.duration)
assert jaco.npair > 0
assert (quad.kinematics, quad.contacts) == ("tree", "primitive") and "cylinder" in quad.summary()  # the fast path
assert foot_error.shape == (QP,) and foot_error.max() < 0.01, foot_error                   # every toe within 1 cm
assert np.all(np.asarray(quad_batch.raw["collision"]) == 0) and np.all(quad_batch.feasible)  # contact-free
assert quad_stats.nodes >= 2 and quad_plan.nodes and np.isfinite(quad_plan.duration)         # a map, a plan on it
""",
    "06_scaling": """
assert len(rates) == len(BATCHES) and all(r > 0 for r in rates)
assert batch.cost.shape == (P,) and np.isfinite(batch.cost).all()
""",
}


def _param(path: Path):
    marks = [pytest.mark.slow] if path.stem in SLOW else []
    return pytest.param(path, id=path.stem, marks=marks)


def test_the_seven_notebooks_exist():
    names = [p.stem for p in NOTEBOOKS]
    assert [n[:2] for n in names] == [f"{i:02d}" for i in range(7)], names


@pytest.mark.parametrize("path", [pytest.param(p, id=p.stem) for p in NOTEBOOKS])
def test_notebook_is_committed_without_outputs(path):
    book = nbformat.read(str(path), as_version=4)
    nbformat.validate(book)
    for i, cell in enumerate(book.cells):
        if cell.cell_type == "code":
            assert cell.outputs == [], f"{path.name} cell {i} has outputs: strip them (python notebooks/_build.py)"
            assert cell.execution_count is None, f"{path.name} cell {i} has an execution count"
    first = book.cells[1]
    assert first.cell_type == "code" and "google.colab" in first.source  # the Colab install cell
    assert "NGIK_NOTEBOOK_SIZE" in book.cells[2].source


def _children_cpu_s() -> float:
    """CPU seconds of the finished child processes (the notebook kernels)."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """The environment every notebook kernel starts in (kernels inherit os.environ)."""
    out = tmp_path_factory.mktemp("notebook_out")
    env = {
        "NGIK_NOTEBOOK_SIZE": "tiny",
        "NGIK_NOTEBOOK_OUT": str(out),
        "JAX_PLATFORMS": "cpu",
        "PYTHONPATH": os.pathsep.join(
            [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
        ),
        "TQDM_DISABLE": "1",
    }
    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)
        yield out


class _KernelWatch:
    """One notebook run's kernel process: how it ended and, sampled each second (Linux), its resident memory
    and the machine's available memory, for the message when it dies ("Kernel died" says nothing else)."""

    def __init__(self, client):
        self.process = None
        self.rss_mib = self.peak_mib = 0.0
        self.available_mib: float | None = None  # the least seen
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        client.on_notebook_start = lambda notebook: self._start(client)  # nbclient's hook: the kernel is up

    def _start(self, client) -> None:
        self.process = getattr(client.km.provisioner, "process", None)
        if self.process is not None and os.path.exists(f"/proc/{self.process.pid}/status"):
            self._thread = threading.Thread(target=self._sample, args=(self.process.pid,), daemon=True)
            self._thread.start()

    def _sample(self, pid: int) -> None:
        while not self._stop.wait(1.0):
            try:
                status, meminfo = Path(f"/proc/{pid}/status").read_text(), Path("/proc/meminfo").read_text()
            except OSError:
                return
            rss, hwm = (re.search(rf"{k}:\s+(\d+) kB", status) for k in ("VmRSS", "VmHWM"))
            avail = re.search(r"MemAvailable:\s+(\d+) kB", meminfo)
            if rss and hwm:
                self.rss_mib, self.peak_mib = int(rss[1]) / 1024, int(hwm[1]) / 1024
            if avail:
                a = int(avail[1]) / 1024
                self.available_mib = a if self.available_mib is None else min(self.available_mib, a)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def returncode(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def killed(self) -> bool:
        """Killed by SIGKILL or SIGTERM: from outside (the OOM killer of a loaded machine, a kill), not a crash."""
        return self.returncode() in (-signal.SIGKILL, -signal.SIGTERM)

    def describe(self) -> str:
        rc = self.returncode()
        how = (
            "its exit status is unknown"
            if rc is None
            else f"killed by {signal.Signals(-rc).name}"
            if rc < 0
            else f"exit status {rc}"
        )
        seen = f"; last seen at {self.rss_mib:.0f} MiB resident (peak {self.peak_mib:.0f} MiB)" if self.peak_mib else ""
        free = f", the machine's available memory down to {self.available_mib:.0f} MiB" if self.available_mib else ""
        return how + seen + free


def _execute(path: Path, kernel_env: Path, claims: str | None = None):
    """Run a fresh copy of the notebook (its cells, its CLAIMS, REPORT) in a new kernel.

    Returns the executed copy, the kernel's watch, and None or, if the kernel died, what the watch saw.
    """
    book = nbformat.read(str(path), as_version=4)
    book.cells.append(nbformat.v4.new_code_cell(CLAIMS[path.stem].strip() if claims is None else claims))
    book.cells.append(nbformat.v4.new_code_cell(REPORT.strip()))  # this run's copy only
    client = nbclient.NotebookClient(
        book,
        timeout=CELL_TIMEOUT_S,
        startup_timeout=STARTUP_TIMEOUT_S,
        iopub_timeout=IOPUB_TIMEOUT_S,
        kernel_name="python3",
        resources={"metadata": {"path": str(path.parent)}},
    )
    watch = _KernelWatch(client)
    try:
        client.execute()
    except nbclient.exceptions.DeadKernelError:
        watch.stop()
        if getattr(client, "_async_cleanup_kernel_future", None) is not None:
            # nbclient's SIGINT/SIGTERM handler shut the kernel down: this test run was interrupted (Ctrl-C)
            raise KeyboardInterrupt(f"{path.name}: interrupted") from None
        cells = f"code cell {client.code_cells_executed} of {sum(c.cell_type == 'code' for c in book.cells)}"
        return book, watch, f"{path.name}: the kernel died in {cells} ({watch.describe()})"
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{path.name}: a cell failed\n{exc}", pytrace=False)
    finally:  # the executed copy, outputs and all, next to its pictures (for a look after a failure)
        watch.stop()
        nbformat.write(book, str(kernel_env / f"{path.stem}.executed.ipynb"))
    return book, watch, None


def _run(path: Path, kernel_env: Path, claims: str | None = None):
    """:func:`_execute`, once more if the kernel was killed from outside: on a machine that other heavy processes
    load, its OOM killer (or someone's kill) may pick the kernel; a second run tells that from a notebook that
    itself grows past the memory. The executed copy; a kernel that died (twice) fails the test."""
    book, watch, died = _execute(path, kernel_env, claims)
    if died and watch.killed():
        warnings.warn(f"{died}: running it once more", stacklevel=2)
        book, watch, died = _execute(path, kernel_env, claims)
    if died:
        pytest.fail(died, pytrace=False)
    return book


@pytest.mark.parametrize("path", [_param(p) for p in NOTEBOOKS])
def test_notebook_runs_at_the_tiny_size_and_does_what_it_says(path, kernel_env):
    t0, cpu0 = time.perf_counter(), _children_cpu_s()
    book = _run(path, kernel_env)
    elapsed, cpu = time.perf_counter() - t0, _children_cpu_s() - cpu0
    images = sum(
        1
        for c in book.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {}) or "image/gif" in o.get("data", {})
    )
    assert images >= 1, f"{path.name} showed no picture"
    report = re.search(r"NGIK_KERNEL_REPORT (\d+) (.+)", "".join(o.get("text", "") for o in book.cells[-1].outputs))
    assert report, f"{path.name}: the kernel's report is missing: {book.cells[-1].outputs}"
    peak, origin = int(report[1]), Path(report[2].strip()).resolve()
    assert origin.is_relative_to(ROOT / "ngik_jax"), f"the kernel imported ngik_jax from {origin}, not from {ROOT}"
    # the kernel's CPU time is what the wall time would be on a quiet machine (compiles are single-threaded)
    print(f"{path.name}: {elapsed:.0f} s wall, {cpu:.0f} s CPU in the kernel, peak {peak} MiB, {images} pictures")
    bound = PEAK_RSS_HEADROOM * PEAK_RSS_MIB[path.stem]
    assert peak <= bound, (
        f"{path.name}: the kernel's peak resident memory {peak} MiB is over {bound:.0f} MiB "
        f"({PEAK_RSS_HEADROOM} x the {PEAK_RSS_MIB[path.stem]} MiB measured): what grew? (docs/development.md)"
    )
    assert (kernel_env / path.stem).is_dir()


def test_a_kernel_that_dies_is_named_with_its_signal_and_memory(kernel_env, tmp_path):
    """Issue 26: a loaded machine lost notebook 05's kernel, and nbclient said only "Kernel died"."""
    book = nbformat.v4.new_notebook()
    book.cells = [
        nbformat.v4.new_code_cell("import os, signal, time\nx = bytearray(64 * 2**20)  # 64 MiB resident"),
        nbformat.v4.new_code_cell("time.sleep(2.5)\nos.kill(os.getpid(), signal.SIGKILL)"),
    ]
    path = tmp_path / "dies.ipynb"
    nbformat.write(book, str(path))
    _, watch, died = _execute(path, kernel_env, claims="")
    assert watch.killed() and died, died
    assert re.fullmatch(
        r"dies.ipynb: the kernel died in code cell 2 of 4 \(killed by SIGKILL; last seen at \d+ MiB resident "
        r"\(peak \d+ MiB\), the machine's available memory down to \d+ MiB\)",
        died,
    ), died
    assert watch.peak_mib >= 64


def test_a_kernel_killed_from_outside_runs_once_more(kernel_env, tmp_path):
    """A kernel killed (SIGKILL: the OOM killer) runs once more, with a warning; one that crashes does not."""
    mark = tmp_path / "killed_once"
    book = nbformat.v4.new_notebook()
    book.cells = [
        nbformat.v4.new_code_cell(
            f"import os, pathlib, signal\nmark = pathlib.Path({str(mark)!r})\n"
            "if not mark.exists():\n    mark.touch()\n    os.kill(os.getpid(), signal.SIGKILL)"
        )
    ]
    path = tmp_path / "once.ipynb"
    nbformat.write(book, str(path))
    with pytest.warns(UserWarning, match=r"once.ipynb: the kernel died .*killed by SIGKILL.*: running it once more"):
        done = _run(path, kernel_env, claims="assert mark.exists()")
    assert "NGIK_KERNEL_REPORT" in "".join(o.get("text", "") for o in done.cells[-1].outputs)
    book.cells[0].source = "import os, signal\nos.kill(os.getpid(), signal.SIGSEGV)"  # a crash: no second run
    nbformat.write(book, str(path))
    with pytest.raises(pytest.fail.Exception, match=r"killed by SIGSEGV"):
        _run(path, kernel_env, claims="")
