"""Spread a batch of independent problems over devices with JAX's own sharding.

A batched solve is embarrassingly parallel along its problem axis: problem
``i`` never reads problem ``j``'s data. :class:`BatchPlacement` lays every
batched input out along a one-axis device mesh (``jax.sharding.Mesh`` with
the axis :data:`BATCH_AXIS`, ``NamedSharding(mesh, P("batch"))``), pads the
batch to a multiple of the device count, replicates what all problems share,
and brings results back to the host as NumPy. ``jax.jit`` then partitions the
compiled solve over the mesh (GSPMD): every device runs its slice of the
problems x population postures, and the only communication is the loop's
"is any problem still running" test once per generation.

The same code runs on one device, on all GPUs of a host, and on several
hosts: call :func:`jax.distributed.initialize` in every process first (one
process per host, same program, same seed); ``jax.devices()`` then lists the
devices of all hosts, inputs are placed with
:func:`jax.make_array_from_callback` (each process supplies its own shards),
and results are gathered with
:func:`jax.experimental.multihost_utils.process_allgather`, so every process
sees every result and host-side code (the grower) stays identical on all of
them.

>>> import jax, numpy as np
>>> from ngik_jax.sharding import BatchPlacement
>>> place = BatchPlacement(jax.devices()[:1])
>>> x = place.put(np.arange(6.0).reshape(3, 2), 3)
>>> place.gather(x * 2, 3)
array([[ 0.,  2.],
       [ 4.,  6.],
       [ 8., 10.]])
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ngik_jax.errors import InvalidParameterError

__all__ = ["BATCH_AXIS", "BatchPlacement", "batch_mesh", "bucket_size", "pad_rows", "resolve_devices"]

BATCH_AXIS = "batch"
"""Name of the mesh axis that the problem batch is split along."""


def resolve_devices(devices: Any = "auto") -> list:
    """The devices a batch is spread over.

    Args:
      devices: ``"auto"`` or None: every device of the default backend
        (``jax.devices()``: all hosts' after :func:`jax.distributed.initialize`);
        an int ``k``: the first ``k`` of them (with several processes, the
        first ``k / processes`` of each, ``k`` a multiple of the process
        count); a sequence of :class:`jax.Device`; or a one-axis
        :class:`jax.sharding.Mesh`. With several processes every process
        must own some of the devices: it runs the same program.

    Returns:
      The list of devices.

    Raises:
      InvalidParameterError: an unknown spelling, a count out of range (or,
        with several processes, not a multiple of their number), an empty
        list, non-devices, a mesh with more than one axis, or devices that
        leave a process out.
    """
    if devices is None or (isinstance(devices, str) and devices == "auto"):
        return list(jax.devices())
    if isinstance(devices, str):
        raise InvalidParameterError(
            f"devices must be 'auto', a count, a list of jax devices or a Mesh, got {devices!r}"
        )
    if isinstance(devices, Mesh):
        if devices.devices.ndim != 1:
            raise InvalidParameterError(f"a batch mesh has one axis, got axes {devices.axis_names}")
        out = list(devices.devices.ravel())
        _check_every_process(out, jax.process_count())
        return out
    if isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        avail = jax.devices()
        if not 1 <= int(devices) <= len(avail):
            raise InvalidParameterError(f"devices={int(devices)}: this process sees {len(avail)} device(s)")
        return _first_of_each_process(avail, int(devices), jax.process_count())
    try:
        out = list(devices)
    except TypeError:
        raise InvalidParameterError(
            f"devices must be 'auto', a count, a list of jax devices or a Mesh, got {type(devices).__name__}"
        ) from None
    if not out:
        raise InvalidParameterError("devices is empty")
    if not all(isinstance(d, jax.Device) for d in out):
        raise InvalidParameterError("devices must be jax.Device objects (see jax.devices())")
    if len({id(d) for d in out}) != len(out):
        raise InvalidParameterError("devices lists a device twice")
    _check_every_process(out, jax.process_count())
    return out


def _first_of_each_process(avail: list, k: int, n_proc: int) -> list:
    """``k`` devices: all from this process alone, or ``k / n_proc`` from each of ``n_proc`` processes.

    With several processes (:func:`jax.distributed.initialize`) every process
    runs the same program and must own part of its mesh, so a count is split
    evenly over the processes (the first devices of each).
    """
    if n_proc == 1:
        return list(avail[:k])
    if k % n_proc:
        raise InvalidParameterError(
            f"devices={k}: with {n_proc} processes a device count must be a multiple of "
            f"{n_proc} (every process takes an equal share of the batch)"
        )
    by_process: dict[int, list] = {}
    for d in avail:
        by_process.setdefault(d.process_index, []).append(d)
    share = k // n_proc
    if any(len(ds) < share for ds in by_process.values()) or len(by_process) != n_proc:
        raise InvalidParameterError(
            f"devices={k}: needs {share} device(s) on each of {n_proc} processes, they have "
            f"{sorted(len(ds) for ds in by_process.values())}"
        )
    return [d for p in sorted(by_process) for d in by_process[p][:share]]


def _check_every_process(devices: list, n_proc: int) -> None:
    """Refuse a device list that leaves a process out (it could not take part in the program)."""
    if n_proc == 1:
        return
    missing = sorted(set(range(n_proc)) - {d.process_index for d in devices})
    if missing:
        raise InvalidParameterError(
            f"devices must include devices of every process (of {n_proc}); none of process(es) {missing}"
        )


def batch_mesh(devices: Any = "auto") -> Mesh:
    """A one-axis mesh (axis :data:`BATCH_AXIS`) over ``devices`` (see :func:`resolve_devices`)."""
    if isinstance(devices, Mesh) and devices.axis_names == (BATCH_AXIS,):
        return devices
    return Mesh(np.asarray(resolve_devices(devices), dtype=object), (BATCH_AXIS,))


def bucket_size(n: int) -> int:
    """The batch size a batch of ``n`` is padded to, so that nearby sizes share one compiled program.

    Sizes up to 8 stay as they are; above, ``n`` is rounded up to the next
    of ``{4, 5, 6, 7} * 2**k`` (10, 12, 14, 16, 20, 24, 28, 32, 40, ...): four
    programs per doubling, at most a quarter of a batch padding.

    >>> [bucket_size(n) for n in (1, 8, 9, 17, 100, 1000)]
    [1, 8, 10, 20, 112, 1024]
    """
    n = int(n)
    if n <= 8:
        return max(n, 1)
    k = (n - 1).bit_length() - 3  # n - 1 in [4 * 2**k, 8 * 2**k)
    return -(-n // (1 << k)) * (1 << k)


def pad_rows(a: np.ndarray, m: int) -> np.ndarray:
    """A host array's leading axis padded to ``m`` rows by repeating its last (padding problems are real ones)."""
    return a if len(a) >= m else np.concatenate([a, np.repeat(a[-1:], m - len(a), axis=0)])


class BatchPlacement:
    """Places batched inputs along a device mesh and brings results home.

    Args:
      devices: see :func:`resolve_devices`.
      buckets: pad every batch to :func:`bucket_size` (then to a multiple of
        the device count), so that a batch of a new size within a bucket runs
        the program compiled for the bucket. Off: to the device count only.

    Attributes:
      mesh: the one-axis :class:`~jax.sharding.Mesh`.
      n_devices: how many devices share a batch.
      buckets: whether batches are padded to buckets.
    """

    def __init__(self, devices: Any = "auto", *, buckets: bool = False):
        self.buckets = bool(buckets)
        self.mesh = batch_mesh(devices)
        self.n_devices = int(self.mesh.devices.size)
        self.batched = NamedSharding(self.mesh, P(BATCH_AXIS))
        self.replicated = NamedSharding(self.mesh, P())

    def __repr__(self) -> str:
        kinds = sorted({d.platform for d in self.mesh.devices.ravel()})
        return f"BatchPlacement({self.n_devices} device(s), {'/'.join(kinds)})"

    def padded(self, n: int) -> int:
        """The batch size ``n`` (its :func:`bucket_size` with ``buckets``) rounded up to a multiple of the device count."""
        k = self.n_devices
        n = bucket_size(n) if self.buckets else int(n)
        return -(-n // k) * k

    def put(self, tree: Any, n: int) -> Any:
        """Lay out a pytree of (n, ...) host arrays along the mesh.

        The batch is padded to :meth:`padded` ``(n)`` by repeating its last
        row (padding problems are real, finite problems whose results are
        dropped by :meth:`gather`). Typed PRNG key arrays are supported.
        """
        m = self.padded(n)

        def one(x):
            if jax.dtypes.issubdtype(getattr(x, "dtype", None), jax.dtypes.prng_key):
                impl = jax.random.key_impl(x)
                data = one(jax.random.key_data(x))
                return jax.random.wrap_key_data(data, impl=impl)
            single = self.n_devices == 1 and jax.process_count() == 1
            if single and isinstance(x, jax.Array) and x.ndim and x.shape[0] == n == m:
                return jax.device_put(x, self.mesh.devices.ravel()[0])  # no host round trip
            a = np.asarray(x)
            if a.ndim == 0 or a.shape[0] != n:
                raise InvalidParameterError(f"a batched input needs a leading axis of {n}, got shape {a.shape}")
            a = pad_rows(a, m)
            if single:
                return jax.device_put(a, self.mesh.devices.ravel()[0])
            return jax.make_array_from_callback(a.shape, self.batched, lambda idx: a[idx], dtype=a.dtype)

        return jax.tree_util.tree_map(one, tree)

    def replicate(self, tree: Any) -> Any:
        """Copy a pytree of arrays shared by all problems onto every device."""
        if self.n_devices == 1 and jax.process_count() == 1:
            return jax.device_put(tree, self.mesh.devices.ravel()[0])

        def one(x):
            a = np.asarray(x)
            return jax.make_array_from_callback(a.shape, self.replicated, lambda idx: a[idx], dtype=a.dtype)

        return jax.tree_util.tree_map(one, tree)

    def gather(self, tree: Any, n: int) -> Any:
        """Results as NumPy on the host (every process gets all), padding dropped."""

        def one(x):
            if isinstance(x, jax.Array) and not x.is_fully_addressable:
                if x.is_fully_replicated:
                    x = x.addressable_data(0)
                else:
                    from jax.experimental import multihost_utils

                    x = multihost_utils.process_allgather(x, tiled=True)
            return np.asarray(x)[:n]

        return jax.tree_util.tree_map(one, tree)
