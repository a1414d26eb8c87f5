"""Write the tutorial notebooks (``notebooks/NN_*.ipynb``) from the cells below.

Run ``python notebooks/_build.py`` after editing; the notebooks are written
with their outputs stripped and execution counts null (the test suite checks
that, and executes every notebook at ``NGIK_NOTEBOOK_SIZE=tiny``).

Every notebook opens with the same two cells: one that installs the library
in a fresh Colab runtime (and does nothing elsewhere), and one that picks the
problem sizes: ``NGIK_NOTEBOOK_SIZE`` = ``tiny`` (the tests), ``cpu`` (the
default on a CPU: a few minutes) or ``gpu`` (the default when JAX sees a GPU).
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

INSTALL = """\
# In a fresh Colab runtime, install ngik-jax first (with pip, saying so); anywhere else this cell does nothing.
# (Set NGIK_JAX_SOURCE to the pip spec of your copy, e.g. "git+https://<host>/<you>/ngik-jax.git".)
import importlib.util, os, subprocess, sys
if importlib.util.find_spec("google.colab") and not importlib.util.find_spec("ngik_jax"):
    source = os.environ.get("NGIK_JAX_SOURCE", "ngik-jax")
    print(f"installing {source} into this Colab runtime: pip install {source}")
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", source], check=True)"""

SETUP = """\
import os, time
from pathlib import Path

import jax
import numpy as np
import matplotlib.pyplot as plt
from IPython.display import Image, display

import ngik_jax as nj

nj.enable_compilation_cache()   # compiled programs kept on disk (~/.cache/ngik_jax/jax): a second run skips compiling

# Problem sizes: "tiny" (what the tests run), "cpu" (a few minutes on a laptop) or "gpu".
SIZE = os.environ.get("NGIK_NOTEBOOK_SIZE") or ("gpu" if jax.default_backend() == "gpu" else "cpu")
OUT = Path(os.environ.get("NGIK_NOTEBOOK_OUT", "trm_out")) / "{name}"   # pictures go here (git ignores trm_out/)
OUT.mkdir(parents=True, exist_ok=True)
print(f"JAX {{jax.__version__}} on {{jax.default_backend()}} ({{jax.devices()[0].device_kind}}); size {{SIZE!r}}")"""


def nb(name: str, cells: list[tuple[str, str]]) -> nbformat.NotebookNode:
    book = new_notebook()
    book.metadata = {
        "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
        "language_info": {"name": "python"},
        "colab": {"provenance": []},
    }
    all_cells = [cells[0], ("code", INSTALL), ("code", SETUP.format(name=name))] + cells[1:]
    for i, (kind, text) in enumerate(all_cells):
        cell = new_markdown_cell(text) if kind == "md" else new_code_cell(text)
        cell.id = f"{name[:2]}-{i:02d}"  # stable ids: regenerating gives the same file
        book.cells.append(cell)
    return book


def md(text: str) -> tuple[str, str]:
    return ("md", text.strip("\n"))


def code(text: str) -> tuple[str, str]:
    return ("code", text.strip("\n"))


# --------------------------------------------------------------------------- #
# The cost every notebook that solves one iCub posture uses: the same terms in
# the same order, the same population and budget, so the persistent compile
# cache serves 00, 01 and 06 with one compile.
# --------------------------------------------------------------------------- #
QUICK_COST = """\
target = np.array([0.25, 0.15, 0.12])                         # m, world frame, above the table
cost = nj.compose(
    home=nj.costs.home_posture(robot, weight=20.0),              # rad^2, weighted mean over the motors
    collision=nj.costs.collision(robot, weight=10.0),            # hard: number of penetrating pairs
    reach=nj.costs.position(robot, "l_palm", target, weight=1e4),  # m^2
    upright=nj.costs.orientation(robot, "l_palm", axis=(0, 1, 0), target=(0, 0, 1), weight=2.0),  # thumb up
    look=nj.costs.pointing(robot, "gaze", "l_palm"),             # the eyes on the hand
)
SOLVE = {"tiny": dict(popsize=16, max_evals=480), "cpu": dict(popsize=100, max_evals=20_000),
         "gpu": dict(popsize=300, max_evals=60_000)}[SIZE]
solver = nj.Solver(robot, cost, "xnes", **SOLVE)
cost"""

RENDER = {"tiny": "(160, 120)", "cpu": "(480, 360)", "gpu": "(480, 360)"}

# --------------------------------------------------------------------------- 00
N00 = [
    md("""
# 00 Quickstart: one posture of the iCub

[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)](https://colab.research.google.com/)
(upload this notebook, or open it from your copy of the repository)

`ngik-jax` finds postures of high-DOF robots by minimising a cost you write as
JAX functions, with the xNES evolution strategy over whole populations of
postures (NGIK, the IK solver of *Task-Relevant Roadmaps*, Stollenga et al.,
IROS 2013). This notebook loads the 41-motor iCub upper body, composes a cost,
solves one posture and renders it. It runs in about a minute on a CPU (most of
it is compiling the solver once; the compiled code is cached on disk, so a second
run skips it).
"""),
    md("""
## Load the robot

`nj.robots.icub(scene)` loads the iCub in one of its scenes (`empty`, `table`,
`box`, `loop`, `obstacle`). Postures live in *motor space*: 41 numbers, radians.
World objects (the table) are MuJoCo mocap bodies, so moving them is data.
"""),
    code("""
robot = nj.robots.icub("table")
world = nj.default_world(robot)
print(robot.name, "-", robot.n_motors, "motors,", robot.npair, "contact pairs, world objects:", robot.mocap_names)
print("first motors:", robot.motor_names[:6])
"""),
    md("""
## Kinematics

`nj.forward(robot, q, world)` is one kinematics pass (a JAX function: `jit` and
`vmap` it): positions and rotations of every site and body (*frames*), geom
poses, and the distances of the declared contact pairs. `nj.make_forward` is its
compiled, batched form: postures (B, 41) in, `Poses` with a leading axis B out.
"""),
    code("""
fk = nj.make_forward(robot)
poses = fk(robot.home[None], world)
palm = poses.frame_pos[0, robot.frame("l_palm")]
print("left palm at home:", np.round(np.asarray(palm), 3), "m")
closest = int(np.argmin(poses.contact_dist[0]))
print(f"closest contact pair at home: {robot.pairs.names[closest]}, {float(poses.contact_dist[0, closest]):.3f} m")
"""),
    md("""
## Compose a cost

A cost is a weighted sum of named terms (the paper's Table I). Weights and
targets are *data*: changing them later does not recompile anything. The
`Solver` binds the robot, the cost and an optimizer (xNES, the paper's NGIK).
"""),
    code(QUICK_COST),
    md("""
`cost.evaluate(poses, q, world)` is a JAX function of one posture;
`solver.evaluate(Q)` is its compiled, batched form (NumPy out).
"""),
    code("""
value = solver.evaluate(robot.home[None])
print("total at home:", float(value.total[0]), "feasible:", bool(value.feasible[0]))
for name in cost.names:
    print(f"  {name:10s} raw {value.raw[name][0]:9.4f}   weighted {value.terms[name][0]:9.4f}")
"""),
    md("""
## Solve

The whole xNES run (sampling, kinematics, ranking, updates, stop rule) is one
`lax.while_loop` on the device.
"""),
    code("""
t0 = time.perf_counter()
res = solver.solve(robot.home, seed=0)
print(f"first solve (includes the compile): {time.perf_counter() - t0:.1f} s")
print(f"cost {float(res.cost):.4f}, feasible {bool(res.feasible)}, {int(res.n_evals)} evaluations, "
      f"stopped by {res.stop_reason_name()}")
print("palm error:", 1e3 * np.sqrt(float(res.raw['reach'])), "mm")   # res.raw: unweighted (m^2); res.terms: weighted
"""),
    code("""
fig, ax = plt.subplots(figsize=(5, 3))
ax.semilogy(res.history_evals, res.history_cost)
ax.set(xlabel="evaluations", ylabel="best cost", title="xNES on the reach cost")
plt.show()
"""),
    md("""
A new target is new data for the same compiled solver: no compile this time.
`params` replaces a term's parameters (same structure and shapes).
"""),
    code("""
new_target = np.array([0.30, 0.05, 0.15])
t0 = time.perf_counter()
res2 = solver.solve(robot.home, seed=0, params={"reach": dict(cost.params["reach"], target=new_target)})
print(f"second solve: {time.perf_counter() - t0:.2f} s, cost {float(res2.cost):.4f}")
"""),
    md("""
## Render

`roadmap.render` draws with MuJoCo's offscreen renderer when an OpenGL context
can be made (EGL, OSMesa) and falls back to matplotlib otherwise, so pictures
always come out. The red spheres mark the targets.
"""),
    code(f"""
from roadmap import render

print("render backend:", render.render_backend())
png = OUT / "quickstart.png"
render.render_postures(robot, np.stack([robot.home, res.q, res2.q]), png, world=world,
                       labels=["home", "target 1", "target 2"], targets=[target, new_target],
                       size={RENDER["tiny"]} if SIZE == "tiny" else {RENDER["cpu"]})
display(Image(filename=str(png)))
"""),
    md("""
Next: `01_costs_and_tasks` (every cost term and task function), `02_optimizers`
(xNES against the baselines), `03_roadmaps` (maps and planning).
"""),
]

# --------------------------------------------------------------------------- 01
N01 = [
    md("""
# 01 Cost terms and task functions

[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)](https://colab.research.google.com/)

Every cost term of `nj.costs` (the paper's Table I), every task function of
`nj.tasks` (Table II), a term and a task of your own, and hard versus soft
constraints. Units: meters and radians; the world frame is x forward, y left,
z up; the palm site's z axis is its normal, x points to the fingers.
"""),
    code("""
robot = nj.robots.icub("table")
world = nj.default_world(robot)
raised = np.array(robot.home)
raised[robot.motor("l_shoulder_pitch")] = -1.4       # the left arm raised forward
raised[robot.motor("l_shoulder_roll")] = 1.2
Q = np.stack([robot.home, raised])
"""),
    md("""
## The terms

Each constructor resolves names once on the host and returns a `Term`: a pure
function `fn(poses, q, world, params)` with its parameters, default weight and
whether it is *hard* (a pass/fail constraint).

| term | value | units |
|---|---|---|
| `home_posture` | weighted mean of `(q - home)^2` | rad^2 |
| `collision` | number of penetrating declared pairs (+ optional depth) | count (hard) |
| `position` | squared distance outside a point, box or sphere, axes maskable | m^2 |
| `orientation` | `(1 - u.v)/2` between a body axis and a direction or another axis | 0..1 |
| `pointing` | `(1 - u.w)/2`, `w` toward a point or body (+ optional distance) | 0..1 (+ m^2) |
| `repel` | `max(0, d - |p_a - p_b|)/d` | 0..1 |

A term of your own is any JAX function with the same signature, wrapped with
`nj.costs.term`. Here: the right palm kept at least 10 cm above the table top
(z = 0), as a hard constraint.
"""),
    code("""
import jax.numpy as jnp

r_palm = robot.frame("r_palm")          # resolve the name once, outside the function

def below_height(poses, q, world, min_height):
    return jnp.maximum(0.0, min_height - poses.frame_pos[r_palm, 2])    # m, zero when high enough

above = nj.costs.term(below_height, 0.10, hard=True)

catalogue = nj.compose(
    home=nj.costs.home_posture(robot),
    collision=nj.costs.collision(robot, depth_weight=10.0),
    point=nj.costs.position(robot, "l_palm", (0.25, 0.15, 0.12)),
    box=nj.costs.position(robot, "l_palm", (0.25, 0.15, 0.12), shape="box", size=(0.05, 0.05, 0.02)),
    sphere=nj.costs.position(robot, "l_palm", (0.25, 0.15, 0.12), shape="sphere", size=0.05),
    plane=nj.costs.position(robot, "l_palm", (0.0, 0.0, 0.12), mask=(0, 0, 1)),     # only the height
    palm_down=nj.costs.orientation(robot, "l_palm", axis=(0, 0, 1), target=(0, 0, -1)),
    palms_parallel=nj.costs.orientation(robot, "l_palm", axis=(0, 0, 1), target="r_palm", target_axis=(0, 0, -1)),
    look=nj.costs.pointing(robot, "gaze", "l_palm"),
    look_at_20cm=nj.costs.pointing(robot, "gaze", (0.3, 0.0, 0.1), distance=0.2),
    apart=nj.costs.repel(robot, "l_palm", "r_palm", min_distance=0.25),
    above_table=above,
)
print(catalogue)
print("hard terms:", catalogue.hard_names)
"""),
    md("""
`Solver.evaluate` runs the composed cost on a batch of postures (one compiled
call) and returns every term's raw and weighted value.
"""),
    code("""
values = nj.Solver(robot, catalogue).evaluate(Q)
print(f"{'term':16s}{'home':>12s}{'arm raised':>12s}")
for name in catalogue.names:
    print(f"{name:16s}{values.raw[name][0]:12.4f}{values.raw[name][1]:12.4f}")
print("feasible:", values.feasible)
"""),
    md("""
## Task functions

A task function maps a posture to a point of a *task space* (what a roadmap
covers): positions, axes, distances, angles, motor values, and their
concatenation. Like terms, they are pure JAX functions of one kinematics pass.
"""),
    code("""
task = nj.tasks.concat(
    nj.tasks.position(robot, "l_palm", mask=(1, 1, 0)),                   # (x, y) of the palm, m
    nj.tasks.position(robot, "l_palm", relative_to="head"),               # in the head's frame
    nj.tasks.rotation(robot, "l_palm", axis=(0, 0, 1)),                   # the palm normal
    nj.tasks.distance(robot, "l_palm", "r_palm"),                         # m
    nj.tasks.angle(robot, "r_palm", "l_palm", axes=(1, 2)),               # rad, in the y-z plane
    nj.tasks.motor(robot, ["l_elbow", "torso_yaw"]),                      # rad
    nj.tasks.task(lambda poses, q, w, p: q[:1] * 2.0, 1, labels=["twice q0"]),   # your own
)
fk = jax.jit(jax.vmap(lambda q: task(nj.forward(robot, q, world, contacts=False), q, world)))
T = np.asarray(fk(Q))
print(f"task dimension {task.dim}")
for i, label in enumerate(task.labels):
    print(f"  {label:24s}{T[0, i]:9.3f}{T[1, i]:9.3f}")
"""),
    md("""
## Hard versus soft constraints

A *hard* term is a pass/fail constraint: a posture is `feasible` only where every
hard term is zero. The solver still minimises the weighted sum (so the hard term
needs a weight large enough to matter), but the roadmap grower only accepts
feasible postures as nodes, and the edge checker tests the hard terms along every
edge. A *soft* term is only a penalty, traded against the others. (The catalogue
above is infeasible even at home: its own `above_table` term wants the right
palm 10 cm above the table.)

The collision term is hard and discrete (a count). Its `depth_weight` adds a soft,
graded part (the summed penetration depth) that gives the optimizer a slope
inside a collision. Weights and parameters are data, so these three solves share
one compiled solver (and the compile of `00_quickstart`, from the disk cache).
The target is 3 cm *inside* the table top, so reaching it means touching the table.
"""),
    """__QUICK_COST__""",
    code("""
inside = dict(cost.params["reach"], target=np.array([0.25, 0.15, -0.03]))
depth = dict(cost.params["collision"], depth_weight=np.float32(100.0))
runs = {
    "collision off (weight 0)": dict(weights={"collision": 0.0}),
    "hard count, weight 10": dict(),   # the cost as composed
    "hard count + soft depth": dict(params={"collision": depth}),
}
results = {}
for label, extra in runs.items():
    params = {"reach": inside, **extra.get("params", {})}
    r = solver.solve(robot.home, seed=0, params=params, weights=extra.get("weights"))
    results[label] = r
    raw = solver.evaluate(r.q[None]).raw   # default problem: its collision term is the plain count (no depth)
    print(f"{label:26s} feasible {bool(r.feasible)!s:5s} penetrating pairs {int(raw['collision'][0]):2d}  "
          f"palm {1e3 * np.sqrt(float(r.raw['reach'])):5.1f} mm from the target")
"""),
    code(f"""
from roadmap import render

png = OUT / "hard_soft.png"
render.render_postures(robot, np.stack([r.q for r in results.values()]), png, world=world,
                       labels=[k.split(",")[0] for k in results], targets=[inside["target"]],
                       size={RENDER["tiny"]} if SIZE == "tiny" else {RENDER["cpu"]})
display(Image(filename=str(png)))
"""),
]
N01 = [c if c != "__QUICK_COST__" else code(QUICK_COST) for c in N01]

# --------------------------------------------------------------------------- 02
N02 = [
    md("""
# 02 Optimizers: a small Table III

[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)](https://colab.research.google.com/)

The paper's Table III compares NGIK (xNES) with sampling importance resampling
(SIR, SIRD), Metropolis-Hastings and the Nelder-Mead simplex on two hard iCub
postures. This notebook runs a small version on posture 1 (left hand under the
table, right hand above it), adds CMA-ES (pycma) as the peer, and plots the
convergence. `benchmarks/table3.py` is the full-size script; `docs/performance.md`
has its results.

All optimizers share one ask/tell interface of pure functions
(`nj.optimizers`), and `Solver.solve_batch` runs several runs of one optimizer
as one device batch.
"""),
    code("""
robot, cost = nj.collection.TABLE3["posture1"]()
print(cost)
SIZES = {
    "tiny": dict(runs=2, popsize=16, budget=480, algorithms=["xnes", "xnes_fast", "sir", "cmaes"]),
    "cpu": dict(runs=4, popsize=300, budget=30_000,
                algorithms=["xnes", "xnes_fast", "sir", "sird", "mh", "nelder_mead", "cmaes"]),
    "gpu": dict(runs=30, popsize=300, budget=100_000,
                algorithms=["xnes", "xnes_fast", "sir", "sird", "mh", "nelder_mead", "cmaes"]),
}
S = SIZES[SIZE]
S
"""),
    md("""
The settings follow the paper: population 300 (smaller at the tiny size), xNES
initial sigma 0.4 rad, proposal sigma 0.005 rad for SIR, SIRD and MH. xNES runs
twice: with its published learning rates (designed for its default population of
15) and with 0.15, a rate that suits a large population (not the paper's). Both
are the same compiled program: optimizer hyperparameters are data.
"""),
    code("""
from ngik_jax.optimizers.xnes import default_learning_rate

f32 = np.float32
eta = default_learning_rate(robot.n_motors)
ALGORITHMS = {   # name: (optimizer, static settings, hyperparameters)
    "xnes": ("xnes", {"popsize": S["popsize"]},
             lambda p: p._replace(sigma0=f32(0.4), eta_sigma=f32(eta), eta_B=f32(eta))),
    "xnes_fast": ("xnes", {"popsize": S["popsize"]},
                  lambda p: p._replace(sigma0=f32(0.4), eta_sigma=f32(0.15), eta_B=f32(0.15))),
    "sir": ("sir", {"popsize": S["popsize"]}, lambda p: p._replace(sigma=f32(0.005))),
    "sird": ("sird", {"popsize": S["popsize"]}, lambda p: p._replace(sigma=f32(0.005))),
    "mh": ("mh", {}, lambda p: p._replace(sigma=f32(0.005))),
    "nelder_mead": ("nelder_mead", {}, lambda p: p._replace(initial_step=f32(0.4))),
}
print(f"published xNES learning rate at d = {robot.n_motors}: {eta:.4f}")

def run_library(name):
    kind, static, hyper = ALGORITHMS[name]
    opt = nj.make_optimizer(kind, robot.n_motors, **static)
    solver = nj.Solver(robot, cost, opt, optimizer_params=hyper(opt.default_params()),
                       max_evals=S["budget"], patience_evals=None)
    Q0 = np.tile(robot.home, (S["runs"], 1))
    res = solver.solve_batch(Q0, seed=1)            # every run in one device batch
    return dict(cost=res.cost, evals=res.history_evals, curve=res.history_cost, q=res.q)
"""),
    md("""
CMA-ES comes from pycma; the library only evaluates its populations
(`Solver.evaluate`: one compiled batch call for all runs' populations), with
the same joint-limit handling (clip and a squared-excursion penalty).
"""),
    code("""
def run_cmaes():
    import cma

    pop = S["popsize"]
    evaluator = nj.Solver(robot, cost, "xnes", popsize=pop)        # used for .evaluate only
    lo, hi = robot.lower, robot.upper
    es = [cma.CMAEvolutionStrategy(robot.home, 0.4, {"popsize": pop, "seed": s + 1, "verbose": -9})
          for s in range(S["runs"])]
    best, best_q = np.full(S["runs"], np.inf), np.tile(robot.home, (S["runs"], 1))
    evals, curve = [], []
    for gen in range(S["budget"] // pop):
        X = np.stack([np.asarray(e.ask()) for e in es])             # (runs, pop, 41)
        Xc = np.clip(X, lo, hi)
        raw = evaluator.evaluate(Xc.reshape(-1, robot.n_motors)).total.reshape(X.shape[:2])
        f = raw + 1e3 * np.sum((X - Xc) ** 2, axis=-1)              # what CMA-ES ranks
        for e, x, fx in zip(es, X, f):
            e.tell(list(x), fx.tolist())
        i = raw.argmin(axis=1)                                      # the best clipped posture, as the library reports
        better = raw[np.arange(len(raw)), i] < best
        best_q[better] = Xc[better, i[better]]
        best = np.minimum(best, raw.min(axis=1))
        evals.append((gen + 1) * pop)
        curve.append(best.copy())
    return dict(cost=best, evals=np.tile(evals, (S["runs"], 1)), curve=np.array(curve).T, q=best_q)
"""),
    code("""
results = {}
for name in S["algorithms"]:
    t0 = time.perf_counter()
    results[name] = run_cmaes() if name == "cmaes" else run_library(name)
    c = np.asarray(results[name]["cost"], float)
    se = c.std(ddof=1) / np.sqrt(len(c)) if len(c) > 1 else float("nan")
    print(f"{name:12s} final cost {c.mean():9.3f} +/- {se:7.3f}   ({time.perf_counter() - t0:5.1f} s with compile)")
"""),
    md("""
## Convergence

Best cost against evaluations, median over the runs. As in the paper, the
natural-gradient strategy (and CMA-ES) pull far ahead of the particle filters and
the random walk; with the published learning rates and a population of 300,
xNES adapts its step size slowly for a short budget.
"""),
    code("""
fig, ax = plt.subplots(figsize=(6, 4))
for name, r in results.items():
    ax.semilogy(np.median(r["evals"], axis=0), np.median(r["curve"], axis=0), label=name)
ax.set(xlabel="evaluations", ylabel="best cost (median over runs)", title="Table III, posture 1")
ax.legend()
plt.show()
"""),
    code(
        """
from roadmap import render

best = min(results, key=lambda n: np.min(results[n]["cost"]))
q = results[best]["q"][np.argmin(results[best]["cost"])]
print(f"best here: {best}, cost {np.min(results[best]['cost']):.3f}")
png = OUT / "table3_best.png"
render.render_postures(robot, q[None], png, labels=[best], camera=["front", "side"],
                       size=__SIZE__)
display(Image(filename=str(png)))
""".replace("__SIZE__", f"{RENDER['tiny']} if SIZE == 'tiny' else {RENDER['cpu']}")
    ),
]

# --------------------------------------------------------------------------- 03
GROW_SIZES = """\
SIZES = {   # the grower's measured presets ("cpu", "gpu"), with the node budget; "tiny" only shows the calls
    "tiny": dict(spacing=0.08, preset="cpu", grow=dict(problems_per_round=4, popsize=16, max_evals=640,
                                                       patience_evals=160, polish_steps=5, max_rounds=2, max_nodes=8)),
    "cpu": dict(spacing=0.04, preset="cpu", grow=dict(max_nodes=100, time_budget_s=240)),
    "gpu": dict(spacing=0.03, preset="gpu", grow=dict(problems_per_round=64, max_nodes=400)),
}
S = SIZES[SIZE]
settings = roadmap.GrowSettings.preset(S["preset"], **S["grow"])
settings"""

N03 = [
    md("""
# 03 Roadmaps: grow a reach map, plan, move an obstacle, re-plan

[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)](https://colab.research.google.com/)

A *task-relevant roadmap* covers a task space you choose (here: the left palm's
(x, y) over the table, at a fixed height, hand upright, eyes on the hand) with
postures that each minimise the map's cost, about `d` apart in task space, joined
into a graph. A plan is an A* search on that graph, with edges checked *online*
against the current world (obstacles move, the map does not).
"""),
    code(
        """
import roadmap

spec = roadmap.MAPS["reach"]     # (a) of the paper's figure 6
print(spec.__doc__.splitlines()[0])
"""
        + "\n"
        + GROW_SIZES
    ),
    md("""
## Grow

Every round picks start nodes, and for each one NGIK minimises the map's cost
plus a map-building term whose minimum lies `d` from the start node's neighbours.
All solves of a round run as one device batch, so nothing recompiles after the
first round. Keep the `Grower`: it holds the compiled solver and edge checker.
"""),
    code("""
spec = roadmap.MAPS["reach"](spacing=S["spacing"])
grower = roadmap.Grower(spec, settings)
t0 = time.perf_counter()
rm, stats = grower.grow(seed=0, progress=SIZE != "tiny")
print(f"{stats.nodes} nodes, {rm.num_edges} edges, coverage {stats.coverage:.0%}, stop: {stats.stop_reason}, "
      f"{time.perf_counter() - t0:.0f} s (includes the compile)")
rm
"""),
    md("""
## Is it a roadmap? Its quality

A roadmap is only useful if nodes that are neighbours in task space hold
postures that are neighbours in joint space: then moving along it is a smooth
motion. `map_quality` measures it: the *smoothness index* (1 when joint
distances grow in proportion to task distances, 4 to 5 for unrelated postures),
the joint distance between task-space neighbours against random pairs, and how
far the motors the map leaves free (here the right arm) stray from home.
"""),
    code("""
quality = roadmap.map_quality(rm, "reach")
print(quality.headline())
"""),
    md("""
## The map in task space

Nodes are the palm positions of the map's postures, coloured by their cost;
edges are grey; the dashed box is the region the map was asked to cover.
`plot_map` draws into axes of yours (`ax=`); without them it returns a new
matplotlib figure, and given a file path it writes a PNG (as below) and
returns the path.
"""),
    code("""
fig, ax = plt.subplots(figsize=(7.2, 6), layout="constrained")
roadmap.plot_map(rm, ax=ax)
plt.show()
"""),
    md("""
## Plan

The goal is a point of the map's task space (the node nearest to it is the
goal). The grower's edge checker is the planner's: it checks straight motor-space
segments for collisions in one batched device call per search.
"""),
    code("""
robot, world = spec.robot, grower.world
checker = grower.checker
planner = roadmap.Planner(rm, checker, velocity_limits=robot.velocity_limits)
goal = roadmap.far_goals(rm, "reach", robot.home)[0]      # the far side of the map, seen from home
key = checker.register(world)
plan = planner.plan(robot.home, goal, map="reach", world_key=key)
print(f"path through nodes {plan.nodes}: {plan.length:.2f} rad, {plan.duration:.1f} s; "
      f"{plan.stats.edges_checked} edges checked")
display(Image(filename=str(roadmap.plot_map(rm, OUT / "plan.png", path_nodes=plan.nodes, goal=goal))))
"""),
    md("""
## Move an obstacle and re-plan

Raising the table 3 cm changes only data (the table is a mocap body). The planner
checks the new path's edges in the new world, drops the blocked ones for that
world and searches again; edge validity is cached per world. (At the tiny size
the table rises 1 cm: a map of three nodes has no way around 3 cm.)
"""),
    code("""
rise = 0.01 if SIZE == "tiny" else 0.03                      # m
raised = nj.move(robot, world, "table", pos=np.asarray(world.mocap_pos[robot.mocap("table")]) + [0, 0, rise])
key2 = checker.register(raised)
plan2 = planner.plan(robot.home, goal, map="reach", world_key=key2)   # PlanningError if no way is left
print(f"re-planned through {plan2.nodes}: {plan2.stats.edges_blocked} blocked edges found, "
      f"{plan2.stats.replans} re-plans")
"""),
    md("""
## Animate the motion

`plan.path` is the densified joint-space path and `plan.times` its time stamps
under the joint velocity limits; `roadmap.animate` writes a GIF that plays in
real time.
"""),
    code(f"""
gif = roadmap.animate(robot, plan.path, OUT / "plan.gif", times=plan.times, world=world,
                      targets=[[goal[0], goal[1], 0.08]],
                      size={RENDER["tiny"]} if SIZE == "tiny" else (320, 240), max_frames=4 if SIZE == "tiny" else 60)
display(Image(filename=str(gif)))
"""),
    md("""
Save the map (`roadmap.save(rm, "reach.trm")`: atomic, checksummed, carrying the
model hash) and plan on it later, or from the shell: `trm plan reach.trm --goal 0.3,0.2`.
`roadmap.open_map` reads it back with the robot it was built for (rebuilt from the
file, and the file checked against it: the model, its motors and their limits);
`roadmap.build_map("reach", OUT, nodes=...)` is the whole of `trm build` as one call.
"""),
    code("""
path = OUT / "reach.trm"
roadmap.save(rm, path)
opened = roadmap.open_map(path)
again = opened.roadmap
print(path, len(again), "nodes,", again.num_edges, "edges, for", opened.robot.name)
"""),
]

# --------------------------------------------------------------------------- 04
N04 = [
    md("""
# 04 Bimanual maps, unscrewing, and planning across maps

[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)](https://colab.research.google.com/)

Two more of the paper's figure-6 maps, on the same iCub in the table scene:
**bimanual** (c), both palms facing each other 20 cm apart with their midpoint
as the 3-D task, and **unscrew** (j), a thumb-index pinch held at a point while
one finger motor turns (a 1-D task). Maps of the same robot live in one
`Roadmap`; `connect_maps` adds edges between near postures of different maps, and
a plan can then pass from one map to the other.
"""),
    code("""
import roadmap

SIZES = {   # the grower's measured presets, with the node budget; "tiny" only shows the calls
    "tiny": dict(preset="cpu", grow=dict(problems_per_round=4, popsize=16, max_evals=640, patience_evals=160,
                                         polish_steps=5, max_rounds=2, max_nodes=6)),
    "cpu": dict(preset="cpu", grow=dict(max_nodes=40, patience_rounds=4, time_budget_s=200)),
    "gpu": dict(preset="gpu", grow=dict(problems_per_round=64, max_nodes=300)),
}
S = SIZES[SIZE]
settings = roadmap.GrowSettings.preset(S["preset"], **S["grow"])
specs = {"bimanual": roadmap.MAPS["bimanual"](spacing=0.06 if SIZE == "tiny" else 0.03),
         "unscrew": roadmap.MAPS["unscrew"]()}
for name, sp in specs.items():
    print(f"{name}: task {sp.task.labels}, box {sp.lower} .. {sp.upper}, spacing {sp.spacing}")
    print("   cost", sp.cost)
"""),
    md("""
## Grow both maps into one roadmap

The second `grow` adds its map to the roadmap the first one returned.
"""),
    code("""
rm, growers = None, {}
for name, sp in specs.items():
    growers[name] = roadmap.Grower(sp, settings)
    t0 = time.perf_counter()
    rm, stats = growers[name].grow(seed=0, roadmap=rm, progress=SIZE != "tiny")
    print(f"{name}: {stats.nodes} nodes, coverage {stats.coverage:.0%} ({time.perf_counter() - t0:.0f} s)")
print(rm)
"""),
    code("""
for name in specs:
    display(Image(filename=str(roadmap.plot_map(rm, OUT / f"{name}_map.png", map=name))))
"""),
    md("""
## Connect the maps

Cross-map edges are checked like any other: the straight segment between two
postures must be collision-free. `EdgeChecker(robot)` checks every declared
contact pair.
"""),
    code("""
robot = specs["bimanual"].robot
checker = roadmap.EdgeChecker(robot)
edge_ok, key = checker.for_world(nj.default_world(robot))
added = rm.connect_maps(3 if SIZE == "tiny" else 5, edge_ok)
print(f"{added} cross-map edges; {rm.num_edges} edges in all")
"""),
    md("""
## Plan across them

From the bimanual posture nearest to home to the unscrewing node at the largest
finger angle: the plan leaves one map through a cross edge.
"""),
    code("""
bi, un = rm.nodes_in_map("bimanual"), rm.nodes_in_map("unscrew")
start = rm.postures[bi[np.argmin(np.linalg.norm(rm.postures[bi] - robot.home, axis=1))]]
goal = int(un[np.argmax(rm.tasks["unscrew"][:, 0])])
# k_connect=1: the start joins only its own node, so the plan has to use the roadmap's edges
planner = roadmap.Planner(rm, checker, k_connect=1, velocity_limits=robot.velocity_limits)
plan = planner.plan(start, goal, world_key=key)   # PlanningError if the maps do not connect
maps_on_path = [rm.graph.nodes[n]["map"] for n in plan.nodes]
print(f"{len(plan.nodes)} nodes, maps along the path: {maps_on_path}, {plan.duration:.1f} s")
"""),
    code(f"""
png = OUT / "across.png"
roadmap.render_postures(robot, plan.waypoints[:: max(1, len(plan.waypoints) // 4)], png,
                        size={RENDER["tiny"]} if SIZE == "tiny" else {RENDER["cpu"]})
display(Image(filename=str(png)))
"""),
    md("""
The other maps of figure 6 (`hand_rotation`, the held-box maps `box_vertical`,
`box_head`, `box_horizontal`, `push_forward`, `push_sideways`, `reach_obstacle`)
are in `roadmap.MAPS`; each returns a `MapSpec`, and your own map is a `MapSpec`
of your cost, task function and task-space box (see `05_your_robot`).
"""),
]

# --------------------------------------------------------------------------- 05
N05 = [
    md("""
# 05 Your robot: a model no one here wrote

[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)](https://colab.research.google.com/)

Any MJCF (or URDF) model works, unedited. Here: the CMU humanoid that ships with
DeepMind's `dm_control` suite (`pip install dm-control`): a floating base (a free
root joint), 56 hinges in bodies of up to three, capsule limbs and ellipsoid hands,
1 118 contact pairs. We pick the motors (the torso and the right arm; everything
else, the floating base included, is held where the model puts it), solve a reach,
solve a batch of them, grow a small map of the hand's reach and plan on it. Then the
same, shorter, on dm_control's quadruped (a floating base with cylinder geoms: one
leg's toe to points, a small map of its reach, a plan), and a look at a mesh arm.
"""),
    code("""
# dm_control holds the model. Where it is missing, this cell installs it into this Python
# environment with pip, saying so (install it yourself first to choose where it goes).
import importlib.util, subprocess, sys
if not importlib.util.find_spec("dm_control"):
    print(f"dm_control is missing: installing it ({sys.executable} -m pip install dm-control)")
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "dm-control"], check=True)

import dm_control
import roadmap

xml = Path(dm_control.__file__).parent / "suite" / "humanoid_CMU.xml"
"""),
    md("""
## Load it, choosing the motors

`motors` names the joints to move; the others stay at `hold` (default: the
model's `qpos0`) and cost nothing per posture. Contact pairs whose relative pose
these motors cannot change (the legs against each other, the left hand against
the chest...) are dropped; `summary()` says what runs where.
"""),
    code("""
torso = ["lowerbackrz", "lowerbackry", "lowerbackrx", "upperbackrz", "upperbackry", "upperbackrx",
         "thoraxrz", "thoraxry", "thoraxrx"]
right_arm = ["rclaviclerz", "rclaviclery", "rhumerusrz", "rhumerusry", "rhumerusrx", "rradiusrx",
             "rwristry", "rhandrz", "rhandrx", "rfingersrx", "rthumbrz", "rthumbrx"]
human = nj.load_robot(xml, motors=torso + right_arm)
print(human.summary())
"""),
    md("""
The floating base can be motors too: a free joint named in `motors` becomes six,
a position offset (m) and a rotation vector (rad) in world coordinates, both from
the held pose (`docs/any_robot.md`):
"""),
    code("""
floating = nj.load_robot(xml, motors=["root"] + right_arm)
print(floating.motor_names[:6], floating.lower[:6], floating.upper[:6])
"""),
    md("""
## A reach: the right hand to a point, palm down, no contacts
"""),
    code("""
world = nj.default_world(human)
target = np.array([-0.25, -0.3, 1.25])
cost = nj.compose(
    home=nj.costs.home_posture(human),
    collision=nj.costs.collision(human, weight=10.0),
    reach=nj.costs.position(human, "rhand", target, weight=1e3),
    palm_down=nj.costs.orientation(human, "rhand", axis=(0, 1, 0), target=(0, 0, -1)),
)
SOLVE = {"tiny": dict(popsize=16, max_evals=480), "cpu": dict(popsize=48, max_evals=2400),
         "gpu": dict(popsize=300, max_evals=30_000)}[SIZE]
solver = nj.Solver(human, cost, "xnes", **SOLVE)
t0 = time.perf_counter()
res = solver.solve(seed=0)
print(f"cost {float(res.cost):.4f}, feasible {bool(res.feasible)} in {time.perf_counter() - t0:.1f} s "
      f"(with the compile), terms", {k: round(float(v), 4) for k, v in res.terms.items()})
"""),
    code(f"""
png = OUT / "humanoid.png"
roadmap.render_postures(human, np.stack([human.home, res.q]), png, camera="side", labels=["home", "solved"],
                        targets=[target], size={RENDER["tiny"]} if SIZE == "tiny" else {RENDER["cpu"]})
display(Image(filename=str(png)))
"""),
    md("""
## A batch of reaches

`solve_batch` runs independent problems (here: other targets) as one device batch.
"""),
    code("""
P = {"tiny": 2, "cpu": 8, "gpu": 256}[SIZE]
rng = np.random.default_rng(0)
targets = np.column_stack([rng.uniform(-0.4, -0.1, P), np.full(P, -0.3), rng.uniform(1.1, 1.4, P)])
problems = solver.stack([solver.problem(params={"reach": dict(cost.params["reach"], target=t)}) for t in targets])
t0 = time.perf_counter()
batch = solver.solve_batch(np.tile(human.home, (P, 1)), seed=1, problems=problems)
print(f"{P} reaches in {time.perf_counter() - t0:.1f} s; costs {np.round(batch.cost, 3)}")
"""),
    md("""
## A small map of the hand's reach, and a plan on it

A `MapSpec` is the robot, the cost every node minimises, the task function whose
values the map covers and the task-space box: the right hand's (x, z), close to
the rest pose, no self-contact. The same map as a file for `trm build` is
`docs/examples/humanoid_cmu_reach.toml` (`docs/map_files.md`).
"""),
    code("""
map_cost = nj.compose(home=nj.costs.home_posture(human, weight=20.0), collision=nj.costs.collision(human))
spec = roadmap.MapSpec("right_hand_xz", human, map_cost, nj.tasks.position(human, "rhand", mask=(1, 0, 1)),
                       lower=(-0.45, 1.05), upper=(0.05, 1.55),
                       spacing={"tiny": 0.15, "cpu": 0.06, "gpu": 0.04}[SIZE])
# budgets: the search's evaluations plus the polish's worst case (steps x 2 generations)
grow = {"tiny": dict(problems_per_round=4, popsize=16, max_evals=480, polish_steps=5, max_rounds=3, connect_k=3),
        "cpu": dict(problems_per_round=8, popsize=32, max_evals=1280, polish_steps=10, max_nodes=60,
                    patience_rounds=6, connect_k=6),
        "gpu": dict(problems_per_round=64, popsize=100, max_evals=4000, polish_steps=10, max_nodes=300,
                    connect_k=8)}[SIZE]
grower = roadmap.Grower(spec, roadmap.GrowSettings(**grow))
t0 = time.perf_counter()
rm, stats = grower.grow(seed=0)
print(f"{stats.nodes} nodes, {rm.num_edges} edges, coverage {stats.coverage:.0%} in "
      f"{time.perf_counter() - t0:.0f} s (with the compile)")
"""),
    code("""
T = np.asarray(rm.tasks["right_hand_xz"])
planner = roadmap.Planner(rm, grower.checker, velocity_limits=human.velocity_limits)
goal = T[np.argmax(np.linalg.norm(T - T[0], axis=1))]       # the far side of the map
plan = planner.plan(human.home, goal, map="right_hand_xz", world_key=grower.checker.register(grower.world))
print(f"path through nodes {plan.nodes}: {plan.length:.2f} rad, {plan.duration:.1f} s")
display(Image(filename=str(roadmap.plot_map(rm, OUT / "reach_map.png", path_nodes=plan.nodes))))
"""),
    code("""
# Done with the humanoid's solver and map: let their compiled programs go before the next robot's (each
# compiled solver or map holds a few hundred MB on a CPU; a later solve here would compile again).
jax.clear_caches()
"""),
    md("""
## Meshes and other geoms

Every convex geom MuJoCo has (sphere, capsule, box, cylinder, ellipsoid, convex
mesh) and planes run on the library's own contact path; meshes are collided by
their convex hulls, as MuJoCo collides them. dm_control's Kinova Jaco arm has
mesh links and cylinder rings:
"""),
    code("""
jaco = nj.load_robot(Path(dm_control.__file__).parent / "third_party" / "kinova" / "jaco_arm.xml")
print(jaco.summary())
"""),
    md("""
## A floating base with cylinders, end to end: dm_control's quadruped

dm_control's quadruped has a floating base (a free root joint), four legs of four
hinges, capsule legs, sphere toes, an ellipsoid torso and cylinder eyes. We load it
as dm_control itself builds it for its `walk` and `run` tasks
(`quadruped.make_model()`, which leaves out the arena's walls, ball and flat height
field: the bare `suite/quadruped.xml` keeps a height-field `terrain`, whose pairs
would send every pair through MJX, and `load_robot` would say so). The motors are
the front left leg; the base and the other legs are held where the model puts them.
The summary shows the cylinder pairs on the library's own path:
"""),
    code("""
import mujoco, warnings
with warnings.catch_warnings():   # dm_control.suite looks for a display when imported: none is needed here
    warnings.simplefilter("ignore")
    from dm_control.suite import common, quadruped

leg = ["yaw_front_left", "pitch_front_left", "knee_front_left", "ankle_front_left"]
quad = nj.load_robot(mujoco.MjModel.from_xml_string(quadruped.make_model(), common.ASSETS), motors=leg)
print(quad.summary())
"""),
    md("""
The front left toe to a point (and, in the same device batch, to other points),
no contacts; then a small map of the toe's (x, z), with y free, and a plan on it.
"""),
    code(f"""
QP = {{"tiny": 4, "cpu": 16, "gpu": 256}}[SIZE]
rng = np.random.default_rng(0)
foot_targets = np.vstack([[0.75, 0.5, 0.35],                      # the reach in the picture, then others
                          np.column_stack([rng.uniform(0.55, 0.8, QP - 1), rng.uniform(0.4, 0.6, QP - 1),
                                           rng.uniform(0.2, 0.4, QP - 1)])])
quad_cost = nj.compose(
    home=nj.costs.home_posture(quad),
    collision=nj.costs.collision(quad, weight=10.0),
    reach=nj.costs.position(quad, "toe_front_left", foot_targets[0], weight=1e4),
)
quad_solver = nj.Solver(quad, quad_cost, "xnes", popsize=16, max_evals=1600)
quad_problems = quad_solver.stack([quad_solver.problem(params={{"reach": dict(quad_cost.params["reach"], target=t)}})
                                   for t in foot_targets])
t0 = time.perf_counter()
quad_batch = quad_solver.solve_batch(np.tile(quad.home, (QP, 1)), seed=0, problems=quad_problems)
foot_error = np.sqrt(np.asarray(quad_batch.raw["reach"]))      # m, the toe's distance to its target
print(f"{{QP}} toe reaches in {{time.perf_counter() - t0:.1f}} s (with the compile): within "
      f"{{1000 * foot_error.max():.1f}} mm, contacts {{np.asarray(quad_batch.raw['collision']).astype(int)}}")
png = OUT / "quadruped.png"
roadmap.render_postures(quad, np.stack([quad.home, quad_batch.q[0]]), png, camera="y", labels=["home", "reach"],
                        targets=[foot_targets[0]], size={RENDER["tiny"]} if SIZE == "tiny" else {RENDER["cpu"]})
display(Image(filename=str(png)))
"""),
    code("""
quad_spec = roadmap.MapSpec("front_left_toe_xz", quad,
                            nj.compose(home=nj.costs.home_posture(quad, weight=20.0), collision=nj.costs.collision(quad)),
                            nj.tasks.position(quad, "toe_front_left", mask=(1, 0, 1)),
                            lower=(0.5, 0.15), upper=(0.8, 0.45), spacing={"tiny": 0.15, "cpu": 0.05, "gpu": 0.03}[SIZE])
quad_grower = roadmap.Grower(quad_spec, roadmap.GrowSettings(**grow))   # the humanoid map's settings
t0 = time.perf_counter()
quad_rm, quad_stats = quad_grower.grow(seed=0)
QT = np.asarray(quad_rm.tasks["front_left_toe_xz"])
quad_plan = roadmap.Planner(quad_rm, quad_grower.checker, velocity_limits=quad.velocity_limits).plan(
    quad.home, QT[np.argmax(np.linalg.norm(QT - QT[0], axis=1))], map="front_left_toe_xz",
    world_key=quad_grower.checker.register(quad_grower.world))
print(f"{quad_stats.nodes} nodes, {quad_rm.num_edges} edges, coverage {quad_stats.coverage:.0%} in "
      f"{time.perf_counter() - t0:.0f} s (with the compiles); a plan through nodes {quad_plan.nodes}: "
      f"{quad_plan.length:.2f} rad, {quad_plan.duration:.1f} s")
"""),
    md("""
Only height fields and SDF geoms still go through MJX's general (slow) collision
pipeline; `load_robot` then warns and names them. `docs/any_robot.md` has the
details: held joints, the floating-base parametrisation, which pairs are kept,
how each pair type's distance is computed.
"""),
]

# --------------------------------------------------------------------------- 06
N06 = [
    md("""
# 06 Scaling: throughput against batch size, and running on a GPU

[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)](https://colab.research.google.com/)

Everything in `ngik-jax` is batched: a population of postures, many problems at
once. This notebook measures how many iCub postures a second the full cost
(kinematics, 193 contact distances, five terms) evaluates on the runtime at hand,
against the batch size. On a CPU the rate saturates at a few thousand postures; a
GPU keeps scaling to hundreds of thousands (`docs/performance.md` has H100 figures,
`benchmarks/throughput.py` is the full benchmark).
"""),
    code(
        """
robot = nj.robots.icub("table")
world = nj.default_world(robot)
"""
        + QUICK_COST
    ),
    code("""
BATCHES = {"tiny": [1, 64], "cpu": [1, 100, 1_000, 10_000], "gpu": [1, 1_000, 10_000, 100_000, 300_000]}[SIZE]
rng = np.random.default_rng(0)
problem = solver.problem()
rates = []
for n in BATCHES:
    Q = robot.random_postures(rng, n)
    t0 = time.perf_counter()
    solver.evaluate(Q, problem)                                   # compiles for this batch shape
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        solver.evaluate(Q, problem)
        times.append(time.perf_counter() - t0)
    rates.append(n / np.median(times))
    print(f"batch {n:8d}: {rates[-1]:10.3g} postures/s   (first call {compile_s:.1f} s)")
"""),
    code("""
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.loglog(BATCHES, rates, "o-")
ax.set(xlabel="batch size", ylabel="postures / s", title=f"full cost on {jax.devices()[0].device_kind}")
plt.show()
"""),
    md("""
## Many problems at once

A population of 300 is too small to fill a GPU: throughput comes from solving
many problems at once. `Solver.solve_batch` runs independent problems (each with
its own start, key, world and targets) as one device batch.
"""),
    code("""
P = {"tiny": 2, "cpu": 4, "gpu": 256}[SIZE]
targets = np.column_stack([rng.uniform(0.2, 0.35, P), rng.uniform(0.05, 0.25, P), np.full(P, 0.12)])
problems = solver.stack([solver.problem(params={"reach": dict(cost.params["reach"], target=t)}) for t in targets])
t0 = time.perf_counter()
batch = solver.solve_batch(np.tile(robot.home, (P, 1)), seed=0, problems=problems)
print(f"{P} problems in {time.perf_counter() - t0:.1f} s (with the compile); costs {np.round(batch.cost, 3)}")
"""),
    md("""
## Running on a GPU

* **Colab**: *Runtime > Change runtime type > GPU*, then run the first cell
  again and install JAX's CUDA build: `pip install -U "jax[cuda12]"` (or
  `jax[cuda13]` to match the driver). `jax.devices()` should then list a
  `CudaDevice`, and this notebook picks the `gpu` sizes by itself.
* **Your machine**: `pip install -U "jax[cuda12]"` in the environment where
  `ngik-jax` is installed. Nothing in the library changes: the same code runs on
  whatever device JAX picks first (`JAX_PLATFORMS=cpu` forces the CPU).
* The compile cache (`~/.cache/ngik_jax/jax`, or `NGIK_JAX_CACHE_DIR`) keeps
  compiled programs per device kind, so a second run on the same GPU skips the
  compile.
* Throughput grows with batch size until the device is full: keep batches large
  (`GrowSettings(problems_per_round=64, ...)` for the grower, many problems in
  `solve_batch`).
"""),
    code("""
print("devices:", jax.devices())
"""),
]

NOTEBOOKS = {
    "00_quickstart": N00,
    "01_costs_and_tasks": N01,
    "02_optimizers": N02,
    "03_roadmaps": N03,
    "04_bimanual_and_beyond": N04,
    "05_your_robot": N05,
    "06_scaling": N06,
}


def main() -> int:
    for name, cells in NOTEBOOKS.items():
        book = nb(name, cells)
        nbformat.validate(book)
        path = HERE / f"{name}.ipynb"
        nbformat.write(book, str(path))
        print("wrote", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
