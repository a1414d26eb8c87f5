"""``roadmap.world_keys``: the module :mod:`roadmap.planning.world_keys` (the same object)."""

import sys

from roadmap.planning import world_keys

sys.modules[__name__] = world_keys
