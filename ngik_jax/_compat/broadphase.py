"""``ngik_jax.broadphase``: the module :mod:`ngik_jax.geometry.broadphase` (the same object)."""

import sys

from ngik_jax.geometry import broadphase

sys.modules[__name__] = broadphase
