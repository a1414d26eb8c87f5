"""``roadmap.io``: the module :mod:`roadmap.storing.io` (the same object)."""

import sys

from roadmap.storing import io

sys.modules[__name__] = io
