"""Level-parallel forward kinematics for trees of hinge and slide joints.

MJX's kinematics walks the body tree one body at a time; its XLA graph grows
with the number of bodies and takes tens of seconds to compile on a small
CPU, once per solver. For the common case -- bodies with hinge and slide
joints only, plus fixed and mocap bodies -- this module computes the same
quantities as ``mj_kinematics`` with one vectorised step per tree *depth*
(14 for the iCub instead of 64 bodies). Models with free or ball joints use
MJX. Validated against C MuJoCo in the tests.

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
folded in).

Speed (device side, :func:`kinematics`): everything is written as elementwise
arithmetic on structure-of-arrays (each matrix entry and coordinate its own
array over the nodes of one depth), with coefficient arrays that are zero for a
whole depth skipped at trace time, so XLA fuses each depth into a few
vectorized loops instead of batched 3x3 matrix products (which XLA's CPU
backend runs one tiny ``dot`` at a time); gathers of parent nodes get a
per-posture zero added to their indices so that ``jax.vmap`` batches them
batch-major (see :func:`ngik_jax.contacts.pair_distances`). Outputs that no
cost reads are left out by XLA's fusion.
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
    """Static (host NumPy) description of the reduced tree, grouped by depth.

    Attributes:
      reads: ``"qpos"`` (:func:`kinematics` reads joint positions) or
        ``"motors"`` (the coupling is folded in: it reads the motor vector).
      levels: per depth >= 1, a dict: ``parent`` (rows in the previous depth's
        nodes, None at depth 1 whose parent is the world), ``theta_idx``,
        ``theta_coef`` ((n, K) the angle is ``sum_k coef * x[idx] + theta_off``),
        ``theta_off``, and the coefficients ``C0``, ``C1``, ``C2`` ((n, 3, 3)),
        ``d0`` ... ``d3`` ((n, 3)); at depth 1 also the mocap nodes
        (``mocap_id``), placed after the joint nodes.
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
    """True when every joint is a hinge or a slide."""
    return all(int(t) in (_HINGE, _SLIDE) for t in m.jnt_type)


def _quat_mat(q: np.ndarray) -> np.ndarray:
    out = np.zeros((len(q), 9))
    for i, qi in enumerate(q):
        mujoco.mju_quat2Mat(out[i], qi)
    return out.reshape(-1, 3, 3)


def _skew(a):
    x, y, z = a
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def build(m: mujoco.MjModel, A: np.ndarray | None = None, b: np.ndarray | None = None) -> TreeModel:
    """The reduced tree of ``m`` (host side).

    Args:
      m: the model (hinge and slide joints only).
      A, b: the coupling ``qpos = A @ q + b``; when given, :func:`kinematics`
        reads the motor vector ``q`` instead of ``qpos``.
    """
    I3 = np.eye(3)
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
        elif m.body_jntnum[bid] == 0:
            anchor[bid], off_R[bid], off_t[bid] = a, R, t
        else:
            for k in range(int(m.body_jntnum[bid])):
                jid = int(m.body_jntadr[bid]) + k
                nodes.append(dict(parent=a, depth=nodes[a]["depth"] + 1, kind=int(m.jnt_type[jid]), jid=jid,
                                  R=R if k == 0 else I3, t=t if k == 0 else np.zeros(3)))
                a = len(nodes) - 1
            anchor[bid] = a
    # order: world, then by depth (joint nodes, then mocap nodes at depth 1)
    depth_max = max(n["depth"] for n in nodes)
    order = [0]
    groups = []
    for d in range(1, depth_max + 1):
        ids = [i for i, n in enumerate(nodes) if n["depth"] == d and n["kind"] != "mocap"]
        ids += [i for i, n in enumerate(nodes) if n["depth"] == d and n["kind"] == "mocap"]
        groups.append(ids)
        order += ids
    new_index = np.empty(len(nodes), dtype=np.int32)
    new_index[order] = np.arange(len(order))
    row = {}  # node -> row within its depth group
    for ids in groups:
        for r, i in enumerate(ids):
            row[i] = r
    coupled = A is not None
    if coupled:
        A = np.asarray(A, np.float64)
        b = np.asarray(b, np.float64)
        K = max(1, int(max((np.count_nonzero(A[m.jnt_qposadr[j]]) for j in range(m.njnt)), default=1)))
    levels = []
    mocap_id = np.zeros(0, np.int32)
    for d, ids in enumerate(groups, start=1):
        joint = [i for i in ids if nodes[i]["kind"] != "mocap"]
        mocs = [i for i in ids if nodes[i]["kind"] == "mocap"]
        if d == 1:
            mocap_id = np.array([nodes[i]["mocap"] for i in mocs], dtype=np.int32)
        n = len(joint)
        C = np.zeros((3, n, 3, 3))
        D = np.zeros((4, n, 3))
        if coupled:
            t_idx, t_coef = np.zeros((n, K), np.int32), np.zeros((n, K))
        else:
            t_idx, t_coef = np.zeros((n, 1), np.int32), np.ones((n, 1))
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
            if coupled:
                nz = np.nonzero(A[qadr])[0]
                t_idx[r, : len(nz)] = nz
                t_coef[r, : len(nz)] = A[qadr, nz]
                t_off[r] = b[qadr] - m.qpos0[qadr]
            else:
                t_idx[r, 0] = qadr
                t_off[r] = -m.qpos0[qadr]
        parent = None if d == 1 else np.array([row[nodes[i]["parent"]] for i in joint], dtype=np.int32)
        levels.append(dict(
            parent=parent, theta_idx=t_idx, theta_coef=t_coef.astype(np.float32), theta_off=t_off.astype(np.float32),
            C0=C[0].astype(np.float32), C1=C[1].astype(np.float32), C2=C[2].astype(np.float32),
            d0=D[0].astype(np.float32), d1=D[1].astype(np.float32), d2=D[2].astype(np.float32),
            d3=D[3].astype(np.float32), n_joint=n, n_mocap=len(mocs),
        ))

    def attach(body_ids, R, t):
        return (new_index[anchor[body_ids]].astype(np.int32),
                np.einsum("nij,njk->nik", off_R[body_ids], R).astype(np.float32),
                (off_t[body_ids] + np.einsum("nij,nj->ni", off_R[body_ids], t)).astype(np.float32))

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


def _core(tree: TreeModel, x, mocap_pos, mocap_quat, nb: int):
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
    for lv in tree.levels:
        n = lv["n_joint"]
        R = [[None] * 3 for _ in range(3)]
        p = [None] * 3
        if n:
            theta = jnp.asarray(lv["theta_off"])[col]
            for k in range(lv["theta_idx"].shape[1]):
                theta = theta + jnp.asarray(lv["theta_coef"][:, k])[col] * x[lv["theta_idx"][:, k]]
            c, s = jnp.cos(theta), jnp.sin(theta)
            C0, C1, C2 = lv["C0"], lv["C1"], lv["C2"]
            L = [[lin([(C0[:, k, j], None), (C1[:, k, j], c), (C2[:, k, j], s)]) for j in range(3)] for k in range(3)]
            t = [lin([(lv["d0"][:, k], None), (lv["d1"][:, k], c), (lv["d2"][:, k], s), (lv["d3"][:, k], theta)])
                 for k in range(3)]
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
            R = [[full(e, n) for e in rowv] for rowv in R]
            p = [full(e, n) for e in p]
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

    def frames(spec):
        anchor, M, off = spec
        nn = len(anchor)
        Ra = [[node_R[i][k][anchor] for k in range(3)] for i in range(3)]
        pa = [node_p[i][anchor] for i in range(3)]
        Rout = [[full(lin([(M[:, k, j], Ra[i][k]) for k in range(3)]), nn) for j in range(3)] for i in range(3)]
        pout = [full(_add(pa[i], lin([(off[:, k], Ra[i][k]) for k in range(3)])), nn) for i in range(3)]
        return pout, Rout

    return frames(tree.body), frames(tree.site), frames(tree.geom)


def _assemble(frames, nb: int, extra=None):
    """(pos, mat) lists of (n, *batch) arrays -> ((*batch, n, 3), (*batch, n, 3, 3)).

    ``extra(geom_pos, geom_rot, take, nb)`` (optional) computes more outputs
    ((k, *batch) arrays) from the geom poses in this layout; they are appended.
    """
    out = []
    more = () if extra is None else (extra(frames[2][0], frames[2][1], lambda a, ids: a[ids], nb),)
    for pos, mat in frames:
        P = jnp.stack(pos, -1)  # (n, *batch, 3)
        M = jnp.stack([jnp.stack(rowv, -1) for rowv in mat], -2)  # (n, *batch, 3, 3)
        if nb:
            P = jnp.moveaxis(P, 0, nb)
            M = jnp.moveaxis(M, 0, nb)
        out += [P, M]
    return tuple(out) + tuple(jnp.moveaxis(a, 0, nb) if nb else a for a in more)


def _plain(tree, x, mocap_pos, mocap_quat, extra=None):
    return _assemble(_core(tree, x, mocap_pos, mocap_quat, 0), 0, extra)


def _under_vmap(args) -> bool:
    """True when an argument is being batched by ``jax.vmap`` right now."""
    try:
        from jax._src.interpreters.batching import BatchTracer
    except ImportError:  # pragma: no cover - JAX internals moved
        return False
    return any(isinstance(a, BatchTracer) for a in args)


def kinematics(tree: TreeModel, x, mocap_pos, mocap_quat, extra=None, extra_size=None):
    """Body, site and geom poses of one posture.

    Written for one posture; under ``jax.vmap`` a custom batching rule runs
    the same arithmetic with the batch as the last (fastest) axis of every
    intermediate array, so XLA's loops vectorize over postures (a batch-first
    layout leaves loops of a few nodes each). Differentiable (forward and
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

    Returns:
      ``(xpos (nbody,3), xmat (nbody,3,3), site_pos, site_mat, geom_pos, geom_mat)``,
      then ``extra``'s result when given.
    """
    dtype = jnp.float32
    args = (jnp.asarray(x, dtype), jnp.asarray(mocap_pos, dtype), jnp.asarray(mocap_quat, dtype))

    def plain(x, mp, mq):
        return _plain(tree, x, mp, mq, extra)

    def shapes_only(x, mp, mq):
        # Under vmap only the rule runs, but custom_vmap traces its function
        # first: give it a stand-in of the right shapes instead of the whole graph.
        out = []
        for anchor, _, _ in (tree.body, tree.site, tree.geom):
            out += [jnp.zeros((len(anchor), 3), dtype), jnp.zeros((len(anchor), 3, 3), dtype)]
        if extra is not None:
            out.append(jnp.zeros((extra_size,), dtype))
        return tuple(out)

    def rule(axis_size, in_batched, x, mp, mq):
        # batch axis (0 where batched) moved last; unbatched arguments broadcast
        def last(a, batched):
            return jnp.moveaxis(a, 0, -1) if batched else jnp.broadcast_to(a[..., None], a.shape + (axis_size,))

        xb, mpb, mqb = (last(a, bt) for a, bt in zip((x, mp, mq), in_batched))
        out = _assemble(_core(tree, xb, mpb, mqb, 1), 1, extra)
        return out, (True,) * len(out)

    @jax.custom_jvp
    def f(x, mp, mq):
        stub = _under_vmap((x, mp, mq)) and (extra is None or extra_size is not None)
        fk = jax.custom_batching.custom_vmap(shapes_only if stub else plain)
        fk.def_vmap(rule)
        return fk(x, mp, mq)

    @f.defjvp
    def _jvp(primals, tangents):
        return jax.jvp(lambda *a: _plain(tree, *a, extra=extra), primals, tangents)

    return f(*args)
