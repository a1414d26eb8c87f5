"""``roadmap.render``: the module :mod:`roadmap.looking.render` (the same object)."""

import sys

from roadmap.looking import render

sys.modules[__name__] = render
