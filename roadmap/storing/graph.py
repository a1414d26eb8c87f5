"""The roadmap object: a graph of optimized postures grouped in task maps.

Section IV of Stollenga, Pape, Frank, Leitner, Foerster and Schmidhuber,
"Task-Relevant Roadmaps: A Framework for Humanoid Motion Planning", IROS 2013.
A *map* holds postures that solve one parameterised task (reach a point,
grasp...), each node carrying its motor-space posture ``q``, the task
parameters ``t`` it solves and the cost NGIK reached. Edges join postures that
are close in configuration space and whose straight joint-space segment was
found collision-free; they weigh their joint-space length, so A* with the
Euclidean joint-space heuristic is exact. Maps of the same robot are merged
and joined by *cross* edges, which is how a plan moves from one task to the
next.

Node ids are contiguous ints ``0 .. len(roadmap) - 1`` and never change: nodes
are only ever appended (:meth:`Roadmap.add_nodes`, :meth:`Roadmap.merge`).
The wrapped :class:`networkx.Graph` is exposed as :attr:`Roadmap.graph` for
reading; change the roadmap through its methods only, so that its cached
arrays and KD-trees stay in step.

The format's limits (:data:`POSTURE_BOUND`, :data:`TASK_BOUND`,
:data:`MAX_COUNT`, :data:`MAX_TASK_DIM`) and the checks the graph shares with
the files and the planner are :mod:`roadmap.validate`'s; the limits are
importable from here too.

This module is pure NumPy/SciPy/networkx: it never imports jax.
"""

from __future__ import annotations

import copy
import numbers
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from ngik_jax import checks
from ngik_jax.errors import InvalidParameterError, ShapeError, UnknownNameError, as_float64, unknown_name

from ..errors import PlanningError
from . import connect
from .validate import (
    MAX_COUNT,
    MAX_TASK_DIM,
    POSTURE_BOUND,
    TASK_BOUND,
    as_float_array,
    check_edge_result,
    check_map_description,
    check_model,
    check_name,
    check_postures,
    is_finite_number,
    json_normalize,
    short_repr,
)

__all__ = [
    "CROSS",
    "MAX_COUNT",
    "MAX_TASK_DIM",
    "POSTURE_BOUND",
    "SCHEMA_VERSION",
    "TASK_BOUND",
    "EdgeOk",
    "Roadmap",
    "TaskVectors",
    "RoadmapMeta",
]

SCHEMA_VERSION = 1
"""Current schema version of roadmaps (in memory and in files)."""

CROSS = "cross"
"""The ``map`` attribute of edges joining nodes of two different maps."""

EdgeOk = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``edge_ok(qa (E, n), qb (E, n)) -> bool (E,)``: is each segment free?"""


# --------------------------------------------------------------------------- #
# Metadata.
# --------------------------------------------------------------------------- #


@dataclass
class RoadmapMeta:
    """What a roadmap was built for.

    Attributes:
      model_name: human-readable name of the robot model.
      model_hash: hash of the robot model (compared exactly on load/merge).
      motor_names: the motors, in the order of the posture vectors.
      maps: map name -> description, each a JSON-able dict with at least
        ``task`` (dict), ``cost`` (dict), ``spacing`` (float or None) and
        ``task_dim`` (int).
      schema_version: the schema version (always :data:`SCHEMA_VERSION` in
        memory; older files are migrated on load).
      info: free JSON-able metadata (build settings, timings...).
    """

    model_name: str
    model_hash: str
    motor_names: tuple[str, ...]
    maps: dict[str, dict[str, Any]] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION
    info: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """Return the metadata as a JSON-able dict (maps as an ordered list)."""
        return {
            "model_name": self.model_name,
            "model_hash": self.model_hash,
            "motor_names": list(self.motor_names),
            "maps": [[name, desc] for name, desc in self.maps.items()],
            "schema_version": self.schema_version,
            "info": json_normalize(self.info, "RoadmapMeta.info"),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> RoadmapMeta:
        """Inverse of :meth:`to_json`.

        Raises:
          KeyError, TypeError, ValueError: ``d`` is not what to_json wrote.
        """
        maps = {str(name): dict(desc) for name, desc in d["maps"]}
        return cls(
            model_name=str(d["model_name"]),
            model_hash=str(d["model_hash"]),
            motor_names=tuple(str(m) for m in d["motor_names"]),
            maps=maps,
            schema_version=int(d["schema_version"]),
            info=dict(d["info"]),
        )

    def describe_model(self) -> str:
        """One-line description of the model, for error messages."""
        return f"model {self.model_name!r} (hash {self.model_hash!r}, {len(self.motor_names)} motors)"


# --------------------------------------------------------------------------- #
# The roadmap.
# --------------------------------------------------------------------------- #


class Roadmap:
    """A task-relevant roadmap: postures in task maps, joined by free edges.

    Node attributes: ``q`` (float64 (n,) motor-space posture, radians, read
    only), ``t`` (float64 (m,) task vector of its map, read only), ``cost``
    (float), ``map`` (str), ``successes`` and ``trials`` (ints, for the
    grower's start-node selection). Edge attributes: ``length``
    (``|q_a - q_b|``, joint-space Euclidean) and ``map`` (the map name, or
    :data:`CROSS` for edges between maps).

    Example:
      >>> rm = Roadmap(["j0", "j1"], model_name="toy", model_hash="abc")
      >>> rm.add_map("reach", task_dim=2)
      >>> rm.add_node([0.0, 0.0], [1.0, 0.0], 0.1)
      0
      >>> rm.add_node([0.1, 0.0], [1.0, 0.1], 0.2)
      1
      >>> rm.connect_knn(1, lambda qa, qb: np.ones(len(qa), bool))
      1
    """

    def __init__(
        self,
        motor_names: Sequence[str],
        *,
        model_name: str = "",
        model_hash: str = "",
        info: Mapping[str, Any] | None = None,
    ) -> None:
        """Create an empty roadmap.

        Args:
          motor_names: the motors, in the order of the posture vectors.
          model_name: human-readable name of the robot model.
          model_hash: hash of the robot model (see
            :meth:`validate_against`).
          info: free JSON-able metadata.

        Raises:
          InvalidParameterError: empty, duplicate or non-str motor names,
            non-str model name/hash, or info not JSON-able.
        """
        names = tuple(motor_names) if not isinstance(motor_names, str) else ()
        if not names:
            raise InvalidParameterError("motor_names must be a non-empty sequence of str")
        for m in names:
            check_name(m, "every motor name")
        if len(set(names)) != len(names):
            dup = sorted({m for m in names if names.count(m) > 1})
            raise InvalidParameterError(f"duplicate motor names: {dup}")
        if not isinstance(model_name, str) or not isinstance(model_hash, str):
            raise InvalidParameterError("model_name and model_hash must be str")
        self.meta = RoadmapMeta(
            model_name=model_name,
            model_hash=model_hash,
            motor_names=names,
            info=json_normalize(dict(info or {}), "info"),
        )
        self._graph = nx.Graph()
        self._q: list[np.ndarray] = []
        self._t: list[np.ndarray] = []
        self._cost: list[float] = []
        self._node_map: list[str] = []
        self._version = 0
        self._cache: dict[Any, Any] = {}
        # Append-only log of the edges, in insertion order (a < b per row):
        # the fast path for arrays, files and the planner's incremental sync.
        self._edge_chunks: list[np.ndarray] = []
        self._length_chunks: list[np.ndarray] = []

    @classmethod
    def from_checked(
        cls,
        meta: RoadmapMeta,
        *,
        postures: np.ndarray,
        tasks: Sequence[np.ndarray],
        costs: np.ndarray,
        maps: Sequence[str],
        successes: np.ndarray,
        trials: np.ndarray,
        edges: np.ndarray,
        edge_lengths: np.ndarray | None = None,
    ) -> Roadmap:
        """A roadmap of nodes and edges whose values are already checked (as
        :func:`roadmap.io.load` checks a file's, by the rules of
        ``docs/roadmap_format.md``); nothing is checked again here.

        Args:
          meta: the metadata (its ``maps`` become the roadmap's maps).
          postures: (N, n) postures; tasks: N task vectors, (m_i,) each, in
            their node's map's dimension; costs, successes, trials: (N,).
          maps: (N,) each node's map name.
          edges: (E, 2) node id pairs, none repeated; edge_lengths: (E,)
            their joint-space lengths (None: computed).
        """
        rm = cls(meta.motor_names, model_name=meta.model_name, model_hash=meta.model_hash, info=meta.info)
        rm.meta.maps = meta.maps
        if len(maps):
            rm._append(postures, tasks, costs, list(maps), successes, trials)
        rm._add_edges(edges, edge_lengths)
        return rm

    # ----------------------------------------------------------- properties
    @property
    def graph(self) -> nx.Graph:
        """The wrapped networkx graph (read it; change it through methods)."""
        return self._graph

    @property
    def n_dof(self) -> int:
        """Number of motors n (size of a posture)."""
        return len(self.meta.motor_names)

    @property
    def map_names(self) -> tuple[str, ...]:
        """The registered maps, in registration order."""
        return tuple(self.meta.maps)

    @property
    def version(self) -> int:
        """Counter bumped by every change of nodes or edges."""
        return self._version

    @property
    def num_edges(self) -> int:
        """Number of edges."""
        return self._graph.number_of_edges()

    def __len__(self) -> int:
        return len(self._q)

    def __repr__(self) -> str:
        maps = ", ".join(f"{m}: {len(self.nodes_in_map(m))}" for m in self.meta.maps)
        return f"Roadmap({self.meta.describe_model()}, {len(self)} nodes, {self.num_edges} edges, maps {{{maps}}})"

    def _touch(self, *, edges_only: bool = False) -> None:
        """Bump the version and drop stale caches (node caches survive edge
        changes: postures, tasks and KD-trees do not depend on edges)."""
        self._version += 1
        if edges_only:
            self._cache.pop("E", None)
        else:
            self._cache.clear()

    def _cached(self, key: Any, build: Callable[[], Any]) -> Any:
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    # ------------------------------------------------------------------ maps
    def add_map(
        self,
        name: str,
        *,
        task_dim: int,
        task: Mapping[str, Any] | None = None,
        cost: Mapping[str, Any] | None = None,
        spacing: float | None = None,
        **extra: Any,
    ) -> None:
        """Register a map (a parameterised task whose solutions are nodes).

        Args:
          name: the map's name (not :data:`CROSS`).
          task_dim: m, the size of the task vectors of its nodes.
          task: JSON-able description of the task (e.g. the end-effector
            site and the task-space box).
          cost: JSON-able description of the cost (terms and weights).
          spacing: the grower's node spacing in task space, or None.
          **extra: more JSON-able entries for the description.

        Raises:
          InvalidParameterError: bad or duplicate name, task_dim < 1,
            negative spacing, a description that is not JSON-able.
        """
        check_name(name, "map name")
        if name == CROSS:
            raise InvalidParameterError(f"{CROSS!r} is reserved for cross-map edges")
        if name in self.meta.maps:
            raise InvalidParameterError(f"map {name!r} already exists")
        task_dim = checks.check_int(task_dim, "task_dim", minimum=1)
        if task_dim > MAX_TASK_DIM:
            raise InvalidParameterError(f"task_dim must be <= {MAX_TASK_DIM}, got {task_dim}")
        if spacing is not None and not (is_finite_number(spacing) and spacing >= 0):
            raise InvalidParameterError(f"spacing must be None or a finite number >= 0, got {spacing!r}")
        for arg, value in (("task", task), ("cost", cost)):
            if value is not None and not isinstance(value, Mapping):
                raise InvalidParameterError(f"{arg} must be a dict or None, got {short_repr(value)}")
        desc = {
            "task": dict(task or {}),
            "cost": dict(cost or {}),
            "spacing": None if spacing is None else float(spacing),
            "task_dim": task_dim,
            **extra,
        }
        desc = json_normalize(desc, f"description of map {name!r}")
        self.meta.maps[name] = check_map_description(desc, f"description of map {name!r}", self.meta.motor_names)
        self._touch()

    def _check_map(self, name: Any) -> str:
        if name not in self.meta.maps:
            raise unknown_name("map", str(name), self.meta.maps)
        return name

    def pick_map(self, map: str | None = None, *, how: str = "pass map=") -> str:
        """The map named ``map``, or the only map when it is None.

        Args:
          map: a map name, or None for the roadmap's only map.
          how: how the caller picks one, for the error when there are several.

        Raises:
          UnknownNameError: no map of that name (lists the maps).
          InvalidParameterError: ``map`` None with no map or several.
        """
        if map is not None:
            return self._check_map(map)
        names = self.map_names
        if len(names) == 1:
            return names[0]
        if not names:
            raise InvalidParameterError("the roadmap holds no map")
        raise InvalidParameterError(f"the roadmap holds maps {list(names)}: {how}")

    def _map_for_add(self, name: str | None) -> str:
        if name is not None:
            return self._check_map(name)
        if len(self.meta.maps) == 1:
            return next(iter(self.meta.maps))
        if not self.meta.maps:
            raise InvalidParameterError("register a map with add_map() first")
        raise InvalidParameterError(f"the roadmap has several maps {list(self.meta.maps)}: pass map=")

    def task_dim(self, map: str) -> int:
        """The task dimension m of a map."""
        return int(self.meta.maps[self._check_map(map)]["task_dim"])

    # ----------------------------------------------------------------- nodes
    def add_nodes(
        self,
        q: Any,
        t: Any,
        cost: Any,
        *,
        map: str | None = None,
        successes: Any = None,
        trials: Any = None,
    ) -> np.ndarray:
        """Append a batch of nodes to one map.

        Args:
          q: (B, n) motor-space postures, radians (within +-POSTURE_BOUND).
          t: (B, m) task vectors (m = the map's task_dim).
          cost: (B,) costs.
          map: the map; may be left out when there is only one.
          successes: (B,) initial success counts (default 0).
          trials: (B,) initial trial counts (default 0).

        Returns:
          (B,) int64 ids of the new nodes (contiguous).

        Raises:
          ShapeError, InvalidParameterError, UnknownNameError.

        Example:
          >>> rm = Roadmap(["j0", "j1"])
          >>> rm.add_map("line", task_dim=1, spacing=0.5)
          >>> rm.add_nodes([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]], [[0.0], [0.5], [1.0]], [0.1, 0.2, 0.3]).tolist()
          [0, 1, 2]
          >>> rm.tasks["line"][:, 0].tolist(), rm.costs.tolist()
          ([0.0, 0.5, 1.0], [0.1, 0.2, 0.3])
        """
        name = self._map_for_add(map)
        q = check_postures(as_float_array(q, (None, self.n_dof), "q"), "q")
        b = q.shape[0]
        t = as_float_array(t, (b, self.task_dim(name)), "t")
        if np.any(np.abs(t) > TASK_BOUND):
            raise InvalidParameterError(f"t holds a coordinate beyond the task bound {TASK_BOUND:g}")
        c = as_float_array(cost, (b,), "cost")
        s = self._counts(successes, b, "successes")
        n = self._counts(trials, b, "trials")
        if np.any(s > n):
            raise InvalidParameterError("successes must be <= trials (successes of the trials)")
        return self._append(q, t, c, [name] * b, s, n)

    def add_node(self, q: Any, t: Any, cost: float, *, map: str | None = None) -> int:
        """Append one node; see :meth:`add_nodes`.

        Args:
          q: (n,) posture, radians.
          t: (m,) task vector.
          cost: the posture's cost.
          map: the map; may be left out when there is only one.

        Returns:
          The new node's id.
        """
        name = self._map_for_add(map)
        q = as_float_array(q, (self.n_dof,), "q")
        t = as_float_array(t, (self.task_dim(name),), "t")
        c = as_float_array(cost, (), "cost")
        ids = self.add_nodes(q[None], t[None], c[None], map=name)
        return int(ids[0])

    @staticmethod
    def _counts(x: Any, b: int, what: str) -> np.ndarray:
        if x is None:
            return np.zeros(b, np.int64)
        a = np.asarray(x)
        if a.shape != (b,):
            raise ShapeError(f"{what} must have shape ({b},), got {a.shape}")
        if not np.issubdtype(a.dtype, np.integer) or np.any(a < 0) or np.any(a > MAX_COUNT):
            raise InvalidParameterError(f"{what} must be integers in 0..2**53")
        return a.astype(np.int64)

    def _append(self, q, t_rows, c, maps, succ, trials) -> np.ndarray:
        """Append validated nodes; t_rows is a sequence of (m_i,) arrays."""
        start = len(self._q)
        for i in range(q.shape[0]):
            qi = np.array(q[i], np.float64)
            ti = np.array(t_rows[i], np.float64)
            qi.setflags(write=False)
            ti.setflags(write=False)
            self._q.append(qi)
            self._t.append(ti)
            self._cost.append(float(c[i]))
            self._node_map.append(maps[i])
            self._graph.add_node(
                start + i,
                q=qi,
                t=ti,
                cost=float(c[i]),
                map=maps[i],
                successes=int(succ[i]),
                trials=int(trials[i]),
            )
        self._touch()
        return np.arange(start, start + q.shape[0], dtype=np.int64)

    def node_id(self, node: Any) -> int:
        """``node`` as a node id of this roadmap (an int in ``0..len - 1``).

        Raises:
          UnknownNameError: not an int (bools are refused), or no node of the roadmap.
        """
        if isinstance(node, bool) or not isinstance(node, numbers.Integral):
            raise UnknownNameError(f"node ids are ints, got {node!r}")
        if not 0 <= int(node) < len(self):
            raise UnknownNameError(
                f"unknown node id {int(node)}; the roadmap has nodes 0..{len(self) - 1}"
                if len(self)
                else f"unknown node id {int(node)}; the roadmap is empty"
            )
        return int(node)

    def record_trial(self, node: int, success: bool) -> None:
        """Count one grower expansion attempt from ``node``.

        Args:
          node: the node id.
          success: whether the attempt added a node.
        """
        attrs = self._graph.nodes[self.node_id(node)]
        attrs["trials"] += 1
        attrs["successes"] += int(bool(success))

    def task_point(self, node: int) -> np.ndarray:
        """The task vector of one node, (m,) float64 in its map's task space (read only).

        Example:
          >>> rm = Roadmap(["j0"])
          >>> rm.add_map("line", task_dim=1)
          >>> rm.task_point(rm.add_node([0.5], [2.0], 0.1)).tolist()
          [2.0]
        """
        return self._t[self.node_id(node)]

    def task_points(self, nodes: Iterable[int]) -> np.ndarray:
        """The task vectors of nodes, (k, m) float64 (a fresh array), in the order given.

        Raises:
          UnknownNameError: an unknown node id.
          ShapeError: the nodes' maps have task spaces of different dimensions.
        """
        ids = [
            self.node_id(n)
            for n in np.asarray(list(nodes) if not isinstance(nodes, np.ndarray) else nodes).ravel().tolist()
        ]
        dims = {len(self._t[i]) for i in ids}
        if len(dims) > 1:
            raise ShapeError(f"the nodes' task spaces differ in dimension ({sorted(dims)}): ask one map's nodes")
        if not ids:
            return np.zeros((0, 0), np.float64)
        return np.array([self._t[i] for i in ids], np.float64)

    # ---------------------------------------------------------------- arrays
    @property
    def postures(self) -> np.ndarray:
        """All postures, (N, n) float64 in node-id order (read only)."""
        return self._cached("P", lambda: _frozen(_stack(self._q, (0, self.n_dof))))

    @property
    def costs(self) -> np.ndarray:
        """All costs, (N,) float64 (read only)."""
        return self._cached("C", lambda: _frozen(np.array(self._cost, np.float64)))

    @property
    def successes(self) -> np.ndarray:
        """Success counts, (N,) int64 (a fresh copy)."""
        return np.fromiter(
            (self._graph.nodes[i]["successes"] for i in range(len(self))),
            np.int64,
            len(self),
        )

    @property
    def trials(self) -> np.ndarray:
        """Trial counts, (N,) int64 (a fresh copy)."""
        return np.fromiter(
            (self._graph.nodes[i]["trials"] for i in range(len(self))),
            np.int64,
            len(self),
        )

    def nodes_in_map(self, map: str) -> np.ndarray:
        """Ids of the nodes of one map, (N_map,) int64 ascending (read only)."""
        self._check_map(map)

        def build() -> np.ndarray:
            ids = [i for i, m in enumerate(self._node_map) if m == map]
            return _frozen(np.array(ids, np.int64))

        return self._cached(("ids", map), build)

    def _scope(self, map: str | None) -> np.ndarray | None:
        return None if map is None else self.nodes_in_map(map)

    @property
    def tasks(self) -> TaskVectors:
        """The task vectors, map by map: ``rm.tasks[map]`` is (N_map, m) float64 (read only).

        A read-only mapping from map name to the task vectors of that map's
        nodes, in node-id order (row ``i`` is node ``rm.nodes_in_map(map)[i]``);
        maps differ in task dimension, so there is no single array of them
        all as :attr:`postures` is. Iterating gives the map names.

        ``rm.tasks(map)`` (the method of earlier versions) still works, with a
        :class:`DeprecationWarning`.

        Raises (on ``rm.tasks[map]``):
          UnknownNameError: no such map (a ``KeyError``).

        Example:
          >>> rm = Roadmap(["j0", "j1"])
          >>> rm.add_map("line", task_dim=1)
          >>> _ = rm.add_nodes([[0.0, 0.0], [0.5, 0.0]], [[0.0], [0.5]], [0.1, 0.2])
          >>> rm.tasks["line"].shape, list(rm.tasks), "line" in rm.tasks
          ((2, 1), ['line'], True)
        """
        return TaskVectors(self)

    def _task_array(self, map: str | None = None) -> np.ndarray:
        """Task vectors, (N_map, m) float64 in node-id order (read only); every
        node's for ``map=None``, which needs every map to have one task dimension.

        Raises:
          InvalidParameterError: map None and the maps' task dims differ.
        """
        if map is None:
            dims = {self.task_dim(m) for m in self.meta.maps}
            if len(dims) > 1:
                raise InvalidParameterError(f"maps have different task dimensions {sorted(dims)}: pass map=")
            m = dims.pop() if dims else 0
            return self._cached(("T", None), lambda: _frozen(_stack(self._t, (0, m))))
        ids = self.nodes_in_map(map)
        m = self.task_dim(map)
        return self._cached(("T", map), lambda: _frozen(_stack([self._t[i] for i in ids], (0, m))))

    def _edge_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        def build() -> tuple[np.ndarray, np.ndarray]:
            if len(self._edge_chunks) != 1:
                pairs = _concat(self._edge_chunks, (0, 2), np.int64)
                lengths = _concat(self._length_chunks, (0,), np.float64)
                self._edge_chunks, self._length_chunks = [pairs], [lengths]
            return _frozen(self._edge_chunks[0]), _frozen(self._length_chunks[0])

        return self._cached("E", build)

    @property
    def edges(self) -> np.ndarray:
        """All edges as (E, 2) int64 node pairs (a < b), in insertion order."""
        return self._edge_arrays()[0]

    @property
    def edge_lengths(self) -> np.ndarray:
        """The edges' joint-space lengths, (E,) float64, as :meth:`edges`."""
        return self._edge_arrays()[1]

    @property
    def edge_map_ids(self) -> np.ndarray:
        """Each edge's map as an index into :attr:`map_names` (-1: cross)."""
        mid = self.node_map_ids
        a, b = mid[self.edges[:, 0]], mid[self.edges[:, 1]]
        return np.where(a == b, a, -1).astype(np.int32)

    @property
    def node_map_ids(self) -> np.ndarray:
        """Each node's map as an index into :attr:`map_names`, (N,) int32."""

        def build() -> np.ndarray:
            index = {m: i for i, m in enumerate(self.meta.maps)}
            return _frozen(np.array([index[m] for m in self._node_map], np.int32))

        return self._cached("mid", build)

    # --------------------------------------------------------- nearest nodes
    def _tree(self, kind: str, map: str | None) -> cKDTree:
        def build() -> cKDTree:
            pts = self.postures if kind == "q" else self._task_array(map)
            if kind == "q" and map is not None:
                pts = pts[self.nodes_in_map(map)]
            return cKDTree(pts)

        return self._cached((kind + "tree", map), build)

    def _query(self, kind: str, x: np.ndarray, k: int, map: str | None):
        ids = self._scope(map)
        size = len(self) if ids is None else len(ids)
        if size == 0:
            where = "the roadmap is empty" if map is None else f"map {map!r} is empty"
            raise PlanningError(f"no nodes to search: {where}")
        k = min(checks.check_int(k, "k", minimum=1), size)
        d, idx = self._tree(kind, map).query(x, k=np.arange(1, k + 1), workers=-1)
        if np.any(idx >= size):  # cKDTree's "no neighbour": distances overflowed
            raise InvalidParameterError("distance overflow in the nearest-neighbour search (values beyond 1e154?)")
        idx = idx.astype(np.int64)
        return (idx if ids is None else ids[idx]), d

    def nearest_config(self, q: Any, k: int = 1, *, map: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The k nodes nearest to posture(s) q in joint space (Euclidean).

        Args:
          q: (n,) or (B, n) postures, radians.
          k: number of neighbours (clipped to the number of nodes).
          map: restrict to one map; None for all nodes.

        Returns:
          ``(ids, distances)``, each (k,) or (B, k), nearest first.

        Raises:
          PlanningError: no nodes to search.
        """
        q = np.asarray(q, dtype=np.float64)
        shape = (self.n_dof,) if q.ndim == 1 else (None, self.n_dof)
        return self._query("q", as_float_array(q, shape, "q"), k, map)

    def nearest_task(self, t: Any, k: int = 1, map: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The k nodes whose task vectors are nearest to t (Euclidean).

        Args:
          t: (m,) or (B, m) task vectors.
          k: number of neighbours (clipped to the number of nodes).
          map: one map; None for all nodes (same task dim required).

        Returns:
          ``(ids, distances)``, each (k,) or (B, k), nearest first.

        Raises:
          PlanningError: no nodes to search (e.g. empty map).

        Example:
          >>> rm = Roadmap(["j0", "j1"])
          >>> rm.add_map("line", task_dim=1)
          >>> _ = rm.add_nodes([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]], [[0.0], [0.5], [1.0]], [0.0, 0.0, 0.0])
          >>> ids, dist = rm.nearest_task([0.6], 2, "line")
          >>> ids.tolist(), dist.round(3).tolist()
          ([1, 2], [0.1, 0.4])
        """
        m = self._task_array(map).shape[1]
        t = as_float64(t, "t")  # np.ndim of a ragged or bytes-holding tuple raises NumPy's own errors
        t = as_float_array(t, (None,) * max(t.ndim, 1), "t")
        shape = (m,) if t.ndim == 1 else (None, m)
        return self._query("t", as_float_array(t, shape, "t"), k, map)

    # ----------------------------------------------------------------- edges
    def _add_edges(self, pairs: np.ndarray, lengths: np.ndarray | None = None) -> int:
        """Add NEW edges (the caller guarantees none exists yet)."""
        pairs = np.sort(np.asarray(pairs, np.int64).reshape(-1, 2), axis=1)
        if len(pairs) == 0:
            return 0
        if lengths is None:
            P = self.postures
            lengths = np.linalg.norm(P[pairs[:, 0]] - P[pairs[:, 1]], axis=1)
        mid = self.node_map_ids
        a, b = mid[pairs[:, 0]], mid[pairs[:, 1]]
        names = list(self.meta.maps)
        labels = [names[i] if i == j else CROSS for i, j in zip(a.tolist(), b.tolist())]
        self._graph.add_edges_from(
            (u, v, {"length": w, "map": m}) for (u, v), w, m in zip(pairs.tolist(), lengths.tolist(), labels)
        )
        self._edge_chunks.append(pairs)
        self._length_chunks.append(np.asarray(lengths, np.float64).copy())
        self._touch(edges_only=True)
        return len(pairs)

    def add_edge(self, a: int, b: int) -> None:
        """Add an edge (unchecked: the caller vouches that it is free).

        Args:
          a: node id.
          b: another node id.

        Raises:
          UnknownNameError: unknown node id.
          InvalidParameterError: a == b.
        """
        a, b = self.node_id(a), self.node_id(b)
        if a == b:
            raise InvalidParameterError(f"self-loop on node {a}")
        if not self._graph.has_edge(a, b):
            self._add_edges(np.array([[a, b]], np.int64))

    def connect_pairs(self, pairs: Any, edge_ok: EdgeOk) -> int:
        """Try candidate edges: those not yet in the graph go to ``edge_ok`` in ONE batched call, the free ones are added.

        The primitive the connect strategies (:mod:`roadmap.connect`:
        :meth:`connect_knn`, :meth:`connect_task_neighbours`,
        :meth:`connect_maps`) end in; duplicates and self-loops among
        ``pairs`` are dropped first.

        Args:
          pairs: (E, 2) node ids (checked by the caller: ids of this roadmap).
          edge_ok: ``edge_ok(qa (E', n), qb (E', n)) -> bool (E',)``, True
            where the straight segment is free; not called when no pair is new.

        Returns:
          The number of edges added.
        """
        pairs = self._new_pairs(np.asarray(pairs, np.int64).reshape(-1, 2))
        if len(pairs) == 0:
            return 0
        P = self.postures
        answer = edge_ok(P[pairs[:, 0]], P[pairs[:, 1]])
        ok = check_edge_result(answer, len(pairs), "edge_ok")
        return self._add_edges(pairs[ok])

    def _new_pairs(self, pairs: np.ndarray) -> np.ndarray:
        pairs = np.unique(np.sort(pairs.reshape(-1, 2), axis=1), axis=0)
        pairs = pairs[pairs[:, 0] != pairs[:, 1]]
        keep = [not self._graph.has_edge(a, b) for a, b in pairs.tolist()]
        return pairs[np.array(keep, bool)] if len(pairs) else pairs

    def connect_knn(
        self,
        k: int,
        edge_ok: EdgeOk,
        max_length: float | None = None,
        map: str | None = None,
        *,
        nodes: Iterable[int] | None = None,
    ) -> int:
        """Join nodes to their k nearest neighbours in configuration space.

        Every candidate edge (not already in the graph, length at most
        max_length) is passed to ``edge_ok`` in ONE batched call; the
        accepted ones are added.

        Args:
          k: neighbours per node (besides itself).
          edge_ok: ``edge_ok(qa (E, n), qb (E, n)) -> bool (E,)``, True where
            the straight segment qa -> qb is free (e.g. the device-side
            collision check along the interpolation). Not called when there
            is no candidate.
          max_length: longest edge allowed (joint-space Euclidean, radians);
            None for no limit.
          map: connect within this map only; None for all nodes (edges
            between maps are then labelled :data:`CROSS`).
          nodes: connect only these nodes (e.g. the ones just added) to their
            neighbours; default every node in scope.

        Returns:
          The number of edges added.
        """
        return connect.connect_knn(self, k, edge_ok, max_length, map, nodes=nodes)

    def connect_task_neighbours(
        self,
        k: int,
        edge_ok: EdgeOk,
        map: str,
        *,
        radius: float,
        max_length: float | None = None,
        nodes: Iterable[int] | None = None,
    ) -> int:
        """Join nodes of a map to their neighbours in the map's task space.

        Every node is joined to its nearest node in task space and to the rest
        of its k nearest that lie within ``radius`` (task units): on a map
        grown at spacing d, a radius of about 1.3 d gives the first
        ring, a mesh of local edges along which a path is a motion through
        task-space neighbours. Candidates (not already in the graph, at most
        ``max_length`` long in joint space) go to ``edge_ok`` in ONE batched
        call; the accepted ones are added.

        Args:
          k: neighbours per node (besides itself), nearest first.
          edge_ok: ``edge_ok(qa (E, n), qb (E, n)) -> bool (E,)``.
          map: the map (task spaces of different maps are not comparable).
          radius: task-space distance within which the 2nd to k-th nearest
            are joined (> 0).
          max_length: longest edge allowed (joint-space Euclidean, radians);
            None for no limit.
          nodes: connect only these nodes; default every node of the map.

        Returns:
          The number of edges added.

        Example:
          >>> rm = Roadmap(["j0", "j1"])
          >>> rm.add_map("line", task_dim=1)
          >>> _ = rm.add_nodes([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.9, 0.0]], [[0.0], [1.0], [2.0], [9.0]], [0.0] * 4)
          >>> free = lambda qa, qb: np.ones(len(qa), bool)
          >>> rm.connect_task_neighbours(3, free, "line", radius=1.5)   # 0-1, 1-2, and 3 to its nearest, 2
          3
        """
        return connect.connect_task_neighbours(self, k, edge_ok, map, radius=radius, max_length=max_length, nodes=nodes)

    def connect_maps(
        self,
        k: int,
        edge_ok: EdgeOk,
        max_length: float | None = None,
        *,
        maps: Sequence[str] | None = None,
    ) -> int:
        """Add cross edges between near postures of different maps.

        For every ordered pair of distinct maps (A, B), every node of A is
        joined to its k nearest nodes of B in configuration space; all
        candidates go to ``edge_ok`` in ONE batched call.

        Args:
          k: neighbours in each other map per node.
          edge_ok: ``edge_ok(qa (E, n), qb (E, n)) -> bool (E,)``.
          max_length: longest edge allowed (radians); None for no limit.
          maps: the maps to join; default all.

        Returns:
          The number of edges added.

        Example:
          >>> rm = Roadmap(["j0", "j1"])
          >>> rm.add_map("reach", task_dim=2)
          >>> rm.add_map("grasp", task_dim=1)
          >>> _ = rm.add_nodes([[0.0, 0.0], [0.2, 0.0]], [[0.0, 0.0], [0.2, 0.0]], [0.0, 0.0], map="reach")
          >>> _ = rm.add_nodes([[0.3, 0.1], [0.9, 0.9]], [[1.0], [2.0]], [0.0, 0.0], map="grasp")
          >>> free = lambda qa, qb: np.ones(len(qa), bool)
          >>> rm.connect_maps(1, free, max_length=0.2)          # only the near pair: node 1 -- node 2
          1
          >>> rm.graph.edges[1, 2]["map"] == CROSS
          True
        """
        return connect.connect_maps(self, k, edge_ok, max_length, maps=maps)

    # --------------------------------------------------------- whole graphs
    def validate_against(self, model_name: str, model_hash: str, motor_names: Sequence[str]) -> None:
        """Check that the roadmap belongs to a robot model.

        Args:
          model_name: the model's name (appears in the message).
          model_hash: the model's hash, compared exactly.
          motor_names: the model's motors, compared in order.

        Raises:
          ModelMismatchError: naming both models and what differs.
        """
        check_model(
            self.meta,
            model_name=model_name,
            model_hash=model_hash,
            motor_names=motor_names,
        )

    def merge(self, other: Roadmap, *, rename: Mapping[str, str] | None = None) -> np.ndarray:
        """Append another roadmap of the same robot (in place).

        Its maps are added (a map of the same name and identical description
        is shared; rename the others), its nodes appended with their
        success/trial counts, its edges copied. ``self.meta.info`` is kept.

        Args:
          other: a roadmap with the same model hash and motor names.
          rename: other's map name -> name in this roadmap.

        Returns:
          (len(other),) int64: the new id of each of other's nodes.

        Raises:
          ModelMismatchError: other is for another model.
          InvalidParameterError: a map name clash with a different description,
            or ``other is self``.

        Example:
          >>> a, b = Roadmap(["j0"], model_hash="h"), Roadmap(["j0"], model_hash="h")
          >>> a.add_map("left", task_dim=1)
          >>> b.add_map("right", task_dim=1)
          >>> _ = a.add_node([0.0], [0.0], 0.0)
          >>> _ = b.add_nodes([[1.0], [2.0]], [[1.0], [2.0]], [0.0, 0.0])
          >>> b.connect_knn(1, lambda qa, qb: np.ones(len(qa), bool))
          1
          >>> a.merge(b).tolist(), a.map_names, a.num_edges
          ([1, 2], ('left', 'right'), 1)
        """
        if other is self:
            raise InvalidParameterError("cannot merge a roadmap into itself")
        check_model(
            self.meta,
            model_name=other.meta.model_name,
            model_hash=other.meta.model_hash,
            motor_names=other.meta.motor_names,
            context="cannot merge: this roadmap",
        )
        names = self._merge_maps(other, dict(rename or {}))
        if len(other) == 0:
            return np.empty(0, np.int64)
        ids = self._append(
            other.postures,
            other._t,
            other.costs,
            [names[m] for m in other._node_map],
            other.successes,
            other.trials,
        )
        self._add_edges(ids[other.edges], other.edge_lengths)
        return ids

    def _merge_maps(self, other: Roadmap, rename: dict[str, str]) -> dict[str, str]:
        unknown = set(rename) - set(other.meta.maps)
        if unknown:
            raise unknown_name("map of the other roadmap", sorted(unknown)[0], other.meta.maps)
        names = {m: rename.get(m, m) for m in other.meta.maps}
        for m, new in names.items():
            desc = other.meta.maps[m]
            if new in self.meta.maps and self.meta.maps[new] != desc:
                raise InvalidParameterError(
                    f"map {new!r} exists in both roadmaps with different descriptions; "
                    f"pass rename={{{m!r}: 'another name'}}"
                )
        for m, new in names.items():
            if new not in self.meta.maps:
                check_name(new, "map name")
                if new == CROSS:
                    raise InvalidParameterError(f"{CROSS!r} is reserved")
                self.meta.maps[new] = copy.deepcopy(other.meta.maps[m])
        self._touch()
        return names

    def subgraph(self, nodes: Iterable[int]) -> Roadmap:
        """A new roadmap holding some nodes and the edges between them.

        Node ``i`` of the result is node ``sorted(set(nodes))[i]`` of this
        roadmap (ids are renumbered to stay contiguous). Metadata and every
        map description are copied.

        Args:
          nodes: node ids to keep.

        Returns:
          The new roadmap.
        """
        keep = np.array(sorted({self.node_id(n) for n in nodes}), np.int64)
        out = Roadmap(
            self.meta.motor_names,
            model_name=self.meta.model_name,
            model_hash=self.meta.model_hash,
            info=self.meta.info,
        )
        out.meta.maps = copy.deepcopy(self.meta.maps)
        if len(keep) == 0:
            return out
        out._append(
            self.postures[keep],
            [self._t[i] for i in keep],
            self.costs[keep],
            [self._node_map[i] for i in keep],
            self.successes[keep],
            self.trials[keep],
        )
        new_id = np.full(len(self), -1, np.int64)
        new_id[keep] = np.arange(len(keep))
        pairs = new_id[self.edges]
        inside = np.all(pairs >= 0, axis=1)
        out._add_edges(pairs[inside], self.edge_lengths[inside])
        return out


def _stack(rows: Sequence[np.ndarray], empty_shape: tuple[int, int]) -> np.ndarray:
    return np.stack(rows) if len(rows) else np.empty(empty_shape, np.float64)


def _concat(chunks: list[np.ndarray], empty: tuple[int, ...], dtype: Any) -> np.ndarray:
    return np.concatenate(chunks) if chunks else np.empty(empty, dtype)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class TaskVectors(Mapping):
    """:attr:`Roadmap.tasks`: a read-only view, map name -> (N_map, m) task vectors.

    ``view[map]`` is the map's (N_map, m) float64 array (read only), rows in
    node-id order; iterating gives the map names, ``len`` counts them. The
    view reads the roadmap when indexed, so it follows nodes added later.
    Calling it (``rm.tasks(map)``, the method of earlier versions) still works and
    warns (:class:`DeprecationWarning`).
    """

    __slots__ = ("_roadmap",)

    def __init__(self, roadmap: Roadmap) -> None:
        self._roadmap = roadmap

    def __getitem__(self, map: str) -> np.ndarray:
        return self._roadmap._task_array(self._roadmap._check_map(map))

    def __iter__(self):
        return iter(self._roadmap.map_names)

    def __len__(self) -> int:
        return len(self._roadmap.map_names)

    def __contains__(self, map: object) -> bool:
        return isinstance(map, str) and map in self._roadmap.meta.maps

    def __array__(self, *args, **kwargs):
        raise TypeError("Roadmap.tasks maps map names to task arrays: use rm.tasks[map] for one map's (N_map, m) array")

    def __repr__(self) -> str:
        dims = ", ".join(f"{m!r}: ({len(self._roadmap.nodes_in_map(m))}, {self._roadmap.task_dim(m)})" for m in self)
        return f"TaskVectors({{{dims}}})"

    def __call__(self, map: str | None = None) -> np.ndarray:
        """The deprecated method spelling: ``rm.tasks(map)`` is ``rm.tasks[map]``;
        ``rm.tasks()`` every node's task vectors (one task dimension only)."""
        new = f"rm.tasks[{map!r}]" if map is not None else "rm.tasks[map] (one map's nodes)"
        warnings.warn(
            f"Roadmap.tasks is a property now: rm.tasks({'' if map is None else repr(map)}) is deprecated, use {new}",
            DeprecationWarning,
            stacklevel=2,
        )
        return self._roadmap._task_array(map)
