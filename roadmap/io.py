"""Roadmap and checkpoint files: atomic, checksummed, pickle-free, validated, locked.

A file is a fixed 72-byte prefix, a UTF-8 JSON document and a payload of
concatenated ``.npy`` arrays (``numpy.lib.format``, never pickled)::

    magic        16 bytes  b"\\x89NGIK-ROADMAP\\r\\n\\x1a" (roadmap) or
                           b"\\x89NGIK-CHECKPT\\r\\n\\x1a" (checkpoint)
    version      uint32 LE  roadmap schema version / checkpoint format version
    flags        uint32 LE  0 (reserved)
    json_len     uint64 LE
    payload_len  uint64 LE
    sha256       32 bytes   over the 40 header bytes above + JSON + payload
    JSON         json_len bytes
    payload      payload_len bytes

The full description is ``docs/roadmap_format.md``. Both kinds of file share
one writer (:func:`_write_state`: state dict -> JSON + arrays -> locked atomic
write) and one reader (:func:`_read_state`), so a checkpoint gets the same
atomicity and integrity checks as a roadmap. A roadmap's content is checked
against every rule of the format (:func:`_check_state`) both when it is
turned into a state (so nothing is written that would not load) and when it
is read back (so nothing loads that the library could trip on later).
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import hashlib
import io
import json
import math
import numbers
import os
import re
import secrets
import socket
import stat
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ngik_jax.errors import InvalidParameterError, RoadmapFileError

from .graph import CROSS, SCHEMA_VERSION, Roadmap, RoadmapMeta
from .validate import (
    MAX_COUNT,
    POSTURE_BOUND,
    TASK_BOUND,
    as_float_array,
    check_map_description,
    check_model,
    check_name,
    json_normalize,
)

try:
    import fcntl
except ImportError:  # not POSIX: writes are atomic but not locked
    fcntl = None

__all__ = [
    "CHECKPOINT_VERSION",
    "check_counter",
    "check_json_record",
    "check_nodes",
    "check_path",
    "load",
    "load_checkpoint",
    "output_lock",
    "roadmap_from_state",
    "roadmap_to_state",
    "save",
    "save_checkpoint",
]

CHECKPOINT_VERSION = 1
"""Format version of checkpoint files."""

ROADMAP_MAGIC = b"\x89NGIK-ROADMAP\r\n\x1a"
CHECKPOINT_MAGIC = b"\x89NGIK-CHECKPT\r\n\x1a"
_HEADER = struct.Struct("<16sIIQQ")
_DIGEST = 32
_PREFIX = _HEADER.size + _DIGEST
_READ_BLOCK = 1 << 24  # files are read in blocks: memory follows the bytes really there

_KINDS = {ROADMAP_MAGIC: "roadmap", CHECKPOINT_MAGIC: "checkpoint"}
_FOREIGN = {
    b"\x89PNG": "a PNG image",
    b"PK\x03\x04": "a zip archive (a plain .npz?)",
    b"\x93NUMPY": "a plain .npy array",
    b"\x80": "a Python pickle",
    b"\x1f\x8b": "a gzip file",
    b"{": "a JSON/text file",
}

Migration = Callable[[dict[str, Any]], dict[str, Any]]
_MIGRATIONS: dict[int, Migration] = {}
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


class _Invalid(Exception):
    """A content rule broken; the message names the field. Becomes a
    RoadmapFileError on load and an InvalidParameterError on save."""


# --------------------------------------------------------------------------- #
# Public API.
# --------------------------------------------------------------------------- #


def save(roadmap: Roadmap, path: str | os.PathLike[str]) -> Path:
    """Write a roadmap to a file, atomically (suggested suffix ``.trm``).

    The content is checked against the format's rules first (what is written
    always loads). The file is written under the output's advisory lock (see
    :func:`output_lock`) to a temporary file in the same folder, flushed,
    fsynced, renamed over ``path`` and the folder fsynced: a crash leaves
    either the old file or the new one, never a mix. Temporary files left by
    a save of the same file that was killed are removed.

    Args:
      roadmap: the roadmap. Node attributes ``q t cost map successes trials``
        and edge attributes ``length map`` are saved (bit-exact), plus the
        metadata; other attributes set directly on the graph are not.
      path: destination file.

    Returns:
      The :class:`~pathlib.Path` of the written file (``Path(path)``).

    Raises:
      InvalidParameterError: ``path`` is no file name (see :func:`check_path`),
        metadata not JSON-able, or content that breaks the format's rules
        (e.g. a map description changed in place).
      RoadmapFileError: the file cannot be written, or another process is
        writing it (the message names that process).
    """
    path = check_path(path, "roadmap.io.save")
    return _write_state(path, ROADMAP_MAGIC, SCHEMA_VERSION, roadmap_to_state(roadmap))


def load(
    path: str | os.PathLike[str],
    *,
    model_hash: str | None = None,
    motor_names: Any = None,
    model_name: str | None = None,
    lower: Any = None,
    upper: Any = None,
    in_box: bool | Any = False,
) -> Roadmap:
    """Read a roadmap written by :func:`save`.

    Args:
      path: the file.
      model_hash: if given, the hash of the model the roadmap will be used
        with; it must equal the one it was built for.
      motor_names: if given, the motors of that model, in order.
      model_name: name of that model, used in the mismatch message.
      lower, upper: if given, that model's motor limits: every node's
        posture must lie within them (see :func:`check_nodes`).
      in_box: True, or names of maps: the nodes of those maps (True: every
        map) must have their task vectors inside the map's box
        (``task.lower``/``task.upper`` of its description, where it has one).

    Returns:
      The roadmap (older schema versions are migrated).

    Raises:
      InvalidParameterError: ``path`` is no file name (see :func:`check_path`).
      RoadmapFileError: unreadable, truncated, corrupt or foreign file, a
        schema version with no migration, or content that breaks a rule of
        the format (``docs/roadmap_format.md``); the message names the file
        and the check or field that failed; with ``lower``/``upper`` or
        ``in_box``, a posture beyond the limits or a task vector outside its
        map's box.
      ModelMismatchError: the roadmap is for another model.
      UnknownNameError: ``in_box`` names no map of the roadmap.
    """
    path = check_path(path, "roadmap.io.load")
    version, state = _read_state(path, ROADMAP_MAGIC, _check_roadmap_version)
    rm = _roadmap_from_state(state, f"roadmap file {path!r}", version)
    check_model(
        rm.meta,
        model_name=model_name,
        model_hash=model_hash,
        motor_names=None if motor_names is None else tuple(motor_names),
        context=f"roadmap file {path!r}",
    )
    check_nodes(rm, lower=lower, upper=upper, in_box=in_box, where=f"roadmap file {path!r}")
    return rm


def save_checkpoint(path: str | os.PathLike[str], state: Mapping[str, Any]) -> Path:
    """Write a resumable-build checkpoint, atomically and checksummed.

    Written as :func:`save` writes (advisory lock, temporary file, rename).

    Args:
      path: destination file.
      state: str keys -> NumPy arrays / NumPy scalars (saved bit-exact with
        their dtype; object arrays refused) or JSON-able values. A roadmap
        can be embedded with ``{f"roadmap.{k}": v for k, v in
        roadmap_to_state(rm).items()}``.

    Returns:
      The :class:`~pathlib.Path` of the written file (``Path(path)``).

    Raises:
      InvalidParameterError: ``path`` is no file name (see :func:`check_path`),
        non-str key, object array, non-JSON-able value (or one nested more
        than :data:`~roadmap.validate.MAX_JSON_DEPTH` levels deep).
      RoadmapFileError: the file cannot be written, or another process is
        writing it.
    """
    path = check_path(path, "roadmap.io.save_checkpoint")
    return _write_state(path, CHECKPOINT_MAGIC, CHECKPOINT_VERSION, state)


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Only the container is checked here (integrity, entries, arrays); what the
    entries mean is the writer's to check (the grower's with
    :func:`check_counter`, :func:`check_json_record` and
    :func:`roadmap_from_state`).

    Args:
      path: the file.

    Returns:
      The state dict: arrays as ``np.ndarray``, NumPy scalars as NumPy
      scalars, the rest as read back from JSON (tuples become lists).

    Raises:
      InvalidParameterError: ``path`` is no file name (see :func:`check_path`).
      RoadmapFileError: unreadable, truncated, corrupt, foreign file or
        another checkpoint format version.
    """

    def check(v: int, where: str) -> None:
        if v != CHECKPOINT_VERSION:
            raise RoadmapFileError(
                f"{where}: checkpoint format version {v} is not supported; this "
                f"version of ngik-jax reads version {CHECKPOINT_VERSION}"
            )

    path = check_path(path, "roadmap.io.load_checkpoint")
    return _read_state(path, CHECKPOINT_MAGIC, check)[1]


def check_path(path: Any, func: str, name: str = "path") -> str:
    """``path`` as a ``str`` file name, or an :class:`InvalidParameterError` naming ``func``'s argument.

    A file name is a ``str`` or an ``os.PathLike`` giving one (bytes are
    refused: messages and side files need text), without a NUL byte (which
    no operating system accepts in a name).

    Args:
      path: the argument.
      func: the function it was given to, for the message (e.g. ``"roadmap.io.load"``).
      name: the argument's name, for the message.

    Returns:
      ``os.fspath(path)``.

    Raises:
      InvalidParameterError: None, a number, bytes, another object, or a NUL byte.
    """
    text = None
    if isinstance(path, str | os.PathLike):
        with contextlib.suppress(TypeError):
            text = os.fspath(path)
    if not isinstance(text, str):
        raise InvalidParameterError(
            f"{func}: {name} must be a file name (a str or os.PathLike), got {_short(path)} ({type(path).__name__})"
        )
    if "\0" in text:
        raise InvalidParameterError(f"{func}: {name} {text!r} holds a NUL byte: no file can have that name")
    return text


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


# --------------------------------------------------------------------------- #
# Roadmap <-> state dict.
# --------------------------------------------------------------------------- #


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
    except _Invalid as e:
        raise InvalidParameterError(f"the roadmap cannot be saved: {e}") from None
    return state


def _check_roadmap_version(v: int, where: str) -> None:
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
    while v in _MIGRATIONS:
        out.add(v)
        v -= 1
    return out


def _migrate(state: dict[str, Any], version: int, where: str) -> dict[str, Any]:
    _check_roadmap_version(version, where)
    while version < SCHEMA_VERSION:
        state = _MIGRATIONS[version](dict(state))
        version += 1
        state["meta"] = {**state["meta"], "schema_version": version}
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
    return _roadmap_from_state(state, source, None)


def _roadmap_from_state(state: Any, source: str, header_version: int | None) -> Roadmap:
    try:
        with _field("the state"):
            _need(isinstance(state, Mapping), "the state", "a dict of entries", state)
            meta = state.get("meta")
            _need(isinstance(meta, Mapping), "meta", "a dict", meta)
            version = meta.get("schema_version")
            _need(_is_int(version), "meta.schema_version", "an int", version)
        if header_version is not None and version != header_version:
            raise _Invalid(f"meta.schema_version {version} differs from the header's version {header_version}")
        with _field("the migration"):
            state = _migrate(dict(state), version, source)
        meta, arrays = _check_state(state)
        with _field("building the roadmap"):
            return _build(meta, arrays)
    except _Invalid as e:
        raise RoadmapFileError(f"{source}: invalid roadmap content: {e}") from None


@contextlib.contextmanager
def _field(name: str) -> Iterator[None]:
    """Turn anything a crafted state trips on into an _Invalid naming the step."""
    try:
        yield
    except (_Invalid, RoadmapFileError):
        raise
    except Exception as e:  # noqa: BLE001 - crafted content may raise anything
        raise _Invalid(f"{name}: unreadable ({type(e).__name__}: {e})") from None


def _check_state(s: Mapping[str, Any]) -> tuple[RoadmapMeta, dict[str, np.ndarray]]:
    """Every content rule of a roadmap state; returns the metadata and arrays.

    Order: entries, metadata, array dtypes and ranks, sizes (all from the
    arrays' shapes, so bounded by the bytes really there), then values.
    """
    with _field("the state"):
        _need(isinstance(s, Mapping), "the state", "a dict of entries", s)
        missing = [k for k in _ROADMAP_KEYS if k not in s]
        extra = sorted(str(k) for k in s if k not in _ROADMAP_KEYS)
        if missing:
            raise _Invalid(f"missing entr{'y' if len(missing) == 1 else 'ies'} {', '.join(map(repr, missing))}")
        if extra:
            raise _Invalid(f"unexpected entr{'y' if len(extra) == 1 else 'ies'} {', '.join(map(repr, extra))}")
    with _field("meta"):
        meta = _check_meta(s["meta"])
    with _field("the arrays"):
        a = _check_arrays(s, meta)
    return meta, a


def _check_meta(d: Any) -> RoadmapMeta:
    _need(isinstance(d, Mapping), "meta", "a dict", d)
    _exact_keys(d, _META_KEYS, "meta")
    for key in ("model_name", "model_hash"):
        _need(isinstance(d[key], str), f"meta.{key}", "a str", d[key])
    motors = d["motor_names"]
    ok = isinstance(motors, list) and motors and all(isinstance(m, str) and m for m in motors)
    _need(bool(ok), "meta.motor_names", "a non-empty list of non-empty str", motors)
    dup = sorted(m for m, c in collections.Counter(motors).items() if c > 1)
    _need(not dup, "meta.motor_names", "distinct names", dup)
    _need(
        d["schema_version"] == SCHEMA_VERSION and _is_int(d["schema_version"]),
        "meta.schema_version",
        f"{SCHEMA_VERSION}",
        d["schema_version"],
    )
    _need(isinstance(d["info"], dict), "meta.info", "a dict", d["info"])
    maps = d["maps"]
    _need(isinstance(maps, list), "meta.maps", "a list of [name, description] pairs", maps)
    out: dict[str, dict[str, Any]] = {}
    for i, pair in enumerate(maps):
        field = f"meta.maps[{i}]"
        _need(isinstance(pair, list) and len(pair) == 2, field, "a [name, description] pair", pair)
        name, desc = pair
        _need(
            isinstance(name, str) and bool(name) and name != CROSS,
            f"{field} name",
            f"a non-empty str other than {CROSS!r}",
            name,
        )
        _need(name not in out, f"{field} name", "unique", name)
        try:
            out[name] = check_map_description(desc, f"{field} ({name!r})", motors)
        except InvalidParameterError as e:
            raise _Invalid(str(e)) from None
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
            raise _Invalid(f"{key} must be a {np.dtype(dtype)} array of rank {ndim}, got a {got}")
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
        raise _Invalid(f"edges[{i}] = {e[i].tolist()} is a duplicate edge")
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


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _need(ok: bool, field: str, expected: str, value: Any = ...) -> None:
    if not ok:
        got = "" if value is ... else f", got {_short(value)}"
        raise _Invalid(f"{field} must be {expected}{got}")


def _short(value: Any, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _exact_keys(d: Mapping[str, Any], keys: tuple[str, ...], field: str) -> None:
    missing = [k for k in keys if k not in d]
    extra = sorted(str(k) for k in d if k not in keys)
    _need(not missing, f"{field}.{missing[0] if missing else ''}", "present")
    _need(not extra, field, f"a dict of {', '.join(keys)} only", extra)


def _shape(a: dict[str, np.ndarray], key: str, shape: tuple[int, ...], what: str) -> None:
    if a[key].shape != shape:
        raise _Invalid(f"{key} must have shape {what} = {shape}, got {a[key].shape}")


def _first_bad(a: dict[str, np.ndarray], key: str, bad: np.ndarray, expected: str) -> None:
    if bad.size and np.any(bad):
        i = np.unravel_index(int(np.argmax(bad)), bad.shape)
        index = ", ".join(str(int(j)) for j in i)
        value = a[key][i[0]] if a[key].ndim == 2 and bad.ndim == 1 else a[key][i]
        value = value.tolist() if isinstance(value, (np.ndarray, np.generic)) else value
        raise _Invalid(f"{key}[{index}] = {_short(value)} must be {expected}")


# --------------------------------------------------------------------------- #
# Checkpoint fields (for writers of checkpoints, e.g. the grower).
# --------------------------------------------------------------------------- #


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
    if not (_is_int(value) and 0 <= value <= limit):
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
    except _Invalid as e:
        raise RoadmapFileError(f"{where} has invalid {what}: {e}") from None


def _record(value: Any, template: Mapping[str, Any], field: str, *, required: bool) -> dict[str, Any]:
    _need(isinstance(value, dict), field, "a dict", value)
    out = {k: v for k, v in value.items() if k not in template} if required else {}
    for key, default in template.items():
        if key not in value:
            _need(not required, f"{field}.{key}", "present")
            out[key] = default
            continue
        v, name = value[key], f"{field}.{key}"
        if isinstance(default, bool):
            _need(isinstance(v, bool), name, "a bool", v)
        elif isinstance(default, int):
            _need(_is_int(v) and 0 <= v < 2**63, name, "an int >= 0", v)
        elif isinstance(default, float):
            ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v) and v >= 0
            _need(ok, name, "a finite number >= 0", v)
            v = float(v)
        elif isinstance(default, str):
            _need(isinstance(v, str), name, "a str", v)
        elif isinstance(default, list) and len(default) == 1 and isinstance(default[0], Mapping):
            _need(isinstance(v, list), name, "a list", v)
            v = [_record(row, default[0], f"{name}[{i}]", required=True) for i, row in enumerate(v)]
        else:
            raise TypeError(f"template entry {key!r}: unsupported default {default!r}")
        out[key] = v
    return out


# --------------------------------------------------------------------------- #
# State dict <-> bytes (shared by roadmaps and checkpoints).
# --------------------------------------------------------------------------- #


_ENTRY_KINDS = ("json", "array", "scalar")


def _encode_state(state: Mapping[str, Any]) -> tuple[bytes, bytes]:
    """Split a state dict into a JSON document and a payload of .npy arrays."""
    if not isinstance(state, Mapping):
        raise InvalidParameterError(f"state must be a dict, got {type(state).__name__}")
    entries, payload = [], io.BytesIO()
    for key, value in state.items():
        if not isinstance(key, str):
            raise InvalidParameterError(f"state keys must be str, got {key!r}")
        if isinstance(value, (np.ndarray, np.generic)):
            a = np.asarray(value)
            if a.dtype.hasobject:
                raise InvalidParameterError(f"state[{key!r}] is an object array")
            kind = "array" if isinstance(value, np.ndarray) else "scalar"
            np.lib.format.write_array(payload, a, allow_pickle=False)
            entries.append({"key": key, "kind": kind})
        else:
            value = json_normalize(value, f"state[{key!r}]")
            entries.append({"key": key, "kind": "json", "value": value})
    doc = {"entries": entries}
    return json.dumps(doc, allow_nan=False).encode("utf-8"), payload.getvalue()


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise ValueError(f"number {text[:20]} overflows a float")
    return v


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _decode_state(doc_bytes: bytes, payload: bytes, where: str) -> dict[str, Any]:
    try:
        doc = json.loads(doc_bytes.decode("utf-8"), parse_float=_finite_float, parse_constant=_no_constant)
        _need(isinstance(doc, dict) and list(doc) == ["entries"], "the JSON document", 'a dict {"entries": [...]}', doc)
        entries = doc["entries"]
        _need(isinstance(entries, list), "entries", "a list", entries)
        buf, out = io.BytesIO(payload), {}
        for i, e in enumerate(entries):
            _check_entry(e, i, out)
            if e["kind"] == "json":
                out[e["key"]] = e["value"]
                continue
            a = _read_array(buf, len(payload))
            if e["kind"] == "scalar":
                _need(a.ndim == 0, f"entries[{i}] ({e['key']!r})", "a 0-d array (a scalar)", a.shape)
                a = a[()]
            out[e["key"]] = a
        if buf.tell() != len(payload):
            raise _Invalid(f"{len(payload) - buf.tell()} payload bytes belong to no entry")
        return out
    except _Invalid as e:
        raise RoadmapFileError(f"{where}: undecodable content: {e}") from None
    except Exception as e:  # noqa: BLE001 - NumPy's header parser raises anything (tokenize errors...)
        raise RoadmapFileError(f"{where}: undecodable content ({type(e).__name__}: {e})") from None


def _check_entry(e: Any, i: int, seen: Mapping[str, Any]) -> None:
    field = f"entries[{i}]"
    _need(isinstance(e, dict), field, "a dict", e)
    kind = e.get("kind")
    _need(kind in _ENTRY_KINDS, f"{field}.kind", " or ".join(map(repr, _ENTRY_KINDS)), kind)
    keys = ("key", "kind", "value") if kind == "json" else ("key", "kind")
    _exact_keys(e, keys, field)
    key = e["key"]
    _need(isinstance(key, str), f"{field}.key", "a str", key)
    _need(key not in seen, f"{field}.key", "unique", key)


def _read_array(buf: io.BytesIO, total: int) -> np.ndarray:
    """Read one .npy array, refusing sizes larger than the remaining payload."""
    start = buf.tell()
    version = np.lib.format.read_magic(buf)
    readers = {
        (1, 0): np.lib.format.read_array_header_1_0,
        (2, 0): np.lib.format.read_array_header_2_0,
    }
    _need(version in readers, "an array", ".npy format 1.0 or 2.0", version)
    shape, _, dtype = readers[version](buf)
    size = math.prod(shape) * dtype.itemsize
    if size > total - buf.tell():
        raise ValueError(f"array of {size} bytes overruns the payload")
    buf.seek(start)
    return np.lib.format.read_array(buf, allow_pickle=False)


def _pack(magic: bytes, version: int, state: Mapping[str, Any]) -> bytes:
    doc, payload = _encode_state(state)
    header = _HEADER.pack(magic, version, 0, len(doc), len(payload))
    digest = hashlib.sha256(header + doc + payload).digest()
    return header + digest + doc + payload


# --------------------------------------------------------------------------- #
# Writing: advisory lock, temporary file, rename.
# --------------------------------------------------------------------------- #


def _write_state(
    path: str | os.PathLike[str],
    magic: bytes,
    version: int,
    state: Mapping[str, Any],
) -> Path:
    data = _pack(magic, version, state)  # validation errors before touching disk
    kind = _KINDS[magic]
    try:
        with output_lock(path, what=f"{kind} file") as key:
            lock = _HELD[key]
            with lock.mutex:  # one writer of the file at a time in this process too
                _atomic_write(os.fspath(path), data, locked=lock.fd is not None)
    except RoadmapFileError:
        raise
    except OSError as e:
        raise RoadmapFileError(f"cannot write {kind} file {os.fspath(path)!r}: {e}") from e
    return Path(path)


def _atomic_write(path: str, data: bytes, *, locked: bool) -> None:
    """Write ``data`` to ``path`` via a temp file + fsync + rename + dir fsync.

    Under the lock (``locked``), temporary files of earlier saves of the same
    file (killed before their rename) are removed first.
    """
    folder, name = _split(path)
    prefix = _temp_prefix(folder, name)
    if locked:
        _remove_stale_temporaries(folder, prefix)
    tmp = os.path.join(folder, f"{prefix}{secrets.token_hex(6)}.tmp")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    fd = os.open(tmp, flags, 0o666)  # the umask applies, as for open()
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)


def _split(path: str | os.PathLike[str]) -> tuple[str, str]:
    """(absolute folder, file name) of an output path."""
    path = os.fspath(path)
    name = os.path.basename(path)
    if not name or name in (".", ".."):
        raise IsADirectoryError(f"{path!r} names a folder, not a file")
    return os.path.dirname(os.path.abspath(path)), name


def _name_max(folder: str) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (AttributeError, OSError, ValueError):
        return 255


def _side_name(folder: str, name: str, suffix_len: int) -> str:
    """The stem of a file kept beside ``name``: ``.<name>.`` when that plus
    ``suffix_len`` bytes fits the folder's NAME_MAX, else ``.trm-<hash>.`` (a
    fixed 22 bytes). Deterministic, so the next save finds it."""
    readable = f".{name}."
    if len(os.fsencode(readable)) + suffix_len <= _name_max(folder):
        return readable
    return f".trm-{hashlib.sha256(os.fsencode(name)).hexdigest()[:16]}."


def _temp_prefix(folder: str, name: str) -> str:
    return _side_name(folder, name, len("0123456789ab.tmp"))


def _remove_stale_temporaries(folder: str, prefix: str) -> None:
    pattern = re.compile(re.escape(prefix) + r"[0-9a-f]{12}\.tmp")
    with contextlib.suppress(OSError), os.scandir(folder) as it:
        for entry in it:
            if pattern.fullmatch(entry.name) and entry.is_file(follow_symlinks=False):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)


def _fsync_dir(folder: str) -> None:
    if os.name != "posix":  # directories cannot be opened for fsync on Windows
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@dataclasses.dataclass
class _Lock:
    fd: int | None  # None: no advisory locking here (not POSIX, or the file system has none)
    count: int
    pid: int
    mutex: threading.RLock = dataclasses.field(default_factory=threading.RLock)


_HELD: dict[str, _Lock] = {}  # lock file -> this process's hold on it
_HELD_GUARD = threading.Lock()


@contextlib.contextmanager
def output_lock(path: str | os.PathLike[str] | None, *, what: str = "output file") -> Iterator[str | None]:
    """Hold the advisory write lock of an output file for the block's duration.

    The lock is ``fcntl.flock`` on a lock file beside the output
    (``.<name>.lock``, or ``.trm-<hash>.lock`` when that name would be too
    long), holding the owner's pid, host, command and start time; the
    operating system releases it when its process dies, however it dies.
    :func:`save` and :func:`save_checkpoint` take it for each write; hold it
    around a whole job (a map build) so that a second job writing the same
    file is refused at once instead of overwriting it. Reentrant within a
    process (threads included); on systems without ``fcntl``, or file systems
    without locks, it does nothing.

    Args:
      path: the output file; None: no lock (for an optional output).
      what: what the file is, for the message.

    Yields:
      The lock file's path (None for ``path=None``).

    Raises:
      InvalidParameterError: ``path`` is neither None nor a file name.
      RoadmapFileError: another process holds the lock (the message names
        its pid, host and command), or the lock file cannot be created.
    """
    if path is None:
        yield None
        return
    path = check_path(path, "roadmap.io.output_lock")
    key = _acquire(path, what)
    try:
        yield key
    finally:
        _release(key)


def _acquire(path: str | os.PathLike[str], what: str) -> str:
    try:
        folder, name = _split(path)
        folder = os.path.realpath(folder)
        key = os.path.join(folder, _side_name(folder, name, len("lock")) + "lock")
    except OSError as e:
        raise RoadmapFileError(f"cannot write {what} {os.fspath(path)!r}: {e}") from e
    with _HELD_GUARD:
        held = _HELD.get(key)
        if held is not None and held.pid == os.getpid():
            held.count += 1
            return key
        fd = _take(key, what, os.fspath(path)) if fcntl is not None else None
        _HELD[key] = _Lock(fd, 1, os.getpid())  # (a forked child's inherited entry is replaced)
        return key


def _take(key: str, what: str, path: str) -> int | None:
    """flock the lock file (created if needed); retry if it was replaced meanwhile."""
    while True:
        try:
            fd = os.open(key, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
        except OSError as e:
            raise RoadmapFileError(f"cannot write {what} {path!r}: cannot create its lock file: {e}") from e
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise RoadmapFileError(
                f"cannot write {what} {path!r}: it is being written by another process ({holder}; "
                f"lock file {key!r}); wait for it to finish or write elsewhere"
            ) from None
        except OSError:  # ENOLCK, EOPNOTSUPP...: a file system without locks
            os.close(fd)
            with contextlib.suppress(OSError):
                os.unlink(key)
            return None
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(key))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the previous owner removed it between our open and our lock
    info = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "command": " ".join(sys.argv)[:300],
        "since": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    with contextlib.suppress(OSError):
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
    return fd


def _holder(fd: int) -> str:
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode())
        return f"pid {int(info['pid'])} on host {info['host']}, {info['command']!r}, since {info['since']}"
    except Exception:  # noqa: BLE001 - written a moment ago, or by something else
        return "a process that has not written its pid yet"


def _release(key: str) -> None:
    with _HELD_GUARD:
        held = _HELD[key]
        held.count -= 1
        if held.count:
            return
        del _HELD[key]
        if held.fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(key)  # while still locked: a waiter re-checks the inode
            os.close(held.fd)


# --------------------------------------------------------------------------- #
# Reading.
# --------------------------------------------------------------------------- #


def _read_state(
    path: str | os.PathLike[str],
    magic: bytes,
    check_version: Callable[[int, str], None],
) -> tuple[int, dict[str, Any]]:
    """Read and verify a file; return (version, state). See module docstring."""
    where = f"{_KINDS[magic]} file {os.fspath(path)!r}"
    try:
        with open(path, "rb") as f:
            data, size = _read_bounded(f, magic)
    except OSError as e:
        raise RoadmapFileError(f"cannot read {where}: {e}") from e
    version, doc, payload = _verify(data, magic, where, size)
    check_version(version, where)
    return version, _decode_state(doc, payload, where)


def _read_bounded(f: Any, magic: bytes) -> tuple[bytes, int]:
    """(the file's bytes, its size), never reading more than its header
    announces plus one: a huge announced size costs nothing unless the bytes
    are there. When more is there, the size is the real one (fstat)."""
    head = f.read(_PREFIX)
    if len(head) < _PREFIX or not head.startswith(magic):
        return head, len(head)  # _verify names the problem from the first bytes
    _, _, _, n_doc, n_payload = _HEADER.unpack_from(head)
    want = n_doc + n_payload + 1
    chunks, got = [head], 0
    while got < want:
        block = f.read(min(_READ_BLOCK, want - got))
        if not block:
            break
        chunks.append(block)
        got += len(block)
    data = b"".join(chunks)
    size = len(data)
    if got == want:  # trailing bytes: say how many the file has in all
        with contextlib.suppress(OSError, AttributeError, io.UnsupportedOperation):
            st = os.fstat(f.fileno())
            size = st.st_size if stat.S_ISREG(st.st_mode) else size
    return data, size


def _verify(data: bytes, magic: bytes, where: str, size: int | None = None) -> tuple[int, bytes, bytes]:
    """The integrity checks, in order: magic, sizes, checksum (``size``: the
    file's size when ``data`` stopped short of it)."""
    size = len(data) if size is None else size
    _check_magic(data, magic, where)
    if len(data) < _PREFIX:
        raise RoadmapFileError(f"{where} is truncated: {len(data)} bytes, shorter than the {_PREFIX}-byte header")
    _, version, _, n_doc, n_payload = _HEADER.unpack_from(data)
    expected = _PREFIX + n_doc + n_payload
    if size != expected or len(data) != expected:
        what = "truncated" if size < expected else "corrupt (trailing bytes)"
        raise RoadmapFileError(f"{where} is {what}: {size} bytes where the header announces {expected}")
    stored = data[_HEADER.size : _PREFIX]
    body = data[_PREFIX:]
    if hashlib.sha256(data[: _HEADER.size] + body).digest() != stored:
        raise RoadmapFileError(
            f"{where} is corrupt: SHA-256 checksum mismatch (the content was altered after it was written)"
        )
    return version, body[:n_doc], body[n_doc:]


def _check_magic(data: bytes, magic: bytes, where: str) -> None:
    head = data[: len(magic)]
    if head == magic:
        return
    if len(head) < len(magic) and magic.startswith(head) and head:
        raise RoadmapFileError(f"{where} is truncated: only {len(data)} bytes")
    if not data:
        raise RoadmapFileError(f"{where} is empty")
    for other, kind in _KINDS.items():
        if head == other:
            hint = "load_checkpoint()" if kind == "checkpoint" else "load()"
            raise RoadmapFileError(f"{where} is an ngik-jax {kind} file: use {hint}")
    guess = next((d for sig, d in _FOREIGN.items() if data.startswith(sig)), None)
    raise RoadmapFileError(
        f"{where} is not an ngik-jax {_KINDS[magic]} file (bad magic bytes "
        f"{data[:8]!r}{'; it looks like ' + guess if guess else ''})"
    )
