"""``roadmap.validate``: the module :mod:`roadmap.storing.validate` (the same object)."""

import sys

from roadmap.storing import validate

sys.modules[__name__] = validate
