"""``roadmap.spec``: the module :mod:`roadmap.growing.spec` (the same object)."""

import sys

from roadmap.growing import spec

sys.modules[__name__] = spec
