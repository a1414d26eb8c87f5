"""``roadmap.checker``: the module :mod:`roadmap.planning.checker` (the same object)."""

import sys

from roadmap.planning import checker

sys.modules[__name__] = checker
