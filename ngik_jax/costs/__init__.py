"""Cost terms (the paper's Table I) and their weighted composition.

A cost term is a pure function ``fn(poses, q, world, params) -> scalar >= 0``
of one kinematics pass (:class:`~ngik_jax.Poses`), the motor posture ``q``, the
:class:`~ngik_jax.World`, and the term's own parameters (a pytree of arrays:
targets, masks, distances). The constructors below resolve names on the host,
validate everything, and return a :class:`Term`; :func:`compose` sums named
terms with weights passed as data, so weights and targets change without
recompiling. A user's own term is any JAX function with the same signature,
wrapped with :func:`term`.

Conventions (documented departures from the paper's printed formulas):

* orientation and pointing: ``(1 - u . v) / 2`` -- zero when aligned, one when
  opposite (the paper prints ``(u^T R v + 1) / 2``, which is zero when
  anti-aligned);
* repel: ``max(0, d - |v1 - v2|) / d`` -- zero beyond ``d``, rising to one at
  contact (the paper prints ``min(0, ...)``, which is never positive);
* position: squared distance in m^2 outside the target volume (a point, a
  box or a sphere), with optional masking of world axes;
* home posture: weighted mean of squared motor offsets (rad^2);
* collision: number of penetrating declared pairs (hard), plus an optional
  penetration-depth part.

The examples use the shipped two-link planar arm
(:func:`ngik_jax.robots.two_link_arm`; a robot of one's own is loaded from its
MJCF with :func:`ngik_jax.load_robot`, the iCub with
:func:`ngik_jax.robots.icub`) and call
a term's function directly, ``term.fn(poses, q, world, term.params)``; in
practice terms are composed with :func:`compose` and evaluated by a
:class:`~ngik_jax.Solver`. ``tests/test_doctests.py`` runs them.

The package is the machinery (:mod:`ngik_jax.costs.core`: :class:`Term`,
:func:`term`, :class:`Cost`, :func:`compose`, the weight check) and one module
per family of terms (:mod:`~ngik_jax.costs.posture`: home posture, joint
inequalities; :mod:`~ngik_jax.costs.contact`: collision;
:mod:`~ngik_jax.costs.pose`: position, orientation, pointing, repel). Import
everything from here: ``ngik_jax.costs.position``, ``from ngik_jax.costs
import Term``.
"""

from __future__ import annotations

from ngik_jax.costs.contact import collision
from ngik_jax.costs.core import Cost, CostValue, Term, compose, finite_as, term
from ngik_jax.costs.pose import orientation, pointing, position, repel
from ngik_jax.costs.posture import home_posture, joint_inequalities

__all__ = [
    "Term",
    "Cost",
    "CostValue",
    "finite_as",
    "term",
    "compose",
    "home_posture",
    "collision",
    "joint_inequalities",
    "position",
    "orientation",
    "pointing",
    "repel",
]

_finite_as = finite_as  # the old private name

# the public names are documented (help(), doctests, pickles) as ngik_jax.costs.X, where users import them
for _name in __all__:
    globals()[_name].__module__ = __name__
del _name
