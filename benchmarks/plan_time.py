"""A* query time on a large roadmap with online edge checks, in a world that changed.

Builds a synthetic iCub roadmap of ``--nodes`` postures: a 3-D family of
left-arm and torso postures around home (``q = home + A z``, z uniform in a
cube), connected to their ``--k`` nearest neighbours with every edge checked
by the device-side :class:`~roadmap.checker.EdgeChecker` in the default world
(what a grower leaves behind). Then the scene's obstacle block is moved into
the arm's workspace and ``--queries`` random node-to-node queries are planned
in that new world: lazy A* assumes unchecked edges free, checks the edges of
each candidate path in one batched device call, and replans around blocked
ones. Reported per query: wall time (cold: the edges of a new world checked on
the way; warm: the same query again, answered from the world's edge cache),
A* runs, edges checked and blocked. Start and goal are drawn from the map's
largest connected component.

Prints a Markdown table and writes ``benchmarks/results/plan_time_<platform>.json``.

    python benchmarks/plan_time.py --nodes 10000 --queries 30
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import networkx as nx
import numpy as np
from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

import ngik_jax as nj
from roadmap.checker import EdgeChecker
from roadmap.graph import Roadmap
from roadmap.planner import Planner

ARM = ["torso_yaw", "torso_pitch", "l_shoulder_pitch", "l_shoulder_roll", "l_shoulder_yaw", "l_elbow"]


def synthetic_map(robot, n: int, k: int, checker: EdgeChecker, seed: int) -> tuple[Roadmap, dict]:
    rng = np.random.default_rng(seed)
    idx = [robot.motor(m) for m in ARM]
    A = np.zeros((robot.n_motors, 3))
    A[idx] = rng.normal(size=(len(idx), 3))
    A /= np.linalg.norm(A, axis=0, keepdims=True)
    z = np.zeros((0, 3))
    while len(z) < n:  # keep the collision-free samples (nodes are valid postures)
        zz = rng.uniform(-1, 1, (2 * n, 3))
        Qz = robot.clip(robot.home + 0.4 * zz @ A.T)
        z = np.vstack([z, zz[checker.check(Qz, Qz)]])
    z = z[:n]
    Q = robot.clip(robot.home + 0.4 * z @ A.T)
    rm = Roadmap(robot.motor_names)
    rm.add_map("synthetic", task_dim=3)
    rm.add_nodes(Q, z, np.zeros(n), map="synthetic")
    edge_ok, _ = checker.for_world()
    t = time.perf_counter()
    added = rm.connect_knn(k, edge_ok)
    return rm, dict(connect_s=time.perf_counter() - t, edges_added=int(added))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=10_000)
    ap.add_argument("--k", type=int, default=8, help="nearest neighbours per node")
    ap.add_argument("--queries", type=int, default=30)
    ap.add_argument("--blocked", type=float, default=0.25, help="fraction of nodes the moved obstacle should block")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # compiles kept across runs (import ngik_jax leaves the cache off)
    robot = nj.robots.icub("obstacle")
    checker = EdgeChecker(robot)
    rm, build = synthetic_map(robot, args.nodes, args.k, checker, args.seed)
    # move the obstacle from its place towards the arm until it blocks about a quarter of the nodes
    Q = rm.postures
    sample = Q[np.random.default_rng(args.seed).choice(len(Q), min(len(Q), 2000), replace=False)]
    start, end = np.array([0.30, 0.27, 0.07]), np.array([0.22, 0.16, 0.08])
    best = None
    for f in np.linspace(0.0, 1.0, 11):
        w = nj.move(robot, nj.default_world(robot), "obstacle", pos=start + f * (end - start))
        blocked = 1.0 - float(np.mean(checker.check(sample, sample, w)))
        if best is None or abs(blocked - args.blocked) < abs(best[0] - args.blocked):
            best = (blocked, w, f)
    world = best[1]
    key = checker.register(world)
    planner = Planner(rm, checker, k_connect=8, velocity_limits=robot.velocity_limits)
    rng = np.random.default_rng(args.seed + 1)
    # compile the checker's buckets once (not a query's cost)
    checker(rm.postures[:2], rm.postures[1:3], key)
    rows = []

    comp = np.fromiter(max(nx.connected_components(rm.graph), key=len), np.int64)
    free = checker(Q[comp], Q[comp], key)  # nodes still valid once the obstacle moved
    build["largest_component"], build["nodes_blocked_by_obstacle"] = len(comp), int((~free).sum())
    build["obstacle_pos"] = np.asarray(world.mocap_pos[robot.mocap("obstacle")]).tolist()
    comp = comp[free]
    for _ in range(args.queries):  # between valid nodes the map connects (in the default world)
        a, b = rng.choice(comp, 2, replace=False)
        row = dict(start=int(a), goal=int(b))
        for label in ("cold", "warm"):
            t = time.perf_counter()
            try:
                plan = planner.plan(Q[a], int(b), world_key=key)
            except nj.PlanningError as e:
                row[label] = dict(ok=False, time_s=time.perf_counter() - t, error=str(e)[:80])
                continue
            s = plan.stats
            row[label] = dict(
                ok=True,
                time_s=time.perf_counter() - t,
                astar_calls=s.astar_calls,
                edges_checked=s.edges_checked,
                edges_blocked=s.edges_blocked,
                checker_s=s.checker_time_s,
                path_nodes=len(plan.nodes),
            )
        rows.append(row)
    ok = [r for r in rows if r["cold"]["ok"]]
    med = lambda key, f: float(np.median([r[key][f] for r in ok])) if ok else float("nan")
    summary = dict(
        nodes=len(rm),
        edges=rm.num_edges,
        solved=len(ok),
        queries=len(rows),
        cold_median_s=med("cold", "time_s"),
        cold_p90_s=float(np.percentile([r["cold"]["time_s"] for r in ok], 90)) if ok else float("nan"),
        warm_median_s=med("warm", "time_s"),
        checker_median_s=med("cold", "checker_s"),
        astar_calls_median=med("cold", "astar_calls"),
        edges_checked_median=med("cold", "edges_checked"),
        blocked_total=int(sum(r["cold"]["edges_blocked"] for r in ok)),
        **build,
    )
    dev = jax.devices()[0]
    out = dict(
        provenance=provenance(),
        device=str(dev.device_kind),
        platform=dev.platform,
        host=platform.node(),
        settings={k: v for k, v in vars(args).items() if k != "out"},
        summary=summary,
        queries=rows,
    )
    print(f"device: {out['device']} ({out['platform']})\n")
    print(
        "| nodes | edges | queries solved | cold median (ms) | cold p90 (ms) | warm median (ms) | checker (ms) | A* runs | edges checked | blocked (all) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    s = summary
    print(
        f"| {s['nodes']} | {s['edges']} | {s['solved']}/{s['queries']} | {1e3 * s['cold_median_s']:.1f} | "
        f"{1e3 * s['cold_p90_s']:.1f} | {1e3 * s['warm_median_s']:.1f} | {1e3 * s['checker_median_s']:.1f} | "
        f"{s['astar_calls_median']:.0f} | {s['edges_checked_median']:.0f} | {s['blocked_total']} |"
    )
    print(
        f"\n(map connected in {build['connect_s']:.1f} s, every edge checked in the default world; the moved "
        f"obstacle blocks {build['nodes_blocked_by_obstacle']} of {build['largest_component']} nodes)"
    )
    Path(args.out).mkdir(parents=True, exist_ok=True)
    Path(args.out, f"plan_time_{dev.platform}.json").write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
