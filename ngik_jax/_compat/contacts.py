"""``ngik_jax.contacts``: the module :mod:`ngik_jax.geometry.contacts` (the same object)."""

import sys

from ngik_jax.geometry import contacts

sys.modules[__name__] = contacts
