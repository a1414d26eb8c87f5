"""``roadmap.maps``: the module :mod:`roadmap.growing.maps` (the same object)."""

import sys

from roadmap.growing import maps

sys.modules[__name__] = maps
