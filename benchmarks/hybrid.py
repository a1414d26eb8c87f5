"""Benchmark: hybrid NGIK (xNES search, then a gradient polish) against xNES, CMA-ES and gradients alone.

Two tasks, every method in one run (so the wall-time ratios are measured on
the same machine at the same time):

* Table III (``ngik_jax.collection.TABLE3``), both postures: ``--runs``
  runs per method from the home posture (one batched ``solve_batch`` call
  each), the final cost's mean +/- standard error and median;
* batched reach with collisions (the reach problems of
  ``benchmarks/solve_time.py``: the left palm to a random target per
  problem above the table, home posture weight 1, collisions weight 10
  (hard), reach 1e4 per m^2): ``--problems`` problems in one batch; the
  median and 90th percentile of the reach error and the feasible fraction.

Methods (xNES: popsize 300, sigma0 0.4, eta_sigma = eta_B = 0.15, the
setting of the grower and of ``solve_time.py``; not the published rates):

* ``xnes``: xNES alone with the whole budget ``--budget`` (30 000);
* ``xnes_long``: xNES alone with ``--long-budget`` (100 000; Table III only):
  the final cost the hybrid should reach with 30 000;
* ``xnes_lbfgs``, ``xnes_newton``, ``xnes_adam``: ``Solver(polish=...,
  max_evals=--budget)``: xNES with the budget less the polish's worst case
  (``Solver.polish_budget``), then the polish, so that the total evaluations
  (the polish's counted as the library counts them: a trial one, a gradient
  ``GRADIENT_EVALS``) never exceed ``--budget``;
* ``interleaved``: half the budget for xNES + polish, then the other half
  for xNES again from the polished posture with ``--restart-sigma``, and
  its polish (the result handed back to the search, as a restarted
  distribution);
* ``cmaes``: pycma CMA-ES (popsize 300, sigma0 0.4), the same cost through
  the solver's objective, all problems in lockstep (one batched evaluation
  per generation), joint limits by clipping plus the solver's limit
  penalty, budget ``--budget``; at most ``--cmaes-max-problems`` problems
  (its ask/tell runs in Python, one problem at a time: its wall time is
  the host's, not comparable with the others');
* ``grad_lbfgs``, ``grad_newton``: the polish alone from the home posture
  (``Solver.polish``), ``--grad-steps`` steps: a plain gradient method.

Wall times: the median over ``--round-robin`` rounds of warm calls, the
methods in turn within each round (so that they share the machine's load;
without rounds, the second of two identical calls); the first call
compiles, its time is ``first_s``; CMA-ES runs once (the compile of its batched
evaluation is timed apart and added to its ``first_s``). Writes ``hybrid_<platform>[_<tag>].json`` to
``--out`` and prints Markdown tables.

Usage::

    python benchmarks/hybrid.py                                  # CPU: 8 runs, 64 problems
    python benchmarks/hybrid.py --runs 30 --problems 1000        # the GPU figure
    python benchmarks/hybrid.py --tasks reach --methods xnes xnes_lbfgs
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's ngik_jax, not an installed one

import jax
import jax.numpy as jnp
from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

import ngik_jax as nj
from ngik_jax.collection import TABLE3
from ngik_jax.polish import GRADIENT_EVALS

POPSIZE = 300
SIGMA0 = 0.4
ETA = 0.15
LIMIT_PENALTY = 1e3
METHODS = (
    "xnes",
    "xnes_long",
    "xnes_lbfgs",
    "xnes_newton",
    "xnes_adam",
    "interleaved",
    "cmaes",
    "grad_lbfgs",
    "grad_newton",
)


@dataclass(frozen=True)
class Task:
    """A set of problems: one robot and cost, P problems (start, params), a reach error or not."""

    name: str
    robot: object
    cost: object
    problems: object  # a batched Problem, or None for copies of the default one
    size: int
    seeds: list
    reach_term: str | None = None  # a position term whose sqrt(raw) is the error (m)


def reach_task(n: int, seed: int) -> Task:
    """``solve_time.py``'s reach problems: the left palm to random targets above the table."""
    robot = nj.robots.icub("table")
    cost = nj.compose(
        home=nj.costs.home_posture(robot),
        collision=nj.costs.collision(robot, weight=10.0),
        reach=nj.costs.position(robot, "l_palm", (0.25, 0.2, 0.15), weight=1e4),
    )
    rng = np.random.default_rng(seed)
    targets = np.column_stack(
        [
            rng.uniform(0.15, 0.3, n),
            rng.uniform(0.1, 0.3, n),
            rng.uniform(0.05, 0.25, n),
        ]
    )
    solver = nj.Solver(robot, cost, popsize=POPSIZE)  # only to build the problems
    probs = nj.Solver.stack([solver.problem()] * n)
    probs = probs._replace(
        params={
            **probs.params,
            "reach": {
                **probs.params["reach"],
                "target": jnp.asarray(targets, jnp.float32),
            },
        }
    )
    return Task(
        "reach",
        robot,
        cost,
        probs,
        n,
        [seed * 1000 + i + 1 for i in range(n)],
        reach_term="reach",
    )


def table3_task(posture: str, runs: int, seed: int) -> Task:
    robot, cost = TABLE3[posture]()
    return Task(posture, robot, cost, None, runs, [seed * 1000 + i + 1 for i in range(runs)])


def _solver(task: Task, budget: int, polish: str = "none", sigma0: float = SIGMA0, **polish_kw) -> nj.Solver:
    s = nj.Solver(
        task.robot,
        task.cost,
        popsize=POPSIZE,
        max_evals=budget,
        patience_evals=None,
        limit_penalty=LIMIT_PENALTY,
        sigma0=sigma0,
        eta=ETA,
        polish=polish,
        **polish_kw,
    )
    return s


def _problems(task: Task, solver: nj.Solver):
    return task.problems if task.problems is not None else solver.stack([solver.problem()] * task.size)


def _keys(task: Task):
    return jax.vmap(jax.random.key)(np.asarray(task.seeds, np.uint32))


def _twice(fn):
    """``(first call s, second call s, second result)``: the second of two identical calls is the warm time."""
    t = time.perf_counter()
    fn()
    first = time.perf_counter() - t
    t = time.perf_counter()
    out = fn()
    return first, time.perf_counter() - t, out


def _summary(task: Task, res, first: float, wall: float, **extra) -> dict:
    cost = np.asarray(res.cost, float)
    row = dict(
        first_s=first,
        wall_s=wall,
        cost=cost.tolist(),
        mean_cost=float(np.mean(cost)),
        se_cost=float(np.std(cost, ddof=1) / np.sqrt(cost.size)) if cost.size > 1 else float("nan"),
        median_cost=float(np.median(cost)),
        feasible=float(np.mean(res.feasible)),
        n_evals=float(np.mean(res.n_evals)),
        max_evals=int(np.max(res.n_evals)),
        **extra,
    )
    if res.search_cost is not None:
        row.update(
            search_cost=float(np.median(res.search_cost)),
            polish_steps=float(np.median(res.polish_steps)),
            polish_evals=float(np.mean(res.polish_evals)),
        )
    if task.reach_term is not None:
        err = 1e3 * np.sqrt(np.maximum(np.asarray(res.raw[task.reach_term], float), 0.0))
        row.update(
            error_mm=err.tolist(),
            median_error_mm=float(np.median(err)),
            p90_error_mm=float(np.percentile(err, 90)),
            max_error_mm=float(np.max(err)),
        )
    return row


def run_xnes(task: Task, budget: int, polish: str = "none", **polish_kw) -> dict:
    solver = _solver(task, budget, polish, **polish_kw)
    probs, keys = _problems(task, solver), _keys(task)
    Q0 = np.tile(task.robot.home, (task.size, 1))
    call = lambda: solver.solve_batch(Q0, keys=keys, problems=probs)
    first, wall, res = _twice(call)
    return _summary(
        task,
        res,
        first,
        wall,
        search_budget=budget - solver.polish_budget,
        polish=polish,
        _call=call,
    )


def run_interleaved(task: Task, budget: int, method: str, restart_sigma: float, **polish_kw) -> dict:
    """xNES (half) + polish, then xNES restarted at the polished posture (rest) + polish."""
    half = budget // 2
    first_stage = _solver(task, half, method, **polish_kw)
    second = _solver(task, budget - half, method, sigma0=restart_sigma, **polish_kw)
    probs, keys = _problems(task, first_stage), _keys(task)
    Q0 = np.tile(task.robot.home, (task.size, 1))

    def both():
        a = first_stage.solve_batch(Q0, keys=keys, problems=probs)
        b = second.solve_batch(a.q, keys=jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys), problems=probs)
        better = b.cost <= a.cost  # the second stage starts from a.q, so it rarely loses; keep the better
        pick = lambda x, y: np.where(better.reshape(better.shape + (1,) * (np.ndim(x) - 1)), y, x)
        return b._replace(
            q=pick(a.q, b.q),
            cost=pick(a.cost, b.cost),
            feasible=pick(a.feasible, b.feasible),
            raw={k: pick(a.raw[k], b.raw[k]) for k in a.raw},
            n_evals=a.n_evals + b.n_evals,
            search_cost=a.search_cost,
            polish_steps=a.polish_steps + b.polish_steps,
            polish_evals=a.polish_evals + b.polish_evals,
        )

    first, wall, res = _twice(both)
    extra = {"_call": both}
    return _summary(
        task,
        res,
        first,
        wall,
        search_budget=budget - first_stage.polish_budget - second.polish_budget,
        polish=method,
        restart_sigma=restart_sigma,
        **extra,
    )


def run_gradient(task: Task, method: str, **polish_kw) -> dict:
    solver = _solver(task, 10**7, method, **polish_kw)  # the budget is the polish's own
    probs = _problems(task, solver)
    Q0 = np.tile(task.robot.home, (task.size, 1))
    call = lambda: solver.polish(Q0, problems=probs)
    first, wall, res = _twice(call)
    return _summary(task, res, first, wall, polish=method, _call=call)


def _subset(task: Task, k: int) -> Task:
    """The first ``k`` problems of a task."""
    if k >= task.size:
        return task
    probs = None if task.problems is None else jax.tree_util.tree_map(lambda a: a[:k], task.problems)
    return Task(task.name, task.robot, task.cost, probs, k, task.seeds[:k], task.reach_term)


def run_cmaes(task: Task, budget: int, max_problems: int) -> dict:
    """pycma, one CMA-ES per problem in lockstep, every generation's populations evaluated in one batch.

    Only the first ``max_problems`` problems (pycma's ask/tell runs on the host, one problem at a time).
    """
    import cma

    task = _subset(task, max_problems)

    solver = _solver(task, POPSIZE)
    probs = _problems(task, solver)
    objective = jax.jit(jax.vmap(lambda X, p: solver.objective_with_terms(X, p)[1]))
    robot, P = task.robot, task.size
    lo, hi = np.asarray(solver.lower, float), np.asarray(solver.upper, float)
    off = {
        "tolfun": 0,
        "tolfunhist": 0,
        "tolflatfitness": np.inf,
        "tolstagnation": np.inf,
        "tolx": 0,
        "tolxstagnation": False,
        "tolfacupx": np.inf,
        "tolupsigma": np.inf,
        "maxiter": np.inf,
    }
    t0 = time.perf_counter()
    objective(jnp.zeros((P, POPSIZE, robot.n_motors), jnp.float32), probs)  # compiled apart
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    es = [
        cma.CMAEvolutionStrategy(robot.home, SIGMA0, dict(off, popsize=POPSIZE, seed=s, verbose=-9)) for s in task.seeds
    ]
    best_q, best_c = np.tile(np.clip(robot.home, lo, hi), (P, 1)), np.full(P, np.inf)
    n = 0
    while n + POPSIZE <= budget:
        X = np.stack([np.asarray(e.ask()) for e in es])
        Xc = np.clip(X, lo, hi)
        raw = np.asarray(objective(jnp.asarray(Xc, jnp.float32), probs).total, float)
        penal = raw + LIMIT_PENALTY * np.sum((X - Xc) ** 2, axis=-1)
        for r, e in enumerate(es):
            e.tell(list(X[r]), np.where(np.isfinite(penal[r]), penal[r], 1e30).tolist())
        found = np.where(np.isfinite(raw), raw, np.inf)
        i = np.argmin(found, axis=1)
        better = found[np.arange(P), i] < best_c
        best_c = np.where(better, found[np.arange(P), i], best_c)
        best_q[better] = Xc[np.arange(P), i][better]
        n += POPSIZE
    wall = time.perf_counter() - t0
    final = jax.tree_util.tree_map(np.asarray, objective(jnp.asarray(best_q[:, None], jnp.float32), probs))
    final = jax.tree_util.tree_map(lambda a: a[:, 0], final)
    res = nj.SolveResult(
        q=best_q,
        cost=final.total,
        terms=final.terms,
        feasible=final.feasible,
        n_evals=np.full(P, n),
        best_eval=np.zeros(P, int),
        history_cost=None,
        history_evals=None,
        n_nonfinite=np.zeros(P, int),
        stop_reason=np.zeros(P, int),
        raw=final.raw,
    )
    return _summary(task, res, wall + compile_s, wall, cma_version=cma.__version__, problems=P)


def run_task(task: Task, args) -> dict:
    out = {}
    for m in args.methods:
        if m == "xnes_long" and task.reach_term is not None:
            continue
        t = time.perf_counter()
        if m == "xnes":
            r = run_xnes(task, args.budget)
        elif m == "xnes_long":
            r = run_xnes(task, args.long_budget)
        elif m.startswith("xnes_"):
            method = m.split("_", 1)[1]
            r = run_xnes(task, args.budget, method, **polish_kw(method, args))
        elif m == "interleaved":
            method = args.interleave_method
            r = run_interleaved(task, args.budget, method, args.restart_sigma, **polish_kw(method, args))
        elif m == "cmaes":
            r = run_cmaes(task, args.budget, args.cmaes_max_problems)
        else:  # grad_<method>
            method = m.split("_", 1)[1]
            r = run_gradient(
                task,
                method,
                **dict(polish_kw(method, args), polish_steps=args.grad_steps[method]),
            )
        r["elapsed_s"] = time.perf_counter() - t
        out[m] = r
        err = f", median error {r['median_error_mm']:.4f} mm" if "median_error_mm" in r else ""
        print(
            f"[{task.name}] {m}: cost {r['mean_cost']:.5g} +/- {r['se_cost']:.2g} (median {r['median_cost']:.5g}), "
            f"feasible {r['feasible']:.2f}, evals {r['n_evals']:.0f} (max {r['max_evals']}){err}, "
            f"wall {r['wall_s']:.2f} s (first {r['first_s']:.1f} s)",
            flush=True,
        )
    calls = {m: r.pop("_call") for m, r in out.items() if "_call" in r}
    if args.round_robin and calls:
        # warm calls in turn, so every method sees the same machine load
        walls = {m: [] for m in calls}
        for _ in range(args.round_robin):
            for m, call in calls.items():
                t = time.perf_counter()
                call()
                walls[m].append(time.perf_counter() - t)
        for m, w in walls.items():
            out[m].update(wall_s=float(np.median(w)), walls_round_robin_s=w)
        print(
            f"[{task.name}] round-robin warm walls (median of {args.round_robin}): "
            + ", ".join(f"{m} {out[m]['wall_s']:.2f} s" for m in calls),
            flush=True,
        )
    return out


def polish_kw(method: str, args) -> dict:
    steps = {
        "lbfgs": args.lbfgs_steps,
        "newton": args.newton_steps,
        "adam": args.adam_steps,
    }[method]
    kw = {"polish_steps": steps, "polish_trials": args.trials}
    if method == "newton":
        kw["polish_shrink"] = args.newton_shrink
    return kw


def markdown(results: dict, args) -> str:
    lines = []
    for task, rows in results.items():
        reach = task == "reach"
        base = rows.get("xnes", {}).get("wall_s")
        size = max(len(r["cost"]) for r in rows.values())
        head = (
            "| method | evals (mean, max) | cost mean +/- se | median cost | "
            + ("median error (mm) | p90 error (mm) | " if reach else "")
            + "feasible | wall (s) | wall / xnes | first call (s) |"
        )
        lines += [
            f"### {task}" + (f" ({args.problems} problems)" if reach else f" ({args.runs} runs)"),
            "",
            head,
            "|" + "---|" * (head.count("|") - 1),
        ]
        for m, r in rows.items():
            ratio = f"{r['wall_s'] / base:.2f}" if base else "-"
            cells = [
                f"{m} (first {r['problems']})" if r.get("problems", size) < size else m,
                f"{r['n_evals']:.0f}, {r['max_evals']}",
                f"{r['mean_cost']:.5g} +/- {r['se_cost']:.2g}",
                f"{r['median_cost']:.5g}",
            ]
            if reach:
                cells += [f"{r['median_error_mm']:.4f}", f"{r['p90_error_mm']:.4f}"]
            cells += [
                f"{r['feasible']:.2f}",
                f"{r['wall_s']:.2f}",
                ratio,
                f"{r['first_s']:.1f}",
            ]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def machine() -> dict:
    import mujoco

    dev = jax.devices()[0]
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "backend": jax.default_backend(),
        "device": getattr(dev, "device_kind", str(dev)),
        "n_devices": jax.device_count(),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--tasks",
        nargs="+",
        default=["posture1", "posture2", "reach"],
        choices=["posture1", "posture2", "reach"],
    )
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--runs", type=int, default=8, help="Table III runs per method (default 8)")
    ap.add_argument(
        "--problems",
        type=int,
        default=64,
        help="reach problems in the batch (default 64)",
    )
    ap.add_argument(
        "--budget",
        type=int,
        default=30_000,
        help="evaluations per problem (default 30000)",
    )
    ap.add_argument(
        "--long-budget",
        type=int,
        default=100_000,
        help="xnes_long's budget (default 100000)",
    )
    ap.add_argument("--lbfgs-steps", type=int, default=100)
    ap.add_argument("--newton-steps", type=int, default=40)
    ap.add_argument("--adam-steps", type=int, default=100)
    ap.add_argument("--trials", type=int, default=8, help="polish trial steps per step (default 8)")
    ap.add_argument(
        "--newton-shrink",
        type=float,
        default=10.0,
        help="damping ratio between Newton trials",
    )
    ap.add_argument(
        "--grad-steps",
        type=json.loads,
        default={"lbfgs": 300, "newton": 60},
        help='steps of the gradient-only methods, JSON (default {"lbfgs": 300, "newton": 60})',
    )
    ap.add_argument("--interleave-method", default="newton", choices=["lbfgs", "newton", "adam"])
    ap.add_argument(
        "--restart-sigma",
        type=float,
        default=0.05,
        help="sigma0 of the interleaved second search",
    )
    ap.add_argument(
        "--cmaes-max-problems",
        type=int,
        default=128,
        help="CMA-ES solves only the first N problems of a task (host-side ask/tell; default 128)",
    )
    ap.add_argument(
        "--round-robin",
        type=int,
        default=3,
        help="time the warm calls again, the methods in turn, this many rounds (median; 0: off)",
    )
    ap.add_argument("--tag", default="", help="suffix of the JSON file's name")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = ap.parse_args(argv)
    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # compiles kept across runs (import ngik_jax leaves the cache off)
    results = {}
    for name in args.tasks:
        task = reach_task(args.problems, args.seed) if name == "reach" else table3_task(name, args.runs, args.seed)
        results[name] = run_task(task, args)
    table = markdown(results, args)
    print("\n" + table)
    report = {
        "provenance": provenance(),
        "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "gradient_evals": GRADIENT_EVALS,
        "machine": machine(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "command": " ".join(["python", "benchmarks/hybrid.py"] + (sys.argv[1:] if argv is None else argv)),
        "results": results,
        "table": table,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    tag = f"_{args.tag}" if args.tag else ""
    path = args.out / f"hybrid_{jax.default_backend()}{tag}.json"
    path.write_text(json.dumps(report, indent=1, default=float))
    print(f"wrote {path}")
    return report


if __name__ == "__main__":
    main()
