"""A larger XLA CPU thread pool when host devices are forced (jaxlib 0.10 deadlock).

jaxlib 0.10's CPU LAPACK kernels (``eigh`` = ``lapack_ssyevd_ffi``, the LU of
``slogdet``, Cholesky, ...) split a batch of matrices into chunks, schedule
the chunks on XLA's intra-op thread pool and block the calling pool thread
until they are done (``jax::ParallelBatchMap`` -> ``BlockingCounter::Wait``).
When every pool thread is such a caller, nothing is left to run the chunks: a
deadlock with every thread idle and the main thread in ``BlockUntilReady``.

The pool has one thread per core. With
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` a sharded xNES solve
runs N device programs at once, and each reaches its batched ``eigh`` in the
same generation (the devices step together), so N >= cores can hang: seen with
``benchmarks/scaling.py``'s iCub grower on 2 forced devices of a 2-core
machine (gdb: both ``tf_XLAEigen`` threads in ``ParallelBatchMap`` under
``lapack_ssyevd_ffi``), and with a plain sharded loop over a batched
``jnp.linalg.eigh``. One device alone does not block the whole pool this way
(on two or more cores): its program runs one such kernel at a time, and the
other threads run the chunks. The same ``ParallelBatchMap`` path is discussed
in jax-ml/jax#39292 and PR #39383 (there as OpenBLAS oversubscription).

JAX sizes the pool once, when it creates its CPU client, from the environment
variable ``PJRT_NPROC`` (else the core count). :func:`size_for_forced_devices`
sets ``PJRT_NPROC=N+1`` before that, so one thread is always free; it runs on
``import ngik_jax`` and so only helps if no JAX backend was started before
(``jax.devices()`` and the like). It does nothing when devices are not forced,
when ``PJRT_NPROC`` or ``NPROC`` is already set, or when there are more cores
than forced devices.
"""

from __future__ import annotations

import os
import re

__all__ = ["forced_host_devices", "size_for_forced_devices"]

_FLAG = re.compile(r"--xla_force_host_platform_device_count=(\d+)")


def forced_host_devices(environ=None) -> int:
    """The CPU device count forced by ``XLA_FLAGS`` or ``JAX_NUM_CPU_DEVICES`` (0: none)."""
    env = os.environ if environ is None else environ
    counts = [int(m) for m in _FLAG.findall(env.get("XLA_FLAGS", ""))]
    n = counts[-1] if counts else 0
    try:
        n = max(n, int(env.get("JAX_NUM_CPU_DEVICES", "0")))
    except ValueError:
        pass
    return n


def size_for_forced_devices(environ=None, cores: int | None = None) -> int | None:
    """Set ``PJRT_NPROC`` to the forced device count + 1 where the pool would be too small.

    Args:
      environ: the environment to read and change (default ``os.environ``).
      cores: the core count (default ``len(os.sched_getaffinity(0))``).

    Returns:
      The value set, or None when nothing was changed.
    """
    env = os.environ if environ is None else environ
    n = forced_host_devices(env)
    if n < 2 or env.get("PJRT_NPROC") or env.get("NPROC"):
        return None
    if cores is None:
        try:
            cores = len(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            cores = os.cpu_count() or 1
    if cores > n:
        return None
    env["PJRT_NPROC"] = str(n + 1)
    return n + 1
