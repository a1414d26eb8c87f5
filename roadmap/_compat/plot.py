"""``roadmap.plot``: the module :mod:`roadmap.looking.plot` (the same object)."""

import sys

from roadmap.looking import plot

sys.modules[__name__] = plot
