"""``roadmap.build``: the module :mod:`roadmap.growing.build` (the same object)."""

import sys

from roadmap.growing import build

sys.modules[__name__] = build
