"""Benchmark: where a full-cost evaluation's time goes (an ablation, plus XLA's cost model).

The five-term cost of ``benchmarks/throughput.py`` (home, collision, position,
orientation, pointing on the iCub table scene) is timed whole, then with each
term left out, then each term alone, and the kinematics pass by itself (with
and without the contact distances). Every variant is ``jit(vmap(f))`` over the
same batch and returns one number per posture, so they differ only in the work
done (XLA removes what a variant does not use); they are compiled and timed
interleaved, one call of each per round, by ``benchmarks/throughput.py``'s
``compile_function`` and ``time_compiled``, and the medians reported. For each variant the table
also gives XLA's own estimate of its floating-point operations and bytes
accessed per posture (``compiled.cost_analysis()``), which do not depend on
the machine's load, and the rate those imply.

Outputs: the Markdown table (printed) and ``profile_cost_<platform>.json`` in
``--out`` (default ``benchmarks/results``).

Usage::

    python benchmarks/profile_cost.py                   # batch 3000 (CPU size)
    python benchmarks/profile_cost.py --batch 1000000   # a GPU
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))


def variants(robot, world) -> dict:
    """name -> ``f(q) -> ()``: the full cost, leave-one-out, each term alone, and kinematics."""
    import jax.numpy as jnp
    from throughput import full_cost

    import ngik_jax as nj
    from ngik_jax.geometry import kinematics

    cost = full_cost(robot)
    names = list(cost.names)

    def of(c):
        return lambda q: c.evaluate(kinematics.forward(robot, q, world, contacts=c.needs_contacts), q, world).total

    out = {"full cost": of(cost)}
    for n in names:
        out[f"without {n}"] = of(nj.compose(**{k: cost.terms[k] for k in names if k != n}))
    for n in names:
        out[f"{n} alone"] = of(nj.compose(**{n: cost.terms[n]}))
    out["kinematics (frames, no contacts)"] = lambda q: jnp.sum(
        kinematics.forward(robot, q, world, contacts=False).frame_pos
    )
    out["kinematics + contact distances"] = lambda q: jnp.sum(kinematics.forward(robot, q, world).contact_dist)
    return out


def cost_model(compiled, batch: int) -> tuple[float | None, float | None]:
    """XLA's (flops, bytes accessed) per posture, None where the backend gives none."""
    try:
        ca = compiled.cost_analysis()
    except Exception:
        return None, None
    if isinstance(ca, list | tuple):
        ca = ca[0] if ca else {}
    if not ca:
        return None, None
    f, b = ca.get("flops"), ca.get("bytes accessed")
    return (None if f is None else float(f) / batch), (None if b is None else float(b) / batch)


def kernel_count(compiled) -> int | None:
    """Kernels one call launches: the fusions, library calls and other top-level ops of the program's entry
    computation (its optimized HLO), None where the backend gives no text."""
    try:
        text = compiled.as_text()
    except Exception:
        return None
    entry = text[text.find("\nENTRY") :]
    entry = entry[: entry.find("\n}")]
    skip = ("parameter(", "constant(", "get-tuple-element(", "tuple(", "bitcast(")
    return sum(1 for line in entry.splitlines()[1:] if " = " in line and not any(k in line for k in skip))


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=7, help="interleaved timing rounds (median)")
    ap.add_argument("--scene", default="table")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = ap.parse_args(argv)
    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # compiles kept across runs (import ngik_jax leaves the cache off)

    import jax
    from throughput import compile_function, time_compiled

    import ngik_jax as nj

    robot = nj.robots.icub(args.scene)
    world = nj.default_world(robot)
    comp = {}
    for name, f in variants(robot, world).items():
        comp[name] = compile_function(jax.jit(jax.vmap(f)), robot, args.batch)
        print(f"compiled {name} in {comp[name][2]:.1f} s", flush=True)
    rows = time_compiled(comp, args.batch, args.repeats)
    full = rows["full cost"]["median_s"]
    for name, r in rows.items():
        flops, nbytes = cost_model(comp[name][0], args.batch)
        r.update(
            flops=flops,
            bytes=nbytes,
            ns_per_posture=r["median_s"] / args.batch * 1e9,
            share_of_full=r["median_s"] / full,
            kernels=kernel_count(comp[name][0]),
        )
        r["gflops_achieved"] = None if flops is None else flops * r["rate"] / 1e9
        r["gbytes_per_s"] = None if nbytes is None else nbytes * r["rate"] / 1e9

    dev = jax.devices()[0]
    g = lambda x, f: "" if x is None else f.format(x)
    lines = [
        f"Where the full cost's time goes: {robot.name}, {len(robot.pairs.geom1)} contact pairs, batch {args.batch}, "
        f"{dev.platform}: {getattr(dev, 'device_kind', '')}, median of {args.repeats} interleaved rounds",
        "",
        "| variant | postures/s | ns a posture | time / full cost | XLA flops a posture | XLA bytes a posture "
        "| achieved GFLOP/s | achieved GB/s | kernels |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['rate']:.3g} | {r['ns_per_posture']:.1f} | {r['share_of_full']:.2f} | "
            f"{g(r['flops'], '{:.3g}')} | {g(r['bytes'], '{:.3g}')} | {g(r['gflops_achieved'], '{:.3g}')} | "
            f"{g(r['gbytes_per_s'], '{:.3g}')} | {g(r['kernels'], '{}')} |"
        )
    table = "\n".join(lines)
    print("\n" + table)
    result = dict(
        provenance=provenance(),
        device=f"{dev.platform}: {getattr(dev, 'device_kind', '')}",
        platform=dev.platform,
        batch=args.batch,
        repeats=args.repeats,
        scene=args.scene,
        cpu_count=os.cpu_count(),
        python=platform.python_version(),
        jax_version=jax.__version__,
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        load=os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        rows=rows,
        table=table,
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"profile_cost_{dev.platform}.json"
    path.write_text(json.dumps(result, indent=2))
    print(f"\nwrote {path}")
    return result


if __name__ == "__main__":
    main()
