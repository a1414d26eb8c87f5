"""Level-parallel forward kinematics for trees of hinge and slide joints.

MJX's kinematics walks the body tree one body at a time; its XLA graph grows
with the number of bodies and takes tens of seconds to compile on a small
CPU, once per solver. For the common case -- bodies with hinge and slide
joints only, plus fixed and mocap bodies -- this module computes the same
quantities as ``mj_kinematics`` with one vectorised step per tree *depth*
(about 20 for the iCub instead of 120 bodies), which compiles in a fraction of
the time and runs faster. Models with free or ball joints use MJX. Validated
against C MuJoCo in the tests.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

__all__ = ["TreeModel", "supported", "build", "kinematics"]

_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)


class TreeModel(NamedTuple):
    """Static (host NumPy) description of the tree, grouped by depth."""

    nbody: int
    body_order: np.ndarray  # gather index from the concatenated levels to body order
    levels: tuple  # per depth: dict of index arrays and constants
    mocap_body: np.ndarray  # (nmocap,) body ids, in mocap order
    site_body: np.ndarray
    site_pos: np.ndarray
    site_mat: np.ndarray
    geom_body: np.ndarray
    geom_pos: np.ndarray
    geom_mat: np.ndarray


def supported(m: mujoco.MjModel) -> bool:
    """True when every joint is a hinge or a slide."""
    return all(int(t) in (_HINGE, _SLIDE) for t in m.jnt_type)


def _quat_mat(q: np.ndarray) -> np.ndarray:
    out = np.zeros((len(q), 9))
    for i, qi in enumerate(q):
        mujoco.mju_quat2Mat(out[i], qi)
    return out.reshape(-1, 3, 3)


def build(m: mujoco.MjModel) -> TreeModel:
    """Group the bodies by depth and collect their joint slots (host side)."""
    depth = np.zeros(m.nbody, dtype=int)
    for b in range(1, m.nbody):
        depth[b] = depth[m.body_parentid[b]] + 1
    max_j = int(m.body_jntnum.max()) if m.nbody else 0
    levels = []
    body_mat = _quat_mat(m.body_quat)
    row = np.zeros(m.nbody, dtype=np.int32)  # a body's row within its depth level
    order = [np.array([0])]
    for lvl in range(1, int(depth.max()) + 1 if m.nbody > 1 else 1):
        ids = np.nonzero(depth == lvl)[0]
        row[ids] = np.arange(len(ids))
        order.append(ids)
        mocap = m.body_mocapid[ids]
        slots = []
        for k in range(max_j):
            has = m.body_jntnum[ids] > k
            jid = np.where(has, m.body_jntadr[ids] + k, 0)
            slots.append(dict(
                has=has.astype(np.float32),
                hinge=(has & (m.jnt_type[jid] == _HINGE)).astype(np.float32),
                slide=(has & (m.jnt_type[jid] == _SLIDE)).astype(np.float32),
                qadr=m.jnt_qposadr[jid].astype(np.int32),
                qpos0=m.qpos0[m.jnt_qposadr[jid]].astype(np.float32),
                axis=m.jnt_axis[jid].astype(np.float32),
                pos=m.jnt_pos[jid].astype(np.float32),
            ))
        levels.append(dict(
            ids=ids.astype(np.int32),
            parent=row[m.body_parentid[ids]].astype(np.int32),
            is_mocap=(mocap >= 0),
            mocap_id=np.maximum(mocap, 0).astype(np.int32),
            pos=m.body_pos[ids].astype(np.float32),
            mat=body_mat[ids].astype(np.float32),
            slots=slots,
        ))
    mocap_body = np.array(sorted(np.nonzero(m.body_mocapid >= 0)[0], key=lambda b: m.body_mocapid[b]), dtype=np.int32)
    flat = np.concatenate(order)
    return TreeModel(
        nbody=m.nbody,
        body_order=np.argsort(flat).astype(np.int32),
        levels=tuple(levels),
        mocap_body=mocap_body,
        site_body=m.site_bodyid.astype(np.int32),
        site_pos=m.site_pos.astype(np.float32),
        site_mat=_quat_mat(m.site_quat).astype(np.float32) if m.nsite else np.zeros((0, 3, 3), np.float32),
        geom_body=m.geom_bodyid.astype(np.int32),
        geom_pos=m.geom_pos.astype(np.float32),
        geom_mat=_quat_mat(m.geom_quat).astype(np.float32) if m.ngeom else np.zeros((0, 3, 3), np.float32),
    )


def _axis_angle(axis, angle):
    """Rotation matrices (n, 3, 3) about unit axes (n, 3) by angles (n,) (Rodrigues)."""
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = jnp.cos(angle), jnp.sin(angle)
    t = 1.0 - c
    return jnp.stack([
        jnp.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s], -1),
        jnp.stack([y * x * t + z * s, c + y * y * t, y * z * t - x * s], -1),
        jnp.stack([z * x * t - y * s, z * y * t + x * s, c + z * z * t], -1),
    ], -2)


def kinematics(tree: TreeModel, qpos, mocap_pos, mocap_quat):
    """Body, site and geom poses of one posture.

    Args:
      tree: from :func:`build`.
      qpos: (nq,) joint positions.
      mocap_pos: (nmocap, 3), mocap_quat: (nmocap, 4) world objects.

    Returns:
      ``(xpos (nbody,3), xmat (nbody,3,3), site_pos, site_mat, geom_pos, geom_mat)``.
    """
    dtype = qpos.dtype
    Rm = None
    if len(tree.mocap_body):
        w, x, y, z = (mocap_quat[:, i] for i in range(4))
        n = jnp.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n, x / n, y / n, z / n
        Rm = jnp.stack([
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ], -2)
    P_levels = [jnp.zeros((1, 3), dtype)]
    R_levels = [jnp.eye(3, dtype=dtype)[None]]
    for lv in tree.levels:
        Rp, pp = R_levels[-1][lv["parent"]], P_levels[-1][lv["parent"]]
        R = Rp @ lv["mat"]
        p = pp + jnp.einsum("nij,nj->ni", Rp, lv["pos"])
        for sl in lv["slots"]:
            angle = (qpos[sl["qadr"]] - sl["qpos0"]) * sl["has"]
            Rj = _axis_angle(sl["axis"], angle * sl["hinge"])
            anchor = p + jnp.einsum("nij,nj->ni", R, sl["pos"])
            Rn = R @ Rj
            p_h = anchor - jnp.einsum("nij,nj->ni", Rn, sl["pos"])
            p_s = p + jnp.einsum("nij,nj->ni", R, sl["axis"]) * angle[:, None]
            p = jnp.where(sl["hinge"][:, None] > 0, p_h, jnp.where(sl["slide"][:, None] > 0, p_s, p))
            R = Rn
        if Rm is not None and lv["is_mocap"].any():
            sel = lv["is_mocap"]
            p = jnp.where(sel[:, None], mocap_pos[lv["mocap_id"]], p)
            R = jnp.where(sel[:, None, None], Rm[lv["mocap_id"]], R)
        P_levels.append(p)
        R_levels.append(R)
    xpos = jnp.concatenate(P_levels, 0)[tree.body_order]
    xmat = jnp.concatenate(R_levels, 0)[tree.body_order]

    def attach(body, pos, mat):
        Rb = xmat[body]
        return xpos[body] + jnp.einsum("nij,nj->ni", Rb, pos), Rb @ mat

    site_pos, site_mat = attach(tree.site_body, tree.site_pos, tree.site_mat)
    geom_pos, geom_mat = attach(tree.geom_body, tree.geom_pos, tree.geom_mat)
    return xpos, xmat, site_pos, site_mat, geom_pos, geom_mat
