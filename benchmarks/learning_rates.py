"""Benchmark: xNES learning rates against the population size, on Table III.

xNES's published learning rate ``eta_sigma = eta_B = (9 + 3 ln d) / (5 d
sqrt d)`` (0.0153 for the iCub's 41 motors) is derived for its default
population ``4 + floor(3 ln d)`` (15). The library's solves use far larger
populations (48 to 300), where that rate wastes most of the budget. This
benchmark runs Table III's two postures at several populations and rates
with a fixed budget, every setting of one population in one compiled program
(the rates are run-time parameters), and prints the final cost's mean and
standard error for each, with the rate of :func:`ngik_jax.optimizers.xnes.
population_learning_rate` marked.

Usage::

    python benchmarks/learning_rates.py                       # popsizes 15 48 100 300
    python benchmarks/learning_rates.py --popsizes 300 --runs 4 --budget 10000
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import importlib  # noqa: E402

from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

import ngik_jax as nj  # noqa: E402
from ngik_jax.collection import TABLE3  # noqa: E402

xnes_mod = importlib.import_module("ngik_jax.optimizers.xnes")

RESULTS = Path(__file__).resolve().parent / "results"


def run(args) -> dict:
    out: dict = {"provenance": provenance(), "settings": vars(args) | {"out": str(args.out)}, "results": {}}
    for posture in args.postures:
        robot, cost = TABLE3[posture]()
        d = robot.n_motors
        paper = float(xnes_mod.default_learning_rate(d))
        out["results"][posture] = {}
        for pop in args.popsizes:
            auto = float(xnes_mod.population_learning_rate(d, pop))
            rates = sorted({paper, auto, *args.etas})
            solver = nj.Solver(robot, cost, "xnes", popsize=pop, max_evals=args.budget, patience_evals=None)
            starts = np.tile(robot.home, (args.runs, 1))
            row = {}
            for eta in rates:
                params = solver.optimizer_params._replace(
                    sigma0=np.float32(args.sigma0), eta_sigma=np.float32(eta), eta_B=np.float32(eta)
                )
                problems = solver.stack([solver.problem()] * args.runs)
                t0 = time.perf_counter()
                res = solver.solve_batch(starts, seed=args.seed, problems=problems, optimizer_params=params)
                wall = time.perf_counter() - t0
                c = np.asarray(res.cost, float)
                row[f"{eta:.4g}"] = {
                    "eta": eta,
                    "mean": float(c.mean()),
                    "se": float(c.std(ddof=1) / np.sqrt(len(c))),
                    "median": float(np.median(c)),
                    "wall_s": wall,
                    "paper": eta == paper,
                    "auto": eta == auto,
                }
                print(
                    f"{posture} pop {pop:4d} eta {eta:.4g}{' (paper)' if eta == paper else ''}"
                    f"{' (auto)' if eta == auto else ''}: {c.mean():.4g} +/- {row[f'{eta:.4g}']['se']:.2g}",
                    flush=True,
                )
            out["results"][posture][str(pop)] = row
    return out


def markdown(out: dict) -> str:
    lines = []
    for posture, by_pop in out["results"].items():
        lines += [
            f"### {posture}",
            "",
            "| popsize | eta | final cost (mean +/- se) | median | |",
            "|---|---|---|---|---|",
        ]
        for pop, row in by_pop.items():
            best = min(r["mean"] for r in row.values())
            for r in row.values():
                mark = ", ".join(
                    m for m, on in (("paper", r["paper"]), ("auto", r["auto"]), ("best", r["mean"] == best)) if on
                )
                lines.append(
                    f"| {pop} | {r['eta']:.4g} | {r['mean']:.4g} +/- {r['se']:.2g} | {r['median']:.4g} | {mark} |"
                )
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--postures", nargs="+", default=["posture1", "posture2"], choices=list(TABLE3))
    ap.add_argument("--popsizes", nargs="+", type=int, default=[15, 48, 100, 300])
    ap.add_argument("--etas", nargs="+", type=float, default=[0.05, 0.15, 0.3])
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--budget", type=int, default=30_000)
    ap.add_argument("--sigma0", type=float, default=0.4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    out = run(args)
    out["machine"] = {
        "platform": platform.platform(),
        "cpu_count": __import__("os").cpu_count(),
        "backend": jax.default_backend(),
        "jax": jax.__version__,
    }
    out["table"] = markdown(out)
    print(out["table"])
    args.out.mkdir(parents=True, exist_ok=True)
    stem = f"learning_rates_{jax.default_backend()}"
    (args.out / f"{stem}.json").write_text(json.dumps(out, indent=1))
    (args.out / f"{stem}.md").write_text(out["table"] + "\n")
    return out


if __name__ == "__main__":
    main()
