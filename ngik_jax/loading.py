"""Loading a robot: an MJCF or URDF model (a file, an XML string or an ``MjModel``) to a :class:`~ngik_jax.Robot`.

:func:`load_robot` compiles the model, picks the motors (hinge and slide
joints, ball and free joints as rotation and position motors, or a linear
coupling), their limits and home posture, the contact pairs the motors can
change (dropping the constant ones) and the kinematics and contact backends,
and warns about a slow contact path or a home posture in collision. The
:class:`~ngik_jax.Robot` it returns is defined in :mod:`ngik_jax.robot`;
``ngik_jax.load_robot`` and ``from ngik_jax.robot import load_robot`` are
this function.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ngik_jax.checks import check_array, check_bool, check_choice
from ngik_jax.errors import (
    HomeCollisionWarning,
    InvalidParameterError,
    ModelError,
    ShapeError,
    SlowPathWarning,
    UnknownNameError,
    as_float64,
    unknown_name,
)
from ngik_jax.geometry import contacts as _contacts
from ngik_jax.robot import (
    ContactPairs,
    Coupling,
    Robot,
    RotationMotors,
    geom_name,
    penetrating_text,
    short_list,
    touching_pairs,
)

__all__ = ["load_robot", "FREE_POSITION_RANGE"]

_F32_MAX = float(np.finfo(np.float32).max)
_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_BALL, _FREE = int(mujoco.mjtJoint.mjJNT_BALL), int(mujoco.mjtJoint.mjJNT_FREE)
FREE_POSITION_RANGE = 1.0
"""Default limits (m) of a floating base's position motors: +-1 m from the held position."""


def _check_broad_phase(value: Any) -> bool | str:
    """``load_robot``'s ``broad_phase``: True, False or a policy of :data:`ngik_jax.broadphase.POLICIES`."""
    from ngik_jax.geometry import broadphase

    if isinstance(value, str):
        return check_choice(value, "broad_phase", broadphase.POLICIES)
    return check_bool(value, "broad_phase")


def _compile(source: Any) -> tuple[mujoco.MjModel, str]:
    """Compile an MJCF/URDF file, an XML string, or pass an MjModel through."""
    if isinstance(source, mujoco.MjModel):
        return source, "model"
    if isinstance(source, (str, os.PathLike)):
        text = str(source)
        if text.lstrip().startswith("<"):
            try:
                return mujoco.MjModel.from_xml_string(text), "model"
            except Exception as exc:
                raise ModelError(f"malformed model XML: {exc}") from exc
        try:
            path = Path(text).expanduser()
            found = path.is_file()
        except (OSError, ValueError, RuntimeError) as exc:  # a NUL byte, "~nobody", a name too long
            raise ModelError(f"not a model file name or XML string: {text[:60]!r} ({exc})") from None
        if not found:
            raise ModelError(f"model file not found: {path}")
        try:
            return mujoco.MjModel.from_xml_path(str(path)), path.stem
        except Exception as exc:
            raise ModelError(f"malformed model file {path}: {exc}") from exc
    raise ModelError(f"a model is a path, an XML string or a mujoco.MjModel, got {type(source).__name__}")


def _check_joint_ranges(m: mujoco.MjModel, source: str) -> None:
    """Refuse a hinge or slide joint whose declared range is inverted or empty.

    MuJoCo compiles an MJCF ``range="2 -2"`` (``limited`` left to "auto") or a
    URDF ``lower="1" upper="-1"`` as an *unlimited* joint but keeps the range
    as declared in ``jnt_range``: read there, before MuJoCo's interpretation,
    such a range would otherwise become [-pi, pi] without a word. A range of
    ``0 0`` is MuJoCo's "no range" and passes.

    Args:
      m: the compiled model.
      source: the model file's stem (``"model"`` for a string or an MjModel), for the message.

    Raises:
      ModelError: naming the joint, its range and the fix.
    """
    for j in range(m.njnt):
        if int(m.jnt_type[j]) not in (_HINGE, _SLIDE):
            continue
        lo, hi = (float(v) for v in m.jnt_range[j])
        if lo < hi or lo == hi == 0.0:
            continue
        what = "inverted range [{}, {}] (lower > upper)" if lo > hi else "empty range [{}, {}] (lower == upper)"
        of = "" if source == "model" else f" of model {source!r}"
        raise ModelError(
            f"joint {_joint_name(m, j)!r}{of} has an {what.format(f'{lo:g}', f'{hi:g}')}: MuJoCo would "
            f'take it as unlimited and its limits would be lost; give lower < upper (MJCF range="lower upper", '
            f"URDF <limit lower=... upper=...>)"
        )


def _joint_name(m: mujoco.MjModel, j: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"


_MUJOCO_DEFAULT_NAME = "MuJoCo Model"
"""The name MuJoCo gives a model whose ``<mujoco>`` element has no ``model`` attribute."""


def _model_name(m: mujoco.MjModel, stem: str) -> str:
    """The model's own name (``<mujoco model=...>``, URDF ``<robot name=...>``),
    else (unnamed: MuJoCo's default ``"MuJoCo Model"``) the file's stem."""
    own = m.names[: m.names.index(b"\0")].decode() if m.names else ""
    return stem if own in ("", _MUJOCO_DEFAULT_NAME) else own


def _keyframe_label(m: mujoco.MjModel, k: int) -> str:
    """A keyframe as messages show it: ``'NAME'``, or ``#K`` when it has no name."""
    name = m.key(k).name
    return repr(name) if name else f"#{k}"


def _is_keyframe_ref(value: Any) -> bool:
    """True when ``value`` names a keyframe: a str, or an int (its index; not a bool)."""
    return isinstance(value, str) or (isinstance(value, int | np.integer) and not isinstance(value, bool))


def _keyframe(m: mujoco.MjModel, ref: str | int, what: str) -> int:
    """The index of a keyframe given by name, by index (an int) or as ``"#K"``.

    Raises:
      UnknownNameError: no such keyframe; the message lists the model's
        keyframes (unnamed ones as ``#K``).
    """
    labels = [m.key(k).name or f"#{k}" for k in range(m.nkey)]
    if m.nkey == 0:
        raise UnknownNameError(f"{what}: the model has no keyframe (got {ref!r})")
    if not isinstance(ref, str):
        k = int(ref)
        if 0 <= k < m.nkey:
            return k
        raise UnknownNameError(
            f"{what}: keyframe index {k} is out of range: the model has {m.nkey} (0..{m.nkey - 1}: {', '.join(labels)})"
        )
    k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, ref) if ref else -1
    if k < 0 and ref.startswith("#") and ref[1:].isdigit() and int(ref[1:]) < m.nkey:
        k = int(ref[1:])
    if k < 0:
        raise UnknownNameError(f"{what}: {unknown_name('keyframe', ref, labels)} (a keyframe is a name or an index)")
    return k


def _held_qpos(m: mujoco.MjModel, hold: Any) -> np.ndarray:
    """The joint positions that joints which are no motors are held at."""
    if hold is None:
        qpos = m.qpos0.copy()
    elif _is_keyframe_ref(hold):
        qpos = m.key_qpos[_keyframe(m, hold, "hold")].copy()
    else:
        qpos = as_float64(hold, "hold")
        if qpos.shape != (m.nq,):
            raise ShapeError(f"hold must be joint positions of shape (nq={m.nq},), got {qpos.shape}")
        if not np.all(np.isfinite(qpos)):
            raise InvalidParameterError("hold contains NaN or infinite values")
    for j in range(m.njnt):  # unit quaternions
        kind = int(m.jnt_type[j])
        if kind in (_BALL, _FREE):
            a = int(m.jnt_qposadr[j]) + (3 if kind == _FREE else 0)
            norm = np.linalg.norm(qpos[a : a + 4])
            if norm < 1e-9:
                raise InvalidParameterError(f"hold: joint {_joint_name(m, j)!r} has a zero quaternion")
            qpos[a : a + 4] /= norm
    return qpos


def _joint_motors(m: mujoco.MjModel, joints: list[int], held: np.ndarray):
    """Motors driving ``joints`` directly; every other joint held at ``held``.

    A hinge or slide joint is one motor (its position); a ball joint three
    (``NAME:rx``, ``NAME:ry``, ``NAME:rz``, a rotation vector); a free joint
    six (``NAME:x``, ``NAME:y``, ``NAME:z``, the offset (m) from the held
    position in world coordinates, then the rotation vector).

    Returns:
      ``(coupling, lower, upper, home_key)``: ``home_key[i]`` is the qpos
      address a motor's home value can be read from (a keyframe), or -1.
    """
    names, lower, upper, cols, home_key = [], [], [], [], []
    rotations = []
    b = held.copy()

    def add(name, adr, lo, hi, key):
        names.append(name)
        cols.append(adr)
        lower.append(lo)
        upper.append(hi)
        home_key.append(key)

    for j in joints:
        kind, adr, name = int(m.jnt_type[j]), int(m.jnt_qposadr[j]), _joint_name(m, j)
        limited = bool(m.jnt_limited[j])
        if kind in (_HINGE, _SLIDE):
            if limited:
                lo, hi = m.jnt_range[j]
            else:
                lo, hi = (-np.pi, np.pi) if kind == _HINGE else (-1.0, 1.0)
            add(name, adr, lo, hi, adr)
            b[adr] = 0.0
            continue
        if kind == _FREE:
            for i, axis in enumerate("xyz"):
                add(f"{name}:{axis}", adr + i, -FREE_POSITION_RANGE, FREE_POSITION_RANGE, -1)
            qa = adr + 3
        else:
            qa = adr
        # a limited ball joint's range bounds its rotation angle: the box holds that ball
        angle = float(m.jnt_range[j][1]) if (kind == _BALL and limited) else np.pi
        first = len(names)
        for axis in "xyz":
            add(f"{name}:r{axis}", -1, -angle, angle, -1)
        rotations.append(RotationMotors(qa, (first, first + 1, first + 2)))
    if not names:
        raise ModelError(
            "the model has no hinge or slide joint to move (name ball or free joints in motors=[...] to move them)"
        )
    A = np.zeros((m.nq, len(names)))
    for col, adr in enumerate(cols):
        if adr >= 0:
            A[adr, col] = 1.0
    return (
        Coupling(tuple(names), A, b, tuple(rotations)),
        np.array(lower, float),
        np.array(upper, float),
        np.array(home_key),
    )


def _identity_coupling(m: mujoco.MjModel, held: np.ndarray | None = None):
    """Motors = the hinge and slide joints; free and ball joints held (at qpos0 by default)."""
    joints = [j for j in range(m.njnt) if int(m.jnt_type[j]) in (_HINGE, _SLIDE)]
    return _joint_motors(m, joints, m.qpos0.copy() if held is None else held)


def _vector(value: Any, n: int, what: str, default: np.ndarray) -> np.ndarray:
    if value is None:
        return np.asarray(default, dtype=np.float64).copy()
    return check_array(value, what, (n,), float32=True)


def _filtered_pairs(m: mujoco.MjModel) -> list[tuple[int, int]]:
    """The geom pairs MuJoCo's collision filter lets through (besides declared ``<pair>`` elements).

    MuJoCo's rules (its documentation's "Collision detection"; MJX's
    ``geom_pairs`` applies the same, ``tests/test_model.py`` checks they
    agree): bodies welded together never collide, nor (unless the
    ``filterparent`` flag is disabled) a body and its parent, except with the
    world; body pairs named by ``<exclude>`` do not; two geoms collide when
    one's ``contype`` shares a bit with the other's ``conaffinity``; plane-plane
    and plane-heightfield pairs are skipped. Each pair is ordered by geom
    type (the lower first), as MJX orders them. Pure host code, so loading a
    model does not import MJX (a second on a small CPU).
    """
    contype, conaff, gtype = m.geom_contype, m.geom_conaffinity, m.geom_type
    active = (contype | conaff) != 0
    excluded = {int(x) for x in m.exclude_signature}
    filterparent = not (m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    plane, hfield = int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD)
    geoms = [
        [g for g in range(m.body_geomadr[b], m.body_geomadr[b] + m.body_geomnum[b]) if active[g]]
        for b in range(m.nbody)
    ]
    weld = m.body_weldid
    out = []
    for b1 in range(m.nbody):
        if not geoms[b1]:
            continue
        w1 = weld[b1]
        w1_parent = weld[m.body_parentid[w1]]
        for b2 in range(b1, m.nbody):
            if not geoms[b2] or ((b1 << 16) + b2) in excluded:
                continue
            w2 = weld[b2]
            if w1 == w2:
                continue  # one rigid body
            if filterparent and w1 != 0 and w2 != 0 and (w1 == weld[m.body_parentid[w2]] or w2 == w1_parent):
                continue  # parent and child
            for g1 in geoms[b1]:
                for g2 in geoms[b2]:
                    a, b = (g1, g2) if gtype[g1] <= gtype[g2] else (g2, g1)
                    if gtype[a] == plane and gtype[b] in (plane, hfield):
                        continue
                    if (contype[a] & conaff[b]) or (contype[b] & conaff[a]):
                        out.append((int(a), int(b)))
    return out


def _pairs(m: mujoco.MjModel) -> ContactPairs:
    """Declared ``<pair>`` elements plus contype/conaffinity-filtered pairs."""
    seen, g1s, g2s = set(), [], []

    def add(a: int, b: int) -> None:
        key = (min(a, b), max(a, b))
        if a != b and key not in seen:
            seen.add(key)
            g1s.append(a)
            g2s.append(b)

    for i in range(m.npair):
        add(int(m.pair_geom1[i]), int(m.pair_geom2[i]))
    for a, b in _filtered_pairs(m):
        add(a, b)
    names = tuple(f"{geom_name(m, a)}|{geom_name(m, b)}" for a, b in zip(g1s, g2s))
    return ContactPairs(np.array(g1s, dtype=np.int32), np.array(g2s, dtype=np.int32), names)


def _hash(m: mujoco.MjModel, coupling: Coupling, lower, upper) -> str:
    h = hashlib.sha256()
    for arr in (
        m.body_parentid,
        m.body_pos,
        m.body_quat,
        m.body_mocapid,
        m.jnt_type,
        m.jnt_bodyid,
        m.jnt_pos,
        m.jnt_axis,
        m.qpos0,
        m.geom_type,
        m.geom_bodyid,
        m.geom_size,
        m.geom_pos,
        m.geom_quat,
        m.site_bodyid,
        m.site_pos,
        m.site_quat,
        coupling.A,
        coupling.b,
        lower,
        upper,
    ):
        a = np.ascontiguousarray(arr)
        h.update(np.round(a.astype(np.float64), 9).tobytes() if a.dtype.kind == "f" else a.tobytes())
    h.update("\n".join(coupling.motor_names).encode())
    # (only where present, so that the hashes of models without them stay as they were)
    if coupling.rotations:
        h.update(np.asarray([[r.qpos_adr, *r.motors] for r in coupling.rotations], np.int64).tobytes())
    if m.nmesh:
        h.update(np.round(m.mesh_vert.astype(np.float64), 9).tobytes() + m.geom_dataid.tobytes())
    return h.hexdigest()


def _movers(m: mujoco.MjModel, coupling: Coupling) -> np.ndarray:
    """Per body, the body whose motion carries it (0: the world; a mocap body itself).

    Two bodies with the same mover keep their relative pose whatever the
    motors do. A joint moves when the coupling drives it (a nonzero row of
    ``A``, or rotation motors); a free joint that does not move places its
    body in the world.
    """
    rot = {int(r.qpos_adr) for r in coupling.rotations}
    A = coupling.A
    key = np.zeros(m.nbody, dtype=int)
    for bid in range(1, m.nbody):
        k = int(key[m.body_parentid[bid]])
        if m.body_mocapid[bid] >= 0:
            k = bid
        for j in range(int(m.body_jntadr[bid]), int(m.body_jntadr[bid]) + int(m.body_jntnum[bid])):
            kind, adr = int(m.jnt_type[j]), int(m.jnt_qposadr[j])
            if kind in (_HINGE, _SLIDE):
                moving = bool(np.any(A[adr] != 0.0))
            elif kind == _BALL:
                moving = adr in rot
            else:
                moving = (adr + 3) in rot or bool(np.any(A[adr : adr + 3] != 0.0))
                if not moving:
                    k = 0
            if moving:
                k = bid
        key[bid] = k
    return key


def _split_constant_pairs(m: mujoco.MjModel, pairs: ContactPairs, coupling: Coupling):
    """(pairs the motors (or the world objects) can move relative to each other, the others)."""
    movers = _movers(m, coupling)
    same = movers[m.geom_bodyid[pairs.geom1]] == movers[m.geom_bodyid[pairs.geom2]]

    def take(mask):
        ids = np.nonzero(mask)[0]
        return ContactPairs(pairs.geom1[ids], pairs.geom2[ids], tuple(pairs.names[i] for i in ids))

    return take(~same), take(same)


def _geom_label(m: mujoco.MjModel, g: int) -> str:
    kind = mujoco.mjtGeom(int(m.geom_type[g])).name.removeprefix("mjGEOM_").lower()
    return f"{geom_name(m, g)} ({kind})"


def _joint_label(m: mujoco.MjModel, j: int) -> str:
    kind = mujoco.mjtJoint(int(m.jnt_type[j])).name.removeprefix("mjJNT_").lower()
    return f"{_joint_name(m, j)} ({kind})"


def _mjx_contacts_note(m: mujoco.MjModel, pairs: ContactPairs, bad: list[int]) -> str:
    geoms = sorted(
        {
            int(g)
            for i in bad
            for g in (pairs.geom1[i], pairs.geom2[i])
            if not _contacts.geom_supported(int(m.geom_type[g]))
        }
    )
    return (
        f"contacts: {len(bad)} of {len(pairs.geom1)} contact pairs involve geoms the library's own "
        f"distance functions do not handle ({short_list([_geom_label(m, g) for g in geoms])}), so all "
        f"{len(pairs.geom1)} pairs go through MJX's general collision pipeline: expect minutes of "
        "compile on a small CPU and one to three orders of magnitude fewer postures/s than the "
        "library's own path (measured on a 2-core CPU: 1 118 pairs, 206 s to compile, 9 postures/s); "
        "leave these pairs out (contype/conaffinity or <exclude>) to stay on the fast path"
    )


def load_robot(
    source: Any,
    *,
    motors: Sequence[str] | None = None,
    hold: Any = None,
    coupling: Coupling | tuple[Any, np.ndarray, np.ndarray] | None = None,
    lower: Any = None,
    upper: Any = None,
    home: Any = None,
    home_weights: Any = None,
    velocity_limits: Any = None,
    name: str | None = None,
    contacts: str = "auto",
    kinematics: str = "auto",
    broad_phase: bool | str = True,
) -> Robot:
    """Load a robot from an MJCF/URDF file, an XML string or a ``mujoco.MjModel``.

    Args:
      source: path to ``.xml``/``.urdf`` (URDF goes through MuJoCo's compiler),
        an XML string, or a compiled ``mujoco.MjModel``.
      motors: names of the joints to move, in motor order; every other joint
        is held (see ``hold``). A hinge or slide joint is one motor (its
        position); a ball joint three, ``NAME:rx``, ``NAME:ry``, ``NAME:rz``
        (a rotation vector, rad, applied to the held orientation in the
        parent's frame); a free joint (a floating base) six, ``NAME:x``,
        ``NAME:y``, ``NAME:z`` (m, the offset from the held position in world
        coordinates) then ``NAME:rx``, ``NAME:ry``, ``NAME:rz`` (a rotation
        vector in world coordinates, applied to the held orientation). See
        :class:`RotationMotors`. Default: every hinge and slide joint.
      hold: where the joints that are no motors stay (and the reference pose
        of rotation and floating-base motors): (nq,) joint positions, or a
        keyframe: its name, its index (an int) or ``"#K"`` (for unnamed
        keyframes); default the model's ``qpos0``.
      coupling: ``(motor_names, A, b)`` with ``qpos = A @ q + b`` (or a
        :class:`Coupling`, which may drive rotations); instead of ``motors``.
      lower, upper: (n_motors,) motor limits; default: the joint ranges
        (unlimited hinges get [-pi, pi], unlimited slides [-1, 1] m; a
        floating base's position motors [-1, 1] m, rotation motors [-pi, pi],
        a limited ball joint's rotation motors +-its range); with a coupling,
        a motor named after a joint takes that joint's range and any other
        motor gets [-pi, pi].
      home: (n_motors,) home posture, or a keyframe (a name, an index or
        ``"#K"``, as for ``hold``; its joint positions of the motors' joints,
        rotation and floating-base motors 0, the held pose; not with a
        coupling). Default, without a coupling: keyframe ``"home"`` when the
        model has one, else the model's keyframe when it has exactly one
        (named or not; clipped to the limits), else the zero posture clipped
        to the limits. :attr:`Robot.home_source` and :meth:`Robot.summary`
        say which; a home posture in collision gets a
        :class:`~ngik_jax.errors.HomeCollisionWarning` naming the pairs.
      home_weights: (n_motors,) home-posture weights; default ones.
      velocity_limits: (n_motors,) speed limits (rad/s or m/s); default 1.0.
      name: the robot's name; default the model's (``<mujoco model=...>``),
        or for an unnamed model the file's name without its suffix
        (``"model"`` for an XML string or an ``MjModel``).
      contacts: ``"primitive"`` (the library's own distance functions),
        ``"mjx"`` or ``"auto"`` (primitive when every contact pair is made of
        geoms the library handles; MJX otherwise, with a
        :class:`~ngik_jax.errors.SlowPathWarning` that names the geoms).
      kinematics: ``"tree"`` (the library's level-parallel pass: hinge, slide,
        ball and free joints), ``"mjx"`` or ``"auto"`` (tree).
      broad_phase: cull far pairs before the exact distances (default True,
        see :attr:`Robot.broad_phase`); False for the exact narrow phase on
        every pair, e.g. to measure what the broad phase saves; or a policy
        of :data:`ngik_jax.broadphase.POLICIES` (``"all"``, ``"meshes"``,
        ``"none"``) instead of the platform's default
        (:data:`ngik_jax.broadphase.PLATFORM_DEFAULT`).

    The contact pairs are MuJoCo's (``<pair>`` elements, then the
    contype/conaffinity-filtered geom pairs without parent-child pairs and
    ``<exclude>`` pairs) less those whose relative pose no motor can change
    (two geoms carried by the same moving body, or both fixed in the world):
    they are in :attr:`Robot.dropped_pairs`, and :meth:`Robot.summary` tells
    how many there are and whether any of them touch.

    Returns:
      The :class:`Robot`.

    Raises:
      ModelError: the file is missing or malformed, or has nothing to move.
      UnknownNameError: a motor or keyframe name (or keyframe index) that is
        not in the model; unnamed keyframes are listed as ``#K``.
      ShapeError, InvalidParameterError: bad limits, home, hold or coupling.

    Example:
      The shipped two-joint arm (the file behind
      :func:`ngik_jax.robots.two_link_arm`) loaded from its path, its motors
      its hinges (the default); a one-joint body from an MJCF string; and the
      arm's compiled model with one motor driving both joints through a
      coupling ``qpos = A @ q + b`` (limits are then given explicitly):

      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.load_robot(nj.robots.models.path(nj.robots.TWO_LINK_ARM))
      >>> arm.motor_names, arm.contacts, arm.kinematics
      (('shoulder', 'elbow'), 'primitive', 'tree')
      >>> nj.load_robot('<mujoco><worldbody><body><joint name="a"/><geom size=".1"/></body></worldbody></mujoco>').motor_names
      ('a',)
      >>> one = nj.load_robot(arm.mj_model, coupling=(["both"], [[1.0], [0.5]], [0.0, 0.0]),
      ...                     lower=[-1.0], upper=[1.0], name="one motor")
      >>> one.n_motors, one.qpos(np.array([0.4])).tolist()
      (1, [0.4, 0.2])

      A floating body with a free joint, its six floating-base motors and one
      hinge; the world pose it is held at is the model's:

      >>> xml = '''<mujoco><worldbody><body name="base" pos="0 0 1"><freejoint name="root"/>
      ...   <geom size=".1"/><body pos=".2 0 0"><joint name="elbow"/><geom size=".05"/></body>
      ... </body></worldbody></mujoco>'''
      >>> fb = nj.load_robot(xml, motors=["root", "elbow"])
      >>> fb.motor_names
      ('root:x', 'root:y', 'root:z', 'root:rx', 'root:ry', 'root:rz', 'elbow')
      >>> fb.qpos(np.array([0.1, 0, 0, 0, 0, np.pi / 2, 0.3])).round(4).tolist()
      [0.1, 0.0, 1.0, 0.7071, 0.0, 0.0, 0.7071, 0.3]
    """
    m, stem = _compile(source)
    _check_joint_ranges(m, stem)
    if name is not None and not isinstance(name, str):
        raise InvalidParameterError(f"name must be a str or None, got {name!r}")
    held = _held_qpos(m, hold)
    default_coupling, dlo, dhi, home_key = _identity_coupling(m, held)
    if motors is not None and coupling is not None:
        raise InvalidParameterError("give motors or a coupling, not both")
    if motors is not None:
        if not isinstance(motors, list | tuple | np.ndarray) or not all(isinstance(n, str) for n in motors):
            raise InvalidParameterError(f"motors must be a list of joint names, got {motors!r}")
        joint_names = [_joint_name(m, j) for j in range(m.njnt)]
        ids = []
        for nm in motors:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, nm)
            if j < 0:
                raise unknown_name("joint", nm, joint_names)
            ids.append(j)
        if len(set(ids)) != len(ids):
            raise InvalidParameterError(f"motors names a joint twice: {list(motors)}")
        coup, dlo, dhi, home_key = _joint_motors(m, ids, held)
    elif coupling is None:
        coup = default_coupling
    else:
        rotations = tuple(coupling.rotations) if isinstance(coupling, Coupling) else ()
        if not isinstance(coupling, Coupling | tuple | list) or len(coupling) < 3:
            raise InvalidParameterError(f"coupling must be a Coupling or (motor_names, A, b), got {coupling!r}"[:200])
        names, A, b = tuple(coupling)[:3]
        if not isinstance(names, list | tuple | np.ndarray) or not all(isinstance(nm, str) and nm for nm in names):
            raise InvalidParameterError(f"coupling motor names must be a list of non-empty str, got {names!r}")
        names = tuple(names)
        A = as_float64(A, "coupling A")
        b = as_float64(b, "coupling b")
        if A.shape != (m.nq, len(names)) or b.shape != (m.nq,):
            raise ShapeError(
                f"coupling A must be (nq={m.nq}, n_motors={len(names)}) and b ({m.nq},), got {A.shape} and {b.shape}"
            )
        for what, arr in (("coupling A", A), ("coupling b", b)):
            if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > _F32_MAX):
                raise InvalidParameterError(
                    f"{what} must be finite (in float32): it holds NaN, infinite or overflowing values"
                )
        if len(set(names)) != len(names):
            raise ModelError("coupling motor names must be unique")
        rotations = tuple(RotationMotors(int(r[0]), tuple(int(i) for i in r[1])) for r in rotations)
        for r in rotations:
            if len(r.motors) != 3 or not all(0 <= i < len(names) for i in r.motors):
                raise ShapeError(f"rotation motors {r} must name three of the {len(names)} motors")
        coup = Coupling(names, A, b, rotations)
        # a motor named after a joint takes that joint's range by default; others get [-pi, pi]
        ranges = dict(zip(default_coupling.motor_names, zip(dlo, dhi)))
        dlo = np.array([ranges.get(nm, (-np.pi, np.pi))[0] for nm in names])
        dhi = np.array([ranges.get(nm, (-np.pi, np.pi))[1] for nm in names])
        home_key = np.full(len(names), -1)
    quat_rows = _quaternion_rows(m)
    bad = [_joint_label(m, j) for j, rows in quat_rows.items() if np.any(coup.A[rows] != 0.0)]
    if bad:
        raise ModelError(
            f"the coupling moves the quaternions of joints {bad} linearly: drive a ball "
            "or free joint's rotation with rotation motors (motors=[...] does)"
        )
    n = len(coup.motor_names)
    lo = _vector(lower, n, "lower", dlo)
    hi = _vector(upper, n, "upper", dhi)
    if np.any(lo > hi):
        bad = [coup.motor_names[i] for i in np.nonzero(lo > hi)[0]]
        raise InvalidParameterError(f"lower > upper for motors {bad}")
    home_v, home_source = _home(m, home, coupling is not None, home_key, n, lo, hi)
    outside = np.nonzero((home_v < lo) | (home_v > hi))[0]
    if len(outside):
        i = int(outside[0])
        raise InvalidParameterError(
            f"home must lie within the motor limits: motor {coup.motor_names[i]!r} is at {home_v[i]:g}, outside "
            f"[{lo[i]:g}, {hi[i]:g}]" + (f" ({len(outside)} motors are outside)" if len(outside) > 1 else "")
        )
    weights = _vector(home_weights, n, "home_weights", np.ones(n))
    if np.any(weights < 0):
        raise InvalidParameterError("home_weights must be non-negative")
    vel = _vector(velocity_limits, n, "velocity_limits", np.ones(n))
    if np.any(vel <= 0):
        raise InvalidParameterError("velocity_limits must be positive")

    sites = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) or f"site{i}" for i in range(m.nsite)]
    bodies = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}" for i in range(m.nbody)]
    frame_names = tuple(sites + bodies)
    index: dict[str, int] = {}
    for i, s in enumerate(sites):
        index.setdefault(s, i)
        index[f"site:{s}"] = i
    for i, bname in enumerate(bodies):
        index.setdefault(bname, m.nsite + i)
        index[f"body:{bname}"] = m.nsite + i

    pairs, dropped = _split_constant_pairs(m, _pairs(m), coup)
    if not isinstance(contacts, str) or contacts not in ("auto", "primitive", "mjx"):
        raise InvalidParameterError(f"contacts must be 'auto', 'primitive' or 'mjx', got {contacts!r}")
    bad_pairs = [
        i
        for i, (a, b) in enumerate(zip(pairs.geom1, pairs.geom2))
        if _contacts.pair_kind(int(m.geom_type[a]), int(m.geom_type[b])) is None
    ]
    notes = []
    if contacts == "primitive" and bad_pairs:
        raise ModelError(
            "contacts='primitive': "
            + _mjx_contacts_note(m, pairs, bad_pairs).partition(": ")[2].split(", so all")[0]
            + "; use contacts='mjx' (slow) or leave those pairs out"
        )
    if not isinstance(kinematics, str) or kinematics not in ("auto", "tree", "mjx"):
        raise InvalidParameterError(f"kinematics must be 'auto', 'tree' or 'mjx', got {kinematics!r}")
    from ngik_jax.geometry import treefk

    if kinematics == "tree" and not treefk.supported(m):
        raise ModelError("the tree kinematics path cannot handle this model's joints; use kinematics='mjx'")
    kin = "tree" if kinematics == "tree" or (kinematics == "auto" and treefk.supported(m)) else "mjx"
    backend = "primitive" if (contacts == "primitive" or (contacts == "auto" and not bad_pairs)) else "mjx"
    if backend == "mjx" and contacts == "auto" and bad_pairs:
        notes.append(_mjx_contacts_note(m, pairs, bad_pairs))
    robot_name = name or _model_name(m, stem)
    robot = Robot(
        name=robot_name,
        mj_model=m,
        coupling=coup,
        lower=lo,
        upper=hi,
        home=home_v,
        home_weights=weights,
        velocity_limits=vel,
        frame_names=frame_names,
        pairs=pairs,
        contacts=backend,
        kinematics=kin,
        model_hash=_hash(m, coup, lo, hi),
        _frame_index=index,
        dropped_pairs=dropped,
        notes=tuple(notes),
        broad_phase=_check_broad_phase(broad_phase),
        home_source=home_source,
    )
    object.__setattr__(robot, "home_contacts", tuple(touching_pairs(robot, pairs)))
    for note in notes:
        warnings.warn(f"robot {robot_name!r}: {note}", SlowPathWarning, stacklevel=2)
    if robot.home_contacts:
        warnings.warn(f"robot {robot_name!r}: {_home_collision_note(robot)}", HomeCollisionWarning, stacklevel=2)
    return robot


def _home_collision_note(robot: Robot) -> str:
    source = "given as home=" if robot.home_source == "given" else robot.home_source
    return (
        f"the home posture ({source}) is in collision: {penetrating_text(robot.home_contacts)}; give home= "
        "(a posture, or a keyframe by name or index) clear of contacts"
    )


def _home(m: mujoco.MjModel, home: Any, coupled: bool, home_key: np.ndarray, n: int, lo, hi):
    """The home posture (n,) and where it comes from (for :attr:`Robot.home_source`).

    ``home``: None (the default rule, see :func:`load_robot`), a keyframe (a
    name or an index) or (n,) motor values. ``home_key[i]`` is the qpos
    address motor ``i``'s value is read from in a keyframe, -1 for none
    (rotation and floating-base motors: 0, the held pose).
    """
    implicit = False
    if home is None and not coupled:
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        if key < 0 and m.nkey == 1:  # the model's only keyframe, whatever its name
            key, implicit = 0, True
        home = key if key >= 0 else None
    if home is None:
        return np.clip(np.zeros(n), lo, hi), "the zero posture, clipped to the motor limits"
    if not _is_keyframe_ref(home):
        return _vector(home, n, "home", np.zeros(n)), "given"
    key = _keyframe(m, home, "home")
    if coupled:
        raise InvalidParameterError(
            f"home: keyframe {_keyframe_label(m, key)} gives joint positions, and with a coupling the motors "
            "are no joints: give home as motor values (n_motors,)"
        )
    q = np.where(home_key >= 0, m.key_qpos[key][np.maximum(home_key, 0)], 0.0)
    source = f"keyframe {_keyframe_label(m, key)}"
    if implicit:
        source += ", the model's only keyframe"
        if np.any((q < lo) | (q > hi)):
            q, source = np.clip(q, lo, hi), source + ", clipped to the motor limits"
    return q, source


def _quaternion_rows(m: mujoco.MjModel) -> dict[int, list[int]]:
    """Ball and free joints -> the qpos rows of their quaternions."""
    out = {}
    for j in range(m.njnt):
        kind, adr = int(m.jnt_type[j]), int(m.jnt_qposadr[j])
        if kind == _BALL:
            out[j] = list(range(adr, adr + 4))
        elif kind == _FREE:
            out[j] = list(range(adr + 3, adr + 7))
    return out
