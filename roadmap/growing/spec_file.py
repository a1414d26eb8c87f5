"""Map files: a task map for any robot, described in a small TOML file.

``trm build my_map.toml`` grows the map a file describes; ``trm plan`` and
``trm render`` then work on the map file it writes as on the iCub's named
maps (the TOML text is stored in the map file, so it is rebuilt from there).
The format is documented, with an example, in ``docs/map_files.md``::

    [robot]
    package = "dm_control"                 # optional: model paths relative to an installed package
    model = "suite/humanoid_CMU.xml"       # else relative to this file's folder
    motors = ["lowerbackrz", "rhumerusrz", "rradiusrx"]   # optional: default every hinge and slide

    [map]
    name = "right_hand_xz"
    lower = [-0.45, 1.05]
    upper = [0.05, 1.55]
    spacing = 0.06

    [task]
    kind = "position"                      # a function of ngik_jax.tasks
    frame = "rhand"
    mask = [1, 0, 1]

    [cost.home]                            # one table per term: its name
    kind = "home_posture"                  # a function of ngik_jax.costs
    weight = 20.0

    [cost.collision]
    kind = "collision"

:func:`load` reads a file into a :class:`~roadmap.spec.MapSpec`;
:func:`loads` reads TOML text. Every mistake (a missing key, an unknown key,
kind, frame or joint, a wrong type) is a clear
:class:`~ngik_jax.errors.InvalidParameterError` (or the library's error for
the robot) that names the file and the key.
"""

from __future__ import annotations

import contextlib
import importlib.util
import inspect
import tomllib
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ngik_jax.errors import HomeCollisionWarning, InvalidParameterError, ModelError, NGIKError, unknown_name

__all__ = ["SUFFIX", "cameras", "from_record", "is_spec_file", "load", "loads", "record"]

SUFFIX = ".toml"
"""The suffix of a map file (what ``trm build`` takes for a file, not a map name)."""

_ROBOT_KEYS = {"model", "package", "motors", "hold", "name", "lower", "upper", "home", "velocity_limits"}
_MAP_KEYS = {"name", "lower", "upper", "spacing", "smoothness", "build_weight", "description", "check_pairs", "start"}
_RENDER_KEYS = {"cameras"}
_TOP_KEYS = {"robot", "map", "task", "cost", "render"}


def is_spec_file(name: str) -> bool:
    """True when a ``trm build`` argument names a map file rather than a named map."""
    return str(name).lower().endswith(SUFFIX)


def _fail(source: str, message: str) -> InvalidParameterError:
    return InvalidParameterError(f"map file {source}: {message}")


@contextlib.contextmanager
def _naming(source: str) -> Iterator[None]:
    """The library's errors raised while the file's values are used (``load_robot``, the task and cost
    constructors, ``MapSpec``) name the file: the same class, its message prefixed with it."""
    prefix = f"map file {source}: "
    try:
        yield
    except NGIKError as exc:
        text = str(exc)
        if f"map file {source}" in text:
            raise
        raise type(exc)(prefix + text) from None


def _table(doc: dict, key: str, source: str, required: bool = True) -> dict:
    value = doc.get(key)
    if value is None:
        if required:
            raise _fail(source, f"no [{key}] table")
        return {}
    if not isinstance(value, dict):
        raise _fail(source, f"{key!r} must be a table ([{key}]), got {type(value).__name__}")
    return value


def _check_keys(table: dict, allowed: set[str], where: str, source: str) -> None:
    extra = sorted(set(table) - allowed)
    if extra:
        raise _fail(source, f"[{where}] has no key {extra[0]!r} (keys: {', '.join(sorted(allowed))})")


def _model_path(robot: dict, base: Path, source: str) -> str:
    model = robot.get("model")
    if not isinstance(model, str) or not model:
        raise _fail(source, "[robot] model must be a model file's path (a string)")
    package = robot.get("package")
    if package is None:
        path = Path(model).expanduser()
        return str(path if path.is_absolute() else base / path)
    if not isinstance(package, str):
        raise _fail(source, "[robot] package must be the name of an installed Python package")
    found = importlib.util.find_spec(package)
    if found is None or not found.submodule_search_locations:
        raise _fail(source, f"[robot] package {package!r} is not installed (pip install it)")
    return str(Path(list(found.submodule_search_locations)[0]) / model)


def _motor_vector(value: Any, robot_names: tuple[str, ...], what: str, source: str, default):
    """A per-motor value: a list in motor order, or a table ``{motor = value}`` over the default."""
    import numpy as np

    if value is None:
        return None
    if what == "home" and (isinstance(value, str) or (isinstance(value, int) and not isinstance(value, bool))):
        return value  # a keyframe, by name or index (load_robot reads it)
    if isinstance(value, dict):
        out = np.array(default, dtype=float)
        for name, v in value.items():
            if name not in robot_names:
                raise unknown_name("motor", name, robot_names)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise _fail(source, f"[robot] {what}.{name} must be a number, got {v!r}")
            out[robot_names.index(name)] = float(v)
        return out
    if isinstance(value, list):
        return value
    keyframe = " or a keyframe (a name or an index)" if what == "home" else ""
    raise _fail(source, f"[robot] {what} must be a list (one value per motor){keyframe} or a table of motor = value")


def _robot(robot: dict, base: Path, source: str):
    import ngik_jax as nj

    _check_keys(robot, _ROBOT_KEYS, "robot", source)
    path = _model_path(robot, base, source)
    motors = robot.get("motors")
    if motors is not None and (not isinstance(motors, list) or not all(isinstance(x, str) for x in motors)):
        raise _fail(source, "[robot] motors must be a list of joint names")
    kwargs = dict(motors=motors, hold=robot.get("hold"), name=robot.get("name"))
    overrides = any(robot.get(k) is not None for k in ("lower", "upper", "home", "velocity_limits"))
    try:
        with warnings.catch_warnings():
            if overrides:  # the robot is loaded again with them: its warnings (a home in collision) are that one's
                warnings.simplefilter("ignore", HomeCollisionWarning)
            base_robot = nj.load_robot(path, **kwargs)
    except ModelError as exc:
        raise ModelError(f"map file {source}: [robot] {exc}") from None
    extra = {}
    defaults = dict(
        lower=base_robot.lower, upper=base_robot.upper, home=base_robot.home, velocity_limits=base_robot.velocity_limits
    )
    for key, default in defaults.items():
        v = _motor_vector(robot.get(key), base_robot.motor_names, key, source, default)
        if v is not None:
            extra[key] = v
    return nj.load_robot(path, **kwargs, **extra) if extra else base_robot


def _call(module, kind: Any, args: dict, robot, what: str, source: str, allowed: list[str]):
    if not isinstance(kind, str) or kind not in allowed:
        raise unknown_name(f"{what} kind (map file {source})", str(kind), allowed)
    fn = getattr(module, kind)
    params = inspect.signature(fn).parameters
    bad = [k for k in args if k not in params or k == "robot"]
    if bad:
        usable = [p for p in params if p != "robot"]
        raise _fail(source, f"{what} ({kind}) takes no argument {bad[0]!r} (arguments: {', '.join(usable)})")
    try:
        return fn(robot, **args)
    except TypeError as exc:
        raise _fail(source, f"{what} ({kind}): {exc}") from None


_TASKS = ["position", "rotation", "distance", "angle", "motor"]
_TERMS = ["home_posture", "collision", "joint_inequalities", "position", "orientation", "pointing", "repel"]


def loads(text: str, *, base: str | Path = ".", source: str = "<string>", spacing: float | None = None):
    """A :class:`~roadmap.spec.MapSpec` from the TOML text of a map file.

    Args:
      text: the file's text.
      base: the folder model paths are relative to (without ``package``).
      source: the file's name, for messages.
      spacing: replaces the file's ``[map] spacing`` (``trm build --spacing``).

    Returns:
      The map spec; its ``scene`` is the model file's path.
    """

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _fail(source, f"not valid TOML: {exc}") from None
    extra = sorted(set(doc) - _TOP_KEYS)
    if extra:
        raise _fail(source, f"no table [{extra[0]}] (tables: {', '.join(sorted(_TOP_KEYS))})")
    robot_t, map_t, task_t = (_table(doc, k, source) for k in ("robot", "map", "task"))
    cost_t = _table(doc, "cost", source)
    render_t = _table(doc, "render", source, required=False)
    _check_keys(map_t, _MAP_KEYS, "map", source)
    _check_keys(render_t, _RENDER_KEYS, "render", source)
    for key in ("name", "lower", "upper", "spacing"):
        if key not in map_t and not (key == "spacing" and spacing is not None):
            raise _fail(source, f"[map] needs {key!r}")
    with _naming(source):
        return _build(map_t, robot_t, task_t, cost_t, base, source, spacing)


def _build(map_t: dict, robot_t: dict, task_t: dict, cost_t: dict, base: str | Path, source: str, spacing):
    """The spec from the file's tables (:func:`loads` has checked their keys)."""
    from ngik_jax import costs, tasks

    from .spec import MapSpec

    robot = _robot(robot_t, Path(base), source)
    task_args = dict(task_t)
    task = _call(tasks, task_args.pop("kind", None), task_args, robot, "task", source, _TASKS)
    if not cost_t:
        raise _fail(source, "[cost] needs at least one term ([cost.NAME] with a kind)")
    terms = {}
    for name, term_t in cost_t.items():
        if not isinstance(term_t, dict):
            raise _fail(source, f"cost term {name!r} must be a table ([cost.{name}])")
        args = dict(term_t)
        terms[name] = _call(costs, args.pop("kind", None), args, robot, f"cost term {name!r}", source, _TERMS)
    kwargs = {k: map_t[k] for k in ("smoothness", "build_weight", "description", "check_pairs", "start") if k in map_t}
    return MapSpec(
        map_t["name"],
        robot,
        costs.compose(terms),
        task,
        map_t["lower"],
        map_t["upper"],
        map_t["spacing"] if spacing is None else spacing,
        scene=_model_path(robot_t, Path(base), source),
        **kwargs,
    )


def load(path: str | Path, *, spacing: float | None = None):
    """A :class:`~roadmap.spec.MapSpec` from a map file (see :func:`loads`).

    Raises:
      InvalidParameterError: the file is missing or malformed.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise InvalidParameterError(f"cannot read map file {str(path)!r}: {exc.strerror or exc}") from None
    return loads(text, base=p.resolve().parent, source=repr(str(path)), spacing=spacing)


def record(path: str | Path, spacing: float | None = None) -> dict:
    """What ``trm build`` stores in a map file's info to rebuild the spec later."""
    p = Path(path).resolve()
    return {"spec_file": str(p), "spec_toml": p.read_text(), "spec_base": str(p.parent), "spec_spacing": spacing}


def from_record(info: dict):
    """The spec of a map built from a map file (see :func:`record`), or None."""
    if not isinstance(info, dict) or "spec_toml" not in info:
        return None
    return loads(
        info["spec_toml"],
        base=info.get("spec_base", "."),
        source=repr(info.get("spec_file", "?")),
        spacing=info.get("spec_spacing"),
    )


def cameras(robot, camera: str, info: dict | None = None) -> list:
    """The cameras ``trm`` draws with, checked against the robot's model.

    Args:
      robot: the robot.
      camera: a camera of the model (by name, or ``#K`` for an unnamed one),
        ``"free"`` (:data:`roadmap.render.FREE_CAMERA`: MuJoCo's free camera
        aimed at the robot, on any model), or ``"both"``: the map file's
        ``[render] cameras`` (from a map file's ``info``), else the iCub's
        ``front`` and ``side``, else the model's first two cameras, else (a
        model without cameras) ``["free"]``.
      info: a map file's ``meta.info["trm"]``, or None.

    Returns:
      The camera names (ids for unnamed cameras), at least one.

    Raises:
      UnknownNameError: a camera the model does not have; the message lists
        the model's cameras and ``free``.
    """
    from ..looking.render import FREE_CAMERA, camera_id

    m = robot.mj_model
    if camera != "both":
        listed = [camera]
    else:
        listed = None
        if isinstance(info, dict) and "spec_toml" in info:
            listed = tomllib.loads(info["spec_toml"]).get("render", {}).get("cameras")
        names = [m.camera(i).name for i in range(m.ncam)]
        if not listed:
            if {"front", "side"} <= set(names):
                listed = ["front", "side"]
            else:
                listed = [name or i for i, name in enumerate(names[:2])] or [FREE_CAMERA]
    for cam in listed:
        camera_id(m, cam)  # raises, naming the model's cameras
    return list(listed)
