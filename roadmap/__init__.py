"""Task-relevant roadmaps on the host: the graph, its files, and the planner.

Stollenga et al., "Task-Relevant Roadmaps: A Framework for Humanoid Motion
Planning", IROS 2013, section IV. Pure NumPy/SciPy/networkx: importing
``roadmap`` never imports jax. The grower (filling maps with NGIK postures)
and the device-side edge checker plug in through the ``edge_ok`` /
``edge_checker`` callables.
"""

from .graph import CROSS, SCHEMA_VERSION, EdgeOk, Roadmap, RoadmapMeta
from .io import (
    CHECKPOINT_VERSION,
    load,
    load_checkpoint,
    roadmap_from_state,
    roadmap_to_state,
    save,
    save_checkpoint,
)
from .planner import EdgeChecker, Plan, Planner, PlanStats, world_key_from_arrays
from .trajectory import densify, time_parameterize

__all__ = [
    "CHECKPOINT_VERSION",
    "CROSS",
    "SCHEMA_VERSION",
    "EdgeChecker",
    "EdgeOk",
    "Plan",
    "PlanStats",
    "Planner",
    "Roadmap",
    "RoadmapMeta",
    "densify",
    "load",
    "load_checkpoint",
    "roadmap_from_state",
    "roadmap_to_state",
    "save",
    "save_checkpoint",
    "time_parameterize",
    "world_key_from_arrays",
]
