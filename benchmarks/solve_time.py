"""Wall time of NGIK solves: one problem, and many independent problems in one batch.

Prints a Markdown table and writes ``benchmarks/results/solve_time_<platform>.json``.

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

import ngik_jax as nj


def reach_cost(robot):
    return nj.compose(
        home=nj.costs.home_posture(robot),
        collision=nj.costs.collision(robot, weight=10.0),
        reach=nj.costs.position(robot, "l_palm", (0.25, 0.2, 0.15), weight=1e4),
    )


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", default="1,100,1000")
    ap.add_argument("--evals", type=int, default=30_000)
    ap.add_argument("--popsize", type=int, default=300)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    robot = nj.robots.icub("table")
    cost = reach_cost(robot)
    solver = nj.Solver(robot, cost, popsize=args.popsize, max_evals=args.evals, patience_evals=None)
    params = solver.optimizer_params._replace(eta_sigma=jnp.float32(0.15), eta_B=jnp.float32(0.15))
    solver.optimizer_params = params
    rows = []
    rng = np.random.default_rng(0)
    for n in [int(x) for x in args.problems.split(",")]:
        targets = np.column_stack([rng.uniform(0.15, 0.3, n), rng.uniform(0.1, 0.3, n), rng.uniform(0.05, 0.25, n)])
        base = solver.problem()
        probs = nj.Solver.stack([base] * n)
        probs = probs._replace(params={**probs.params, "reach": {**probs.params["reach"], "target": jnp.asarray(targets, jnp.float32)}})
        Q0 = np.tile(robot.home, (n, 1))
        t = time.perf_counter()
        solver.solve_batch(Q0, seed=0, problems=probs)
        first = time.perf_counter() - t
        t = time.perf_counter()
        res = solver.solve_batch(Q0, seed=1, problems=probs)
        wall = time.perf_counter() - t
        err = np.sqrt(res.terms["reach"] / 1e4)
        rows.append(dict(problems=n, evals_per_problem=args.evals, first_call_s=first, wall_s=wall,
                         postures_per_s=n * float(np.mean(res.n_evals)) / wall,
                         median_reach_error_m=float(np.median(err)), feasible=float(np.mean(res.feasible))))
    dev = jax.devices()[0]
    out = dict(device=str(dev.device_kind), platform=dev.platform, host=platform.node(), rows=rows)
    print(f"device: {out['device']}")
    print("| problems | evals each | first call (s) | wall (s) | postures/s | median reach error (mm) | feasible |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['problems']} | {r['evals_per_problem']} | {r['first_call_s']:.1f} | {r['wall_s']:.2f} | "
              f"{r['postures_per_s']:.3g} | {1e3 * r['median_reach_error_m']:.2f} | {r['feasible']:.2f} |")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    Path(args.out, f"solve_time_{dev.platform}.json").write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
