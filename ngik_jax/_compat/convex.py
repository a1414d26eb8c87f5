"""``ngik_jax.convex``: the module :mod:`ngik_jax.geometry.convex` (the same object)."""

import sys

from ngik_jax.geometry import convex

sys.modules[__name__] = convex
