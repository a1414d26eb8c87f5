"""The roadmap's exceptions, under the library's base :class:`~ngik_jax.NGIKError`.

Each also derives from the closest built-in exception, as the core
package's do (:mod:`ngik_jax.errors`, where the argument errors every layer
raises live: :class:`~ngik_jax.errors.InvalidParameterError`,
:class:`~ngik_jax.errors.ShapeError`, :class:`~ngik_jax.errors.UnknownNameError`).
``ngik_jax.RoadmapFileError``, ``ngik_jax.ModelMismatchError`` and
``ngik_jax.PlanningError`` (and the same names of :mod:`ngik_jax.errors`) are
these classes, kept there for code written before they moved.

A build stopped by Ctrl-C or SIGTERM raises :class:`roadmap.grower.GrowInterrupted`,
a ``KeyboardInterrupt`` (not an ``NGIKError``: code that does not know it
stops as on any Ctrl-C).

This module imports nothing but :mod:`ngik_jax.errors` (no JAX).
"""

from __future__ import annotations

from ngik_jax.errors import NGIKError

__all__ = ["ModelMismatchError", "PlanningError", "RoadmapFileError"]


class RoadmapFileError(NGIKError, OSError):
    """A roadmap or checkpoint file is truncated, corrupt, foreign or of another schema."""


class ModelMismatchError(NGIKError, ValueError):
    """A roadmap was built for another robot model than the one it is used with."""


class PlanningError(NGIKError, RuntimeError):
    """A planning query cannot be answered (empty map, unreachable goal...)."""
