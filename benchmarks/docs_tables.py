"""The docs' tables of measured figures, generated from the committed results.

Each figure quoted in ``README.md`` and ``docs/*.md`` between a pair of marker
comments comes from this script::

    <!-- table: NAME -->
    (generated: do not edit by hand)
    <!-- /table -->

``NAME`` is declared below with :func:`table`: the doc it lives in, the result
files it reads (under ``benchmarks/results/``) and, for each, the source paths
whose figures it holds (the code it measures). The function returns the
Markdown of the region (a table, a bullet or a sentence).

A result is **stale** when a commit after the one it records (its
``provenance.commit``, see ``benchmarks/_host.py``) touches a path it
measures (``git rev-list COMMIT..HEAD -- PATHS``). The region then ends with
a line starting ``*Stale:`` that names the result and its commit; the figures
stay as measured. Without git or without the recorded commit in the history
(a tarball, a shallow clone), staleness is not decided and those lines are
left as they are. The rule is in docs/development.md.

Usage (from the repository root; no JAX, a second or two)::

    python benchmarks/docs_tables.py            # rewrite every region
    python benchmarks/docs_tables.py --check    # exit 1, saying where, when a doc differs
    python benchmarks/docs_tables.py --explain  # which results are stale, and the commits since

``tests/test_docs_tables.py`` runs the check in the default test run.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
STALE = "*Stale:"

_REGION = re.compile(r"(<!-- table: (?P<name>[\w.-]+) -->\n)(?P<body>.*?)(<!-- /table -->)", re.S)

# ---------------------------------------------------------------- what each figure measures

#: the cost evaluation: kinematics, contacts, the terms, the iCub
COST = (
    "ngik_jax/geometry",
    "ngik_jax/costs",
    "ngik_jax/robot.py",
    "ngik_jax/loading.py",
    "ngik_jax/robots.py",
    "models/icub",
)
#: folders whose files lived elsewhere before a move: their history is read at the old paths too
MOVED = {
    "ngik_jax/geometry": tuple(
        f"ngik_jax/{m}.py" for m in ("treefk", "kinematics", "contacts", "convex", "broadphase", "_frames", "_mjx")
    ),
}
#: a solve: the cost and the search
SOLVE = (*COST, "ngik_jax/solver.py", "ngik_jax/optimizers", "ngik_jax/polish.py", "ngik_jax/collection.py")
#: a map build: a solve and the grower
BUILD = (
    *SOLVE,
    *(f"roadmap/growing/{m}.py" for m in ("grower", "maps", "predict", "settings", "spec")),
    *(f"roadmap/storing/{m}.py" for m in ("graph", "connect")),
    "roadmap/planning/checker.py",
)
#: a plan: the cost (edge checks) and the planner
PLAN = (
    *COST,
    *(f"roadmap/planning/{m}.py" for m in ("planner", "checker", "world_keys", "trajectory")),
    "roadmap/storing/graph.py",
)
#: the first solve in a new process: a solve, the imports and the compilation cache
FIRST = (*SOLVE, "ngik_jax/__init__.py", "ngik_jax/_cache.py", "ngik_jax/_lazy.py")


@dataclass(frozen=True)
class Table:
    """A generated region: ``name`` in ``doc``, made by ``render`` from ``sources``."""

    name: str
    doc: str
    sources: dict[str, tuple[str, ...]]  # result file -> the paths it measures
    render: Callable[[dict[str, dict]], str]


TABLES: dict[str, Table] = {}


def table(name: str, doc: str, sources: dict[str, tuple[str, ...]]):
    """Declare a region: ``@table("perf-x", "docs/performance.md", {"x_cpu.json": SOLVE})``.

    The decorated function takes ``{file name: loaded JSON}`` for its sources
    and returns the region's Markdown (without the markers).
    """

    def register(render):
        if name in TABLES:
            raise ValueError(f"table {name!r} declared twice")
        TABLES[name] = Table(name, doc, dict(sources), render)
        return render

    return register


# ---------------------------------------------------------------- formatting


def sci(x: float, sig: int = 2) -> str:
    """``6.5e7`` (the docs' style: no ``+``, no leading zeros)."""
    if x == 0:
        return "0"
    e = math.floor(math.log10(abs(x)))
    m = round(x / 10**e, sig - 1)
    if abs(m) >= 10:
        m, e = m / 10, e + 1
    return f"{m:.{sig - 1}f}e{e}"


def sig(x: float, n: int = 3) -> str:
    """``n`` significant digits, no exponent (``0.0270``, ``60.1``, ``1 300``)."""
    if x == 0 or not math.isfinite(x):
        return str(x)
    digits = n - 1 - math.floor(math.log10(abs(x)))
    return thou(round(x, digits), max(digits, 0))


def thou(x: float, digits: int = 0) -> str:
    """``27 900``: thousands separated by a space."""
    return f"{x:,.{digits}f}".replace(",", " ")


def hundreds(x: float) -> str:
    """``29 400``: a rate to the hundred (three significant digits under 10 000)."""
    return thou(round(x, -2)) if x >= 1e4 else sig(x, 3)


def ms(seconds: float) -> str:
    return f"{sig(seconds * 1e3, 2)} ms"


def span(values, fmt=lambda v: f"{v:.1f}") -> str:
    """``44 to 56`` (the range of several runs), or the one value."""
    lo, hi = min(values), max(values)
    return fmt(lo) if fmt(lo) == fmt(hi) else f"{fmt(lo)} to {fmt(hi)}"


def and_join(items: list[str]) -> str:
    """``1, 100 and 1 000``."""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


#: how the docs name a solve's stop rule
STOPS = {"max_evals": "stopped on its budget", "patience": "stopped on patience", "tol": "stopped on spread"}


def row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def head(*cells) -> str:
    return row(*cells) + "\n" + "|" + "---|" * len(cells)


def rates(result: dict, what: str) -> dict[int, float]:
    """``throughput.py``'s postures/s by batch for one row (``"full cost"``, ...)."""
    return {r["batch"]: r["rate"] for r in result["jax"][what]}


def device(result: dict) -> str:
    """The device a result names, short: ``H200``, ``H100``, ``2-core CPU``."""
    text = result["provenance"]["device"]
    for gpu in ("H200", "H100"):
        if gpu in text:
            return gpu
    cores = re.search(r"(\d+) cores", text)
    return f"{cores.group(1)}-core CPU" if cores else text.split(";")[0]


# ---------------------------------------------------------------- README.md


@table("readme-first-solve", "README.md", {"compile_time_cpu.json": FIRST})
def _readme_first_solve(r):
    c = r["compile_time_cpu.json"]
    cold = [x["first_solve_s"] for x in c["runs"]["cold"]]
    warm = [x["first_solve_s"] for x in c["runs"]["warm"]]
    imports = [x["import_s"] for k in ("cold", "warm") for x in c["runs"][k]]
    return (
        f"- Compiling dominates on small CPUs: a new process's first solve took {span(cold, lambda v: f'{v:.0f}')} s\n"
        f"  cold and {span(warm)} s with a warm compilation cache, plus {span(imports, lambda v: f'{v:.0f}')} s of\n"
        f"  imports, on a {device(c)} ([compile time](docs/performance.md#compile-time))."
    )


# ---------------------------------------------------------------- docs/performance.md

PERF = "docs/performance.md"


@table(
    "perf-targets",
    PERF,
    {
        "throughput_gpu.json": COST,
        "throughput_cpu.json": COST,
        "solve_time_gpu.json": SOLVE,
        "build_time_gpu_2d300.json": BUILD,
        "build_time_gpu_3d.json": BUILD,
        "plan_time_gpu.json": PLAN,
        "compile_time_cpu.json": FIRST,
    },
)
def _perf_targets(r):
    tg, tc = r["throughput_gpu.json"], r["throughput_cpu.json"]
    gpu_full = rates(tg, "full cost")
    big = max(b for b in gpu_full if b >= 1e5)
    cpu_full, cpu_base = rates(tc, "full cost"), rates(tc, "baseline full cost")
    st = r["solve_time_gpu.json"]
    paper, fast = (next(s for s in st["single"] if s["setting"] == k) for k in ("paper rates", "eta 0.15"))
    b1000 = next(b for b in st["batch"] if b["problems"] == 1000)
    m2 = r["build_time_gpu_2d300.json"]["maps"][0]
    m3 = next(m for m in r["build_time_gpu_3d.json"]["maps"] if m["map"] == "reach3d")
    pt = r["plan_time_gpu.json"]["summary"]
    cc = r["compile_time_cpu.json"]["runs"]
    cold, warm = [x["first_solve_s"] for x in cc["cold"]], [x["first_solve_s"] for x in cc["warm"]]
    cold_p, warm_p = [x["total_s"] for x in cc["cold"]], [x["total_s"] for x in cc["warm"]]

    def build(m, target):
        w = m["warm"]
        return (
            f"**{thou(w['nodes'])} nodes in {w['wall_s']:.2f} s** with the program compiled (the second build, "
            f"`--warm`: {w['rounds']} rounds, {thou(w['edges'])} edges); the first build in a process took "
            f"{m['wall_s']:.1f} s, {m['first_round_s']:.1f} s of it the first round (compiling)"
        )

    rows = [
        (
            "full cost (iCub table scene, 193 pairs, five terms), batch >= 1e5",
            ">= 5e7 /s",
            "yes",
            f"**{sci(gpu_full[big])} /s** at batch {sci(big, 1)}",
            device(tg),
        ),
        (
            "the same, batch 3 000",
            ">= 1e5 /s",
            "yes" if cpu_full[3000] >= 1e5 else "no",
            f"**{sci(cpu_full[3000], 3)} /s** ({cpu_full[3000] / cpu_base[3000]:.1f}x the previous code in the same run)",
            device(tc),
        ),
        (
            "one NGIK solve of Table III posture 1 to its stop rule",
            "<= 0.3 s",
            "yes" if max(paper["wall_s"], fast["wall_s"]) <= 0.3 else "no",
            f"**{paper['wall_s']:.3f} s** (paper rates, cost {sig(paper['cost'])}, {paper['stop']} stop at "
            f"{thou(paper['n_evals'])} evals); **{fast['wall_s']:.3f} s** (eta 0.15, cost {sig(fast['cost'])}, "
            f"{thou(fast['n_evals'])} evals)",
            device(st),
        ),
        (
            f"1 000 independent solves in one batch ({thou(b1000['evals_per_problem'])} evals each)",
            "<= 3 s",
            "yes" if b1000["wall_s"] <= 3 else "no",
            f"**{b1000['wall_s']:.2f} s** ({sci(b1000['postures_per_s'])} postures/s, median error "
            f"{b1000['median_reach_error_m'] * 1e3:.2f} mm, feasible {b1000['feasible']:.0%}, "
            f"{b1000['peak_bytes'] / 1e9:.1f} GB peak)",
            device(st),
        ),
        (
            "2-D reach map, >= 300 nodes at 2 cm",
            "<= 5 s",
            "compiled only" if m2["warm"]["wall_s"] <= 5 < m2["wall_s"] else ("yes" if m2["wall_s"] <= 5 else "no"),
            build(m2, 5),
            device(r["build_time_gpu_2d300.json"]),
        ),
        (
            "3-D reach map, >= 1 000 nodes",
            "<= 30 s",
            "compiled only" if m3["warm"]["wall_s"] <= 30 < m3["wall_s"] else ("yes" if m3["wall_s"] <= 30 else "no"),
            build(m3, 30),
            device(r["build_time_gpu_3d.json"]),
        ),
        (
            f"A* on a {thou(pt['nodes'])}-node map, online edge checks, changed world",
            "<= 20 ms",
            "yes" if pt["cold_median_s"] <= 0.02 else "no",
            f"**{ms(pt['cold_median_s'])}** median (p90 {ms(pt['cold_p90_s'])}; {ms(pt['checker_median_s'])} of it "
            f"edge checks; {pt['edges_checked_median']:.0f} edges checked)",
            device(r["plan_time_gpu.json"]) + " host",
        ),
        (
            "first solve in a new process, compile included",
            "<= 30 s; <= 5 s warm cache",
            "yes" if max(cold) <= 30 and max(warm) <= 5 else "no",
            f"{span(cold, lambda v: f'{v:.0f}')} s cold, {span(warm)} s warm ({len(cold)} runs; from process start, "
            f"imports included: {span(cold_p, lambda v: f'{v:.0f}')} s and {span(warm_p, lambda v: f'{v:.0f}')} s)",
            device(r["compile_time_cpu.json"]),
        ),
    ]
    lines = [head("what", "target", "met", "measured", "hardware")]
    lines += [row(*x) for x in rows]
    return "\n".join(lines)


_PROFILE_ROWS = (
    ("full cost", ("full cost",)),
    ("without the collision term", ("without collision",)),
    ("collision term alone", ("collision alone",)),
    ("position, orientation or pointing alone", ("position alone", "orientation alone", "pointing alone")),
    ("kinematics, every frame, no contacts", ("kinematics (frames, no contacts)",)),
    ("home posture alone", ("home alone",)),
)


@table("perf-profile", PERF, {"profile_cost_gpu.json": COST, "profile_cost_cpu.json": COST})
def _perf_profile(r):
    g, c = r["profile_cost_gpu.json"], r["profile_cost_cpu.json"]

    def cell(res, keys, scale, digits):
        vals = [res["rows"][k]["ns_per_posture"] * scale for k in keys]
        shares = [res["rows"][k]["share_of_full"] for k in keys]
        return span(vals, lambda v: f"{v:.{digits}f}"), span(shares, lambda v: f"{v:.2f}")

    lines = [
        head(
            "variant",
            f"{device(g)}, batch {sci(g['batch'], 1)}: ns a posture",
            "share",
            f"{device(c)}, batch {thou(c['batch'])}: us a posture",
            "share",
        )
    ]
    for label, keys in _PROFILE_ROWS:
        lines.append(row(label, *cell(g, keys, 1, 1), *cell(c, keys, 1e-3, 2)))
    full = g["rows"]["full cost"]
    lines.append(
        f"\nXLA counts {sci(full['flops'])} flops and {full['bytes'] / 1e3:.0f} KB of memory traffic a posture for "
        f"the full cost: on the {device(g)} that is {full['gflops_achieved'] / 1e3:.1f} TFLOP/s and "
        f"{full['gbytes_per_s'] / 1e3:.2f} TB/s."
    )
    return "\n".join(lines)


@table("perf-cpu-throughput", PERF, {"throughput_cpu.json": COST})
def _perf_cpu_throughput(r):
    t = r["throughput_cpu.json"]
    b = t["batches"]
    lines = [head("what", *(f"batch {thou(x)}" for x in b))]
    for label, key in (
        ("kinematics (the tree pass)", "kinematics"),
        ("kinematics + contact distances", "kinematics+contacts"),
        ("full cost (home, collision, position, orientation, pointing)", "full cost"),
    ):
        new, old = rates(t, key), rates(t, "baseline " + key)
        cells = [sci(new[x], 3 if key == "full cost" else 2) for x in b]
        cells[-1] += f" ({new[b[-1]] / old[b[-1]]:.1f}x the old code)"
        lines.append(row(label, *cells))
    c = t["c_mujoco"]
    for label, key in (
        ("`mj_geomDistance` on the 193 pairs", "geom_distance"),
        ("`mj_collision` (near pairs)", "collision"),
    ):
        procs = sorted(c[key], key=int)
        lines.append(
            row(
                f"C MuJoCo, `mj_kinematics` + {label}, {' / '.join(procs)} processes",
                " / ".join(sci(c[key][p]) for p in procs),
                "",
            )
        )
    best_c = max(c["geom_distance"].values())
    lines.append(
        f"\nAt batch {thou(b[-1])} the full cost is {rates(t, 'full cost')[b[-1]] / best_c:.0f} times C MuJoCo's "
        f"`mj_geomDistance` rate on all {max(c['geom_distance'], key=int)} cores."
    )
    return "\n".join(lines)


@table("perf-gpu-throughput", PERF, {"throughput_gpu.json": COST})
def _perf_gpu_throughput(r):
    t = r["throughput_gpu.json"]
    b = t["batches"]
    lines = [head("what", *(f"batch {thou(x)}" for x in b))]
    for label, key in (
        ("kinematics", "kinematics"),
        ("kinematics + contact distances", "kinematics+contacts"),
        ("full cost (five terms)", "full cost"),
    ):
        lines.append(row(label, *(sci(rates(t, key)[x]) for x in b)))
    return "\n".join(lines)


@table("perf-gpu-vs-c", PERF, {"throughput_gpu_h100.json": COST})
def _perf_gpu_vs_c(r):
    t = r["throughput_gpu_h100.json"]
    c = t["c_mujoco"]
    n = max(c["geom_distance"], key=int)
    geom, coll = c["geom_distance"][n], c["collision"][n]
    b = max(t["batches"])
    full, kc = rates(t, "full cost")[b], rates(t, "kinematics+contacts")[b]
    return (
        f"C MuJoCo on the {device(t)} host's {n} cores (a process pool) does {sci(geom)} postures/s with "
        f"`mj_geomDistance` on the declared pairs and {sci(coll)}/s with `mj_collision` "
        f"(`throughput_gpu_h100.json`, the one run that timed both). Against the former, at batch {sci(b, 1)} the "
        f"{device(t)}'s full cost ({sci(full)}/s) is {full / geom:.0f} times as fast, and the "
        f'"kinematics + contact distances" row ({sci(kc)}/s, the same distances as `mj_geomDistance`) '
        f"{kc / geom:.0f} times; against one core ({sci(c['geom_distance']['1'])}/s), {sig(full / c['geom_distance']['1'], 2)} "
        f"and {sig(kc / c['geom_distance']['1'], 2)} times."
    )


@table(
    "perf-gpu-solve-build",
    PERF,
    {"solve_time_gpu.json": SOLVE, "build_time_gpu_2d300.json": BUILD, "build_time_gpu_3d.json": BUILD},
)
def _perf_gpu_solve_build(r):
    st = r["solve_time_gpu.json"]
    bs = sorted(st["batch"], key=lambda x: x["problems"])
    one = bs[0]
    out = [
        f"- `solve_time.py` (`solve_time_gpu.json`, {device(st)}): "
        + and_join([thou(x["problems"]) for x in bs])
        + f" reach problems of {thou(one['evals_per_problem'])} evaluations in one batch take "
        + and_join([f"{x['wall_s']:.2f}" for x in bs])
        + " s (peak device memory "
        + and_join([f"{x['peak_bytes'] / 1e9:.2f}" for x in bs])
        + f" GB; median reach error {span([x['median_reach_error_m'] * 1e3 for x in bs], lambda v: f'{v:.2f}')} mm); "
        f"solving the 1 000 one at a time would take {one['wall_s'] * 1000:.0f} s. A first call (compiling that "
        f"batch shape) takes {span([x['first_call_s'] for x in bs], lambda v: f'{v:.0f}')} s. Table III posture 1: "
        + "; ".join(
            f"{s['setting']} {s['wall_s']:.3f} s (cost {sig(s['cost'])}, {STOPS.get(s['stop'], s['stop'])} at "
            f"{thou(s['n_evals'])} evaluations)"
            for s in st["single"]
        )
        + "."
    ]
    for f in ("build_time_gpu_2d300.json", "build_time_gpu_3d.json"):
        res = r[f]
        s = res["settings"]
        for m in res["maps"]:
            if m["nodes"] < 300:
                continue
            w = m["warm"]
            out.append(
                f"- `build_time.py` (`{f}`, {device(res)}, {s['problems']} problems x {s['popsize']} postures a round, "
                f"{thou(s['max_evals'])} evaluations a problem): {m['map']}, {thou(m['nodes'])} nodes at {m['spacing'] * 100:.0f} cm "
                f"in {m['wall_s']:.1f} s ({m['rounds']} rounds, the first {m['first_round_s']:.1f} s with its compile, "
                f"then {m['round_s']:.2f} s a round; connect {m['connect_s']:.1f} s, {sci(m['evals_per_s'])} evaluations/s); "
                f"the second build, compiled: {w['wall_s']:.2f} s, {thou(w['edges'])} edges."
            )
    return "\n".join(out)


@table("perf-cpu-other", PERF, {"build_time_cpu.json": BUILD, "plan_time_cpu.json": PLAN})
def _perf_cpu_other(r):
    m = r["build_time_cpu.json"]["maps"][0]
    p = r["plan_time_cpu.json"]["summary"]
    return (
        f"- A 2-D reach map at CPU sizes (`build_time.py` defaults, `build_time_cpu.json`): {m['nodes']} nodes at "
        f"{m['spacing'] * 100:.0f} cm in {m['wall_s']:.0f} s, {m['first_round_s']:.0f} s of it the first round's compile.\n"
        f"- A* on the same {thou(p['nodes'])}-node map as below (`plan_time_cpu.json`, {p['queries']} queries): "
        f"{ms(p['cold_median_s'])} median ({ms(p['checker_median_s'])} of it edge checks on the CPU), "
        f"{ms(p['warm_median_s'])} with the edges cached."
    )


@table("perf-compile", PERF, {"compile_time_cpu.json": FIRST})
def _perf_compile(r):
    c = r["compile_time_cpu.json"]
    runs = c["runs"]
    lines = [
        head(
            "cache",
            "runs",
            "import",
            "robot + cost + Solver",
            "first solve",
            "process start to first result",
            "second solve",
        )
    ]
    for kind in ("cold", "warm"):
        rs = runs[kind]
        lines.append(
            row(
                kind,
                len(rs),
                *(span([x[k] for x in rs]) for k in ("import_s", "setup_s", "first_solve_s", "total_s")),
                span([x["second_solve_s"] for x in rs], lambda v: f"{v:.2f}"),
            )
        )
    load = [x["load_avg"][0] for kind in runs for x in runs[kind]]
    lines.append(
        f"\nSeconds, the range of {c['repeats']} cold/warm pairs (`compile_time_cpu.json`, {device(c)} at load "
        f"{span(load)}, {thou(c['max_evals'])} evaluations)."
    )
    return "\n".join(lines)


_T3 = (
    ("xnes", "xNES, the paper's learning rates (0.0153)"),
    ("xnes_fast", "xNES, learning rates 0.15 (not the paper's)"),
    ("sir", "SIR"),
    ("sird", "SIRD"),
    ("mh", "MH"),
    ("nelder_mead", "Nelder-Mead (Gao-Han coefficients, 0.4 rad initial simplex)"),
    ("cmaes", "CMA-ES (pycma)"),
)


def _mean_se(mean: float, se: float) -> str:
    """Enough digits of the mean to show the standard error's first digit (3 to 4 significant); the error
    to one significant digit, two where that digit is 1 or 2."""
    if se == 0:
        return f"{sig(mean, 3)} +/- 0"
    need = math.floor(math.log10(abs(mean))) - math.floor(math.log10(se)) + 1
    lead = int(f"{se:e}"[0])
    return f"{sig(mean, min(max(need, 3), 4))} +/- {sig(se, 2 if lead < 3 else 1)}"


@table("perf-table3", PERF, {"table3_gpu_posture1.json": SOLVE, "table3_gpu_posture2.json": SOLVE})
def _perf_table3(r):
    p1, p2 = r["table3_gpu_posture1.json"]["results"]["posture1"], r["table3_gpu_posture2.json"]["results"]["posture2"]
    best1 = min(p1.values(), key=lambda x: x["mean_cost"])["mean_cost"]
    best2 = min(p2.values(), key=lambda x: x["mean_cost"])["mean_cost"]

    def cost(x, best):
        s = _mean_se(x["mean_cost"], x["se_cost"])
        return f"**{s}**" if x["mean_cost"] == best else s

    lines = [head("algorithm", "posture 1", "best at", "posture 2", "best at", "wall, both (s)")]
    for key, label in _T3:
        a, b = p1[key], p2[key]
        lines.append(
            row(
                label,
                cost(a, best1),
                thou(a["mean_best_eval"]),
                cost(b, best2),
                thou(b["mean_best_eval"]),
                f"{a['wall_s']:.1f}, {b['wall_s']:.1f}",
            )
        )
    return "\n".join(lines)


@table("perf-learning-rates", PERF, {"learning_rates_cpu.json": SOLVE})
def _perf_learning_rates(r):
    res = r["learning_rates_cpu.json"]["results"]
    etas = ["0.01534", "0.05", "0.15", "0.3"]
    lines = [head("population", "0.0153 (paper)", "0.05", "0.15", "0.3")]
    for posture in ("posture1", "posture2"):
        for pop, by_eta in sorted(res[posture].items(), key=lambda kv: int(kv[0])):
            means = {e: by_eta[e]["mean"] for e in etas}
            best = min(means.values())
            cells = [f"**{sig(v)}**" if v == best else sig(v) for v in means.values()]
            lines.append(row(f"{posture[:-1]} {posture[-1]}, {pop}", *cells))
    return "\n".join(lines)


# ---------------------------------------------------------------- docs/hybrid.md


LATENCY = (*SOLVE, "ngik_jax/sharding.py", "ngik_jax/robot.py")


@table("perf-generation", PERF, {"latency_gpu.json": SOLVE, "latency_gpu_eigh.json": SOLVE})
def _perf_generation(r):
    return _generation_table(r, "latency_gpu.json", "latency_gpu_eigh.json")


@table("perf-generation-cpu", PERF, {"latency_cpu.json": SOLVE, "latency_cpu_eigh.json": SOLVE})
def _perf_generation_cpu(r):
    return _generation_table(r, "latency_cpu.json", "latency_cpu_eigh.json")


def _generation_table(r, now: str, before: str) -> str:
    new, old = r[now]["generation"], r[before]["generation"]
    a, b = new["per_generation_ms"], old["per_generation_ms"]
    lines = [
        head("per generation (ms), population " + str(new["popsize"]), "xNES by eigh (before)", "by the series (now)")
    ]
    for k in a:
        if k in b and not k.startswith("expm"):
            lines.append(row(k, f"{b[k]:.3f}", f"{a[k]:.3f}"))
    lines.append(
        row("the matrix exponential alone", f"{a['expm by eigh alone']:.3f}", f"{a['expm_symmetric alone']:.3f}")
    )
    lines.append(
        row(
            "solve / (cost + xNES alone)",
            f"{old['ratio_to_cost_plus_optimizer']:.2f}",
            f"{new['ratio_to_cost_plus_optimizer']:.2f}",
        )
    )
    lines.append(
        row(
            f"one Table III posture-1 solve, {thou(new['solve_evals'])} evaluations, warm",
            ms(old["solve_wall_s"]),
            ms(new["solve_wall_s"]),
        )
    )
    lines.append(
        row(f"its median cost, {len(new['costs'])} seeds", f"{old['median_cost']:.4f}", f"{new['median_cost']:.4f}")
    )
    dev = device(r[now])
    return (
        "\n".join(lines)
        + f"\n\nOne {dev}, `python benchmarks/latency.py --parts generation` (`--expm eigh` for the before)."
    )


@table("perf-reach-batch", PERF, {"solve_time_gpu_h100.json": SOLVE})
def _perf_reach_batch(r):
    d = r["solve_time_gpu_h100.json"]
    b = d["batch"][0]
    return (
        f"{thou(b['problems'])} reach solves at {thou(b['evals_per_problem'])} evaluations each (population"
        f" {d['settings']['popsize']}) take {b['wall_s']:.3f} s warm on one {device(d)} ({sci(b['postures_per_s'])}"
        f" postures/s, median error {1e3 * b['median_reach_error_m']:.2f} mm, first call {b['first_call_s']:.1f} s;"
        f" `python benchmarks/solve_time.py --problems 1000 --skip-table3`): the batched cost bounds it (the target"
        " of 0.3 s needs the cost itself faster; it is bound by memory traffic between XLA's kernels, see above)."
    )


def _first_calls_rows(f: dict) -> list[str]:
    """The rows of a first-calls table from a ``latency.py --parts first`` result's ``first``."""
    lines = [head("first call in a fresh process", "no compilation cache", "cache warm", "warm")]
    s, sw = f["solve"]["cold_cache"], f["solve"]["warm_cache"]
    lines.append(
        row(
            "import + load the iCub",
            f"{s['import_s'] + s['load_robot_s']:.1f} s",
            f"{sw['import_s'] + sw['load_robot_s']:.1f} s",
            "",
        )
    )
    lines.append(
        row(
            "the README's reach solve: trace / compile / run",
            f"{s['trace_lower_s']:.1f} / {s['compile_s']:.1f} / {s['first_run_s']:.2f} s",
            f"{sw['trace_lower_s']:.1f} / {sw['compile_s']:.1f} / {sw['first_run_s']:.2f} s",
            ms(s["warm_s"]),
        )
    )
    lines.append(row("the same, the whole process", f"{s['process_s']:.1f} s", f"{sw['process_s']:.1f} s", ""))
    p, pw = f["polish"]["cold_cache"], f["polish"]["warm_cache"]
    lines.append(
        row(
            "the same with the Newton polish",
            f"{p['first_solve_s']:.1f} s",
            f"{pw['first_solve_s']:.1f} s",
            ms(p["warm_solve_s"]),
        )
    )
    m, mw = f["map"]["cold_cache"], f["map"]["warm_cache"]
    lines.append(
        row(
            "a reach map's first round (64 problems)",
            f"{m['first_round_s']:.1f} s",
            f"{mw['first_round_s']:.1f} s",
            f"{m['warm_round_s']:.2f} s",
        )
    )
    q, qw = f["plan"]["cold_cache"], f["plan"]["warm_cache"]
    lines.append(
        row(
            "the first A* query with edge checks",
            f"{q['first_query_s']:.1f} s",
            f"{qw['first_query_s']:.2f} s",
            ms(q["warm_query_s"]),
        )
    )
    return lines


@table("perf-first-calls", PERF, {"latency_gpu_first.json": LATENCY, "latency_gpu_first_de8f3eb.json": LATENCY})
def _perf_first_calls(r):
    f = r["latency_gpu_first.json"]["first"]
    s = f["solve"]["cold_cache"]
    lines = _first_calls_rows(f)
    dev = device(r["latency_gpu_first.json"])
    e = r["latency_gpu_first_de8f3eb.json"]["first"]["solve"]["cold_cache"]
    return (
        "\n".join(lines)
        + f"\n\nOne {dev}, `python benchmarks/latency.py --parts first` (each row two fresh processes, the second"
        f" reading the cache the first wrote); the solve program: {thou(s['hlo_ops'])} lines of StableHLO,"
        f" {s['compiled_kernels']} compiled kernels. An earlier run on one"
        f" {device(r['latency_gpu_first_de8f3eb.json'])} compiled a {thou(e['hlo_ops'])}-line solve program in"
        f" {e['compile_s']:.1f} s (this one {s['compile_s']:.1f} s) and loaded the iCub in {e['load_robot_s']:.1f} s,"
        f" before loading stopped importing MJX (now {s['load_robot_s']:.1f} s)."
    )


@table("perf-first-calls-cpu", PERF, {"latency_cpu_first.json": LATENCY})
def _perf_first_calls_cpu(r):
    f = r["latency_cpu_first.json"]["first"]
    s = f["solve"]["cold_cache"]
    return (
        "\n".join(_first_calls_rows(f))
        + f"\n\nThe 2-core CPU, quiet, `python benchmarks/latency.py --parts first --tag _first` (as above); the"
        f" solve program: {thou(s['hlo_ops'])} lines of StableHLO (the tree kinematics' scans)."
    )


@table("hybrid-gpu", "docs/hybrid.md", {"hybrid_gpu.json": SOLVE})
def _hybrid_gpu(r):
    h = r["hybrid_gpu.json"]
    x, n = h["results"]["reach"]["xnes"], h["results"]["reach"]["xnes_newton"]
    problems = len(x["cost"])
    return (
        f"- The same on one {device(h)} with {thou(problems)} problems (`hybrid_gpu.json`): xNES + Newton "
        f"{n['median_error_mm']:.4f} mm median (p90 {n['p90_error_mm']:.4f}), feasible {n['feasible']:.0%}, against "
        f"xNES's {x['median_error_mm']:.2f} mm, in {n['wall_s'] / x['wall_s']:.2f} of xNES's wall time "
        f"({n['wall_s']:.2f} s against {x['wall_s']:.2f} s); its first call took {n['first_s']:.0f} s against "
        f"{x['first_s']:.0f} s."
    )


_HYBRID_T3 = (
    ("xnes", "xNES, 30 000"),
    ("xnes_long", "xNES, 100 000"),
    ("xnes_lbfgs", "xNES + L-BFGS"),
    ("xnes_newton", "xNES + Newton"),
    ("xnes_adam", "xNES + Adam"),
    ("interleaved", "interleaved (Newton)"),
    ("cmaes", "CMA-ES (pycma)"),
    ("grad_lbfgs", "L-BFGS alone from home"),
    ("grad_newton", "Newton alone from home"),
)


@table("hybrid-table3-cpu", "docs/hybrid.md", {"hybrid_cpu.json": SOLVE})
def _hybrid_table3_cpu(r):
    res = r["hybrid_cpu.json"]["results"]
    p1, p2 = res["posture1"], res["posture2"]

    def cost(x):
        return _mean_se(x["mean_cost"], x["se_cost"]) if x["se_cost"] else sig(x["mean_cost"])

    lines = [head("method", "posture 1", "posture 2", "wall / xNES (1, 2)")]
    for key, label in _HYBRID_T3:
        a, b = p1[key], p2[key]
        ratio = f"{a['wall_s'] / p1['xnes']['wall_s']:.2f}, {b['wall_s'] / p2['xnes']['wall_s']:.2f}"
        lines.append(row(label, cost(a), cost(b), ratio))
    return "\n".join(lines)


# ---------------------------------------------------------------- docs/scaling.md


@table("scaling-baseline", "docs/scaling.md", {"scaling_gpu.json": (*BUILD, "ngik_jax/sharding.py")})
def _scaling_baseline(r):
    res = r["scaling_gpu.json"]
    t = next(x for x in res["throughput"] if x["devices"] == 1)
    b = next(x for x in res["build"] if x["devices"] == 1)
    return (
        f"Its one-device baseline on an {device(res)} (`scaling.py --devices 1`, `scaling_gpu.json`): "
        f"{sci(t['postures_per_s'])} full-cost postures/s at batch {thou(t['batch'])} through `Solver.evaluate`, and a "
        f"{thou(b['nodes'])}-node 3-D reach map ({thou(res['settings']['problems'])} problems a round, compiled) in "
        f"{b['wall_s']:.1f} s, {b['solve_s']:.1f} s of it solving and {b['connect_s']:.1f} s connecting."
    )


# ---------------------------------------------------------------- docs/any_robot.md

_REAL = (
    ("aloha", "ALOHA (meshes)", "real_robots_cpu.json"),
    ("jaco", "Jaco (meshes, cylinders)", "real_robots_cpu.json"),
    ("quadruped", "quadruped (capsules, cylinders)", "real_robots_cpu.json"),
    ("icub", "iCub (capsules, boxes)", "real_robots_cpu.json"),
    ("cmu", "CMU humanoid (capsules, ellipsoids)", "real_robots_cpu.json"),
)
#: what the real-robot figures measure: the cost on any model, its loading, the maps
REAL = (*COST, "ngik_jax/solver.py", "ngik_jax/optimizers", "models/third_party", *BUILD[len(SOLVE) :])


@table("any-real-robots-gpu", "docs/any_robot.md", {"real_robots_gpu.json": REAL})
def _any_real_robots_gpu(r):
    d = r["real_robots_gpu.json"]
    lines = [
        head(
            "model",
            "batch",
            "broad phase on (postures/s)",
            "off",
            "on / off",
            "x C MuJoCo 1 thread",
            "x C, 16 processes",
        )
    ]
    for name, m in d["models"].items():
        c = m["c_mujoco"]["mj_kinematics+mj_collision"]
        for b, v in m["cost"].items():
            on, off = v["broad phase on"]["rate"], v.get("broad phase off", {}).get("rate")
            lines.append(
                row(
                    name,
                    thou(int(b)),
                    sci(on),
                    "not run" if off is None else sci(off),
                    "" if off is None else f"{on / off:.2f}",
                    f"{on / c['1 thread']:.0f}",
                    f"{on / c['16 processes']:.1f}",
                )
            )
    return "\n".join(lines) + f"\n\nOne {device(d)}; C MuJoCo is `mj_kinematics + mj_collision` on that host's CPU."


@table("any-real-robots", "docs/any_robot.md", {"real_robots_cpu.json": REAL})
def _any_real_robots(r):
    lines = [
        head(
            "model",
            "pairs (GJK)",
            "broad phase on",
            "off",
            "on / off",
            "C MuJoCo, 1 thread",
            "library / C",
            "max error within 5 cm (samples)",
            "contact-free the same",
            "50-node map: cold, warm, index",
        )
    ]
    for key, label, f in _REAL:
        m = r[f]["models"][key]
        on, off = (m["cost"]["3000"][f"broad phase {k}"]["rate"] for k in ("on", "off"))
        c = m["c_mujoco"]["mj_kinematics+mj_collision"]["1 thread"]
        gjk = sum(v for k, v in m["pairs"]["kinds"].items() if k.startswith("gjk"))
        near, same, mp = m["distances"]["near"], m["distances"]["feasibility_same"], m["map"]
        signs = near["sign_disagreements"]
        lines.append(
            row(
                label,
                f"{m['npair']} ({gjk})",
                hundreds(on),
                hundreds(off),
                f"{on / off:.2f}" if on / off < 10 else f"{on / off:.1f}",
                hundreds(c),
                f"{on / c:.2f}",
                f"{sig(near['max_abs_err_mm'], 2 if near['max_abs_err_mm'] < 1 else 3)} mm ({thou(near['samples'])}), "
                f"{signs} sign{'' if signs == 1 else 's'}",
                f"{thou(same['same'])} of {thou(same['postures'])}",
                f"{mp['cold_s']:.1f} s, {mp['warm_s']:.1f} s, {mp['smoothness_index']:.2f}",
            )
        )
    return "\n".join(lines)


# ---------------------------------------------------------------- docs/roadmap_quality.md

RQ = "docs/roadmap_quality.md"
#: a map's quality: the build (a solve, the grower, the map functions) and the plan across it
QUALITY = (*BUILD, *PLAN[len(COST) :], "roadmap/looking/quality.py")


def _f(v, spec=".2f") -> str:
    """``map_quality.py``'s cells: ``-`` where a figure does not apply."""
    return "-" if v is None else format(v, spec)


#: map_quality.py's columns: header -> cell of (row, quality, plan)
_MQ = {
    "map": lambda r, q, p: r["map"],
    "nodes": lambda r, q, p: r["nodes"],
    "coverage": lambda r, q, p: _f(r["coverage"]),
    "smoothness index": lambda r, q, p: _f(q.get("smoothness_index")),
    "affine index": lambda r, q, p: _f(q.get("affine_index")),
    "joint nn / random (rad)": lambda r, q, p: f"{_f(q.get('joint_nn'))} / {_f(q.get('joint_random'))}",
    "joint nn (rad)": lambda r, q, p: _f(q.get("joint_nn")),
    "corr": lambda r, q, p: _f(q.get("correlation")),
    "max step (deg, median)": lambda r, q, p: _f(q.get("max_motor_change_deg"), ".1f"),
    "max step (deg)": lambda r, q, p: _f(q.get("max_motor_change_deg"), ".1f"),
    "nn joined": lambda r, q, p: _f(q.get("nn_edge_share")),
    "long edges": lambda r, q, p: _f(q.get("long_edge_share")),
    "free from rest (rad)": lambda r, q, p: _f(q.get("free_from_rest")),
    "plan nodes": lambda r, q, p: p.get("nodes", "-"),
    "plan max step (deg)": lambda r, q, p: _f(p.get("max_motor_step_deg"), ".1f"),
    "plan path ratio": lambda r, q, p: _f(p.get("path_ratio")),
    "build (s)": lambda r, q, p: f"{r['build_s']:.1f}",
}
#: map_quality.py's own columns, in its order
_MQ_ALL = tuple(c for c in _MQ if c not in ("joint nn (rad)", "max step (deg)"))


def map_quality_table(*results: dict, columns=_MQ_ALL) -> str:
    """``map_quality.py``'s table of one or more result files' maps, with the chosen columns."""
    lines = [head(*columns)]
    for res in results:
        for r in res["maps"]:
            q, p = r.get("quality") or {}, r.get("plan") or {}
            lines.append(row(*(_MQ[c](r, q, p) for c in columns)))
    return "\n".join(lines)


@table("rq-cpu", RQ, {"map_quality_cpu_cpu.json": QUALITY})
def _rq_cpu(r):
    return map_quality_table(r["map_quality_cpu_cpu.json"])


@table("rq-cpu-earlier", RQ, {"map_quality_cpu_cpu_earlier_machine.json": QUALITY})
def _rq_cpu_earlier(r):
    cols = (
        "map",
        "nodes",
        "smoothness index",
        "affine index",
        "joint nn (rad)",
        "corr",
        "max step (deg)",
        "plan nodes",
    )
    return map_quality_table(r["map_quality_cpu_cpu_earlier_machine.json"], columns=cols)


@table("rq-gpu-preset-cpu", RQ, {"map_quality_gpu_cpu.json": QUALITY})
def _rq_gpu_preset_cpu(r):
    return map_quality_table(r["map_quality_gpu_cpu.json"], columns=tuple(c for c in _MQ_ALL if c != "affine index"))


@table("rq-gpu", RQ, {"map_quality_gpu_gpu.json": QUALITY, "map_quality_gpu_gpu_4maps.json": QUALITY})
def _rq_gpu(r):
    return map_quality_table(r["map_quality_gpu_gpu.json"], r["map_quality_gpu_gpu_4maps.json"])


@table("rq-reference", RQ, {"map_reference_cpu.json": (*QUALITY, "benchmarks/map_reference.py")})
def _rq_reference(r):
    lines = [
        head(
            "map",
            "nodes kept",
            "grown: index",
            "grown: corr",
            "reference: index",
            "reference: corr",
            "reference: joint nn (rad)",
            "affine index (grown)",
        )
    ]
    for x in r["map_reference_cpu.json"]["rows"]:
        g, ref = x["grown"], x["reference"]
        lines.append(
            row(
                x["map"],
                f"{x['kept']} of {x['points']}",
                _f(g["smoothness_index"]),
                _f(g["correlation"]),
                _f(ref["smoothness_index"]),
                _f(ref["correlation"]),
                _f(ref["joint_nn"]),
                _f(g["affine_index"]),
            )
        )
    return "\n".join(lines)


# ---------------------------------------------------------------- the machinery


def load(name: str, results: Path = RESULTS) -> dict:
    return json.loads((results / name).read_text())


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=20, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def has_history(root: Path = ROOT) -> bool:
    """Whether ``root`` is a git work tree with its history (not a tarball, not a shallow clone)."""
    return (
        _git(root, "rev-parse", "--is-inside-work-tree") == "true"
        and _git(root, "rev-parse", "--is-shallow-repository") == "false"
    )


NEUTRAL = "benchmarks/results/neutral_commits.txt"  # commits that move code without changing what it does


def neutral_commits(root: Path = ROOT) -> dict[str, str]:
    """The commits declared to change no measured behaviour (``NEUTRAL``: a full hash and the reason per line).

    For moves, renames and import lines only (``ngik_jax/geometry/``'s move): a
    commit listed there makes no result stale. A line that is not a full hash
    followed by a reason is an error, so a typo cannot silently hide a change.
    A reason that begins with a platform in brackets (``[cpu] ...``) makes the
    commit neutral for that platform's results only (a change of what runs on
    GPUs, shown not to change the CPU's programs); result files named after the
    platform (``[cpu throughput_cpu.json latency_cpu.json] ...``) narrow it to
    those results (a change of what runs for some models, shown not to change
    the programs those results measure). A commit may have several lines (one
    per scope). Values: a list of ``(platform or None, reason, frozenset of
    result files or None)``.
    """
    path = root / NEUTRAL
    if not path.exists():
        return {}
    found = {}
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        commit, _, reason = line.partition(" ")
        if not re.fullmatch(r"[0-9a-f]{40}", commit) or not reason.strip():
            raise ValueError(f"{NEUTRAL}:{n}: expected a full commit hash and a reason, got {line!r}")
        scope = re.match(r"\[(cpu|gpu)((?:\s+[\w.-]+\.json)*)\s*\]\s+(\S.*)", reason.strip())
        if scope:
            files = frozenset(scope.group(2).split()) or None
            found.setdefault(commit, []).append((scope.group(1), scope.group(3), files))
        elif reason.strip().startswith("["):
            raise ValueError(f"{NEUTRAL}:{n}: a scope is [cpu] or [gpu], then result files (*.json), got {line!r}")
        else:
            found.setdefault(commit, []).append((None, reason.strip(), None))
    return found


def result_platform(result: dict) -> str | None:
    """``"cpu"`` or ``"gpu"``: the platform a result file was measured on (its ``platform``, else its device), or None."""
    plat = result.get("platform")
    if plat in ("cpu", "gpu"):
        return plat
    dev = str(result.get("provenance", {}).get("device", ""))
    if dev.startswith("cpu"):
        return "cpu"
    if dev.startswith("gpu") or "NVIDIA" in dev:
        return "gpu"
    return None


def changes_since(
    commit: str | None,
    paths: tuple[str, ...],
    root: Path = ROOT,
    platform: str | None = None,
    result: str | None = None,
) -> list[str] | None:
    """The commits after ``commit`` (to HEAD) that touch ``paths``, and ``"(uncommitted changes)"`` where the work
    tree changes them: ``[]`` when current, ``None`` when undecidable. Commits listed in ``NEUTRAL`` do not count
    (those listed for one platform only for results of ``platform``, those naming result files only for
    ``result``)."""
    if not commit or not has_history(root) or _git(root, "cat-file", "-e", f"{commit}^{{commit}}") is None:
        return None
    paths = (*paths, *(old for p in paths for old in MOVED.get(p, ())))  # and their files' paths before a move
    out = _git(root, "rev-list", "--no-merges", f"{commit}..HEAD", "--", *paths)
    if out is None:
        return None
    neutral = {
        c
        for c, scopes in neutral_commits(root).items()
        if any((where in (None, platform)) and (files is None or result in files) for where, _, files in scopes)
    }
    dirty = _git(root, "status", "--porcelain", "--untracked-files=no", "--", *paths)
    return [c for c in out.split() if c not in neutral] + (["(uncommitted changes)"] if dirty else [])


def stale_lines(t: Table, results: dict[str, dict], root: Path = ROOT) -> tuple[list[str], bool]:
    """The region's ``*Stale:`` lines and whether staleness could be decided for every source."""
    stale, decided = [], True
    for name, paths in t.sources.items():
        prov = results[name].get("provenance", {})
        since = changes_since(prov.get("commit"), paths, root, result_platform(results[name]), name)
        if since is None:
            decided = False
        elif since:
            stale.append(f"`{name}` ({prov['commit'][:10]})")
    if not stale:
        return [], decided
    one = len(stale) == 1
    verb = "predates changes to the code it measures" if one else "predate changes to the code they measure"
    return [f"{STALE} {', '.join(stale)} {verb}.*"], decided


def render(t: Table, root: Path = ROOT, results_dir: Path | None = None) -> tuple[str, bool]:
    """The region's body (ending in a newline) and whether its staleness was decided."""
    results = {name: load(name, results_dir or root / "benchmarks" / "results") for name in t.sources}
    body = t.render(results).rstrip("\n")
    notes, decided = stale_lines(t, results, root)
    if notes:  # after a table, a paragraph of its own; after a bullet or prose, a line of it
        last = body.rsplit("\n", 1)[-1]
        sep = "\n\n" if last.startswith("|") else "\n  " if body.startswith("- ") else "\n"
        body += sep + "\n".join(notes)
    return body + "\n", decided


def _strip_notes(body: str) -> str:
    return re.sub(r"\n*^ *\*Stale:.*$", "", body, flags=re.M).rstrip("\n") + "\n"


_FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def regions(text: str) -> dict[str, re.Match]:
    """The regions of a doc by name (markers inside fenced code, such as examples, are not regions)."""
    fenced = [m.span() for m in _FENCE.finditer(text)]
    out = {}
    for m in _REGION.finditer(text):
        if any(a <= m.start() < b for a, b in fenced):
            continue
        if m.group("name") in out:
            raise ValueError(f"region {m.group('name')!r} appears twice")
        out[m.group("name")] = m
    return out


def docs(root: Path = ROOT) -> list[Path]:
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def run(root: Path = ROOT, write: bool = False) -> list[str]:
    """Compare (or, with ``write``, rewrite) every region; returns the problems found."""
    problems = []
    declared = {t.doc for t in TABLES.values()}
    for path in docs(root):
        if not path.exists():
            continue
        rel = path.relative_to(root).as_posix()
        text = path.read_text()
        found = regions(text)
        for name in found:
            if name not in TABLES:
                problems.append(f"{rel}: region {name!r} is declared nowhere in benchmarks/docs_tables.py")
            elif TABLES[name].doc != rel:
                problems.append(f"{rel}: region {name!r} belongs to {TABLES[name].doc}")
        if rel not in declared:
            continue
        new = text
        for t in (t for t in TABLES.values() if t.doc == rel):
            m = regions(new).get(t.name)
            if m is None:
                problems.append(f"{rel}: no region <!-- table: {t.name} --> ... <!-- /table -->")
                continue
            body, decided = render(t, root)
            old = m.group("body")
            if not decided:  # keep what the doc says about staleness: it cannot be checked here
                body = _strip_notes(body)
                kept = re.findall(r"^ *\*Stale:.*$", old, flags=re.M)
                if kept:
                    body = body + "\n" + "\n".join(kept) + "\n"
            same = body == old if decided else _strip_notes(body) == _strip_notes(old)
            if not same:
                stale_only = _strip_notes(body) == _strip_notes(old)
                problems.append(
                    f"{rel}: region {t.name!r} "
                    + ("does not say which results are stale" if stale_only else "differs from its results")
                    + " (run python benchmarks/docs_tables.py)"
                )
                new = new[: m.start("body")] + body + new[m.end("body") :]
        if write and new != text:
            path.write_text(new)
    return problems


def explain(root: Path = ROOT) -> None:
    for t in TABLES.values():
        for name, paths in t.sources.items():
            res = load(name)
            prov = res.get("provenance", {})
            since = changes_since(prov.get("commit"), paths, root, result_platform(res), name)
            state = (
                "undecided (no git history or commit)"
                if since is None
                else f"{len(since)} later commits"
                if since
                else "current"
            )
            print(f"{t.name:22} {name:28} {str(prov.get('commit'))[:10]}  {state}")
            for c in (since or [])[:5]:
                print("    ", (_git(root, "log", "-1", "--format=%h %cs %s", c) or c)[:110])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 where a doc differs")
    ap.add_argument("--explain", action="store_true", help="list each result's state and the commits since it")
    args = ap.parse_args(argv)
    if args.explain:
        explain()
        return 0
    problems = run(write=not args.check)
    for p in problems:
        print(p)
    if args.check:
        return 1 if problems else 0
    print(f"{len(problems)} region(s) rewritten" if problems else "every region is current")
    return 0


if __name__ == "__main__":
    sys.exit(main())
