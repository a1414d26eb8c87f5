"""Device-side validity checks of straight joint-space segments (roadmap edges).

An edge of a task-relevant roadmap is the straight motor-space segment
between two postures; it is usable in a world when every posture along it is
collision-free (and satisfies the hard cost terms, e.g. a collision term that
ignores a held object). :class:`EdgeChecker` samples each segment at points
no more than ``max_step`` radians apart in every motor (the same rule as the
planner's densification), runs :func:`ngik_jax.forward` with contacts on all
points of all edges in ONE vmapped, jitted call, and reduces the per-point
verdicts to one per edge on the device.

Shapes are bucketed so that recompiles stay rare: the points of one call are
padded up to the smallest of a few fixed sizes (``point_buckets``), and calls
with more points are split into chunks of the largest size. The world is an
argument of the compiled function: moving obstacles never recompiles.

The checker provides the two adapter signatures of the host-side roadmap:

* ``edge_ok(qa, qb) -> bool (E,)`` for a fixed world (what
  :meth:`roadmap.Roadmap.connect_knn` calls), from :meth:`EdgeChecker.for_world`
  or :meth:`EdgeChecker.edge_ok`;
* ``edge_checker(qa, qb, world_key) -> bool (E,)`` (what
  :class:`roadmap.Planner` calls): the checker itself; worlds are registered
  under their key with :meth:`EdgeChecker.register` / :meth:`EdgeChecker.for_world`.
"""

from __future__ import annotations

import functools
import numbers
from collections.abc import Callable, Hashable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ngik_jax import checks
from ngik_jax.costs import Cost, Term
from ngik_jax.errors import InvalidParameterError, ShapeError, UnknownNameError
from ngik_jax.geometry import treefk
from ngik_jax.geometry.kinematics import forward
from ngik_jax.sharding import BatchPlacement
from ngik_jax.world import World, default_world

from .world_keys import world_key_from_arrays

__all__ = ["CHECKER_LOOP", "MAX_CHECK_POINTS", "EdgeChecker", "map_checker", "segment_points", "world_key"]


def world_key(world: World) -> bytes:
    """The planner's world key of a :class:`~ngik_jax.World` (its poses' bytes, float32).

    Args:
      world: the world.

    Returns:
      A 32-byte digest; equal poses give equal keys.
    """
    if not isinstance(world, World):
        raise InvalidParameterError(f"world must be a ngik_jax.World, got {type(world).__name__}")
    return world_key_from_arrays(np.asarray(world.mocap_pos, np.float32), np.asarray(world.mocap_quat, np.float32))


CHECKER_LOOP = "auto"
"""How the checker's program walks the tree's depths, on every platform
(:func:`ngik_jax.geometry.treefk.loop_mode`): the scans of ``"auto"``. A check
is a few thousand points, so compiling is most of a first query: on one H200
(``python benchmarks/latency.py --parts first --first polish,map,plan``, fresh
processes, empty cache; ``benchmarks/results/latency_gpu_first*.json``) the first
A* query with edge checks took 4.6 s with the scans against 6.7 s with the
unrolled depths that GPUs use elsewhere, and a warm query 0.006 s against
0.003 s. (Measured by running the whole library under ``NGIK_TREEFK_LOOP=auto``:
the Newton polish's first solve and a map's first round compiled no faster
that way, 32.3 s against 33.7 s and 18.6 s against 17.6 s, and ran 3.2 and 1.7
times slower warm, so they keep the platform's default.)"""

MAX_CHECK_POINTS = 10**9
"""Default most sample points one :meth:`EdgeChecker.check` call evaluates
(device memory does not grow with it: calls run in chunks of the largest
point bucket; this bounds the time of absurd requests, e.g. a tiny max_step)."""


def segment_points(qa: np.ndarray, qb: np.ndarray, max_step: float) -> np.ndarray:
    """How many points sample each segment so no motor moves more than ``max_step``.

    Args:
      qa, qb: (E, n) segment ends.
      max_step: largest per-motor change between consecutive points (rad), > 0.

    Returns:
      (E,) int64 point counts, both ends included (1 for a zero-length edge).

    Raises:
      InvalidParameterError: a count beyond int64 (segments far longer than
        max_step: a unit mistake, or max_step too small).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        span = np.max(np.abs(qb - qa), axis=1) if qa.shape[1] else np.zeros(len(qa))
        steps = np.ceil(span / max_step - 1e-9)
    if not np.all(steps < 2.0**62):  # NaN and inf too
        worst = float(np.nanmax(np.where(np.isnan(steps), np.inf, steps)))
        raise InvalidParameterError(
            f"a segment would need {worst:.3g} sample points at max_step={max_step:g}: "
            "take a larger max_step (or check the postures' units)"
        )
    return steps.astype(np.int64).clip(min=0) + 1


def _hard_cost(cost: Cost | Term | None) -> Cost | None:
    if cost is None:
        return None
    if isinstance(cost, Term):
        cost = Cost({"edge": cost})
    if not isinstance(cost, Cost):
        raise InvalidParameterError(f"cost must be a ngik_jax.Cost, a Term or None, got {type(cost).__name__}")
    hard = {n: t for n, t in cost.terms.items() if t.hard}
    if not hard:
        raise InvalidParameterError(
            f"the edge checker's cost has no hard term (terms {list(cost.names)}): only hard terms are checked"
        )
    return Cost(hard)


class EdgeChecker:
    """Batched, jitted validity check of straight joint-space segments.

    A point of a segment is valid when (``check_pairs``) none of the robot's
    declared contact pairs is closer than ``margin`` (penetrating, for the
    default 0) and (when a cost is given) every hard term of that cost is
    zero. An edge is valid when all its sample points are.

    Args:
      robot: the :class:`~ngik_jax.Robot`.
      cost: None, a hard :class:`~ngik_jax.Term` (e.g. ``costs.collision(robot,
        ignore="box")``) or a :class:`~ngik_jax.Cost`, whose hard terms are
        checked (soft terms are ignored; a cost without hard terms is refused).
      max_step: largest per-motor change between consecutive sample points (rad).
      check_pairs: also require every declared pair to keep ``margin``; turn
        it off when a hard collision term that ignores some pairs (a held
        object) decides instead.
      margin: distance (m) below which a declared pair counts as colliding.
      world: the default world (``world_key=None``); default the model's.
      point_buckets: increasing point counts that calls are padded to; the
        largest is also the chunk size of big calls (a segment needing more
        points is checked as consecutive pieces). One compile per bucket used.
      devices: where the sample points are evaluated (see
        :mod:`ngik_jax.sharding`): the points of a call are split over the
        devices, the answer is the same on any number of them.
      max_points: most sample points one call may need; a call beyond it is
        refused with the estimate before anything runs.

    Its counters: ``n_calls`` (calls of :meth:`check`), ``n_points`` (sample
    points evaluated), ``n_edges`` and ``n_blocked`` (segments checked, and of
    those found invalid), ``n_traces`` (compiles). For a progress bar, pass
    ``progress=`` to :meth:`check` (or to the checker's call).

    Example:
      >>> checker = EdgeChecker(robot)                        # doctest: +SKIP
      >>> edge_ok, key = checker.for_world(world)             # doctest: +SKIP
      >>> roadmap.connect_knn(8, edge_ok)                     # doctest: +SKIP
      >>> Planner(roadmap, checker).plan(q, goal, world_key=key)  # doctest: +SKIP
    """

    def __init__(
        self,
        robot,
        cost: Cost | Term | None = None,
        *,
        max_step: float = 0.05,
        check_pairs: bool = True,
        margin: float = 0.0,
        world: World | None = None,
        point_buckets: Sequence[int] = (256, 4096),
        devices: Any = "auto",
        max_points: int = MAX_CHECK_POINTS,
    ):
        checks.check_robot(robot)
        max_step = checks.check_float(max_step, "max_step", positive=True)
        margin = checks.check_float(margin, "margin", minimum=0.0, float32=True)
        check_pairs = checks.check_bool(check_pairs, "check_pairs")
        if isinstance(point_buckets, str | bytes) or not isinstance(point_buckets, Sequence):
            raise InvalidParameterError(f"point_buckets must be a list of integers >= 2, got {point_buckets!r}")
        buckets = sorted(
            {checks.check_int(b, "point_buckets entries", minimum=2, maximum=2**24) for b in point_buckets}
        )
        if not buckets:
            raise InvalidParameterError(f"point_buckets must be integers >= 2, got {point_buckets!r}")
        self.robot = robot
        self.hard = _hard_cost(cost)
        if not check_pairs and self.hard is None:
            raise InvalidParameterError("check_pairs=False needs a cost with hard terms: nothing would be checked")
        if check_pairs and robot.npair == 0:
            raise InvalidParameterError(f"robot {robot.name!r} declares no contact pairs to check")
        if isinstance(max_points, bool) or not isinstance(max_points, numbers.Integral) or max_points < 1:
            raise InvalidParameterError(f"max_points must be an integer >= 1, got {max_points!r}")
        self.max_points = int(max_points)
        self.max_step = float(max_step)
        self.check_pairs = bool(check_pairs)
        self.margin = float(margin)
        self.point_buckets = tuple(buckets)
        self.default_world = default_world(robot) if world is None else checks.check_world(robot, world)
        self._worlds: dict[Hashable, World] = {}
        self.n_traces = 0  # compiles of the device function (one per bucket used)
        self.n_calls = 0
        self.n_points = 0
        self.n_edges = 0  # segments checked (all calls)
        self.n_blocked = 0  # of which invalid
        self.placement = BatchPlacement(devices)
        self._device = jax.jit(self._check_points)

    # ------------------------------------------------------------ device side
    def _point_ok(self, q, world, params):
        # exact distances are read up to the margin (the pair check) and the hard terms' range
        ranges = [jnp.float32(self.margin)] if self.check_pairs else []
        if self.hard is not None and self.hard.needs_contacts:
            ranges.append(self.hard.contact_range(params))
        reach = None if not ranges or any(r is None for r in ranges) else functools.reduce(jnp.maximum, ranges)
        poses = forward(self.robot, q, world, contacts=True, contact_range=reach)
        ok = jnp.bool_(True)
        if self.check_pairs:
            ok = ok & jnp.all(poses.contact_dist >= self.margin)
        if self.hard is not None:
            ok = ok & self.hard.evaluate(poses, q, world, params).feasible
        return ok

    def _check_points(self, qa, qb, edge, alpha, real, world, params):
        """(N_b, n) ends, (N_b,) point -> edge index, fraction, realness -> (N_b,) bool per edge slot."""
        self.n_traces += 1  # runs while tracing only: counts compiles
        a, b = qa[edge], qb[edge]
        q = a + alpha[:, None] * (b - a)
        with treefk.loop_mode(CHECKER_LOOP):
            ok = jax.vmap(lambda x: self._point_ok(x, world, params))(q) | ~real
        bad = jax.ops.segment_sum((~ok).astype(jnp.int32), edge, num_segments=qa.shape[0])
        return bad == 0

    # ------------------------------------------------------------- host side
    def _bucket(self, n_points: int) -> int:
        for b in self.point_buckets:
            if n_points <= b:
                return b
        return 1 << (int(n_points) - 1).bit_length()  # one edge longer than the largest bucket

    def _chunks(self, counts: np.ndarray) -> list[tuple[int, int]]:
        """Consecutive edge ranges whose point totals fit the largest bucket."""
        cap, out, start = self.point_buckets[-1], [], 0
        cum = np.cumsum(counts)
        while start < len(counts):
            base = cum[start - 1] if start else 0
            end = int(np.searchsorted(cum, base + cap, side="right"))
            end = max(end, start + 1)
            out.append((start, end))
            start = end
        return out

    def _run(self, qa: np.ndarray, qb: np.ndarray, counts: np.ndarray, world: World) -> np.ndarray:
        total = int(counts.sum())
        nb = self._bucket(total)  # edges have >= 1 point each: nb edge slots always suffice
        n = self.robot.n_motors
        A = np.zeros((nb, n), np.float32)
        B = np.zeros((nb, n), np.float32)
        A[: len(qa)], B[: len(qb)] = qa, qb
        edge = np.zeros(nb, np.int32)
        alpha = np.zeros(nb, np.float32)
        real = np.zeros(nb, bool)
        edge[:total] = np.repeat(np.arange(len(counts)), counts)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        steps = np.repeat(np.maximum(counts - 1, 1), counts)
        alpha[:total] = (np.arange(total) - first) / steps
        real[:total] = True
        params = self.hard.params if self.hard is not None else None
        place = self.placement
        shared = place.replicate((A, B, world, params))
        ok = self._device(*shared[:2], *place.put((edge, alpha, real), nb), *shared[2:])
        self.n_points += total
        return place.gather(ok, len(counts))

    def check(
        self,
        qa: Any,
        qb: Any,
        world: World | None = None,
        *,
        progress: Callable[[int, int], Any] | None = None,
    ) -> np.ndarray:
        """Validity of straight segments ``qa[i] -> qb[i]`` in a world.

        Args:
          qa: (E, n_motors) segment starts, radians.
          qb: (E, n_motors) segment ends.
          world: the world; default the checker's default world.
          progress: None, or ``progress(done, total)`` called with ``(0, E)``
            before the first device call and ``(done, E)`` after each chunk
            (``done``: segments fully checked so far, ending at ``E``); the
            first call's compile runs between the first two reports
            (:attr:`n_traces` is 0 until then). Not called when ``E == 0``.

        Returns:
          (E,) bool, True where every sample point of the segment is valid.

        Raises:
          ShapeError: mismatched or wrong shapes.
          InvalidParameterError: NaN or infinite postures, or a ``progress``
            that is not callable.
        """
        if progress is not None and not callable(progress):
            raise InvalidParameterError(
                f"progress must be None or a function (done, total), got {type(progress).__name__}"
            )
        qa, qb = self._postures(qa, "qa"), self._postures(qb, "qb")
        if qa.shape != qb.shape:
            raise ShapeError(f"qa and qb must have the same shape, got {qa.shape} and {qb.shape}")
        self.n_calls += 1
        if len(qa) == 0:
            return np.zeros(0, bool)
        world = self.default_world if world is None else checks.check_world(self.robot, world)
        counts = segment_points(qa, qb, self.max_step)
        total = float(np.sum(counts, dtype=np.float64))
        if total > self.max_points:
            raise InvalidParameterError(
                f"checking these {len(qa)} segments at max_step={self.max_step:g} needs {total:.3g} "
                f"sample points, more than max_points={self.max_points}: take a larger max_step"
            )
        n_segments = len(qa)
        qa, qb, counts, owner = self._pieces(qa, qb, counts)
        if progress is not None:
            progress(0, n_segments)
        # segments done once piece i is: those whose last piece is at or before i
        done = np.arange(1, len(qa) + 1) if owner is None else np.cumsum(np.r_[owner[1:] != owner[:-1], True])
        parts = []
        for s, e in self._chunks(counts):
            parts.append(self._run(qa[s:e], qb[s:e], counts[s:e], world))
            if progress is not None:
                progress(int(done[e - 1]), n_segments)
        ok = np.concatenate(parts)
        if owner is not None:
            whole = np.ones(n_segments, bool)
            np.logical_and.at(whole, owner, ok)  # a segment is free when all its pieces are
            ok = whole
        self.n_edges += n_segments
        self.n_blocked += int(n_segments - ok.sum())
        return ok

    def warm(self, world: World | None = None) -> EdgeChecker:
        """Compile the device program of every point bucket now, so the first :meth:`check` runs at once.

        Checks one degenerate segment (home to home) per bucket, in ``world``
        (default the checker's default world: a world of the same shapes
        reuses the program), and leaves the counters as they were (only
        :attr:`n_traces` counts the compiles). Safe to run in a background
        thread while other work compiles or runs (:func:`roadmap.build_map`
        does, while the map grows).

        Returns:
          The checker.
        """
        world = self.default_world if world is None else checks.check_world(self.robot, world)
        q = np.asarray(self.robot.home, np.float32)[None]
        n_points = self.n_points
        for b in self.point_buckets:
            self._run(q, q, np.array([b]), world)
        self.n_points = n_points
        return self

    def _pieces(self, qa: np.ndarray, qb: np.ndarray, counts: np.ndarray):
        """Split segments needing more points than the largest bucket into
        consecutive pieces that fit it (so device memory stays bounded);
        returns the pieces and each piece's segment (None: nothing split)."""
        cap = self.point_buckets[-1]
        if counts.max() <= cap:
            return qa, qb, counts, None
        per = max(cap - 2, 1)  # steps per piece, one point of slack for rounding
        pieces = np.maximum(1, -(-(counts - 1) // per))
        owner = np.repeat(np.arange(len(qa)), pieces)
        k = np.arange(len(owner)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
        p, d = pieces[owner].astype(np.float64), (qb - qa)[owner]
        a = qa[owner] + (k / p)[:, None] * d
        b = qa[owner] + ((k + 1) / p)[:, None] * d
        last = k == pieces[owner] - 1
        b[last] = qb[owner[last]]  # exact ends
        return a, b, segment_points(a, b, self.max_step), owner

    def _postures(self, q: Any, what: str) -> np.ndarray:
        return checks.check_array(q, what, (None, self.robot.n_motors), float32=True)

    # ------------------------------------------------------------- adapters
    def register(self, world: World) -> bytes:
        """Register a world for :meth:`__call__` and return its key (see :func:`world_key`)."""
        world = checks.check_world(self.robot, world)
        key = world_key(world)
        self._worlds[key] = world
        return key

    @classmethod
    def for_map(cls, spec: Any, **kwargs: Any) -> EdgeChecker:
        """The checker of a map (a :class:`~roadmap.MapSpec`): its hard cost terms where it has
        any, the robot's contact pairs where it has none or asks for them (``spec.check_pairs``).

        Args:
          spec: the map's spec.
          **kwargs: the other arguments of the checker (``max_step``, ``world``, ``devices``...).
        """
        hard = bool(spec.cost.hard_names)
        return cls(spec.robot, spec.cost if hard else None, check_pairs=spec.check_pairs or not hard, **kwargs)

    def for_world(self, world: World | None = None) -> tuple[Callable[[Any, Any], np.ndarray], bytes]:
        """An ``edge_ok(qa, qb)`` bound to a world, and that world's key (registered).

        Args:
          world: the world; default the checker's default world.

        Returns:
          ``(edge_ok, key)``: ``edge_ok(qa (E, n), qb (E, n)) -> bool (E,)`` for
          :meth:`roadmap.Roadmap.connect_knn`, and the key to pass to
          :meth:`roadmap.Planner.plan` (``world_key=key``).
        """
        world = self.default_world if world is None else checks.check_world(self.robot, world)
        return self.edge_ok(world), self.register(world)

    def edge_ok(self, world: World | None = None) -> Callable[[Any, Any], np.ndarray]:
        """``edge_ok(qa, qb) -> bool (E,)`` for a fixed world (default: the checker's)."""
        world = self.default_world if world is None else checks.check_world(self.robot, world)
        return lambda qa, qb: self.check(qa, qb, world)

    def __call__(
        self,
        qa: Any,
        qb: Any,
        world_key: Hashable = None,
        *,
        progress: Callable[[int, int], Any] | None = None,
    ) -> np.ndarray:
        """The planner's ``edge_checker(qa, qb, world_key) -> bool (E,)``.

        Args:
          qa, qb: (E, n_motors) segment ends.
          world_key: a key returned by :meth:`register` / :meth:`for_world`, or
            None for the default world.
          progress: see :meth:`check`.

        Raises:
          UnknownNameError: the key was never registered.
        """
        if world_key is None:
            world = self.default_world
        else:
            try:
                world = self._worlds[world_key]
            except (KeyError, TypeError):
                raise UnknownNameError(
                    f"unknown world key {world_key!r}: register the world with checker.register(world) "
                    f"or checker.for_world(world) ({len(self._worlds)} registered)"
                ) from None
        return self.check(qa, qb, world, progress=progress)


def map_checker(robot, spec: Any = None, **kwargs: Any) -> EdgeChecker:
    """The edge checker of a map: the one constructor the grower
    (:attr:`Grower.checker <roadmap.grower.Grower.checker>`),
    :func:`roadmap.build.build_map` and ``trm`` use.

    Args:
      robot: the :class:`~ngik_jax.Robot` (the spec's, where one is given).
      spec: the map's :class:`~roadmap.MapSpec` (:meth:`EdgeChecker.for_map`:
        its hard terms, or the contact pairs), or None where it is unknown (a
        map file read without its spec): the robot's contact pairs.
      **kwargs: the checker's other arguments (``max_step``, ``world``,
        ``point_buckets``, ``devices``...).
    """
    if spec is None:
        return EdgeChecker(robot, **kwargs)
    if spec.robot is not robot:
        raise InvalidParameterError("map_checker: the robot must be the spec's robot")
    return EdgeChecker.for_map(spec, **kwargs)
