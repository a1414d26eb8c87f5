"""``roadmap.graph``: the module :mod:`roadmap.storing.graph` (the same object)."""

import sys

from roadmap.storing import graph

sys.modules[__name__] = graph
