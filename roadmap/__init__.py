"""Task-relevant roadmaps: the grower, the graph, its files, the planner, the paper's maps.

Stollenga et al., "Task-Relevant Roadmaps: A Framework for Humanoid Motion
Planning", IROS 2013, section IV. The host side (graph, files, A*) is NumPy,
SciPy and networkx; the grower and the edge checker run their NGIK solves and
collision checks on the device through :mod:`ngik_jax`. ``roadmap`` depends
on ``ngik_jax``, never the reverse.

The folders follow the data: :mod:`roadmap.growing` (what map to grow and
how, the grower, the build end to end), :mod:`roadmap.storing` (the graph,
its connect strategies, its files), :mod:`roadmap.planning` (edge checks in
the current world, A*, timing) and :mod:`roadmap.looking` (quality figures,
plots, pictures); the ``trm`` command (``cli``, ``console``) and the errors
sit at the top. Every module keeps its short path too (``roadmap.grower``,
``roadmap.io``...: the same module object, from ``_compat/``).

Importing the package imports none of its modules: they load on first use
(``roadmap.Planner``, ``roadmap.grower``...), so the host-only modules
(:mod:`roadmap.graph`, :mod:`roadmap.validate`, :mod:`roadmap.io`,
:mod:`roadmap.planner`, :mod:`roadmap.trajectory`, :mod:`roadmap.plot` and
:mod:`roadmap.render` of saved maps) import
without JAX, and ``trm --help`` starts fast.
"""

from __future__ import annotations

import os as _os
from typing import TYPE_CHECKING

from ngik_jax._lazy import attach as _attach

# the modules' short paths (roadmap.grower for roadmap.growing.grower...), see _compat/__init__.py
__path__.append(_os.path.join(_os.path.dirname(__file__), "_compat"))

# the public names and __all__ are the imports below, read on first use (ngik_jax._lazy);
# every other module (roadmap.grower, roadmap.cli...) loads on first attribute access too
__getattr__, __dir__ = _attach(__name__, __file__)

if TYPE_CHECKING:  # the public names, written once: what type checkers see, and the lazy table
    from . import console
    from .errors import ModelMismatchError, PlanningError, RoadmapFileError
    from .growing import build, maps
    from .growing.build import BuildHooks, BuiltMap, OpenedMap, build_map, open_map
    from .growing.grower import Grower, grow
    from .growing.maps import MAPS, map_spec
    from .growing.settings import GrowSettings, GrowStats
    from .growing.spec import MapSpec, map_building_term
    from .looking import render
    from .looking.plot import plot_map
    from .looking.quality import (
        MapQuality,
        PlanQuality,
        map_plan_quality,
        map_quality,
        plan_quality,
        plan_report,
        spread_points,
        task_frame_position,
    )
    from .looking.render import animate, draw_map, draw_plan, render_postures
    from .planning.checker import EdgeChecker, map_checker, segment_points, world_key
    from .planning.planner import EdgeCheckFn, Plan, Planner, PlanStats, far_goals, far_nodes, plan_first, start_posture
    from .planning.trajectory import densify, time_parameterize
    from .planning.world_keys import world_key_from_arrays
    from .storing.graph import CROSS, SCHEMA_VERSION, EdgeOk, Roadmap, RoadmapMeta
    from .storing.io import (
        CHECKPOINT_VERSION,
        load,
        load_checkpoint,
        output_lock,
        roadmap_from_state,
        roadmap_to_state,
        save,
        save_checkpoint,
    )
