"""Level-parallel forward kinematics for trees of hinge, slide, ball and free joints.

MJX's kinematics walks the body tree one body at a time; its XLA graph grows
with the number of bodies and takes tens of seconds to compile on a small
CPU, once per solver. This module computes the same quantities as
``mj_kinematics`` with one vectorised step per tree *depth* (14 for the iCub
instead of 64 bodies), for any tree of hinge, slide, ball and free joints with
fixed and mocap bodies. Validated against C MuJoCo in the tests.

How (host side, :func:`build`): every joint becomes a *node* of a reduced tree
(a body with several joints becomes a chain of nodes at the same place);
bodies without joints are folded into a constant offset from their nearest
node (or the world), and mocap bodies are nodes read from the world data. A
node's pose relative to its parent node is ``L(theta) = C0 + cos(theta) C1 +
sin(theta) C2`` (rotation) and ``t(theta) = d0 + cos d1 + sin d2 + theta d3``
(translation) with constant 3x3 and 3-vector coefficients: the parent-to-body
offset, the hinge's Rodrigues formula about its axis, the joint anchor and a
slide's displacement all folded together. The angle comes straight from the
motor vector when the tree is built with the coupling (``qpos = A q + b``
folded in); then every joint the coupling holds still (a zero row of ``A``:
a joint that is no motor, such as a floating base held in place) is folded
into a constant offset and costs nothing. A ball or free joint node's
rotation is a quaternion -- read from qpos, or ``exp(r) q_ref`` for a rotation
vector ``r`` of three motors -- turned into a matrix (a free joint places its
body in the world, whatever its parent).

Speed (device side, :func:`kinematics`): everything is written as elementwise
arithmetic on structure-of-arrays (each matrix entry and coordinate its own
array over the nodes of one depth), with coefficient arrays that are zero for a
whole depth skipped at trace time, so XLA fuses each depth into a few
vectorized loops instead of batched 3x3 matrix products (which XLA's CPU
backend runs one tiny ``dot`` at a time); gathers of parent nodes get a
per-posture zero added to their indices so that ``jax.vmap`` batches them
batch-major (see :func:`ngik_jax.contacts.pair_distances`). Outputs that no
cost reads are left out by XLA's fusion.

On the CPU, depths of hinge and slide nodes run as ``lax.scan`` loops
(``loop="auto"``, see :data:`LOOP_MODES` and :data:`PLATFORM_LOOP`; GPUs keep
the unrolled code, faster there): the program no longer grows with the tree's depth.
The iCub's 13 such depths run as two scans (widths 1 to 4, then the hands' 8
to 10): its solve program went from 5 990 to 4 128 lines of StableHLO, its
compile on the 2-core CPU from about 9.4 to 6.1 CPU seconds, the Newton
polish's (1 000 problems) from 81 to 28 CPU seconds without XLA's
constant-folding alarm, and the warm full cost got 1.6 to 2.5 times faster
on that CPU (the angles' cos and sin are computed before the loop, once).
``loop="unroll"`` is the code written out per depth, for A/B timings.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

__all__ = [
    "TreeModel",
    "supported",
    "build",
    "kinematics",
    "LOOP_MODES",
    "PLATFORM_LOOP",
    "default_loop",
    "loop_mode",
]

LOOP_MODES = ("auto", "scan", "unroll")
"""How :func:`kinematics` walks the depths: ``"unroll"`` writes every depth out
(the program grows with the tree's depth), ``"scan"`` runs every stretch of
hinge/slide depths as one ``lax.scan`` (padded to its widest depth), ``"auto"``
splits a stretch into a few scans where its widths differ much (see
:func:`_runs`). The default is :data:`PLATFORM_LOOP`'s mode for JAX's default
backend, or the environment variable ``NGIK_TREEFK_LOOP`` read at import (for
A/B timings)."""

PLATFORM_LOOP = {"cpu": "auto"}
"""The default loop mode by JAX platform; ``"unroll"`` where unlisted (GPUs).

Measured in one run each (``benchmarks/throughput.py --treefk-loops
unroll,auto``), the iCub's full cost: on the 2-core CPU ``"auto"`` gave 1.6 to
2.5 times the unrolled code's postures/s at batch 300 and 3000 (XLA:CPU runs
the unrolled depths as many small loops); on one H100 it gave 0.44, 0.49 and
0.62 times at batch 3e3, 3e4 and 3e5 (2.7e6 / 1.8e7 / 4.2e7 against 6.2e6 /
3.6e7 / 6.7e7: each scan iteration is a ``while`` step launching its own
kernels, which the unrolled program fuses across depths), though it compiled
in about half the time (2.2 to 4.3 s against 5.4 to 9.6 s)."""
_LOOP = os.environ.get("NGIK_TREEFK_LOOP") or None


_PROGRAM_LOOP: contextvars.ContextVar[str | None] = contextvars.ContextVar("ngik_treefk_loop", default=None)


@contextlib.contextmanager
def loop_mode(mode: str):
    """Trace the kinematics inside this block with loop ``mode`` (one of :data:`LOOP_MODES`).

    For a program that knows its own trade-off better than the platform's
    default: it wraps its traced function's body, so every trace of that
    function (one per shape) uses the mode, and other programs keep theirs.
    It takes precedence over ``NGIK_TREEFK_LOOP`` and :data:`PLATFORM_LOOP`
    (an explicit ``loop=`` argument to :func:`kinematics` still wins).
    """
    if mode not in LOOP_MODES:
        raise ValueError(f"loop must be one of {LOOP_MODES}, got {mode!r}")
    token = _PROGRAM_LOOP.set(mode)
    try:
        yield
    finally:
        _PROGRAM_LOOP.reset(token)


def default_loop(platform: str | None = None) -> str:
    """The loop mode :func:`kinematics` uses when given none: the enclosing :func:`loop_mode`'s,
    else ``NGIK_TREEFK_LOOP`` where set, else :data:`PLATFORM_LOOP`'s for ``platform`` (default:
    JAX's default backend)."""
    mode = _PROGRAM_LOOP.get()
    if mode is not None:
        return mode
    if _LOOP is not None:
        return _LOOP
    return PLATFORM_LOOP.get(jax.default_backend() if platform is None else platform, "unroll")


_RUN_COST = 24  # node slots one more loop is worth in "auto" (its body is about one depth's program)

_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_BALL, _FREE = int(mujoco.mjtJoint.mjJNT_BALL), int(mujoco.mjtJoint.mjJNT_FREE)


class TreeModel(NamedTuple):
    """Static (host NumPy) description of the reduced tree, grouped by depth.

    Attributes:
      reads: ``"qpos"`` (:func:`kinematics` reads joint positions) or
        ``"motors"`` (the coupling is folded in: it reads the motor vector).
      levels: per depth >= 1, a dict: ``parent`` (rows in the previous depth's
        nodes, None at depth 1 whose parent is the world), ``theta_idx``,
        ``theta_coef`` ((n, K) the angle is ``sum_k coef * x[idx] + theta_off``),
        ``theta_off``, and the coefficients ``C0``, ``C1``, ``C2`` ((n, 3, 3)),
        ``d0`` ... ``d3`` ((n, 3)) of the ``n_joint`` hinge and slide nodes;
        ``n_sph`` and ``sph`` (the constants of the ball and free nodes, placed
        after them, see ``_sph_level``); at depth 1 also the mocap nodes
        (``mocap_id``), placed last.
      n_nodes: nodes in all (the world node 0 included).
      mocap_id: (n_mocap_nodes,) mocap ids of the mocap nodes (depth 1).
      body, site, geom: each ``(anchor node (n,), offset rotation (n, 3, 3),
        offset translation (n, 3))``: a frame's pose is its anchor node's pose
        composed with the constant offset. Node indices count the world node 0,
        then the depths in order.
    """

    reads: str
    levels: tuple
    n_nodes: int
    mocap_id: np.ndarray
    body: tuple
    site: tuple
    geom: tuple


def supported(m: mujoco.MjModel) -> bool:
    """True for every model: hinge, slide, ball and free joints, fixed and mocap bodies."""
    return all(int(t) in (_HINGE, _SLIDE, _BALL, _FREE) for t in m.jnt_type)


def _quat_mat(q: np.ndarray) -> np.ndarray:
    out = np.zeros((len(q), 9))
    for i, qi in enumerate(q):
        mujoco.mju_quat2Mat(out[i], np.asarray(qi, np.float64) / max(np.linalg.norm(qi), 1e-12))
    return out.reshape(-1, 3, 3)


def _skew(a):
    x, y, z = a
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _axis_angle(ax: np.ndarray, angle: float) -> np.ndarray:
    ax = np.asarray(ax, np.float64) / max(np.linalg.norm(ax), 1e-12)
    K = _skew(ax)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def _constant_joint(m: mujoco.MjModel, jid: int, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The transform ``(R, t)`` of a joint held at ``qpos``, in its body's frame (free: in the world)."""
    kind, adr = int(m.jnt_type[jid]), int(m.jnt_qposadr[jid])
    jp = m.jnt_pos[jid]
    if kind == _HINGE:
        R = _axis_angle(m.jnt_axis[jid], qpos[adr] - m.qpos0[adr])
        return R, jp - R @ jp
    if kind == _SLIDE:
        return np.eye(3), m.jnt_axis[jid] * (qpos[adr] - m.qpos0[adr])
    if kind == _BALL:
        R = _quat_mat(qpos[None, adr : adr + 4])[0]
        return R, jp - R @ jp
    return _quat_mat(qpos[None, adr + 3 : adr + 7])[0], np.asarray(qpos[adr : adr + 3], np.float64)


def build(
    m: mujoco.MjModel, A: np.ndarray | None = None, b: np.ndarray | None = None, rotations: tuple = ()
) -> TreeModel:
    """The reduced tree of ``m`` (host side).

    Args:
      m: the model.
      A, b: the coupling ``qpos = A @ q + b``; when given, :func:`kinematics`
        reads the motor vector ``q`` instead of ``qpos``, and every joint whose
        position the coupling holds constant is folded into a fixed offset.
      rotations: with a coupling, the ball and free joints whose rotation is
        driven by motors: ``(qpos address of the quaternion, (3,) motor
        indices)`` pairs (see :class:`ngik_jax.robot.RotationMotors`); the
        joint's quaternion is ``exp(r) * b[adr:adr+4]`` for the motors' rotation
        vector ``r``. Without a coupling, ball and free joints read their
        quaternions from ``qpos``.

    Raises:
      ValueError: the coupling moves a quaternion's entries linearly.
    """
    I3 = np.eye(3)
    coupled = A is not None
    if coupled:
        A = np.asarray(A, np.float64)
        b = np.asarray(b, np.float64)
        K = max(1, int(np.max(np.count_nonzero(A, axis=1), initial=1)))
    rot = {int(adr): np.asarray(ids, np.int32) for adr, ids in rotations}
    held = b if coupled else m.qpos0

    def moving_rows(adr: int, n: int) -> bool:
        return not coupled or bool(np.any(A[adr : adr + n] != 0.0))

    # node 0 is the world; a node: dict(parent, depth, kind, jid, R, t, mocap)
    nodes = [dict(parent=-1, depth=0, kind="world")]
    anchor = np.zeros(m.nbody, dtype=int)
    off_R = np.tile(I3, (m.nbody, 1, 1))
    off_t = np.zeros((m.nbody, 3))
    body_mat = _quat_mat(m.body_quat)
    for bid in range(1, m.nbody):
        par = int(m.body_parentid[bid])
        a = int(anchor[par])
        R = off_R[par] @ body_mat[bid]
        t = off_t[par] + off_R[par] @ m.body_pos[bid]
        if m.body_mocapid[bid] >= 0:
            nodes.append(dict(parent=0, depth=1, kind="mocap", mocap=int(m.body_mocapid[bid])))
            anchor[bid] = len(nodes) - 1
            continue
        for k in range(int(m.body_jntnum[bid])):
            jid = int(m.body_jntadr[bid]) + k
            kind, adr = int(m.jnt_type[jid]), int(m.jnt_qposadr[jid])
            if kind in (_BALL, _FREE):
                qa = adr if kind == _BALL else adr + 3
                if coupled and np.any(A[qa : qa + 4] != 0.0):
                    raise ValueError(
                        f"joint {m.joint(jid).name!r}: a coupling cannot move a quaternion "
                        "linearly (drive its rotation by motors instead)"
                    )
                moves = not coupled or qa in rot or (kind == _FREE and moving_rows(adr, 3))
            else:
                moves = moving_rows(adr, 1)
            if not moves:  # held still: folded into the constant offset
                Rj, tj = _constant_joint(m, jid, held)
                if kind == _FREE:  # a free joint places its body in the world
                    a, R, t = 0, Rj, tj
                else:
                    R, t = R @ Rj, t + R @ tj
                continue
            if kind == _FREE:  # placed in the world, whatever its parent
                a, R, t = 0, I3, np.zeros(3)
            nodes.append(dict(parent=a, depth=nodes[a]["depth"] + 1, kind=kind, jid=jid, R=R, t=t))
            a, R, t = len(nodes) - 1, I3, np.zeros(3)
        anchor[bid], off_R[bid], off_t[bid] = a, R, t
    # order: world, then by depth (hinge/slide nodes, ball/free nodes, then mocap nodes at depth 1)
    depth_max = max(n["depth"] for n in nodes)
    order = [0]
    groups = []

    def rank(n):
        return 0 if n["kind"] in (_HINGE, _SLIDE) else 2 if n["kind"] == "mocap" else 1

    for d in range(1, depth_max + 1):
        ids = sorted((i for i, n in enumerate(nodes) if n["depth"] == d), key=lambda i: (rank(nodes[i]), i))
        groups.append(ids)
        order += ids
    new_index = np.empty(len(nodes), dtype=np.int32)
    new_index[order] = np.arange(len(order))
    row = {}  # node -> row within its depth group
    for ids in groups:
        for r, i in enumerate(ids):
            row[i] = r

    def linear(rows: list[int]):
        """(len(rows), K) indices and coefficients of qpos rows as functions of the input."""
        if coupled:
            idx, coef = np.zeros((len(rows), K), np.int32), np.zeros((len(rows), K))
            for r, qr in enumerate(rows):
                nz = np.nonzero(A[qr])[0]
                idx[r, : len(nz)] = nz
                coef[r, : len(nz)] = A[qr, nz]
            return idx, coef
        return np.asarray(rows, np.int32)[:, None], np.ones((len(rows), 1))

    levels = []
    mocap_id = np.zeros(0, np.int32)
    for d, ids in enumerate(groups, start=1):
        joint = [i for i in ids if nodes[i]["kind"] in (_HINGE, _SLIDE)]
        sph = [i for i in ids if nodes[i]["kind"] in (_BALL, _FREE)]
        mocs = [i for i in ids if nodes[i]["kind"] == "mocap"]
        if d == 1:
            mocap_id = np.array([nodes[i]["mocap"] for i in mocs], dtype=np.int32)
        n = len(joint)
        C = np.zeros((3, n, 3, 3))
        D = np.zeros((4, n, 3))
        qrows = [int(m.jnt_qposadr[nodes[i]["jid"]]) for i in joint]
        t_idx, t_coef = linear(qrows) if n else (np.zeros((0, 1), np.int32), np.zeros((0, 1)))
        t_off = np.zeros(n)
        for r, i in enumerate(joint):
            nd = nodes[i]
            jid, M, pos = nd["jid"], nd["R"], nd["t"]
            ax, jp = m.jnt_axis[jid], m.jnt_pos[jid]
            qadr = int(m.jnt_qposadr[jid])
            if nd["kind"] == _HINGE:
                C[0, r] = M @ np.outer(ax, ax)
                C[1, r] = M - C[0, r]
                C[2, r] = M @ _skew(ax)
                D[0, r] = pos + M @ jp - C[0, r] @ jp
                D[1, r] = -C[1, r] @ jp
                D[2, r] = -C[2, r] @ jp
            else:  # slide
                C[0, r] = M
                D[0, r] = pos
                D[3, r] = M @ ax
            t_off[r] = (b[qadr] if coupled else 0.0) - m.qpos0[qadr]
        level = dict(
            parent=None,
            theta_idx=t_idx,
            theta_coef=t_coef.astype(np.float32),
            theta_off=t_off.astype(np.float32),
            C0=C[0].astype(np.float32),
            C1=C[1].astype(np.float32),
            C2=C[2].astype(np.float32),
            d0=D[0].astype(np.float32),
            d1=D[1].astype(np.float32),
            d2=D[2].astype(np.float32),
            d3=D[3].astype(np.float32),
            n_joint=n,
            n_sph=len(sph),
            sph=None,
            n_mocap=len(mocs),
        )
        if sph:
            level["sph"] = _sph_level(m, [nodes[i] for i in sph], coupled, rot, held, linear)
        if d > 1:
            level["parent"] = np.array([row[nodes[i]["parent"]] for i in joint + sph], dtype=np.int32)
        levels.append(level)

    def attach(body_ids, R, t):
        return (
            new_index[anchor[body_ids]].astype(np.int32),
            np.einsum("nij,njk->nik", off_R[body_ids], R).astype(np.float32),
            (off_t[body_ids] + np.einsum("nij,nj->ni", off_R[body_ids], t)).astype(np.float32),
        )

    bodies = np.arange(m.nbody)
    return TreeModel(
        reads="motors" if coupled else "qpos",
        levels=tuple(levels),
        n_nodes=len(order),
        mocap_id=mocap_id,
        body=attach(bodies, np.tile(I3, (m.nbody, 1, 1)), np.zeros((m.nbody, 3))),
        site=attach(m.site_bodyid, _quat_mat(m.site_quat) if m.nsite else np.zeros((0, 3, 3)), m.site_pos),
        geom=attach(m.geom_bodyid, _quat_mat(m.geom_quat) if m.ngeom else np.zeros((0, 3, 3)), m.geom_pos),
    )


def _sph_level(m, nodes, coupled: bool, rot: dict, held: np.ndarray, linear) -> dict:
    """Constants of one depth's ball and free nodes.

    A node's rotation relative to its parent node is ``M Q`` and its
    translation ``P + T(x) - M Q jp``: ``Q`` the joint's rotation (from a
    rotation vector of motors times a reference quaternion, or from a
    quaternion in qpos), ``M``, ``P`` the constant parent-to-body offset
    (``P`` including ``M jp``), ``jp`` the joint's anchor, and ``T(x)`` a free
    joint's position (linear in the input).
    """
    n = len(nodes)
    nrot = 3 if coupled else 4
    r_idx, r_coef = np.zeros((n, nrot), np.int32), np.zeros((n, nrot))
    qref = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    M, P, jp = np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3)), np.zeros((n, 3))
    rows = {}  # node row -> qpos address of a free joint's position
    for r, nd in enumerate(nodes):
        jid = nd["jid"]
        adr = int(m.jnt_qposadr[jid])
        qa = adr if nd["kind"] == _BALL else adr + 3
        if coupled:
            qref[r] = held[qa : qa + 4] / max(np.linalg.norm(held[qa : qa + 4]), 1e-12)
            if qa in rot:
                r_idx[r], r_coef[r] = rot[qa], 1.0
        else:
            r_idx[r], r_coef[r] = np.arange(qa, qa + 4), 1.0
        if nd["kind"] == _BALL:
            M[r], jp[r] = nd["R"], m.jnt_pos[jid]
            P[r] = nd["t"] + nd["R"] @ jp[r]
        else:  # free: qpos = A q + b, so b is the constant part of the position
            rows[r] = adr
            if coupled:
                P[r] = held[adr : adr + 3]
    K = linear([0])[0].shape[1]
    T_idx, T_coef = np.zeros((n, 3, K), np.int32), np.zeros((n, 3, K))
    for r, adr in rows.items():
        T_idx[r], T_coef[r] = linear([adr, adr + 1, adr + 2])
    return dict(
        r_idx=r_idx,
        r_coef=r_coef.astype(np.float32),
        qref=qref.astype(np.float32),
        M=M.astype(np.float32),
        P=P.astype(np.float32),
        jp=jp.astype(np.float32),
        t_idx=T_idx,
        t_coef=T_coef.astype(np.float32),
        rotvec=coupled,
        any_free=bool(rows),
    )


# ------------------------------------------------------------------ device side
# A vector is a list of 3 arrays, a matrix a list of 3 rows of 3 arrays; an
# entry that is None is exactly zero. Every array has the node axis first and
# the batch axes (if any) after it: ``(n, *batch)``.


def _add(u, v):
    if u is None:
        return v
    return u if v is None else u + v


def _mul(u, v):
    return None if u is None or v is None else u * v


def _sph_local(g: dict, linear_input, lin, col, nb: int):
    """Local rotation ``M Q`` and translation ``P + T(x) - M Q jp`` of ball and free nodes.

    ``Q`` comes from a rotation vector ``r`` of motors, ``exp(r) * qref`` (the
    quaternion product, ``exp(r) = (cos |r|/2, sin(|r|/2) r / |r|)``), or from a
    quaternion read from qpos (normalised).
    """
    if g["rotvec"]:
        r = [linear_input(g["r_idx"][:, i : i + 1], g["r_coef"][:, i : i + 1]) for i in range(3)]
        qr = [jnp.asarray(g["qref"][:, i])[col] for i in range(4)]
        if r[0] is None:  # no rotation motors in this group: the reference
            qw, qx, qy, qz = qr
        else:
            th2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
            small = th2 < 1e-6
            th = jnp.sqrt(jnp.where(small, 1.0, th2))
            w = jnp.where(small, 1.0 - th2 / 8.0, jnp.cos(0.5 * th))
            sc = jnp.where(small, 0.5 - th2 / 48.0, jnp.sin(0.5 * th) / th)
            vx, vy, vz = sc * r[0], sc * r[1], sc * r[2]
            a, b, c, d = qr
            qw = w * a - vx * b - vy * c - vz * d
            qx = w * b + vx * a + vy * d - vz * c
            qy = w * c - vx * d + vy * a + vz * b
            qz = w * d + vx * c - vy * b + vz * a
    else:
        q = [linear_input(g["r_idx"][:, i : i + 1], g["r_coef"][:, i : i + 1]) for i in range(4)]
        nrm = jnp.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        nrm = jnp.where(nrm > 1e-12, nrm, 1.0)
        qw, qx, qy, qz = (e / nrm for e in q)
    Q = [
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
        [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
        [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
    ]
    M = g["M"]
    L = [[lin([(M[:, k, a], Q[a][j]) for a in range(3)]) for j in range(3)] for k in range(3)]
    jp = g["jp"]
    t = []
    for k in range(3):
        tk = lin([(g["P"][:, k], None)] + [(-jp[:, j], L[k][j]) for j in range(3)])
        if g["any_free"]:
            tk = _add(tk, linear_input(g["t_idx"][:, k], g["t_coef"][:, k]))
        t.append(tk)
    return L, t


def _width(lv: dict) -> int:
    return lv["n_joint"] + lv["n_sph"] + lv["n_mocap"]


def _runs(tree: TreeModel, mode: str) -> list[tuple[int, int]]:
    """The half-open ranges of depths (indices into ``tree.levels``) that run as one ``lax.scan`` each.

    Only depths of hinge and slide nodes below the first depth loop (ball,
    free and mocap nodes stay written out). ``"scan"``: each maximal stretch
    of them is one loop, padded to its widest depth; ``"auto"``: a stretch is
    split where that saves more padded node slots than ``_RUN_COST`` per
    extra loop (a dynamic programme over the split points); a range of one
    depth is written out.
    """
    if mode not in LOOP_MODES:
        raise ValueError(f"loop must be one of {LOOP_MODES}, got {mode!r}")
    if mode == "unroll":
        return []
    lv = tree.levels
    ok = [i >= 1 and d["n_sph"] == 0 and d["n_mocap"] == 0 for i, d in enumerate(lv)]
    w = [_width(d) for d in lv]
    stretches, i = [], 0
    while i < len(lv):
        if not ok[i]:
            i += 1
            continue
        j = i
        while j < len(lv) and ok[j]:
            j += 1
        stretches.append((i, j))
        i = j
    out = []
    for a, b in stretches:
        if mode == "scan":
            parts = [(a, b)]
        else:  # best[j]: (cost, cut) of levels a..j-1
            best = {a: (0, None)}
            for j in range(a + 1, b + 1):
                best[j] = min((best[i][0] + (j - i) * max(w[i - 1 : j]) + _RUN_COST, i) for i in range(a, j))
            parts, j = [], b
            while j > a:
                i = best[j][1]
                parts.append((i, j))
                j = i
            parts.reverse()
        out += [(i, j) for i, j in parts if j - i >= 2]
    return out


def _scan_run(levels, prev_R, prev_p, x, nb: int):
    """Depths ``levels`` (hinge and slide nodes only) in one ``lax.scan``.

    Every depth is padded to ``Wc`` rows (the widest of them and of the depth
    above): the carry is the previous depth's pose, the per-depth constants
    are the scanned inputs, and a coefficient that is zero at every depth is
    skipped at trace time.

    Returns:
      ``(R, p, Wc)``: the poses of all depths, (len(levels) * Wc, *batch)
      arrays in the entry lists' layout (depth-major), then the carry width.
    """
    bshape = x.shape[1:]
    col = (slice(None),) + (None,) * nb
    T = len(levels)
    n_prev = prev_p[0].shape[0]
    Wc = max([n_prev] + [d["n_joint"] for d in levels])
    K = max(d["theta_idx"].shape[1] for d in levels)

    def stack(key, shape, dtype=np.float32):
        out = np.zeros((T, Wc) + shape, dtype)
        for t, d in enumerate(levels):
            a = d[key]
            out[t, : len(a)][(slice(None),) + tuple(slice(0, s) for s in a.shape[1:])] = a
        return out

    tidx, tcoef, toff = stack("theta_idx", (K,), np.int32), stack("theta_coef", (K,)), stack("theta_off", ())
    par = stack("parent", (), np.int32)
    C = [stack(k, (3, 3)) for k in ("C0", "C1", "C2")]
    D = [stack(k, (3,)) for k in ("d0", "d1", "d2", "d3")]
    # the angles of every depth do not depend on the parents: computed before
    # the loop, so that cos and sin are evaluated once (inside the loop XLA's
    # CPU backend fuses them into each of the 12 entries' loops, 12 times over)
    tcol = (slice(None), slice(None)) + (None,) * nb
    theta = jnp.asarray(toff)[tcol]
    for k in range(K):
        if np.any(tcoef[..., k]):
            theta = theta + jnp.asarray(tcoef[..., k])[tcol] * x[tidx[..., k]]
    xs = dict(
        par=par,
        c=jnp.cos(theta),
        s=jnp.sin(theta),
        theta=theta if any(np.any(D[3][..., k]) for k in range(3)) else None,
        C=[
            [[C[c][..., k, j] if np.any(C[c][..., k, j]) else None for c in range(3)] for j in range(3)]
            for k in range(3)
        ],
        D=[[D[c][..., k] if np.any(D[c][..., k]) else None for c in range(4)] for k in range(3)],
    )
    xs = jax.tree_util.tree_map(jnp.asarray, xs)  # None entries stay None (zero)

    def full(e):
        return jnp.zeros((Wc,) + bshape, jnp.float32) if e is None else jnp.broadcast_to(e, (Wc,) + bshape)

    def pad(e):
        return jnp.pad(e, [(0, Wc - e.shape[0])] + [(0, 0)] * nb)

    def body(carry, cs):
        Rq, pq = carry
        fac = (None, cs["c"], cs["s"], cs["theta"])

        def comb(coefs):
            out = None
            for cf, f in zip(coefs, fac):
                if cf is not None:
                    out = _add(out, cf[col] if f is None else cf[col] * f)
            return out

        L = [[comb(cs["C"][k][j]) for j in range(3)] for k in range(3)]
        tl = [comb(cs["D"][k]) for k in range(3)]
        g = cs["par"]
        Rp = [[jnp.take(e, g, axis=0, mode="clip") for e in rowv] for rowv in Rq]
        pp = [jnp.take(e, g, axis=0, mode="clip") for e in pq]
        R = [[None] * 3 for _ in range(3)]
        p = [None] * 3
        for i in range(3):
            for j in range(3):
                acc = None
                for k in range(3):
                    acc = _add(acc, _mul(Rp[i][k], L[k][j]))
                R[i][j] = full(acc)
            acc = pp[i]
            for k in range(3):
                acc = _add(acc, _mul(Rp[i][k], tl[k]))
            p[i] = full(acc)
        return (R, p), (R, p)

    init = ([[pad(e) for e in rowv] for rowv in prev_R], [pad(e) for e in prev_p])
    _, (R, p) = jax.lax.scan(body, init, xs)
    flat = lambda e: e.reshape((T * Wc,) + bshape)  # noqa: E731
    return [[flat(e) for e in rowv] for rowv in R], [flat(e) for e in p], Wc


def _core(tree: TreeModel, x, mocap_pos, mocap_quat, nb: int, loop: str = "unroll"):
    """The kinematics of postures whose batch axes (``nb`` of them) are last.

    Args:
      x: (nx, *batch); mocap_pos: (nmocap, 3, *batch); mocap_quat: (nmocap, 4, *batch).

    Returns:
      Per frame kind (body, site, geom): ``(pos, mat)``, a list of 3 and a 3x3
      list of lists of (n, *batch) arrays.
    """
    dtype = jnp.float32
    bshape = x.shape[1:]
    col = (slice(None),) + (None,) * nb  # host constant (n,) -> (n, 1, ...)

    def lin(terms):
        """``sum const * factor`` over (host const (n,), factor or None for 1); None if all zero."""
        out = None
        for c, f in terms:
            if not np.any(c):
                continue
            if f is None:
                v = jnp.asarray(c)[col]
            elif np.all(c == 1.0):
                v = f
            else:
                v = jnp.asarray(c)[col] * f
            out = v if out is None else out + v
        return out

    def full(e, n):
        return jnp.zeros((n,) + bshape, dtype) if e is None else jnp.broadcast_to(e, (n,) + bshape)

    all_R = [[[full(None if i != j else jnp.ones((1,) * (1 + nb), dtype), 1)] for j in range(3)] for i in range(3)]
    all_p = [[full(None, 1)] for _ in range(3)]
    prev_R = prev_p = None

    def linear_input(idx, coef, off=None):
        """``off + sum_k coef[:, k] * x[idx[:, k]]`` over the nodes, (n, *batch)."""
        v = None if off is None else jnp.asarray(off)[col]
        for k in range(idx.shape[1]):
            if not np.any(coef[:, k]):
                continue
            term = x[idx[:, k]] if np.all(coef[:, k] == 1.0) else jnp.asarray(coef[:, k])[col] * x[idx[:, k]]
            v = term if v is None else v + term
        return v

    runs = {a: b for a, b in _runs(tree, loop)}
    remap = [0]  # node index -> row in the concatenated node arrays
    li = 0
    while li < len(tree.levels):
        lv = tree.levels[li]
        if li in runs:
            b = runs[li]
            R, p, Wc = _scan_run(tree.levels[li:b], prev_R, prev_p, x, nb)
            base = sum(a.shape[0] for a in all_p[0])  # rows so far
            for t in range(b - li):
                remap += [base + t * Wc + r for r in range(_width(tree.levels[li + t]))]
            for i in range(3):
                for j in range(3):
                    all_R[i][j].append(R[i][j])
                all_p[i].append(p[i])
            prev_R = [[e[(b - li - 1) * Wc : (b - li) * Wc] for e in rowv] for rowv in R]
            prev_p = [e[(b - li - 1) * Wc : (b - li) * Wc] for e in p]
            li = b
            continue
        li += 1
        base = sum(a.shape[0] for a in all_p[0])
        remap += list(range(base, base + _width(lv)))
        n = lv["n_joint"]
        ns = lv["n_sph"]
        R = [[None] * 3 for _ in range(3)]
        p = [None] * 3
        Ls, ts = [], []  # per group of nodes: the local rotation and translation
        if n:
            theta = linear_input(lv["theta_idx"], lv["theta_coef"], lv["theta_off"])
            c, s = jnp.cos(theta), jnp.sin(theta)
            C0, C1, C2 = lv["C0"], lv["C1"], lv["C2"]
            Ls.append(
                [[lin([(C0[:, k, j], None), (C1[:, k, j], c), (C2[:, k, j], s)]) for j in range(3)] for k in range(3)]
            )
            ts.append(
                [
                    lin([(lv["d0"][:, k], None), (lv["d1"][:, k], c), (lv["d2"][:, k], s), (lv["d3"][:, k], theta)])
                    for k in range(3)
                ]
            )
        if ns:
            L, t = _sph_local(lv["sph"], linear_input, lin, col, nb)
            Ls.append(L)
            ts.append(t)
        if Ls:
            n_all = n + ns
            sizes = [n, ns] if (n and ns) else [n_all]
            if len(Ls) == 1:
                L, t = Ls[0], ts[0]
            else:
                L = [
                    [jnp.concatenate([full(G[k][j], sz) for G, sz in zip(Ls, sizes)]) for j in range(3)]
                    for k in range(3)
                ]
                t = [jnp.concatenate([full(G[k], sz) for G, sz in zip(ts, sizes)]) for k in range(3)]
            if prev_R is None:  # the parent is the world
                R, p = L, t
            else:
                par = lv["parent"]
                Rp = [[e[par] for e in rowv] for rowv in prev_R]
                pp = [e[par] for e in prev_p]
                for i in range(3):
                    for j in range(3):
                        acc = None
                        for k in range(3):
                            acc = _add(acc, _mul(Rp[i][k], L[k][j]))
                        R[i][j] = acc
                    acc = pp[i]
                    for k in range(3):
                        acc = _add(acc, _mul(Rp[i][k], t[k]))
                    p[i] = acc
            R = [[full(e, n_all) for e in rowv] for rowv in R]
            p = [full(e, n_all) for e in p]
        n = n + ns
        if lv["n_mocap"]:
            ids = tree.mocap_id
            mp = mocap_pos[ids]
            w, qx, qy, qz = (mocap_quat[ids, i] for i in range(4))
            nrm = jnp.sqrt(w * w + qx * qx + qy * qy + qz * qz)
            w, qx, qy, qz = w / nrm, qx / nrm, qy / nrm, qz / nrm
            Rm = [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)],
                [2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx)],
                [2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)],
            ]
            pm = [mp[:, i] for i in range(3)]
            if n:
                R = [[jnp.concatenate([R[i][j], Rm[i][j]]) for j in range(3)] for i in range(3)]
                p = [jnp.concatenate([p[i], pm[i]]) for i in range(3)]
            else:
                R, p = Rm, pm
        for i in range(3):
            for j in range(3):
                all_R[i][j].append(R[i][j])
            all_p[i].append(p[i])
        prev_R, prev_p = R, p
    node_R = [[jnp.concatenate(all_R[i][j]) for j in range(3)] for i in range(3)]
    node_p = [jnp.concatenate(all_p[i]) for i in range(3)]

    remap = np.asarray(remap, np.int32)

    def frames(spec):
        anchor, M, off = spec
        anchor = remap[anchor]
        nn = len(anchor)
        Ra = [[node_R[i][k][anchor] for k in range(3)] for i in range(3)]
        pa = [node_p[i][anchor] for i in range(3)]
        Rout = [[full(lin([(M[:, k, j], Ra[i][k]) for k in range(3)]), nn) for j in range(3)] for i in range(3)]
        pout = [full(_add(pa[i], lin([(off[:, k], Ra[i][k]) for k in range(3)])), nn) for i in range(3)]
        return pout, Rout

    return frames(tree.body), frames(tree.site), frames(tree.geom)


def _assemble(frames, nb: int, extra=None, extra_args=()):
    """(pos, mat) lists of (n, *batch) arrays -> ((*batch, n, 3), (*batch, n, 3, 3)).

    ``extra(geom_pos, geom_rot, take, nb, *extra_args)`` (optional) computes
    more outputs ((k, *batch) arrays) from the geom poses in this layout; they
    are appended.
    """
    out = []
    more = () if extra is None else (extra(frames[2][0], frames[2][1], lambda a, ids: a[ids], nb, *extra_args),)
    for pos, mat in frames:
        P = jnp.stack(pos, -1)  # (n, *batch, 3)
        M = jnp.stack([jnp.stack(rowv, -1) for rowv in mat], -2)  # (n, *batch, 3, 3)
        if nb:
            P = jnp.moveaxis(P, 0, nb)
            M = jnp.moveaxis(M, 0, nb)
        out += [P, M]
    return tuple(out) + tuple(jnp.moveaxis(a, 0, nb) if nb else a for a in more)


def _plain(tree, x, mocap_pos, mocap_quat, extra=None, extra_args=(), loop="unroll"):
    return _assemble(_core(tree, x, mocap_pos, mocap_quat, 0, loop), 0, extra, extra_args)


def _under_vmap(args) -> bool:
    """True when an argument is being batched by ``jax.vmap`` right now."""
    try:
        from jax._src.interpreters.batching import BatchTracer
    except ImportError:  # pragma: no cover - JAX internals moved
        return False
    return any(isinstance(a, BatchTracer) for a in args)


def kinematics(
    tree: TreeModel, x, mocap_pos, mocap_quat, extra=None, extra_size=None, extra_args=(), loop: str | None = None
):
    """Body, site and geom poses of one posture.

    Written for one posture; under ``jax.vmap`` a custom batching rule runs
    the same arithmetic with the batch as the last (fastest) axis of every
    intermediate array, so XLA's loops vectorize over postures (a batch-first
    layout leaves loops of a few nodes each). Under nested ``vmap``s (a
    solver's problems around each population) every further axis joins that
    batch, so ``extra`` (the contact distances and their broad phase) runs
    once over every posture of every problem. Differentiable (forward and
    reverse mode, through the unbatched arithmetic).

    Args:
      tree: from :func:`build`.
      x: (n_motors,) motor posture when ``tree.reads == "motors"``, else (nq,) joint positions.
      mocap_pos: (nmocap, 3), mocap_quat: (nmocap, 4) world objects.
      extra: optional ``extra(geom_pos, geom_rot, take, nb) -> (k, *batch)``,
        a function of the geom poses in the layout used inside (``geom_pos`` a
        list of 3 arrays (ngeom, *batch), ``geom_rot`` a 3x3 list of lists of
        them, ``take(a, ids)`` a gather along the geom axis, ``nb`` the number
        of batch axes, last): computed in that layout and returned last, as a
        (k,) array per posture (the contact distances, see
        :func:`ngik_jax.contacts.distances`).
      extra_size: ``k``, when known (saves tracing the unbatched graph under vmap).
      extra_args: arrays handed to ``extra`` after ``nb`` (e.g. the contact
        range): arguments, not closed over, so that they may be traced. Under
        ``jax.vmap`` a batched one has its batch axis last.
      loop: how the depths run, one of :data:`LOOP_MODES` (None: the default,
        :func:`default_loop`, by platform). The results
        agree to float32 rounding.

    Returns:
      ``(xpos (nbody,3), xmat (nbody,3,3), site_pos, site_mat, geom_pos, geom_mat)``,
      then ``extra``'s result when given.
    """
    dtype = jnp.float32
    args = (jnp.asarray(x, dtype), jnp.asarray(mocap_pos, dtype), jnp.asarray(mocap_quat, dtype))

    n_args = len(extra_args)
    loop = default_loop() if loop is None else loop
    _runs(tree, loop)  # checks the mode

    def plain(x, mp, mq, *ea):
        return _plain(tree, x, mp, mq, extra, ea, loop)

    def shapes_only(x, mp, mq, *ea):
        # Under vmap only the rule runs, but custom_vmap traces its function
        # first: give it a stand-in of the right shapes instead of the whole graph
        # (batch-first outputs for the batch axes of a batch-last ``x``, if any).
        lead = tuple(x.shape[1:])
        out = []
        for anchor, _, _ in (tree.body, tree.site, tree.geom):
            out += [jnp.zeros(lead + (len(anchor), 3), dtype), jnp.zeros(lead + (len(anchor), 3, 3), dtype)]
        if extra is not None:
            out.append(jnp.zeros(lead + (extra_size,), dtype))
        return tuple(out)

    can_stub = extra is None or extra_size is not None  # the stand-in needs extra's size

    def to_last(axis_size, in_batched, x, mp, mq, ea):
        # batch axis (0 where batched) moved last; unbatched arguments broadcast
        def last(a, batched):
            return jnp.moveaxis(a, 0, -1) if batched else jnp.broadcast_to(a[..., None], a.shape + (axis_size,))

        xb, mpb, mqb = (last(a, bt) for a, bt in zip((x, mp, mq), in_batched))
        return (xb, mpb, mqb, *(jnp.moveaxis(a, 0, -1) if bt else a for a, bt in zip(ea, in_batched[3:])))

    def batched(nb: int):
        """The poses of a batch-last layout with ``nb`` batch axes (outputs batch-first). Under a further
        ``vmap`` (a solver's problems around its population) that axis joins the others, so the contact
        code (its broad phase's buffers and compaction) sees one batch of every posture, not one per problem."""

        def run(x, mp, mq, *ea):
            return _assemble(_core(tree, x, mp, mq, nb, loop), nb, extra, ea)

        def deeper(axis_size, in_batched, x, mp, mq, *ea):
            out = batched(nb + 1)(*to_last(axis_size, in_batched, x, mp, mq, ea))
            return tuple(jnp.moveaxis(o, nb, 0) for o in out), (True,) * len(out)

        def call(*args):
            if not _under_vmap(args):  # no vmap around this one: the arithmetic as it is
                return run(*args)
            fk = jax.custom_batching.custom_vmap(shapes_only if can_stub else run)
            fk.def_vmap(deeper)
            return fk(*args)

        return call

    def rule(axis_size, in_batched, x, mp, mq, *ea):
        out = batched(1)(*to_last(axis_size, in_batched, x, mp, mq, ea))
        return out, (True,) * len(out)

    @jax.custom_jvp
    def f(x, mp, mq, *ea):
        stub = _under_vmap((x, mp, mq, *ea)) and can_stub
        fk = jax.custom_batching.custom_vmap(shapes_only if stub else plain)
        fk.def_vmap(rule)
        return fk(x, mp, mq, *ea)

    @f.defjvp
    def _jvp(primals, tangents):
        return jax.jvp(lambda *a: _plain(tree, *a[:3], extra, a[3:], loop), primals, tangents)

    return f(*args, *(jnp.asarray(a) for a in extra_args[:n_args]))
