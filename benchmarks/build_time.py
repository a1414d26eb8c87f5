"""Build time of task-relevant maps: a 2-D and a 3-D left-hand reach map on the iCub.

For each map: nodes, coverage of the task-space box, rounds, wall time (the
first round includes compiling the solver), solve and connect time, and the
solver's throughput. Then one A* query on the largest map from the home
posture to a task-space goal, with online (lazy) edge checks through the
device-side :class:`~roadmap.checker.EdgeChecker` (first query: includes the
checker's compile for that call shape; second: warm).

Prints a Markdown table and writes ``benchmarks/results/build_time_<platform>.{md,json}``
and ``build_time_<platform>_reach2d.png`` (the 2-D map in task space).

    python benchmarks/build_time.py                          # small, CPU-sized
    python benchmarks/build_time.py --nodes2 400 --nodes3 1500 --spacing2 0.02 \\
        --spacing3 0.03 --problems 128 --popsize 300 --max-evals 3000   # GPU-sized
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np
from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

from roadmap import maps
from roadmap.grower import Grower
from roadmap.planner import Planner
from roadmap.settings import GrowSettings


def build(spec, args, max_nodes: int) -> tuple:
    settings = GrowSettings(
        problems_per_round=args.problems,
        popsize=args.popsize,
        max_evals=args.max_evals,
        patience_evals=args.max_evals // 2,
        max_nodes=max_nodes,
        max_rounds=args.rounds,
        patience_rounds=args.patience,
        time_budget_s=args.time_budget,
        connect_k=args.connect_k,
        target_coverage=args.coverage,
    )
    grower = Grower(spec, settings)
    rm, stats = grower.grow(seed=args.seed, progress=args.progress)
    warm = None
    if args.warm:  # the same build again with another seed: everything compiled, the steady-state time
        _, w = grower.grow(seed=args.seed + 1, progress=args.progress)
        warm = w.row()
    rest = [h["time_s"] for h in stats.history[1:]]
    row = dict(map=spec.name, task_dim=spec.task_dim, spacing=spec.spacing) | stats.row()
    row |= dict(
        round_s=float(np.median(rest)) if rest else float("nan"),
        evals_per_s=sum(h["evals"] for h in stats.history[1:]) / max(sum(rest), 1e-9),
        warm=warm,
        history=stats.history,
    )
    return grower, rm, row


def query(grower, rm, name: str) -> dict:
    """Two A* queries from home to far corners of the map, edges checked online."""
    checker = grower.checker
    _, key = checker.for_world(grower.world)
    planner = Planner(rm, checker, k_connect=8, velocity_limits=grower.spec.robot.velocity_limits)
    lo, hi = grower.spec.lower, grower.spec.upper
    out = {}
    for label, goal in (("first", hi), ("warm", lo + 0.25 * (hi - lo))):
        t = time.perf_counter()
        try:
            plan = planner.plan(grower.spec.robot.home, goal, map=name, world_key=key)
        except Exception as e:  # a disconnected small map: report it, keep the timings honest
            out[label] = dict(ok=False, error=f"{type(e).__name__}: {e}", time_s=time.perf_counter() - t)
            continue
        s = plan.stats
        out[label] = dict(
            ok=True,
            time_s=time.perf_counter() - t,
            nodes=len(plan.nodes),
            length_rad=plan.length,
            duration_s=plan.duration,
            astar_calls=s.astar_calls,
            edges_checked=s.edges_checked,
            edges_blocked=s.edges_blocked,
            checker_s=s.checker_time_s,
            goal_task_error=plan.goal_task_error,
            path_nodes=list(plan.nodes),
        )
    return out


def draw(rm, spec, path_nodes, file: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T = rm.tasks[spec.name]
    fig, ax = plt.subplots(figsize=(5.5, 6))
    for a, b in rm.edges:
        ax.plot(T[[a, b], 1], T[[a, b], 0], color="0.75", lw=0.6, zorder=1)
    ax.scatter(T[:, 1], T[:, 0], s=14, c=rm.costs, cmap="viridis", zorder=2, label="nodes (colour: cost h)")
    if path_nodes:
        P = T[list(path_nodes)]
        ax.plot(P[:, 1], P[:, 0], color="tab:red", lw=2, zorder=3, label="A* path")
    lo, hi = spec.lower, spec.upper
    ax.plot([lo[1], hi[1], hi[1], lo[1], lo[1]], [lo[0], lo[0], hi[0], hi[0], lo[0]], "k--", lw=0.8, label="bounds")
    ax.set_xlabel("left palm y (m, robot's left)")
    ax.set_ylabel("left palm x (m, forward)")
    ax.invert_xaxis()  # seen from above, robot at the bottom: its left on the left
    ax.set_aspect("equal")
    ax.set_title(f"{spec.name}: {len(rm)} nodes, {rm.num_edges} edges, d = {spec.spacing} m")
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(file, dpi=130)
    plt.close(fig)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes2", type=int, default=40, help="max nodes of the 2-D map")
    ap.add_argument("--nodes3", type=int, default=30, help="max nodes of the 3-D map (0: skip it)")
    ap.add_argument("--spacing2", type=float, default=0.05)
    ap.add_argument("--spacing3", type=float, default=0.06)
    ap.add_argument(
        "--bounds2",
        default=None,
        help="x0,y0,x1,y1: task-space box of the 2-D map (m; default the reach map's 0.14,-0.02,0.40,0.30)",
    )
    ap.add_argument("--problems", type=int, default=8, help="problems per round")
    ap.add_argument("--popsize", type=int, default=32)
    ap.add_argument("--max-evals", type=int, default=1500)
    ap.add_argument("--rounds", type=int, default=None, help="max rounds per map")
    ap.add_argument("--patience", type=int, default=5, help="stop after this many rounds without growth")
    ap.add_argument("--time-budget", type=float, default=None, help="seconds per map")
    ap.add_argument("--coverage", type=float, default=0.99, help="target coverage")
    ap.add_argument("--connect-k", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--progress", action="store_true")
    ap.add_argument(
        "--warm",
        action="store_true",
        help="build each map a second time (seed + 1) with everything compiled and report that wall time too",
    )
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # compiles kept across runs (import ngik_jax leaves the cache off)

    box = (
        {}
        if args.bounds2 is None
        else dict(zip(("lower", "upper"), np.reshape([float(v) for v in args.bounds2.split(",")], (2, 2))))
    )
    runs = [(maps.reach(dims=2, spacing=args.spacing2, name="reach2d", **box), args.nodes2)]
    if args.nodes3 > 0:
        runs.append((maps.reach(dims=3, spacing=args.spacing3, name="reach3d"), args.nodes3))
    rows, built = [], []
    for spec, n in runs:
        grower, rm, row = build(spec, args, n)
        rows.append(row)
        built.append((grower, rm))
    big = max(range(len(built)), key=lambda i: len(built[i][1]))
    grower, rm = built[big]
    q = query(grower, rm, grower.spec.name)

    dev = jax.devices()[0]
    out = dict(
        provenance=provenance(),
        device=str(dev.device_kind),
        platform=dev.platform,
        host=platform.node(),
        settings={k: v for k, v in vars(args).items() if k not in ("out", "progress")},
        maps=rows,
        query=dict(map=grower.spec.name, **q),
    )
    lines = [
        f"device: {out['device']} ({out['platform']})",
        "",
        "| map | m | d | nodes | edges | coverage | rounds | stop | wall (s) | first round (s) | "
        "median round (s) | connect (s) | evals/s | success |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['map']} | {r['task_dim']} | {r['spacing']} | {r['nodes']} | {r['edges']} | "
            f"{r['coverage']:.2f} | {r['rounds']} | {r['stop']} | {r['wall_s']:.1f} | "
            f"{r['first_round_s']:.1f} | {r['round_s']:.2f} | {r['connect_s']:.1f} | "
            f"{r['evals_per_s']:.3g} | {r['success_rate']:.2f} |"
        )
    if any(r["warm"] for r in rows):
        lines += [
            "",
            "Second build of each map (seed + 1), everything compiled:",
            "",
            "| map | nodes | edges | coverage | rounds | stop | wall (s) | solve (s) | connect (s) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            if w := r["warm"]:
                lines.append(
                    f"| {r['map']} | {w['nodes']} | {w['edges']} | {w['coverage']:.2f} | {w['rounds']} | "
                    f"{w['stop']} | {w['wall_s']:.2f} | {w['solve_s']:.2f} | {w['connect_s']:.2f} |"
                )
    lines += [
        "",
        f"A* on {grower.spec.name} ({len(rm)} nodes), home -> task-space goal, online edge checks:",
        "",
        "| query | ok | time (s) | checker (s) | A* runs | edges checked | blocked | path nodes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, r in q.items():
        if r["ok"]:
            lines.append(
                f"| {label} | yes | {r['time_s']:.2f} | {r['checker_s']:.2f} | {r['astar_calls']} | "
                f"{r['edges_checked']} | {r['edges_blocked']} | {r['nodes']} |"
            )
        else:
            lines.append(f"| {label} | no ({r['error'][:60]}) | {r['time_s']:.2f} | | | | | |")
    text = "\n".join(lines)
    print(text)
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"build_time_{dev.platform}"
    (folder / f"{stem}.md").write_text(text + "\n")
    (folder / f"{stem}.json").write_text(json.dumps(out, indent=2, default=float))
    g2, rm2 = built[0]
    path = q["first"].get("path_nodes") if big == 0 else None
    draw(rm2, g2.spec, path, folder / f"{stem}_reach2d.png")
    return out


if __name__ == "__main__":
    main()
