"""Where a solve's time goes: per generation warm, and the first call of each program.

Two parts (``--parts``):

* ``generation``: one Table III posture-1 problem (population 100, eta 0.15),
  the time of one generation, as the slope between two run lengths (so
  compiling and launching are excluded), of
  - the library's solve (:meth:`ngik_jax.Solver.solve`, stop rules off),
  - the cost alone (``Solver.objective`` on a fresh population in a
    ``fori_loop``),
  - a bare loop of the same optimizer (its ``ask``/``tell`` in a
    ``lax.scan`` on the same objective, no bookkeeping),
  - the optimizer alone (the bare loop on a zero objective),
  - evosax's xNES and CMA-ES in the same bare loop, where evosax is
    installed (an outside peer; ``pip install evosax``),
  - xNES's matrix exponential alone (:func:`ngik_jax.optimizers.xnes.expm_symmetric`)
    and the ``eigh`` route it replaced;
  and the solve's median cost over seeds at 30 000 evaluations, with the
  wall time of one whole solve.
* ``first``: in fresh processes, with an empty persistent compilation cache
  and then with it warm: loading the iCub, the first solve (trace, compile,
  run, split with ``jit(...).lower`` / ``.compile``), the Newton polish's
  first solve, a map's first growing round and the first A* query with edge
  checks; HLO size and the compiled kernels of the solve program.

Prints Markdown and writes ``benchmarks/results/latency_<platform>.json``.

    python benchmarks/latency.py                      # both parts
    python benchmarks/latency.py --parts generation --repeats 7
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _host import host_info  # noqa: E402

import ngik_jax as nj  # noqa: E402
from ngik_jax.collection import TABLE3  # noqa: E402
from ngik_jax.optimizers.xnes import expm_symmetric  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


# ----------------------------------------------------------------- per generation
def _block(tree):
    return jax.tree_util.tree_map(lambda a: a.block_until_ready() if hasattr(a, "block_until_ready") else a, tree)


def _median_wall(fn, repeats: int) -> float:
    _block(fn(0))  # compile and warm
    walls = []
    for i in range(repeats):
        t = time.perf_counter()
        _block(fn(i + 1))
        walls.append(time.perf_counter() - t)
    return float(np.median(walls))


def _slope(make, short: int, long: int, repeats: int) -> float:
    """Seconds per generation: (wall(long) - wall(short)) / (long - short), each a median."""
    a = _median_wall(make(short), repeats)
    b = _median_wall(make(long), repeats)
    return max(b - a, 0.0) / (long - short)


def _expm_by_eigh(M):
    """The exponential of a symmetric matrix by its eigendecomposition (the library's route before the series)."""
    w, V = jnp.linalg.eigh(M)
    return (V * jnp.exp(w)) @ V.T


def _scan_loop(init, ask, tell, objective, x0, lower, upper):
    """``make(n_gen)``: a jitted ``lax.scan`` of ask / objective / tell, nothing else.

    ``init(key, x0) -> state``, ``ask(key, state) -> (X, state)``,
    ``tell(key, X, costs, state) -> state``; the run returns the final state.
    """

    def make(n_gen: int):
        @jax.jit
        def run(key):
            k0, key = jax.random.split(key)

            def body(state, k):
                X, state = ask(k, state)
                return tell(k, X, objective(jnp.clip(X, lower, upper)), state), None

            return jax.lax.scan(body, init(k0, x0), jax.random.split(key, n_gen))[0]

        return lambda s: run(jax.random.key(s))

    return make


def _bare_loop(opt, params, objective, x0, lower, upper):
    """The library's optimizer ``opt`` in :func:`_scan_loop`."""
    return _scan_loop(
        lambda k, x: opt.init(k, x, params),
        lambda k, st: opt.ask(k, st, params),
        lambda k, X, c, st: opt.tell(X, c, st, params),
        objective,
        x0,
        lower,
        upper,
    )


def _evosax_loop(name: str, popsize: int, objective, x0, lower, upper):
    """evosax's ``name`` (``xNES`` or ``CMA_ES``) in :func:`_scan_loop`, or None without evosax."""
    try:
        from evosax import algorithms
    except ImportError:
        return None
    es = getattr(algorithms, name)(population_size=popsize, solution=x0)
    params = es.default_params
    return _scan_loop(
        lambda k, x: es.init(k, x, params),
        lambda k, st: es.ask(k, st, params),
        lambda k, X, c, st: es.tell(k, X, c, st, params)[0],
        objective,
        x0,
        lower,
        upper,
    )


def generation_part(args) -> dict:
    robot, cost = TABLE3["posture1"]()
    pop, eta = args.popsize, 0.15
    short, long = args.short, args.long

    def solver_for(max_evals: int):
        return nj.Solver(robot, cost, popsize=pop, eta=eta, max_evals=max_evals, patience_evals=None, sigma_tol=0.0)

    problem = solver_for(pop).problem()
    s0 = solver_for(pop)
    x0 = jnp.asarray(robot.home, jnp.float32)
    lower = jnp.asarray(robot.lower, jnp.float32)
    upper = jnp.asarray(robot.upper, jnp.float32)

    def objective(X):
        return s0.objective(X, problem)

    rows: dict[str, float] = {}

    def note(name: str, value: float) -> None:
        rows[name] = value
        print(f"  {name}: {1e3 * value:.4f} ms per generation", flush=True)

    def library(n_gen):
        s = solver_for(n_gen * pop)
        return lambda i: s.solve(robot.home, seed=i).cost

    note("library solve", _slope(library, short, long, args.repeats))

    def cost_alone(n_gen):
        @jax.jit
        def run(key):
            def body(i, acc):
                X = x0 + 0.1 * jax.random.normal(jax.random.fold_in(key, i), (pop, x0.shape[0]))
                return jnp.minimum(acc, jnp.min(objective(jnp.clip(X, lower, upper))))

            return jax.lax.fori_loop(0, n_gen, body, jnp.inf)

        return lambda s: run(jax.random.key(s))

    note("cost alone", _slope(cost_alone, short, long, args.repeats))
    opt, params = s0.optimizer, s0.optimizer_params
    note(
        "bare xNES loop, same objective",
        _slope(_bare_loop(opt, params, objective, x0, lower, upper), short, long, args.repeats),
    )
    note(
        "xNES alone (zero objective)",
        _slope(_bare_loop(opt, params, lambda X: jnp.zeros(X.shape[0]), x0, lower, upper), short, long, args.repeats),
    )
    for name in ("xNES", "CMA_ES"):
        make = _evosax_loop(name, pop, objective, x0, lower, upper)
        if make is not None:
            note(f"evosax {name}, same objective", _slope(make, short, long, args.repeats))

    d = robot.n_motors
    A = jax.random.normal(jax.random.key(1), (d, d))
    A = 0.02 * (A + A.T)

    def expm_loop(fn):
        def make(n):
            @jax.jit
            def run(s):
                def body(i, M):
                    return M + fn(A * (1.0 + 1e-3 * i.astype(A.dtype)) + 1e-9 * s)

                return jax.lax.fori_loop(0, n, body, jnp.zeros_like(A))

            return lambda s: run(jnp.float32(s))

        return make

    note("expm_symmetric alone", _slope(expm_loop(expm_symmetric), short, long, args.repeats))
    note("expm by eigh alone", _slope(expm_loop(_expm_by_eigh), short, long, args.repeats))

    # whole solves at the budget, over seeds
    s = solver_for(args.evals)
    costs = []
    walls = []
    for seed in range(args.seeds + 1):
        t = time.perf_counter()
        res = s.solve(robot.home, seed=seed)
        walls.append(time.perf_counter() - t)
        costs.append(float(res.cost))
    lib = rows["library solve"]
    overhead = rows["xNES alone (zero objective)"]
    return dict(
        popsize=pop,
        eta=eta,
        generations=[short, long],
        per_generation_ms={k: 1e3 * v for k, v in rows.items()},
        ratio_to_cost_plus_optimizer=lib / (rows["cost alone"] + overhead),
        ratio_to_bare_loop=lib / rows["bare xNES loop, same objective"],
        solve_evals=args.evals,
        solve_wall_s=float(np.median(walls[1:])),
        solve_first_call_s=walls[0],
        median_cost=float(np.median(costs[1:])),
        costs=costs[1:],
    )


# ----------------------------------------------------------------- first calls
FIRST = r"""
import json, os, re, sys, time
t0 = time.perf_counter()
import jax, jax.numpy as jnp, numpy as np
if os.environ.get("LAT_CACHE"):
    import ngik_jax as nj
    nj.enable_compilation_cache(os.environ["LAT_CACHE"])
import ngik_jax as nj
t_import = time.perf_counter() - t0
out = dict(import_s=t_import)
t = time.perf_counter(); robot = nj.robots.icub(); out["load_robot_s"] = time.perf_counter() - t
cost = nj.compose(
    home=nj.costs.home_posture(robot),
    collision=nj.costs.collision(robot, weight=10.0),
    reach=nj.costs.position(robot, "l_palm", (0.25, 0.2, 0.15), weight=1e4),
)
def split(solver, q0, key, problem):
    t = time.perf_counter(); low = solver.lower_solve()
    tr = time.perf_counter() - t
    t = time.perf_counter(); comp = low.compile(); co = time.perf_counter() - t
    t = time.perf_counter(); jax.block_until_ready(comp(q0, key, problem, solver.optimizer_params)); run = time.perf_counter() - t
    t = time.perf_counter(); jax.block_until_ready(comp(q0, key, problem, solver.optimizer_params)); warm = time.perf_counter() - t
    hlo = low.as_text()
    txt = comp.as_text() or ""
    kernels = len(re.findall(r"^\s*(?:ROOT )?\S+ = \S+ (?:fusion|custom-call|convolution|dot)\(", txt, re.M))
    return dict(trace_lower_s=tr, compile_s=co, first_run_s=run, warm_s=warm,
                hlo_bytes=len(hlo), hlo_ops=hlo.count("\n"), compiled_kernels=kernels)
which = os.environ["LAT_WHICH"]
if which == "solve":
    t = time.perf_counter()
    solver = nj.Solver(robot, cost, max_evals=int(os.environ["LAT_EVALS"]))
    q0 = jnp.asarray(robot.home, jnp.float32); key = jax.random.key(0); problem = solver.problem()
    out["solver_s"] = time.perf_counter() - t
    out.update(split(solver, q0, key, problem))
    t = time.perf_counter(); solver.solve(seed=1); out["public_solve_after_s"] = time.perf_counter() - t
elif which == "solve_public":
    t = time.perf_counter(); solver = nj.Solver(robot, cost, max_evals=int(os.environ["LAT_EVALS"]))
    solver.solve(); out["first_solve_s"] = time.perf_counter() - t
    t = time.perf_counter(); solver.solve(seed=1); out["warm_solve_s"] = time.perf_counter() - t
elif which == "polish":
    t = time.perf_counter(); solver = nj.Solver(robot, cost, max_evals=int(os.environ["LAT_EVALS"]), polish="newton")
    solver.solve(); out["first_solve_s"] = time.perf_counter() - t
    t = time.perf_counter(); solver.solve(seed=1); out["warm_solve_s"] = time.perf_counter() - t
elif which == "map":
    import roadmap
    from roadmap.maps import reach
    n = int(os.environ["LAT_BATCH"])
    settings = roadmap.GrowSettings(problems_per_round=n, popsize=100, max_evals=int(os.environ["LAT_EVALS"]),
                                    max_nodes=10 * n, max_rounds=3, patience_rounds=3)
    t = time.perf_counter(); grower = roadmap.Grower(reach(spacing=0.05), settings); out["grower_s"] = time.perf_counter() - t
    t = time.perf_counter(); rm, stats = grower.grow(seed=0); out["grow_s"] = time.perf_counter() - t
    times = [h["time_s"] for h in stats.history]
    out.update(first_round_s=times[0], warm_round_s=float(np.median(times[1:])) if len(times) > 1 else None,
               rounds=len(times), nodes=stats.nodes, connect_s=stats.connect_s)
    roadmap.save(rm, os.environ["LAT_MAP"])
elif which == "plan":
    import roadmap
    from roadmap.checker import EdgeChecker
    rm = roadmap.load(os.environ["LAT_MAP"])
    t = time.perf_counter(); checker = EdgeChecker(robot); planner = roadmap.Planner(rm, checker)
    out["planner_s"] = time.perf_counter() - t
    Q = rm.postures
    ids = list(rm.graph.nodes)
    t = time.perf_counter(); planner.plan(Q[0], int(ids[-1])); out["first_query_s"] = time.perf_counter() - t
    t = time.perf_counter(); planner.plan(Q[1], int(ids[-2])); out["warm_query_s"] = time.perf_counter() - t
print("LATENCY_JSON " + json.dumps(out))
"""


def _fresh(which: str, env: dict, timeout: float) -> dict:
    full = dict(os.environ, LAT_WHICH=which, **env)
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", FIRST], env=full, capture_output=True, text=True, timeout=timeout, check=False
    )
    wall = time.perf_counter() - t
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("LATENCY_JSON ")), None)
    if line is None:
        tail = (proc.stderr or proc.stdout)[-2000:]
        return dict(error=f"exit {proc.returncode}: {tail}", process_s=wall)
    out = json.loads(line[len("LATENCY_JSON ") :])
    out["process_s"] = wall
    return out


def first_part(args) -> dict:
    res: dict = {}
    with tempfile.TemporaryDirectory() as work:
        base = dict(LAT_EVALS=str(args.evals), LAT_BATCH=str(args.map_batch), LAT_MAP=str(Path(work) / "map.trm"))
        for which in args.first.split(","):
            with tempfile.TemporaryDirectory() as cache:
                env = dict(base, LAT_CACHE=cache)
                if which == "plan" and not Path(base["LAT_MAP"]).exists():
                    continue  # the map part writes the map it plans on
                cold = _fresh(which, env, args.timeout)
                warm = _fresh(which, env, args.timeout)  # the same cache folder, now filled
            res[which] = dict(cold_cache=cold, warm_cache=warm)
            print(f"  {which}: cold {json.dumps(cold)}\n  {which}: warm cache {json.dumps(warm)}", flush=True)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--parts", default="generation,first")
    ap.add_argument("--popsize", type=int, default=100)
    ap.add_argument("--short", type=int, default=30, help="generations of the short run of each slope")
    ap.add_argument("--long", type=int, default=300, help="generations of the long run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--evals", type=int, default=30_000, help="evaluations of a whole solve")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--first", default="solve,solve_public,polish,map,plan")
    ap.add_argument("--map-batch", type=int, default=64)
    ap.add_argument("--timeout", type=float, default=900)
    ap.add_argument(
        "--expm",
        choices=("series", "eigh"),
        default="series",
        help="xNES's matrix exponential: the library's (series) or the eigendecomposition it replaced (a baseline)",
    )
    ap.add_argument("--tag", default="", help="suffix of the JSON file's name")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    if args.expm == "eigh":
        sys.modules["ngik_jax.optimizers.xnes"].expm_symmetric = _expm_by_eigh  # what tell() calls
    plat = jax.default_backend()
    res = dict(host_info(), platform=plat, device=str(jax.devices()[0].device_kind), expm=args.expm)
    parts = args.parts.split(",")
    if "generation" in parts:
        g = generation_part(args)
        res["generation"] = g
        print(f"\n### Per generation ({plat}, {res['device']}), population {g['popsize']}\n")
        print("| what | ms per generation |\n|---|---|")
        for k, v in g["per_generation_ms"].items():
            print(f"| {k} | {v:.4f} |")
        print(
            f"\nsolve / (cost + optimizer alone) = {g['ratio_to_cost_plus_optimizer']:.2f}; "
            f"solve / bare loop = {g['ratio_to_bare_loop']:.2f}; one solve at {g['solve_evals']} evaluations "
            f"{1e3 * g['solve_wall_s']:.1f} ms warm (first {g['solve_first_call_s']:.1f} s), "
            f"median cost {g['median_cost']:.4f} over {len(g['costs'])} seeds",
            flush=True,
        )
    if "first" in parts:
        print(f"\n### First calls in fresh processes ({plat})\n", flush=True)
        res["first"] = first_part(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"latency_{plat}{args.tag}.json"
    path.write_text(json.dumps(res, indent=1))
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
