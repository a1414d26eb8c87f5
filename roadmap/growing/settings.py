"""How to grow a map and what a build did: :class:`GrowSettings` and :class:`GrowStats`.

The settings of :class:`~roadmap.grower.Grower` (solver, acceptance, stop
rules, edges), each field checked when the settings are made, with measured
presets (:meth:`GrowSettings.preset`) and the fingerprint a resumed build
checks; the statistics a build returns and its checkpoint stores.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from ngik_jax import checks
from ngik_jax.errors import InvalidParameterError
from ngik_jax.optimizers import MAX_EVALS
from ngik_jax.polish import PolishSettings, polish_settings
from ngik_jax.settings import SearchSettings, StopSettings

from ..storing.validate import MAX_COUNT

__all__ = ["MAX_NEIGHBOURS", "STOP_FIELDS", "GrowSettings", "GrowStats"]

MAX_NEIGHBOURS = 4096
"""Most neighbours a setting may ask for (``k``, ``k_repel``, ``connect_k``):
every solve of a round carries ``k + k_repel`` neighbour slots, and every
node's edge search ``connect_k`` candidates."""
STOP_FIELDS = ("target_coverage", "max_nodes", "max_rounds", "patience_rounds", "time_budget_s")
"""The stop rules of :class:`GrowSettings` (:meth:`Grower.with_stops <roadmap.grower.Grower.with_stops>` changes them)."""
_STOP_FIELDS = STOP_FIELDS  # the old private name
_EDGE_FIELDS = ("connect_k", "connect_radius", "connect_max_length", "edge_step")


# --------------------------------------------------------------------------- #
# Settings and statistics.
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class GrowSettings:
    """How to grow a map.

    Solver (per problem):
      problems_per_round: solves per round, all in one device batch (fixed: no recompile).
      popsize: xNES population.
      max_evals: evaluation budget per solve, search and polish together
        (the polish's worst case is ``polish_steps`` times two populations,
        three where the population is smaller than the motor count + 1).
      patience_evals: stop a solve after this many evaluations without improvement.
      sigma0: xNES initial step size (rad) of the first solves, which start
        from the spec's start posture with no node near (the paper: 0.4, a
        global search; 0.1 finds the node nearest the start posture, which
        the rest of the map then continues).
      node_sigma0: xNES initial step size (rad) of the solves that start from
        a map node: a new node lies a spacing away, a small step in joint
        space, so the search starts local; None: ``sigma0`` (the paper).
      eta_sigma, eta_B: xNES learning rates; 0.15 suits large populations far
        better than the published (9 + 3 ln d) / (5 d sqrt d) = 0.0153 at d = 41.
      noise_std: robustness noise (rad) on evaluated postures.
      polish, polish_steps, polish_gradient: the solver's polish of each
        solve's best posture (see :class:`~ngik_jax.Solver`): it converges
        what the search leaves loose, above all the motors the task does
        not use, which is what makes neighbouring nodes neighbouring
        postures; ``"none"``: the search alone (the paper). ``max_evals``
        covers search and polish together.
      predict: start a solve from the posture the start node's neighbours
        predict at the new node's likely place (a local linear model of the
        map, :mod:`roadmap.predict`) instead of the start node's own; False:
        the paper's start.

    The solver's fields reach the grower's :class:`~ngik_jax.Solver` as its
    settings objects, :attr:`search_settings`, :attr:`stop_settings` and
    :attr:`polish_settings` (the fields stay flat: the keywords, the
    ``dataclasses.replace`` calls and the checkpoints' fingerprint of earlier
    versions read them).

    Every field is checked when the settings are made (an
    :class:`~ngik_jax.InvalidParameterError` naming it): counts are integers
    (``k``, ``k_repel`` and ``connect_k`` at most :data:`MAX_NEIGHBOURS`),
    numbers are finite, the choices are among those listed.

    Acceptance:
      k: attracting neighbours of the map-building term; None: the task dimension m (the paper).
      k_repel: further neighbours that only repel (closer than d); None:
        m (m + 1) (6 in 2-D: a triangular lattice's ring); 0: the paper's term.
      min_separation: a result is rejected when a node lies within
        ``min_separation * d`` of its task point (also between new nodes of one
        round: the lower-cost one is kept).
      max_cost: reject results whose cost ``h`` exceeds this; None: no limit.
      first_nodes: at most this many nodes from the first round (the solves
        from the spec's start posture, before the map has a node, lowest
        cost first); None: all that the separation admits (the paper's). The
        first round is a global search: its results often lie in different
        local optima (push_sideways: the right wrist pronated 12 to 26 deg
        in some, supinated -7 to -20 deg in others), each grows a patch of
        the map, and where patches meet the map has a seam of edges that
        turn a motor 30 to 56 deg. One seed grows one family of postures.

    Stopping:
      target_coverage: stop when this fraction of the probe points lies within
        ``cover_radius * d`` of a node.
      cover_radius: see above (fraction of d).
      max_nodes: stop at this many nodes in the map.
      max_rounds: stop after this many rounds in all (counting resumed ones); None: no limit.
      patience_rounds: stop after this many rounds in a row without a new node.
      time_budget_s: stop when this much wall time has passed in this call; None: no limit.

    Edges (:meth:`~roadmap.grower.Grower.connect`):
      connect_k: join every node to at most this many nearest nodes in the
        map's task space (each edge checked); 0: no edges. The nearest is
        always tried; the others only within ``connect_radius``.
      connect_radius: task-space radius of the edges, in spacings ``d``:
        1.3 takes a grown map's first ring of neighbours, so the map becomes
        a mesh of local edges and a path through it moves from task-space
        neighbour to neighbour (a larger radius lets plans skip nodes with
        longer, less natural straight-line steps).
      connect_max_length: longest edge (rad, joint-space Euclidean); None: no limit.
      edge_step: the edge checker's largest per-motor step between samples (rad).
    """

    problems_per_round: int = 16
    popsize: int = 300
    max_evals: int = 15_000
    patience_evals: int | None = 1500
    sigma0: float = 0.1
    node_sigma0: float | None = 0.02
    eta_sigma: float = 0.15
    eta_B: float = 0.15
    noise_std: float = 0.0
    polish: str = "lbfgs"
    polish_steps: int = 20
    polish_gradient: str = "differences"
    predict: bool = False
    k: int | None = None
    k_repel: int | None = None
    min_separation: float = 0.6
    max_cost: float | None = None
    first_nodes: int | None = 1
    target_coverage: float = 0.99
    cover_radius: float = 1.0
    max_nodes: int = 10_000
    max_rounds: int | None = None
    patience_rounds: int = 10
    time_budget_s: float | None = None
    connect_k: int = 12
    connect_radius: float = 1.3
    connect_max_length: float | None = None
    edge_step: float = 0.05

    def __post_init__(self) -> None:
        c = checks

        def keep(what: str, value: Any) -> None:
            # a Python number stays as given (the fingerprint of checkpoints written before is unchanged);
            # a NumPy one becomes a Python one (it would not be JSON-able in the fingerprint)
            if type(getattr(self, what)) not in (int, float):
                object.__setattr__(self, what, value)

        for what in ("problems_per_round", "popsize", "max_evals", "max_nodes", "patience_rounds", "polish_steps"):
            keep(what, c.check_int(getattr(self, what), what, minimum=1))
        keep("connect_k", c.check_int(self.connect_k, "connect_k", minimum=0, maximum=MAX_NEIGHBOURS))
        for what, low, high in (
            ("k", 1, MAX_NEIGHBOURS),
            ("k_repel", 0, MAX_NEIGHBOURS),
            ("max_rounds", 1, 2**31 - 1),
            ("first_nodes", 1, None),
            ("patience_evals", 1, None),
        ):
            v = getattr(self, what)
            if v is not None:
                keep(what, c.check_int(v, f"{what} (None or an integer)", minimum=low, maximum=high))
        if self.patience_rounds > 2**31 - 1:  # the checkpoint's counters
            raise InvalidParameterError(f"patience_rounds must be <= 2**31 - 1, got {self.patience_rounds}")
        if self.max_evals > MAX_EVALS:
            raise InvalidParameterError(f"max_evals must be <= {MAX_EVALS} (int32 counters), got {self.max_evals}")
        if self.max_nodes > MAX_COUNT:
            raise InvalidParameterError(f"max_nodes must be <= 2**53, got {self.max_nodes}")
        c.check_choice(self.polish, "polish", ("none", "lbfgs", "adam", "newton"))
        c.check_choice(self.polish_gradient, "polish_gradient", ("autodiff", "differences"))
        keep("predict", c.check_bool(self.predict, "predict"))
        for what in ("sigma0", "eta_sigma", "eta_B", "min_separation", "cover_radius", "connect_radius", "edge_step"):
            keep(what, c.check_float(getattr(self, what), what, positive=True, float32=True))
        keep("noise_std", c.check_float(self.noise_std, "noise_std", minimum=0.0, float32=True))
        tc = c.check_float(self.target_coverage, "target_coverage", positive=True, maximum=1.0)
        keep("target_coverage", tc)
        for what in ("node_sigma0", "max_cost", "time_budget_s", "connect_max_length"):
            v = getattr(self, what)
            if v is not None:
                keep(
                    what, c.check_float(v, f"{what} (None or a number)", positive=True, float32=what != "time_budget_s")
                )

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> GrowSettings:
        """Measured settings for a kind of machine, with overrides.

        ``"gpu"``: the class defaults (the paper's population of 300, 16 solves
        a round, 3000 evaluations of search, then the polish). ``"cpu"``:
        sized for a laptop CPU (8 solves a round, population 48, 600
        evaluations of search, then the polish), what ``trm build`` uses on
        a CPU.

        Args:
          name: ``"cpu"`` or ``"gpu"``.
          **overrides: any other field.

        Returns:
          The settings.
        """
        presets = {
            "gpu": {},
            "cpu": dict(problems_per_round=8, popsize=48, max_evals=2520, patience_evals=300, patience_rounds=5),
        }
        if not isinstance(name, str) or name not in presets:
            raise InvalidParameterError(f"unknown preset {name!r}: use one of {sorted(presets)}")
        return cls(**(presets[name] | overrides))

    def fingerprint(self) -> str:
        """Hash of the settings that shape the grown nodes (not the stop rules, not the edges): resume checks it."""
        d = {k: v for k, v in dataclasses.asdict(self).items() if k not in STOP_FIELDS + _EDGE_FIELDS}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    # The solver's settings objects, as the grower hands them to its Solver.
    @property
    def search_settings(self) -> SearchSettings:
        """The solver's :class:`~ngik_jax.SearchSettings`: ``popsize``, ``sigma0`` (the
        first solves'; :attr:`node_sigma0` is the grower's own), ``eta_sigma``, ``eta_B``, ``noise_std``."""
        return SearchSettings(
            popsize=self.popsize,
            sigma0=self.sigma0,
            eta_sigma=self.eta_sigma,
            eta_B=self.eta_B,
            noise_std=self.noise_std,
        )

    @property
    def stop_settings(self) -> StopSettings:
        """Each solve's :class:`~ngik_jax.StopSettings`: ``max_evals``, ``patience_evals``."""
        return StopSettings(max_evals=self.max_evals, patience_evals=self.patience_evals)

    @property
    def polish_settings(self) -> PolishSettings | None:
        """Each solve's polish (:func:`~ngik_jax.polish_settings` of ``polish``,
        ``polish_steps``, ``polish_gradient``), None for ``polish="none"``."""
        return polish_settings(self.polish, steps=self.polish_steps, gradient=self.polish_gradient)


@dataclass
class GrowStats:
    """What a build did.

    Attributes:
      rounds: rounds run in all (resumed ones included).
      nodes: nodes in the map.
      coverage: fraction of probe points within ``cover_radius * d`` of a node.
      success_rate: new nodes per solve over all rounds.
      solves: NGIK solves run; evals: their evaluations.
      edges: edges added by the connection step.
      wall_s: wall time of this call (s); solve_s, connect_s: of which solving / connecting.
      nonfinite: evaluations whose cost was NaN or infinite (a user's term, a
        degenerate direction...); they rank last, never become a node, and the
        solves go on.
      stop_reason: ``"covered"``, ``"max_nodes"``, ``"max_rounds"``,
        ``"no_growth"``, ``"time_budget"`` or ``"interrupted"`` (Ctrl-C or
        SIGTERM; see :class:`~roadmap.grower.GrowInterrupted`).
      history: per round: ``{"round", "nodes", "added", "coverage", "time_s", "evals", "nonfinite"}``.
    """

    rounds: int = 0
    nodes: int = 0
    coverage: float = 0.0
    success_rate: float = 0.0
    solves: int = 0
    evals: int = 0
    nonfinite: int = 0
    edges: int = 0
    wall_s: float = 0.0
    solve_s: float = 0.0
    connect_s: float = 0.0
    stop_reason: str = ""
    history: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The statistics as a JSON-able dict."""
        return dataclasses.asdict(self)

    def row(self) -> dict[str, Any]:
        """The build's figures as one flat row (a benchmark's table or JSON): ``nodes``,
        ``edges``, ``coverage``, ``rounds``, ``stop`` (the stop reason), ``wall_s``,
        ``solve_s``, ``connect_s``, ``solves``, ``evals``, ``nonfinite``,
        ``success_rate`` and ``first_round_s`` (the first round's time, which
        compiles the solver in a fresh build; NaN without rounds)."""
        return dict(
            nodes=self.nodes,
            edges=self.edges,
            coverage=self.coverage,
            rounds=self.rounds,
            stop=self.stop_reason,
            wall_s=self.wall_s,
            solve_s=self.solve_s,
            connect_s=self.connect_s,
            solves=self.solves,
            evals=self.evals,
            nonfinite=self.nonfinite,
            success_rate=self.success_rate,
            first_round_s=self.history[0]["time_s"] if self.history else float("nan"),
        )
