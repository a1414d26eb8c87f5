"""``ngik_jax._mjx``: the module :mod:`ngik_jax.geometry._mjx` (the same object)."""

import sys

from ngik_jax.geometry import _mjx

sys.modules[__name__] = _mjx
