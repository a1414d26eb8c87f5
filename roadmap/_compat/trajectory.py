"""``roadmap.trajectory``: the module :mod:`roadmap.planning.trajectory` (the same object)."""

import sys

from roadmap.planning import trajectory

sys.modules[__name__] = trajectory
