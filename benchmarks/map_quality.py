"""Map quality of every map of ``roadmap.MAPS``: are task-space neighbours posture neighbours?

Grows each map at a preset of :meth:`roadmap.GrowSettings.preset` (``cpu``:
what ``trm build`` uses on a CPU; ``gpu``: the paper's population of 300),
joins its nodes to their task-space neighbours, and measures it with
:func:`roadmap.map_quality` (smoothness index, neighbours' joint distance
against random pairs', the largest motor step between neighbours, the graph's
local edges, the free motors' distance from home) and one plan across it
(:func:`roadmap.plan_quality`: nodes passed, the largest motor step between
waypoints, the task-space path over the straight line), with the build times.

Prints a Markdown table and writes
``benchmarks/results/map_quality_<preset>_<platform>.{md,json}``.

    python benchmarks/map_quality.py                         # every map, cpu preset, 100 nodes
    python benchmarks/map_quality.py --preset gpu --nodes 1000 --problems 64
    python benchmarks/map_quality.py --maps reach,bimanual --nodes 60
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import jax
from _host import host_info  # benchmarks/ is the script's folder

from ngik_jax.errors import PlanningError
from roadmap import MAPS, Grower, GrowSettings, Planner, far_nodes, map_quality, plan_quality


def plan_across(grower: Grower, rm, name: str) -> dict:
    """Plan from the node nearest to home (joint space) to the farthest node of its component (task space)."""
    try:
        a, far = far_nodes(rm, name, grower.spec.robot.home, count=1)
    except PlanningError as e:
        return dict(ok=False, error=str(e))
    Q, b = rm.postures, int(far[0])
    checker = grower.checker
    _, key = checker.for_world(grower.world)
    t0 = time.perf_counter()
    try:
        plan = Planner(rm, checker, velocity_limits=grower.spec.robot.velocity_limits).plan(Q[a], int(b), world_key=key)
    except PlanningError as e:
        return dict(ok=False, error=str(e))
    points = grower.task_points(plan.path)
    q = plan_quality(plan, points)
    return dict(
        ok=True,
        time_s=time.perf_counter() - t0,
        nodes=q.nodes,
        max_motor_step_deg=q.max_motor_step_deg,
        path_ratio=q.path_ratio,
        joint_length=q.joint_length,
    )


def measure(name: str, args) -> dict:
    spec = MAPS[name]()
    overrides = dict(max_nodes=args.nodes, time_budget_s=args.time_budget)
    if args.problems:
        overrides["problems_per_round"] = args.problems
    settings = GrowSettings.preset(args.preset, **overrides)
    t0 = time.perf_counter()
    grower = Grower(spec, settings)
    rm, stats = grower.grow(seed=args.seed, progress=args.progress)
    build_s = time.perf_counter() - t0
    row = dict(map=name, task_dim=spec.task_dim, spacing=spec.spacing) | stats.row() | dict(build_s=build_s)
    if args.warm:
        _, w = grower.grow(seed=args.seed + 1)
        row["warm_build_s"], row["warm_nodes"] = w.wall_s, w.nodes
    if stats.nodes >= 3:
        row["quality"] = map_quality(rm, spec.name).to_json()
        row["plan"] = plan_across(grower, rm, spec.name)
    return row


def _fmt(v, spec=".2f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def table(rows: list[dict]) -> list[str]:
    lines = [
        "| map | nodes | coverage | smoothness index | affine index | joint nn / random (rad) | corr | max step (deg, median) | "
        "nn joined | long edges | free from rest (rad) | plan nodes | plan max step (deg) | plan path ratio | "
        "build (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        q, p = r.get("quality") or {}, r.get("plan") or {}
        lines.append(
            f"| {r['map']} | {r['nodes']} | {_fmt(r['coverage'])} | {_fmt(q.get('smoothness_index'))} | "
            f"{_fmt(q.get('affine_index'))} | "
            f"{_fmt(q.get('joint_nn'))} / {_fmt(q.get('joint_random'))} | {_fmt(q.get('correlation'))} | "
            f"{_fmt(q.get('max_motor_change_deg'), '.1f')} | {_fmt(q.get('nn_edge_share'))} | "
            f"{_fmt(q.get('long_edge_share'))} | {_fmt(q.get('free_from_rest'))} | {p.get('nodes', '-')} | "
            f"{_fmt(p.get('max_motor_step_deg'), '.1f')} | {_fmt(p.get('path_ratio'))} | {r['build_s']:.1f} |"
        )
    return lines


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", default=",".join(MAPS), help="comma-separated map names (default: all)")
    ap.add_argument("--preset", choices=("cpu", "gpu"), default="cpu")
    ap.add_argument("--nodes", type=int, default=100, help="node budget per map")
    ap.add_argument("--problems", type=int, default=None, help="solves per round (default: the preset's)")
    ap.add_argument("--time-budget", type=float, default=None, help="seconds per map")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--warm", action="store_true", help="grow each map again (seed + 1), compiled, and time it")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # compiles kept across runs (import ngik_jax leaves the cache off)
    names = [n.strip() for n in args.maps.split(",") if n.strip()]
    unknown = [n for n in names if n not in MAPS]
    if unknown:
        ap.error(f"unknown map(s) {unknown}; known: {list(MAPS)}")
    rows = []
    for name in names:
        rows.append(measure(name, args))
        print("\n".join(table(rows[-1:])[2:]), flush=True)
    dev = jax.devices()[0]
    out = dict(
        device=str(dev.device_kind),
        platform=dev.platform,
        host=platform.node(),
        **host_info(),
        settings={k: v for k, v in vars(args).items() if k not in ("out", "progress")},
        grow_settings=GrowSettings.preset(args.preset).__dict__,
        maps=rows,
    )
    text = "\n".join(
        [
            f"device: {out['device']} ({out['platform']}; {out['cpu']}, jax {out['jax_version']}), preset {args.preset}, up to {args.nodes} nodes a map",
            "",
        ]
        + table(rows)
    )
    print(text)
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"map_quality_{args.preset}_{dev.platform}"
    (folder / f"{stem}.md").write_text(text + "\n")
    (folder / f"{stem}.json").write_text(json.dumps(out, indent=2, default=float))
    return out


if __name__ == "__main__":
    main()
