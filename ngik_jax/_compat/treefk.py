"""``ngik_jax.treefk``: the module :mod:`ngik_jax.geometry.treefk` (the same object)."""

import sys

from ngik_jax.geometry import treefk

sys.modules[__name__] = treefk
