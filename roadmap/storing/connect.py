"""How a roadmap's nodes are joined: the connect strategies.

Each strategy picks candidate edges from the roadmap's KD-tree queries and
hands them to :meth:`Roadmap.connect_pairs <roadmap.Roadmap.connect_pairs>`,
which drops those already in the graph, asks the edge check once for all of
them (``edge_ok(qa (E, n), qb (E, n)) -> bool (E,)``) and adds the free ones:

* :func:`connect_knn`: each node to its k nearest in configuration space
  (the classic PRM graph; within one map or across all);
* :func:`connect_task_neighbours`: each node of a map to its nearest in the
  map's task space and the rest of its k nearest within a radius, the local
  mesh along which a path moves through task-space neighbours (what the
  grower joins);
* :func:`connect_maps`: cross edges between near postures of different maps.

They are the methods of the same names of :class:`~roadmap.Roadmap`
(``rm.connect_knn(k, edge_ok)``), documented there. Pure NumPy/SciPy: no jax.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from ngik_jax import checks
from ngik_jax.errors import InvalidParameterError

from .validate import check_max_length

if TYPE_CHECKING:
    from .graph import EdgeOk, Roadmap

__all__ = ["connect_knn", "connect_maps", "connect_task_neighbours", "knn_pairs"]


def connect_knn(
    roadmap: Roadmap,
    k: int,
    edge_ok: EdgeOk,
    max_length: float | None = None,
    map: str | None = None,
    *,
    nodes: Iterable[int] | None = None,
) -> int:
    """Join nodes to their k nearest neighbours in configuration space: :meth:`Roadmap.connect_knn <roadmap.Roadmap.connect_knn>`."""
    k = checks.check_int(k, "k", minimum=1)
    max_length = check_max_length(max_length)
    scope = None if map is None else roadmap.nodes_in_map(map)
    queries = _query_ids(roadmap, nodes, scope, map)
    if (len(roadmap) if scope is None else len(scope)) < 2:
        return 0
    return roadmap.connect_pairs(knn_pairs(roadmap, queries, map, k, max_length, True), edge_ok)


def connect_task_neighbours(
    roadmap: Roadmap,
    k: int,
    edge_ok: EdgeOk,
    map: str,
    *,
    radius: float,
    max_length: float | None = None,
    nodes: Iterable[int] | None = None,
) -> int:
    """Join a map's nodes to their task-space neighbours: :meth:`Roadmap.connect_task_neighbours <roadmap.Roadmap.connect_task_neighbours>`."""
    k = checks.check_int(k, "k", minimum=1)
    max_length = check_max_length(max_length)
    if not (isinstance(radius, numbers.Real) and math.isfinite(radius) and radius > 0):
        raise InvalidParameterError(f"radius must be a finite number > 0, got {radius!r}")
    scope = roadmap.nodes_in_map(map)
    queries = _query_ids(roadmap, nodes, scope, map)
    if len(scope) < 2 or len(queries) == 0:
        return 0
    T = roadmap.tasks[map]  # rows in the order of scope (ascending node ids)
    ids, d = roadmap.nearest_task(T[np.searchsorted(scope, queries)], k + 1, map)
    a = np.broadcast_to(queries[:, None], ids.shape)
    keep = (ids != a) & ((d <= radius) | (np.arange(ids.shape[1]) <= 1)[None])
    pairs = np.stack([a[keep], ids[keep]], axis=1)
    if len(pairs) and math.isfinite(max_length):
        P = roadmap.postures
        pairs = pairs[np.linalg.norm(P[pairs[:, 0]] - P[pairs[:, 1]], axis=1) <= max_length]
    return roadmap.connect_pairs(pairs, edge_ok)


def connect_maps(
    roadmap: Roadmap,
    k: int,
    edge_ok: EdgeOk,
    max_length: float | None = None,
    *,
    maps: Sequence[str] | None = None,
) -> int:
    """Cross edges between near postures of different maps: :meth:`Roadmap.connect_maps <roadmap.Roadmap.connect_maps>`."""
    k = checks.check_int(k, "k", minimum=1)
    max_length = check_max_length(max_length)
    wanted = roadmap.meta.maps if maps is None else maps
    for m in wanted:
        roadmap.nodes_in_map(m)  # an unknown map: UnknownNameError listing the maps
    names = list(wanted)
    names = [m for m in dict.fromkeys(names) if len(roadmap.nodes_in_map(m))]
    pairs = [
        knn_pairs(roadmap, roadmap.nodes_in_map(a), b, k, max_length, False) for a in names for b in names if a != b
    ]
    if not pairs:
        return 0
    return roadmap.connect_pairs(np.concatenate(pairs), edge_ok)


def knn_pairs(
    roadmap: Roadmap,
    queries: np.ndarray,
    map: str | None,
    k: int,
    max_length: float,
    skip_self: bool,
) -> np.ndarray:
    """Candidate pairs (query, neighbour), (E, 2) int64: each query node's ``k`` nearest
    nodes of ``map`` (None: all) in configuration space, at most ``max_length`` apart
    (``skip_self``: the query itself, its own nearest, does not count among the ``k``)."""
    if len(queries) == 0:
        return np.empty((0, 2), np.int64)
    ids, d = roadmap.nearest_config(roadmap.postures[queries], k + skip_self, map=map)
    a = np.broadcast_to(queries[:, None], ids.shape)
    keep = (d <= max_length) & (ids != a)
    return np.stack([a[keep], ids[keep]], axis=1)


def _query_ids(roadmap: Roadmap, nodes, scope, map) -> np.ndarray:
    if nodes is None:
        return np.arange(len(roadmap), dtype=np.int64) if scope is None else scope
    ids = np.array([roadmap.node_id(n) for n in nodes], np.int64)
    if map is not None and not np.all(np.isin(ids, scope)):
        raise InvalidParameterError(f"some of the nodes are not in map {map!r}")
    return ids
