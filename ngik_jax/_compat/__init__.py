"""The short import paths of ngik_jax's geometry modules, from before they moved into ``geometry/``.

``ngik_jax/__init__.py`` adds this folder to the package's ``__path__``, so
``import ngik_jax.contacts`` finds ``_compat/contacts.py``, which puts the
real module (:mod:`ngik_jax.geometry.contacts`) in ``sys.modules`` under the
short name: both paths give the same module object (monkeypatching either
patches both). Nothing imports this package itself.
"""
