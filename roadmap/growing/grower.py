"""Growing a task-relevant map: NGIK solves spread over a task space.

Section IV of Stollenga et al., "Task-Relevant Roadmaps: A Framework for
Humanoid Motion Planning", IROS 2013. A *map* covers a bounded region of a
task space (the values ``t = g(q)`` of a task function, e.g. the left palm's
position) with postures that each minimise the map's cost ``h``, about
``d`` apart in task space. The map grows from its nodes: each round picks
start nodes, and for each one NGIK minimises ``h`` plus a *map-building term*
(:func:`~roadmap.spec.map_building_term`) whose minimum lies at distance ``d`` from the
start node's nearest neighbours in task space, starting from the start node's
posture. A result becomes a node when its task point lies inside the bounds,
away from every node already in the map, and it satisfies every hard
constraint. All solves of a round run in ONE :meth:`ngik_jax.Solver.solve_batch`
(problems x population on the device); the number of problems per round is
fixed, so the batch shape never changes and nothing recompiles after the first
round.

Growth stops when the bounds are covered (every probe point of a grid at
spacing ``d`` lies within ``cover_radius * d`` of a node), after a number of
nodes or rounds, after ``patience_rounds`` rounds without growth, or on a time
budget. Nodes are then joined to their nearest neighbours in configuration
space through a device-side :class:`~roadmap.checker.EdgeChecker`.

A build is deterministic for a seed (round ``r`` draws from
``numpy.random.default_rng([seed, r])`` and ``fold_in(key(seed), r)``), and
resumable: with a checkpoint path the map so far and the round index are
written atomically every round, and ``resume=True`` continues from there to
the same map an uninterrupted run gives.

What to grow is a :class:`~roadmap.spec.MapSpec`, how to grow it a
:class:`~roadmap.settings.GrowSettings`; this module holds the
:class:`Grower` that runs the rounds, its start selection and coverage
probes, and the interruption handling of :func:`grow`.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import signal
import threading
import time
import weakref
from collections.abc import Callable
from contextlib import contextmanager
from typing import Any, Self

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial import cKDTree

from ngik_jax import checks
from ngik_jax.costs import compose
from ngik_jax.errors import InvalidParameterError, ShapeError
from ngik_jax.geometry.kinematics import forward
from ngik_jax.solver import Problem, Solver
from ngik_jax.world import default_world

from ..errors import RoadmapFileError
from ..planning.checker import EdgeChecker, map_checker
from ..storing.graph import Roadmap
from ..storing.io import (
    check_counter,
    check_json_record,
    check_nodes,
    check_path,
    load_checkpoint,
    output_lock,
    roadmap_from_state,
    roadmap_to_state,
    save_checkpoint,
)
from ..storing.validate import check_model
from .predict import extrapolate_postures, free_spots, lattice_targets
from .settings import MAX_NEIGHBOURS, STOP_FIELDS, GrowSettings, GrowStats
from .spec import BOX_INSET, BUILD_TERM, MapSpec, map_building_params, map_building_term

__all__ = [
    "GrowInterrupted",
    "Grower",
    "grow",
    "probe_points",
    "select_starts",
    "selection_weights",
]


# --------------------------------------------------------------------------- #
# Start-node selection and coverage.
# --------------------------------------------------------------------------- #


def selection_weights(successes: Any, trials: Any) -> np.ndarray:
    """Start-node selection probabilities ``(s + 1) / (t + 2)``, normalised.

    The posterior-mean success rate under a uniform prior: a fresh node gets
    1/2, a node that keeps failing (at the robot's limits, or surrounded by the
    map) fades towards 0 but is never excluded.

    Args:
      successes, trials: (N,) counts.

    Returns:
      (N,) probabilities summing to 1.
    """
    s, t = np.asarray(successes, np.float64), np.asarray(trials, np.float64)
    w = (s + 1.0) / (t + 2.0)
    return w / w.sum()


def select_starts(ids: np.ndarray, successes: Any, trials: Any, count: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``count`` start nodes by :func:`selection_weights`.

    Without replacement when there are at least ``count`` nodes (so one round
    explores different nodes), with replacement otherwise.

    Args:
      ids: (N,) candidate node ids.
      successes, trials: (N,) their counts.
      count: how many to draw.
      rng: the generator.

    Returns:
      (count,) node ids.
    """
    p = selection_weights(successes, trials)
    return rng.choice(np.asarray(ids), size=count, replace=len(ids) < count, p=p)


def probe_points(lower: np.ndarray, upper: np.ndarray, spacing: float, max_points: int = 200_000) -> np.ndarray:
    """Probe points for the coverage test: a grid at ``spacing`` over the box.

    The grid holds both bounds of every axis. When it would exceed
    ``max_points`` (high task dimensions) a fixed pseudo-random sample of the
    box is used instead.

    Returns:
      (P, m) float64 points.
    """
    counts = np.maximum(np.ceil((upper - lower) / spacing - 1e-9).astype(int), 1) + 1
    if np.prod(counts.astype(float)) > max_points:
        rng = np.random.default_rng(0)
        return lower + rng.random((max_points, len(lower))) * (upper - lower)
    axes = [np.linspace(lo, hi, c) for lo, hi, c in zip(lower, upper, counts)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(lower))


# --------------------------------------------------------------------------- #
# The grower.
# --------------------------------------------------------------------------- #


class Grower:
    """A map spec and grow settings bound into compiled functions.

    Keep the grower to grow several times (seeds, resumed builds): it holds
    the compiled solver, the task evaluation and the edge checker.

    Args:
      spec: the :class:`MapSpec`.
      settings: the :class:`GrowSettings` (default ones when None).
      devices: where each round's batched solve and the edge checks run:
        ``"auto"`` (all devices), a count, a list of devices or a mesh (see
        :mod:`ngik_jax.sharding`). The map does not depend on it: the same
        seed gives the same map on 1 or N devices, and a checkpoint written
        on one resumes on the other. Keep ``problems_per_round`` a multiple
        of the device count (a batch is padded up to one).
    """

    def __init__(self, spec: MapSpec, settings: GrowSettings | None = None, *, devices: Any = "auto"):
        if not isinstance(spec, MapSpec):
            raise InvalidParameterError(f"spec must be a MapSpec, got {type(spec).__name__}")
        settings = GrowSettings() if settings is None else settings
        if not isinstance(settings, GrowSettings):
            raise InvalidParameterError(f"settings must be GrowSettings, got {type(settings).__name__}")
        self.spec, self.settings = spec, settings
        if settings.popsize > settings.max_evals:
            raise InvalidParameterError(
                f"max_evals ({settings.max_evals}) must allow one generation of the "
                f"population (popsize {settings.popsize})"
            )
        robot, s = spec.robot, settings
        m = spec.task_dim
        self.k = m if s.k is None else s.k
        self.k_repel = m * (m + 1) if s.k_repel is None else s.k_repel
        if self.k + self.k_repel > MAX_NEIGHBOURS:
            raise InvalidParameterError(
                f"k + k_repel = {self.k + self.k_repel} neighbour slots (task dimension {m}) "
                f"exceed {MAX_NEIGHBOURS}: set k and k_repel in the GrowSettings"
            )
        build = map_building_term(
            spec.task,
            k=self.k,
            k_repel=self.k_repel,
            n_motors=robot.n_motors,
            spacing=spec.spacing,
            smoothness=spec.smoothness,
            lower=spec.lower,
            upper=spec.upper,
            weight=spec.build_weight,
        )
        self.cost = spec.cost + compose({BUILD_TERM: build})
        self.solver = Solver(
            robot,
            self.cost,
            "xnes",
            search=s.search_settings,
            stop=s.stop_settings,
            polish=s.polish_settings or "none",
            devices=devices,
        )
        oparams = self.solver.optimizer_params  # sigma0 and the learning rates of the first solves
        node_sigma0 = s.sigma0 if s.node_sigma0 is None else s.node_sigma0
        self._oparams = {"first": oparams, "node": oparams._replace(sigma0=jnp.float32(node_sigma0))}
        # a round is one batch of problems_per_round solves: refuse one that cannot fit, before compiling
        self.solver.check_batch_memory(
            s.problems_per_round, f"a round of problems_per_round={s.problems_per_round} solves (popsize {s.popsize})"
        )
        self.devices = self.solver.placement.mesh
        self.world = default_world(robot) if spec.world is None else spec.world
        task = spec.task
        self._task = jax.jit(jax.vmap(lambda q, w: task(forward(robot, q, w, contacts=False), q, w), in_axes=(0, None)))
        self.probes = probe_points(spec.lower, spec.upper, spec.spacing)
        self._shared: dict[str, Any] = {}  # the edge checker and the frontier cache, shared with with_stops() copies
        P = s.problems_per_round
        tile = lambda x: np.broadcast_to(np.asarray(x), (P,) + np.shape(x))
        self._fixed = (
            jax.tree_util.tree_map(tile, self.world),
            {n: jax.tree_util.tree_map(tile, p) for n, p in spec.cost.params.items()},
            jax.tree_util.tree_map(tile, self.cost.weights),
        )

    def with_stops(self, **stops: Any) -> Grower:
        """A grower sharing this one's compiled functions, with other stop rules.

        Args:
          **stops: new values of ``target_coverage``, ``max_nodes``,
            ``max_rounds``, ``patience_rounds`` or ``time_budget_s``.

        Returns:
          The new :class:`Grower` (a resumed build may use it: stop rules are
          not part of the checkpoint's fingerprint).
        """
        bad = sorted(set(stops) - set(STOP_FIELDS))
        if bad:
            raise InvalidParameterError(f"only the stop rules {list(STOP_FIELDS)} can be changed, not {bad}")
        other = copy.copy(self)
        other.settings = dataclasses.replace(self.settings, **stops)
        return other

    @property
    def checker(self) -> EdgeChecker:
        """The edge checker of the map's hard terms (built on first use)."""
        if "checker" not in self._shared:
            self._shared["checker"] = map_checker(
                self.spec.robot, self.spec, max_step=self.settings.edge_step, world=self.world, devices=self.devices
            )
        return self._shared["checker"]

    def connect(self, roadmap: Roadmap, edge_ok: Any = None, *, k: int | None = None) -> int:
        """Join the map's nodes to their task-space neighbours (see the Edges settings).

        Args:
          roadmap: the roadmap holding the map.
          edge_ok: ``edge_ok(qa (E, n), qb (E, n)) -> bool (E,)``; default the
            grower's :attr:`checker` in the map's world.
          k: neighbours tried per node; default ``connect_k``.

        Returns:
          The number of edges added.
        """
        s, name = self.settings, self.spec.name
        if not isinstance(roadmap, Roadmap):
            raise InvalidParameterError(f"roadmap must be a roadmap.Roadmap, got {type(roadmap).__name__}")
        if edge_ok is not None and not callable(edge_ok):
            raise InvalidParameterError(
                f"edge_ok must be a function (qa, qb) -> bool array, got {type(edge_ok).__name__}"
            )
        k = s.connect_k if k is None else checks.check_int(k, "k", minimum=0)
        if k == 0 or len(roadmap.nodes_in_map(name)) < 2:
            return 0
        if edge_ok is None:
            edge_ok, _ = self.checker.for_world(self.world)
        return roadmap.connect_task_neighbours(
            k, edge_ok, name, radius=s.connect_radius * self.spec.spacing, max_length=s.connect_max_length
        )

    # ----------------------------------------------------------------- rounds
    def task_points(self, Q: Any) -> np.ndarray:
        """Task vectors (P, m) of postures (P, n_motors) in the map's world (P = problems_per_round reuses the compile)."""
        Q = self.spec.robot.check_posture(Q)
        if Q.ndim != 2:
            raise ShapeError(f"Q must have shape (P, {self.spec.robot.n_motors}), got {Q.shape}")
        return np.asarray(self._task(jnp.asarray(Q, jnp.float32), self.world), np.float64)

    def coverage(self, roadmap: Roadmap) -> float:
        """Fraction of the probe points within ``cover_radius * d`` of a node of the map."""
        if not isinstance(roadmap, Roadmap):
            raise InvalidParameterError(f"roadmap must be a roadmap.Roadmap, got {type(roadmap).__name__}")
        T = roadmap.tasks[self.spec.name]
        if len(T) == 0:
            return 0.0
        r = self.settings.cover_radius * self.spec.spacing
        d, _ = cKDTree(T).query(self.probes, k=1, distance_upper_bound=r * (1 + 1e-9))
        return float(np.mean(np.isfinite(d)))

    def _problems(self, roadmap: Roadmap, seed: int, rnd: int) -> tuple[np.ndarray, Problem, np.ndarray]:
        """Start postures (P, n), the batched problems, and the start node ids (P,) (-1: none)."""
        spec, P, k = self.spec, self.settings.problems_per_round, self.k
        slots = k + self.k_repel
        ids = roadmap.nodes_in_map(spec.name)
        m = spec.task_dim
        n = spec.robot.n_motors
        T_nb, real = np.zeros((P, slots, m)), np.zeros((P, slots))
        Q_nb, smooth = np.zeros((P, k, n)), np.zeros((P, k))
        if len(ids) == 0:
            starts = np.full(P, -1, np.int64)
            Q0 = np.tile(spec.start, (P, 1))
            Q_nb[:, 0], smooth[:, 0] = Q0, 1.0  # no neighbours yet: smooth towards the start posture
        else:
            rng = np.random.default_rng([seed, rnd])
            front = ids[self._frontier(roadmap)]
            pool = front if len(front) else ids  # none left: the stop rules end the build soon
            starts = select_starts(pool, roadmap.successes[pool], roadmap.trials[pool], P, rng)
            Q_all = roadmap.postures
            Q0 = Q_all[starts]
            T_start = roadmap.task_points(starts)
            nb, _ = roadmap.nearest_task(T_start, slots, map=spec.name)
            T_nb[:, : nb.shape[1]] = roadmap.task_points(nb.ravel()).reshape(P, -1, m)
            real[:, : nb.shape[1]] = 1.0
            kk = min(k, nb.shape[1])
            Q_nb[:, :kk], smooth[:, :kk] = Q_all[nb[:, :kk]], 1.0
            if self.settings.predict:
                first = np.arange(slots) < k
                target = lattice_targets(
                    T_start, T_nb, real * first, real * ~first, spec.lower, spec.upper, spec.spacing
                )
                Q_slots = np.zeros((P, slots, n))
                Q_slots[:, : nb.shape[1]] = Q_all[nb]
                Q0 = extrapolate_postures(
                    Q0,
                    T_start,
                    Q_slots,
                    T_nb,
                    real,
                    target,
                    spec.spacing,
                    lower=spec.robot.lower,
                    upper=spec.robot.upper,
                )
        first = (np.arange(slots) < k)[None]
        # the term's box lies a little inside the map's: a converged solve whose optimum is pulled
        # outside (towards home) stops just inside the bounds, not just beyond them
        inset = np.minimum(BOX_INSET * spec.spacing, 0.25 * (spec.upper - spec.lower))
        build = [
            map_building_params(
                T_nb[i],
                real[i] * first[0],
                real[i] * ~first[0],
                Q0[i],
                spec.spacing,
                spec.smoothness,
                spec.lower + inset,
                spec.upper - inset,
                q_neighbours=Q_nb[i],
                smooth=smooth[i],
            )
            for i in range(P)
        ]
        build = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *build)
        world, params, weights = self._fixed
        return Q0, Problem(world, {**params, BUILD_TERM: build}, weights), starts

    def _frontier(self, roadmap: Roadmap) -> np.ndarray:
        """(N,) bool over the map's nodes: which have room for a new neighbour
        (:func:`~roadmap.predict.free_spots`). Nodes only ever lose their room
        as the map grows, so each round tests only the new nodes and the
        frontier nodes near them; the result is the same as testing all."""
        spec, s = self.spec, self.settings
        T = roadmap.tasks[spec.name]
        ref, seen, flags = self._shared.get("frontier", (None, 0, np.zeros(0, bool)))
        if ref is None or ref() is not roadmap or seen > len(T):
            seen, flags = 0, np.zeros(0, bool)
        if seen == len(T):
            return flags
        flags = np.concatenate([flags, np.ones(len(T) - seen, bool)])
        near = np.arange(seen, len(T))
        if seen:
            hits = cKDTree(T[:seen]).query_ball_point(T[seen:], r=2.0 * spec.spacing)
            near = np.union1d(near, np.fromiter((j for h in hits for j in h), np.int64))
        near = near[flags[near]]
        flags[near] = free_spots(T, spec.lower, spec.upper, spec.spacing, s.min_separation, queries=near)
        self._shared["frontier"] = (weakref.ref(roadmap), len(T), flags)
        return flags

    def _accept(self, roadmap: Roadmap, res, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the round's results that become nodes (lowest cost first), and every result's cost h."""
        spec, s = self.spec, self.settings
        cost = np.asarray(res.cost, np.float64) - np.asarray(res.terms[BUILD_TERM], np.float64)
        ok = np.asarray(res.feasible, bool) & np.all(np.isfinite(T), axis=1) & np.isfinite(cost)
        ok &= np.all((T >= spec.lower) & (T <= spec.upper), axis=1)
        if s.max_cost is not None:
            ok &= cost <= s.max_cost
        sep = s.min_separation * spec.spacing
        first = len(roadmap.nodes_in_map(spec.name)) == 0
        if not first and ok.any():
            _, d = roadmap.nearest_task(T[ok], 1, map=spec.name)
            ok[np.nonzero(ok)[0][d[:, 0] < sep]] = False
        kept: list[int] = []
        for i in np.nonzero(ok)[0][np.argsort(cost[ok], kind="stable")]:
            if all(np.linalg.norm(T[i] - T[j]) >= sep for j in kept):
                kept.append(int(i))
        if first and s.first_nodes is not None:
            kept = kept[: s.first_nodes]
        return np.asarray(kept, np.int64), cost

    def step(self, roadmap: Roadmap, seed: int, rnd: int) -> tuple[int, int]:
        """Run round ``rnd``: one batched solve, accepted results added as nodes.

        Returns:
          ``(added, evals)``.
        """
        if not isinstance(roadmap, Roadmap):
            raise InvalidParameterError(f"roadmap must be a roadmap.Roadmap, got {type(roadmap).__name__}")
        seed, rnd = checks.check_seed(seed), checks.check_int(rnd, "rnd", minimum=0, maximum=2**31 - 1)
        self._register(roadmap)
        added, evals, _ = self._apply(roadmap, self._solve_round(roadmap, seed, rnd))
        return added, evals

    def _solve_round(self, roadmap: Roadmap, seed: int, rnd: int):
        """The round's solves (the roadmap is only read): what :meth:`_apply` needs."""
        P = self.settings.problems_per_round
        Q0, problems, starts = self._problems(roadmap, seed, rnd)
        base = jax.random.fold_in(jax.random.key(int(seed)), rnd)
        keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(P))
        oparams = self._oparams["first" if np.all(starts < 0) else "node"]
        res = self.solver.solve_batch(Q0, keys=keys, problems=problems, optimizer_params=oparams)
        T = self.task_points(res.q)
        kept, cost = self._accept(roadmap, res, T)
        return res, T, kept, cost, starts

    def _apply(self, roadmap: Roadmap, solved) -> tuple[int, int, int]:
        """Add a solved round's accepted results to the roadmap: ``(added, evals, nonfinite)``."""
        res, T, kept, cost, starts = solved
        room = self.settings.max_nodes - len(roadmap.nodes_in_map(self.spec.name))
        kept = kept[: max(room, 0)]
        if len(kept):
            roadmap.add_nodes(res.q[kept].astype(np.float64), T[kept], cost[kept], map=self.spec.name)
        won = set(kept.tolist())
        for i, node in enumerate(starts.tolist()):
            if node >= 0:
                roadmap.record_trial(node, i in won)
        return len(kept), int(np.sum(res.n_evals)), int(np.sum(res.n_nonfinite))

    # ------------------------------------------------------------------ grow
    def new_roadmap(self) -> Roadmap:
        """An empty roadmap for the spec's robot, with the map registered."""
        r = self.spec.robot
        rm = Roadmap(r.motor_names, model_name=r.name, model_hash=r.model_hash)
        self._register(rm)
        return rm

    def _register(self, rm: Roadmap) -> None:
        if self.spec.name not in rm.map_names:
            rm.add_map(self.spec.name, task_dim=self.spec.task_dim, spacing=self.spec.spacing, **self.spec.describe())
        elif rm.task_dim(self.spec.name) != self.spec.task_dim:
            raise InvalidParameterError(f"map {self.spec.name!r} of the roadmap has another task dimension")

    def grow(
        self,
        *,
        seed: int = 0,
        progress: bool | Callable[[dict[str, Any]], Any] = False,
        checkpoint: str | os.PathLike | None = None,
        resume: bool = False,
        roadmap: Roadmap | None = None,
    ) -> tuple[Roadmap, GrowStats]:
        """Grow the map until a stop rule holds, then connect its nodes.

        Args:
          seed: the build's seed (same seed, same map).
          progress: True: show a tqdm bar (nodes, coverage, success rate);
            False: nothing; a function: ``progress(row)`` called after every
            round (once the checkpoint holds it) with that round's
            :attr:`GrowStats.history` row (a copy) plus ``"success_rate"``
            (so far), ``"max_nodes"`` and ``"initial_nodes"`` (the map's
            nodes before this call's first round).
          checkpoint: file written atomically after every round (the roadmap,
            the round index, the statistics); None: no checkpoint. On several
            hosts only process 0 writes it (put it on a shared file system
            for every process to resume from it).
          resume: continue from ``checkpoint`` if it exists (same spec name,
            seed and map-shaping settings required; the stop rules may change).
          roadmap: grow into this roadmap (other maps are kept); default a new
            one. Ignored when resuming: the checkpoint holds the roadmap.

        Returns:
          ``(roadmap, stats)``.

        Interrupting (Ctrl-C / SIGINT, or SIGTERM when no other handler is
        installed) loses at most the round in flight: the checkpoint keeps the
        last completed round, and :class:`GrowInterrupted` (a
        ``KeyboardInterrupt``) is raised carrying the roadmap of the completed
        rounds and the statistics (``stop_reason == "interrupted"``).

        Raises:
          InvalidParameterError: a checkpoint from another build.
          RoadmapFileError: an unreadable, corrupt or foreign checkpoint.
          GrowInterrupted: on Ctrl-C or SIGTERM, after the checkpoint was saved.
        """
        t_start = time.perf_counter()
        seed = checks.check_seed(seed)
        if not (callable(progress) or isinstance(progress, bool | np.bool_)):
            raise InvalidParameterError(
                f"progress must be True, False or a function of a round's statistics, got {progress!r}"
            )
        checks.check_bool(resume, "resume")
        if checkpoint is not None:
            checkpoint = check_path(checkpoint, "grow", "checkpoint")
        if roadmap is not None and not isinstance(roadmap, Roadmap):
            raise InvalidParameterError(f"roadmap must be a roadmap.Roadmap or None, got {type(roadmap).__name__}")
        spec = self.spec
        mine = checkpoint if jax.process_index() == 0 else None  # process 0 writes it: a second build is refused
        with _Signals() as signals, output_lock(mine, what="checkpoint"):
            rm, rnd, idle, stats = self._start(seed, checkpoint, resume, roadmap)
            try:
                self._rounds(rm, seed, rnd, idle, stats, checkpoint, progress, signals, t_start)
                t0 = time.perf_counter()
                stats.edges = self.connect(rm)
                stats.connect_s = time.perf_counter() - t0
            except KeyboardInterrupt as exc:
                signals.stopping = True
                if isinstance(exc, GrowInterrupted):
                    raise
                stats.stop_reason = "interrupted"
                stats.nodes = len(rm.nodes_in_map(spec.name))
                stats.wall_s = time.perf_counter() - t_start
                raise GrowInterrupted(rm, stats, checkpoint, signals.received or "SIGINT") from None
        stats.wall_s = time.perf_counter() - t_start
        return rm, stats

    def _rounds(
        self,
        rm: Roadmap,
        seed: int,
        rnd: int,
        idle: int,
        stats: GrowStats,
        checkpoint,
        progress: bool | Callable[[dict[str, Any]], Any],
        signals: _Signals,
        t_start: float,
    ) -> None:
        """The growth loop. A round's solves may be interrupted (the round is
        lost); adding its nodes, updating the statistics and writing the
        checkpoint are not: a signal arriving then is raised once they are done,
        so the roadmap and the checkpoint always hold whole rounds."""
        s, spec = self.settings, self.spec
        initial = len(rm.nodes_in_map(spec.name))
        report, close = _progress(progress, s.max_nodes, initial, spec.name)
        try:
            while True:
                stats.nodes, stats.coverage = len(rm.nodes_in_map(spec.name)), self.coverage(rm)
                reason = self._stop(stats, rnd, idle, time.perf_counter() - t_start)
                if reason:
                    stats.stop_reason = reason
                    return
                t0 = time.perf_counter()
                solved = self._solve_round(rm, seed, rnd)
                with signals.deferred():
                    added, evals, bad = self._apply(rm, solved)
                    dt = time.perf_counter() - t0
                    rnd, idle = rnd + 1, 0 if added else idle + 1
                    stats.rounds, stats.solves = rnd, stats.solves + s.problems_per_round
                    stats.evals, stats.nonfinite = stats.evals + evals, stats.nonfinite + bad
                    stats.solve_s += dt
                    stats.history.append(
                        {
                            "round": rnd,
                            "nodes": len(rm.nodes_in_map(spec.name)),
                            "added": added,
                            "coverage": self.coverage(rm),
                            "time_s": dt,
                            "evals": evals,
                            "nonfinite": bad,
                        }
                    )
                    stats.success_rate = sum(h["added"] for h in stats.history) / max(stats.solves, 1)
                    stats.nodes, stats.coverage = stats.history[-1]["nodes"], stats.history[-1]["coverage"]
                    if checkpoint is not None:
                        self._save(checkpoint, rm, seed, rnd, idle, stats)
                if report is not None:
                    row = dict(stats.history[-1], success_rate=stats.success_rate)
                    report(row | {"max_nodes": s.max_nodes, "initial_nodes": initial})
        finally:
            close()

    def _stop(self, stats: GrowStats, rnd: int, idle: int, elapsed: float) -> str:
        s = self.settings
        if stats.nodes and stats.coverage >= s.target_coverage:
            return "covered"
        if stats.nodes >= s.max_nodes:
            return "max_nodes"
        if s.max_rounds is not None and rnd >= s.max_rounds:
            return "max_rounds"
        if idle >= s.patience_rounds:
            return "no_growth"
        if s.time_budget_s is not None and elapsed >= s.time_budget_s:
            return "time_budget"
        return ""

    # ------------------------------------------------------------ checkpoints
    def _start(self, seed, checkpoint, resume, roadmap):
        if resume and checkpoint is not None and os.path.exists(checkpoint):
            st = load_checkpoint(checkpoint)
            where = f"checkpoint {os.fspath(checkpoint)!r}"
            missing = [k for k in _CHECKPOINT_KEYS if k not in st]
            if missing:
                raise RoadmapFileError(f"{where} is not a grower checkpoint: it has no {', '.join(missing)}")
            want = {
                "grower.map": self.spec.name,
                "grower.seed": int(seed),
                "grower.fingerprint": self.settings.fingerprint(),
            }
            for key, value in want.items():
                if st.get(key) != value:
                    raise InvalidParameterError(
                        f"{where} is from another build: {key} is {st.get(key)!r}, this build has {value!r}"
                    )
            rm = roadmap_from_state(
                {k[len("roadmap.") :]: v for k, v in st.items() if k.startswith("roadmap.")},
                source=os.fspath(checkpoint),
            )
            r = self.spec.robot
            check_model(rm.meta, model_name=r.name, model_hash=r.model_hash, motor_names=r.motor_names, context=where)
            if self.spec.name not in rm.map_names:
                raise RoadmapFileError(f"{where} holds no map {self.spec.name!r}")
            self._check_same_map(rm, where)
            # what a map file loaded for this robot would refuse (load(..., lower=, upper=, in_box=)): the same checks
            check_nodes(rm, lower=r.lower, upper=r.upper, in_box=[self.spec.name], where=where)
            stats, rnd, idle = _checkpoint_stats(st, where)
            _check_counts(stats, rm, self.spec.name, where)
            stats.edges = stats.connect_s = 0
            return rm, rnd, idle, stats
        if roadmap is None:
            rm = self.new_roadmap()
        else:
            rm, r = roadmap, self.spec.robot
            check_model(rm.meta, model_name=r.name, motor_names=r.motor_names, context="grow(roadmap=...)")
            check_nodes(rm, lower=r.lower, upper=r.upper, where="grow(roadmap=...)", error=InvalidParameterError)
        self._register(rm)
        return rm, 0, 0, GrowStats()

    def _check_same_map(self, rm: Roadmap, where: str) -> None:
        """Refuse a checkpoint whose map was grown with other map arguments
        (task dimension, spacing, box, cost): the settings' fingerprint covers
        the rest."""
        name = self.spec.name
        if rm.task_dim(name) != self.spec.task_dim:
            raise RoadmapFileError(
                f"{where}: map {name!r} has task dimension {rm.task_dim(name)}, this build's has {self.spec.task_dim}"
            )
        probe = Roadmap(rm.meta.motor_names)
        probe.add_map(name, task_dim=self.spec.task_dim, spacing=self.spec.spacing, **self.spec.describe())
        old, new = rm.meta.maps[name], probe.meta.maps[name]
        diff = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        if diff:
            shown = ", ".join(f"{k} {old.get(k)!r} (now {new.get(k)!r})" for k in diff[:2] if k != "cost")
            raise InvalidParameterError(
                f"{where} was grown with other map arguments "
                f"({shown or 'another cost'}); use the same ones or start afresh"
            )

    def _save(self, path, rm: Roadmap, seed: int, rnd: int, idle: int, stats: GrowStats) -> None:
        if jax.process_index() != 0:
            return  # several hosts (jax.distributed): every process holds the same map; process 0 writes it
        state: dict[str, Any] = {f"roadmap.{k}": v for k, v in roadmap_to_state(rm).items()}
        state.update(
            {
                "grower.map": self.spec.name,
                "grower.seed": int(seed),
                "grower.round": int(rnd),
                "grower.idle": int(idle),
                "grower.fingerprint": self.settings.fingerprint(),
                "grower.stats": stats.to_json(),
            }
        )
        save_checkpoint(path, state)


_CHECKPOINT_KEYS = ("grower.map", "grower.seed", "grower.round", "grower.idle", "grower.fingerprint", "grower.stats")


def _checkpoint_stats(st: dict[str, Any], where: str) -> tuple[GrowStats, int, int]:
    """The statistics, round and idle count of a checkpoint, validated
    (:func:`roadmap.io.check_counter` and :func:`roadmap.io.check_json_record`)."""
    rnd = check_counter(st["grower.round"], "round", where)
    idle = check_counter(st["grower.idle"], "idle count", where)
    row = {"round": 0, "nodes": 0, "added": 0, "coverage": 0.0, "time_s": 0.0, "evals": 0, "nonfinite": 0}
    template = {**GrowStats().to_json(), "history": [row]}  # newer fields are dropped
    stats = GrowStats(**check_json_record(st["grower.stats"], template, "statistics", where))
    if stats.rounds != rnd or len(stats.history) != rnd or idle > rnd:
        raise RoadmapFileError(
            f"{where} is inconsistent: round {rnd} but statistics of {stats.rounds} rounds "
            f"({len(stats.history)} in the history), idle count {idle}"
        )
    return stats, rnd, idle


def _check_counts(stats: GrowStats, rm: Roadmap, name: str, where: str) -> None:
    """The checkpoint's statistics against its roadmap: each history row is one
    round (``round`` 1, 2, ...), its ``nodes`` the map's count after that round
    (the one before plus ``added``), and the last row's count the roadmap's, as is ``nodes``."""
    h, held = stats.history, len(rm.nodes_in_map(name))

    def refuse(what: str) -> None:
        raise RoadmapFileError(f"{where} is inconsistent: {what}")

    for i, row in enumerate(h):
        if row["round"] != i + 1:
            refuse(f"statistics.history[{i}] is of round {row['round']}, not {i + 1}")
        if not i and row["nodes"] < row["added"]:
            refuse(f"statistics.history[0] added {row['added']} nodes but ends with {row['nodes']}")
        if i and row["nodes"] != h[i - 1]["nodes"] + row["added"]:
            refuse(
                f"statistics.history[{i}] ends with {row['nodes']} nodes after adding {row['added']} "
                f"to the {h[i - 1]['nodes']} of the round before"
            )
    if h and h[-1]["nodes"] != held:
        refuse(f"its statistics end with {h[-1]['nodes']} nodes in map {name!r}, its roadmap holds {held}")
    # statistics.nodes: the count after the last round (checkpoints written before 2026-12-24 held the
    # count at its start, as the build had it when it wrote them: both are the roadmap's own)
    counts = {held} | ({held - h[-1]["added"]} if h else set())
    if stats.nodes not in counts:
        refuse(f"its statistics count {stats.nodes} nodes, its roadmap holds {held} in map {name!r}")


class GrowInterrupted(KeyboardInterrupt):
    """A build stopped by Ctrl-C (SIGINT) or SIGTERM; the completed rounds are kept.

    A ``KeyboardInterrupt``, so code that does not know it stops as on any
    Ctrl-C. When it is raised, the checkpoint (if the build has one) already
    holds the last completed round: ``grow(..., resume=True)`` continues from
    there to the map an uninterrupted build gives.

    Attributes:
      roadmap: the roadmap after the last completed round (with the edges made
        so far if the signal came while connecting the nodes).
      stats: the build's :class:`GrowStats`, ``stop_reason == "interrupted"``.
      checkpoint: the checkpoint path, or None.
      signal: ``"SIGINT"`` or ``"SIGTERM"``.
    """

    def __init__(self, roadmap: Roadmap, stats: GrowStats, checkpoint, signal_name: str):
        self.roadmap, self.stats, self.signal = roadmap, stats, signal_name
        self.checkpoint = None if checkpoint is None else os.fspath(checkpoint)
        where = f"; checkpoint {self.checkpoint!r} holds them" if self.checkpoint else ""
        super().__init__(
            f"map build interrupted by {signal_name} after {stats.rounds} completed "
            f"round(s), {stats.nodes} node(s){where}"
        )

    def __reduce__(self):
        return (KeyboardInterrupt, (str(self),))


class _Signals:
    """SIGINT and SIGTERM during a build: raised as KeyboardInterrupt, except
    inside :meth:`deferred`, where they are held until the block ends.

    Handlers are installed only in the main thread and only over the default
    ones (a handler the application installed is left alone); they are
    restored on exit.
    """

    def __init__(self) -> None:
        self.received = ""
        self.stopping = False  # set once the build handles its interrupt: later signals are ignored
        self._deferring = False
        self._pending: str = ""
        self._old: dict[int, Any] = {}

    def __enter__(self) -> Self:
        if threading.current_thread() is not threading.main_thread():
            return self
        defaults = {signal.SIGINT: signal.default_int_handler}
        if hasattr(signal, "SIGTERM"):
            defaults[signal.SIGTERM] = signal.SIG_DFL
        for sig, default in defaults.items():
            if signal.getsignal(sig) is default:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _handle(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if self.stopping:
            return  # a second Ctrl-C while the first unwinds the build: it is stopping already
        self.received = self.received or name
        if self._deferring:
            self._pending = self._pending or name
            return
        raise KeyboardInterrupt(name)

    @contextmanager
    def deferred(self):
        self._deferring = True
        try:
            yield
        finally:
            self._deferring = False
        if self._pending:
            name, self._pending = self._pending, ""
            raise KeyboardInterrupt(name)


def _progress(progress, total: int, initial: int, name: str):
    """The per-round report function of ``grow(progress=...)`` (None: none) and its closer."""
    if callable(progress):
        return progress, lambda: None
    if not progress:
        return None, lambda: None
    from tqdm.auto import tqdm

    bar = tqdm(total=total, initial=initial, desc=f"map {name}", unit="node")

    def report(row: dict[str, Any]) -> None:
        bar.update(row["added"])
        bar.set_postfix(cov=f"{row['coverage']:.2f}", succ=f"{row['success_rate']:.2f}")

    return report, bar.close


def grow(
    spec: MapSpec,
    settings: GrowSettings | None = None,
    *,
    seed: int = 0,
    progress: bool | Callable[[dict[str, Any]], Any] = False,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    roadmap: Roadmap | None = None,
) -> tuple[Roadmap, GrowStats]:
    """Grow one map (see :class:`Grower` and :meth:`Grower.grow`).

    Args:
      spec: the :class:`MapSpec` (e.g. ``roadmap.maps.MAPS["reach"]()``).
      settings: the :class:`GrowSettings`.
      seed, progress, checkpoint, resume, roadmap: see :meth:`Grower.grow`.

    Returns:
      ``(roadmap, stats)``.

    Example:
      >>> from roadmap import maps                              # doctest: +SKIP
      >>> rm, stats = grow(maps.reach(), GrowSettings(max_nodes=50), seed=0, progress=True)  # doctest: +SKIP
    """
    return Grower(spec, settings).grow(
        seed=seed, progress=progress, checkpoint=checkpoint, resume=resume, roadmap=roadmap
    )
