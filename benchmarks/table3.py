"""Benchmark: the paper's Table III, NGIK (xNES) against the baselines.

Runs every algorithm on the two Table III postures of
:mod:`ngik_jax.collection` (posture 1: left hand under the table, right hand
above it; posture 2: a pinch grasp of the loop's rod, index through the loop)
and reports, per algorithm and posture, the mean +/- standard error over the
runs of the final cost (re-evaluated without noise at the returned posture)
and the mean evaluation count at which that best was found, as the paper does.

Algorithms (all start from the iCub's home posture, all get the same
evaluation budget and the same stop rule: the budget, ``--patience``
evaluations without a relative improvement of 1e-6, or the search spread
below ``--sigma-tol``):

* xNES, published learning rates (eta_sigma = eta_B = (9 + 3 ln d) / (5 d sqrt d)
  = 0.0153 at d = 41), popsize 300, sigma0 0.4 rad: the paper's NGIK;
* xNES with eta_sigma = eta_B = 0.15, a rate chosen for the large population
  (not the paper's setting; labelled as such);
* SIR and SIRD, 300 particles, proposal sigma 0.005 rad, temperature 0.001;
* MH, one chain, proposal sigma 0.005 rad, temperature 0.001;
* Nelder-Mead with Gao & Han's adaptive coefficients, starting simplex
  ``x0 + 0.4 e_i`` (the same scale as xNES's sigma0); our batched version
  evaluates the 4 trial points of an iteration at once and is charged for all
  4 (the sequential algorithm would spend 1 or 2);
* CMA-ES from pycma (``cma``), popsize 300, sigma0 0.4, the same cost through
  :meth:`ngik_jax.Solver.evaluate` (all runs' populations in one batch per
  generation), joint limits by clipping plus the same squared-excursion
  penalty as the library's optimizers; pycma's own termination criteria are
  turned off so that the shared stop rule applies.

Every library algorithm runs its ``--runs`` runs as ONE batched
:meth:`ngik_jax.Solver.solve_batch` call (runs x population postures per
kinematics batch). Wall times include the JIT compile of that call.

Outputs (in ``--out``, default ``benchmarks/results``): ``table3.md`` (the
table, also printed), ``table3.json`` (every run's numbers, seeds, budget,
settings, wall times, machine) and ``table3.png`` (best cost vs evaluations,
median and inter-quartile band per algorithm, one panel per posture).

Usage::

    python benchmarks/table3.py                       # 30 runs, 100k evaluations
    python benchmarks/table3.py --runs 4 --budget 30000
    python benchmarks/table3.py --algorithms xnes xnes_fast cmaes --postures posture2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

try:
    import ngik_jax as nj
except ModuleNotFoundError:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import ngik_jax as nj

import jax
from _host import provenance  # noqa: E402  (benchmarks/ is the script's folder)

from ngik_jax.collection import TABLE3
from ngik_jax.optimizers.xnes import default_learning_rate

IMPROVE_RTOL = 1e-6  # the library driver's default relative improvement
POPSIZE = 300
SIGMA0 = 0.4
PROPOSAL_SIGMA = 0.005
FAST_ETA = 0.15


@dataclass(frozen=True)
class Algorithm:
    """One row of the table.

    Attributes:
      key: command-line name.
      label: the row's label in the table.
      optimizer: registry name, or ``"cmaes"`` for pycma.
      popsize: population passed to the Solver (None: the optimizer's own).
      params: ``default_params -> params`` for the run.
      note: the settings, in words (stored in the JSON).
    """

    key: str
    label: str
    optimizer: str
    popsize: int | None
    params: Callable[[Any], Any]
    note: str


def _algorithms(dim: int) -> dict[str, Algorithm]:
    eta = default_learning_rate(dim)
    f32 = np.float32
    return {
        a.key: a
        for a in [
            Algorithm(
                "xnes",
                f"xNES (published rates, eta={eta:.4f})",
                "xnes",
                POPSIZE,
                lambda p: p._replace(sigma0=f32(SIGMA0), eta_sigma=f32(eta), eta_B=f32(eta)),
                f"popsize {POPSIZE}, sigma0 {SIGMA0}, eta_mu 1, eta_sigma = eta_B = {eta:.5f} "
                "((9 + 3 ln d) / (5 d sqrt d), Glasmachers et al. 2010)",
            ),
            Algorithm(
                "xnes_fast",
                f"xNES (eta={FAST_ETA}, large-population rates, not the paper's)",
                "xnes",
                POPSIZE,
                lambda p: p._replace(sigma0=f32(SIGMA0), eta_sigma=f32(FAST_ETA), eta_B=f32(FAST_ETA)),
                f"popsize {POPSIZE}, sigma0 {SIGMA0}, eta_mu 1, eta_sigma = eta_B = {FAST_ETA} "
                "(our choice for lambda = 300; not the published default)",
            ),
            Algorithm(
                "sir",
                "SIR",
                "sir",
                POPSIZE,
                lambda p: p._replace(sigma=f32(PROPOSAL_SIGMA)),
                f"{POPSIZE} particles, proposal sigma {PROPOSAL_SIGMA}, temperature 0.001, "
                "systematic resampling when ESS < 0.75 N, all particles start at x0",
            ),
            Algorithm(
                "sird",
                "SIRD",
                "sird",
                POPSIZE,
                lambda p: p._replace(sigma=f32(PROPOSAL_SIGMA)),
                f"{POPSIZE} particles, proposal sigma {PROPOSAL_SIGMA}, temperature 0.001, resampling every generation",
            ),
            Algorithm(
                "mh",
                "MH",
                "mh",
                None,
                lambda p: p._replace(sigma=f32(PROPOSAL_SIGMA)),
                f"one chain, proposal sigma {PROPOSAL_SIGMA}, temperature 0.001",
            ),
            Algorithm(
                "nelder_mead",
                "Simplex (Nelder-Mead)",
                "nelder_mead",
                None,
                lambda p: p._replace(initial_step=f32(SIGMA0)),
                f"Gao & Han adaptive coefficients, starting simplex x0 + {SIGMA0} e_i; batched: "
                "4 trial points evaluated (and charged) per iteration",
            ),
            Algorithm(
                "cmaes",
                "CMA-ES (pycma)",
                "cmaes",
                POPSIZE,
                lambda p: p,
                f"pycma, popsize {POPSIZE}, sigma0 {SIGMA0}, default weights; clipping + the same "
                "limit penalty; pycma's own termination criteria off",
            ),
        ]
    }


# ------------------------------------------------------------------ runs
def _seeds(seed: int, runs: int) -> list[int]:
    """Per-run integer seeds (documented in the JSON)."""
    return [seed * 1000 + i + 1 for i in range(runs)]


def _run_library(alg: Algorithm, robot, cost, args) -> dict:
    """All runs of one library algorithm as one batched ``solve_batch``."""
    opt = nj.make_optimizer(alg.optimizer, robot.n_motors, **({"popsize": alg.popsize} if alg.popsize else {}))
    solver = nj.Solver(
        robot,
        cost,
        opt,
        optimizer_params=alg.params(opt.default_params()),
        max_evals=args.budget,
        patience_evals=args.patience or None,
        sigma_tol=args.sigma_tol,
        noise_std=args.noise_std,
        limit_penalty=args.limit_penalty,
    )
    keys = jax.vmap(lambda s: jax.random.key(s))(np.asarray(_seeds(args.seed, args.runs), np.uint32))
    Q0 = np.tile(robot.home, (args.runs, 1))
    t0 = time.perf_counter()
    res = solver.solve_batch(Q0, keys=keys)
    wall = time.perf_counter() - t0
    return dict(
        cost=res.cost.astype(float),
        best_eval=res.best_eval.astype(int),
        n_evals=res.n_evals.astype(int),
        feasible=res.feasible.astype(bool),
        stop=res.stop_reason_name(),
        n_nonfinite=res.n_nonfinite.astype(int),
        terms={k: v.astype(float) for k, v in res.terms.items()},
        history=(res.history_evals.astype(np.int64), res.history_cost.astype(float)),
        q=res.q,
        wall=wall,
        params={k: float(v) for k, v in solver.optimizer_params._asdict().items()},
    )


def _run_cmaes(alg: Algorithm, robot, cost, args) -> dict:
    """pycma CMA-ES, all runs in lockstep: one batched cost evaluation per generation."""
    import cma

    solver = nj.Solver(robot, cost, "xnes", popsize=POPSIZE)  # used only for .evaluate
    problem = solver.problem()
    lo, hi = np.asarray(robot.lower), np.asarray(robot.upper)
    seeds = _seeds(args.seed, args.runs)
    off = dict(
        tolfun=0,
        tolfunhist=0,
        tolflatfitness=np.inf,
        tolstagnation=np.inf,
        tolx=0,
        tolxstagnation=False,
        tolfacupx=np.inf,
        tolupsigma=np.inf,
        maxiter=np.inf,
    )
    es = [cma.CMAEvolutionStrategy(robot.home, SIGMA0, dict(off, popsize=POPSIZE, seed=s, verbose=-9)) for s in seeds]
    R = args.runs
    best_x, best_c = np.tile(robot.clip(robot.home), (R, 1)), np.full(R, np.inf)
    best_eval, last_imp, n_evals = np.zeros(R, int), np.zeros(R, int), np.zeros(R, int)
    n_nonfinite, active, stop = np.zeros(R, int), np.ones(R, bool), ["running"] * R
    hist: list[list[tuple[int, float]]] = [[] for _ in range(R)]
    X = np.tile(robot.home, (R, POPSIZE, 1))
    t0 = time.perf_counter()
    while active.any():
        for r in np.flatnonzero(active):
            X[r] = np.asarray(es[r].ask())
        Xc = np.clip(X, lo, hi)
        raw = solver.evaluate(Xc.reshape(-1, robot.n_motors), problem).total.reshape(R, POPSIZE).astype(float)
        penal = raw + args.limit_penalty * np.sum((X - Xc) ** 2, axis=-1)
        for r in np.flatnonzero(active):
            finite = np.isfinite(penal[r])
            n_nonfinite[r] += int(np.sum(~finite))
            es[r].tell(list(X[r]), np.where(finite, penal[r], 1e30).tolist())
            found = np.where(np.isfinite(raw[r]), raw[r], np.inf)
            i = int(np.argmin(found))
            at = n_evals[r] + i + 1
            if found[i] < best_c[r]:
                if best_c[r] - found[i] > IMPROVE_RTOL * abs(best_c[r]) or not np.isfinite(best_c[r]):
                    last_imp[r] = at
                best_c[r], best_x[r], best_eval[r] = found[i], Xc[r, i], at
            n_evals[r] += POPSIZE
            hist[r].append((int(n_evals[r]), float(best_c[r])))
            spread = es[r].sigma * float(np.max(np.sqrt(es[r].sm.variances)))
            inner = es[r].stop()
            if spread < args.sigma_tol:
                stop[r] = "sigma_tol"
            elif args.patience and n_evals[r] - last_imp[r] >= args.patience:
                stop[r] = "patience"
            elif n_evals[r] + POPSIZE > args.budget:
                stop[r] = "max_evals"
            elif inner:
                stop[r] = "cma:" + ",".join(sorted(inner))
            active[r] = stop[r] == "running"
    wall = time.perf_counter() - t0
    final = solver.evaluate(best_x, problem)
    H = max(len(h) for h in hist)
    he = np.array([[e for e, _ in h] + [h[-1][0]] * (H - len(h)) for h in hist], np.int64)
    hc = np.array([[c for _, c in h] + [h[-1][1]] * (H - len(h)) for h in hist], float)
    return dict(
        cost=final.total.astype(float),
        best_eval=best_eval,
        n_evals=n_evals,
        feasible=final.feasible.astype(bool),
        stop=stop,
        n_nonfinite=n_nonfinite,
        terms={k: v.astype(float) for k, v in final.terms.items()},
        history=(he, hc),
        q=best_x,
        wall=wall,
        params=dict(sigma0=SIGMA0, popsize=POPSIZE, cma_version=cma.__version__),
    )


# ------------------------------------------------------------------ reporting
def _mean_se(x: np.ndarray) -> tuple[float, float]:
    x = np.asarray(x, float)
    se = float(np.std(x, ddof=1) / np.sqrt(x.size)) if x.size > 1 else float("nan")
    return float(np.mean(x)), se


def _fmt(x: float) -> str:
    if not np.isfinite(x):
        return "nan"
    return f"{x:.4g}" if abs(x) >= 1e-3 else f"{x:.3e}"


def markdown(results: dict, algs: dict[str, Algorithm], postures: list[str], args) -> str:
    """The paper's table (and a second one with feasibility, stops and wall times)."""
    head = "| algorithm | " + " | ".join(f"{p} final cost | {p} evals" for p in postures) + " |"
    lines = [
        f"Table III on the iCub ({args.runs} runs, budget {args.budget} evaluations, "
        f"patience {args.patience}, start at home; mean +/- standard error of the noise-free "
        "final cost; mean evaluation count at which the best was found)",
        "",
        head,
        "|" + "---|" * (1 + 2 * len(postures)),
    ]
    for key, alg in algs.items():
        cells = []
        for p in postures:
            r = results[p].get(key)
            if r is None:
                cells += ["-", "-"]
                continue
            m, se = _mean_se(r["cost"])
            cells += [f"{_fmt(m)} +/- {_fmt(se)}", f"{np.mean(r['best_eval']):.0f}"]
        lines.append(f"| {alg.label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| algorithm | posture | feasible runs | median cost | stop reasons | wall s (incl. compile) |",
        "|---|---|---|---|---|---|",
    ]
    for key, alg in algs.items():
        for p in postures:
            r = results[p].get(key)
            if r is None:
                continue
            stops = {s: r["stop"].count(s) for s in sorted(set(r["stop"]))}
            lines.append(
                f"| {alg.label} | {p} | {int(np.sum(r['feasible']))}/{len(r['cost'])} | "
                f"{_fmt(float(np.median(r['cost'])))} | "
                f"{', '.join(f'{k} {v}' for k, v in stops.items())} | {r['wall']:.1f} |"
            )
    lines += [
        "",
        "Notes:",
        "- Costs of `ngik_jax.collection` on this repository's iCub model, not the paper's: compare "
        "orderings and ratios with the paper, not absolute values.",
        "- Every run starts at the home posture; final costs are re-evaluated without noise "
        f"(robustness noise here: {args.noise_std} rad).",
        "- Nelder-Mead is deterministic (no random draws): all its runs from the same start are "
        "identical, so its standard error is 0. Its batched form evaluates, and is charged for, the "
        "4 trial points of an iteration (the sequential algorithm spends 1 or 2).",
        "- With temperature 0.001 the SIR weights collapse at almost every generation, so SIR "
        "resamples (nearly) as often as SIRD; with the same seeds their runs can coincide.",
        "- Wall times of the library's algorithms include the JIT compile of the batched solve (or its "
        "load from JAX's persistent compilation cache); "
        "CMA-ES runs on the host (pycma) with batched cost evaluations on the device.",
    ]
    return "\n".join(lines) + "\n"


def _curve(history: tuple[np.ndarray, np.ndarray], grid: np.ndarray) -> np.ndarray:
    """Best cost of every run at each grid evaluation count (NaN before the first generation)."""
    he, hc = history
    out = np.full((he.shape[0], grid.size), np.nan)
    for r in range(he.shape[0]):
        i = np.searchsorted(he[r], grid, side="right") - 1
        ok = i >= 0
        out[r, ok] = hc[r, i[ok]]
    return out


def curves(results: dict, budget: int) -> dict:
    """Median and quartiles over runs of the best cost at common evaluation counts.

    Returns:
      posture -> algorithm key -> dict ``evals``, ``q25``, ``q50``, ``q75`` (lists;
      NaN before an algorithm's first generation).
    """
    grid = np.unique(np.concatenate([np.geomspace(1, budget, 200), np.linspace(1, budget, 400)]).astype(int))
    out: dict = {}
    for p, rs in results.items():
        out[p] = {}
        for key, r in rs.items():
            c = _curve(r["history"], grid)
            with warnings.catch_warnings():  # grid points before the first generation are all NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                q25, q50, q75 = np.nanpercentile(c, [25, 50, 75], axis=0)
            out[p][key] = dict(evals=grid.tolist(), q25=q25.tolist(), q50=q50.tolist(), q75=q75.tolist())
    return out


def plot(curve: dict, labels: dict[str, str], path: Path) -> None:
    """Best cost vs evaluations: median and inter-quartile band, log y, one panel per posture.

    Args:
      curve: from :func:`curves`.
      labels: algorithm key -> label, in the legend's order.
      path: the PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    postures = list(curve)
    fig, axes = plt.subplots(1, len(postures), figsize=(6.5 * len(postures), 4.6), squeeze=False)
    for ax, p in zip(axes[0], postures):
        for i, (key, label) in enumerate(labels.items()):
            c = curve[p].get(key)
            if c is None:
                continue
            ax.plot(c["evals"], c["q50"], color=f"C{i}", label=label, linestyle="--" if i % 2 else "-")
            ax.fill_between(c["evals"], c["q25"], c["q75"], color=f"C{i}", alpha=0.2, linewidth=0)
        ax.set_yscale("log")
        ax.set_xlabel("evaluations")
        ax.set_ylabel("best cost so far (median, IQR band)")
        ax.set_title(f"Table III {p}")
        ax.grid(True, which="both", alpha=0.3)
    handles, names = axes[0][0].get_legend_handles_labels()
    rows = 1 + (len(names) - 1) // 3
    fig.legend(handles, names, loc="lower center", ncol=min(3, len(names)), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.05 * rows, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)


def machine() -> dict:
    import mujoco

    dev = jax.devices()[0]
    return dict(
        platform=platform.platform(),
        python=platform.python_version(),
        processor=platform.processor(),
        cpu_count=os.cpu_count(),
        jax=jax.__version__,
        mujoco=mujoco.__version__,
        backend=jax.default_backend(),
        device=getattr(dev, "device_kind", str(dev)),
        n_devices=jax.device_count(),
    )


def _jsonable(r: dict) -> dict:
    m, se = _mean_se(r["cost"])
    return dict(
        mean_cost=m,
        se_cost=se,
        median_cost=float(np.median(r["cost"])),
        mean_best_eval=float(np.mean(r["best_eval"])),
        cost=r["cost"].tolist(),
        best_eval=np.asarray(r["best_eval"]).tolist(),
        n_evals=np.asarray(r["n_evals"]).tolist(),
        feasible=np.asarray(r["feasible"]).tolist(),
        stop=list(r["stop"]),
        n_nonfinite=np.asarray(r["n_nonfinite"]).tolist(),
        terms_mean={k: float(np.mean(v)) for k, v in r["terms"].items()},
        wall_s=r["wall"],
        params=r["params"],
        q=np.asarray(r["q"]).tolist(),
    )


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=30, help="runs per algorithm and posture (default 30)")
    ap.add_argument("--budget", type=int, default=100_000, help="evaluations per run (default 100000)")
    ap.add_argument(
        "--patience",
        type=int,
        default=30_000,
        help="stop after this many evaluations without improvement; 0 disables (default 30000)",
    )
    ap.add_argument("--sigma-tol", type=float, default=1e-4, help="stop when the search spread is below (default 1e-4)")
    ap.add_argument(
        "--noise-std", type=float, default=0.0, help="robustness noise on evaluated postures, rad (default 0)"
    )
    ap.add_argument("--limit-penalty", type=float, default=1e3, help="weight of the squared joint-limit excursion")
    ap.add_argument("--seed", type=int, default=0, help="base seed; run i uses seed*1000 + i + 1")
    ap.add_argument(
        "--algorithms", nargs="+", default=None, help="subset of: xnes xnes_fast sir sird mh nelder_mead cmaes"
    )
    ap.add_argument("--postures", nargs="+", default=list(TABLE3), choices=list(TABLE3))
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = ap.parse_args(argv)
    from ngik_jax import enable_compilation_cache

    enable_compilation_cache()  # compiles kept across runs (import ngik_jax leaves the cache off)
    if args.runs < 1 or args.budget < POPSIZE:
        ap.error(f"need --runs >= 1 and --budget >= {POPSIZE}")
    all_algs = _algorithms(41)
    keys = args.algorithms or list(all_algs)
    bad = sorted(set(keys) - set(all_algs))
    if bad:
        ap.error(f"unknown algorithm(s) {bad}; choose from {list(all_algs)}")
    algs = {k: all_algs[k] for k in keys}
    args.out.mkdir(parents=True, exist_ok=True)

    results: dict[str, dict] = {}
    described: dict[str, dict] = {}
    for p in args.postures:
        robot, cost = TABLE3[p]()
        described[p] = cost.describe()
        results[p] = {}
        for key, alg in algs.items():
            run = _run_cmaes if alg.optimizer == "cmaes" else _run_library
            r = run(alg, robot, cost, args)
            results[p][key] = r
            m, se = _mean_se(r["cost"])
            print(
                f"[{p}] {alg.label}: {_fmt(m)} +/- {_fmt(se)}, best at {np.mean(r['best_eval']):.0f} evals, "
                f"{r['wall']:.1f} s",
                flush=True,
            )

    table = markdown(results, algs, args.postures, args)
    print("\n" + table)
    (args.out / "table3.md").write_text(table)
    curve = curves(results, args.budget)
    report = dict(
        settings=dict(
            runs=args.runs,
            budget=args.budget,
            patience=args.patience,
            sigma_tol=args.sigma_tol,
            noise_std=args.noise_std,
            limit_penalty=args.limit_penalty,
            improve_rtol=IMPROVE_RTOL,
            start="robot.home",
            seed=args.seed,
            run_seeds=_seeds(args.seed, args.runs),
            seed_rule="library: solve_batch keys = jax.random.key(seed*1000 + i + 1); pycma: seed option",
            wall_note="wall_s of library algorithms includes the JIT compile of the batched solve (or its load from the persistent cache)",
        ),
        algorithms={k: dict(label=a.label, optimizer=a.optimizer, note=a.note) for k, a in algs.items()},
        costs=described,
        provenance=provenance(),
        machine=machine(),
        date=time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        results={p: {k: _jsonable(r) for k, r in rs.items()} for p, rs in results.items()},
        curves=curve,
    )
    (args.out / "table3.json").write_text(json.dumps(report, indent=1, default=float))
    plot(curve, {k: a.label for k, a in algs.items()}, args.out / "table3.png")
    print(f"wrote {args.out / 'table3.md'}, table3.json, table3.png")
    return report


if __name__ == "__main__":
    main()
