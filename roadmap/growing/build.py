"""Map files end to end: build one (grow, connect, record, save, picture), open one with its robot and spec.

What ``trm build``, ``trm plan`` and ``trm render`` do, as library calls:

>>> from roadmap.build import build_map, open_map            # doctest: +SKIP
>>> built = build_map("reach", "trm_out", nodes=50, preset="cpu")   # doctest: +SKIP
>>> opened = open_map(built.path)                           # doctest: +SKIP
>>> opened.roadmap, opened.robot, opened.spec.name          # doctest: +SKIP

:func:`build_map` grows a named map of :data:`roadmap.maps.MAPS` (or a map
file, ``docs/map_files.md``) with a checkpoint after every round, joins its
nodes through the map's edge checker (:func:`roadmap.checker.map_checker`),
records how it was built in ``meta.info["trm"]``, saves ``OUT/MAP.trm`` and
draws ``OUT/MAP_map.png``. :func:`open_map` reads such a file and rebuilds
the robot and the map spec from that record, checking that the file was
built for them (the model, its motors and their limits).
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ModelMismatchError, RoadmapFileError
from ..looking.plot import plot_map
from ..planning.checker import EdgeChecker, map_checker
from ..storing import io as rio
from ..storing.graph import Roadmap
from . import spec_file
from .grower import Grower
from .maps import MAPS, map_spec
from .settings import GrowSettings, GrowStats
from .spec import MapSpec

__all__ = [
    "BUILD_POINT_BUCKETS",
    "BuildHooks",
    "BuiltMap",
    "OpenedMap",
    "build_map",
    "grow_settings",
    "open_map",
    "resolve_preset",
]

BUILD_POINT_BUCKETS = (2048,)
"""The point bucket of the edge checkers :func:`build_map` and :meth:`OpenedMap.checker`
make: one compile serves every call of a build and of its plans."""


def resolve_preset(name: str) -> str:
    """``"cpu"`` or ``"gpu"`` as given; ``"auto"``: ``"cpu"`` on JAX's CPU backend, else ``"gpu"``."""
    if name != "auto":
        return name
    import jax

    return "cpu" if jax.default_backend() == "cpu" else "gpu"


def grow_settings(nodes: int, *, preset: str = "cpu", time_budget_s: float | None = None) -> GrowSettings:
    """The grow settings of :func:`build_map`: :meth:`GrowSettings.preset
    <roadmap.settings.GrowSettings.preset>` with the node budget (edges are
    joined by :func:`build_map`, through its hooks).

    Args:
      nodes: the node budget.
      preset: ``"cpu"`` or ``"gpu"``.
      time_budget_s: stop growing after this long (seconds), or None.

    Returns:
      A :class:`~roadmap.settings.GrowSettings`.
    """
    return GrowSettings.preset(preset, max_nodes=int(nodes), connect_k=0, time_budget_s=time_budget_s)


@dataclass
class BuildHooks:
    """Progress hooks of :func:`build_map` (each may be left out).

    Attributes:
      message: called with one line as a build starts (which map, on what, how big).
      first_round: a context manager factory entered around a fresh build's
        first round, which compiles the solver and gives no other report
        (e.g. a ticking bar).
      rounds: :meth:`Grower.grow <roadmap.grower.Grower.grow>`'s ``progress``
        for the rounds after it (True: a tqdm bar; a function of each round's row).
      edge_check: ``edge_check(check, checker) -> check``: wraps the joining
        step's edge check ``check(qa, qb, progress=None)`` (e.g. to draw a bar
        from its ``progress(done, total)``).
    """

    message: Callable[[str], Any] | None = None
    first_round: Callable[[], contextlib.AbstractContextManager] | None = None
    rounds: bool | Callable[[dict[str, Any]], Any] = False
    edge_check: Callable[[Callable[..., Any], EdgeChecker], Callable[..., Any]] | None = None


@dataclass
class BuiltMap:
    """What :func:`build_map` made.

    Attributes:
      roadmap: the roadmap (one map); spec: its :class:`~roadmap.MapSpec`.
      stats: the build's :class:`~roadmap.GrowStats` (``edges``: those joined).
      checker: the map's edge checker; world: the world it was built in.
      path: the map file; picture: the map's picture.
      seconds: wall time of the build.
      tried, blocked: edges the joining step checked, and of those in collision.
      grower: the :class:`~roadmap.Grower` (its compiled solver, for more builds).
    """

    roadmap: Roadmap
    spec: MapSpec
    stats: GrowStats
    checker: EdgeChecker
    world: Any
    path: Path
    picture: Path
    seconds: float
    tried: int
    blocked: int
    grower: Grower | None = field(default=None, repr=False)

    def summary(self) -> str:
        """What ``trm build`` prints of the build: a line of its figures, and the
        map's quality (:meth:`MapQuality.headline <roadmap.quality.MapQuality.headline>`) from three nodes."""
        from ..looking.quality import map_quality

        rm, st, name = self.roadmap, self.stats, self.spec.name
        n = len(rm.nodes_in_map(name))
        lines = [
            f"map {name!r}: {_count(n, 'node')}, {_count(rm.num_edges, 'edge')} "
            f"({self.tried} tried, {self.blocked} in collision), coverage {100 * st.coverage:.0f}% of "
            f"the task-space box (stop: {st.stop_reason}); built in {self.seconds:.0f} s "
            f"({_count(st.rounds, 'round')}, {st.solves} NGIK solves)"
        ]
        if n >= 3:
            lines.append(f"map quality: {map_quality(rm, name).headline()}")
        return "\n".join(lines)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def build_map(
    map: str,
    out: str | os.PathLike[str],
    *,
    nodes: int = 200,
    seed: int = 0,
    resume: bool = False,
    map_args: Mapping[str, Any] | None = None,
    preset: str = "auto",
    time_budget_s: float | None = None,
    connect_k: int = 12,
    hooks: BuildHooks | None = None,
) -> BuiltMap:
    """Grow, connect, record, save and draw one map: ``trm build`` as a function.

    Writes ``OUT/MAP.trm`` (under an output lock: a second build into the
    same output is refused), ``OUT/MAP.ckpt`` after every round and the
    picture ``OUT/MAP_map.png``; ``MAP`` is the map's name (a map file: its
    spec's name). A fresh build runs its first round alone (it compiles the
    solver), then grows on from its checkpoint.

    Args:
      map: a name of :data:`roadmap.maps.MAPS` or a map file (``.toml``).
      out: the output folder (made if missing).
      nodes: the node budget.
      seed: the build seed.
      resume: continue from ``OUT/MAP.ckpt`` where it exists.
      map_args: the map function's keyword arguments (:func:`roadmap.maps.map_spec`;
        a map file takes ``spacing``), recorded in the file.
      preset: the solver effort, ``"cpu"``, ``"gpu"`` or ``"auto"`` (:func:`resolve_preset`).
      time_budget_s: stop growing after this long (seconds), or None.
      connect_k: task-space neighbours tried per node when joining (0: no edges).
      hooks: progress hooks (:class:`BuildHooks`).

    Returns:
      The :class:`BuiltMap`.

    Raises:
      NGIKError: a bad map, argument, checkpoint or output (the library's errors).
      GrowInterrupted: Ctrl-C or SIGTERM while growing (the completed rounds are in the checkpoint).
    """
    hooks = BuildHooks() if hooks is None else hooks
    map_args = dict(map_args or {})
    out = Path(out)
    t0 = time.perf_counter()
    spec = map_spec(map, map_args)
    record = spec_file.record(map, map_args.get("spacing")) if spec_file.is_spec_file(map) else {}
    file_name, name = (spec.name if record else map), spec.name
    preset = resolve_preset(preset)
    settings = grow_settings(nodes, preset=preset, time_budget_s=time_budget_s)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / f"{file_name}.ckpt"
    where = f"robot {spec.robot.name!r}" if record else f"the iCub '{spec.scene}' scene"
    path = out / f"{file_name}.trm"
    with rio.output_lock(path, what="map file"):  # a second build into this output is refused
        if hooks.message is not None:
            hooks.message(f"growing map {name!r} on {where}: up to {nodes} nodes, {preset} preset")
        grower = Grower(spec, settings)
        world = grower.world
        checker = map_checker(
            spec.robot, spec, world=world, max_step=settings.edge_step, point_buckets=BUILD_POINT_BUCKETS
        )
        # the joining's checker compiles in the background while the map grows (its first round compiles too)
        with _in_background(checker.warm, world) if connect_k > 0 else contextlib.nullcontext():
            rm, stats = _grow(grower, seed, ckpt, resume and ckpt.exists(), hooks)
        if connect_k > 0:
            edge_ok = functools.partial(checker.check, world=world)
            if hooks.edge_check is not None:
                edge_ok = hooks.edge_check(edge_ok, checker)
            stats.edges = grower.connect(rm, edge_ok, k=connect_k)
        rm.meta.info["trm"] = {
            "map": file_name,
            "map_args": map_args,
            "seed": seed,
            "preset": preset,
            "nodes": stats.nodes,
            "coverage": stats.coverage,
            "edges": int(rm.num_edges),
            "stop_reason": stats.stop_reason,
            "build_s": time.perf_counter() - t0,
            **record,
        }
        rio.save(rm, path)
        picture = plot_map(rm, out / f"{file_name}_map.png", map=name)
    seconds = time.perf_counter() - t0
    return BuiltMap(rm, spec, stats, checker, world, path, picture, seconds, checker.n_edges, checker.n_blocked, grower)


@contextlib.contextmanager
def _in_background(fn: Callable[..., Any], *args: Any):
    """Run ``fn(*args)`` in a thread while the block runs; wait for it at the block's end and raise its error.

    The thread is waited for on every exit (an error or Ctrl-C in the block
    too), so no compile outlives the build; its own error is raised only when
    the block succeeded (the block's error wins).
    """
    error: list[BaseException] = []

    def run() -> None:
        try:
            fn(*args)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
            error.append(exc)

    thread = threading.Thread(target=run, name="trm-warm", daemon=True)
    thread.start()
    try:
        yield
    finally:
        thread.join()
    if error:
        raise error[0]


def _grow(grower: Grower, seed: int, ckpt: Path, resume: bool, hooks: BuildHooks):
    """Grow with a checkpoint; a fresh build runs its first round (which
    compiles the solver) inside ``hooks.first_round``, then resumes from it."""
    t0 = time.perf_counter()
    if not resume:
        first = grower.with_stops(max_rounds=1)
        with hooks.first_round() if hooks.first_round is not None else contextlib.nullcontext():
            first.grow(seed=seed, checkpoint=ckpt)
        budget = grower.settings.time_budget_s
        if budget is not None:
            grower = grower.with_stops(time_budget_s=max(budget - (time.perf_counter() - t0), 1e-3))
    return grower.grow(seed=seed, progress=hooks.rounds, checkpoint=ckpt, resume=True)


# --------------------------------------------------------------------------- #
# Opening a map file.
# --------------------------------------------------------------------------- #


@dataclass
class OpenedMap:
    """A map file with its robot and spec (:func:`open_map`).

    Attributes:
      roadmap: the roadmap, checked against the robot.
      robot: the robot it was built for.
      spec: the map's :class:`~roadmap.MapSpec` where it could be rebuilt
        (a map of :data:`~roadmap.maps.MAPS` or a map file built by
        :func:`build_map`), else None.
      map: the map worked on (the one asked for, the file's only map, or its first).
      maps: the maps to work on: ``[map]`` where one was asked for, else all.
    """

    roadmap: Roadmap
    robot: Any
    spec: MapSpec | None
    map: str
    maps: list[str]

    def checker(self, world: Any = None, **kwargs: Any) -> EdgeChecker:
        """The map's edge checker (:func:`~roadmap.checker.map_checker`: its spec's
        hard terms, or the robot's contact pairs without a spec), in ``world``
        (default the model's), with one point bucket (:data:`BUILD_POINT_BUCKETS`)."""
        kwargs.setdefault("point_buckets", BUILD_POINT_BUCKETS)
        return map_checker(self.robot, self.spec, world=world, **kwargs)


def open_map(
    path: str | os.PathLike[str], map: str | None = None, *, every: bool = False, how: str = "pass map="
) -> OpenedMap:
    """Read a map file, rebuild its robot (and map spec) and check they match.

    The robot and spec come from the file's record (``meta.info["trm"]``,
    written by :func:`build_map`): a map file's spec is rebuilt from its
    stored text, a named map from its name and arguments; a roadmap without
    a record is taken for one of the iCub's scenes. The file is checked
    against the robot's model (its hash and motors) and its postures against
    the motor limits.

    Args:
      path: the roadmap file.
      map: the map to work on; None: the file's only one (``every=False``;
        a file of several maps is refused, saying ``how`` to pick one), or
        every map (``every=True``; the robot is the first map's).
      every: see ``map``.
      how: how to pick a map, for the message of a file of several maps.

    Returns:
      The :class:`OpenedMap`.

    Raises:
      RoadmapFileError: a missing, unreadable or corrupt file, one holding no
        map, or postures beyond the robot's motor limits.
      ModelMismatchError: a file built for another model than the robot
        rebuilt for it (or for no model this library can rebuild).
      UnknownNameError: ``map`` is not in the file.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise RoadmapFileError(f"cannot read roadmap file {path!r}: no such file")
    rm = rio.load(path)
    if not rm.map_names:
        raise RoadmapFileError(f"roadmap file {path!r} holds no map")
    name = rm.pick_map(map, how=how) if (not every or map is not None) else rm.map_names[0]
    maps = [name] if map is not None or not every else list(rm.map_names)
    info = rm.meta.info.get("trm")
    info = info if isinstance(info, dict) and isinstance(info.get("map_args", {}), dict) else {}
    spec = spec_file.from_record(info)  # built from a map file: rebuild its robot and spec
    if spec is not None and spec.name == name:
        robot = spec.robot
    else:
        if not rm.meta.model_name.startswith("icub_upper_body"):
            raise ModelMismatchError(f"{path!r} was built for model {rm.meta.model_name!r}; trm knows the iCub only")
        spec = None
        if isinstance(info.get("map"), str) and info["map"] in MAPS:  # built by trm: rebuild its spec
            spec = map_spec(info["map"], dict(info.get("map_args", {})))
            spec = spec if spec.name == name else None
        scene = rm.meta.maps[name].get("scene") or rm.meta.model_name.partition("/")[2]
        robot = spec.robot if spec is not None else _icub(scene, rm)
    rm.validate_against(robot.name, robot.model_hash, robot.motor_names)
    rio.check_nodes(rm, lower=robot.lower, upper=robot.upper, where=f"roadmap file {path!r}")
    return OpenedMap(rm, robot, spec, name, maps)


def _icub(scene: str, rm: Roadmap):
    from ngik_jax.robots import ICUB_SCENES, icub

    if scene not in ICUB_SCENES:
        raise ModelMismatchError(
            f"the roadmap's model {rm.meta.model_name!r} is not an iCub scene ({', '.join(ICUB_SCENES)})"
        )
    return icub(scene)
