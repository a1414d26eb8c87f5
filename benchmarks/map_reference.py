"""How smooth can each map be? A gradient continuation reference for ``map_quality``.

The issue's bar for a smooth map was what a user would write by hand:
damped least-squares IK over the map's task points, each point warm-started
from a solved neighbour (on the reach map, without collisions, orientation
or gaze: smoothness index 1.28, correlation 0.77). This benchmark writes that
reference for every map of ``roadmap.MAPS`` with the map's own cost, at the
task points of a map grown at a ``GrowSettings`` preset, and measures both
with ``roadmap.map_quality`` on the same points (an index depends on the
points' layout as much as on the postures: see ``affine_index``):

- the node nearest the task point of the map's start posture is solved from
  the start posture; then, breadth first, every node within 1.5 spacings of
  a solved one from that one's posture;
- each solve: L-BFGS-B (scipy, exact gradients from JAX, the joint limits
  as bounds) on the cost's differentiable part plus a stiff task term
  ``W (|g(q) - t| / d)^2``, at most ``steps`` iterations, the nodes of a
  wave of the breadth-first order solved together;
- a node is kept when solved to within ``0.1 d`` with every hard term of the
  map's cost holding (no contact, no broken constraint); the grown map is
  measured on the kept nodes too.

The reference is converged local optimisation of the map's cost along the
task: no population, no smoothness term, no sampling noise. Where the grown
map is as smooth as it, a missed target is the task's (the joint motion its
coupled constraints need), not the grower's.

    python benchmarks/map_reference.py                     # every map, cpu preset, 100 nodes
    python benchmarks/map_reference.py --maps box_head,reach --steps 400

Prints a Markdown table and writes ``benchmarks/results/map_reference_<platform>.{md,json}``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize
from scipy.spatial import cKDTree

from ngik_jax.geometry.kinematics import forward
from ngik_jax.world import default_world
from roadmap import MAPS, Grower, GrowSettings, Roadmap, map_quality

TASK_WEIGHT = 1e3  # the task term: 0.03 d off costs as much as one arm joint 1 rad off home, roughly
KEEP_ERROR = 0.1  # keep a point solved to within this many spacings
BATCH = 8  # points solved together (a wave is split into batches of this size)


def make_solve(spec, steps: int, batch: int):
    """A batched solve ``(Q0 (B, n), T (B, m)) -> (Q (B, n), task error (B,) in spacings, feasible (B,))``.

    scipy's L-BFGS-B (bounds: the joint limits) on the sum of the B
    independent objectives (the stacked postures: the problems are separable),
    with their exact gradients from one jitted, vmapped JAX function.
    """
    robot, cost = spec.robot, spec.cost
    part = cost.differentiable_part()
    params, weights = cost.params, cost.weights
    world = default_world(robot) if spec.world is None else spec.world
    n = robot.n_motors
    d = float(spec.spacing)

    def objective(q, t):
        poses = forward(robot, q, world, contacts=cost.needs_contacts)
        err = spec.task(poses, q, world) - t
        return part.evaluate(poses, q, world, params, weights).total + TASK_WEIGHT * jnp.sum(err**2) / d**2

    value_and_grad = jax.jit(jax.vmap(jax.value_and_grad(objective)))

    @jax.jit
    @jax.vmap
    def check(q, t):
        poses = forward(robot, q, world, contacts=True)
        err = jnp.linalg.norm(spec.task(poses, q, world) - t) / d
        return err, cost.evaluate(poses, q, world, params, weights).feasible

    bounds = list(zip(np.tile(robot.lower, batch), np.tile(robot.upper, batch), strict=True))

    def solve(Q0, T):
        k = len(Q0)
        pad = lambda a: np.concatenate([a, np.repeat(a[-1:], batch - k, 0)]).astype(np.float32)
        Q0, T = pad(Q0), pad(T)
        Tj = jnp.asarray(T)
        live = (np.arange(batch) < k).astype(np.float64)[:, None]

        def fun(x):
            v, g = value_and_grad(jnp.asarray(x.reshape(batch, n), jnp.float32), Tj)
            return float(np.sum(np.asarray(v, np.float64) * live[:, 0])), (np.asarray(g, np.float64) * live).ravel()

        res = scipy.optimize.minimize(
            fun,
            Q0.ravel().astype(np.float64),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options=dict(maxiter=steps, maxcor=20, ftol=1e-15, gtol=1e-9),
        )
        Q = np.clip(res.x.reshape(batch, n), robot.lower, robot.upper).astype(np.float32)
        err, feas = check(jnp.asarray(Q), Tj)
        return Q[:k], np.asarray(err)[:k], np.asarray(feas)[:k]

    return solve


def continuation(spec, T: np.ndarray, solve) -> tuple[np.ndarray, np.ndarray, dict]:
    """Solve every task point of ``T`` (N, m) by continuation: postures (N, n), kept (N,), counts.

    The point nearest the task point of the map's start posture is solved from
    the start posture; then, breadth first, every point within 1.5 spacings of
    a kept one from that one's posture. A point is kept when solved to within
    :data:`KEEP_ERROR` spacings with every hard term of the map's cost holding;
    points never reached (cut off by unreachable ones) are not kept.
    """
    d = float(spec.spacing)
    world = default_world(spec.robot) if spec.world is None else spec.world
    start = np.asarray(spec.start, np.float32)
    t_start = np.asarray(spec.task(forward(spec.robot, jnp.asarray(start), world), jnp.asarray(start), world))
    first = int(np.argmin(np.linalg.norm(T - t_start, axis=1)))
    near = cKDTree(T).query_ball_point(T, r=1.5 * d)
    Q = np.full((len(T), len(start)), np.nan, np.float32)
    ok = np.zeros(len(T), bool)
    parent, wave, missed, infeasible = {first: None}, [first], 0, 0
    while wave:
        Q0 = np.stack([start if parent[i] is None else Q[parent[i]] for i in wave])
        parts = [solve(Q0[s : s + BATCH], T[wave][s : s + BATCH]) for s in range(0, len(wave), BATCH)]
        q, err, feas = (np.concatenate(a) for a in zip(*parts, strict=True))
        nxt = []
        for k, i in enumerate(wave):
            Q[i] = q[k]
            ok[i] = bool(err[k] < KEEP_ERROR and feas[k])
            missed += int(err[k] >= KEEP_ERROR)
            infeasible += int(err[k] < KEEP_ERROR and not feas[k])
            if ok[i]:
                for j in near[i]:
                    if j not in parent:
                        parent[j] = i
                        nxt.append(j)
        wave = nxt
    counts = dict(
        points=len(T), kept=int(ok.sum()), missed=missed, infeasible=infeasible, unreached=len(T) - len(parent)
    )
    return Q.astype(np.float64), ok, counts


def quality(spec, Q: np.ndarray, T: np.ndarray) -> dict:
    """``map_quality`` of postures ``Q`` at task points ``T`` as a map of ``spec``'s."""
    rm = Roadmap(list(spec.robot.motor_names))
    rm.add_map(spec.name, task_dim=spec.task_dim, spacing=float(spec.spacing), **_map_meta(spec))
    rm.add_nodes(Q, T, np.zeros(len(Q)))
    return map_quality(rm, spec.name).to_json()


def measure(name: str, args) -> dict:
    """The grown map's figures and the reference's at the map's own node task points."""
    spec = MAPS[name]()
    solve = make_solve(spec, args.steps, BATCH)
    t0 = time.perf_counter()
    rm, _ = Grower(spec, GrowSettings.preset(args.preset, max_nodes=args.nodes)).grow(seed=args.seed)
    grow_s = time.perf_counter() - t0
    T, Qg = rm.tasks[name], rm.postures[rm.nodes_in_map(name)]
    t0 = time.perf_counter()
    Q, ok, counts = continuation(spec, T, solve)
    row = dict(map=name, **counts, seconds=time.perf_counter() - t0, grow_s=grow_s)
    row["grown"] = quality(spec, Qg[ok], T[ok])  # the same points as the reference's
    row["reference"] = quality(spec, Q[ok], T[ok])
    return row


def _map_meta(spec) -> dict:
    desc = spec.describe()
    return dict(free_motors=desc["free_motors"], rest=desc["rest"], task=desc["task"])


def _q(which: str, key: str, spec: str = ".2f"):
    return lambda r: format(r[which][key], spec) if which in r and r[which][key] is not None else "-"


COLUMNS = [
    ("map", lambda r: r["map"]),
    ("points kept", lambda r: f"{r['kept']} of {r['points']}"),
    ("grown: index", _q("grown", "smoothness_index")),
    ("grown: corr", _q("grown", "correlation")),
    ("grown: joint nn (rad)", _q("grown", "joint_nn")),
    ("reference: index", _q("reference", "smoothness_index")),
    ("reference: corr", _q("reference", "correlation")),
    ("reference: joint nn (rad)", _q("reference", "joint_nn")),
    ("reference: max step (deg)", _q("reference", "max_motor_change_deg", ".1f")),
    ("affine index", _q("grown", "affine_index")),
    ("time (s)", lambda r: f"{r['seconds']:.0f}"),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", default=",".join(MAPS), help="comma-separated map names")
    ap.add_argument("--steps", type=int, default=300, help="L-BFGS iterations per point")
    ap.add_argument("--preset", choices=("cpu", "gpu"), default="cpu", help="the grown maps' GrowSettings preset")
    ap.add_argument("--nodes", type=int, default=100, help="node budget of the grown maps")
    ap.add_argument("--seed", type=int, default=0, help="seed of the grown maps and of the lattice jitter")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args()
    from _host import host_info  # benchmarks/ is the script's folder

    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # the grown maps' compiles kept across runs
    rows = []
    for name in args.maps.split(","):
        rows.append(measure(name, args))
        print(" | ".join(str(f(rows[-1])) for _, f in COLUMNS), flush=True)
    table = ["| " + " | ".join(c for c, _ in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    table += ["| " + " | ".join(str(f(r)) for _, f in COLUMNS) + " |" for r in rows]
    md = "\n".join(table)
    print(md)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plat = jax.devices()[0].platform
    meta = dict(
        command=f"python benchmarks/map_reference.py --steps {args.steps} --preset {args.preset} --nodes {args.nodes} --seed {args.seed}",
        **host_info(),
        platform=plat,
        steps=args.steps,
    )
    (out / f"map_reference_{plat}.json").write_text(json.dumps(dict(meta=meta, rows=rows), indent=1))
    head = f"Device: {plat} ({meta['cpu']}, jax {meta['jax_version']}), maps grown at the {args.preset} preset (up to {args.nodes} nodes), {args.steps} L-BFGS-B iterations a node; `{meta['command']}`"
    (out / f"map_reference_{plat}.md").write_text(head + "\n\n" + md + "\n")


if __name__ == "__main__":
    main()
