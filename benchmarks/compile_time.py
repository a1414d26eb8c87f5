"""Benchmark: time to the first solve in a new process, compilation included.

Each measurement is a fresh Python subprocess that imports the library, loads
the iCub table scene, builds the five-term cost of ``benchmarks/throughput.py``
(home, collision, position, orientation, pointing), builds a
:class:`ngik_jax.Solver` (xNES, population 300) and solves once from the home
posture; it reports the wall time of each step. ``cold`` runs with an empty
persistent compilation cache (``NGIK_JAX_CACHE_DIR`` set to a fresh folder),
``warm`` repeats the same process with the folder the cold run filled, which
is what a user sees on a second run. ``--repeats`` alternates cold and warm
runs and reports medians. ``--max-evals`` sets the solve's budget (the
default, 60 000 evaluations, is the Solver's own).

Outputs: the Markdown table (printed) and ``compile_time_<platform>.json`` in
``--out`` (default ``benchmarks/results``).

Usage::

    python benchmarks/compile_time.py                 # one cold, one warm run
    python benchmarks/compile_time.py --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _host import cpu_model, provenance  # noqa: E402  (benchmarks/ is the script's folder)

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import jax
import ngik_jax as nj
from ngik_jax.robots import icub
nj.enable_compilation_cache()  # import ngik_jax leaves the cache off
t_import = time.perf_counter()
robot = icub(sys.argv[1])
# throughput.full_cost, written out: the child may run in an older tree (--compare) without it
cost = nj.compose(
    home=nj.costs.home_posture(robot),
    collision=nj.costs.collision(robot, weight=10.0),
    position=nj.costs.position(robot, "l_palm", (0.3, 0.15, 0.1), weight=100.0),
    orientation=nj.costs.orientation(robot, "l_palm", axis=(1, 0, 0), target=(0, 0, 1)),
    pointing=nj.costs.pointing(robot, "gaze", "l_palm"),
)
solver = nj.Solver(robot, cost, max_evals=int(sys.argv[2]))
t_setup = time.perf_counter()
res = solver.solve(robot.home, seed=0)
t_first = time.perf_counter()
res2 = solver.solve(robot.home, seed=1)
t_second = time.perf_counter()
print("RESULT " + json.dumps(dict(
    import_s=t_import - t0, setup_s=t_setup - t_import, first_solve_s=t_first - t_setup,
    second_solve_s=t_second - t_first, total_s=t_first - t0, cost=float(res.cost),
    n_evals=int(res.n_evals), platform=jax.devices()[0].platform, jax_version=jax.__version__,
    device=f"{jax.devices()[0].platform}: {len(jax.devices())} x {jax.devices()[0].device_kind}",
    cache_dir=str(jax.config.jax_compilation_cache_dir), ngik_jax=nj.__file__)))
"""


def run_child(cache: Path, scene: str, max_evals: int, root: Path = ROOT) -> dict:
    env = dict(os.environ, NGIK_JAX_CACHE="1", NGIK_JAX_CACHE_DIR=str(cache))
    env["PYTHONPATH"] = os.pathsep.join([str(root)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    t = time.perf_counter()
    # cwd=root: ``python -c`` puts the working folder first on sys.path
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, scene, str(max_evals)],
        env=env,
        capture_output=True,
        text=True,
        check=False,
        cwd=root,
    )
    wall = time.perf_counter() - t
    line = next((ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")), None)
    if out.returncode != 0 or line is None:
        raise RuntimeError(f"child failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    r = json.loads(line[len("RESULT ") :])
    r["process_s"] = wall
    return r


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=1, help="cold/warm pairs (medians reported)")
    parser.add_argument("--scene", default="table")
    parser.add_argument("--max-evals", type=int, default=60_000)
    parser.add_argument(
        "--compare",
        help="another source tree (a checkout's root) to time too, interleaved "
        "with this one (for example an older commit: git archive REV | tar -x -C DIR)",
    )
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = parser.parse_args(argv)

    trees = {"this": ROOT}
    if args.compare:
        trees["compare"] = Path(args.compare).resolve()
    all_runs = {t: {"cold": [], "warm": []} for t in trees}
    for i in range(args.repeats):
        for tree, root in trees.items():
            runs = all_runs[tree]
            with tempfile.TemporaryDirectory(prefix="ngik_cc_") as tmp:
                cache = Path(tmp) / "cache"
                for kind in ("cold", "warm"):
                    r = run_child(cache, args.scene, args.max_evals, root)
                    r["cache_files"] = sum(1 for _ in cache.rglob("*") if _.is_file()) if cache.exists() else 0
                    r["load_avg"] = os.getloadavg()
                    runs[kind].append(r)
                    print(
                        f"{tree} {kind} run {i + 1}: first solve {r['first_solve_s']:.1f} s (import {r['import_s']:.1f} s, "
                        f"setup {r['setup_s']:.1f} s), total to first result {r['total_s']:.1f} s, second solve "
                        f"{r['second_solve_s']:.2f} s, {r['cache_files']} cache files, load "
                        f"{r['load_avg'][0]:.1f}",
                        flush=True,
                    )

    def med(runs, kind, key):  # of an even count, the mean of the middle two
        return statistics.median(r[key] for r in runs[kind])

    keys = ("import_s", "setup_s", "first_solve_s", "second_solve_s", "total_s")
    summaries = {t: {k: {key: med(runs, k, key) for key in keys} for k in runs} for t, runs in all_runs.items()}
    plat = all_runs["this"]["cold"][0]["platform"]
    result = dict(
        # the parent starts no JAX backend (it would hold the GPU the children time): their device
        provenance=provenance(
            device=f"{all_runs['this']['cold'][0].get('device', plat)}; host {cpu_model()}, {os.cpu_count()} cores"
        ),
        scene=args.scene,
        max_evals=args.max_evals,
        repeats=args.repeats,
        platform=plat,
        cpu_count=os.cpu_count(),
        python=platform.python_version(),
        jax_version=all_runs["this"]["cold"][0]["jax_version"],
        load_avg=os.getloadavg(),
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        trees={t: str(r) for t, r in trees.items()},
        summary=summaries["this"],
        runs=all_runs["this"],
        compare=dict(summary=summaries.get("compare"), runs=all_runs.get("compare")),
    )
    lines = [
        (
            f"Time to the first solve in a new process (iCub {args.scene}, five-term cost, xNES, "
            f"{args.max_evals} evaluations), s, median of {args.repeats}, {plat}"
        ),
        "",
        (
            "| tree | cache | import | robot + cost + Solver | first solve | process start to first result | "
            "second solve |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    for t in trees:
        for k in ("cold", "warm"):
            s = summaries[t][k]
            lines.append(
                f"| {t} | {k} | {s['import_s']:.1f} | {s['setup_s']:.1f} | {s['first_solve_s']:.1f} | "
                f"{s['total_s']:.1f} | {s['second_solve_s']:.2f} |"
            )
    print("\n" + "\n".join(lines))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"compile_time_{plat}.json").write_text(json.dumps(result, indent=2))
    print(f"\nwrote {out / f'compile_time_{plat}.json'}")
    return result


if __name__ == "__main__":
    main()
