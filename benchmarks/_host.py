"""What a benchmark's figures were measured on, for its JSON.

The CPU model matters beyond speed: the same seed grows different maps on
different CPUs (the last bits of a cost differ and the search turns them into
a different sample), so a figure needs its machine. ``jax`` is imported when
called, after a script has set its XLA flags.
"""

from __future__ import annotations

import os
import platform


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo`` on Linux), else what ``platform`` knows."""
    fallback = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            return next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), fallback)
    except OSError:
        return fallback


def host_info() -> dict:
    """``cpu`` (model), ``cpu_count`` and ``jax_version``."""
    import jax

    return dict(cpu=cpu_model(), cpu_count=os.cpu_count(), jax_version=jax.__version__)
