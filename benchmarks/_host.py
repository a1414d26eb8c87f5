"""What a benchmark's figures were measured on, and how, for its JSON.

Every benchmark writes :func:`provenance` into its result under the key
``provenance`` (the commit, whether the tree had uncommitted changes, the
device, the exact command, the date); ``benchmarks/docs_tables.py`` reads it
to say when a quoted figure is older than the code it measures.

The CPU model matters beyond speed: the same seed grows different maps on
different CPUs (the last bits of a cost differ and the search turns them into
a different sample), so a figure needs its machine. ``jax`` is imported when
called, after a script has set its XLA flags.
"""

from __future__ import annotations

import datetime
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: environment variables that change what a benchmark measures; recorded in the command when set
_ENV = ("XLA_FLAGS", "JAX_PLATFORMS", "CUDA_VISIBLE_DEVICES", "JAX_ENABLE_X64", "NGIK_JAX_CACHE")


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo`` on Linux), else what ``platform`` knows."""
    fallback = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            return next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), fallback)
    except OSError:
        return fallback


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def git_state() -> tuple[str | None, bool | None]:
    """(HEAD's full commit, whether tracked files differ from it); ``(None, None)`` without git.

    ``$NGIK_BENCH_COMMIT``, where set, names the commit instead (its
    dirtiness then unknown): for a tree copied to another machine without its
    history, or with a stale one (the GPU machines get the working tree over
    an older ``.git``).
    """
    given = os.environ.get("NGIK_BENCH_COMMIT")
    if given:
        full = _git("rev-parse", "--verify", "--quiet", f"{given}^{{commit}}")
        return (full or given), None
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return None, None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return commit, (bool(status) if status is not None else None)


def command_line(argv: list[str] | None = None) -> str:
    """The command that ran this process, as typed from the repository root (set environment first)."""
    argv = list(sys.argv if argv is None else argv)
    script = Path(argv[0]) if argv else Path("?")
    try:
        script = script.resolve().relative_to(ROOT)
    except (ValueError, OSError):
        pass
    env = [f"{k}={shlex.quote(os.environ[k])}" for k in _ENV if os.environ.get(k)]
    return " ".join([*env, "python", shlex.join([str(script), *argv[1:]])])


def device_description() -> str:
    """JAX's devices (``"gpu: 1 x NVIDIA H200"``) and the host's CPU model and cores."""
    import jax

    devs = jax.devices()
    kinds = sorted({getattr(d, "device_kind", d.platform) for d in devs})
    return f"{devs[0].platform}: {len(devs)} x {', '.join(kinds)}; host {cpu_model()}, {os.cpu_count()} cores"


def provenance(argv: list[str] | None = None, device: str | None = None) -> dict:
    """``commit``, ``dirty``, ``command``, ``device``, ``date`` (UTC) of this measurement.

    ``device`` overrides :func:`device_description` (which imports JAX and
    starts its backend): a parent process that times children passes theirs.
    """
    commit, dirty = git_state()
    return dict(
        commit=commit,
        dirty=dirty,
        command=command_line(argv),
        device=device or device_description(),
        date=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    )


def host_info() -> dict:
    """``cpu`` (model), ``cpu_count``, ``jax_version`` and ``provenance`` (see :func:`provenance`)."""
    import jax

    return dict(cpu=cpu_model(), cpu_count=os.cpu_count(), jax_version=jax.__version__, provenance=provenance())
