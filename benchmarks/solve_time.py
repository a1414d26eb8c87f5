"""Wall time of NGIK solves: one problem to convergence, and many independent problems in one batch.

Two parts, each timed warm (a first call compiles; its time is reported separately):

* Table III posture 1 (``ngik_jax.collection.TABLE3``): ONE xNES solve from the
  home posture to the stop rule (budget, patience or sigma_tol), with the
  published learning rates and with eta 0.15 (the grower's setting);
* a left-palm reach task: P independent problems (P = ``--problems``), each
  with its own random target, in one :meth:`ngik_jax.Solver.solve_batch`.

Prints Markdown tables and writes ``benchmarks/results/solve_time_<platform>.json``
(with the device's peak memory where the backend reports it).

    python benchmarks/solve_time.py --problems 1,100,1000 --evals 30000
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

import ngik_jax as nj
from ngik_jax.collection import TABLE3
from ngik_jax.optimizers.xnes import default_learning_rate


def reach_cost(robot):
    return nj.compose(
        home=nj.costs.home_posture(robot),
        collision=nj.costs.collision(robot, weight=10.0),
        reach=nj.costs.position(robot, "l_palm", (0.25, 0.2, 0.15), weight=1e4),
    )


def peak_memory() -> float | None:
    """Peak bytes in use on the default device so far (None where unreported, e.g. CPU)."""
    try:
        stats = jax.devices()[0].memory_stats() or {}
    except Exception:  # noqa: BLE001 - backends without memory stats
        return None
    return float(stats["peak_bytes_in_use"]) if "peak_bytes_in_use" in stats else None


def timed(fn, repeats: int):
    """(first call s, median warm s over ``repeats``, last result)."""
    t = time.perf_counter()
    out = fn(0)
    first = time.perf_counter() - t
    walls = []
    for i in range(repeats):
        t = time.perf_counter()
        out = fn(i + 1)
        walls.append(time.perf_counter() - t)
    return first, float(np.median(walls)), out


def table3_single(args) -> list[dict]:
    robot, cost = TABLE3["posture1"]()
    rows = []
    for label, eta in (("paper rates", default_learning_rate(robot.n_motors)), ("eta 0.15", 0.15)):
        solver = nj.Solver(
            robot, cost, popsize=args.popsize, max_evals=args.t3_evals, patience_evals=args.t3_patience, eta=eta
        )
        first, wall, res = timed(lambda s: solver.solve(robot.home, seed=s), args.repeats)
        rows.append(
            dict(
                task="table3 posture1",
                setting=label,
                first_call_s=first,
                wall_s=wall,
                cost=float(res.cost),
                n_evals=int(res.n_evals),
                best_eval=int(res.best_eval),
                stop=res.stop_reason_name(),
                feasible=bool(res.feasible),
            )
        )
    return rows


def reach_batches(args) -> list[dict]:
    robot = nj.robots.icub("table")
    cost = reach_cost(robot)
    solver = nj.Solver(robot, cost, popsize=args.popsize, max_evals=args.evals, patience_evals=None, eta=0.15)
    rows = []
    rng = np.random.default_rng(0)
    for n in [int(x) for x in args.problems.split(",")]:
        targets = np.column_stack([rng.uniform(0.15, 0.3, n), rng.uniform(0.1, 0.3, n), rng.uniform(0.05, 0.25, n)])
        base = solver.problem()
        probs = nj.Solver.stack([base] * n)
        probs = probs._replace(
            params={**probs.params, "reach": {**probs.params["reach"], "target": jnp.asarray(targets, jnp.float32)}}
        )
        Q0 = np.tile(robot.home, (n, 1))
        first, wall, res = timed(lambda s: solver.solve_batch(Q0, seed=s, problems=probs), max(1, args.repeats // 2))
        err = np.sqrt(res.terms["reach"] / 1e4)
        rows.append(
            dict(
                task="reach",
                problems=n,
                evals_per_problem=args.evals,
                first_call_s=first,
                wall_s=wall,
                postures_per_s=n * float(np.mean(res.n_evals)) / wall,
                median_reach_error_m=float(np.median(err)),
                feasible=float(np.mean(res.feasible)),
                peak_bytes=peak_memory(),
            )
        )
    return rows


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", default="1,100,1000", help="batch sizes of the reach part")
    ap.add_argument("--evals", type=int, default=30_000, help="evaluations per reach problem")
    ap.add_argument("--popsize", type=int, default=300)
    ap.add_argument("--t3-evals", type=int, default=60_000, help="budget of the Table III solve")
    ap.add_argument("--t3-patience", type=int, default=15_000, help="patience of the Table III solve")
    ap.add_argument("--repeats", type=int, default=3, help="warm repeats (median)")
    ap.add_argument("--skip-table3", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # compiles kept across runs (import ngik_jax leaves the cache off)
    single = [] if args.skip_table3 else table3_single(args)
    batch = reach_batches(args)
    dev = jax.devices()[0]
    out = dict(
        provenance=provenance(),
        device=str(dev.device_kind),
        platform=dev.platform,
        host=platform.node(),
        settings={k: v for k, v in vars(args).items() if k != "out"},
        single=single,
        batch=batch,
        peak_bytes=peak_memory(),
    )
    print(f"device: {out['device']} ({out['platform']})\n")
    if single:
        print("| one solve | setting | first call (s) | wall (s) | cost | evals | best at | stop |")
        print("|---|---|---|---|---|---|---|---|")
        for r in single:
            print(
                f"| {r['task']} | {r['setting']} | {r['first_call_s']:.1f} | {r['wall_s']:.3f} | {r['cost']:.4g} | "
                f"{r['n_evals']} | {r['best_eval']} | {r['stop']} |"
            )
        print()
    print(
        "| reach problems | evals each | first call (s) | wall (s) | postures/s | median error (mm) | feasible | peak mem (GB) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in batch:
        mem = "" if r["peak_bytes"] is None else f"{r['peak_bytes'] / 1e9:.2f}"
        print(
            f"| {r['problems']} | {r['evals_per_problem']} | {r['first_call_s']:.1f} | {r['wall_s']:.3f} | "
            f"{r['postures_per_s']:.3g} | {1e3 * r['median_reach_error_m']:.2f} | {r['feasible']:.2f} | {mem} |"
        )
    Path(args.out).mkdir(parents=True, exist_ok=True)
    Path(args.out, f"solve_time_{dev.platform}.json").write_text(json.dumps(out, indent=2))
    plot(out, Path(args.out, f"solve_time_{dev.platform}.png"))
    return out


def plot(out: dict, file: Path) -> None:
    """Wall time (warm) against the number of problems solved in one batch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = out["batch"]
    n = [r["problems"] for r in rows]
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.loglog(n, [r["wall_s"] for r in rows], "o-", label="one batched solve_batch call")
    ax.loglog(n, [rows[0]["wall_s"] * k / n[0] for k in n], "k:", lw=0.8, label="one problem at a time")
    ax.set_xlabel("independent problems in the batch")
    ax.set_ylabel("wall time (s)")
    ax.set_title(f"NGIK solves, {rows[0]['evals_per_problem']} evals each ({out['device']})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(file, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
