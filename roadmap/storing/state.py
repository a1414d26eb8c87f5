"""Roadmap states and their content checks, shared by map loading and checkpoint resume.

A roadmap's *state* is a flat dict of NumPy arrays and JSON metadata
(:func:`roadmap_to_state`); :func:`roadmap_from_state` turns one back into a
:class:`~roadmap.Roadmap`, migrating older schema versions and checking every
rule of the format (``docs/roadmap_format.md``, "Checks on load"), sizes
before anything is allocated. :func:`roadmap.io.save` checks a state before
writing it (so nothing is written that would not load), :func:`roadmap.io.load`
after reading it, and a resumed build (``grow(..., resume=True)``) the one
embedded in its checkpoint, with the rules a map's nodes meet for its model
(:func:`check_nodes`) and the checkpoint's own fields (:func:`check_counter`,
:func:`check_json_record`). Pure NumPy, no file access.
"""

from __future__ import annotations

import collections
import contextlib
import math
import numbers
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from ngik_jax.errors import InvalidParameterError

from ..errors import RoadmapFileError
from .graph import CROSS, SCHEMA_VERSION, Roadmap, RoadmapMeta
from .validate import (
    MAX_COUNT,
    POSTURE_BOUND,
    TASK_BOUND,
    ContentError,
    as_float_array,
    check_map_description,
    check_name,
    exact_keys,
    is_int,
    need,
    short_repr,
)

__all__ = [
    "MIGRATIONS",
    "check_counter",
    "check_json_record",
    "check_nodes",
    "check_roadmap_version",
    "roadmap_from_state",
    "roadmap_from_state_of_version",
    "roadmap_to_state",
]


Migration = Callable[[dict[str, Any]], dict[str, Any]]


MIGRATIONS: dict[int, Migration] = {}
"""Roadmap state migrations: version v -> function turning a state of schema
v into one of schema v + 1. Empty while only schema 1 exists."""


_ROADMAP_KEYS = (
    "meta",
    "postures",
    "tasks",
    "costs",
    "map_ids",
    "successes",
    "trials",
    "edges",
    "edge_lengths",
    "edge_maps",
)


_META_KEYS = ("model_name", "model_hash", "motor_names", "maps", "schema_version", "info")


_LENGTH_RTOL = 1e-9  # stored edge lengths against |q_a - q_b| recomputed


def roadmap_to_state(roadmap: Roadmap) -> dict[str, Any]:
    """The roadmap as a flat dict of arrays and JSON metadata.

    The state is checked against the rules :func:`roadmap_from_state`
    enforces, so it always converts back.

    Args:
      roadmap: the roadmap.

    Returns:
      ``{"meta": dict, "postures": (N, n) f8, "tasks": (sum m_i,) f8 (task
      vectors concatenated in node order), "costs": (N,) f8, "map_ids": (N,)
      i4 (index into meta["maps"]), "successes", "trials": (N,) i8,
      "edges": (E, 2) i8, "edge_lengths": (E,) f8, "edge_maps": (E,) i4
      (map index, -1 for cross edges)}``.

    Raises:
      InvalidParameterError: metadata that is not JSON-able or breaks a rule
        of the format (a description or the info changed in place).
    """
    if not isinstance(roadmap, Roadmap):
        raise InvalidParameterError(f"expected a roadmap.Roadmap, got {type(roadmap).__name__}")
    tasks = [roadmap.task_point(i) for i in range(len(roadmap))]
    state = {
        "meta": roadmap.meta.to_json(),
        "postures": np.array(roadmap.postures),
        "tasks": np.concatenate(tasks) if tasks else np.empty(0, np.float64),
        "costs": np.array(roadmap.costs),
        "map_ids": np.array(roadmap.node_map_ids),
        "successes": roadmap.successes,
        "trials": roadmap.trials,
        "edges": np.array(roadmap.edges),
        "edge_lengths": np.array(roadmap.edge_lengths),
        "edge_maps": roadmap.edge_map_ids,
    }
    try:
        _check_state(state)
    except ContentError as e:
        raise InvalidParameterError(f"the roadmap cannot be saved: {e}") from None
    return state


def roadmap_from_state(state: Mapping[str, Any], *, source: str = "state") -> Roadmap:
    """Inverse of :func:`roadmap_to_state` (migrating older schema versions).

    Every rule of the format is checked (``docs/roadmap_format.md``, "Checks
    on load"), sizes before anything is allocated.

    Args:
      state: what roadmap_to_state returned (possibly read from a file).
      source: where it comes from, for error messages.

    Returns:
      The roadmap.

    Raises:
      RoadmapFileError: missing or unexpected entries, wrong types, shapes
        or values; the message names ``source`` and the field.
    """
    return roadmap_from_state_of_version(state, source, None)


def roadmap_from_state_of_version(state: Any, source: str, header_version: int | None) -> Roadmap:
    """:func:`roadmap_from_state`, also checking ``meta.schema_version`` against a file header's version (None: none)."""
    try:
        with _field("the state"):
            need(isinstance(state, Mapping), "the state", "a dict of entries", state)
            meta = state.get("meta")
            need(isinstance(meta, Mapping), "meta", "a dict", meta)
            version = meta.get("schema_version")
            need(is_int(version), "meta.schema_version", "an int", version)
        if header_version is not None and version != header_version:
            raise ContentError(f"meta.schema_version {version} differs from the header's version {header_version}")
        with _field("the migration"):
            state = _migrate(dict(state), version, source)
        meta, arrays = _check_state(state)
        with _field("building the roadmap"):
            return _build(meta, arrays)
    except ContentError as e:
        raise RoadmapFileError(f"{source}: invalid roadmap content: {e}") from None


def check_roadmap_version(v: int, where: str) -> None:
    if v == SCHEMA_VERSION or v in _migration_sources():
        return
    versions = sorted({SCHEMA_VERSION, *_migration_sources()})
    supported = ", ".join(str(s) for s in versions)
    why = "it was written by a newer ngik-jax" if v > SCHEMA_VERSION else "no migration from it exists"
    raise RoadmapFileError(
        f"{where}: roadmap schema version {v} is not supported ({why}); this "
        f"version of ngik-jax reads schema version(s) {supported}"
    )


def _migration_sources() -> set[int]:
    """Versions from which a chain of migrations reaches SCHEMA_VERSION."""
    out, v = set(), SCHEMA_VERSION - 1
    while v in MIGRATIONS:
        out.add(v)
        v -= 1
    return out


def _migrate(state: dict[str, Any], version: int, where: str) -> dict[str, Any]:
    check_roadmap_version(version, where)
    while version < SCHEMA_VERSION:
        state = MIGRATIONS[version](dict(state))
        version += 1
        state["meta"] = {**state["meta"], "schema_version": version}
    return state


@contextlib.contextmanager
def _field(name: str) -> Iterator[None]:
    """Turn anything a crafted state trips on into an ContentError naming the step."""
    try:
        yield
    except (ContentError, RoadmapFileError):
        raise
    except Exception as e:  # noqa: BLE001 - crafted content may raise anything
        raise ContentError(f"{name}: unreadable ({type(e).__name__}: {e})") from None


def _check_state(s: Mapping[str, Any]) -> tuple[RoadmapMeta, dict[str, np.ndarray]]:
    """Every content rule of a roadmap state; returns the metadata and arrays.

    Order: entries, metadata, array dtypes and ranks, sizes (all from the
    arrays' shapes, so bounded by the bytes really there), then values.
    """
    with _field("the state"):
        need(isinstance(s, Mapping), "the state", "a dict of entries", s)
        missing = [k for k in _ROADMAP_KEYS if k not in s]
        extra = sorted(str(k) for k in s if k not in _ROADMAP_KEYS)
        if missing:
            raise ContentError(f"missing entr{'y' if len(missing) == 1 else 'ies'} {', '.join(map(repr, missing))}")
        if extra:
            raise ContentError(f"unexpected entr{'y' if len(extra) == 1 else 'ies'} {', '.join(map(repr, extra))}")
    with _field("meta"):
        meta = _check_meta(s["meta"])
    with _field("the arrays"):
        a = _check_arrays(s, meta)
    return meta, a


def _check_meta(d: Any) -> RoadmapMeta:
    need(isinstance(d, Mapping), "meta", "a dict", d)
    exact_keys(d, _META_KEYS, "meta")
    for key in ("model_name", "model_hash"):
        need(isinstance(d[key], str), f"meta.{key}", "a str", d[key])
    motors = d["motor_names"]
    ok = isinstance(motors, list) and motors and all(isinstance(m, str) and m for m in motors)
    need(bool(ok), "meta.motor_names", "a non-empty list of non-empty str", motors)
    dup = sorted(m for m, c in collections.Counter(motors).items() if c > 1)
    need(not dup, "meta.motor_names", "distinct names", dup)
    need(
        d["schema_version"] == SCHEMA_VERSION and is_int(d["schema_version"]),
        "meta.schema_version",
        f"{SCHEMA_VERSION}",
        d["schema_version"],
    )
    need(isinstance(d["info"], dict), "meta.info", "a dict", d["info"])
    maps = d["maps"]
    need(isinstance(maps, list), "meta.maps", "a list of [name, description] pairs", maps)
    out: dict[str, dict[str, Any]] = {}
    for i, pair in enumerate(maps):
        field = f"meta.maps[{i}]"
        need(isinstance(pair, list) and len(pair) == 2, field, "a [name, description] pair", pair)
        name, desc = pair
        need(
            isinstance(name, str) and bool(name) and name != CROSS,
            f"{field} name",
            f"a non-empty str other than {CROSS!r}",
            name,
        )
        need(name not in out, f"{field} name", "unique", name)
        try:
            out[name] = check_map_description(desc, f"{field} ({name!r})", motors)
        except InvalidParameterError as e:
            raise ContentError(str(e)) from None
    return RoadmapMeta(
        model_name=d["model_name"],
        model_hash=d["model_hash"],
        motor_names=tuple(motors),
        maps=out,
        schema_version=SCHEMA_VERSION,
        info=d["info"],
    )


_ARRAYS = {  # key: (dtype, rank)
    "postures": (np.float64, 2),
    "tasks": (np.float64, 1),
    "costs": (np.float64, 1),
    "map_ids": (np.int32, 1),
    "successes": (np.int64, 1),
    "trials": (np.int64, 1),
    "edges": (np.int64, 2),
    "edge_lengths": (np.float64, 1),
    "edge_maps": (np.int32, 1),
}


def _check_arrays(s: Mapping[str, Any], meta: RoadmapMeta) -> dict[str, np.ndarray]:
    a = {}
    for key, (dtype, ndim) in _ARRAYS.items():
        v = s[key]
        ok = isinstance(v, np.ndarray) and v.dtype == np.dtype(dtype) and v.ndim == ndim
        got = f"{v.dtype} array of shape {v.shape}" if isinstance(v, np.ndarray) else type(v).__name__
        if not ok:
            raise ContentError(f"{key} must be a {np.dtype(dtype)} array of rank {ndim}, got a {got}")
        a[key] = v
    n_nodes, n_dof, n_maps = a["postures"].shape[0], len(meta.motor_names), len(meta.maps)
    _shape(a, "postures", (n_nodes, n_dof), "(nodes, motors)")
    for key in ("map_ids", "costs", "successes", "trials"):
        _shape(a, key, (n_nodes,), "(nodes,) like postures")
    n_edges = a["edges"].shape[0]
    _shape(a, "edges", (n_edges, 2), "(edges, 2)")
    for key in ("edge_lengths", "edge_maps"):
        _shape(a, key, (n_edges,), "(edges,) like edges")
    mid = a["map_ids"]
    _first_bad(a, "map_ids", (mid < 0) | (mid >= n_maps), f"an index into meta.maps (0..{n_maps - 1})")
    dims = np.array([d["task_dim"] for d in meta.maps.values()], np.int64)  # each <= MAX_TASK_DIM
    want = int(dims[mid].sum()) if n_nodes else 0
    _shape(a, "tasks", (want,), "(sum of the nodes' task_dim,)")
    for key in ("postures", "tasks", "costs"):
        _first_bad(a, key, ~np.isfinite(a[key]), "finite")
    _first_bad(a, "postures", np.abs(a["postures"]) > POSTURE_BOUND, f"within +-{POSTURE_BOUND:g} (the posture bound)")
    _first_bad(a, "tasks", np.abs(a["tasks"]) > TASK_BOUND, f"within +-{TASK_BOUND:g} (the task bound)")
    _first_bad(a, "successes", a["successes"] < 0, ">= 0")
    _first_bad(a, "trials", a["trials"] < a["successes"], ">= successes")
    _first_bad(a, "trials", a["trials"] > MAX_COUNT, "<= 2**53 (MAX_COUNT)")
    _check_edges(a, n_nodes)
    return a


def _check_edges(a: dict[str, np.ndarray], n_nodes: int) -> None:
    e = a["edges"]
    _first_bad(a, "edges", np.any((e < 0) | (e >= n_nodes), axis=1), f"node ids (0..{n_nodes - 1})")
    _first_bad(a, "edges", e[:, 0] == e[:, 1], "two different nodes (no self-loop)")
    pairs = np.sort(e, axis=1)
    _, first, counts = np.unique(pairs, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        seen = np.zeros(len(e), bool)
        seen[first] = True
        i = int(np.argmin(seen))
        raise ContentError(f"edges[{i}] = {e[i].tolist()} is a duplicate edge")
    L = a["edge_lengths"]
    _first_bad(a, "edge_lengths", ~np.isfinite(L) | (L < 0), "finite and >= 0")
    P, true = a["postures"], np.empty(len(e))
    step = max(1, 2**20 // max(P.shape[1], 1))  # chunks of 8 MB, whatever the edge count
    for i in range(0, len(e), step):
        true[i : i + step] = np.linalg.norm(P[e[i : i + step, 0]] - P[e[i : i + step, 1]], axis=1)
    _first_bad(
        a,
        "edge_lengths",
        np.abs(L - true) > _LENGTH_RTOL * true + 1e-300,
        "the joint-space distance of the edge's postures",
    )
    mid = a["map_ids"]
    labels = np.where(mid[e[:, 0]] == mid[e[:, 1]], mid[e[:, 0]], -1).astype(np.int32)
    _first_bad(a, "edge_maps", a["edge_maps"] != labels, "the map index of both ends' map, or -1 between maps")


def _build(meta: RoadmapMeta, a: dict[str, np.ndarray]) -> Roadmap:
    names = list(meta.maps)
    dims = np.array([d["task_dim"] for d in meta.maps.values()], np.int64)
    mid = a["map_ids"]
    offsets = np.concatenate([[0], np.cumsum(dims[mid])]) if len(mid) else np.zeros(1, np.int64)
    return Roadmap.from_checked(
        meta,
        postures=a["postures"],
        tasks=[a["tasks"][offsets[i] : offsets[i + 1]] for i in range(len(mid))],
        costs=a["costs"],
        maps=[names[i] for i in mid],
        successes=a["successes"],
        trials=a["trials"],
        edges=a["edges"],
        edge_lengths=a["edge_lengths"],
    )


def _shape(a: dict[str, np.ndarray], key: str, shape: tuple[int, ...], what: str) -> None:
    if a[key].shape != shape:
        raise ContentError(f"{key} must have shape {what} = {shape}, got {a[key].shape}")


def _first_bad(a: dict[str, np.ndarray], key: str, bad: np.ndarray, expected: str) -> None:
    if bad.size and np.any(bad):
        i = np.unravel_index(int(np.argmax(bad)), bad.shape)
        index = ", ".join(str(int(j)) for j in i)
        value = a[key][i[0]] if a[key].ndim == 2 and bad.ndim == 1 else a[key][i]
        value = value.tolist() if isinstance(value, (np.ndarray, np.generic)) else value
        raise ContentError(f"{key}[{index}] = {_short(value)} must be {expected}")


def check_nodes(
    roadmap: Roadmap,
    *,
    lower: Any = None,
    upper: Any = None,
    in_box: bool | Any = False,
    where: str = "the roadmap",
    error: type[Exception] = RoadmapFileError,
) -> Roadmap:
    """The rules a roadmap's nodes meet for the model and the maps they are used with.

    :func:`load` applies them when given limits (``lower``/``upper``) or
    ``in_box``; a resumed build (``grow(..., resume=True)``) applies them to
    its checkpoint with the robot's limits and its map's box, so a checkpoint
    cannot carry what a map file loaded for the same model would refuse.

    Args:
      roadmap: the roadmap (the format's own rules already hold: it was
        loaded or built).
      lower, upper: (n_motors,) the motor limits, or None: not checked.
        Every posture coordinate must lie within them (exactly: the solver
        rounds its float32 limits inwards, so its postures never leave them).
      in_box: True (every map) or a collection of map names: each node of
        those maps whose description has ``task.lower`` and ``task.upper``
        must have its task vector inside that box (as the grower accepts
        nodes); False: not checked.
      where: what is checked, for the message (e.g. the file).
      error: the exception to raise (:class:`~ngik_jax.RoadmapFileError` for a
        file, :class:`~ngik_jax.InvalidParameterError` for an argument).

    Returns:
      ``roadmap``.

    Raises:
      error: naming ``where``, the node, the motor or map and the bound.
      InvalidParameterError, ShapeError: limits of the wrong size or type.
      UnknownNameError: ``in_box`` names no map of the roadmap.
    """
    if not isinstance(roadmap, Roadmap):
        raise InvalidParameterError(f"expected a roadmap.Roadmap, got {type(roadmap).__name__}")
    motors = roadmap.meta.motor_names
    if (lower is None) != (upper is None):
        raise InvalidParameterError("give both lower and upper motor limits, or neither")
    if lower is not None:
        lo = as_float_array(lower, (len(motors),), "lower (motor limits)")
        hi = as_float_array(upper, (len(motors),), "upper (motor limits)")
        P = roadmap.postures
        bad = (P < lo) | (P > hi)
        if bad.size and bad.any():
            i, j = (int(k) for k in np.unravel_index(int(np.argmax(bad)), bad.shape))
            raise error(
                f"{where}: invalid roadmap content: postures[{i}, {j}] = {P[i, j]:.6g} (node {i}, motor "
                f"{motors[j]!r}) must be within the motor limits [{lo[j]:.6g}, {hi[j]:.6g}]"
            )
    if in_box is True:
        names = list(roadmap.map_names)
    elif in_box is False or in_box is None:
        names = []
    elif isinstance(in_box, str):
        names = [in_box]
    else:
        names = [check_name(n, "in_box map name") for n in in_box]
    for name in names:
        roadmap.task_dim(name)  # an unknown map: UnknownNameError listing the maps
        task = roadmap.meta.maps[name].get("task")
        if not isinstance(task, Mapping) or "lower" not in task or "upper" not in task:
            continue
        lo, hi = np.asarray(task["lower"], np.float64), np.asarray(task["upper"], np.float64)
        T = roadmap.tasks[name]
        bad = np.any((T < lo) | (T > hi), axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            node = int(roadmap.nodes_in_map(name)[k])
            raise error(
                f"{where}: invalid roadmap content: the task vector {_short(T[k].tolist())} of node {node} "
                f"(map {name!r}) must be inside the map's box task.lower {_short(lo.tolist())} .. "
                f"task.upper {_short(hi.tolist())}"
            )
    return roadmap


def check_counter(value: Any, what: str, where: str, *, limit: int = 2**31 - 1) -> int:
    """A checkpoint's counter (round, idle count...) as an int in ``0..limit``.

    Args:
      value: what the checkpoint holds.
      what: the counter's name, for the message.
      where: the file, for the message.
      limit: largest valid value (default: int32, what a PRNG fold-in takes).

    Returns:
      ``value`` as an int.

    Raises:
      RoadmapFileError: not an int (bools refused) in range.
    """
    if isinstance(value, np.integer):
        value = int(value)
    if not (is_int(value) and 0 <= value <= limit):
        raise RoadmapFileError(f"{where} has an invalid {what}: an int in 0..{limit} is expected, got {_short(value)}")
    return value


def check_json_record(value: Any, template: Mapping[str, Any], what: str, where: str) -> dict[str, Any]:
    """Check a JSON record of a checkpoint against a template of defaults.

    Each template entry gives the expected type by its default: an int ->
    an int in ``0..2**63 - 1``; a float -> a finite number >= 0; a str -> a
    str; a one-element list ``[row]`` -> a list of records, each checked
    against ``row`` with every entry of ``row`` required (a row's other
    entries are kept as they are). Entries of the record itself that the
    template does not know are dropped (a newer writer's fields); entries it
    lacks keep the template's default.

    Args:
      value: the record read back.
      template: entry -> default.
      what: the record's name, for the messages.
      where: the file, for the messages.

    Returns:
      The record with the template's entries only.

    Raises:
      RoadmapFileError: naming the file and the entry that is wrong.
    """
    try:
        return _record(value, template, what, required=False)
    except ContentError as e:
        raise RoadmapFileError(f"{where} has invalid {what}: {e}") from None


def _record(value: Any, template: Mapping[str, Any], field: str, *, required: bool) -> dict[str, Any]:
    need(isinstance(value, dict), field, "a dict", value)
    out = {k: v for k, v in value.items() if k not in template} if required else {}
    for key, default in template.items():
        if key not in value:
            need(not required, f"{field}.{key}", "present")
            out[key] = default
            continue
        v, name = value[key], f"{field}.{key}"
        if isinstance(default, bool):
            need(isinstance(v, bool), name, "a bool", v)
        elif isinstance(default, int):
            need(is_int(v) and 0 <= v < 2**63, name, "an int >= 0", v)
        elif isinstance(default, float):
            ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v) and v >= 0
            need(ok, name, "a finite number >= 0", v)
            v = float(v)
        elif isinstance(default, str):
            need(isinstance(v, str), name, "a str", v)
        elif isinstance(default, list) and len(default) == 1 and isinstance(default[0], Mapping):
            need(isinstance(v, list), name, "a list", v)
            v = [_record(row, default[0], f"{name}[{i}]", required=True) for i, row in enumerate(v)]
        else:
            raise TypeError(f"template entry {key!r}: unsupported default {default!r}")
        out[key] = v
    return out


def _short(value: Any) -> str:
    return short_repr(value, 80)
