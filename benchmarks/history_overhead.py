"""What ``Solver(history_terms=True)`` costs: the same iCub solves with and without it, in one run.

A left-palm reach with collisions (``solve_time.py``'s cost), P problems with
random targets in one :meth:`ngik_jax.Solver.solve_batch`, xNES at a small
population. The first call (the compile, mostly) is timed twice for each
setting, in both orders, on fresh solvers; then the warm calls alternate
between the two (A, B, B, A, ...: a shared machine's load falls on both
alike); the ratios are of the medians. The results must be the same: the
recording only writes the best's terms, it changes no decision.

Prints a Markdown table and writes ``benchmarks/results/history_overhead_<platform>.json``.

    python benchmarks/history_overhead.py --problems 8 --popsize 48 --evals 2400 --repeats 15
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np
from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

import ngik_jax as nj


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=8)
    ap.add_argument("--popsize", type=int, default=48)
    ap.add_argument("--evals", type=int, default=2400)
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    from solve_time import reach_cost  # solve_time.py's reach: home posture, collisions, the left palm to a point

    robot = nj.robots.icub("table")
    cost = reach_cost(robot)
    rng = np.random.default_rng(0)
    kw = dict(popsize=args.popsize, max_evals=args.evals, patience_evals=None)
    make = lambda flag: nj.Solver(robot, cost, history_terms=flag, **kw)  # noqa: E731
    solvers = {flag: make(flag) for flag in (False, True)}
    P = args.problems
    targets = np.array([0.25, 0.2, 0.15]) + rng.uniform(-0.05, 0.05, (P, 3))

    def problems(solver):
        reach = cost.params["reach"]
        return solver.stack(
            [solver.problem(params={"reach": dict(reach, target=t.astype(np.float32))}) for t in targets]
        )

    batches = {flag: problems(s) for flag, s in solvers.items()}
    Q0 = np.tile(robot.home, (P, 1))
    firsts, walls, last = {False: [], True: []}, {False: [], True: []}, {}
    for order in ((False, True), (True, False)):  # each compiled twice, in both orders (fresh solvers)
        for flag in order:
            solver = solvers[flag] if not firsts[flag] else make(flag)
            t = time.perf_counter()
            last[flag] = solver.solve_batch(Q0, seed=0, problems=batches[flag])
            firsts[flag].append(time.perf_counter() - t)
    first = {flag: float(np.median(f)) for flag, f in firsts.items()}
    for i in range(args.repeats):
        for flag in (False, True) if i % 2 == 0 else (True, False):
            t = time.perf_counter()
            last[flag] = solvers[flag].solve_batch(Q0, seed=i + 1, problems=batches[flag])
            walls[flag].append(time.perf_counter() - t)
    same = bool(np.array_equal(last[False].q, last[True].q) and np.array_equal(last[False].cost, last[True].cost))
    med = {flag: float(np.median(w)) for flag, w in walls.items()}
    out = dict(
        provenance=provenance(),
        platform=jax.default_backend(),
        device=str(jax.devices()[0]),
        problems=P,
        popsize=args.popsize,
        max_evals=args.evals,
        repeats=args.repeats,
        generations=int(last[True].history_cost.shape[-1]),
        first_call_s={"off": firsts[False], "on": firsts[True]},
        warm_median_s={"off": med[False], "on": med[True]},
        warm_ratio=med[True] / med[False],
        first_call_ratio=first[True] / first[False],
        same_results=same,
    )
    print("| history_terms | first call (s) | warm median (s) |")
    print("|---|---|---|")
    for flag, name in ((False, "off (default)"), (True, "on")):
        print(f"| {name} | {first[flag]:.1f} | {med[flag]:.3f} |")
    print(
        f"\nwarm ratio on/off {out['warm_ratio']:.3f}, first call {out['first_call_ratio']:.3f}; same results: {same}"
    )
    path = Path(__file__).parent / "results" / f"history_overhead_{out['platform']}.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
