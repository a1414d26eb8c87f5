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

The work is the library's (:func:`roadmap.build.build_map`, :func:`~roadmap.build.open_map`,
:mod:`roadmap.planner`, :mod:`roadmap.render`, :mod:`roadmap.console`): this module parses and prints.
The first run compiles the solver and the edge checker (a minute or two on a
small CPU); JAX's persistent compilation cache makes later runs start fast.
"""

from __future__ import annotations

import argparse
import inspect
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from roadmap import console

__all__ = ["main", "DEMO_NODES", "grow_settings"]  # noqa: F822 - grow_settings: see __getattr__

DEMO_NODES = 100
"""Default node budget of ``trm demo`` (environment: ``TRM_DEMO_NODES``)."""

DEMO_MAP = "reach"
DEMO_SPACING = 0.04
"""Spacing (m) of the demo's reach map: some 70 to 90 nodes cover its 26 x 32 cm box."""

_NUMBERS = re.compile(r"^-\d*\.?\d+(e[-+]?\d+)?(,\s*-?\d*\.?\d+(e[-+]?\d+)?)*$", re.I)


def __getattr__(name: str):
    if name == "grow_settings":  # its old home: the library's is roadmap.build.grow_settings
        from roadmap.growing.build import grow_settings

        return grow_settings
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
        with console.quiet_imports():
            from ngik_jax import enable_compilation_cache
            from ngik_jax.errors import NGIKError

            enable_compilation_cache()  # later runs load the solver instead of compiling it
    except Exception as exc:  # noqa: BLE001 - a broken install: say so in one line
        return _fail(f"cannot import ngik_jax: {exc}")
    try:
        with console.one_line_warnings(_warn):
            return int(args.run(args) or 0)
    except (NGIKError, OSError) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt as exc:
        with console.ignoring_interrupts():  # a second Ctrl-C while this is said: no traceback
            # a map build (GrowInterrupted) has saved its last completed round
            sig = getattr(exc, "signal", "SIGINT")
            saved = getattr(exc, "checkpoint", None)
            where = f"; round {exc.stats.rounds} is saved in {saved}" if saved else ""
            hint = " (continue with --resume)" if args.command == "build" else ""
            print(f"\ntrm: interrupted by {sig}{where}{hint}", file=sys.stderr)
            return 143 if sig == "SIGTERM" else 130


def _fail(message: str) -> int:
    print(f"trm: error: {' '.join(str(message).split())}", file=sys.stderr)
    return 2


def _warn(message: str) -> None:
    print(f"trm: warning: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def _protect_numbers(argv: list[str]) -> list[str]:
    """Let number lists such as ``-0.1,0.2`` through argparse as values.

    argparse takes any token starting with ``-`` that is not a plain negative
    number for an option; a leading space keeps it a value (float() ignores it).
    """
    return [" " + a if _NUMBERS.match(a) else a for a in argv]


def _floats(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text.strip()!r}") from None
    if not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"numbers must be finite, got {text.strip()!r}")
    return values


def _int(text: str, low: int, high: float, expected: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text.strip()!r}") from None
    if not low <= value <= high:
        raise argparse.ArgumentTypeError(f"{expected}, got {value}")
    return value


def _positive_int(text: str) -> int:
    return _int(text, 1, float("inf"), "expected an integer >= 1")


def _seed(text: str) -> int:  # ngik_jax.checks.MAX_SEED (not imported here: the parser starts fast)
    return _int(text, 0, 2**32 - 1, "a seed is an integer in [0, 2**32 - 1]")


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


# The commands: the library's calls (roadmap.build, planner, quality, render), printed.


def _build(name: str, args: argparse.Namespace, **kw):
    from roadmap.growing.build import build_map

    kw = dict(nodes=args.nodes, seed=args.seed, resume=args.resume, preset=args.preset, connect_k=args.connect_k) | kw
    return build_map(name, Path(args.out), hooks=console.build_hooks(not args.quiet), **kw)


def _cmd_build(args: argparse.Namespace) -> int:
    with console.quiet_imports():
        import ngik_jax  # noqa: F401 - the compilation cache is enabled on import
    b = _build(
        args.map,
        args,
        map_args={} if args.spacing is None else {"spacing": args.spacing},
        time_budget_s=args.time_budget,
    )
    print(b.summary())
    print(f"map file:     {b.path}")
    print(f"map picture:  {b.picture}")
    return 0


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


def _plan(rm, name: str, robot, checker, world, start, goal, progress: bool):
    """A* with lazy edge checks to a task-space goal, in ``world``."""
    from roadmap.planning.planner import Planner

    key = checker.register(world)
    edges = console.with_bar(checker, checker, progress, "checking path edges")
    return Planner(rm, edges, velocity_limits=robot.velocity_limits).plan(start, goal, map=name, world_key=key)


def _draw_plan(rm, name: str, robot, plan, world, goal, out: Path, cameras: list, progress: bool) -> dict:
    from roadmap.looking.render import draw_plan

    with console.reporting(progress, "rendering", "picture") as report:
        return draw_plan(
            rm, name, robot, plan, goal, out, world=world, cameras=cameras, on_error=_warn, progress=report
        )


def _print_pictures(pics: dict) -> None:
    names = {"map": "map with the plan", "postures": "postures along the plan", "gif": "animation"}
    for key, path in pics.items():
        print(f"{names.get(key, key) + ':':26s}{path}")


def _cmd_plan(args: argparse.Namespace) -> int:
    with console.quiet_imports():
        from roadmap.growing import spec_file
        from roadmap.growing.build import open_map
        from roadmap.looking.quality import plan_report
        from roadmap.planning.planner import check_task_point, start_posture
    opened = open_map(args.mapfile, args.map, how="pick one with --map")
    rm, robot, name = opened.roadmap, opened.robot, opened.map
    goal = np.asarray(args.goal, np.float64)
    check_task_point(rm, name, goal, "--goal")
    start = start_posture(rm, args.start, map=name, home=robot.home, what="--start")
    world = _world(robot, args.move_obstacle)
    cameras = spec_file.cameras(robot, args.camera, rm.meta.info.get("trm"))  # a wrong one: refused before the work
    out = Path(args.out) if args.out else Path(args.mapfile).resolve().parent
    plan = _plan(rm, name, robot, opened.checker(world), world, start, goal, not args.quiet)
    print(plan_report(rm, name, robot, plan))  # printed before the pictures, whatever becomes of them
    _print_pictures(_draw_plan(rm, name, robot, plan, world, goal, out, cameras, not args.quiet))
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    with console.quiet_imports():
        from roadmap.growing import spec_file
        from roadmap.growing.build import open_map
        from roadmap.looking.render import draw_map
    opened = open_map(args.mapfile, args.map, every=True)
    rm, robot = opened.roadmap, opened.robot
    camera = spec_file.cameras(robot, args.camera, rm.meta.info.get("trm"))[0]  # a wrong one: refused before drawing
    out = Path(args.out) if args.out else Path(args.mapfile).resolve().parent
    dims = None if args.dims is None else tuple(int(d) for d in args.dims)
    pics, failed = {}, []
    for name in opened.maps:
        drawn = draw_map(rm, name, robot, out, camera=camera, dims=dims, on_error=lambda m: failed.append(_warn(m)))
        pics |= {f"{key} {name}": path for key, path in drawn.items()}
    _print_pictures(pics)
    return 2 if failed else 0


def _cmd_maps(args: argparse.Namespace) -> int:
    with console.quiet_imports():
        from roadmap.growing import maps
    for name, fn in maps.MAPS.items():
        doc = (inspect.getdoc(fn) or "").splitlines()
        print(f"{name:16s}{doc[0] if doc else ''}")
    return 0


def _demo_nodes(flag: int | None) -> int:
    env = os.environ.get("TRM_DEMO_NODES", "").strip()
    if flag is not None or not env:
        return DEMO_NODES if flag is None else flag
    try:
        return _positive_int(env)
    except argparse.ArgumentTypeError as exc:
        from ngik_jax.errors import InvalidParameterError

        raise InvalidParameterError(f"TRM_DEMO_NODES: {exc}") from None


def _cmd_demo(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    with console.quiet_imports():
        from ngik_jax.errors import NGIKError
        from roadmap.growing import spec_file
        from roadmap.looking.quality import plan_report
        from roadmap.planning.planner import far_goals, plan_first
    out, progress = Path(args.out), not args.quiet
    args.resume, args.preset, args.connect_k, args.nodes = False, "cpu", 12, _demo_nodes(args.nodes)
    b = _build(DEMO_MAP, args, map_args={"spacing": DEMO_SPACING}, time_budget_s=150.0)
    rm, name, robot = b.roadmap, DEMO_MAP, b.spec.robot
    plan, goal = plan_first(
        lambda g: _plan(rm, name, robot, b.checker, b.world, np.asarray(robot.home), g, progress),
        far_goals(rm, name, robot.home),
        on_goal=lambda g: console.say(
            f"planning from home to the far side of the map: goal {np.round(g, 3).tolist()} (m)"
        ),
        on_failure=lambda exc: console.say(f"  {exc}"),  # a sparse map: try the next far node
    )
    report = plan_report(rm, name, robot, plan)
    try:
        cameras = spec_file.cameras(robot, args.camera, rm.meta.info.get("trm"))
    except NGIKError as exc:
        _warn(f"cannot draw the robot pictures: {exc}")
        cameras = []
    pictures = _draw_plan(rm, name, robot, plan, b.world, goal, out, cameras, progress)
    print(b.summary())
    print(report)
    print(f"total time {time.perf_counter() - t0:.0f} s; pictures and the map are in {out.resolve()}:")
    _print_pictures({"map": b.picture} | pictures)
    print(f"{'map file:':26s}{b.path}")
    T = np.asarray(rm.tasks[name])
    other = T[np.argmax(np.linalg.norm(T - goal, axis=1))]
    print(f"next: trm plan {b.path} --goal {other[0]:.2f},{other[1]:.2f} [--move-obstacle table x,y,z] [--camera side]")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
