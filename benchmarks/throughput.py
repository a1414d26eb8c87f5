"""Benchmark: posture-evaluation throughput of the library against C MuJoCo.

Measures, for the iCub upper body in its table scene (193 declared contact
pairs), postures per second of three jitted, vmapped functions at several batch
sizes:

* (a) kinematics: :func:`ngik_jax.forward` without contacts (every frame and
  geom pose is reduced into a checksum, so nothing is left out);
* (b) kinematics + contacts: the same with the declared pairs' signed
  distances (``ngik_jax.contacts``);
* (c) full cost: kinematics, contacts and five cost terms (home posture,
  collision, position, orientation, pointing), the total per posture, which is
  what an optimizer evaluates.

Each is the median over ``--repeats`` timed calls (after one untimed call),
the functions of one batch size timed interleaved (one call of each per round,
so that a loaded machine slows them alike);
its compile time (``lower`` + ``compile``, with JAX's persistent compilation
cache off unless ``--use-cache``) is reported too. The CPU peer is C
MuJoCo in a Python loop: ``mj_kinematics`` plus ``mj_geomDistance`` on every
declared pair (the same quantities as (b)), and ``mj_kinematics`` plus
``mj_collision`` (MuJoCo's collision pipeline, contacts within margin only), on
one core and on all cores with a ``multiprocessing`` pool; the ratios of (b) to
those are quoted. ``--baseline-contacts FILE`` also times (b) and (c) with
another implementation of the contact module (for example the golden-section
version, ``git show 2940c52:ngik_jax/contacts.py > old.py``), for a
before/after ratio measured in the same run; ``--baseline-treefk FILE`` does
the same for the tree kinematics (``git show 6576104:ngik_jax/treefk.py``),
alone or together with ``--baseline-contacts``; ``--treefk-loops unroll,auto``
times every function once per loop mode of :mod:`ngik_jax.treefk` (the depths
written out or as ``lax.scan`` loops), interleaved in one run.

JAX picks the device (set ``JAX_PLATFORMS=cpu`` to force the CPU); the device
name is reported. Outputs, in ``--out`` (default ``benchmarks/results``):
``throughput_<platform>.json`` (every number and the machine) and
``throughput_<platform>.png`` (throughput against batch size); the Markdown
table is printed.

Usage::

    python benchmarks/throughput.py                          # default batches
    python benchmarks/throughput.py --batches 300,3000,30000 --repeats 10
    python benchmarks/throughput.py --baseline-contacts old_contacts.py
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import multiprocessing as mp
import os
import platform
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
if str(ROOT / "benchmarks") not in sys.path:
    sys.path.insert(0, str(ROOT / "benchmarks"))

from _host import host_info  # noqa: E402  (benchmarks/ is on the path from here)

# ------------------------------------------------------------- C MuJoCo peer
# Module-level so that a spawned pool's workers can import them without JAX.
_W: dict = {}


def _c_init(model: mujoco.MjModel, A, b, geom1, geom2, mocap_pos, mocap_quat) -> None:
    d = mujoco.MjData(model)
    if model.nmocap:
        d.mocap_pos[:] = mocap_pos
        d.mocap_quat[:] = mocap_quat
    _W.update(m=model, d=d, A=A, b=b, pairs=list(zip(geom1.tolist(), geom2.tolist())))


def _c_run(args) -> float:
    """Evaluate postures Q (n, n_motors) with C MuJoCo; returns a checksum."""
    Q, mode = args
    m, d, A, b = _W["m"], _W["d"], _W["A"], _W["b"]
    total = 0.0
    for q in Q:
        d.qpos[:] = A @ q + b
        mujoco.mj_kinematics(m, d)
        if mode == "geom_distance":
            for g1, g2 in _W["pairs"]:
                total += mujoco.mj_geomDistance(m, d, g1, g2, 1.0, None)
        else:
            mujoco.mj_collision(m, d)
            total += d.ncon
    return total


def c_mujoco_rate(robot, world, mode: str, seconds: float, workers: int, seed: int = 0) -> float:
    """C MuJoCo postures per second (kinematics + ``mode``) on ``workers`` processes.

    The number of postures is chosen from a short single-process run so that
    the timed part lasts about ``seconds``.
    """
    rng = np.random.default_rng(seed)
    init = (
        robot.mj_model,
        np.asarray(robot.coupling.A),
        np.asarray(robot.coupling.b),
        np.asarray(robot.pairs.geom1),
        np.asarray(robot.pairs.geom2),
        np.asarray(world.mocap_pos),
        np.asarray(world.mocap_quat),
    )
    _c_init(*init)
    probe = robot.random_postures(rng, 50)
    t = time.perf_counter()
    _c_run((probe, mode))
    n = max(100, int(seconds * workers * 50 / (time.perf_counter() - t)))
    Q = robot.random_postures(rng, n)
    if workers == 1:
        t = time.perf_counter()
        _c_run((Q, mode))
        return n / (time.perf_counter() - t)
    # spawn: the parent holds XLA's threads, which a fork would copy in a bad state
    with mp.get_context("spawn").Pool(workers, initializer=_c_init, initargs=init) as pool:
        chunks = [(c, mode) for c in np.array_split(Q, workers * 4)]
        pool.map(_c_run, [(c[: max(1, len(c) // 10)], mode) for c, _ in chunks])  # warm up
        t = time.perf_counter()
        pool.map(_c_run, chunks)
        return n / (time.perf_counter() - t)


# ------------------------------------------------------------------- JAX side
def _load_contacts_module(path: str):
    spec = importlib.util.spec_from_file_location("baseline_contacts", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def full_cost(robot):
    """The five-term cost the benchmarks time: home, collision, position, orientation, pointing."""
    import ngik_jax as nj

    return nj.compose(
        home=nj.costs.home_posture(robot),
        collision=nj.costs.collision(robot, weight=10.0),
        position=nj.costs.position(robot, "l_palm", (0.3, 0.15, 0.1), weight=100.0),
        orientation=nj.costs.orientation(robot, "l_palm", axis=(1, 0, 0), target=(0, 0, 1)),
        pointing=nj.costs.pointing(robot, "gaze", "l_palm"),
    )


def module_forward(robot, treefk_module, contacts_module, tree, table, *, fused: bool):
    """``forward(q, world, contacts=True) -> Poses`` built from given tree-kinematics
    and contacts modules (another version's files, e.g. ``git show
    REF:ngik_jax/treefk.py``) through their public functions, as
    :func:`ngik_jax.forward` does on the tree path: for before/after ratios
    measured in one run, with nothing of the library patched.

    Args:
      robot: the :class:`~ngik_jax.Robot` (tree kinematics, primitive contacts).
      treefk_module, contacts_module: the modules (``kinematics``; ``distances``
        or ``pair_distances``).
      tree: ``treefk_module.build(...)`` of the robot's model (trees without a
        ``reads`` field read joint positions: older versions).
      table: ``contacts_module.build_pair_table(...)`` of the declared pairs.
      fused: run the contacts inside the tree pass (``contacts_module.distances``,
        as the library does) where the tree supports it; else after it
        (``pair_distances``).
    """
    import jax.numpy as jnp

    from ngik_jax.geometry.kinematics import Poses
    from ngik_jax.robot import coupled_qpos

    A, b = (np.asarray(x, np.float32) for x in (robot.coupling.A, robot.coupling.b))
    reads = getattr(tree, "reads", None)
    npair = robot.npair

    def extra(gpos, grot, take, nb):  # contacts in the tree pass's own (batch-last) layout
        return contacts_module.distances(
            table, gpos, [grot[i][2] for i in range(3)], lambda i, j: grot[i][j], take, nb=nb
        )

    def forward(q, world, contacts: bool = True):
        q = jnp.asarray(q, jnp.float32)
        qpos = coupled_qpos(robot.coupling, q, A, b, xp=jnp)
        inside = fused and contacts and npair > 0 and reads is not None
        outs = treefk_module.kinematics(
            tree,
            q if reads == "motors" else qpos,
            jnp.asarray(world.mocap_pos, jnp.float32),
            jnp.asarray(world.mocap_quat, jnp.float32),
            *((extra, npair) if inside else ()),
        )
        xpos, xmat, site_pos, site_mat, geom_pos, geom_mat = outs[:6]
        if inside:
            dist = outs[6]
        elif contacts and npair > 0:
            dist = contacts_module.pair_distances(table, geom_pos, geom_mat)
        else:
            dist = jnp.zeros((npair,), jnp.float32)
        return Poses(
            frame_pos=jnp.concatenate([site_pos, xpos], 0),
            frame_rot=jnp.concatenate([site_mat, xmat], 0),
            geom_pos=geom_pos,
            geom_rot=geom_mat,
            qpos=qpos,
            contact_dist=dist,
            n_penetrating=jnp.sum(dist < 0.0).astype(jnp.int32) if contacts else jnp.zeros((), jnp.int32),
        )

    return forward


def _with_loop(fn, mode: str):
    """``fn`` traced with :mod:`ngik_jax.treefk`'s default loop mode set to ``mode`` (as ``NGIK_TREEFK_LOOP`` sets it)."""
    from ngik_jax.geometry import treefk

    def run(Q):
        old, treefk._LOOP = treefk._LOOP, mode
        try:
            return fn(Q)
        finally:
            treefk._LOOP = old

    return run


def build_functions(robot, world, contacts_module=None, treefk_module=None, raw: bool = False) -> dict:
    """The jitted batch functions (a), (b), (c): ``fn(Q (B, n_motors)) -> array``.

    With ``contacts_module``, (b) and (c) use its ``build_pair_table`` and
    ``pair_distances`` instead of the library's; with ``treefk_module``, (a),
    (b) and (c) use its ``build`` and ``kinematics`` (the tree kinematics
    path) instead of the library's (see :func:`module_forward`). With
    ``raw``, the vmapped functions are returned unjitted.
    """
    import jax
    import jax.numpy as jnp

    import ngik_jax as nj
    from ngik_jax.geometry import contacts, treefk

    cost = full_cost(robot)

    def forward(q, w, contacts=True):
        return nj.forward(robot, q, w, contacts=contacts)

    if contacts_module is not None or treefk_module is not None:
        cp = robot.coupling
        if treefk_module is None:
            tree = treefk.build(robot.mj_model, cp.A, cp.b, cp.rotations)
        else:
            tree = treefk_module.build(robot.mj_model)
        pairs = contacts_module or contacts
        table = pairs.build_pair_table(robot.mj_model, robot.pairs.geom1, robot.pairs.geom2)
        # the library's own contacts stay inside the tree pass where that tree supports it
        forward = module_forward(robot, treefk_module or treefk, pairs, tree, table, fused=contacts_module is None)

    def checksum(P):
        return sum(jnp.sum(x) for x in (P.frame_pos, P.frame_rot, P.geom_pos, P.geom_rot))

    def kin(q):
        return checksum(forward(q, world, contacts=False))

    def kin_contacts(q):
        P = forward(q, world)
        return checksum(P), P.contact_dist, P.n_penetrating

    def full(q):
        return cost.evaluate(forward(q, world), q, world).total

    fns = {"kinematics": kin, "kinematics+contacts": kin_contacts, "full cost": full}
    out = {}
    for name, f in fns.items():
        if contacts_module is not None and treefk_module is None and name == "kinematics":
            continue
        out[name] = jax.vmap(f) if raw else jax.jit(jax.vmap(f))
    return out


def compile_function(fn, robot, batch: int, seed: int = 0):
    """``(compiled, Q, compile_s)``: one batch function compiled for ``batch`` postures."""
    import jax
    import jax.numpy as jnp

    Q = jnp.asarray(robot.random_postures(np.random.default_rng(seed), batch), jnp.float32)
    t = time.perf_counter()
    compiled = fn.lower(Q).compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(compiled(Q))
    return compiled, Q, compile_s


def time_functions(entries: dict, robot, batch: int, repeats: int) -> dict:
    """Compile every entry for ``batch``, then time them interleaved (one call of each per round).

    Returns:
      name -> dict of the median and min over ``repeats`` calls.
    """
    comp = {name: compile_function(fn, robot, batch) for name, fn in entries.items()}
    return time_compiled(comp, batch, repeats)


def time_compiled(comp: dict, batch: int, repeats: int, blocks: bool = False) -> dict:
    """Time compiled batch functions interleaved, one call of each per round.

    Args:
      comp: name -> ``(compiled, Q, compile_s)`` (see :func:`compile_function`).
      blocks: instead, time each function in a block of its own, after one
        untimed call. For functions of very different cost: interleaved with an
        exact mesh cost (1/100 of its speed, far more memory), the ALOHA's culled
        cost measured 20 000 postures/s at batch 3000 where alone, in the same
        process, it ran 52 000 to 61 000 (2-core CPU).

    Returns:
      name -> dict of the median and min over ``repeats`` calls.
    """
    import jax

    def call(name):
        compiled, Q, _ = comp[name]
        t = time.perf_counter()
        jax.block_until_ready(compiled(Q))
        times[name].append(time.perf_counter() - t)

    times = {name: [] for name in comp}
    if blocks:
        for name in comp:
            call(name)
            times[name].clear()  # the untimed call
            for _ in range(repeats):
                call(name)
    else:
        for _ in range(repeats):
            for name in comp:
                call(name)
    out = {}
    for name, ts in times.items():
        med = float(np.median(ts))
        out[name] = dict(
            batch=batch,
            compile_s=comp[name][2],
            median_s=med,
            min_s=float(np.min(ts)),
            rate=batch / med,
            us_per_posture=med / batch * 1e6,
        )
    return out


# ---------------------------------------------------------------------- report
def _fmt(x: float) -> str:
    return f"{x:.3g}"


def markdown(result: dict) -> str:
    names = list(result["jax"])
    peer = result["c_mujoco"].get("geom_distance", {})
    workers = sorted(peer, key=int)
    lines = [
        f"Throughput, postures/s (median of {result['repeats']}), {result['robot']} "
        f"({result['npair']} pairs), {result['device']}, kinematics path {result['kinematics_path']!r}",
        "",
        "| batch | " + " | ".join(names) + "".join(f" | (b) / C MuJoCo, {w} proc." for w in workers) + " |",
        "|---" * (len(names) + len(workers) + 1) + "|",
    ]
    for i, batch in enumerate(result["batches"]):
        row = [_fmt(result["jax"][n][i]["rate"]) for n in names]
        b = result["jax"].get("kinematics+contacts", [None] * (i + 1))[i]  # absent with --treefk-loops
        ratios = "".join(f" | {b['rate'] / peer[w]:.2f}" if b else " | -" for w in workers)
        lines.append(f"| {batch} | " + " | ".join(row) + ratios + " |")
    lines += [
        "",
        "Compile time, s (first batch size): "
        + ", ".join(f"{n} {result['jax'][n][0]['compile_s']:.1f}" for n in names),
    ]
    if result["c_mujoco"]:
        lines += ["", "C MuJoCo (Python loop), postures/s:"]
    for mode, label in (
        ("geom_distance", "mj_kinematics + mj_geomDistance on the declared pairs"),
        ("collision", "mj_kinematics + mj_collision"),
    ):
        rates = result["c_mujoco"].get(mode)
        if not rates:
            continue
        lines.append(f"- {label}: " + ", ".join(f"{_fmt(r)} on {w} process(es)" for w, r in rates.items()))
    base = [n for n in names if n.startswith("baseline ")]
    for n in base:
        new = n.removeprefix("baseline ")
        lines.append(
            f"- speed-up of {new} over the baseline: "
            + ", ".join(
                f"{result['jax'][new][i]['rate'] / result['jax'][n][i]['rate']:.1f}x at {b}"
                for i, b in enumerate(result["batches"])
            )
        )
    return "\n".join(lines)


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, rows in result["jax"].items():
        ax.plot(
            [r["batch"] for r in rows],
            [r["rate"] for r in rows],
            "o--" if name.startswith("baseline") else "o-",
            label=f"JAX: {name}",
        )
    styles = {"geom_distance": ":", "collision": "-."}
    for mode, rates in result["c_mujoco"].items():
        for workers, rate in rates.items():
            ax.axhline(
                rate,
                ls=styles[mode],
                color="gray" if workers == "1" else "black",
                lw=1,
                label=f"C MuJoCo {mode}, {workers} process(es)",
            )
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="batch size (postures)",
        ylabel="postures / s",
        title=f"{result['robot']}: {result['device']}",
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--batches", help="comma-separated batch sizes (default: 300,3000,30000 on CPU, 300,3000,30000,300000 on GPU)"
    )
    parser.add_argument("--repeats", type=int, default=10, help="timed calls per measurement (median)")
    parser.add_argument("--scene", default="table", help="iCub scene (default table)")
    parser.add_argument("--c-seconds", type=float, default=2.0, help="duration of each C MuJoCo measurement")
    parser.add_argument("--workers", type=int, default=os.cpu_count(), help="processes for the C MuJoCo pool")
    parser.add_argument("--baseline-contacts", help="another contacts module file to time (b), (c) with")
    parser.add_argument(
        "--baseline-treefk",
        help="another treefk module file to time (a), (b), (c) with (with --baseline-contacts too: both swapped in)",
    )
    parser.add_argument("--skip-c", action="store_true", help="skip the C MuJoCo peer")
    parser.add_argument(
        "--treefk-loops",
        help="comma-separated ngik_jax.treefk loop modes (auto, scan, unroll) to time side by side, "
        "e.g. unroll,auto: each function once per mode, timed interleaved in this one process",
    )
    parser.add_argument(
        "--use-cache",
        action="store_true",
        help="allow JAX's persistent compilation cache (compile times are then cache loads)",
    )
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = parser.parse_args(argv)

    import jax

    import ngik_jax as nj

    if args.use_cache:
        nj.enable_compilation_cache()
    else:
        jax.config.update("jax_enable_compilation_cache", False)

    from ngik_jax.robots import icub

    device = jax.devices()[0]
    plat = device.platform
    if args.batches:
        batches = [int(b) for b in args.batches.split(",")]
    else:
        batches = [300, 3000, 30000] if plat == "cpu" else [300, 3000, 30000, 300000]
    robot = icub(args.scene)
    world = nj.default_world(robot)
    from ngik_jax.geometry.contacts import build_pair_table

    table = build_pair_table(robot.mj_model, robot.pairs.geom1, robot.pairs.geom2) if robot.npair else None
    entries = build_functions(robot, world)
    if args.treefk_loops:
        entries = {
            f"{name} [{mode}]": jax.jit(_with_loop(fn, mode))
            for mode in args.treefk_loops.split(",")
            for name, fn in build_functions(robot, world, raw=True).items()
        }
    if args.baseline_contacts or args.baseline_treefk:
        base = build_functions(
            robot,
            world,
            _load_contacts_module(args.baseline_contacts) if args.baseline_contacts else None,
            _load_contacts_module(args.baseline_treefk) if args.baseline_treefk else None,
        )
        entries.update({f"baseline {k}": v for k, v in base.items()})

    result = dict(
        robot=robot.name,
        npair=robot.npair,
        kinematics_path=robot.kinematics,
        contacts_path=robot.contacts,
        pair_kinds={k: int(len(set(g["idx"].tolist()))) for k, g in table.kinds.items()} if table else {},
        device=f"{plat}: {getattr(device, 'device_kind', '')}",
        platform=plat,
        batches=batches,
        repeats=args.repeats,
        **host_info(),
        python=platform.python_version(),
        mujoco_version=mujoco.__version__,
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        compilation_cache=str(jax.config.jax_compilation_cache_dir) if args.use_cache else None,
        baseline_contacts=args.baseline_contacts,
        baseline_treefk=args.baseline_treefk,
        jax={},
        c_mujoco={},
    )
    result["jax"] = {name: [] for name in entries}
    for batch in batches:
        rows = time_functions(entries, robot, batch, args.repeats)
        for name, r in rows.items():
            result["jax"][name].append(r)
            print(
                f"{name:32s} batch {batch:7d}: {r['rate']:10.4g} postures/s "
                f"({r['us_per_posture']:.2f} us each), compile {r['compile_s']:.1f} s",
                flush=True,
            )
    result["load_avg_after"] = os.getloadavg()
    try:  # peak device memory over all batches (GPU backends report it; CPU does not)
        result["peak_bytes"] = float(jax.devices()[0].memory_stats()["peak_bytes_in_use"])
    except Exception:  # noqa: BLE001
        result["peak_bytes"] = None
    if not args.skip_c:
        for mode in ("geom_distance", "collision"):
            result["c_mujoco"][mode] = {}
            for workers in sorted({1, args.workers}):
                rate = c_mujoco_rate(robot, world, mode, args.c_seconds, workers)
                result["c_mujoco"][mode][str(workers)] = rate
                print(f"C MuJoCo kinematics + {mode:13s} {workers:3d} process(es): {rate:10.4g} postures/s", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"throughput_{plat}.json").write_text(json.dumps(result, indent=2))
    print()
    print(markdown(result))
    plot(result, out / f"throughput_{plat}.png")
    print(f"\nwrote {out / f'throughput_{plat}.json'} and {out / f'throughput_{plat}.png'}")
    return result


if __name__ == "__main__":
    main()
