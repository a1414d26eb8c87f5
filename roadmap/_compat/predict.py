"""``roadmap.predict``: the module :mod:`roadmap.growing.predict` (the same object)."""

import sys

from roadmap.growing import predict

sys.modules[__name__] = predict
