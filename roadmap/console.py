"""Console helpers of ``trm`` and of scripts: progress bars from the library's hooks, one-line warnings.

The library reports progress through plain callbacks (``grow(progress=f)``,
``EdgeChecker.check(..., progress=g)``, :class:`~roadmap.build.BuildHooks`);
this module turns them into tqdm bars on stderr, as ``trm`` draws them:

>>> from roadmap import build, console                       # doctest: +SKIP
>>> build.build_map("reach", "out", hooks=console.build_hooks())   # doctest: +SKIP

Importing it imports neither JAX nor tqdm (``trm --help`` starts fast).
"""

from __future__ import annotations

import contextlib
import io
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = [
    "build_hooks",
    "ignoring_interrupts",
    "one_line_warnings",
    "progress_bar",
    "quiet_imports",
    "reporting",
    "say",
    "ticking",
    "with_bar",
]


def say(text: str) -> None:
    """Print one line on stderr, at once."""
    print(text, file=sys.stderr, flush=True)


def progress_bar(enabled: bool, **kw: Any):
    """A tqdm bar on stderr (disabled, drawing nothing, where not ``enabled``); ``kw``: tqdm's arguments."""
    from tqdm.auto import tqdm

    return tqdm(disable=not enabled, file=sys.stderr, dynamic_ncols=True, **kw)


@contextlib.contextmanager
def ticking(bar: Any, every: float = 0.5) -> Iterator[Any]:
    """Keep a bar's clock running while a long call (a compile) gives no updates."""
    done = threading.Event()

    def tick() -> None:
        while not done.wait(every):
            bar.refresh()

    thread = threading.Thread(target=tick, daemon=True)
    if not bar.disable:
        thread.start()
    try:
        yield bar
    finally:
        done.set()
        if thread.is_alive():
            thread.join()


@contextlib.contextmanager
def reporting(enabled: bool, desc: str, unit: str, checker: Any = None) -> Iterator[Callable[[int, int], None] | None]:
    """A ``progress(done, total)`` callback drawing a bar, opened at its first report and
    closed with the block (None where not ``enabled``).

    Args:
      enabled: draw anything.
      desc, unit: the bar's description and unit.
      checker: an :class:`~roadmap.EdgeChecker`: while it has not compiled
        (``n_traces == 0``), the bar says it is compiling.
    """
    with contextlib.ExitStack() as stack:
        bar = None

        def report(done: int, total: int) -> None:
            nonlocal bar
            if bar is None:
                bar = stack.enter_context(progress_bar(True, total=total, desc=desc, unit=unit, leave=False))
                stack.enter_context(ticking(bar))
                if checker is not None and checker.n_traces == 0:
                    bar.set_postfix_str("compiling the edge checker")
                return
            bar.set_postfix_str("")
            bar.update(done - bar.n)

        yield report if enabled else None


def with_bar(check: Callable[..., Any], checker: Any, enabled: bool, desc: str) -> Callable[..., Any]:
    """``check`` (an edge check taking ``progress=``: the checker, its ``check`` or a
    partial of it) drawing a bar per call; the first call's compile shows on it."""
    if not enabled:
        return check

    def run(*args: Any) -> Any:
        with reporting(True, desc, "edge", checker) as report:
            return check(*args, progress=report)

    return run


def build_hooks(enabled: bool = True, message: Callable[[str], Any] | None = say):
    """:class:`~roadmap.build.BuildHooks` drawing ``trm build``'s bars: a ticking one
    while the first round compiles, the grower's per round, one while the nodes are
    joined; ``message`` gets the build's one-line announcement."""
    from .growing.build import BuildHooks

    def first_round() -> contextlib.ExitStack:
        bar = progress_bar(
            enabled,
            total=None,
            desc="compiling the NGIK solver and growing round 1",
            bar_format="{desc}: {elapsed}",
        )
        stack = contextlib.ExitStack()
        stack.enter_context(bar)
        stack.enter_context(ticking(bar))
        return stack

    return BuildHooks(
        message=message,
        first_round=first_round,
        rounds=enabled,
        edge_check=lambda check, checker: with_bar(check, checker, enabled, "joining nodes"),
    )


@contextlib.contextmanager
def one_line_warnings(warn: Callable[[str], Any]) -> Iterator[None]:
    """Show the library's warnings (:class:`~ngik_jax.errors.NGIKWarning`: a home
    posture in collision, a model on MJX's slow path) through ``warn``, once per
    message; other warnings as before."""
    import warnings

    from ngik_jax.errors import NGIKWarning

    shown: set[str] = set()
    with warnings.catch_warnings():
        previous = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if not issubclass(category, NGIKWarning):
                return previous(message, category, filename, lineno, file, line)
            if str(message) not in shown:
                shown.add(str(message))
                warn(str(message))

        warnings.showwarning = show
        warnings.simplefilter("always", NGIKWarning)
        yield


@contextlib.contextmanager
def quiet_imports() -> Iterator[None]:
    """Swallow the 'Failed to import warp' lines ``mujoco.mjx`` prints on import (the rest is printed)."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        yield
    for line in buf.getvalue().splitlines():
        if "import warp" not in line and "import mujoco_warp" not in line:
            print(line)


@contextlib.contextmanager
def ignoring_interrupts() -> Iterator[None]:
    """SIGINT ignored for the block (main thread only; the previous handler is restored after)."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
