"""World keys: a compact hashable key of a world's arrays, shared by the planner and the edge checker.

The planner caches edge validity per world; a key names the world an edge was
checked in. Host-only (NumPy), no JAX.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from ngik_jax.errors import InvalidParameterError

__all__ = ["world_key_from_arrays"]


def world_key_from_arrays(*arrays: Any) -> bytes:
    """A compact hashable key identifying a world from its arrays.

    Args:
      *arrays: array-likes describing the world (e.g. obstacle poses (K, 7)
        and sizes); their dtypes, shapes and exact bytes all count.

    Returns:
      A 32-byte SHA-256 digest: equal arrays give equal keys, any change of
      a value gives another key.

    Example:
      >>> obstacle = np.array([[0.3, 0.0, 0.1]])
      >>> key = world_key_from_arrays(obstacle)
      >>> key == world_key_from_arrays(obstacle.copy()), key == world_key_from_arrays(obstacle + 0.01)
      (True, False)
      >>> len(key)
      32
    """
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        if a.dtype.hasobject:
            raise InvalidParameterError("world arrays must not be object arrays")
        h.update(f"{a.dtype.str}{a.shape};".encode())
        h.update(a.tobytes())
    return h.digest()
