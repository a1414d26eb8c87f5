"""``mujoco.mjx``, imported once with its stdout notice kept out of users' output.

MJX prints a notice to stdout when its optional Warp backend is missing; the
library uses MJX's JAX backend, so the notice is noise. Modules that need MJX
call :func:`mjx` instead of importing it, so the first import, wherever it
happens, is the quiet one.
"""

from __future__ import annotations

import contextlib
import io
import sys

__all__ = ["mjx"]


def mjx():
    """The ``mujoco.mjx`` module (imported on the first call, quietly)."""
    module = sys.modules.get("mujoco.mjx")
    if module is None:
        with contextlib.redirect_stdout(io.StringIO()):
            import mujoco.mjx as module
    return module
