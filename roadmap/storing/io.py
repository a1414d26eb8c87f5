"""Roadmap and checkpoint files: atomic, checksummed, pickle-free, validated, locked.

The four calls users make (:func:`save`, :func:`load`, :func:`save_checkpoint`,
:func:`load_checkpoint`) over three modules, each one job:

* :mod:`roadmap.file_format`: the bytes (a 72-byte header with a SHA-256
  checksum, a JSON document, a payload of ``.npy`` arrays, never pickled),
  described in ``docs/roadmap_format.md``;
* :mod:`roadmap.state`: a roadmap as a state dict and every content rule of
  the format, checked when a roadmap is saved (nothing is written that would
  not load) and when it is read back, from a map file or a checkpoint (nothing
  loads that the library could trip on later);
* :mod:`roadmap.file_safety`: output paths, advisory locks and atomic writes.

Their public names are importable from here too (``roadmap.io.check_nodes``,
``roadmap.io.output_lock``...), as before the split.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import RoadmapFileError
from .file_format import CHECKPOINT_MAGIC, CHECKPOINT_VERSION, ROADMAP_MAGIC, read_state, write_state
from .file_safety import check_path, output_lock
from .graph import SCHEMA_VERSION, Roadmap
from .state import (
    check_counter,
    check_json_record,
    check_nodes,
    check_roadmap_version,
    roadmap_from_state,
    roadmap_from_state_of_version,
    roadmap_to_state,
)
from .validate import check_model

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
    return write_state(path, ROADMAP_MAGIC, SCHEMA_VERSION, roadmap_to_state(roadmap))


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
    version, state = read_state(path, ROADMAP_MAGIC, check_roadmap_version)
    rm = roadmap_from_state_of_version(state, f"roadmap file {path!r}", version)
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
    return write_state(path, CHECKPOINT_MAGIC, CHECKPOINT_VERSION, state)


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
    return read_state(path, CHECKPOINT_MAGIC, check)[1]
