"""NGIK: solve for postures that minimise a composed cost, one or many at once.

:class:`Solver` binds a robot, a composed :class:`~ngik_jax.Cost` and an
optimizer (xNES by default, the paper's NGIK) into jitted functions that run
the optimizer to its stop rule entirely on the device
(:func:`~ngik_jax.optimizers.minimize`). :meth:`Solver.solve` solves one
problem; :meth:`Solver.solve_batch` solves many independent problems in one
device batch (problems x population postures evaluated together), each with
its own start, key, world, cost parameters (targets) and weights. Everything
per-problem is data: changing it does not recompile.

>>> import numpy as np, ngik_jax as nj                      # doctest: +SKIP
>>> robot = nj.robots.icub("table")                        # doctest: +SKIP
>>> cost = nj.compose(home=nj.costs.home_posture(robot),   # doctest: +SKIP
...                   reach=nj.costs.position(robot, "l_palm", (0.25, 0.15, 0.1), weight=1e4))
>>> res = nj.Solver(robot, cost).solve(robot.home, seed=0)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ngik_jax import checks
from ngik_jax.costs import Cost, finite_as
from ngik_jax.errors import InvalidParameterError, ShapeError
from ngik_jax.geometry.kinematics import evaluation_bytes, forward
from ngik_jax.optimizers import (
    STOP_MAX_EVALS,
    STOP_PATIENCE,
    Optimizer,
    make_optimizer,
    minimize,
    stop_reason_name,
)
from ngik_jax.optimizers.refine import Refine
from ngik_jax.optimizers.xnes import default_learning_rate
from ngik_jax.polish import CLEARANCE_ACTIVE, PolishResult, PolishSettings, polish, polish_settings, worst_case_evals
from ngik_jax.settings import DEFAULT, SearchSettings, StopSettings, overridden, resolve_polish
from ngik_jax.sharding import BatchPlacement, pad_rows
from ngik_jax.world import World, default_world

__all__ = ["Problem", "SolveResult", "Solver", "solve"]


class Problem(NamedTuple):
    """Per-problem data (a pytree; batched with a leading axis in batches).

    Attributes:
      world: the :class:`~ngik_jax.World` the posture is evaluated in.
      params: cost parameters, dict term name -> params pytree.
      weights: cost weights, dict term name -> scalar.
    """

    world: World
    params: dict
    weights: dict


class SolveResult(NamedTuple):
    """What a solve returns (NumPy; a leading problem axis for batches).

    Attributes:
      q: (n_motors,) the best posture, within the motor limits.
      cost: () its total cost, evaluated without noise.
      terms: dict term name -> () weighted contribution at ``q`` (weight x
        raw value; they sum to ``cost``).
      feasible: () bool, every hard constraint satisfied at ``q``.
      n_evals: () evaluations used.
      best_eval: () evaluation count at which ``q`` was found.
      history_cost: (H,) best cost after each generation.
      history_evals: (H,) evaluations after each generation.
      n_nonfinite: () evaluations whose cost was NaN or infinite.
      stop_reason: () int code; :meth:`stop_reason_name` gives the name.
      raw: dict term name -> () unweighted term value at ``q`` (in the term's
        own units, e.g. m^2 for a position term; known also where the weight
        is zero), as :attr:`CostValue.raw <ngik_jax.CostValue.raw>`.
      search_cost: () the cost the search ended with, before the gradient
        polish (``cost`` where no polish ran or no polish step passed).
      polish_steps: () polish steps taken (0 without polish).
      polish_evals: () evaluations the polish spent (included in
        ``n_evals``; a gradient counts as
        :data:`~ngik_jax.polish.GRADIENT_EVALS`).
      history_terms: with ``Solver(history_terms=True)``, dict term name ->
        (H,) weighted value of each term at the best-so-far posture after
        each generation, aligned with ``history_cost`` (they sum to it);
        None otherwise. Without polish or noise its last column is
        ``terms``; a polish runs after the search (its result is in
        ``terms``, the search's in ``search_cost``).
      history_raw: the same for the unweighted values (as ``raw``), e.g. a
        position term's squared distance: when it reached the target.
    """

    q: np.ndarray
    cost: np.ndarray
    terms: dict
    feasible: np.ndarray
    n_evals: np.ndarray
    best_eval: np.ndarray
    history_cost: np.ndarray
    history_evals: np.ndarray
    n_nonfinite: np.ndarray
    stop_reason: np.ndarray
    raw: dict  # after the fields above, so their positional unpacking is unchanged
    search_cost: np.ndarray | None = None
    polish_steps: np.ndarray | None = None
    polish_evals: np.ndarray | None = None
    history_terms: dict | None = None
    history_raw: dict | None = None

    def stop_reason_name(self) -> str | list[str]:
        """Name(s) of the stop rule(s) that ended the run."""
        codes = np.asarray(self.stop_reason)
        return stop_reason_name(codes) if codes.ndim == 0 else [stop_reason_name(c) for c in codes.ravel()]


def _with_step_and_rate(params: Any, search: SearchSettings, dim: int) -> Any:
    """``params`` with the step size and xNES learning rates of the search settings (those not None)."""
    fields = getattr(params, "_fields", ())
    out = {}
    if search.sigma0 is not None:
        name = next((f for f in ("sigma0", "initial_step", "sigma") if f in fields), None)
        if name is None:
            raise InvalidParameterError(f"sigma0: this optimizer's parameters {fields} have no step size")
        out[name] = np.float32(search.sigma0)
    for rate in ("eta_sigma", "eta_B"):
        eta = getattr(search, rate)
        if eta is None:
            continue
        if "eta_B" not in fields:
            raise InvalidParameterError("eta: only xNES has learning rates eta_sigma and eta_B")
        out[rate] = np.float32(default_learning_rate(dim) if eta == "paper" else eta)
    return params._replace(**{k: jnp.asarray(v, jnp.asarray(getattr(params, k)).dtype) for k, v in out.items()})


class Solver:
    """A robot, a cost and an optimizer bound into compiled solve functions.

    Args:
      robot: the :class:`~ngik_jax.Robot`.
      cost: the composed :class:`~ngik_jax.Cost`.
      optimizer: a registry name (``"xnes"``, ``"sir"``, ``"sird"``, ``"mh"``,
        ``"nelder_mead"``) or an :class:`~ngik_jax.optimizers.Optimizer`.
      search: the search's :class:`~ngik_jax.SearchSettings` (population,
        step size, learning rates, noise, limit penalty); default its defaults.
      stop: the :class:`~ngik_jax.StopSettings` (evaluation budget, patience,
        spread tolerance); default its defaults.
      polish: see below: a method name, or a :class:`~ngik_jax.polish.PolishSettings`
        (:func:`~ngik_jax.polish_settings`).

      The keywords below up to ``polish_gradient`` (but ``optimizer_params``
      and ``devices``) are shorthands for a field of those objects: given,
      they take its place (``Solver(r, c, stop=st, max_evals=900)`` is ``st``
      with ``max_evals=900``); left out, the object's field (or its default,
      shown here) applies.

      popsize: population for population optimizers (the paper: 300);
        None keeps the optimizer's default.
      optimizer_params: dynamic hyperparameters (e.g. ``XNESParams``); the
        defaults: xNES initial sigma 0.4 rad (the paper's) and learning rates
        that grow with the population
        (:func:`~ngik_jax.optimizers.xnes.population_learning_rate`: 0.3 at
        300 on the iCub's 41 motors, 0.157 at 48; the paper's 0.0153 with
        ``eta="paper"``).
      sigma0: the search's initial step size (rad), overriding
        ``optimizer_params`` (xNES ``sigma0``, Nelder-Mead ``initial_step``,
        SIR/SIRD/MH proposal ``sigma``).
      eta: xNES's ``eta_sigma = eta_B``: a number, or ``"paper"`` for the
        published rate ``(9 + 3 ln d) / (5 d sqrt d)``.
      max_evals: evaluation budget per problem (search and polish together:
        with a polish the search gets ``max_evals`` less the polish's worst
        case, :attr:`polish_budget`).
      patience_evals: stop after this many evaluations without improvement.
      sigma_tol: stop when the search spread falls below this.
      noise_std: robustness noise (rad) on evaluated postures (paper, sec. III).
      limit_penalty: weight of the squared excursion beyond the motor limits.
      devices: where batched solves and evaluations run: ``"auto"`` (every
        device ``jax.devices()`` lists: all local GPUs, or all hosts' after
        :func:`jax.distributed.initialize`), a count, a list of devices or a
        one-axis mesh (see :mod:`ngik_jax.sharding`). A batch is split along
        its problem axis, padded to its bucket
        (:func:`~ngik_jax.sharding.bucket_size`: a batch of a new size within
        a bucket reuses the compiled program) and to a multiple of the device
        count; the
        results do not depend on the number of devices, bit for bit where
        tested, as long as XLA compiles the same arithmetic for each mesh
        (``docs/scaling.md``).
      polish: gradient polish of the search's best posture (see
        :mod:`ngik_jax.polish`): ``"none"`` (the default: the search alone,
        exactly as without this setting), ``"newton"`` (damped Newton that
        slides along near contacts: the best measured, ``docs/hybrid.md``),
        ``"lbfgs"`` (optax) or ``"adam"`` (optax). It follows the cost's
        differentiable part
        (:meth:`Cost.differentiable_part`) and takes a step only where the
        whole cost falls and no hard or non-differentiable term rises, so
        the returned cost is never higher than the search's. A cost without
        a differentiable part is returned as the search left it. It runs in
        the same compiled program, per problem, for :meth:`solve` and
        :meth:`solve_batch`; its evaluations count in ``n_evals``, within
        ``max_evals`` (the search's share is smaller by :attr:`polish_budget`).
        See ``docs/hybrid.md`` for the measurements behind the settings.
      polish_steps: most polish steps (each: one gradient, or for Newton
        ``n_motors + 1``, and ``polish_trials`` evaluations).
      polish_trials: trial steps per polish step, evaluated in one batch (a
        line search over ``polish_shrink ** -k``; for Newton, dampings).
      polish_shrink: ratio between successive trial step lengths, or
        dampings for Newton (default 4, Newton 10).
      polish_lr: Adam's learning rate (rad), for ``polish="adam"``.
      polish_memory: L-BFGS memory, for ``polish="lbfgs"``.
      polish_gradient: how the L-BFGS polish gets its gradient:
        ``"autodiff"`` (``jax.grad`` of the differentiable part, after the
        search) or ``"differences"`` (forward differences of the
        differentiable terms, evaluated by the search's own loop:
        :mod:`ngik_jax.optimizers.refine`). Differences need no derivative
        code in the program: on a 2-core CPU the iCub solver then compiles
        in about the time of the search alone (39 s against 32 s; autodiff:
        113 s), at some 1.5 to 2 times the polish's run time. Each step is
        two generations (a gradient, a line search of ``popsize`` trials),
        so the polish's worst case is ``polish_steps`` times two
        populations.
      history_terms: also record each term's value at the best-so-far
        posture after every generation (:attr:`SolveResult.history_terms`
        and ``history_raw``): the best's terms are already known in the
        loop (no extra evaluation), each generation writes one row. Off (the
        default), the compiled solve is the one without it.
    """

    def __init__(
        self,
        robot,
        cost: Cost,
        optimizer: str | Optimizer = "xnes",
        *,
        search: SearchSettings | None = None,
        stop: StopSettings | None = None,
        polish: str | PolishSettings = "none",
        popsize: int | None = DEFAULT,
        optimizer_params: Any = None,
        sigma0: float | None = DEFAULT,
        eta: float | str | None = None,
        max_evals: int = DEFAULT,
        patience_evals: int | None = DEFAULT,
        sigma_tol: float = DEFAULT,
        noise_std: float = DEFAULT,
        limit_penalty: float = DEFAULT,
        devices: Any = "auto",
        polish_steps: int = DEFAULT,
        polish_trials: int = DEFAULT,
        polish_shrink: float | None = DEFAULT,
        polish_lr: float = DEFAULT,
        polish_memory: int = DEFAULT,
        polish_gradient: str = DEFAULT,
        history_terms: bool = False,
    ):
        checks.check_robot(robot)
        if not isinstance(cost, Cost):
            raise InvalidParameterError(
                f"cost must be a ngik_jax.Cost (see ngik_jax.compose), got {type(cost).__name__}"
            )
        self.robot, self.cost = robot, cost
        #: whether solves record the terms per generation (SolveResult.history_terms)
        self.history_terms = checks.check_bool(history_terms, "history_terms")
        #: the search's settings (the ``search=`` object with the shorthand keywords given in place of its fields)
        self.search_settings = overridden(
            search,
            SearchSettings,
            "search",
            popsize=popsize,
            sigma0=sigma0,
            noise_std=noise_std,
            limit_penalty=limit_penalty,
        ).with_eta(eta)
        #: the stop rules (``stop=`` with the shorthand keywords given)
        self.stop_settings = overridden(
            stop, StopSettings, "stop", max_evals=max_evals, patience_evals=patience_evals, sigma_tol=sigma_tol
        )
        popsize, max_evals = self.search_settings.popsize, self.stop_settings.max_evals
        given, polish_fields = resolve_polish(
            polish,
            steps=polish_steps,
            trials=polish_trials,
            shrink=polish_shrink,
            lr=polish_lr,
            memory=polish_memory,
            gradient=polish_gradient,
        )
        polish_fields.pop("gradient", None)
        #: the polish after each search (None: none); :meth:`polish` uses L-BFGS where it is None
        self.polish_settings = given
        self._polish_alone = given or polish_settings("lbfgs", **polish_fields)
        self._smooth = cost.differentiable_part()
        # the polish never lets these get worse: hard terms and black boxes
        self._guard = tuple(dict.fromkeys(cost.hard_names + cost.nondifferentiable_names))
        self._refine = None
        if given is not None and given.gradient == "differences":  # L-BFGS (checked by polish_settings)
            if self._smooth is not None:
                self._refine = Refine(given.steps, self._smooth_of, self._guard_of, memory=given.memory)
            self.polish_settings = given = None  # the search loop does it
        if isinstance(optimizer, str):
            # popsize applies to the population methods; MH (one chain) and the
            # simplex have their own.
            population = optimizer in ("xnes", "sir", "sird") and popsize is not None
            optimizer = make_optimizer(optimizer, robot.n_motors, **({"popsize": popsize} if population else {}))
        if not isinstance(optimizer, Optimizer):
            raise InvalidParameterError(f"optimizer must be a name or an Optimizer, got {type(optimizer).__name__}")
        if optimizer.dim != robot.n_motors:
            raise ShapeError(f"optimizer dimension {optimizer.dim} != robot motors {robot.n_motors}")
        self.optimizer = optimizer
        self.optimizer_params = self._check_optimizer_params(optimizer_params, "optimizer_params")
        self.optimizer_params = _with_step_and_rate(self.optimizer_params, self.search_settings, robot.n_motors)
        if max_evals < optimizer.popsize:
            raise InvalidParameterError(
                f"max_evals must be >= the population ({optimizer.popsize}): one generation, got {max_evals}"
            )
        self.settings = dict(
            max_evals=max_evals,
            patience_evals=self.stop_settings.patience_evals,
            sigma_tol=self.stop_settings.sigma_tol,
            noise_std=self.search_settings.noise_std,
            limit_penalty=self.search_settings.limit_penalty,
        )
        #: the most evaluations the polish can spend per problem (0 without one)
        self.polish_budget = worst_case_evals(given, robot.n_motors) if self._smooth is not None else 0
        if self._refine is not None:
            blocks = -(-robot.n_motors // max(optimizer.popsize - 1, 1))
            self.polish_budget = self._refine.steps * (blocks + 1) * optimizer.popsize
        self._search_evals = self.settings["max_evals"] - self.polish_budget
        if self.polish_budget and self._search_evals < optimizer.popsize:
            raise InvalidParameterError(
                f"max_evals {self.settings['max_evals']} leaves the search less than one generation "
                f"({optimizer.popsize}) after the polish's {self.polish_budget}: raise max_evals or lower "
                "polish_steps / polish_trials"
            )
        # float32 limits rounded inwards, so a clipped posture never leaves the float64 limits
        lo, hi = robot.lower.astype(np.float32), robot.upper.astype(np.float32)
        lo = np.where(lo < robot.lower, np.nextafter(lo, np.float32(np.inf)), lo)
        hi = np.where(hi > robot.upper, np.nextafter(hi, np.float32(-np.inf)), hi)
        #: (n_motors,) float32 motor limits of the search, rounded inwards from the robot's float64 ones
        self.lower, self.upper = jnp.asarray(lo), jnp.asarray(hi)
        self._lower, self._upper = self.lower, self.upper
        # batches padded to a few sizes: a new batch size within a bucket runs the compiled program
        self.placement = BatchPlacement(devices, buckets=True)
        self._one = jax.jit(self._solve_one)
        self._many = jax.jit(jax.vmap(self._solve_one, in_axes=(0, 0, 0, None)))
        self._eval = jax.jit(jax.vmap(self._evaluate, in_axes=(0, None)))
        self._polish_many = jax.jit(jax.vmap(self._polish_from, in_axes=(0, 0)))

    # ------------------------------------------------------------ device side
    def _evaluate(self, q, problem: Problem):
        reach = self.cost.contact_range(problem.params)
        poses = forward(self.robot, q, problem.world, contacts=self.cost.needs_contacts, contact_range=reach)
        return self.cost.evaluate(poses, q, problem.world, problem.params, problem.weights)

    def objective(self, X, problem: Problem):
        """Total costs of a population ``X`` (pop, n_motors) for one problem (JAX)."""
        return self._objective_with_terms(X, problem)[0]

    def objective_with_terms(self, X, problem: Problem):
        """``(totals (pop,), CostValue of each member)``: the optimizer's objective with the terms as aux (JAX)."""
        value = jax.vmap(lambda q: self._evaluate(q, problem))(X)
        return value.total, value

    _objective_with_terms = objective_with_terms  # the name the solve loop calls

    @property
    def batch_evaluation(self):
        """The jitted ``(Q (B, n_motors), problem) -> CostValue`` that :meth:`evaluate` runs on
        device arrays, without its host-side checks, chunking and placement (for timing it)."""
        return self._eval

    def _smooth_of(self, value):
        """(n,) the differentiable terms' weighted sum of a batched CostValue (the refinement's objective)."""
        return sum(value.terms[k] for k in self.cost.differentiable_names)

    def _guard_of(self, value):
        """(n, G) the raw values of the hard and non-differentiable terms (the refinement may not raise them)."""
        if not self._guard:
            return jnp.zeros((value.total.shape[0], 0), value.total.dtype)
        return jnp.stack([value.raw[k] for k in self._guard], axis=1)

    def _gradient_objective(self, q, problem: Problem):
        """The differentiable part's total at one posture (what the polish differentiates)."""
        reach = self._smooth.contact_range(problem.params)
        poses = forward(self.robot, q, problem.world, contacts=self._smooth.needs_contacts, contact_range=reach)
        return self._smooth.evaluate(poses, q, problem.world, problem.params, problem.weights).total

    def _polish(self, x, value, problem: Problem, settings) -> PolishResult:
        # the Newton polish slides along near contacts where a hard term reads them
        near = settings.method == "newton" and any(t.hard and t.needs_contacts for t in self.cost.terms.values())
        # only clearances under CLEARANCE_ACTIVE steer it, and a finite-difference step moves a distance
        # by far less than as much again: exact distances up to twice that are all it reads
        reach = 2.0 * CLEARANCE_ACTIVE
        clearances = (
            (lambda q: forward(self.robot, q, problem.world, contact_range=reach).contact_dist) if near else None
        )
        return polish(
            settings,
            lambda X: self._objective_with_terms(X, problem)[1],
            lambda q: self._gradient_objective(q, problem),
            self._guard,
            x,
            value,
            self._lower,
            self._upper,
            clearances=clearances,
        )

    @property
    def _polishing(self) -> bool:
        return self.polish_settings is not None and self._smooth is not None

    def _solve_one(self, q0, key, problem: Problem, opt_params):
        s = self.settings
        # The terms of the best member come out of the generation that found
        # it (has_aux), not from evaluating the cost once more after the run:
        # that would put a second copy of the cost graph into the program
        # (about a third of its compile time on the CPU).
        res = minimize(
            self.optimizer,
            self._objective_with_terms,
            q0,
            key,
            data=problem,
            params=opt_params,
            lower=self._lower,
            upper=self._upper,
            max_evals=self._search_evals,
            patience_evals=s["patience_evals"],
            sigma_tol=s["sigma_tol"],
            noise_std=s["noise_std"],
            limit_penalty=s["limit_penalty"],
            has_aux=True,
            refine=self._refine,
            history_aux=self.history_terms,
        )
        value, zero = res.aux, jnp.zeros((), jnp.int32)
        info = (res.cost, zero, zero)
        if self._refine is not None:
            info = (res.search_cost, res.refine_steps, res.n_evals - res.search_evals)
            res = res._replace(search_cost=None, search_evals=None, refine_steps=None)
        if self._polishing:
            pol = self._polish(res.x, value, problem, self.polish_settings)
            info = (res.cost, pol.n_steps, pol.n_evals)
            res = res._replace(
                x=pol.x,
                cost=pol.value.total,
                n_evals=res.n_evals + pol.n_evals,
                best_eval=jnp.where(pol.n_steps > 0, res.n_evals + pol.found_at, res.best_eval),
            )
            value = pol.value
        return res._replace(aux=None), value, info

    def _polish_from(self, q0, problem: Problem):
        """Polish alone from ``q0`` (the start evaluated first): ``(PolishResult, start value)``."""
        value0 = jax.tree_util.tree_map(lambda a: a[0], self._objective_with_terms(q0[None], problem)[1])
        return self._polish(q0, value0, problem, self._polish_alone), value0

    # ------------------------------------------------------------ host side
    def problem(
        self, world: World | None = None, params: Mapping | None = None, weights: Mapping | None = None
    ) -> Problem:
        """A validated :class:`Problem` (defaults: the model's world, the cost's params and weights).

        Raises:
          InvalidParameterError, ShapeError: a world that is no
            :class:`~ngik_jax.World` of the robot (or holds NaN, infinite
            poses, non-unit quaternions); params or weights that do not fit
            the cost (see :meth:`Cost.with_params <ngik_jax.Cost.with_params>`).
        """
        world = default_world(self.robot) if world is None else checks.check_world(self.robot, world)
        for what, value in (("params", params), ("weights", weights)):
            if value is not None and not isinstance(value, Mapping):
                raise InvalidParameterError(
                    f"{what} must be a dict term name -> {what[:-1]}, got {type(value).__name__}"
                )
        params = self.cost.with_params(params) if params is not None else self.cost.params
        weights = self.cost.with_weights(weights) if weights is not None else self.cost.weights
        return Problem(world, params, weights)

    def solve(
        self,
        q0: Any = None,
        *,
        seed: int | None = 0,
        key: jax.Array | None = None,
        world: World | None = None,
        params: Mapping | None = None,
        weights: Mapping | None = None,
    ) -> SolveResult:
        """Solve one problem.

        Args:
          q0: (n_motors,) start posture; default the robot's home.
          seed: integer seed (ignored when ``key`` is given).
          key: a JAX PRNG key.
          world, params, weights: the problem's data (see :meth:`problem`).

        Returns:
          A :class:`SolveResult`. The same key gives the same result.

        Raises:
          InvalidParameterError, ShapeError: a bad start, seed (an integer in
            ``[0, 2**32 - 1]``), key, world, params or weights; all checked
            before anything compiles.
        """
        q0 = self.robot.home if q0 is None else q0
        q0 = jnp.asarray(self.robot.check_posture(q0, batch=False), jnp.float32)
        key = jax.random.key(checks.check_seed(seed)) if key is None else _check_keys(key, None, "key")
        return _to_numpy(*self._one(q0, key, self.problem(world, params, weights), self.optimizer_params))

    def lower_solve(self, q0: Any = None, *, seed: int = 0) -> jax.stages.Lowered:
        """The program :meth:`solve` runs, traced and lowered but not compiled (for inspection and AOT).

        Its ``.as_text()`` is the StableHLO (its size tracks compile time:
        ``tests/test_latency.py`` bounds it), ``.compile()`` compiles it
        ahead of time (``benchmarks/latency.py`` times the two apart).
        """
        q0 = self.robot.home if q0 is None else q0
        q0 = jnp.asarray(self.robot.check_posture(q0, batch=False), jnp.float32)
        key = jax.random.key(checks.check_seed(seed))
        return self._one.lower(q0, key, self.problem(), self.optimizer_params)

    def solve_batch(
        self,
        q0: Any,
        *,
        seed: int | None = 0,
        keys: jax.Array | None = None,
        problems: Problem | None = None,
        optimizer_params: Any = None,
    ) -> SolveResult:
        """Solve many independent problems in one device batch.

        Args:
          q0: (P, n_motors) start postures.
          seed: integer seed; problem ``i`` uses ``fold_in(key(seed), i)``.
          keys: (P,) PRNG keys, instead of ``seed``.
          problems: a :class:`Problem` whose leaves have a leading axis P, or
            None for P copies of the default problem (see :meth:`stack`).

        Returns:
          A :class:`SolveResult` with a leading axis P.

        Raises:
          InvalidParameterError, ShapeError: bad starts, seed, keys, problems
            or optimizer params, or a batch whose estimated device memory
            exceeds the device's (the message gives the estimate); all
            checked before anything compiles.
        """
        Q0 = self._check_batch_starts(q0)
        n = Q0.shape[0]
        self.check_batch_memory(n)
        place = self.placement
        # everything of the batch's size is made on the host or at the bucket's size, so that a batch
        # of a new size within a bucket compiles nothing (tests/test_latency.py)
        if keys is None:  # made at the padded size: problem i gets fold_in(key, i)
            keys = _fold_in_keys(jax.random.key(checks.check_seed(seed)), place.padded(n))
        else:
            keys = _check_keys(keys, n, "keys")  # put() pads them
        if problems is None:
            problems = jax.tree_util.tree_map(lambda a: np.repeat(np.asarray(a)[None], n, 0), self.problem())
        else:
            problems = jax.tree_util.tree_map(np.asarray, self._check_problem(problems, n))
        m = len(keys)  # n, or the padded size: the host arrays are padded to it before put()
        Q0, problems = pad_rows(Q0, m), jax.tree_util.tree_map(lambda a: pad_rows(a, m), problems)
        oparams = (
            self.optimizer_params
            if optimizer_params is None
            else self._check_optimizer_params(optimizer_params, "optimizer_params")
        )
        args = place.put((Q0, keys, problems), m) + (place.replicate(oparams),)
        return _to_numpy(*place.gather(self._many(*args), n))

    def polish(self, q0: Any, *, problems: Problem | None = None) -> SolveResult:
        """The gradient polish alone, from given postures: many problems in one batch.

        Runs :mod:`ngik_jax.polish` (the solver's ``polish`` method, or
        L-BFGS with the solver's polish settings where ``polish="none"``)
        from each start, with no search: to refine postures found elsewhere,
        or as a plain gradient method.

        Args:
          q0: (P, n_motors) start postures (clipped to the motor limits).
          problems: a :class:`Problem` with leading axis P, or None for P
            copies of the default problem.

        Returns:
          A :class:`SolveResult` with a leading axis P: ``search_cost`` is the
          start's cost, ``n_evals`` counts the start's evaluation and the
          polish's, ``history_cost`` holds the start's and the final cost
          (``history_terms``, ``history_raw``: the start's and the final
          terms, with ``history_terms=True``),
          ``stop_reason`` is ``"max_evals"`` where the step budget ran out
          and ``"patience"`` where no further step passed the check.

        Raises:
          InvalidParameterError: the cost has no differentiable part.
        """
        if self._smooth is None:
            raise InvalidParameterError(
                f"the cost {self.cost!r} has no differentiable part to polish (see Term.differentiable)"
            )
        Q0 = jnp.clip(self._check_batch_starts(q0), self._lower, self._upper)
        n = Q0.shape[0]
        problems = self.stack([self.problem()] * n) if problems is None else self._check_problem(problems, n)
        place = self.placement
        pol, start = place.gather(self._polish_many(*place.put((Q0, problems), n)), n)
        g = np.asarray
        steps = g(pol.n_steps)
        both = lambda a, b: {k: np.stack([g(a[k]), g(b[k])], -1) for k in a} if self.history_terms else None
        return SolveResult(
            q=g(pol.x),
            cost=g(pol.value.total),
            terms={k: g(v) for k, v in pol.value.terms.items()},
            feasible=g(pol.value.feasible),
            n_evals=1 + g(pol.n_evals),
            best_eval=np.where(steps > 0, 1 + g(pol.found_at), 1).astype(np.int32),
            history_cost=np.stack([g(start.total), g(pol.value.total)], -1),
            history_evals=np.stack([np.ones(n, np.int32), 1 + g(pol.n_evals)], -1),
            n_nonfinite=(~np.isfinite(g(start.total))).astype(np.int32),
            stop_reason=np.where(steps >= self._polish_alone.steps, STOP_MAX_EVALS, STOP_PATIENCE).astype(np.int32),
            raw={k: g(v) for k, v in pol.value.raw.items()},
            search_cost=g(start.total),
            polish_steps=steps,
            polish_evals=g(pol.n_evals),
            history_terms=both(start.terms, pol.value.terms),
            history_raw=both(start.raw, pol.value.raw),
        )

    @staticmethod
    def stack(problems: list[Problem]) -> Problem:
        """Stack single problems into one batched :class:`Problem`."""
        if isinstance(problems, Problem) or not isinstance(problems, list | tuple):
            raise InvalidParameterError(f"stack takes a list of Problem, got {type(problems).__name__}")
        if not problems:
            raise InvalidParameterError("no problems to stack")
        bad = [i for i, p in enumerate(problems) if not isinstance(p, Problem)]
        if bad:
            raise InvalidParameterError(
                f"stack takes a list of Problem; item {bad[0]} is a {type(problems[bad[0]]).__name__}"
            )
        first = jax.tree_util.tree_structure(problems[0])
        if any(jax.tree_util.tree_structure(p) != first for p in problems[1:]):
            raise ShapeError("the problems to stack must all have the same structure (the same cost's params)")
        try:
            return jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *problems)
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"the problems to stack differ in their arrays' shapes or types: {exc}") from None

    def evaluate(self, Q: Any, problem: Problem | None = None):
        """Costs of postures ``Q`` (B, n_motors) in one problem: a batched :class:`~ngik_jax.CostValue` (NumPy).

        The batch is split over the solver's devices like :meth:`solve_batch`.
        A batch whose evaluation would not fit the devices' memory is
        evaluated in chunks (all of one size: one compile); one whose results
        would not fit the host's memory is refused with the estimate.

        Raises:
          InvalidParameterError, ShapeError: bad postures or problem, or
            results too large for the host.
        """
        n_motors = self.robot.n_motors
        Q = np.asarray(self.robot.check_posture(Q), np.float32).reshape(-1, n_motors)
        problem = self.problem() if problem is None else self._check_problem(problem, None)
        place, n = self.placement, Q.shape[0]
        per = 4 * (2 * len(self.cost.names) + 2)  # total, feasible, terms and raw values: float32 each
        checks.check_memory(
            f"Solver.evaluate on {n} postures (its results)",
            n * per,
            (checks.host_memory_bytes(), "host memory"),
            "evaluate fewer postures at a time",
        )
        chunk = self.evaluation_chunk()
        shared = place.replicate(problem)
        if n <= chunk:
            return place.gather(self._eval(place.put(Q, n), shared), n)
        out = None
        for start in range(0, n, chunk):  # every chunk of the same size (the last one padded): one compile
            part = Q[start : start + chunk]
            m = len(part)
            if m < chunk:
                part = np.concatenate([part, np.repeat(part[-1:], chunk - m, axis=0)])
            got = place.gather(self._eval(place.put(part, chunk), shared), chunk)
            if out is None:  # the results are written in place: no second copy when the last chunk is in
                out = jax.tree_util.tree_map(lambda a: np.empty((n,) + np.shape(a)[1:], np.asarray(a).dtype), got)
            jax.tree_util.tree_map(
                lambda o, a, s=start, m=m: o.__setitem__(slice(s, s + m), np.asarray(a)[:m]), out, got
            )
        return out

    # ------------------------------------------------------------ checks
    def evaluation_chunk(self) -> int:
        """The most postures :meth:`evaluate` sends to the devices at once (a quarter of their memory)."""
        have, _ = checks.available_memory_bytes(list(self.placement.mesh.devices.ravel()))
        per = evaluation_bytes(self.robot, self.cost.needs_contacts) + 4 * (2 * len(self.cost.names) + 2)
        if have is None:
            return 1 << 20
        k = self.placement.n_devices
        return max(k, (have // 4) // per // k * k)

    def batch_bytes(self, n_problems: int) -> int:
        """Estimated device memory (bytes) of :meth:`solve_batch` on ``n_problems`` problems.

        One generation evaluates ``n_problems * popsize`` postures together
        (:func:`~ngik_jax.kinematics.evaluation_bytes` each); the search state
        holds a few (n_motors, n_motors) matrices and the history per problem.
        The batch counted is the one the devices run: ``n_problems`` padded to
        its bucket and to the device count (:meth:`BatchPlacement.padded
        <ngik_jax.sharding.BatchPlacement.padded>`).
        """
        n, pop = self.robot.n_motors, self.optimizer.popsize
        per_problem = pop * (evaluation_bytes(self.robot, self.cost.needs_contacts) + 8 * n) + 4 * 8 * n * n
        return self.placement.padded(int(n_problems)) * per_problem

    def check_batch_memory(self, n_problems: int, what: str | None = None) -> None:
        """Refuse a batch of ``n_problems`` problems that would not fit the devices (the estimate of :meth:`batch_bytes`).

        Raises:
          InvalidParameterError: naming the batch, the estimate and the memory available.
        """
        what = what or f"a batch of {n_problems} problems (popsize {self.optimizer.popsize})"
        checks.check_memory(
            what,
            self.batch_bytes(n_problems),
            checks.available_memory_bytes(list(self.placement.mesh.devices.ravel())),
            "solve fewer problems at a time, or take a smaller population",
        )

    def _check_batch_starts(self, q0: Any) -> jax.Array:
        Q0 = self.robot.check_posture(q0)
        if Q0.ndim != 2 or Q0.shape[0] == 0:
            raise ShapeError(f"q0 for a batch must be (P, {self.robot.n_motors}) with P >= 1, got {Q0.shape}")
        return np.asarray(Q0, np.float32)

    def _check_optimizer_params(self, params: Any, name: str) -> Any:
        default = self.optimizer.default_params()
        if params is None:
            return default
        if jax.tree_util.tree_structure(params) != jax.tree_util.tree_structure(default):
            raise InvalidParameterError(
                f"{name} for {self.optimizer.name!r} must have the structure of its "
                f"default_params() ({type(default).__name__}), got {type(params).__name__}"
            )
        for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(default)):
            if np.shape(a) != np.shape(b):
                raise ShapeError(
                    f"{name}: a leaf of shape {np.shape(a)} where {type(default).__name__} has {np.shape(b)}"
                )
            if not checks.is_traced(a) and not finite_as(a, np.asarray(b).dtype):
                raise InvalidParameterError(f"{name} holds a NaN, infinite or non-numeric value")
        return params

    def _check_problem(self, problem: Any, n: int | None, name: str | None = None) -> Problem:
        """A :class:`Problem` for this solver's robot and cost (``n``: with a leading batch axis of ``n``)."""
        name = name or ("problems" if n is not None else "problem")
        if not isinstance(problem, Problem):
            raise InvalidParameterError(
                f"{name} must be a ngik_jax.Problem (see Solver.problem and Solver.stack), got {type(problem).__name__}"
            )
        lead = () if n is None else (int(n),)
        checks.check_world(self.robot, problem.world, f"{name}.world", lead=lead)
        for field, ref in (("params", self.cost.params), ("weights", self.cost.weights)):
            value = getattr(problem, field)
            if not isinstance(value, Mapping) or set(value) != set(ref):
                got = sorted(map(str, value)) if isinstance(value, Mapping) else type(value).__name__
                raise InvalidParameterError(
                    f"{name}.{field} must be a dict over the cost's terms {sorted(ref)}, got {got}"
                )
            for term, tree in ref.items():
                if jax.tree_util.tree_structure(value[term]) != jax.tree_util.tree_structure(tree):
                    raise ShapeError(
                        f"{name}.{field}[{term!r}] must have the structure of the cost's "
                        f"({jax.tree_util.tree_structure(tree)})"
                    )
                for a, b in zip(jax.tree_util.tree_leaves(value[term]), jax.tree_util.tree_leaves(tree)):
                    want = lead + np.shape(b)
                    if np.shape(a) != want:
                        raise ShapeError(f"{name}.{field}[{term!r}] must have shape {want}, got {np.shape(a)}")
                    if checks.is_traced(a):
                        continue
                    if not finite_as(a, np.asarray(b).dtype):
                        raise InvalidParameterError(
                            f"{name}.{field}[{term!r}] holds NaN, infinite or non-numeric "
                            f"values (or values beyond {np.asarray(b).dtype})"
                        )
                    if field == "weights" and np.asarray(a).dtype.kind == "b":
                        raise InvalidParameterError(f"{name}.weights[{term!r}] must be numbers, not booleans")
                    if field == "weights" and np.any(np.asarray(a) < 0):
                        raise InvalidParameterError(f"{name}.weights[{term!r}] must be >= 0")
        return problem


@partial(jax.jit, static_argnums=1)
def _fold_in_keys(key: jax.Array, m: int) -> jax.Array:
    """(m,) keys ``fold_in(key, i)``, one program per batch size."""
    return jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(m))


def _check_keys(keys: Any, n: int | None, name: str) -> jax.Array:
    """PRNG keys: typed keys of shape ``(n,)`` (``()`` for one), or raw uint32 keys ``(n, 2)`` (``(2,)``)."""
    shape = () if n is None else (int(n),)
    dtype = getattr(keys, "dtype", None)
    if dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key):
        if np.shape(keys) != shape:
            raise ShapeError(f"{name} must have shape {shape} (typed PRNG keys), got {np.shape(keys)}")
        return keys
    if (
        dtype is not None
        and np.dtype(dtype) == np.uint32
        and np.shape(keys)[: len(shape)] == shape
        and np.ndim(keys) == len(shape) + 1
        and np.shape(keys)[-1] == 2
    ):
        return keys
    raise InvalidParameterError(
        f"{name} must be {'a PRNG key' if n is None else f'{n} PRNG keys'} "
        f"(jax.random.key(seed){'' if n is None else ', split or folded'}), got "
        f"{type(keys).__name__} {getattr(keys, 'dtype', '')} of shape {checks.shape_of(keys, name)}"
    )


def _to_numpy(res, value, info) -> SolveResult:
    g = lambda x: np.asarray(x)
    hist = res.history_aux  # a CostValue with a history axis, or None
    return SolveResult(
        q=g(res.x),
        cost=g(value.total),
        terms={k: g(v) for k, v in value.terms.items()},
        feasible=g(value.feasible),
        n_evals=g(res.n_evals),
        best_eval=g(res.best_eval),
        history_cost=g(res.history_cost),
        history_evals=g(res.history_evals),
        n_nonfinite=g(res.n_nonfinite),
        stop_reason=g(res.stop_reason),
        raw={k: g(v) for k, v in value.raw.items()},  # from the best member's evaluation (aux)
        search_cost=g(info[0]),
        polish_steps=g(info[1]),
        polish_evals=g(info[2]),
        history_terms=None if hist is None else {k: g(v) for k, v in hist.terms.items()},
        history_raw=None if hist is None else {k: g(v) for k, v in hist.raw.items()},
    )


def solve(
    robot,
    cost: Cost,
    q0: Any = None,
    *,
    seed: int = 0,
    world: World | None = None,
    optimizer: str = "xnes",
    **settings: Any,
) -> SolveResult:
    """One-call NGIK: build a :class:`Solver` and solve one problem.

    For repeated solves keep the :class:`Solver`: it holds the compiled functions.
    """
    checks.check_seed(seed)
    return Solver(robot, cost, optimizer, **settings).solve(q0, seed=seed, world=world)
