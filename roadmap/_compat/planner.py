"""``roadmap.planner``: the module :mod:`roadmap.planning.planner` (the same object)."""

import sys

from roadmap.planning import planner

sys.modules[__name__] = planner
