"""The byte format of roadmap and checkpoint files: header, checksum, JSON and ``.npy`` payload.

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
one writer (:func:`write_state`: state dict -> JSON + arrays -> a locked
atomic write, :mod:`roadmap.file_safety`) and one reader (:func:`read_state`:
magic, sizes, checksum, then the entries), so a checkpoint gets the same
atomicity and integrity checks as a roadmap. What a roadmap state must hold is
:mod:`roadmap.state`'s.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import stat
import struct
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ngik_jax.errors import InvalidParameterError

from ..errors import RoadmapFileError
from .file_safety import write_locked
from .validate import ContentError, exact_keys, json_normalize, need

__all__ = [
    "CHECKPOINT_MAGIC",
    "CHECKPOINT_VERSION",
    "HEADER",
    "KINDS",
    "PREFIX",
    "ROADMAP_MAGIC",
    "read_state",
    "write_state",
]


CHECKPOINT_VERSION = 1
"""Format version of checkpoint files."""


ROADMAP_MAGIC = b"\x89NGIK-ROADMAP\r\n\x1a"


CHECKPOINT_MAGIC = b"\x89NGIK-CHECKPT\r\n\x1a"


HEADER = struct.Struct("<16sIIQQ")


_DIGEST = 32


PREFIX = HEADER.size + _DIGEST


_READ_BLOCK = 1 << 24  # files are read in blocks: memory follows the bytes really there


KINDS = {ROADMAP_MAGIC: "roadmap", CHECKPOINT_MAGIC: "checkpoint"}


_FOREIGN = {
    b"\x89PNG": "a PNG image",
    b"PK\x03\x04": "a zip archive (a plain .npz?)",
    b"\x93NUMPY": "a plain .npy array",
    b"\x80": "a Python pickle",
    b"\x1f\x8b": "a gzip file",
    b"{": "a JSON/text file",
}


_ENTRY_KINDS = ("json", "array", "scalar")


def write_state(
    path: str | os.PathLike[str],
    magic: bytes,
    version: int,
    state: Mapping[str, Any],
) -> Path:
    """Encode ``state`` (checked first: nothing touches the disk on a bad state) and write it atomically, locked.

    Args:
      path: the file (a checked file name).
      magic: :data:`ROADMAP_MAGIC` or :data:`CHECKPOINT_MAGIC`.
      version: the header's version (roadmap schema or checkpoint format).
      state: str keys -> NumPy arrays and scalars or JSON-able values.

    Returns:
      ``Path(path)``.
    """
    data = _pack(magic, version, state)  # validation errors before touching disk
    return write_locked(path, data, f"{KINDS[magic]} file")


def read_state(
    path: str | os.PathLike[str],
    magic: bytes,
    check_version: Callable[[int, str], None],
) -> tuple[int, dict[str, Any]]:
    """Read and verify a file; return (version, state). See module docstring."""
    where = f"{KINDS[magic]} file {os.fspath(path)!r}"
    try:
        with open(path, "rb") as f:
            data, size = _read_bounded(f, magic)
    except OSError as e:
        raise RoadmapFileError(f"cannot read {where}: {e}") from e
    version, doc, payload = _verify(data, magic, where, size)
    check_version(version, where)
    return version, _decode_state(doc, payload, where)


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
        need(isinstance(doc, dict) and list(doc) == ["entries"], "the JSON document", 'a dict {"entries": [...]}', doc)
        entries = doc["entries"]
        need(isinstance(entries, list), "entries", "a list", entries)
        buf, out = io.BytesIO(payload), {}
        for i, e in enumerate(entries):
            _check_entry(e, i, out)
            if e["kind"] == "json":
                out[e["key"]] = e["value"]
                continue
            a = _read_array(buf, len(payload))
            if e["kind"] == "scalar":
                need(a.ndim == 0, f"entries[{i}] ({e['key']!r})", "a 0-d array (a scalar)", a.shape)
                a = a[()]
            out[e["key"]] = a
        if buf.tell() != len(payload):
            raise ContentError(f"{len(payload) - buf.tell()} payload bytes belong to no entry")
        return out
    except ContentError as e:
        raise RoadmapFileError(f"{where}: undecodable content: {e}") from None
    except Exception as e:  # noqa: BLE001 - NumPy's header parser raises anything (tokenize errors...)
        raise RoadmapFileError(f"{where}: undecodable content ({type(e).__name__}: {e})") from None


def _check_entry(e: Any, i: int, seen: Mapping[str, Any]) -> None:
    field = f"entries[{i}]"
    need(isinstance(e, dict), field, "a dict", e)
    kind = e.get("kind")
    need(kind in _ENTRY_KINDS, f"{field}.kind", " or ".join(map(repr, _ENTRY_KINDS)), kind)
    keys = ("key", "kind", "value") if kind == "json" else ("key", "kind")
    exact_keys(e, keys, field)
    key = e["key"]
    need(isinstance(key, str), f"{field}.key", "a str", key)
    need(key not in seen, f"{field}.key", "unique", key)


def _read_array(buf: io.BytesIO, total: int) -> np.ndarray:
    """Read one .npy array, refusing sizes larger than the remaining payload."""
    start = buf.tell()
    version = np.lib.format.read_magic(buf)
    readers = {
        (1, 0): np.lib.format.read_array_header_1_0,
        (2, 0): np.lib.format.read_array_header_2_0,
    }
    need(version in readers, "an array", ".npy format 1.0 or 2.0", version)
    shape, _, dtype = readers[version](buf)
    size = math.prod(shape) * dtype.itemsize
    if size > total - buf.tell():
        raise ValueError(f"array of {size} bytes overruns the payload")
    buf.seek(start)
    return np.lib.format.read_array(buf, allow_pickle=False)


def _pack(magic: bytes, version: int, state: Mapping[str, Any]) -> bytes:
    doc, payload = _encode_state(state)
    header = HEADER.pack(magic, version, 0, len(doc), len(payload))
    digest = hashlib.sha256(header + doc + payload).digest()
    return header + digest + doc + payload


def _read_bounded(f: Any, magic: bytes) -> tuple[bytes, int]:
    """(the file's bytes, its size), never reading more than its header
    announces plus one: a huge announced size costs nothing unless the bytes
    are there. When more is there, the size is the real one (fstat)."""
    head = f.read(PREFIX)
    if len(head) < PREFIX or not head.startswith(magic):
        return head, len(head)  # _verify names the problem from the first bytes
    _, _, _, n_doc, n_payload = HEADER.unpack_from(head)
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
    if len(data) < PREFIX:
        raise RoadmapFileError(f"{where} is truncated: {len(data)} bytes, shorter than the {PREFIX}-byte header")
    _, version, _, n_doc, n_payload = HEADER.unpack_from(data)
    expected = PREFIX + n_doc + n_payload
    if size != expected or len(data) != expected:
        what = "truncated" if size < expected else "corrupt (trailing bytes)"
        raise RoadmapFileError(f"{where} is {what}: {size} bytes where the header announces {expected}")
    stored = data[HEADER.size : PREFIX]
    body = data[PREFIX:]
    if hashlib.sha256(data[: HEADER.size] + body).digest() != stored:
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
    for other, kind in KINDS.items():
        if head == other:
            hint = "load_checkpoint()" if kind == "checkpoint" else "load()"
            raise RoadmapFileError(f"{where} is an ngik-jax {kind} file: use {hint}")
    guess = next((d for sig, d in _FOREIGN.items() if data.startswith(sig)), None)
    raise RoadmapFileError(
        f"{where} is not an ngik-jax {KINDS[magic]} file (bad magic bytes "
        f"{data[:8]!r}{'; it looks like ' + guess if guess else ''})"
    )
