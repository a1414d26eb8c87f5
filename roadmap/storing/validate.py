"""Checks of roadmap data: the format's limits and the validation helpers.

The bounds every roadmap is held to (:data:`POSTURE_BOUND`,
:data:`TASK_BOUND`, :data:`MAX_COUNT`, :data:`MAX_TASK_DIM`, documented in
``docs/roadmap_format.md`` and importable from :mod:`roadmap.graph` too),
and the host-side checks that :mod:`roadmap.graph`, :mod:`roadmap.io`,
:mod:`roadmap.planner`, :mod:`roadmap.trajectory` and the grower share:
arrays, postures, JSON values, edge-checker answers, map descriptions and
the model a roadmap was built for; and the content-rule helpers
(:class:`ContentError`, :func:`need`) of the state and file checks. Argument checks that are not about
roadmap data are :mod:`ngik_jax.checks`.

This module is pure NumPy: it never imports jax.
"""

from __future__ import annotations

import json
import math
import numbers
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ngik_jax.errors import InvalidParameterError, ShapeError

from ..errors import ModelMismatchError

if TYPE_CHECKING:
    from .graph import RoadmapMeta

__all__ = [
    "MAX_COUNT",
    "MAX_JSON_DEPTH",
    "MAX_TASK_DIM",
    "POSTURE_BOUND",
    "TASK_BOUND",
    "ContentError",
    "as_float_array",
    "check_edge_result",
    "check_map_description",
    "check_max_length",
    "check_model",
    "check_name",
    "check_postures",
    "exact_keys",
    "is_finite_number",
    "is_int",
    "json_normalize",
    "need",
    "short_repr",
]

POSTURE_BOUND = 1e4
"""Largest magnitude of a posture coordinate (radians, or metres for a slide
joint): far beyond any joint's range (about 1600 turns), so a posture beyond
it is corrupt or a unit mistake. Node postures, planner starts and goals and
map files are held to it; below it, segment lengths and KD-tree distances
cannot overflow."""

TASK_BOUND = 1e100
"""Largest magnitude of a task-vector coordinate: beyond it, distances
between task vectors (KD-trees, quality figures) could overflow."""

MAX_COUNT = 2**53
"""Largest success or trial count of a node: exact as a float64 (what the
grower's selection weights compute in), and far from overflowing int64 as
the counts go on growing."""

MAX_TASK_DIM = 1024
"""Largest task dimension of a map (a map's task vectors have this many
coordinates at most); files announcing more are refused before anything is
allocated."""


MAX_JSON_DEPTH = 100
"""Deepest nesting of lists and dicts in a JSON value written to a file
(metadata, checkpoint entries): far beyond any record the library writes,
and far from the recursion limits of Python's JSON encoder and decoder, so
what is written always reads back."""


def _json_depth_exceeds(value: Any, limit: int) -> bool:
    """``value`` nests lists, tuples and dicts more than ``limit`` levels deep (walked without recursion;
    each container once, so a cycle ends the walk: ``json.dumps`` names it)."""
    stack, seen = [(value, 1)], set()
    while stack:
        v, depth = stack.pop()
        if id(v) in seen:
            continue
        seen.add(id(v))
        if isinstance(v, dict):
            children = v.values()
        elif isinstance(v, list | tuple):
            children = v
        else:
            continue
        if depth > limit:
            return True
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list | tuple))
    return False


def json_normalize(value: Any, what: str) -> Any:
    """Return ``value`` as it reads back from JSON (tuples become lists...).

    Args:
      value: a JSON-able value (str, int, float, bool, None, lists, str-keyed
        dicts), finite floats only.
      what: what the value is, for the error message.

    Returns:
      ``json.loads(json.dumps(value))``.

    Raises:
      InvalidParameterError: the value is not JSON-able, holds NaN/inf, or
        nests lists and dicts more than :data:`MAX_JSON_DEPTH` levels deep.
    """
    if _json_depth_exceeds(value, MAX_JSON_DEPTH):
        raise InvalidParameterError(
            f"{what} nests lists or dicts more than {MAX_JSON_DEPTH} levels deep (MAX_JSON_DEPTH): "
            "not a record a file should hold"
        )
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except RecursionError:  # a self-referencing container, or a stack already deep
        raise InvalidParameterError(f"{what} is nested too deeply to be written as JSON") from None
    except (TypeError, ValueError) as e:
        raise InvalidParameterError(
            f"{what} must be JSON-serialisable (str, int, finite float, bool, None, lists, str-keyed dicts): {e}"
        ) from None


def as_float_array(x: Any, shape: tuple[int | None, ...], what: str) -> np.ndarray:
    """Convert to a finite float64 array of a given shape.

    Args:
      x: array-like.
      shape: expected shape; ``None`` entries match any size.
      what: name of the argument, for error messages.

    Returns:
      A new C-contiguous float64 array.

    Raises:
      ShapeError: wrong number of dimensions or sizes.
      InvalidParameterError: not numeric, or holds NaN/inf.
    """
    try:
        a = np.array(x, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as e:
        raise InvalidParameterError(f"{what} must be numeric: {e}") from None
    ok = a.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, a.shape))
    if not ok:
        want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise ShapeError(f"{what} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidParameterError(f"{what} holds NaN or infinite values")
    return a  # np.array(copy=True) is C-contiguous (and keeps 0-d as 0-d)


def check_postures(q: np.ndarray, what: str) -> np.ndarray:
    """Return ``q`` after checking every coordinate is within :data:`POSTURE_BOUND`.

    Raises:
      InvalidParameterError: a coordinate beyond +-POSTURE_BOUND (NaN too).
    """
    bad = ~(np.abs(q) <= POSTURE_BOUND)
    if np.any(bad):
        worst = float(np.max(np.abs(np.where(np.isnan(q), np.inf, q))))
        raise InvalidParameterError(
            f"{what} holds a coordinate of magnitude {worst:.3g}, beyond the "
            f"posture bound {POSTURE_BOUND:g} (rad or m): not a posture"
        )
    return q


def check_max_length(max_length: Any) -> float:
    """Return ``max_length`` as a float (``inf`` for None), checking it is > 0."""
    if max_length is None:
        return math.inf
    v = float(max_length)
    if not v > 0:
        raise InvalidParameterError(f"max_length must be > 0, got {max_length!r}")
    return v


def check_edge_result(result: Any, n_edges: int, who: str) -> np.ndarray:
    """Validate what an edge checker returned.

    Args:
      result: the checker's answer, array-like of bool or int, shape (E,).
      n_edges: E, the number of segments asked about.
      who: the checker's role, for error messages.

    Returns:
      A bool array of shape (E,).

    Raises:
      ShapeError: wrong shape.
      InvalidParameterError: not booleans.
    """
    ok = np.asarray(result)
    if ok.shape != (n_edges,):
        raise ShapeError(f"{who} must return a bool array of shape ({n_edges},), got {ok.shape}")
    if ok.dtype != np.bool_ and not np.issubdtype(ok.dtype, np.integer):
        raise InvalidParameterError(f"{who} must return booleans, got dtype {ok.dtype}")
    return ok.astype(bool)


def check_name(name: Any, what: str) -> str:
    """Return ``name``, checking it is a non-empty str (a motor or map name)."""
    if not isinstance(name, str) or not name:
        raise InvalidParameterError(f"{what} must be a non-empty str, got {name!r}")
    return name


def is_finite_number(x: Any) -> bool:
    """``x`` is a finite real number (not a bool)."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)


def _finite_numbers(x: Any, size: int) -> bool:
    return isinstance(x, list) and len(x) == size and all(map(is_finite_number, x))


def check_map_description(desc: Any, what: str, motor_names: Sequence[str]) -> dict[str, Any]:
    """Check a map description (as JSON reads it) against the format's rules.

    Required: ``task`` and ``cost`` (dicts), ``spacing`` (None or a finite
    number >= 0), ``task_dim`` (an int in 1..:data:`MAX_TASK_DIM`). Checked
    when present, because the library reads them: ``task.lower`` and
    ``task.upper`` (task_dim finite numbers each, lower <= upper),
    ``task.labels`` (task_dim str); for a position task (``task.kind ==
    "position"``) ``task.frame`` (str), ``task.relative_to`` (str or None),
    ``task.mask`` (three 0/1 numbers, task_dim of them 1); ``scene`` and
    ``description`` (str); ``free_motors`` (distinct motor names);
    ``rest`` (one finite number per motor). Other entries are free JSON.

    Args:
      desc: the description.
      what: what it is, for the messages (e.g. ``"map 'reach'"``).
      motor_names: the roadmap's motors.

    Returns:
      ``desc``.

    Raises:
      InvalidParameterError: naming the field and what was expected.
    """

    def need(ok: bool, field: str, expected: str, value: Any = None) -> None:
        if not ok:
            got = "" if value is None else f", got {short_repr(value)}"
            raise InvalidParameterError(f"{what}: {field} must be {expected}{got}")

    need(isinstance(desc, dict), "the description", "a dict", desc)
    for key in ("task", "cost", "spacing", "task_dim"):
        need(key in desc, key, "present (a map description needs task, cost, spacing, task_dim)")
    m = desc["task_dim"]
    int_dim = isinstance(m, int) and not isinstance(m, bool)
    need(int_dim and 1 <= m <= MAX_TASK_DIM, "task_dim", f"an int in 1..{MAX_TASK_DIM}", m)
    sp = desc["spacing"]
    need(sp is None or (is_finite_number(sp) and sp >= 0), "spacing", "None or a finite number >= 0", sp)
    task = desc["task"]
    need(isinstance(task, dict), "task", "a dict", task)
    need(isinstance(desc["cost"], dict), "cost", "a dict", desc["cost"])
    for key in ("lower", "upper"):
        if key in task:
            need(_finite_numbers(task[key], m), f"task.{key}", f"a list of {m} finite numbers", task[key])
    if "lower" in task and "upper" in task:
        ordered = all(a <= b for a, b in zip(task["lower"], task["upper"]))
        need(ordered, "task.lower", "<= task.upper on every axis", task["lower"])
    if "labels" in task:
        labels = task["labels"]
        ok = isinstance(labels, list) and len(labels) == m and all(isinstance(x, str) for x in labels)
        need(ok, "task.labels", f"a list of {m} str", labels)
    if task.get("kind") == "position":
        need(isinstance(task.get("frame"), str), "task.frame", "a str (position task)", task.get("frame"))
        rel = task.get("relative_to")
        need(rel is None or isinstance(rel, str), "task.relative_to", "None or a str", rel)
        if "mask" in task:
            mask = task["mask"]
            ok = _finite_numbers(mask, 3) and all(v in (0, 1) for v in mask) and sum(mask) == m
            need(ok, "task.mask", f"three 0/1 numbers with {m} ones (task_dim)", mask)
    for key in ("scene", "description"):
        if key in desc:
            need(isinstance(desc[key], str), key, "a str", desc[key])
    if "free_motors" in desc:
        free = desc["free_motors"]
        ok = isinstance(free, list) and all(isinstance(x, str) and x in motor_names for x in free)
        need(ok and len(set(free)) == len(free), "free_motors", "a list of distinct motor names", free)
    if "rest" in desc:
        n = len(motor_names)
        need(_finite_numbers(desc["rest"], n), "rest", f"a list of {n} finite numbers (one per motor)", desc["rest"])
    return desc


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (for error messages)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _motor_diff(a: Sequence[str], b: Sequence[str]) -> str:
    if len(a) != len(b):
        return f"{len(a)} motors against {len(b)}"
    diffs = [f"#{i}: {x!r} vs {y!r}" for i, (x, y) in enumerate(zip(a, b)) if x != y]
    more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
    return "motor names differ at " + ", ".join(diffs[:3]) + more


def check_model(
    meta: RoadmapMeta,
    *,
    model_name: str | None = None,
    model_hash: str | None = None,
    motor_names: Sequence[str] | None = None,
    context: str = "the roadmap",
) -> None:
    """Raise ModelMismatchError unless ``meta`` matches the given model.

    Only the given fields are compared; the hash and motor names are
    authoritative, the model name only appears in the message.

    Args:
      meta: the roadmap's metadata.
      model_name: name of the model it is used with (for the message).
      model_hash: that model's hash, compared exactly.
      motor_names: that model's motors, compared in order.
      context: what is being checked, for the message.

    Raises:
      ModelMismatchError: the hash or motor names differ.
    """
    problems = []
    if model_hash is not None and str(model_hash) != meta.model_hash:
        problems.append(f"hash {meta.model_hash!r} vs {str(model_hash)!r}")
    if motor_names is not None and tuple(motor_names) != meta.motor_names:
        problems.append(_motor_diff(meta.motor_names, tuple(motor_names)))
    if problems:
        other = model_name if model_name is not None else "(unnamed)"
        raise ModelMismatchError(
            f"{context} was built for {meta.describe_model()} but is used with model {other!r}: " + "; ".join(problems)
        )


# --------------------------------------------------------------------------- content rules
class ContentError(Exception):
    """A content rule of a file or state broken; the message names the field.

    Raised by the checks of :mod:`roadmap.state` and :mod:`roadmap.file_format`
    (through :func:`need`), which turn it into a
    :class:`~ngik_jax.RoadmapFileError` on load and an
    :class:`~ngik_jax.InvalidParameterError` on save.
    """


def is_int(x: Any) -> bool:
    """``x`` is a Python int, not a bool."""
    return isinstance(x, int) and not isinstance(x, bool)


def need(ok: bool, field: str, expected: str, value: Any = ...) -> None:
    """Raise :class:`ContentError` ``"{field} must be {expected}, got {value}"`` unless ``ok``."""
    if not ok:
        got = "" if value is ... else f", got {short_repr(value, 80)}"
        raise ContentError(f"{field} must be {expected}{got}")


def exact_keys(d: Any, keys: tuple[str, ...], field: str) -> None:
    """``d`` (a mapping) has exactly ``keys``: a :class:`ContentError` names the first missing or the extra ones."""
    missing = [k for k in keys if k not in d]
    extra = sorted(str(k) for k in d if k not in keys)
    need(not missing, f"{field}.{missing[0] if missing else ''}", "present")
    need(not extra, field, f"a dict of {', '.join(keys)} only", extra)
