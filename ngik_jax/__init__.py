"""ngik_jax: natural-gradient inverse kinematics (xNES) on MuJoCo-MJX, batched in JAX.

The device side of the library: robot models, batched kinematics and contacts,
cost terms, task functions, optimizers and the batched solver. See the README
and ``docs/api.md`` for an overview and ``notebooks/`` for tutorials.

Importing the package is cheap and changes nothing process-wide: its
submodules and names (``ngik_jax.costs``, ``ngik_jax.Solver``...) are imported
on first use, so ``ngik_jax.errors`` and the host-only modules of
:mod:`roadmap` load without JAX. JAX's persistent compilation cache is turned
on only by :func:`enable_compilation_cache`. The one setting made on import is
documented and needed: where CPU devices are forced (``XLA_FLAGS``'s
``--xla_force_host_platform_device_count`` or ``JAX_NUM_CPU_DEVICES``) on a
machine with no more cores than devices, and neither ``PJRT_NPROC`` nor
``NPROC`` is set, ``PJRT_NPROC`` is set to the device count + 1 before any
JAX backend starts (jaxlib 0.10's batched LAPACK kernels deadlock otherwise;
see ``ngik_jax/_cpu_pool.py`` and ``docs/scaling.md``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ngik_jax._cache import enable_compilation_cache
from ngik_jax._cpu_pool import size_for_forced_devices as _size_cpu_pool
from ngik_jax._lazy import attach as _attach

# before any JAX backend starts: forced CPU devices need a larger XLA thread
# pool (jaxlib 0.10's batched LAPACK kernels deadlock otherwise, see _cpu_pool)
_size_cpu_pool()

__version__ = "0.1.0"

# submodules imported on first attribute access
_SUBMODULES = frozenset(
    {
        "collection",
        "contacts",
        "convex",
        "costs",
        "errors",
        "kinematics",
        "loading",
        "optimizers",
        "polish",
        "robot",
        "robots",
        "settings",
        "sharding",
        "solver",
        "tasks",
        "treefk",
        "world",
    }
)

# public name -> the submodule that defines it
_NAMES = {
    "Cost": "costs",
    "CostValue": "costs",
    "Term": "costs",
    "compose": "costs",
    "InvalidParameterError": "errors",
    "ModelError": "errors",
    "ModelMismatchError": "errors",
    "NGIKError": "errors",
    "PlanningError": "errors",
    "RoadmapFileError": "errors",
    "ShapeError": "errors",
    "SlowPathWarning": "errors",
    "HomeCollisionWarning": "errors",
    "NGIKWarning": "errors",
    "UnknownNameError": "errors",
    "Poses": "kinematics",
    "forward": "kinematics",
    "make_forward": "kinematics",
    "OPTIMIZERS": "optimizers",
    "make_optimizer": "optimizers",
    "minimize": "optimizers",
    "ContactPairs": "robot",
    "Coupling": "robot",
    "Robot": "robot",
    "RotationMotors": "robot",
    "load_robot": "loading",
    "PolishSettings": "polish",
    "polish_settings": "polish",
    "SearchSettings": "settings",
    "StopSettings": "settings",
    "BatchPlacement": "sharding",
    "batch_mesh": "sharding",
    "Problem": "solver",
    "SolveResult": "solver",
    "Solver": "solver",
    "solve": "solver",
    "TaskFn": "tasks",
    "World": "world",
    "default_world": "world",
    "move": "world",
}


__getattr__, __dir__ = _attach("ngik_jax", _NAMES, _SUBMODULES)


if TYPE_CHECKING:  # what type checkers and IDEs see: the eager imports
    from ngik_jax import collection, costs, optimizers, polish, robots, sharding, tasks
    from ngik_jax.costs import Cost, CostValue, Term, compose
    from ngik_jax.errors import (
        HomeCollisionWarning,
        InvalidParameterError,
        ModelError,
        ModelMismatchError,
        NGIKError,
        NGIKWarning,
        PlanningError,
        RoadmapFileError,
        ShapeError,
        SlowPathWarning,
        UnknownNameError,
    )
    from ngik_jax.kinematics import Poses, forward, make_forward
    from ngik_jax.loading import load_robot
    from ngik_jax.optimizers import OPTIMIZERS, make_optimizer, minimize
    from ngik_jax.polish import PolishSettings, polish_settings
    from ngik_jax.robot import ContactPairs, Coupling, Robot, RotationMotors
    from ngik_jax.settings import SearchSettings, StopSettings
    from ngik_jax.sharding import BatchPlacement, batch_mesh
    from ngik_jax.solver import Problem, Solver, SolveResult, solve
    from ngik_jax.tasks import TaskFn
    from ngik_jax.world import World, default_world, move

__all__ = [
    "OPTIMIZERS",
    "BatchPlacement",
    "ContactPairs",
    "Cost",
    "CostValue",
    "Coupling",
    "InvalidParameterError",
    "ModelError",
    "ModelMismatchError",
    "NGIKError",
    "PlanningError",
    "PolishSettings",
    "Poses",
    "Problem",
    "RoadmapFileError",
    "Robot",
    "RotationMotors",
    "SearchSettings",
    "ShapeError",
    "SlowPathWarning",
    "HomeCollisionWarning",
    "NGIKWarning",
    "SolveResult",
    "Solver",
    "StopSettings",
    "TaskFn",
    "Term",
    "UnknownNameError",
    "World",
    "batch_mesh",
    "collection",
    "compose",
    "costs",
    "default_world",
    "enable_compilation_cache",
    "forward",
    "load_robot",
    "make_forward",
    "make_optimizer",
    "minimize",
    "move",
    "optimizers",
    "polish",
    "polish_settings",
    "robots",
    "sharding",
    "solve",
    "tasks",
]
