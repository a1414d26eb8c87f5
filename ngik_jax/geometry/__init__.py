"""Geometry: where a batch of postures puts the robot's bodies, and how far apart they are.

The first stage of every cost. :mod:`~ngik_jax.geometry.kinematics` is the
front (:func:`~ngik_jax.forward`, :func:`~ngik_jax.make_forward`,
:class:`~ngik_jax.Poses`): it runs the tree pass of
:mod:`~ngik_jax.geometry.treefk` for hinge, slide, ball and free joints (MJX,
through :mod:`~ngik_jax.geometry._mjx`, for anything else), then the signed
distances of the declared contact pairs, :mod:`~ngik_jax.geometry.contacts`:
closed forms for primitive pairs, specialised iterations for ellipsoids, GJK
on support functions for cylinders and meshes (:mod:`~ngik_jax.geometry.convex`),
with the broad phase (:mod:`~ngik_jax.geometry.broadphase`) culling the
pairs farther apart than any cost term reads. Frames and rotations shared
with the costs and tasks are in :mod:`~ngik_jax.geometry._frames`.

Every module here is pure JAX on pytrees of arrays, jitted and vmapped by
the callers; the host-side tables (tree levels, pair kinds, hull support
cells) are built once per robot by :func:`ngik_jax.load_robot`. The old short
paths (``ngik_jax.contacts``, ``ngik_jax.treefk``...) name the same modules
(``ngik_jax/_compat``). Importing this package imports none of its modules.
"""
