"""``ngik_jax._frames``: the module :mod:`ngik_jax.geometry._frames` (the same object)."""

import sys

from ngik_jax.geometry import _frames

sys.modules[__name__] = _frames
