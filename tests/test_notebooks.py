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
"""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
SLOW: set[str] = set()  # every notebook runs in the default test run
CELL_TIMEOUT_S = 900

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


@pytest.mark.parametrize("path", [_param(p) for p in NOTEBOOKS])
def test_notebook_runs_at_the_tiny_size_and_does_what_it_says(path, kernel_env):
    book = nbformat.read(str(path), as_version=4)
    book.cells.append(nbformat.v4.new_code_cell(CLAIMS[path.stem].strip()))  # this run's copy only
    client = nbclient.NotebookClient(
        book, timeout=CELL_TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    t0, cpu0 = time.perf_counter(), _children_cpu_s()
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{path.name}: a cell failed\n{exc}", pytrace=False)
    finally:  # the executed copy, outputs and all, next to its pictures (for a look after a failure)
        nbformat.write(book, str(kernel_env / f"{path.stem}.executed.ipynb"))
    elapsed, cpu = time.perf_counter() - t0, _children_cpu_s() - cpu0
    images = sum(
        1
        for c in book.cells
        if c.cell_type == "code"
        for o in c.outputs
        if "image/png" in o.get("data", {}) or "image/gif" in o.get("data", {})
    )
    assert images >= 1, f"{path.name} showed no picture"
    # the kernel's CPU time is what the wall time would be on a quiet machine (compiles are single-threaded)
    print(f"{path.name}: {elapsed:.0f} s wall, {cpu:.0f} s CPU in the kernel, {images} pictures")
    assert (kernel_env / path.stem).is_dir()
