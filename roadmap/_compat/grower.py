"""``roadmap.grower``: the module :mod:`roadmap.growing.grower` (the same object)."""

import sys

from roadmap.growing import grower

sys.modules[__name__] = grower
