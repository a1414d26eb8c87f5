"""Roadmap and checkpoint files: atomic, checksummed, pickle-free.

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
one writer (:func:`_write_state`: state dict -> JSON + arrays -> atomic write)
and one reader (:func:`_read_state`), so a checkpoint gets the same atomicity
and integrity checks as a roadmap.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import secrets
import struct
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ngik_jax.errors import InvalidParameterError, RoadmapFileError

from .graph import (
    SCHEMA_VERSION,
    Roadmap,
    RoadmapMeta,
    check_model,
    json_normalize,
)

__all__ = [
    "CHECKPOINT_VERSION",
    "save",
    "load",
    "save_checkpoint",
    "load_checkpoint",
    "roadmap_to_state",
    "roadmap_from_state",
]

CHECKPOINT_VERSION = 1
"""Format version of checkpoint files."""

ROADMAP_MAGIC = b"\x89NGIK-ROADMAP\r\n\x1a"
CHECKPOINT_MAGIC = b"\x89NGIK-CHECKPT\r\n\x1a"
_HEADER = struct.Struct("<16sIIQQ")
_DIGEST = 32
_PREFIX = _HEADER.size + _DIGEST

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


# --------------------------------------------------------------------------- #
# Public API.
# --------------------------------------------------------------------------- #


def save(roadmap: Roadmap, path: str | os.PathLike[str]) -> Path:
    """Write a roadmap to a file, atomically (suggested suffix ``.trm``).

    The file is written to a temporary file in the same folder, flushed,
    fsynced, renamed over ``path`` and the folder fsynced: a crash leaves
    either the old file or the new one, never a mix.

    Args:
      roadmap: the roadmap. Node attributes ``q t cost map successes trials``
        and edge attributes ``length map`` are saved (bit-exact), plus the
        metadata; other attributes set directly on the graph are not.
      path: destination file.

    Returns:
      The :class:`~pathlib.Path` of the written file (``Path(path)``).

    Raises:
      InvalidParameterError: metadata not JSON-able.
      RoadmapFileError: the file cannot be written.
    """
    return _write_state(path, ROADMAP_MAGIC, SCHEMA_VERSION, roadmap_to_state(roadmap))


def load(
    path: str | os.PathLike[str],
    *,
    model_hash: str | None = None,
    motor_names: Any = None,
    model_name: str | None = None,
) -> Roadmap:
    """Read a roadmap written by :func:`save`.

    Args:
      path: the file.
      model_hash: if given, the hash of the model the roadmap will be used
        with; it must equal the one it was built for.
      motor_names: if given, the motors of that model, in order.
      model_name: name of that model, used in the mismatch message.

    Returns:
      The roadmap (older schema versions are migrated).

    Raises:
      RoadmapFileError: unreadable, truncated, corrupt or foreign file, or a
        schema version with no migration; the message says which check
        failed.
      ModelMismatchError: the roadmap is for another model.
    """
    version, state = _read_state(path, ROADMAP_MAGIC, _check_roadmap_version)
    rm = roadmap_from_state(state, source=f"{os.fspath(path)}")
    check_model(
        rm.meta,
        model_name=model_name,
        model_hash=model_hash,
        motor_names=None if motor_names is None else tuple(motor_names),
        context=f"roadmap file {os.fspath(path)!r}",
    )
    return rm


def save_checkpoint(
    path: str | os.PathLike[str], state: Mapping[str, Any]
) -> Path:
    """Write a resumable-build checkpoint, atomically and checksummed.

    Args:
      path: destination file.
      state: str keys -> NumPy arrays / NumPy scalars (saved bit-exact with
        their dtype; object arrays refused) or JSON-able values. A roadmap
        can be embedded with ``{f"roadmap.{k}": v for k, v in
        roadmap_to_state(rm).items()}``.

    Returns:
      The :class:`~pathlib.Path` of the written file (``Path(path)``).

    Raises:
      InvalidParameterError: non-str key, object array, non-JSON-able value.
      RoadmapFileError: the file cannot be written.
    """
    return _write_state(path, CHECKPOINT_MAGIC, CHECKPOINT_VERSION, state)


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Args:
      path: the file.

    Returns:
      The state dict: arrays as ``np.ndarray``, NumPy scalars as NumPy
      scalars, the rest as read back from JSON (tuples become lists).

    Raises:
      RoadmapFileError: unreadable, truncated, corrupt, foreign file or
        another checkpoint format version.
    """

    def check(v: int, where: str) -> None:
        if v != CHECKPOINT_VERSION:
            raise RoadmapFileError(
                f"{where}: checkpoint format version {v} is not supported; this "
                f"version of ngik-jax reads version {CHECKPOINT_VERSION}"
            )

    return _read_state(path, CHECKPOINT_MAGIC, check)[1]


# --------------------------------------------------------------------------- #
# Roadmap <-> state dict.
# --------------------------------------------------------------------------- #


def roadmap_to_state(roadmap: Roadmap) -> dict[str, Any]:
    """The roadmap as a flat dict of arrays and JSON metadata.

    Args:
      roadmap: the roadmap.

    Returns:
      ``{"meta": dict, "postures": (N, n) f8, "tasks": (sum m_i,) f8 (task
      vectors concatenated in node order), "costs": (N,) f8, "map_ids": (N,)
      i4 (index into meta["maps"]), "successes", "trials": (N,) i8,
      "edges": (E, 2) i8, "edge_lengths": (E,) f8, "edge_maps": (E,) i4
      (map index, -1 for cross edges)}``.
    """
    g = roadmap.graph
    n = len(roadmap)
    tasks = [g.nodes[i]["t"] for i in range(n)]
    return {
        "meta": roadmap.meta.to_json(),
        "postures": np.array(roadmap.postures()),
        "tasks": np.concatenate(tasks) if tasks else np.empty(0, np.float64),
        "costs": np.array(roadmap.costs()),
        "map_ids": np.array(roadmap.node_map_ids()),
        "successes": roadmap.successes(),
        "trials": roadmap.trials(),
        "edges": np.array(roadmap.edges()),
        "edge_lengths": np.array(roadmap.edge_lengths()),
        "edge_maps": roadmap.edge_map_ids(),
    }


def _check_roadmap_version(v: int, where: str) -> None:
    if v == SCHEMA_VERSION or v in _migration_sources():
        return
    versions = sorted({SCHEMA_VERSION, *_migration_sources()})
    supported = ", ".join(str(s) for s in versions)
    why = (
        "it was written by a newer ngik-jax"
        if v > SCHEMA_VERSION
        else "no migration from it exists"
    )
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


def roadmap_from_state(
    state: Mapping[str, Any], *, source: str = "state"
) -> Roadmap:
    """Inverse of :func:`roadmap_to_state` (migrating older schema versions).

    Args:
      state: what roadmap_to_state returned (possibly read from a file).
      source: where it comes from, for error messages.

    Returns:
      The roadmap.

    Raises:
      RoadmapFileError: missing entries, inconsistent shapes or values.
    """
    try:
        version = int(state["meta"]["schema_version"])
        state = _migrate(dict(state), version, source)
        meta = RoadmapMeta.from_json(state["meta"])
        return _build(meta, state, source)
    except RoadmapFileError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise RoadmapFileError(
            f"{source}: inconsistent roadmap content ({type(e).__name__}: {e})"
        ) from None


def _build(meta: RoadmapMeta, s: Mapping[str, Any], source: str) -> Roadmap:
    rm = Roadmap(
        meta.motor_names,
        model_name=meta.model_name,
        model_hash=meta.model_hash,
        info=meta.info,
    )
    rm.meta.maps = meta.maps
    names = list(meta.maps)
    q = _arr(s, "postures", np.float64, 2, source)
    n_nodes = q.shape[0]
    map_ids = _arr(s, "map_ids", np.int32, 1, source)
    _need(q.shape[1] == rm.n_dof, "posture size", source)
    _need(map_ids.shape == (n_nodes,), "map id count", source)
    _need(bool(np.all((map_ids >= 0) & (map_ids < len(names)))), "map ids", source)
    dims = np.array([int(meta.maps[m]["task_dim"]) for m in names], np.int64)
    offsets = np.concatenate([[0], np.cumsum(dims[map_ids])]).astype(np.int64)
    tasks = _arr(s, "tasks", np.float64, 1, source)
    _need(tasks.shape == (offsets[-1],), "task vector sizes", source)
    rows = [tasks[offsets[i] : offsets[i + 1]] for i in range(n_nodes)]
    costs = _arr(s, "costs", np.float64, 1, source)
    succ = _arr(s, "successes", np.int64, 1, source)
    trials = _arr(s, "trials", np.int64, 1, source)
    same = costs.shape == succ.shape == trials.shape == (n_nodes,)
    _need(same, "node array sizes", source)
    finite = np.all(np.isfinite(q)) and np.all(np.isfinite(tasks))
    _need(bool(finite and np.all(np.isfinite(costs))), "finite values", source)
    if n_nodes:
        rm._append(q, rows, costs, [names[i] for i in map_ids], succ, trials)
    _build_edges(rm, s, source)
    return rm


def _build_edges(rm: Roadmap, s: Mapping[str, Any], source: str) -> None:
    edges = _arr(s, "edges", np.int64, 2, source)
    lengths = _arr(s, "edge_lengths", np.float64, 1, source)
    emaps = _arr(s, "edge_maps", np.int32, 1, source)
    n_e = edges.shape[0]
    _need(edges.shape[1:] == (2,), "edge array shape", source)
    _need(lengths.shape == emaps.shape == (n_e,), "edge array sizes", source)
    _need(bool(np.all((edges >= 0) & (edges < len(rm)))), "edge node ids", source)
    _need(bool(np.all(edges[:, 0] != edges[:, 1])), "no self-loops", source)
    _need(bool(np.all(np.isfinite(lengths) & (lengths >= 0))), "edge lengths", source)
    unique = len(np.unique(np.sort(edges, axis=1), axis=0))
    _need(unique == n_e, "no duplicate edges", source)
    rm._add_edges(edges, lengths)
    _need(bool(np.array_equal(rm.edge_map_ids(), emaps)), "edge map labels", source)


def _arr(
    s: Mapping[str, Any], key: str, dtype: Any, ndim: int, source: str
) -> np.ndarray:
    a = s[key]
    ok = isinstance(a, np.ndarray) and a.dtype == dtype and a.ndim == ndim
    _need(ok, f"{key!r} dtype and rank", source)
    return a


def _need(ok: bool, what: str, source: str) -> None:
    if not ok:
        raise RoadmapFileError(
            f"{source}: inconsistent roadmap content (check: {what})"
        )


# --------------------------------------------------------------------------- #
# State dict <-> bytes (shared by roadmaps and checkpoints).
# --------------------------------------------------------------------------- #


def _encode_state(state: Mapping[str, Any]) -> tuple[bytes, bytes]:
    """Split a state dict into a JSON document and a payload of .npy arrays."""
    if not isinstance(state, Mapping):
        raise InvalidParameterError(
            f"state must be a dict, got {type(state).__name__}"
        )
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


def _decode_state(doc_bytes: bytes, payload: bytes, where: str) -> dict[str, Any]:
    try:
        doc = json.loads(doc_bytes.decode("utf-8"))
        buf, out = io.BytesIO(payload), {}
        for e in doc["entries"]:
            if e["kind"] == "json":
                out[e["key"]] = e["value"]
                continue
            a = _read_array(buf, len(payload))
            out[e["key"]] = a if e["kind"] == "array" else a[()]
        if buf.tell() != len(payload):
            raise ValueError(f"{len(payload) - buf.tell()} unread payload bytes")
        return out
    except Exception as e:  # noqa: BLE001 - NumPy's header parser raises anything (tokenize errors...)
        raise RoadmapFileError(
            f"{where}: undecodable content ({type(e).__name__}: {e})"
        ) from None


def _read_array(buf: io.BytesIO, total: int) -> np.ndarray:
    """Read one .npy array, refusing sizes larger than the remaining payload."""
    start = buf.tell()
    version = np.lib.format.read_magic(buf)
    readers = {
        (1, 0): np.lib.format.read_array_header_1_0,
        (2, 0): np.lib.format.read_array_header_2_0,
    }
    if version in readers:  # (3, 0) is only for utf-8 field names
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


def _write_state(
    path: str | os.PathLike[str],
    magic: bytes,
    version: int,
    state: Mapping[str, Any],
) -> Path:
    data = _pack(magic, version, state)  # validation errors before touching disk
    try:
        _atomic_write(os.fspath(path), data)
    except OSError as e:
        kind = _KINDS[magic]
        raise RoadmapFileError(f"cannot write {kind} file {path!r}: {e}") from e
    return Path(path)


def _atomic_write(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temp file + fsync + rename + dir fsync."""
    folder = os.path.dirname(os.path.abspath(path))
    name = f".{os.path.basename(path)}.{secrets.token_hex(6)}.tmp"
    tmp = os.path.join(folder, name)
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


def _fsync_dir(folder: str) -> None:
    if os.name != "posix":  # directories cannot be opened for fsync on Windows
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _read_state(
    path: str | os.PathLike[str],
    magic: bytes,
    check_version: Callable[[int, str], None],
) -> tuple[int, dict[str, Any]]:
    """Read and verify a file; return (version, state). See module docstring."""
    where = f"{_KINDS[magic]} file {os.fspath(path)!r}"
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise RoadmapFileError(f"cannot read {where}: {e}") from e
    version, doc, payload = _verify(data, magic, where)
    check_version(version, where)
    return version, _decode_state(doc, payload, where)


def _verify(data: bytes, magic: bytes, where: str) -> tuple[int, bytes, bytes]:
    """The integrity checks, in order: magic, sizes, checksum."""
    _check_magic(data, magic, where)
    if len(data) < _PREFIX:
        raise RoadmapFileError(
            f"{where} is truncated: {len(data)} bytes, shorter than the "
            f"{_PREFIX}-byte header"
        )
    _, version, _, n_doc, n_payload = _HEADER.unpack_from(data)
    expected = _PREFIX + n_doc + n_payload
    if len(data) != expected:
        what = "truncated" if len(data) < expected else "corrupt (trailing bytes)"
        raise RoadmapFileError(
            f"{where} is {what}: {len(data)} bytes where the header announces "
            f"{expected}"
        )
    stored = data[_HEADER.size : _PREFIX]
    body = data[_PREFIX:]
    if hashlib.sha256(data[: _HEADER.size] + body).digest() != stored:
        raise RoadmapFileError(
            f"{where} is corrupt: SHA-256 checksum mismatch (the content was "
            "altered after it was written)"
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
            raise RoadmapFileError(
                f"{where} is an ngik-jax {kind} file: use {hint}"
            )
    guess = next((d for sig, d in _FOREIGN.items() if data.startswith(sig)), None)
    raise RoadmapFileError(
        f"{where} is not an ngik-jax {_KINDS[magic]} file (bad magic bytes "
        f"{data[:8]!r}{'; it looks like ' + guess if guess else ''})"
    )
