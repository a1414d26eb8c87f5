"""C MuJoCo as the oracle: shared checks of the library's kinematics and contacts."""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np


def c_mujoco(robot, q, world=None):
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos(q)
    if world is not None and m.nmocap:
        d.mocap_pos[:] = np.asarray(world.mocap_pos)
        d.mocap_quat[:] = np.asarray(world.mocap_quat)
    mujoco.mj_kinematics(m, d)
    return m, d


def check_against_mujoco(robot, fk, Q, world):
    """Compare the library's poses and pair distances with C MuJoCo on postures ``Q``.

    Returns:
      ``(poses, n_separated, n_penetrating)``: the batched poses and how many
      pair distances were compared exactly on each side of contact.
    """
    P = fk(jnp.asarray(Q, jnp.float32), world)
    from ngik_jax.geometry.contacts import pair_kind

    m = robot.mj_model
    radius = np.where(
        np.isin(m.geom_type, (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE)), m.geom_size[:, 0], 0.0
    )
    radii = radius[robot.pairs.geom1] + radius[robot.pairs.geom2]
    # GJK and ellipsoid pairs report the sign of a penetration, not MuJoCo's depth
    exact = ("seg_seg", "seg_box", "seg_plane")
    sign_only = np.array(
        [
            not str(pair_kind(int(m.geom_type[a]), int(m.geom_type[b]))).startswith(exact + ("plane_",))
            for a, b in zip(robot.pairs.geom1, robot.pairs.geom2)
        ],
        bool,
    )
    n_sep = n_pen = 0
    for i, q in enumerate(Q):
        m, d = c_mujoco(robot, q, world)
        np.testing.assert_allclose(P.frame_pos[i, m.nsite :], d.xpos, atol=2e-5)
        np.testing.assert_allclose(P.frame_rot[i, m.nsite :].reshape(-1, 9), d.xmat, atol=2e-5)
        np.testing.assert_allclose(P.frame_pos[i, : m.nsite], d.site_xpos, atol=2e-5)
        ref = [mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a, b in zip(robot.pairs.geom1, robot.pairs.geom2)]
        ref, ours = np.minimum(ref, 1.0), np.asarray(P.contact_dist[i])
        # When a capsule's core segment crosses a box (a deep penetration), C MuJoCo's
        # capsule-box routine reports no contact at all (seen with MuJoCo 3.17: a link
        # straight through a thin table top); there the library must report penetration.
        core_inside = ours < -radii - 1e-5
        assert np.all(ours[core_inside] < 0)
        ok = ~core_inside
        separated = ok & (ref >= 0)
        np.testing.assert_allclose(ours[separated], ref[separated], atol=1e-4)
        deep = ok & (ref < 0) & ~sign_only
        np.testing.assert_allclose(ours[deep], ref[deep], atol=1e-3)
        assert np.all(ours[ok & (ref < 0) & sign_only] < 0)
        assert int(P.n_penetrating[i]) == int(np.sum(ref[ok] < 0) + np.sum(core_inside))
        n_sep += int(separated.sum())
        n_pen += int(deep.sum())
    return P, n_sep, n_pen
