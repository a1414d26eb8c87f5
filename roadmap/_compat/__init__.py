"""The short import paths of roadmap's modules, from before they moved into folders.

``roadmap/__init__.py`` adds this folder to the package's ``__path__``, so
``import roadmap.grower`` finds ``_compat/grower.py``, which puts the real
module (:mod:`roadmap.growing.grower`) in ``sys.modules`` under the short
name: both paths give the same module object (monkeypatching either patches
both). Nothing imports this package itself.
"""
