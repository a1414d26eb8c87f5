"""Task-relevant roadmaps: the grower, the graph, its files, the planner, the paper's maps.

Stollenga et al., "Task-Relevant Roadmaps: A Framework for Humanoid Motion
Planning", IROS 2013, section IV. The host side (graph, files, A*) is NumPy,
SciPy and networkx; the grower and the edge checker run their NGIK solves and
collision checks on the device through :mod:`ngik_jax`. ``roadmap`` depends
on ``ngik_jax``, never the reverse.

Importing the package imports none of its modules: they load on first use
(``roadmap.Planner``, ``roadmap.grower``...), so the host-only modules
(:mod:`roadmap.graph`, :mod:`roadmap.validate`, :mod:`roadmap.io`,
:mod:`roadmap.planner`, :mod:`roadmap.trajectory`, :mod:`roadmap.plot` and
:mod:`roadmap.render` of saved maps) import
without JAX, and ``trm --help`` starts fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ngik_jax._lazy import attach as _attach

_SUBMODULES = frozenset(
    {
        "build",
        "checker",
        "cli",
        "connect",
        "console",
        "errors",
        "file_format",
        "file_safety",
        "graph",
        "grower",
        "io",
        "maps",
        "planner",
        "plot",
        "predict",
        "quality",
        "render",
        "settings",
        "spec",
        "spec_file",
        "state",
        "trajectory",
        "validate",
        "world_keys",
    }
)

# public name -> the module that defines it
_NAMES = {
    "BuildHooks": "build",
    "BuiltMap": "build",
    "OpenedMap": "build",
    "build_map": "build",
    "open_map": "build",
    "EdgeChecker": "checker",
    "map_checker": "checker",
    "segment_points": "checker",
    "world_key": "checker",
    "CROSS": "graph",
    "SCHEMA_VERSION": "graph",
    "EdgeOk": "graph",
    "Roadmap": "graph",
    "RoadmapMeta": "graph",
    "GrowSettings": "settings",
    "Grower": "grower",
    "GrowStats": "settings",
    "MapSpec": "spec",
    "grow": "grower",
    "map_building_term": "spec",
    "CHECKPOINT_VERSION": "io",
    "load": "io",
    "load_checkpoint": "io",
    "output_lock": "io",
    "roadmap_from_state": "io",
    "roadmap_to_state": "io",
    "save": "io",
    "save_checkpoint": "io",
    "MAPS": "maps",
    "map_spec": "maps",
    "far_goals": "planner",
    "far_nodes": "planner",
    "plan_first": "planner",
    "start_posture": "planner",
    "EdgeCheckFn": "planner",
    "Plan": "planner",
    "Planner": "planner",
    "PlanStats": "planner",
    "world_key_from_arrays": "world_keys",
    "MapQuality": "quality",
    "PlanQuality": "quality",
    "map_quality": "quality",
    "plan_quality": "quality",
    "map_plan_quality": "quality",
    "plan_report": "quality",
    "spread_points": "quality",
    "task_frame_position": "quality",
    "draw_map": "render",
    "draw_plan": "render",
    "animate": "render",
    "plot_map": "plot",
    "render_postures": "render",
    "densify": "trajectory",
    "time_parameterize": "trajectory",
}


__getattr__, __dir__ = _attach("roadmap", _NAMES, _SUBMODULES)


if TYPE_CHECKING:  # what type checkers and IDEs see: the eager imports
    from . import build, console, maps, render
    from .build import BuildHooks, BuiltMap, OpenedMap, build_map, open_map
    from .checker import EdgeChecker, map_checker, segment_points, world_key
    from .graph import CROSS, SCHEMA_VERSION, EdgeOk, Roadmap, RoadmapMeta
    from .grower import Grower, grow
    from .io import (
        CHECKPOINT_VERSION,
        load,
        load_checkpoint,
        output_lock,
        roadmap_from_state,
        roadmap_to_state,
        save,
        save_checkpoint,
    )
    from .maps import MAPS, map_spec
    from .planner import EdgeCheckFn, Plan, Planner, PlanStats, far_goals, far_nodes, plan_first, start_posture
    from .plot import plot_map
    from .quality import (
        MapQuality,
        PlanQuality,
        map_plan_quality,
        map_quality,
        plan_quality,
        plan_report,
        spread_points,
        task_frame_position,
    )
    from .render import animate, draw_map, draw_plan, render_postures
    from .settings import GrowSettings, GrowStats
    from .spec import MapSpec, map_building_term
    from .trajectory import densify, time_parameterize
    from .world_keys import world_key_from_arrays

__all__ = [
    "CHECKPOINT_VERSION",
    "CROSS",
    "MAPS",
    "SCHEMA_VERSION",
    "BuildHooks",
    "BuiltMap",
    "EdgeCheckFn",
    "EdgeChecker",
    "EdgeOk",
    "GrowSettings",
    "GrowStats",
    "Grower",
    "MapQuality",
    "MapSpec",
    "OpenedMap",
    "Plan",
    "PlanQuality",
    "PlanStats",
    "Planner",
    "Roadmap",
    "RoadmapMeta",
    "animate",
    "build",
    "build_map",
    "console",
    "densify",
    "draw_map",
    "draw_plan",
    "far_goals",
    "far_nodes",
    "grow",
    "load",
    "load_checkpoint",
    "map_building_term",
    "map_checker",
    "map_plan_quality",
    "map_quality",
    "map_spec",
    "maps",
    "open_map",
    "output_lock",
    "plan_first",
    "plan_quality",
    "plan_report",
    "plot_map",
    "render",
    "render_postures",
    "roadmap_from_state",
    "roadmap_to_state",
    "save",
    "save_checkpoint",
    "segment_points",
    "spread_points",
    "start_posture",
    "task_frame_position",
    "time_parameterize",
    "world_key",
    "world_key_from_arrays",
]
