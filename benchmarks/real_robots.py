"""Benchmark: unedited real robot models from registry packages (issue 23, item 3).

For each model, in one run on the machine at hand:

* motors and contact pairs by geom types (``Robot.summary``'s count) and by
  the library's distance kind (``ngik_jax.contacts.pair_kind``);
* the library's full-cost postures/s at each batch size (JAX's default
  device): kinematics, every contact pair, and home posture + collision (hard,
  weight 10) + position (+ orientation where the end effector has a natural
  one), ``jit(vmap(cost.evaluate))`` as in ``any_robot.py``; when
  ``nj.load_robot`` takes ``broad_phase``, the robot is loaded both ways (or
  in each of ``--broad-phase``'s variants: ``on``, ``off``, or a policy
  ``all``/``meshes``/``none``) and each variant's cost is timed in a block of
  its own (interleaving them slowed the culled cost by 2 to 3 times beside
  the exact one), with the on/off ratio;
* C MuJoCo in the same run, postures/s: ``mj_forward``, and ``mj_kinematics``
  + ``mj_collision`` (MuJoCo's own pipeline, broad phase included, contacts
  within margin only), in a Python loop over precomputed ``qpos`` rows, on one
  thread, on a thread pool of one ``MjData`` per thread (all cores), and on a
  process pool of the same size; the library's ratio to each. A probe checks
  that the bindings release the GIL in these calls (a worker thread calling
  ``mj_forward`` beside a busy main thread, with a long switch interval);
* distance error against ``mujoco.mj_geomDistance`` (native convex collision
  turned on in the oracle's copy of the model): the largest absolute error
  (mm) and the sign disagreements over (posture, pair) samples of random
  postures whose true distance is within ``--margin`` (at least
  ``--near-samples`` of them), and over all pairs; and the fraction of
  samples whose true distance is under 2, 5 and 10 cm (how much a broad phase
  can cull);
* a batch of 64 reach problems (``Solver.solve_batch``, targets where the end
  effector is at random contact-free postures): wall time warm, median
  position error, fraction contact-free;
* a 50-node 2-D map (``roadmap.Grower``): the first build in the process
  (``cold``: compile included, JAX's persistent compilation cache off) and a
  second of another seed (``warm``), and its smoothness index
  (``roadmap.map_quality``).

Models: ``aloha`` (the ALOHA bimanual ViperX 300s of gym-aloha 0.1.5, vendored
unedited in ``models/third_party/aloha``: 16 joints, meshes), ``jaco``
(dm_control's Kinova Jaco: meshes and cylinders), ``quadruped``
(dm_control's quadruped as its ``walk`` task builds it, the four legs as
motors: capsules, spheres, cylinder eyes, an ellipsoid torso), ``icub`` (the
reference robot, table scene: capsules and boxes), ``cmu`` (dm_control's CMU
humanoid, torso and right arm: capsules and ellipsoids).

Prints a Markdown table per model and writes ``real_robots_<platform>.json``
in ``--out`` (host, git commit, command line, every figure).

Usage::

    python benchmarks/real_robots.py
    python benchmarks/real_robots.py --models aloha,jaco --batches 300 --repeats 1 --skip-map --skip-solve
    python benchmarks/real_robots.py --models aloha,jaco,icub --broad-phase all,meshes,off --skip-map --skip-solve
"""

from __future__ import annotations

import argparse
import copy
import inspect
import json
import multiprocessing as mp
import os
import shlex
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

os.environ.setdefault("NGIK_JAX_CACHE", "0")  # cold compiles mean cold: no persistent cache

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _p in (str(ROOT), str(ROOT / "benchmarks")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from _host import host_info  # noqa: E402  (benchmarks/ is on the path from here)
from any_robot import (  # noqa: E402
    CMU_MAP_BOX,
    CMU_TARGET,
    cmu_humanoid,
    compile_for,
    cost_function,
    dm_control_path,
)

ALOHA_XML = "third_party/aloha/bimanual_viperx_transfer_cube.xml"
QUADRUPED_LEGS = [
    f"{j}_{leg}"
    for leg in ("front_left", "front_right", "back_right", "back_left")
    for j in ("yaw", "pitch", "knee", "ankle")
]


# ------------------------------------------------------------------- models
def aloha(**kw):
    """The ALOHA bimanual robot, its 16 arm and finger joints as motors, home and hold its keyframe."""
    import ngik_jax as nj

    path = str(ROOT / "models" / ALOHA_XML)
    m = mujoco.MjModel.from_xml_path(path)
    motors = [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE]
    key = m.key_qpos[0]  # the only keyframe: unnamed; the zero posture is in collision
    home = key[[m.jnt_qposadr[m.joint(n).id] for n in motors]]
    return nj.load_robot(path, motors=motors, home=home, hold=key, name="aloha", **kw)


def jaco(**kw):
    import ngik_jax as nj

    return nj.load_robot(dm_control_path("third_party", "kinova", "jaco_arm.xml"), name="jaco", **kw)


def quadruped(**kw):
    import warnings

    import ngik_jax as nj

    with warnings.catch_warnings():  # dm_control.suite looks for a display when imported
        warnings.simplefilter("ignore")
        from dm_control.suite import common
        from dm_control.suite import quadruped as quad

    model = mujoco.MjModel.from_xml_string(quad.make_model(), common.ASSETS)
    return nj.load_robot(model, motors=QUADRUPED_LEGS, name="quadruped", **kw)


def icub(**kw):
    import ngik_jax as nj

    return nj.robots.icub("table", **kw)


@dataclass(frozen=True)
class Model:
    """A benchmark model: how to load it, its end effector, its reach targets and its map."""

    title: str
    load: Callable
    frame: str
    target: tuple
    orientation: tuple | None  # (axis in the frame, world target) or None
    map_mask: tuple  # which task coordinates the 2-D map spans
    map_lower: tuple
    map_upper: tuple
    map_spacing: float
    map_height: float | None = None  # the masked-out coordinate held there (m); None: free
    notes: list = field(default_factory=list)


MODELS = {
    "aloha": Model(
        "ALOHA bimanual ViperX 300s (gym-aloha 0.1.5, vendored unedited)",
        aloha,
        "vx300s_left/gripper_link",
        (-0.2, 0.5, 0.15),
        ((1, 0, 0), (0, 0, -1)),  # the gripper points down
        (1, 1, 0),  # the left gripper over the table in front of it, at a fixed height
        (-0.35, 0.3),
        (-0.05, 0.7),
        0.05,
        map_height=0.15,
    ),
    "jaco": Model(
        "Kinova Jaco (dm_control third_party/kinova/jaco_arm.xml)",
        jaco,
        "wristsite",
        (0.3, 0.2, 0.4),
        ((0, 0, 1), (0, 0, -1)),
        (1, 1, 0),
        (0.15, 0.05),
        (0.45, 0.35),
        0.04,
        map_height=0.4,
    ),
    "quadruped": Model(
        "dm_control quadruped (suite quadruped.make_model()), four legs",
        quadruped,
        "toe_front_left",
        (0.75, 0.5, 0.35),
        None,
        (1, 0, 1),
        (0.5, 0.15),
        (0.8, 0.45),
        0.04,
    ),
    "icub": Model(
        "iCub upper body, table scene (the reference robot)",
        icub,
        "l_palm",
        (0.25, 0.15, 0.12),
        ((1, 0, 0), (0, 0, 1)),
        (1, 1, 0),
        (0.14, -0.02),
        (0.40, 0.30),
        0.04,
        map_height=0.1,
    ),
    "cmu": Model(
        "dm_control humanoid_CMU.xml, torso + right arm",
        cmu_humanoid,
        "rhand",
        CMU_TARGET,
        ((0, 1, 0), (0, 0, -1)),
        (1, 0, 1),
        CMU_MAP_BOX[0],
        CMU_MAP_BOX[1],
        0.06,
    ),
}


def cost_for(robot, model: Model):
    """Home posture + collision (hard, weight 10) + reach (+ orientation)."""
    import ngik_jax as nj

    terms = dict(
        home=nj.costs.home_posture(robot),
        collision=nj.costs.collision(robot, weight=10.0),
        reach=nj.costs.position(robot, model.frame, model.target, weight=1e4),  # 1 per cm^2
    )
    if model.orientation is not None:
        axis, target = model.orientation
        terms["orientation"] = nj.costs.orientation(robot, model.frame, axis=axis, target=target)
    return nj.compose(terms)


def broad_phase_supported() -> bool:
    import ngik_jax as nj

    return "broad_phase" in inspect.signature(nj.load_robot).parameters


# ------------------------------------------------------------------- pairs
def pair_labels(robot) -> np.ndarray:
    """Each declared pair's geom types, as ``Robot.summary`` names them (``"box-mesh"``)."""
    m = robot.mj_model
    name = lambda t: mujoco.mjtGeom(t).name.removeprefix("mjGEOM_").lower()
    types = [sorted((int(m.geom_type[a]), int(m.geom_type[b]))) for a, b in zip(robot.pairs.geom1, robot.pairs.geom2)]
    return np.array([f"{name(ta)}-{name(tb)}" for ta, tb in types], dtype=object)


def pair_counts(robot) -> dict:
    """Declared pairs by geom types (``"mesh-mesh"``) and by the library's distance kind (``pair_kind``)."""
    from ngik_jax.geometry.contacts import pair_kind

    m = robot.mj_model
    kinds = [
        str(pair_kind(int(m.geom_type[a]), int(m.geom_type[b]))) for a, b in zip(robot.pairs.geom1, robot.pairs.geom2)
    ]
    count = lambda xs: dict(sorted(((k, xs.count(k)) for k in set(xs)), key=lambda kv: (-kv[1], kv[0])))
    return dict(types=count(pair_labels(robot).tolist()), kinds=count(kinds))


# ------------------------------------------------------------ C MuJoCo peer
# Module-level so that a spawned pool's workers can import them without JAX.
_C: dict = {}


def _c_setup(model, mocap_pos, mocap_quat) -> mujoco.MjData:
    d = mujoco.MjData(model)
    if model.nmocap:
        d.mocap_pos[:] = mocap_pos
        d.mocap_quat[:] = mocap_quat
    return d


def _c_loop(m, d, qpos: np.ndarray, mode: str) -> int:
    """Evaluate postures (rows of ``qpos``) in C MuJoCo; returns the contacts found."""
    ncon = 0
    for row in qpos:
        d.qpos[:] = row
        if mode == "mj_forward":
            mujoco.mj_forward(m, d)
        else:
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
        ncon += d.ncon
    return ncon


def _c_worker_init(model, mocap_pos, mocap_quat) -> None:
    _C.update(m=model, d=_c_setup(model, mocap_pos, mocap_quat))


def _c_worker(args) -> int:
    qpos, mode = args
    return _c_loop(_C["m"], _C["d"], qpos, mode)


def gil_released(m: mujoco.MjModel, seconds: float = 1.0) -> dict:
    """Does ``mj_forward`` release the GIL? A worker thread calls it in a loop
    while the main thread spins in Python with a switch interval of
    ``seconds / 4``: if the call releases the GIL the main thread takes it at
    every call and hands it back only at its switch interval (a handful of
    worker calls); if not, the worker keeps it for whole intervals (thousands)."""
    d = mujoco.MjData(m)
    calls, stop = [0], [False]

    def worker():
        while not stop[0]:
            mujoco.mj_forward(m, d)
            calls[0] += 1

    t = time.perf_counter()
    for _ in range(20):
        mujoco.mj_forward(m, d)
    per_call = (time.perf_counter() - t) / 20
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds / 4)
    try:
        th = threading.Thread(target=worker)
        th.start()
        t = time.perf_counter()
        while time.perf_counter() - t < seconds:
            pass
        stop[0] = True
        th.join()
    finally:
        sys.setswitchinterval(old)
    # held: the worker runs about half the window; released: a few calls per interval
    held_calls = 0.5 * seconds / per_call
    return dict(worker_calls=calls[0], calls_if_held=held_calls, released=calls[0] < 0.1 * held_calls)


def bench_c_mujoco(robot, seconds: float, workers: int, seed: int = 0) -> dict:
    """C MuJoCo postures/s: ``mj_forward`` and ``mj_kinematics + mj_collision``,
    one thread, ``workers`` threads (one MjData each) and ``workers`` processes."""
    import ngik_jax as nj

    m = robot.mj_model
    world = nj.default_world(robot)
    init = (m, np.asarray(world.mocap_pos), np.asarray(world.mocap_quat))
    rng = np.random.default_rng(seed)
    out = {"gil": gil_released(m)}
    datas = [_c_setup(*init) for _ in range(workers)]
    pool = mp.get_context("spawn").Pool(workers, initializer=_c_worker_init, initargs=init) if workers > 1 else None
    threads = ThreadPoolExecutor(workers)
    try:
        for mode in ("mj_forward", "mj_kinematics+mj_collision"):
            probe = robot.qpos(robot.random_postures(rng, 50))
            t = time.perf_counter()
            _c_loop(m, datas[0], probe, mode)
            n = max(200, int(seconds * workers * len(probe) / (time.perf_counter() - t)))
            qpos = robot.qpos(robot.random_postures(rng, n))
            chunks = np.array_split(qpos, workers)
            row = {}
            t = time.perf_counter()
            _c_loop(m, datas[0], qpos, mode)
            row["1 thread"] = n / (time.perf_counter() - t)
            if workers > 1:
                list(threads.map(lambda dc: _c_loop(m, dc[0], dc[1][:5], mode), zip(datas, chunks)))  # warm up
                t = time.perf_counter()
                list(threads.map(lambda dc: _c_loop(m, dc[0], dc[1], mode), zip(datas, chunks)))
                row[f"{workers} threads"] = n / (time.perf_counter() - t)
                pool.map(_c_worker, [(c[:5], mode) for c in chunks])  # warm up
                t = time.perf_counter()
                pool.map(_c_worker, [(c, mode) for c in chunks])
                row[f"{workers} processes"] = n / (time.perf_counter() - t)
                row["thread speedup"] = row[f"{workers} threads"] / row["1 thread"]
                row["process speedup"] = row[f"{workers} processes"] / row["1 thread"]
            out[mode] = row
            print(
                f"  C MuJoCo {mode}: "
                + ", ".join(f"{k} {v:.4g}" + ("x" if "speedup" in k else "/s") for k, v in row.items()),
                flush=True,
            )
    finally:
        threads.shutdown()
        if pool is not None:
            pool.close()
            pool.join()
    g = out["gil"]
    print(
        f"  GIL probe: {g['worker_calls']} worker mj_forward calls (about {g['calls_if_held']:.0f} if the GIL were "
        f"held): {'released' if g['released'] else 'NOT released'}",
        flush=True,
    )
    return out


# ------------------------------------------------------------- the library
BROAD_PHASE = {"on": True, "off": False, "all": "all", "meshes": "meshes", "none": "none"}
"""``--broad-phase`` variants: ``load_robot``'s ``broad_phase`` (on: True, the platform's default policy)."""


def bench_cost(model: Model, robot, batches, repeats: int, which=("on", "off")) -> dict:
    """Full-cost postures/s; with ``broad_phase`` in ``load_robot``, each variant of ``which`` in its own block."""
    from throughput import time_compiled

    variants = {"library": robot}
    if broad_phase_supported():
        try:
            variants = {f"broad phase {v}": model.load(broad_phase=BROAD_PHASE[v]) for v in which}
        except TypeError as exc:  # a loader that does not pass broad_phase on (nj.robots.icub, say)
            print(f"  broad phase not compared: {exc}", flush=True)
    fns = {name: (cost_function(r, cost_for(r, model)), r) for name, r in variants.items()}
    out = {}
    for b in batches:
        comp = {name: compile_for(fn, r, b) for name, (fn, r) in fns.items()}
        rows = time_compiled(comp, b, repeats, blocks=True)  # the exact path slows an interleaved culled cost
        out[str(b)] = rows
        line = ", ".join(f"{k} {v['rate']:.4g}/s (compile {v['compile_s']:.1f} s)" for k, v in rows.items())
        if "broad phase on" in rows and "broad phase off" in rows:
            line += f", on/off {rows['broad phase on']['rate'] / rows['broad phase off']['rate']:.3f}"
        print(f"  full cost, batch {b}: {line}", flush=True)
    return out


def bench_distances(robot, *, margin: float, near_samples: int, max_postures: int, chunk: int = 64) -> dict:
    """The library's distances against ``mj_geomDistance`` over random postures."""
    import jax.numpy as jnp

    import ngik_jax as nj

    m = copy.deepcopy(robot.mj_model)
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_NATIVECCD)  # the oracle: native GJK (see docs)
    world = nj.default_world(robot)
    d = _c_setup(m, np.asarray(world.mocap_pos), np.asarray(world.mocap_quat))
    # the distances a cost with this margin sees (the broad phase on: exact within the margin), and the
    # feasibility of a margin-0 collision term with the broad phase against every pair computed exactly
    fk = nj.make_forward(robot, contact_range=margin)
    fk_zero, fk_exact = nj.make_forward(robot, contact_range=0.0), nj.make_forward(robot)
    same_feasible = n_feasible = 0
    pairs = list(zip(robot.pairs.geom1.tolist(), robot.pairs.geom2.tolist()))
    labels = pair_labels(robot)
    rng = np.random.default_rng(2)
    ours_all, exact_all, ref_all, n_post, n_near = [], [], [], 0, 0
    t = time.perf_counter()
    while n_near < near_samples and n_post < max_postures:
        Q = robot.random_postures(rng, chunk)
        Qj = jnp.asarray(Q, jnp.float32)
        ours_all.append(np.asarray(fk(Qj, world).contact_dist, np.float64))
        free_broad = np.all(np.asarray(fk_zero(Qj, world).contact_dist) >= 0.0, axis=1)
        exact_all.append(np.asarray(fk_exact(Qj, world).contact_dist, np.float64))
        free_exact = np.all(exact_all[-1] >= 0.0, axis=1)
        same_feasible += int(np.sum(free_broad == free_exact))
        n_feasible += int(np.sum(free_exact))
        ref = np.empty((chunk, len(pairs)))
        for i, qpos in enumerate(robot.qpos(Q)):
            d.qpos[:] = qpos
            mujoco.mj_kinematics(m, d)
            ref[i] = [mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a, b in pairs]
        ref_all.append(np.minimum(ref, 1.0))  # the library clips at 1 m
        n_post += chunk
        n_near += int(np.sum((ref_all[-1] >= 0) & (ref_all[-1] <= margin)))
    ours, exact, ref = np.concatenate(ours_all), np.concatenate(exact_all), np.concatenate(ref_all)
    # within the margin: the broad phase's distances; over all pairs: every pair computed exactly
    near_any = ref <= margin
    err = np.abs(np.where(near_any, ours, exact) - ref)
    sign = (np.where(near_any, ours, exact) < 0) != (ref < 0)
    # Separated samples measure the accuracy; penetrating ones only the sign
    # (GJK pairs return a bound on the depth there, MuJoCo the depth: see above).
    apart, inside = ref >= 0, ref < 0
    near = apart & (ref <= margin)

    def stats(mask):  # within the margin: the broad phase's distances; beyond it: the exact path's
        return dict(
            samples=int(mask.sum()),
            max_abs_err_mm=float(err[mask].max() * 1e3) if mask.any() else float("nan"),
            sign_disagreements=int(sign[mask].sum()),
        )

    by_type = {lab: stats(near & (labels == lab)[None, :]) for lab in sorted(set(labels.tolist()))}
    out = dict(
        postures=n_post,
        pairs=len(pairs),
        margin_m=margin,
        near=stats(near),
        near_penetrating=stats(inside & (ref >= -margin)),
        all=stats(apart),
        all_penetrating=stats(inside),
        near_by_type=by_type,
        fraction_under={f"{c}cm": float(np.mean(ref < c / 100)) for c in (2, 5, 10)},
        feasibility_same=dict(postures=n_post, same=same_feasible, contact_free=n_feasible),
        seconds=time.perf_counter() - t,
    )
    print(
        f"  distances vs mj_geomDistance, {n_post} postures: apart by at most {margin * 100:.0f} cm, max error "
        f"{out['near']['max_abs_err_mm']:.4f} mm over {out['near']['samples']} samples "
        f"({out['near']['sign_disagreements']} sign disagreements); all apart pairs max "
        f"{out['all']['max_abs_err_mm']:.4f} mm ({out['all']['sign_disagreements']} sign); penetrating "
        f"{out['all_penetrating']['samples']} samples, {out['all_penetrating']['sign_disagreements']} sign "
        "disagreements; under 2/5/10 cm "
        + "/".join(f"{v:.1%}" for v in out["fraction_under"].values())
        + f"; contact-free with/without the broad phase the same at {same_feasible} of {n_post} postures",
        flush=True,
    )
    return out


def reach_targets(robot, frame: str, n: int, seed: int = 3) -> tuple[np.ndarray, float]:
    """``n`` points where ``frame`` is at random contact-free postures (colliding ones fill up if too few)."""
    import jax.numpy as jnp

    import ngik_jax as nj

    rng = np.random.default_rng(seed)
    Q = robot.random_postures(rng, 16 * n)
    P = nj.make_forward(robot)(jnp.asarray(Q, jnp.float32))
    free = np.asarray(P.n_penetrating) == 0
    pos = np.asarray(P.frame_pos[:, robot.frame(frame)])
    order = np.argsort(~free, kind="stable")  # contact-free first
    return pos[order[:n]], float(free.mean())


def bench_solve(model: Model, robot, *, problems: int, popsize: int, evals: int) -> dict:
    import ngik_jax as nj

    cost = cost_for(robot, model)
    solver = nj.Solver(robot, cost, "xnes", popsize=popsize, max_evals=evals, patience_evals=None, eta=0.15)
    targets, free_share = reach_targets(robot, model.frame, problems)
    probs = solver.stack([solver.problem(params={"reach": dict(cost.params["reach"], target=t)}) for t in targets])
    Q0 = np.tile(robot.home, (problems, 1))
    t = time.perf_counter()
    solver.solve_batch(Q0, seed=0, problems=probs)
    first = time.perf_counter() - t
    t = time.perf_counter()
    res = solver.solve_batch(Q0, seed=1, problems=probs)
    wall = time.perf_counter() - t
    err = np.sqrt(np.asarray(res.raw["reach"]))
    out = dict(
        problems=problems,
        popsize=popsize,
        evals_per_problem=evals,
        first_call_s=first,
        warm_s=wall,
        median_position_error_mm=float(np.median(err) * 1e3),
        contact_free=float(np.mean(np.asarray(res.raw["collision"]) == 0)),
        random_postures_contact_free=free_share,
    )
    print(
        f"  {problems} reach problems ({evals} evaluations each): warm {wall:.1f} s (first call {first:.1f} s), "
        f"median error {out['median_position_error_mm']:.1f} mm, contact-free {out['contact_free']:.0%}",
        flush=True,
    )
    return out


def bench_map(model: Model, robot, nodes: int) -> dict:
    import jax

    import ngik_jax as nj
    import roadmap
    from roadmap.grower import Grower
    from roadmap.settings import GrowSettings

    terms = dict(home=nj.costs.home_posture(robot, weight=20.0), collision=nj.costs.collision(robot))
    if model.map_height is not None:
        axis = tuple(1 - int(k) for k in model.map_mask)
        terms["height"] = nj.costs.position(robot, model.frame, (0.0, 0.0, model.map_height), mask=axis, weight=1e4)
    task = nj.tasks.position(robot, model.frame, mask=model.map_mask)
    spec = roadmap.MapSpec("reach", robot, nj.compose(terms), task, model.map_lower, model.map_upper, model.map_spacing)
    preset = "cpu" if jax.devices()[0].platform == "cpu" else "gpu"
    grower = Grower(spec, GrowSettings.preset(preset, max_nodes=nodes, connect_k=6))
    t = time.perf_counter()
    grower.grow(seed=1)  # the first map: compiles
    cold = time.perf_counter() - t
    t = time.perf_counter()
    rm, stats = grower.grow(seed=0)
    warm = time.perf_counter() - t
    q = roadmap.map_quality(rm, "reach")
    out = stats.row() | dict(
        edges=int(rm.num_edges),
        cold_s=cold,
        warm_s=warm,
        smoothness_index=float(q.smoothness_index),
        affine_index=float(q.affine_index),
        task_mask=model.map_mask,
        box=[model.map_lower, model.map_upper],
        spacing=model.map_spacing,
    )
    print(
        f"  {stats.nodes}-node map of {model.frame}: cold {cold:.1f} s, warm {warm:.1f} s, smoothness index "
        f"{out['smoothness_index']:.2f} (affine {out['affine_index']:.2f})",
        flush=True,
    )
    return out


# ------------------------------------------------------------------ report
def _pairs_text(counts: dict) -> str:
    return ", ".join(f"{v} {k}" for k, v in counts.items())


def markdown(name: str, r: dict) -> str:
    lines = [f"### {r['title']}", "", "| measure | value | library full cost / this, by batch |", "|---|---|---|"]
    lines.append(f"| motors | {r['motors']} | |")
    lines.append(f"| contact pairs | {r['npair']}: {_pairs_text(r['pairs']['types'])} ({r['dropped']} dropped) | |")
    cost = r.get("cost", {})
    # the C ratios are the library's default path's: broad phase on where there is a switch
    first = lambda rows: rows.get("broad phase on", rows.get("library", next(iter(rows.values()))))  # noqa: E731
    best = {b: first(rows)["rate"] for b, rows in cost.items()}
    kc = (r.get("c_mujoco") or {}).get("mj_kinematics+mj_collision", {}).get("1 thread")
    for b, rows in cost.items():
        for k, v in rows.items():
            to_c = f"{v['rate'] / kc:.3g} x C kin + collision (1 thread)" if kc else ""
            lines.append(f"| library full cost, batch {b}, {k} (postures/s) | {v['rate']:.3g} | {to_c} |")
        if "broad phase on" in rows and "broad phase off" in rows:
            ratio = rows["broad phase on"]["rate"] / rows["broad phase off"]["rate"]
            lines.append(f"| broad phase on / off, batch {b} | {ratio:.3f} | |")
    c = r.get("c_mujoco")
    if c:
        for mode in ("mj_forward", "mj_kinematics+mj_collision"):
            for k, v in c[mode].items():
                if "speedup" in k:
                    lines.append(f"| C MuJoCo {mode}, {k} | {v:.2f}x | |")
                    continue
                ratios = ", ".join(f"{best[b] / v:.3g} at {b}" for b in best)
                lines.append(f"| C MuJoCo {mode}, {k} (postures/s) | {v:.3g} | {ratios} |")
        lines.append(f"| GIL released by mj_forward | {'yes' if c['gil']['released'] else 'no'} | |")
    dist = r.get("distances")
    if dist:
        nr, al, pn, pa = (dist[k] for k in ("near", "all", "near_penetrating", "all_penetrating"))
        cm = f"{dist['margin_m'] * 100:.0f} cm"
        lines += [
            f"| distance error, apart by 0 to {cm}: max (mm), sign disagreements | "
            f"{nr['max_abs_err_mm']:.3g}, {nr['sign_disagreements']} of {nr['samples']} | |",
            f"| distance error, all pairs apart: max (mm), sign disagreements | "
            f"{al['max_abs_err_mm']:.3g}, {al['sign_disagreements']} of {al['samples']} | |",
            f"| penetrating by up to {cm}, all penetrating: sign disagreements (depth error, mm) | "
            f"{pn['sign_disagreements']} of {pn['samples']} ({pn['max_abs_err_mm']:.3g}), "
            f"{pa['sign_disagreements']} of {pa['samples']} ({pa['max_abs_err_mm']:.3g}) | |",
            "| true distance under 2 / 5 / 10 cm (random postures) | "
            + " / ".join(f"{v:.1%}" for v in dist["fraction_under"].values())
            + " | |",
        ]
        fs = dist.get("feasibility_same")
        if fs:
            lines.append(
                f"| contact-free (margin 0) the same with and without the broad phase | {fs['same']} of "
                f"{fs['postures']} postures ({fs['contact_free']} contact-free) | |"
            )
    s = r.get("solve")
    if s:
        lines.append(
            f"| {s['problems']} reach problems, {s['evals_per_problem']} evaluations each: warm (s), median error "
            f"(mm), contact-free | {s['warm_s']:.2f}, {s['median_position_error_mm']:.2f}, {s['contact_free']:.0%} | |"
        )
    mp_ = r.get("map")
    if mp_:
        lines.append(
            f"| {mp_['nodes']}-node 2-D map: cold (s), warm (s), smoothness index | {mp_['cold_s']:.1f}, "
            f"{mp_['warm_s']:.1f}, {mp_['smoothness_index']:.2f} | |"
        )
    return "\n".join(lines)


def git_commit() -> str:
    def git(*a):
        return subprocess.run(["git", *a], capture_output=True, text=True, cwd=str(ROOT)).stdout.strip()

    return git("rev-parse", "HEAD") + (" (with uncommitted changes)" if git("status", "--porcelain") else "")


def bench_model(name: str, args) -> dict:
    model = MODELS[name]
    print(f"\n{model.title}", flush=True)
    t = time.perf_counter()
    robot = model.load()
    res = dict(
        title=model.title,
        load_s=time.perf_counter() - t,
        summary=robot.summary(),
        motors=robot.n_motors,
        npair=robot.npair,
        dropped=len(robot.dropped_pairs.geom1),
        pairs=pair_counts(robot),
        end_effector=model.frame,
        orientation=model.orientation is not None,
    )
    print("  " + res["summary"].replace("\n", "\n  "), flush=True)
    res["cost"] = bench_cost(model, robot, args.batches, args.repeats, args.broad_phase)
    if not args.skip_c:
        res["c_mujoco"] = bench_c_mujoco(robot, args.c_seconds, args.workers)
    if not args.skip_distances:
        res["distances"] = bench_distances(
            robot, margin=args.margin, near_samples=args.near_samples, max_postures=args.max_postures
        )
    if not args.skip_solve:
        res["solve"] = bench_solve(model, robot, problems=args.problems, popsize=args.popsize, evals=args.evals)
    if not args.skip_map:
        res["map"] = bench_map(model, robot, args.map_nodes)
    return res


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", default=",".join(MODELS), help=f"comma list of {', '.join(MODELS)}")
    parser.add_argument("--batches", default="300,3000", help="batch sizes of the full-cost timing")
    parser.add_argument(
        "--broad-phase",
        default="on,off",
        help=f"load_robot broad_phase variants each timed in its own block, a comma list of {', '.join(BROAD_PHASE)} "
        "(on: the platform's default policy)",
    )
    parser.add_argument("--repeats", type=int, default=10, help="timed calls per full-cost figure (median)")
    parser.add_argument("--c-seconds", type=float, default=2.0, help="about how long each C MuJoCo figure runs")
    parser.add_argument("--workers", type=int, default=os.cpu_count(), help="threads/processes for C MuJoCo")
    parser.add_argument("--margin", type=float, default=0.05, help="distance-error margin (m)")
    parser.add_argument("--near-samples", type=int, default=10_000, help="(posture, pair) samples within margin")
    parser.add_argument("--max-postures", type=int, default=20_000, help="random postures at most for the above")
    parser.add_argument("--problems", type=int, default=64, help="reach problems in one batch")
    parser.add_argument("--popsize", type=int, default=48)
    parser.add_argument("--evals", type=int, default=3000, help="evaluations per reach problem")
    parser.add_argument("--map-nodes", type=int, default=50)
    for part in ("c", "distances", "solve", "map"):
        parser.add_argument(f"--skip-{part}", action="store_true")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = parser.parse_args(argv)
    args.batches = [int(b) for b in args.batches.split(",")]
    args.broad_phase = [v.strip() for v in args.broad_phase.split(",") if v.strip()]
    if not args.broad_phase or set(args.broad_phase) - set(BROAD_PHASE):
        parser.error(f"--broad-phase: a comma list of {', '.join(BROAD_PHASE)}")
    names = [n.strip() for n in args.models.split(",") if n.strip()]
    unknown = [n for n in names if n not in MODELS]
    if unknown:
        parser.error(f"unknown model(s) {unknown}; choose from {', '.join(MODELS)}")

    import jax

    import ngik_jax  # noqa: F401

    jax.config.update("jax_enable_compilation_cache", False)
    device = jax.devices()[0]
    res = dict(
        device=f"{device.platform}: {getattr(device, 'device_kind', '')}",
        **host_info(),
        mujoco_version=mujoco.__version__,
        git_commit=git_commit(),
        command=shlex.join([sys.executable, *sys.argv]) if argv is None else shlex.join(["real_robots.py", *argv]),
        broad_phase_switch=broad_phase_supported(),
        settings={k: v for k, v in vars(args).items() if k != "out"},
        models={},
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"real_robots_{device.platform}.json"
    for name in names:
        try:
            res["models"][name] = bench_model(name, args)
        except ModuleNotFoundError as e:  # dm_control's models where it is not installed
            print(f"  {name}: skipped ({e})", flush=True)
            res.setdefault("skipped", {})[name] = str(e)
        res["load_avg_after"] = os.getloadavg()
        path.write_text(json.dumps(res, indent=2, default=str))  # after every model: a later failure keeps these
    print(f"\nReal robots ({res['device']}, {res['cpu']}, {res['cpu_count']} cores, commit {res['git_commit'][:10]})\n")
    for name, r in res["models"].items():
        print(markdown(name, r) + "\n")
    print(f"wrote {path}")
    return res


if __name__ == "__main__":
    main()
