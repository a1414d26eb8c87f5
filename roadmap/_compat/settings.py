"""``roadmap.settings``: the module :mod:`roadmap.growing.settings` (the same object)."""

import sys

from roadmap.growing import settings

sys.modules[__name__] = settings
