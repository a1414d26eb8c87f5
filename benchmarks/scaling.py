"""Scaling over devices: full-cost throughput and a 3-D map build against device count.

For k = 1, 2, 4, ... up to the devices JAX sees (``--devices`` to choose):

* full-cost throughput: the iCub table-scene cost of ``benchmarks/throughput.py``
  (kinematics, 193 contact pairs, five terms) through
  :meth:`ngik_jax.Solver.evaluate`'s device function on a batch of ``--batch``
  postures split over k devices (inputs placed once; median of ``--repeats``
  calls, each waited for);
* map build: a 3-D left-palm reach map (``roadmap.maps.reach(dims=3)``) grown
  to ``--nodes`` nodes with ``Grower(..., devices=k)``, after a short warm-up
  build with the same shapes, so the figure is the steady-state build time
  (rounds + connection), compile excluded.

Scaling efficiency is ``k0 T(k0) / (k T(k))`` for the build and
``k0 rate(k) / (k rate(k0))`` for throughput, ``k0`` the first count measured
(1, or the number of processes with ``--distributed``). Prints a Markdown table and writes
``benchmarks/results/scaling_<platform>.{json,md,png}``.

    python benchmarks/scaling.py                                # all devices, GPU sizes
    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu \\
        python benchmarks/scaling.py --batch 2000 --nodes 20 --problems 8 --popsize 16 --max-evals 320
        # checks the script on a CPU (four "devices" sharing its cores: no speed-up expected)

On several hosts, start the same command with ``--distributed`` in every
process (one per host): it calls ``jax.distributed.initialize()`` first, which
finds its peers under SLURM or Open MPI; elsewhere pass ``--coordinator
host0:PORT --num-processes N --process-id i``. Process 0 prints and writes the
results (see docs/scaling.md). Two processes on one CPU
machine check the path (CPU collectives go over gloo)::

    for i in 0 1; do JAX_PLATFORMS=cpu python benchmarks/scaling.py --distributed \
        --coordinator localhost:12355 --num-processes 2 --process-id $i --devices 2 \
        --batch 2000 --nodes 20 --problems 8 --popsize 16 --max-evals 320 & done; wait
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

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

import ngik_jax as nj  # noqa: E402
from benchmarks.throughput import full_cost  # noqa: E402
from roadmap import maps  # noqa: E402
from roadmap.grower import Grower  # noqa: E402
from roadmap.settings import GrowSettings  # noqa: E402


def throughput(robot, cost, k: int, batch: int, repeats: int) -> dict:
    solver = nj.Solver(robot, cost, devices=k)
    place = solver.placement
    Q = robot.random_postures(np.random.default_rng(0), batch).astype(np.float32)
    n = place.padded(batch)
    Qd, prob = place.put(Q, batch), place.replicate(solver.problem())
    fn = solver.batch_evaluation  # the jitted, vmapped evaluation that Solver.evaluate runs
    t = time.perf_counter()
    jax.block_until_ready(fn(Qd, prob))
    first = time.perf_counter() - t
    walls = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(Qd, prob))
        walls.append(time.perf_counter() - t)
    wall = float(np.median(walls))
    return dict(devices=k, batch=n, first_call_s=first, wall_s=wall, postures_per_s=n / wall)


def build(k: int, args) -> dict:
    spec = maps.reach(dims=3, spacing=args.spacing, name="reach3d")
    settings = GrowSettings(
        problems_per_round=args.problems,
        popsize=args.popsize,
        max_evals=args.max_evals,
        patience_evals=args.max_evals // 2,
        max_nodes=args.nodes,
        patience_rounds=args.patience,
        time_budget_s=args.time_budget,
        target_coverage=args.coverage,
        connect_k=args.connect_k,
    )
    grower = Grower(spec, settings, devices=k)
    t = time.perf_counter()
    grower.with_stops(max_rounds=1, max_nodes=min(args.nodes, 2 * args.problems)).grow(seed=args.seed + 1)
    warmup = time.perf_counter() - t
    rm, stats = grower.grow(seed=args.seed)
    return dict(devices=k) | stats.row() | dict(warmup_s=warmup)


def plot(out: dict, file: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    ks = [r["devices"] for r in out["throughput"]]
    axes[0].plot(ks, [r["postures_per_s"] for r in out["throughput"]], "o-", label="measured")
    axes[0].plot(ks, [out["throughput"][0]["postures_per_s"] * k / ks[0] for k in ks], "k:", lw=0.8, label="linear")
    axes[0].set_xlabel("devices")
    axes[0].set_ylabel("full-cost postures / s")
    axes[0].set_title(f"throughput, batch {out['settings']['batch']}", fontsize=9)
    if out["build"]:
        kb = [r["devices"] for r in out["build"]]
        axes[1].plot(kb, [r["wall_s"] for r in out["build"]], "o-", label="measured")
        axes[1].plot(kb, [out["build"][0]["wall_s"] * kb[0] / k for k in kb], "k:", lw=0.8, label="linear")
        axes[1].set_title(f"3-D reach map, {out['build'][-1]['nodes']} nodes", fontsize=9)
    axes[1].set_xlabel("devices")
    axes[1].set_ylabel("build wall time (s)")
    for ax in axes:
        ax.set_xscale("log", base=2)
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    fig.suptitle(out["device"], fontsize=9)
    fig.tight_layout()
    fig.savefig(file, dpi=130)
    plt.close(fig)


def initialize(args) -> None:
    """``jax.distributed.initialize`` from the command line (before any other JAX call)."""
    import os

    if os.environ.get("JAX_PLATFORMS", "").split(",")[0] == "cpu":
        jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU processes talk over gloo
    manual = {
        "coordinator_address": args.coordinator,
        "num_processes": args.num_processes,
        "process_id": args.process_id,
    }
    jax.distributed.initialize(**{k: v for k, v in manual.items() if v is not None})


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--devices", default=None, help="comma-separated device counts (default 1, 2, 4, ... all)")
    ap.add_argument("--batch", type=int, default=300_000, help="throughput batch (postures)")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--nodes", type=int, default=5000, help="nodes of the 3-D map (0: skip the build)")
    ap.add_argument("--spacing", type=float, default=0.012, help="node spacing of the 3-D map (m)")
    ap.add_argument("--problems", type=int, default=1024, help="problems per round (a multiple of every count)")
    ap.add_argument("--popsize", type=int, default=300)
    ap.add_argument("--max-evals", type=int, default=3000)
    ap.add_argument("--patience", type=int, default=10, help="rounds without growth before stopping")
    ap.add_argument("--coverage", type=float, default=0.99)
    ap.add_argument("--connect-k", type=int, default=6)
    ap.add_argument("--time-budget", type=float, default=None, help="seconds per build")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument(
        "--distributed",
        action="store_true",
        help="call jax.distributed.initialize() first: one process per host (SLURM / Open MPI detected)",
    )
    ap.add_argument("--coordinator", help="with --distributed: host:port of process 0, where no cluster manager says")
    ap.add_argument("--num-processes", type=int, help="with --distributed and --coordinator")
    ap.add_argument("--process-id", type=int, help="with --distributed and --coordinator")
    args = ap.parse_args(argv)
    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # compiles kept across runs (import ngik_jax leaves the cache off)
    if args.distributed:
        initialize(args)
    elif args.coordinator or args.num_processes is not None or args.process_id is not None:
        ap.error("--coordinator, --num-processes and --process-id go with --distributed")
    n_all = len(jax.devices())
    n_proc = jax.process_count()  # several processes: counts are multiples of theirs (a share each)
    counts = (
        [int(x) for x in args.devices.split(",")]
        if args.devices
        else [n_proc * k for k in (1, 2, 4, 8, 16, 32, 64) if n_proc * k <= n_all]
    )
    robot = nj.robots.icub("table")
    cost = full_cost(robot)
    thr = [throughput(robot, cost, k, args.batch, args.repeats) for k in counts]
    bld = [build(k, args) for k in counts] if args.nodes > 0 else []
    for r in thr:
        r["efficiency"] = r["postures_per_s"] * thr[0]["devices"] / (r["devices"] * thr[0]["postures_per_s"])
    for r in bld:
        r["efficiency"] = bld[0]["wall_s"] * bld[0]["devices"] / (r["devices"] * r["wall_s"])
    dev = jax.devices()[0]
    out = dict(
        provenance=provenance(),
        device=f"{n_all} x {dev.device_kind}",
        platform=dev.platform,
        host=platform.node(),
        processes=n_proc,
        settings={k: v for k, v in vars(args).items() if k != "out"},
        throughput=thr,
        build=bld,
    )
    lines = [
        f"device: {out['device']} ({out['platform']}, {out['processes']} process(es))",
        "",
        "| devices | full-cost postures/s | efficiency | map nodes | build wall (s) | solve (s) | connect (s) | efficiency |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(thr):
        b = bld[i] if i < len(bld) else None
        tail = (
            f"{b['nodes']} | {b['wall_s']:.2f} | {b['solve_s']:.2f} | {b['connect_s']:.2f} | {b['efficiency']:.0%}"
            if b
            else " | | | | "
        )
        lines.append(f"| {r['devices']} | {r['postures_per_s']:.3g} | {r['efficiency']:.0%} | {tail} |")
    text = "\n".join(lines)
    if jax.process_index() == 0:
        print(text)
        folder = Path(args.out)
        folder.mkdir(parents=True, exist_ok=True)
        stem = f"scaling_{dev.platform}"
        (folder / f"{stem}.md").write_text(text + "\n")
        (folder / f"{stem}.json").write_text(json.dumps(out, indent=2, default=float))
        plot(out, folder / f"{stem}.png")
    return out


if __name__ == "__main__":
    main()
