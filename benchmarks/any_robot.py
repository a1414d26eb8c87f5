"""Benchmark: robots no one here wrote, on the library's own fast path (issue 17).

Measures, in one run on the machine at hand:

* dm_control's ``humanoid_CMU.xml``, unedited (a free root joint held in
  place, 56 hinges in bodies of up to three, two ellipsoid hands), with the
  torso and the right arm as motors (21): its load time and what
  ``load_robot`` reports; full-cost postures/s (kinematics, every contact pair
  the motors can change, a four-term cost) at the given batch sizes; the
  first solve with the compile included, in a fresh process with JAX's
  persistent compilation cache off (``cold``); and a 60-node (x, z) reach map
  of the right hand, grown by a grower that has grown one map already (of
  another seed: ``warm``, nothing left to compile).
* dm_control's Kinova Jaco arm (``third_party/kinova/jaco_arm.xml``: mesh
  links, cylinder rings) against the same arm with every mesh replaced by a
  capsule fitted to its convex hull: full-cost postures/s of both, timed
  interleaved, and their ratio; and the largest difference between the mesh
  arm's distances and C MuJoCo's ``mj_geomDistance`` over random postures,
  where the geoms are apart.
* the iCub (table scene, batch 3000 by default): full-cost postures/s of this
  version and of another version's ``treefk`` and ``contacts`` modules (by
  default ``git show main:...``), timed interleaved, and their ratio.

Prints a Markdown table and writes ``any_robot_<platform>.json`` in ``--out``.

Usage::

    python benchmarks/any_robot.py
    python benchmarks/any_robot.py --batches 300,3000 --repeats 10 --skip-map
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _p in (str(ROOT), str(ROOT / "benchmarks")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from _host import host_info  # noqa: E402  (benchmarks/ is on the path from here)

CMU_TORSO = [
    "lowerbackrz",
    "lowerbackry",
    "lowerbackrx",
    "upperbackrz",
    "upperbackry",
    "upperbackrx",
    "thoraxrz",
    "thoraxry",
    "thoraxrx",
]
CMU_RIGHT_ARM = [
    "rclaviclerz",
    "rclaviclery",
    "rhumerusrz",
    "rhumerusry",
    "rhumerusrx",
    "rradiusrx",
    "rwristry",
    "rhandrz",
    "rhandrx",
    "rfingersrx",
    "rthumbrz",
    "rthumbrx",
]
CMU_TARGET = (-0.25, -0.3, 1.25)
"""A point the right hand reaches (m, world)."""
CMU_MAP_BOX = ((-0.45, 1.05), (0.05, 1.55))
"""The reach map's (x, z) box (m): the right hand's middle half over random postures."""


def dm_control_path(*parts: str) -> str:
    import dm_control

    return os.path.join(os.path.dirname(dm_control.__file__), *parts)


def cmu_humanoid(**kw):
    """The CMU humanoid, torso and right arm as motors; ``kw`` go to ``load_robot``."""
    import ngik_jax as nj

    return nj.load_robot(dm_control_path("suite", "humanoid_CMU.xml"), motors=CMU_TORSO + CMU_RIGHT_ARM, **kw)


def cmu_cost(robot):
    import ngik_jax as nj

    return nj.compose(
        home=nj.costs.home_posture(robot),
        collision=nj.costs.collision(robot, weight=10.0),
        reach=nj.costs.position(robot, "rhand", CMU_TARGET, weight=1e3),
        palm_down=nj.costs.orientation(robot, "rhand", axis=(0, 1, 0), target=(0, 0, -1)),
    )


def jaco_arms():
    """The Jaco arm with its meshes, and with each mesh replaced by a capsule fitted to its hull."""
    import ngik_jax as nj
    from ngik_jax.geometry import convex

    path = dm_control_path("third_party", "kinova", "jaco_arm.xml")
    mesh_arm = nj.load_robot(path, name="jaco (meshes)")
    m = mesh_arm.mj_model
    spec = mujoco.MjSpec.from_file(path)
    for g in range(m.ngeom):
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        V = convex.hull_vertices(m, g)  # geom frame
        centre = V.mean(0)
        _, _, vt = np.linalg.svd(V - centre)
        axis = vt[0]
        t = (V - centre) @ axis
        radial = np.linalg.norm((V - centre) - np.outer(t, axis), axis=1)
        r = float(radial.max())
        mid = 0.5 * (t.max() + t.min())
        half = max(0.5 * (t.max() - t.min()) - r, 1e-3)
        R_geom = np.zeros(9)
        mujoco.mju_quat2Mat(R_geom, m.geom_quat[g])
        R_geom = R_geom.reshape(3, 3)
        c_body = m.geom_pos[g] + R_geom @ (centre + mid * axis)
        a_body = R_geom @ axis
        quat = np.zeros(4)
        mujoco.mju_quatZ2Vec(quat, a_body)
        sg = spec.geom(m.geom(g).name)
        sg.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        sg.meshname = ""
        sg.size = [r, half, 0.0]
        sg.pos = c_body
        sg.quat = quat
    capsule_arm = nj.load_robot(spec.compile(), name="jaco (capsules)")
    return mesh_arm, capsule_arm


def jaco_cost(robot):
    import ngik_jax as nj

    return nj.compose(
        home=nj.costs.home_posture(robot),
        collision=nj.costs.collision(robot, weight=10.0),
        reach=nj.costs.position(robot, "wristsite", (0.3, 0.2, 0.4), weight=1e3),
        down=nj.costs.orientation(robot, "wristsite", axis=(0, 0, 1), target=(0, 0, -1)),
    )


def cost_function(robot, cost, forward=None):
    """``jit(vmap(q -> total cost))``, as a solver evaluates it.

    ``forward(q, world) -> Poses``: default :func:`ngik_jax.forward` with the
    cost's contact range (what ``Solver`` passes: the broad phase culls pairs
    beyond it when the robot's is on).
    """
    import jax

    import ngik_jax as nj

    world = nj.default_world(robot)
    reach = cost.contact_range()
    fk = (lambda q, w: nj.forward(robot, q, w, contact_range=reach)) if forward is None else forward
    return jax.jit(jax.vmap(lambda q: cost.evaluate(fk(q, world), q, world).total))


def compile_for(fn, robot, batch: int, seed: int = 0):
    import jax
    import jax.numpy as jnp

    Q = jnp.asarray(robot.random_postures(np.random.default_rng(seed), batch), jnp.float32)
    t = time.perf_counter()
    compiled = fn.lower(Q).compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(compiled(Q))
    return compiled, Q, compile_s


# ------------------------------------------------------------------ sections
def bench_cmu(batches, repeats: int) -> dict:
    from throughput import time_compiled

    t = time.perf_counter()
    robot = cmu_humanoid()
    out = dict(
        load_s=time.perf_counter() - t,
        summary=robot.summary(),
        n_motors=robot.n_motors,
        npair=robot.npair,
        dropped=len(robot.dropped_pairs.geom1),
        rates={},
    )
    fn = cost_function(robot, cmu_cost(robot))
    for b in batches:
        r = time_compiled({"full cost": compile_for(fn, robot, b)}, b, repeats)["full cost"]
        out["rates"][str(b)] = r
        print(
            f"humanoid_CMU full cost, batch {b}: {r['rate']:.4g} postures/s (compile {r['compile_s']:.1f} s)",
            flush=True,
        )
    return out


_COLD_SOLVE = textwrap.dedent("""
    import sys, time
    t0 = time.perf_counter()
    sys.path.insert(0, {root!r})
    import jax
    import ngik_jax as nj
    jax.config.update("jax_enable_compilation_cache", False)
    sys.path.insert(0, {bench!r})
    from any_robot import cmu_humanoid, cmu_cost
    robot = cmu_humanoid()
    t1 = time.perf_counter()
    solver = nj.Solver(robot, cmu_cost(robot), popsize=48, max_evals=600)
    res = solver.solve(seed=0)
    t2 = time.perf_counter()
    print("RESULT", t1 - t0, t2 - t1, float(res.cost), float(res.terms["reach"]), float(res.terms["collision"]))
""")


def bench_cold_solve() -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", _COLD_SOLVE.format(root=str(ROOT), bench=str(ROOT / "benchmarks"))],
        capture_output=True,
        text=True,
        cwd=str(ROOT),
        timeout=900,
    )
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT")]
    if not line:
        raise RuntimeError(f"cold solve failed: {proc.stderr[-2000:]}")
    load, solve, cost, reach, coll = map(float, line[0].split()[1:])
    print(
        f"humanoid_CMU cold: import + load {load:.1f} s, first solve (compile included) {solve:.1f} s, cost {cost:.3f}",
        flush=True,
    )
    return dict(import_load_s=load, first_solve_s=solve, cost=cost, reach_term=reach, collision_term=coll)


def bench_map(nodes: int = 60) -> dict:
    import ngik_jax as nj
    import roadmap
    from roadmap.grower import Grower
    from roadmap.settings import GrowSettings

    robot = cmu_humanoid()
    cost = nj.compose(home=nj.costs.home_posture(robot, weight=20.0), collision=nj.costs.collision(robot))
    task = nj.tasks.position(robot, "rhand", mask=(1, 0, 1))
    spec = roadmap.MapSpec("rhand_xz", robot, cost, task, CMU_MAP_BOX[0], CMU_MAP_BOX[1], 0.06)
    # the CPU preset: budgets that fit the Newton polish (640 evaluations no longer do)
    settings = GrowSettings.preset("cpu", max_nodes=nodes, connect_k=6)
    # One grower for both maps: ``roadmap.grow`` makes a new one (a new solver,
    # new jitted functions) at every call, and with JAX's persistent cache off
    # each call compiles again. The warm-up is a whole map of another seed, so
    # that the edge checker compiles too (a map of one round has one node and
    # no edges to check).
    grower = Grower(spec, settings)
    t = time.perf_counter()
    grower.grow(seed=1)  # compiles
    warm_up = time.perf_counter() - t
    t = time.perf_counter()
    rm, stats = grower.grow(seed=0)
    grow_s = time.perf_counter() - t
    print(
        f"humanoid_CMU (x, z) map: {stats.nodes} nodes, {rm.num_edges} edges, coverage "
        f"{stats.coverage:.0%} in {grow_s:.1f} s warm (solves {stats.solve_s:.1f} s, {stats.solves} of them, "
        f"{stats.evals} evaluations; edges {stats.connect_s:.1f} s); the first map, compile included, "
        f"{warm_up:.1f} s",
        flush=True,
    )
    return stats.row() | dict(edges=int(rm.num_edges), grow_s=grow_s, warm_up_s=warm_up)


def bench_mesh(batches, repeats: int, n_check: int = 64) -> dict:
    import jax.numpy as jnp
    from throughput import time_compiled

    import ngik_jax as nj

    mesh_arm, capsule_arm = jaco_arms()
    out = dict(summary_mesh=mesh_arm.summary(), summary_capsules=capsule_arm.summary(), rates={})
    fns = {
        "meshes": (cost_function(mesh_arm, jaco_cost(mesh_arm)), mesh_arm),
        "capsules": (cost_function(capsule_arm, jaco_cost(capsule_arm)), capsule_arm),
    }
    for b in batches:
        comp = {name: compile_for(fn, robot, b) for name, (fn, robot) in fns.items()}
        rows = time_compiled(comp, b, repeats)
        out["rates"][str(b)] = rows
        ratio = rows["meshes"]["rate"] / rows["capsules"]["rate"]
        print(
            f"jaco full cost, batch {b}: meshes {rows['meshes']['rate']:.4g}/s, capsules "
            f"{rows['capsules']['rate']:.4g}/s, ratio {ratio:.3f}",
            flush=True,
        )
    # accuracy of the mesh arm's distances. The Jaco model turns MuJoCo's native
    # convex collision off (mjDSBL_NATIVECCD, in common.xml): mj_geomDistance then
    # answers from the older MPR code, centimetres off for separated meshes; the
    # oracle is MuJoCo's native GJK distance (on a copy of the model).
    m = mujoco.MjModel.from_xml_path(dm_control_path("third_party", "kinova", "jaco_arm.xml"))
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_NATIVECCD)
    d = mujoco.MjData(m)
    Q = mesh_arm.random_postures(np.random.default_rng(1), n_check)
    P = nj.make_forward(mesh_arm)(jnp.asarray(Q, jnp.float32), nj.default_world(mesh_arm))
    errs, sign = [], 0
    for i, q in enumerate(Q):
        d.qpos[:] = mesh_arm.qpos(q)
        mujoco.mj_kinematics(m, d)
        ref = np.minimum(
            [mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a, b in zip(mesh_arm.pairs.geom1, mesh_arm.pairs.geom2)],
            1.0,
        )
        ours = np.asarray(P.contact_dist[i])
        errs += list(np.abs(ours - ref)[ref >= 0])
        sign += int(np.sum((ours < 0) != (ref < 0)))
    out["accuracy"] = dict(
        postures=n_check, separated=len(errs), max_abs_err_m=float(np.max(errs)), sign_disagreements=sign
    )
    print(
        f"jaco mesh distances vs mj_geomDistance: max error {np.max(errs) * 1e3:.4f} mm over {len(errs)} "
        f"separated pairs, {sign} sign disagreements",
        flush=True,
    )
    return out


def _module_from(git_ref: str, rel: str, name: str):
    text = subprocess.run(
        ["git", "show", f"{git_ref}:{rel}"], capture_output=True, text=True, check=True, cwd=str(ROOT)
    ).stdout
    path = Path(tempfile.mkdtemp()) / f"{name}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def bench_icub(batch: int, repeats: int, baseline: str) -> dict:
    from throughput import full_cost, module_forward, time_compiled

    from ngik_jax.robots import icub

    robot = icub("table")
    fn = cost_function(robot, full_cost(robot))
    comp = {"this version": compile_for(fn, robot, batch)}
    old_tree = _module_from(baseline, "ngik_jax/treefk.py", "baseline_treefk")
    old_contacts = _module_from(baseline, "ngik_jax/contacts.py", "baseline_contacts")
    # the other version's kinematics and contacts, through their public functions (nothing patched)
    tree = old_tree.build(robot.mj_model, robot.coupling.A, robot.coupling.b)
    table = old_contacts.build_pair_table(robot.mj_model, robot.pairs.geom1, robot.pairs.geom2)
    old_forward = module_forward(robot, old_tree, old_contacts, tree, table, fused=True)
    comp[f"{baseline}"] = compile_for(cost_function(robot, full_cost(robot), old_forward), robot, batch)
    # compiled once more after the baseline: a difference between the two copies
    # of this version is the noise (or an order effect) of the machine
    comp["this version (again)"] = compile_for(fn, robot, batch)
    rows = time_compiled(comp, batch, repeats)
    ratio = rows["this version"]["rate"] / rows[baseline]["rate"]
    print(
        f"iCub full cost, batch {batch}: this version compiled again {rows['this version (again)']['rate']:.4g}/s",
        flush=True,
    )
    print(
        f"iCub full cost, batch {batch}: this version {rows['this version']['rate']:.4g}/s, {baseline} "
        f"{rows[baseline]['rate']:.4g}/s, ratio {ratio:.3f}",
        flush=True,
    )
    return dict(batch=batch, rates=rows, ratio=ratio, baseline=baseline, npair=robot.npair)


def markdown(res: dict) -> str:
    lines = [f"Any robot on the fast path ({res['device']}, {res['cpu_count']} CPU cores)", ""]
    if "cmu" in res:
        c = res["cmu"]
        lines += [
            "humanoid_CMU.xml (unedited), torso + right arm as motors "
            f"({c['n_motors']} motors, {c['npair']} pairs, {c['dropped']} dropped):",
            "",
            "| measure | value | target |",
            "|---|---|---|",
        ]
        for b, r in c["rates"].items():
            lines.append(f"| full-cost postures/s, batch {b} | {r['rate']:.3g} | {'>= 30 000' if b == '300' else ''} |")
        if "cold" in res:
            lines.append(f"| first solve, compile included, cold (s) | {res['cold']['first_solve_s']:.1f} | <= 30 |")
        if "map" in res:
            mp = res["map"]
            lines.append(f"| {mp['nodes']}-node (x, z) reach map, warm (s) | {mp['grow_s']:.1f} | <= 30 |")
        lines.append("")
    if "mesh" in res:
        mm = res["mesh"]
        lines += [
            "Kinova Jaco (dm_control): meshes against the same arm with capsules:",
            "",
            "| batch | meshes /s | capsules /s | ratio (target >= 0.33) |",
            "|---|---|---|---|",
        ]
        for b, rows in mm["rates"].items():
            lines.append(
                f"| {b} | {rows['meshes']['rate']:.3g} | {rows['capsules']['rate']:.3g} | "
                f"{rows['meshes']['rate'] / rows['capsules']['rate']:.3f} |"
            )
        a = mm["accuracy"]
        lines += [
            "",
            f"Mesh distances vs mj_geomDistance: max {a['max_abs_err_m'] * 1e3:.4f} mm over "
            f"{a['separated']} separated pairs (target <= 1 mm), {a['sign_disagreements']} sign "
            "disagreements.",
            "",
        ]
    if "icub" in res:
        i = res["icub"]
        lines += [
            f"iCub table scene, full cost, batch {i['batch']}: this version "
            f"{i['rates']['this version']['rate']:.3g}/s, {i['baseline']} "
            f"{i['rates'][i['baseline']]['rate']:.3g}/s (ratio {i['ratio']:.3f})."
        ]
    return "\n".join(lines)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batches", default="300,3000", help="batch sizes (default 300,3000)")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--icub-batch", type=int, default=3000)
    parser.add_argument("--baseline", default="main", help="git revision of the iCub baseline (default main)")
    for part in ("cmu", "cold", "map", "mesh", "icub"):
        parser.add_argument(f"--skip-{part}", action="store_true")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    import ngik_jax  # noqa: F401

    jax.config.update("jax_enable_compilation_cache", False)
    batches = [int(b) for b in args.batches.split(",")]
    device = jax.devices()[0]
    res = dict(
        device=f"{device.platform}: {getattr(device, 'device_kind', '')}",
        **host_info(),
        mujoco_version=mujoco.__version__,
        batches=batches,
        repeats=args.repeats,
    )
    if not args.skip_cmu:
        res["cmu"] = bench_cmu(batches, args.repeats)
    if not args.skip_cold:
        res["cold"] = bench_cold_solve()
    if not args.skip_map:
        res["map"] = bench_map()
    if not args.skip_mesh:
        res["mesh"] = bench_mesh(batches, args.repeats)
    if not args.skip_icub:
        res["icub"] = bench_icub(args.icub_batch, args.repeats, args.baseline)
    res["load_avg_after"] = os.getloadavg()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"any_robot_{device.platform}.json"
    path.write_text(json.dumps(res, indent=2, default=str))
    print()
    print(markdown(res))
    print(f"\nwrote {path}")
    return res


if __name__ == "__main__":
    main()
