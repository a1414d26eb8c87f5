"""``roadmap.spec_file``: the module :mod:`roadmap.growing.spec_file` (the same object)."""

import sys

from roadmap.growing import spec_file

sys.modules[__name__] = spec_file
