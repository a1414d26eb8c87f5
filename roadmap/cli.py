"""The ``trm`` command line: build, plan on and draw task-relevant roadmaps.

::

    trm demo [--out trm_out]              build a small reach map, plan, draw
    trm maps                              list the named maps
    trm build MAP|MAPFILE.toml [--out DIR] [--nodes N] [--seed S] [--resume]
    trm plan MAPFILE --goal x,y[,z] [--start home] [--move-obstacle NAME x,y,z]
    trm render MAPFILE [--out DIR]

``build`` grows one of :data:`roadmap.maps.MAPS` on its iCub scene, joins its
nodes through the edge checker and saves ``DIR/MAP.trm`` (and a checkpoint
``DIR/MAP.ckpt`` after every round, which ``--resume`` continues from) with a
picture of the map, ``DIR/MAP_map.png``. ``plan`` loads a map file (checked
against the model it was built for), plans with A* and lazy edge checks in
the current world (obstacles moved with ``--move-obstacle``) and writes
``plan_map.png``, ``plan_postures.png`` and ``plan.gif``. ``render`` re-draws
a map file's pictures. Bad input (a missing or corrupt file, an unknown name
or camera, an unreachable goal) ends with a one-line message and exit status
2. Pictures are secondary: ``plan`` prints the plan first, and a picture that
cannot be drawn is said in one ``trm: warning:`` line and left out (``render``,
whose work they are, then exits 2). The library's warnings (a home posture in
collision) are one such line each.

The first run compiles the solver and the edge checker (a minute or two on a
small CPU); JAX's persistent compilation cache makes later runs start fast.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import inspect
import io
import os
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["main", "DEMO_NODES", "grow_settings"]

DEMO_NODES = 100
"""Default node budget of ``trm demo`` (environment: ``TRM_DEMO_NODES``)."""

DEMO_MAP = "reach"
DEMO_SPACING = 0.04
"""Spacing (m) of the demo's reach map: some 70 to 90 nodes cover its 26 x 32 cm box."""

_NUMBERS = re.compile(r"^-\d*\.?\d+(e[-+]?\d+)?(,\s*-?\d*\.?\d+(e[-+]?\d+)?)*$", re.I)
_PLAN_TILES = 8
_CHECK_POINTS = 2048  # edge checker point bucket: one compile serves every call


# --------------------------------------------------------------------------- #
# Entry point.
# --------------------------------------------------------------------------- #


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``trm`` command line.

    Args:
      argv: the arguments (without the program name); default ``sys.argv[1:]``.

    Returns:
      The exit status: 0 on success, 2 for bad input or a library error
      (reported as one line on stderr), 130 when interrupted (143 on SIGTERM
      during a map build, whose completed rounds are in its checkpoint).
    """
    parser = _parser()
    args = parser.parse_args(_protect_numbers(sys.argv[1:] if argv is None else list(argv)))
    if args.command is None:
        parser.print_help()
        return 2
    try:
        with _quiet_imports():
            from ngik_jax import enable_compilation_cache
            from ngik_jax.errors import NGIKError

            enable_compilation_cache()  # later runs load the solver instead of compiling it
    except Exception as exc:  # noqa: BLE001 - a broken install: say so in one line
        return _fail(f"cannot import ngik_jax: {exc}")
    try:
        with _one_line_warnings():
            return int(args.run(args) or 0)
    except (NGIKError, OSError) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt as exc:
        with _ignoring_interrupts():  # a second Ctrl-C while this is said: no traceback
            # a map build (GrowInterrupted) has saved its last completed round
            sig = getattr(exc, "signal", "SIGINT")
            saved = getattr(exc, "checkpoint", None)
            where = f"; round {exc.stats.rounds} is saved in {saved}" if saved else ""
            hint = " (continue with --resume)" if args.command == "build" else ""
            print(f"\ntrm: interrupted by {sig}{where}{hint}", file=sys.stderr)
            return 143 if sig == "SIGTERM" else 130


@contextlib.contextmanager
def _ignoring_interrupts():
    """SIGINT ignored for the block (main thread only; the previous handler is restored after)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _fail(message: str) -> int:
    text = " ".join(str(message).split())
    print(f"trm: error: {text}", file=sys.stderr)
    return 2


def _warn(message: str) -> None:
    text = " ".join(str(message).split())
    print(f"trm: warning: {text}", file=sys.stderr, flush=True)


@contextlib.contextmanager
def _one_line_warnings():
    """Show the library's warnings (a home posture in collision, a model on
    MJX's slow path) as one ``trm: warning:`` line each, once per message."""
    import warnings

    from ngik_jax.errors import NGIKWarning

    shown: set[str] = set()
    with warnings.catch_warnings():
        previous = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if not issubclass(category, NGIKWarning):
                return previous(message, category, filename, lineno, file, line)
            if str(message) not in shown:
                shown.add(str(message))
                _warn(str(message))

        warnings.showwarning = show
        warnings.simplefilter("always", NGIKWarning)
        yield


def _protect_numbers(argv: list[str]) -> list[str]:
    """Let number lists such as ``-0.1,0.2`` through argparse as values.

    argparse takes any token starting with ``-`` that is not a plain negative
    number for an option; a leading space keeps it a value (float() ignores it).
    """
    return [" " + a if _NUMBERS.match(a) else a for a in argv]


@contextlib.contextmanager
def _quiet_imports():
    """Swallow the 'Failed to import warp' lines mujoco.mjx prints on import."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        yield
    for line in buf.getvalue().splitlines():
        if "import warp" not in line and "import mujoco_warp" not in line:
            print(line)


# --------------------------------------------------------------------------- #
# Arguments.
# --------------------------------------------------------------------------- #


def _floats(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text.strip()!r}") from None
    if not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"numbers must be finite, got {text.strip()!r}")
    return values


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text.strip()!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text.strip()!r}") from None
    if not 0 <= value <= 2**32 - 1:  # ngik_jax.checks.MAX_SEED (not imported here: the parser starts fast)
        raise argparse.ArgumentTypeError(f"a seed is an integer in [0, 2**32 - 1], got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="trm",
        description="Task-relevant roadmaps for the iCub: build maps with NGIK, plan on them, draw them.",
        epilog="Start with 'trm demo'. Negative numbers may be given as --goal=-0.1,0.2 or plainly.",
    )
    p.set_defaults(command=None)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    d = sub.add_parser("demo", help="build a small reach map, plan across it, write pictures")
    d.add_argument("--out", default="trm_out", help="output folder (default: trm_out)")
    d.add_argument(
        "--nodes", type=_positive_int, default=None, help=f"node budget (default: $TRM_DEMO_NODES or {DEMO_NODES})"
    )
    d.add_argument("--seed", type=_seed, default=0, help="build seed (default: 0)")
    _common(d)
    d.set_defaults(run=_cmd_demo)

    m = sub.add_parser("maps", help="list the named maps")
    m.set_defaults(run=_cmd_maps)

    b = sub.add_parser("build", help="grow a named map and save it")
    b.add_argument("map", metavar="MAP", help="a map name (see 'trm maps') or a map file (.toml, any robot)")
    b.add_argument("--out", default="trm_out", help="output folder (default: trm_out)")
    b.add_argument("--nodes", type=_positive_int, default=200, help="node budget (default: 200)")
    b.add_argument("--seed", type=_seed, default=0, help="build seed (default: 0)")
    b.add_argument("--resume", action="store_true", help="continue from DIR/MAP.ckpt if it exists")
    b.add_argument("--spacing", type=float, default=None, help="node spacing in task units (default: the map's)")
    b.add_argument("--time-budget", type=float, default=None, metavar="S", help="stop growing after S seconds")
    b.add_argument(
        "--preset",
        choices=("auto", "cpu", "gpu"),
        default="auto",
        help="solver effort: cpu (small populations), gpu (the paper's 300), auto (by JAX backend)",
    )
    b.add_argument(
        "--connect-k", type=_positive_int, default=12, help="task-space neighbours tried per node (default: 12)"
    )
    _common(b)
    b.set_defaults(run=_cmd_build)

    pl = sub.add_parser("plan", help="plan on a saved map to a task-space goal")
    pl.add_argument("mapfile", metavar="MAPFILE", help="a roadmap file written by 'trm build'")
    pl.add_argument("--goal", type=_floats, required=True, metavar="x,y[,z]", help="task-space goal point")
    pl.add_argument(
        "--start", default="home", help="'home' (default), a node id, or a task point x,y[,z] (its nearest node)"
    )
    pl.add_argument(
        "--move-obstacle",
        nargs=2,
        action="append",
        default=[],
        metavar=("NAME", "x,y,z"),
        help="move a world object (e.g. table) to a position (m) before planning; repeatable",
    )
    pl.add_argument("--map", default=None, help="which map of the file (default: the only one)")
    pl.add_argument("--out", default=None, help="output folder (default: the map file's folder)")
    _common(pl)
    pl.set_defaults(run=_cmd_plan)

    r = sub.add_parser("render", help="re-draw a saved map's pictures")
    r.add_argument("mapfile", metavar="MAPFILE", help="a roadmap file")
    r.add_argument("--map", default=None, help="which map (default: all)")
    r.add_argument("--out", default=None, help="output folder (default: the map file's folder)")
    r.add_argument("--dims", type=_floats, default=None, metavar="i,j[,k]", help="task coordinates to draw")
    _common(r)
    r.set_defaults(run=_cmd_render)
    return p


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--camera",
        default="both",
        help=(
            "camera of the robot pictures: one of the model's cameras (the iCub's: front, side), 'free' "
            "(MuJoCo's free camera aimed at the robot, on any model) or 'both' (default: the map file's "
            "[render] cameras, the iCub's front and side, the model's first two cameras, or 'free' on a "
            "model without cameras; the GIF uses the first); a wrong name is refused with the model's list"
        ),
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")


# --------------------------------------------------------------------------- #
# Progress and edge checks.
# --------------------------------------------------------------------------- #


def _bar(enabled: bool, **kw):
    from tqdm.auto import tqdm

    return tqdm(disable=not enabled, file=sys.stderr, dynamic_ncols=True, **kw)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


@contextlib.contextmanager
def _ticking(bar, every: float = 0.5):
    """Keep a bar's clock running while a long call (a compile) gives no updates."""
    import threading

    done = threading.Event()

    def tick() -> None:
        while not done.wait(every):
            bar.refresh()

    thread = threading.Thread(target=tick, daemon=True)
    if not bar.disable:
        thread.start()
    try:
        yield bar
    finally:
        done.set()
        if thread.is_alive():
            thread.join()


def _checker(robot, spec, world):
    """The edge checker of a map's hard terms (as the grower builds it; the
    robot's contact pairs when the map's spec is unknown), one point bucket
    so that every call reuses one compile."""
    from roadmap.checker import EdgeChecker

    if spec is None:
        return EdgeChecker(robot, world=world, point_buckets=(_CHECK_POINTS,))
    return EdgeChecker.for_map(spec, world=world, point_buckets=(_CHECK_POINTS,))


def _with_bar(check, checker, progress: bool, desc: str):
    """``check`` (a call of the edge checker taking ``progress=``) drawing a
    bar per call, opened at the checker's first report; the first call's
    compile shows on it."""
    if not progress:
        return check

    def run(*args):
        with contextlib.ExitStack() as stack:
            bar = None

            def report(done: int, total: int) -> None:
                nonlocal bar
                if bar is None:
                    bar = stack.enter_context(_bar(True, total=total, desc=desc, unit="edge", leave=False))
                    stack.enter_context(_ticking(bar))
                    if checker.n_traces == 0:
                        bar.set_postfix_str("compiling the edge checker")
                    return
                bar.set_postfix_str("")
                bar.update(done - bar.n)

            return check(*args, progress=report)

    return run


# --------------------------------------------------------------------------- #
# Building.
# --------------------------------------------------------------------------- #


def grow_settings(nodes: int, *, preset: str = "cpu", time_budget_s: float | None = None):
    """The grow settings the command line uses: :meth:`GrowSettings.preset
    <roadmap.settings.GrowSettings.preset>` with the node budget (edges are
    joined by the CLI, with a progress bar).

    Args:
      nodes: the node budget.
      preset: ``"cpu"`` or ``"gpu"``.
      time_budget_s: stop growing after this long (seconds), or None.

    Returns:
      A :class:`~roadmap.settings.GrowSettings`.
    """
    from roadmap.settings import GrowSettings

    return GrowSettings.preset(preset, max_nodes=int(nodes), connect_k=0, time_budget_s=time_budget_s)


def _preset(name: str) -> str:
    if name != "auto":
        return name
    import jax

    return "cpu" if jax.default_backend() == "cpu" else "gpu"


def _map_spec(name: str, kwargs: dict[str, Any]):
    from roadmap import maps, spec_file

    if spec_file.is_spec_file(name):  # a map file for any robot (docs/map_files.md)
        return spec_file.load(name, spacing=kwargs.get("spacing"))
    if name not in maps.MAPS:
        from ngik_jax.errors import unknown_name

        raise unknown_name("map", name, maps.MAPS)
    fn = maps.MAPS[name]
    accepted = inspect.signature(fn).parameters
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepted.values())
    bad = [k for k in kwargs if k not in accepted and not takes_any]
    if bad:
        from ngik_jax.errors import InvalidParameterError

        raise InvalidParameterError(f"map {name!r} has no parameter {bad[0]!r}")
    return fn(**kwargs)


@dataclass
class _Built:
    roadmap: Any
    spec: Any
    stats: Any
    checker: Any  # the edge checker (roadmap.checker.EdgeChecker)
    world: Any
    path: Path
    picture: Path
    seconds: float
    tried: int  # edges the connection step checked
    blocked: int  # of which in collision


def _build(
    name: str,
    out: Path,
    *,
    nodes: int,
    seed: int,
    resume: bool,
    map_args: dict[str, Any],
    preset: str,
    time_budget_s: float | None,
    connect_k: int,
    progress: bool,
) -> _Built:
    """Grow, connect, save and draw one map."""
    from roadmap import io as rio
    from roadmap.grower import Grower
    from roadmap.plot import plot_map

    t0 = time.perf_counter()
    from roadmap import spec_file

    spec = _map_spec(name, map_args)
    record = spec_file.record(name, map_args.get("spacing")) if spec_file.is_spec_file(name) else {}
    file_name, name = (spec.name if record else name), spec.name
    preset = _preset(preset)
    settings = grow_settings(nodes, preset=preset, time_budget_s=time_budget_s)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / f"{file_name}.ckpt"
    where = f"robot {spec.robot.name!r}" if record else f"the iCub '{spec.scene}' scene"
    path = out / f"{file_name}.trm"
    with rio.output_lock(path, what="map file"):  # a second build into this output is refused
        _say(f"growing map {name!r} on {where}: up to {nodes} nodes, {preset} preset")
        grower = Grower(spec, settings)
        rm, stats = _grow(grower, seed, ckpt, resume and ckpt.exists(), progress)
        world = grower.world
        checker = _checker(spec.robot, spec, world)
        if connect_k > 0:
            edge_ok = _with_bar(functools.partial(checker.check, world=world), checker, progress, "joining nodes")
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
    return _Built(rm, spec, stats, checker, world, path, picture, seconds, checker.n_edges, checker.n_blocked)


def _grow(grower, seed: int, ckpt: Path, resume: bool, progress: bool):
    """Grow with a checkpoint; a fresh build runs its first round (which
    compiles the solver) under a ticking bar, then resumes from it."""
    t0 = time.perf_counter()
    if not resume:
        first = grower.with_stops(max_rounds=1)
        with (
            _bar(
                progress,
                total=None,
                desc="compiling the NGIK solver and growing round 1",
                bar_format="{desc}: {elapsed}",
            ) as bar,
            _ticking(bar),
        ):
            first.grow(seed=seed, checkpoint=ckpt)
        budget = grower.settings.time_budget_s
        if budget is not None:
            grower = grower.with_stops(time_budget_s=max(budget - (time.perf_counter() - t0), 1e-3))
    return grower.grow(seed=seed, progress=progress, checkpoint=ckpt, resume=True)


def _cmd_build(args: argparse.Namespace) -> int:
    with _quiet_imports():
        import ngik_jax  # noqa: F401 - the compilation cache is enabled on import
    map_args = {} if args.spacing is None else {"spacing": args.spacing}
    b = _build(
        args.map,
        Path(args.out),
        nodes=args.nodes,
        seed=args.seed,
        resume=args.resume,
        map_args=map_args,
        preset=args.preset,
        time_budget_s=args.time_budget,
        connect_k=args.connect_k,
        progress=not args.quiet,
    )
    _print_build(b)
    print(f"map file:     {b.path}")
    print(f"map picture:  {b.picture}")
    return 0


def _print_build(b: _Built) -> None:
    rm, st = b.roadmap, b.stats
    name = b.spec.name
    print(
        f"map {name!r}: {_count(len(rm.nodes_in_map(name)), 'node')}, {_count(rm.num_edges, 'edge')} "
        f"({b.tried} tried, {b.blocked} in collision), coverage {100 * st.coverage:.0f}% of "
        f"the task-space box (stop: {st.stop_reason}); built in {b.seconds:.0f} s "
        f"({_count(st.rounds, 'round')}, {st.solves} NGIK solves)"
    )
    if len(rm.nodes_in_map(name)) >= 3:
        from roadmap.quality import map_quality

        print(f"map quality: {map_quality(rm, name).headline()}")


# --------------------------------------------------------------------------- #
# Loading a map file.
# --------------------------------------------------------------------------- #


@dataclass
class _Loaded:
    roadmap: Any
    robot: Any
    spec: Any | None


def _load(path: str, map_name: str | None, *, one: bool = True) -> tuple[_Loaded, Any]:
    """Read a map file, rebuild its robot (and map spec) and check they match.

    Returns:
      The loaded map and the map's name (``one``), or the names of the maps
      to work on (``map_name`` alone if given, else all of them).
    """
    from ngik_jax.errors import ModelMismatchError, RoadmapFileError
    from roadmap import io as rio

    if not os.path.isfile(path):
        raise RoadmapFileError(f"cannot read roadmap file {path!r}: no such file")
    rm = rio.load(path)
    if not rm.map_names:
        raise RoadmapFileError(f"roadmap file {path!r} holds no map")
    name = rm.pick_map(map_name, how="pick one with --map") if (one or map_name is not None) else rm.map_names[0]
    info = rm.meta.info.get("trm")
    info = info if isinstance(info, dict) and isinstance(info.get("map_args", {}), dict) else {}
    scene = rm.meta.maps[name].get("scene") or rm.meta.model_name.partition("/")[2]
    from roadmap.maps import MAPS
    from roadmap.spec_file import from_record

    spec = from_record(info)  # built from a map file: rebuild its robot and spec
    if spec is not None and spec.name == name:
        rm.validate_against(spec.robot.name, spec.robot.model_hash, spec.robot.motor_names)
        return (
            (_Loaded(rm, spec.robot, spec), name)
            if one
            else (_Loaded(rm, spec.robot, spec), [name] if map_name is not None else list(rm.map_names))
        )
    if not rm.meta.model_name.startswith("icub_upper_body"):
        raise ModelMismatchError(f"{path!r} was built for model {rm.meta.model_name!r}; trm knows the iCub only")
    spec = None
    if isinstance(info.get("map"), str) and info["map"] in MAPS:  # built by trm: rebuild its spec
        spec = _map_spec(info["map"], dict(info.get("map_args", {})))
        spec = spec if spec.name == name else None
    robot = spec.robot if spec is not None else _icub(scene, rm)
    rm.validate_against(robot.name, robot.model_hash, robot.motor_names)
    if one:
        return _Loaded(rm, robot, spec), name
    return _Loaded(rm, robot, spec), [name] if map_name is not None else list(rm.map_names)


def _icub(scene: str, rm):
    from ngik_jax.errors import ModelMismatchError
    from ngik_jax.robots import ICUB_SCENES, icub

    if scene not in ICUB_SCENES:
        raise ModelMismatchError(
            f"the roadmap's model {rm.meta.model_name!r} is not an iCub scene ({', '.join(ICUB_SCENES)})"
        )
    return icub(scene)


# --------------------------------------------------------------------------- #
# Planning.
# --------------------------------------------------------------------------- #


def _start_posture(text: str, rm, name: str, robot) -> np.ndarray:
    from ngik_jax.errors import InvalidParameterError, UnknownNameError

    text = text.strip()
    if text == "home":
        return np.asarray(robot.home, np.float64)
    if re.fullmatch(r"\d+", text):
        if int(text) >= len(rm):
            raise UnknownNameError(f"--start node {text} is not in the roadmap (nodes 0..{len(rm) - 1})")
        return np.asarray(rm.postures[int(text)])
    try:
        point = _floats(text)
    except argparse.ArgumentTypeError:
        raise InvalidParameterError(f"--start must be 'home', a node id or a task point, got {text!r}") from None
    _check_dim(point, rm.task_dim(name), "--start")
    ids, _ = rm.nearest_task(np.asarray(point), 1, map=name)
    return np.asarray(rm.postures[int(ids[0])])


def _check_dim(point: Sequence[float], m: int, what: str) -> None:
    from ngik_jax.errors import ShapeError

    if len(point) != m:
        raise ShapeError(f"{what} has {len(point)} coordinates; the map's task space has {m}")


def _world(robot, moves: Sequence[Sequence[str]]):
    from ngik_jax.errors import InvalidParameterError
    from ngik_jax.world import default_world, move

    world = default_world(robot)
    for name, pos in moves:
        try:
            xyz = _floats(pos)
        except argparse.ArgumentTypeError as exc:
            raise InvalidParameterError(f"--move-obstacle {name}: {exc}") from None
        if len(xyz) != 3:
            raise InvalidParameterError(f"--move-obstacle {name}: a position is x,y,z (m), got {pos.strip()!r}")
        world = move(robot, world, name, pos=xyz)
    return world


@dataclass
class _Planned:
    plan: Any
    goal: np.ndarray
    pictures: dict[str, Path]
    metres: bool
    quality: Any = None


def _plan(rm, name: str, robot, checker, world, start: np.ndarray, goal: np.ndarray, progress: bool):
    """A* with lazy edge checks to a task-space goal, in ``world``."""
    from roadmap.planner import Planner

    key = checker.register(world)
    edge_checker = _with_bar(checker, checker, progress, "checking path edges")
    planner = Planner(rm, edge_checker, velocity_limits=robot.velocity_limits)
    return planner.plan(start, goal, map=name, world_key=key)


def _cameras(robot, camera: str, rm) -> list:
    """The cameras of the robot pictures (:func:`roadmap.spec_file.cameras`), checked against the model."""
    from roadmap.spec_file import cameras

    return cameras(robot, camera, rm.meta.info.get("trm") if isinstance(rm.meta.info, dict) else None)


def _picture(pics: dict[str, Path], key: str, what: str, draw) -> bool:
    """``pics[key] = draw()``; a picture that cannot be drawn is said in one
    line and left out (pictures are secondary: the plan or map is printed)."""
    try:
        pics[key] = Path(draw())
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of a picture: say which, carry on
        _warn(f"cannot draw the {what}: {str(exc) or type(exc).__name__}")
        return False
    return True


def _planned(rm, name: str, robot, plan, goal: np.ndarray) -> _Planned:
    """The plan with its figures (pictures to come, :func:`_draw_plan`)."""
    metres = rm.meta.maps[name].get("task", {}).get("kind") == "position"
    return _Planned(plan, goal, {}, metres, _plan_quality(robot, rm.meta.maps[name], plan))


def _draw_plan(rm, name: str, robot, plan, world, goal: np.ndarray, out: Path, cameras, progress: bool):
    """Write the three plan pictures (the map with the path, postures, GIF),
    each as it can: one that fails is said in one line and left out.

    ``cameras``: the robot pictures' cameras (a list), or a ``--camera``
    value to check here (a wrong one then leaves the robot pictures out).

    Returns:
      The pictures drawn: ``{"map": path, "postures": path, "gif": path}``.
    """
    from ngik_jax.errors import NGIKError
    from roadmap.plot import plot_map
    from roadmap.render import animate, render_postures

    out.mkdir(parents=True, exist_ok=True)
    desc = rm.meta.maps[name]
    target = _target_point(robot, desc, plan.waypoints[-1], goal)
    start = _task_point(robot, desc, plan.waypoints[0])
    title = f"plan on map {name!r}: {_count(len(plan.nodes), 'roadmap node')}, {plan.duration:.1f} s"
    pics: dict[str, Path] = {}
    _picture(
        pics,
        "map",
        "map with the plan",
        lambda: plot_map(
            rm, out / "plan_map.png", map=name, path_nodes=plan.nodes, goal=goal, start=start, title=title
        ),
    )
    if isinstance(cameras, str):
        try:
            cameras = _cameras(robot, cameras, rm)
        except NGIKError as exc:
            _warn(f"cannot draw the robot pictures: {exc}")
            cameras = []
    if cameras:
        with _bar(progress, total=2, desc="rendering", unit="picture", leave=False) as bar:
            pick = _tiles(len(plan.waypoints))

            def postures() -> Path:
                render_postures(
                    robot,
                    plan.waypoints[pick],
                    out / "plan_postures.png",
                    world=world,
                    camera=cameras,
                    labels=_tile_labels(plan, pick),
                    targets=target,
                    size=(360, 270),
                )
                return out / "plan_postures.png"

            _picture(pics, "postures", "postures along the plan", postures)
            bar.update()
            _picture(
                pics,
                "gif",
                "animation",
                lambda: animate(
                    robot,
                    plan.path,
                    out / "plan.gif",
                    times=plan.times,
                    world=world,
                    camera=cameras[0],
                    targets=target,
                ),
            )
            bar.update()
    return pics


def _plan_quality(robot, desc: dict[str, Any], plan):
    """The plan's figures; for a position task, with the task frame's path along the motion."""
    from roadmap.quality import plan_quality

    first = _frame_position(robot, desc, plan.path[0])
    points = None if first is None else np.asarray([_frame_position(robot, desc, q) for q in plan.path])
    return plan_quality(plan, points)


def _tiles(k: int) -> np.ndarray:
    """At most _PLAN_TILES waypoint indices, first and last included."""
    return np.unique(np.round(np.linspace(0, k - 1, min(k, _PLAN_TILES))).astype(int))


def _tile_labels(plan, pick: np.ndarray) -> list[str]:
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan.waypoints, axis=0), axis=1))])
    total = cum[-1] if cum[-1] > 0 else 1.0
    labels = []
    for i in pick:
        t = plan.duration * cum[i] / total  # the timing follows the path length closely
        what = "start" if i == 0 else ("goal" if i == len(plan.waypoints) - 1 else f"waypoint {i}")
        labels.append(f"{what}  t~{t:.1f} s")
    return labels


def _frame_position(robot, desc: dict[str, Any], q: np.ndarray) -> np.ndarray | None:
    """World position (3,) of a position task's frame at posture ``q`` (host
    MuJoCo), or None when the map's task is not a world-frame position."""
    task = desc.get("task", {})
    if task.get("kind") != "position" or task.get("relative_to"):
        return None
    return robot.frame_position(q, task["frame"])


def _mask(desc: dict[str, Any]) -> np.ndarray:
    return np.nonzero(np.asarray(desc["task"].get("mask", (1, 1, 1)), float))[0]


def _task_point(robot, desc: dict[str, Any], q: np.ndarray) -> np.ndarray | None:
    """The task point of a posture, for a position task (else None)."""
    p = _frame_position(robot, desc, q)
    return None if p is None else p[_mask(desc)]


def _target_point(robot, desc: dict[str, Any], q_goal: np.ndarray, goal: np.ndarray):
    """The 3-D goal point to mark in the robot pictures (position tasks only);
    coordinates the task leaves out are those of the hand at the goal posture."""
    p = _frame_position(robot, desc, q_goal)
    if p is None:
        return None
    p[_mask(desc)] = goal
    return p[None]


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _print_plan(p: _Planned) -> None:
    plan, err = p.plan, p.plan.goal_task_error
    miss = (
        ""
        if err is None
        else (f", goal node {100 * err:.1f} cm from the goal" if p.metres else f", goal node {err:.3g} from the goal")
    )
    print(
        f"plan: {_count(len(plan.nodes), 'roadmap node')}, joint-space length {plan.length:.2f} rad, "
        f"duration {plan.duration:.1f} s{miss}; {_count(plan.stats.edges_checked, 'edge')} checked "
        f"({plan.stats.edges_blocked} blocked, {plan.stats.replans} re-plans)"
    )
    if p.quality is not None:
        q = p.quality
        ratio = "" if not np.isfinite(q.path_ratio) else f"; hand path {q.path_ratio:.2f} x the straight line"
        print(f"plan quality: largest motor step between waypoints {q.max_motor_step_deg:.1f} deg{ratio}")


def _cmd_plan(args: argparse.Namespace) -> int:
    with _quiet_imports():
        import ngik_jax  # noqa: F401
    loaded, name = _load(args.mapfile, args.map)
    rm, robot = loaded.roadmap, loaded.robot
    goal = np.asarray(args.goal, np.float64)
    _check_dim(goal, rm.task_dim(name), "--goal")
    start = _start_posture(args.start, rm, name, robot)
    world = _world(robot, args.move_obstacle)
    cameras = _cameras(robot, args.camera, rm)  # a wrong --camera is refused before the work
    checker = _checker(robot, loaded.spec, world)
    out = Path(args.out) if args.out else Path(args.mapfile).resolve().parent
    plan = _plan(rm, name, robot, checker, world, start, goal, not args.quiet)
    _print_plan(_planned(rm, name, robot, plan, goal))  # printed before the pictures, whatever becomes of them
    _print_pictures(_draw_plan(rm, name, robot, plan, world, goal, out, cameras, not args.quiet))
    return 0


def _print_pictures(pics: dict[str, Path]) -> None:
    names = {
        "map": "map with the plan",
        "postures": "postures along the plan",
        "gif": "animation",
        "nodes": "node postures",
    }
    for key, path in pics.items():
        print(f"{names.get(key, key) + ':':26s}{path}")


# --------------------------------------------------------------------------- #
# Rendering a saved map.
# --------------------------------------------------------------------------- #


def _spread(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of up to k points spread out (farthest-point sampling)."""
    if len(points) == 0:
        return np.zeros(0, int)
    pick = [int(np.argmin(np.linalg.norm(points - points.mean(0), axis=1)))]
    d = np.linalg.norm(points - points[pick[0]], axis=1)
    while len(pick) < min(k, len(points)):
        pick.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(points - points[pick[-1]], axis=1))
    return np.array(pick)


def _cmd_render(args: argparse.Namespace) -> int:
    with _quiet_imports():
        import ngik_jax  # noqa: F401
    from roadmap.plot import plot_map
    from roadmap.render import render_postures

    loaded, names = _load(args.mapfile, args.map, one=False)
    rm = loaded.roadmap
    camera = _cameras(loaded.robot, args.camera, rm)[0]  # a wrong --camera is refused before drawing
    out = Path(args.out) if args.out else Path(args.mapfile).resolve().parent
    dims = None if args.dims is None else tuple(int(d) for d in args.dims)
    pics: dict[str, Path] = {}
    failed = 0
    for name in names:
        failed += not _picture(
            pics,
            f"map {name}",
            f"picture of map {name!r}",
            lambda: plot_map(rm, out / f"{name}_map.png", map=name, dims=dims),
        )
        ids = rm.nodes_in_map(name)
        if len(ids):
            pick = ids[_spread(np.asarray(rm.tasks[name]), _PLAN_TILES)]
            labels = [f"node {i}: t=(" + ", ".join(f"{v:.2f}" for v in rm.graph.nodes[int(i)]["t"]) + ")" for i in pick]
            path = out / f"{name}_nodes.png"

            def nodes() -> Path:
                render_postures(loaded.robot, rm.postures[pick], path, camera=camera, labels=labels, size=(400, 300))
                return path

            failed += not _picture(pics, f"nodes {name}", f"node postures of map {name!r}", nodes)
    _print_pictures(pics)
    return 2 if failed else 0


# --------------------------------------------------------------------------- #
# Listing maps, and the demo.
# --------------------------------------------------------------------------- #


def _cmd_maps(args: argparse.Namespace) -> int:
    with _quiet_imports():
        from roadmap import maps
    for name, fn in maps.MAPS.items():
        doc = (inspect.getdoc(fn) or "").splitlines()
        print(f"{name:16s}{doc[0] if doc else ''}")
    return 0


def _demo_nodes(flag: int | None) -> int:
    if flag is not None:
        return flag
    env = os.environ.get("TRM_DEMO_NODES", "").strip()
    if not env:
        return DEMO_NODES
    try:
        return _positive_int(env)
    except argparse.ArgumentTypeError as exc:
        from ngik_jax.errors import InvalidParameterError

        raise InvalidParameterError(f"TRM_DEMO_NODES: {exc}") from None


def _far_goals(rm, name: str, robot, count: int = 5) -> np.ndarray:
    """Goals at the far side of the map, best first: the task points of the
    nodes of the largest connected component farthest (in task space) from
    that component's node nearest to home (in joint space)."""
    import networkx as nx

    from ngik_jax.errors import PlanningError

    ids = rm.nodes_in_map(name)
    if len(ids) < 2:
        raise PlanningError(f"the demo map has {len(ids)} node(s): nothing to plan across")
    comp = np.array(sorted(max(nx.connected_components(rm.graph.subgraph(ids.tolist())), key=len)))
    if len(comp) < 2:
        raise PlanningError("the demo map has no edges: its nodes could not be joined")
    q = rm.postures[comp]
    near = comp[int(np.argmin(np.linalg.norm(q - np.asarray(robot.home), axis=1)))]
    t = np.asarray([rm.graph.nodes[int(i)]["t"] for i in comp])
    dist = np.linalg.norm(t - np.asarray(rm.graph.nodes[int(near)]["t"]), axis=1)
    return t[np.argsort(-dist)[:count]]


def _cmd_demo(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    with _quiet_imports():
        import ngik_jax  # noqa: F401
    out = Path(args.out)
    nodes = _demo_nodes(args.nodes)
    progress = not args.quiet
    b = _build(
        DEMO_MAP,
        out,
        nodes=nodes,
        seed=args.seed,
        resume=False,
        map_args={"spacing": DEMO_SPACING},
        preset="cpu",
        time_budget_s=150.0,
        connect_k=12,
        progress=progress,
    )
    rm, name, robot = b.roadmap, DEMO_MAP, b.spec.robot
    from ngik_jax.errors import PlanningError

    plan = failure = None
    for goal in _far_goals(rm, name, robot):
        _say(f"planning from home to the far side of the map: goal {np.round(goal, 3).tolist()} (m)")
        try:
            plan = _plan(rm, name, robot, b.checker, b.world, np.asarray(robot.home), goal, progress)
            break
        except PlanningError as exc:  # a sparse map: try the next far node
            failure = exc
            _say(f"  {exc}")
    if plan is None:
        raise failure
    planned = _planned(rm, name, robot, plan, goal)
    planned.pictures = _draw_plan(rm, name, robot, plan, b.world, goal, out, args.camera, progress)
    _print_build(b)
    _print_plan(planned)
    print(f"total time {time.perf_counter() - t0:.0f} s; pictures and the map are in {out.resolve()}:")
    _print_pictures({"map": b.picture} | planned.pictures)
    print(f"{'map file:':26s}{b.path}")
    other = np.asarray(rm.tasks[name])[np.argmax(np.linalg.norm(np.asarray(rm.tasks[name]) - goal, axis=1))]
    print(f"next: trm plan {b.path} --goal {other[0]:.2f},{other[1]:.2f} [--move-obstacle table x,y,z] [--camera side]")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
