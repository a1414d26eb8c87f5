"""Forward kinematics and contacts of one posture.

Two kinematics paths compute the same quantities as MuJoCo's ``mj_kinematics``:
MJX's (any model MJX supports) and the library's level-parallel tree pass
(:mod:`ngik_jax.treefk`: hinge, slide, ball and free joints), which compiles
several times faster and runs faster; :func:`~ngik_jax.load_robot` picks it.

:func:`forward` is written for ONE posture; batch it with ``jax.vmap`` over a
population and again over independent problems, under ``jax.jit``::

    fk = jax.jit(jax.vmap(lambda q: forward(robot, q, world)))

Every cost term and task function reads the :class:`Poses` of one kinematics
pass; none reruns the kinematics.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ngik_jax.checks import (
    check_bool,
    check_float,
    check_robot,
    check_shape,
    check_world,
    is_traced,
)
from ngik_jax.errors import ShapeError
from ngik_jax.geometry import broadphase, treefk
from ngik_jax.geometry._mjx import mjx as _load_mjx
from ngik_jax.geometry.contacts import (
    build_pair_table,
    culled_kinds,
    distances,
    pair_distances,
)
from ngik_jax.robot import coupled_qpos
from ngik_jax.world import World, default_world

__all__ = ["Poses", "evaluation_bytes", "forward", "make_forward"]


class Poses(NamedTuple):
    """Everything one kinematics pass yields, for one posture.

    Attributes:
      frame_pos: (n_frames, 3) positions of all sites then all bodies (m).
      frame_rot: (n_frames, 3, 3) rotation matrices (columns: the frame's axes
        in world coordinates).
      geom_pos: (ngeom, 3), geom_rot: (ngeom, 3, 3) geom poses.
      qpos: (nq,) joint positions after the coupling.
      contact_dist: (npair,) signed distances of the declared contact pairs
        (m, negative when penetrating), clipped at 1 m; zeros when the pass ran
        without contacts.
      n_penetrating: () number of penetrating pairs (distance < 0).
    """

    frame_pos: jax.Array
    frame_rot: jax.Array
    geom_pos: jax.Array
    geom_rot: jax.Array
    qpos: jax.Array
    contact_dist: jax.Array
    n_penetrating: jax.Array

    def pos(self, frame: int) -> jax.Array:
        """Position (3,) of frame index ``frame`` (see :meth:`Robot.frame`)."""
        return self.frame_pos[frame]

    def rot(self, frame: int) -> jax.Array:
        """Rotation matrix (3, 3) of frame index ``frame``."""
        return self.frame_rot[frame]


def _state(robot, contacts: bool = False) -> dict:
    """Per-robot device constants, built once and cached on the robot.

    MJX's model and data are made only for the MJX kinematics path or, on the
    first call that needs contacts, for MJX contacts; MJX's contact set-up
    (an eager collision pass) runs only then.
    """
    cached = getattr(robot, "_device_cache", None)
    if cached is None:
        use_tree = robot.kinematics == "tree"
        cp = robot.coupling
        cached = dict(
            tree=treefk.build(robot.mj_model, cp.A, cp.b, cp.rotations) if use_tree else None,
            mx=None,
            d0=None,
            A=np.asarray(cp.A, np.float32),
            b=np.asarray(cp.b, np.float32),
            table=build_pair_table(robot.mj_model, robot.pairs.geom1, robot.pairs.geom2)
            if robot.contacts == "primitive" and robot.npair
            else None,
        )
        object.__setattr__(robot, "_device_cache", cached)
    need_mjx = robot.kinematics != "tree" or (contacts and robot.contacts == "mjx")
    if need_mjx and cached["mx"] is None:
        mjx = _load_mjx()

        # built once, outside any trace, even when first called under jit
        with jax.ensure_compile_time_eval():
            cached["mx"] = robot.mjx_model
            cached["d0"] = mjx.make_data(cached["mx"])
    if contacts and robot.contacts == "mjx" and "mjx_pair_of_contact" not in cached:
        cached["mjx_pair_of_contact"] = _mjx_contact_map(robot, cached["d0"])
    return cached


def _mjx_contact_map(robot, d0) -> np.ndarray | None:
    """For MJX's contact list, the declared pair each contact belongs to.

    MJX fills in the (static) geom ids of its contacts during collision, so one
    eager collision pass on the host reads them.
    """
    mjx = _load_mjx()

    with jax.ensure_compile_time_eval():
        d = mjx.collision(robot.mjx_model, mjx.kinematics(robot.mjx_model, d0))
    geoms = np.asarray(getattr(d, "_impl", d).contact.geom)
    if geoms.size == 0:
        return None
    lookup = {(min(a, b), max(a, b)): i for i, (a, b) in enumerate(zip(robot.pairs.geom1, robot.pairs.geom2))}
    return np.array([lookup.get((min(a, b), max(a, b)), -1) for a, b in geoms], dtype=np.int32)


def forward(
    robot, q: jax.Array, world: World | None = None, *, contacts: bool = True, contact_range: Any = None
) -> Poses:
    """Kinematics (and contact distances) of one motor-space posture.

    Args:
      robot: a :class:`~ngik_jax.Robot`.
      q: (n_motors,) posture in motor space (radians / meters).
      world: poses of the movable objects; default :func:`default_world`.
      contacts: compute the declared pairs' distances (the expensive part).
      contact_range: None (every distance exact, up to 1 m), or the distance
        (m; a scalar, may be traced) up to which the caller needs exact
        distances: with the robot's broad phase on (``load_robot(...,
        broad_phase=True)``, the default) pairs whose bounding capsules are
        farther apart than this report a lower bound of at least this
        instead of their exact distance (:mod:`ngik_jax.broadphase`). A cost
        passes the largest range its terms read (:attr:`Cost.contact_range`).

    Returns:
      The :class:`Poses` of ``q``.

    Raises:
      InvalidParameterError: ``robot`` is no Robot, ``world`` no World of it,
        or a known ``q`` or world holds NaN or infinite values.
      ShapeError: ``q`` is not (n_motors,), or the world's arrays have the
        wrong number of objects. (Under ``jax.jit``/``jax.vmap`` only the
        shapes are checked.)
    """
    q, world = _check_call(robot, q, world, contacts, batch=False)
    npair = robot.npair
    want = contacts and npair > 0
    st = _state(robot, contacts=want)
    cull = broadphase.policy(robot.broad_phase)
    if contact_range is not None and (st["table"] is None or not culled_kinds(st["table"], cull)):
        contact_range = None  # nothing to cull (no GJK kinds, or the policy culls none): no range to pass
    rng = () if contact_range is None else (jnp.asarray(contact_range, jnp.float32),)
    q = jnp.asarray(q, jnp.float32)
    qpos = coupled_qpos(robot.coupling, q, st["A"], st["b"], xp=jnp)
    d = None
    dist = None
    if st["tree"] is not None:
        tree = st["tree"]
        extra = None
        if want and st["table"] is not None:  # the contacts run inside the tree pass, in its layout
            table = st["table"]

            def extra(gpos, grot, take, nb, *r):  # contacts in the tree pass's own (batch-last) layout
                zax = [grot[i][2] for i in range(3)]
                return distances(
                    table,
                    gpos,
                    zax,
                    lambda i, j: grot[i][j],
                    take,
                    nb=nb,
                    contact_range=r[0] if r else None,
                    cull=cull,
                )

        outs = treefk.kinematics(
            tree,
            q if tree.reads == "motors" else qpos,
            jnp.asarray(world.mocap_pos, jnp.float32),
            jnp.asarray(world.mocap_quat, jnp.float32),
            *(() if extra is None else (extra, npair, rng)),
        )
        xpos, xmat, site_pos, site_mat, geom_pos, geom_mat = outs[:6]
        if extra is not None:
            dist = outs[6]
    else:
        mjx = _load_mjx()

        d = st["d0"].replace(qpos=qpos)
        if robot.mj_model.nmocap:
            d = d.replace(mocap_pos=jnp.asarray(world.mocap_pos), mocap_quat=jnp.asarray(world.mocap_quat))
        d = mjx.kinematics(st["mx"], d)
        xpos, xmat, site_pos, site_mat, geom_pos, geom_mat = (
            d.xpos,
            d.xmat,
            d.site_xpos,
            d.site_xmat,
            d.geom_xpos,
            d.geom_xmat,
        )
    if dist is None:  # not computed by the tree pass
        if not want:
            dist = jnp.zeros((npair,), jnp.float32)
        elif st["table"] is not None:
            dist = pair_distances(st["table"], geom_pos, geom_mat, contact_range=rng[0] if rng else None, cull=cull)
        else:
            dist = _mjx_pair_distances(st, robot, qpos, world, d)
    return Poses(
        frame_pos=jnp.concatenate([site_pos, xpos], 0),
        frame_rot=jnp.concatenate([site_mat, xmat], 0),
        geom_pos=geom_pos,
        geom_rot=geom_mat,
        qpos=qpos,
        contact_dist=dist,
        n_penetrating=jnp.sum(dist < 0.0).astype(jnp.int32) if contacts else jnp.zeros((), jnp.int32),
    )


def _mjx_pair_distances(st, robot, qpos, world, d) -> jax.Array:
    """Per-pair minimum of MJX's contact distances (MJX's general pipeline)."""
    mjx = _load_mjx()

    if d is None:  # kinematics ran on the tree path: MJX needs its own data
        d = st["d0"].replace(qpos=qpos)
        if robot.mj_model.nmocap:
            d = d.replace(mocap_pos=jnp.asarray(world.mocap_pos), mocap_quat=jnp.asarray(world.mocap_quat))
        d = mjx.kinematics(st["mx"], d)
    d = mjx.collision(st["mx"], d)
    contact = getattr(d, "_impl", d).contact
    owner = st["mjx_pair_of_contact"]
    if owner is None:
        return jnp.ones((robot.npair,), jnp.float32)
    dist = jnp.where(owner >= 0, contact.dist, jnp.inf)
    per_pair = jax.ops.segment_min(dist, jnp.asarray(np.maximum(owner, 0)), num_segments=robot.npair)
    return jnp.minimum(per_pair, 1.0)


def _check_call(robot, q, world, contacts, *, batch: bool):
    """The checks of :func:`forward` (``batch``: of ``fk``): ``(q, world)``, validated on the host.

    Traced values (under ``jax.jit``/``jax.vmap``) have their shapes checked
    only; known ones their values too (finite, within float32).
    """
    check_robot(robot)
    check_bool(contacts, "contacts")
    world = default_world(robot) if world is None else check_world(robot, world)
    n = robot.n_motors
    if is_traced(q):
        check_shape(np.shape(q), "posture Q" if batch else "posture q", (None, n) if batch else (n,))
        return q, world
    arr = robot.check_posture(q, batch=batch)
    if batch and arr.ndim != 2:
        raise ShapeError(f"postures Q for {robot.name!r} must have shape (batch, {n}), got {arr.shape}")
    # a device array passes as it is (no copy back from the host); anything else as the checked array
    return (q if isinstance(q, jax.Array) else arr), world


def evaluation_bytes(robot, contacts: bool = True) -> int:
    """Estimated device memory (bytes) of one posture's kinematics (and contacts) in a batched evaluation.

    What a batched pass holds per posture: the poses of every frame, body and
    geom (float32, 12 numbers each), the joint positions, and the contact
    distances with their intermediates, twice over for XLA's temporaries.
    XLA's own memory analysis of a batched cost evaluation measured 5 to 7
    times less (iCub: 10.4 kB a posture, estimate 53 kB; the toy arm of the
    tests: 0.37 kB, estimate 2.4 kB): an upper bound, used to split batches
    that would not fit the device and to refuse requests far beyond it.
    """
    m = robot.mj_model
    floats = 12 * (robot.n_frames + m.ngeom + m.nbody) + 2 * m.nq + 4 * robot.n_motors
    if contacts:
        floats += 16 * robot.npair
    return 4 * 2 * int(floats)


def make_forward(robot, *, contacts: bool = True, contact_range: float | None = None):
    """A jitted, population-batched kinematics function.

    Args:
      robot: the :class:`~ngik_jax.Robot`.
      contacts: compute the declared pairs' distances.
      contact_range: see :func:`forward` (None: every distance exact).

    Returns:
      ``fk(Q (batch, n_motors), world) -> Poses`` with a leading batch axis;
      ``world`` defaults to :func:`default_world`. ``Q`` and ``world`` are
      checked like :func:`forward`'s arguments before the (compiled) call;
      ``fk.jitted`` is the compiled function without the checks.
    """
    check_robot(robot)
    check_bool(contacts, "contacts")
    if contact_range is not None:
        contact_range = check_float(contact_range, "contact_range", minimum=0.0)

    @jax.jit
    def jitted(Q: Any, world: World) -> Poses:
        return jax.vmap(lambda q: forward(robot, q, world, contacts=contacts, contact_range=contact_range))(Q)

    @functools.wraps(jitted)
    def fk(Q: Any, world: World | None = None) -> Poses:
        Q, world = _check_call(robot, Q, world, contacts, batch=True)
        return jitted(Q, world)

    fk.jitted = jitted
    fk.lower = jitted.lower
    return fk
