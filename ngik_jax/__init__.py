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

import os as _os
from typing import TYPE_CHECKING

from ngik_jax._cpu_pool import size_for_forced_devices as _size_cpu_pool
from ngik_jax._lazy import attach as _attach

# before any JAX backend starts: forced CPU devices need a larger XLA thread
# pool (jaxlib 0.10's batched LAPACK kernels deadlock otherwise, see _cpu_pool)
_size_cpu_pool()

__version__ = "0.1.0"

# the geometry modules' short paths (ngik_jax.contacts for ngik_jax.geometry.contacts...), see _compat/__init__.py
__path__.append(_os.path.join(_os.path.dirname(__file__), "_compat"))

# the public names and __all__ are the imports below, read on first use (ngik_jax._lazy);
# every other submodule (ngik_jax.robot, ngik_jax.kinematics...) loads on first attribute access too
__getattr__, __dir__ = _attach(__name__, __file__)

if TYPE_CHECKING:  # the public names, written once: what type checkers see, and the lazy table
    from ngik_jax import collection, costs, geometry, optimizers, polish, robots, sharding, tasks
    from ngik_jax._cache import enable_compilation_cache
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
    from ngik_jax.geometry.kinematics import Poses, forward, make_forward
    from ngik_jax.loading import load_robot
    from ngik_jax.optimizers import OPTIMIZERS, make_optimizer, minimize
    from ngik_jax.polish import PolishSettings, polish_settings
    from ngik_jax.robot import ContactPairs, Coupling, Robot, RotationMotors
    from ngik_jax.settings import SearchSettings, StopSettings
    from ngik_jax.sharding import BatchPlacement, batch_mesh
    from ngik_jax.solver import Problem, Solver, SolveResult, solve
    from ngik_jax.tasks import TaskFn
    from ngik_jax.world import World, default_world, move
