"""``roadmap.quality``: the module :mod:`roadmap.looking.quality` (the same object)."""

import sys

from roadmap.looking import quality

sys.modules[__name__] = quality
