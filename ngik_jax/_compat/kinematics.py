"""``ngik_jax.kinematics``: the module :mod:`ngik_jax.geometry.kinematics` (the same object)."""

import sys

from ngik_jax.geometry import kinematics

sys.modules[__name__] = kinematics
