"""Robot models: an MJCF (or URDF) model plus the map from motor space to joints.

A :class:`Robot` holds a compiled MuJoCo model, its MJX twin, and everything
the optimizer needs to work in *motor space*: motor names, limits, a home
posture, and the constant linear coupling ``qpos = A @ q + b`` from the motor
values ``q`` to the model's joint positions (the iCub's hands and eyes drive
several joints per motor). A model with no coupling gets the identity over its
hinge and slide joints.

Users refer to body parts by name: every site and body is a *frame*
(position and rotation matrix) that cost terms and task functions look up once,
when they are built.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np

from ngik_jax.errors import (
    InvalidParameterError,
    as_float64,
    ModelError,
    ShapeError,
    unknown_name,
)

__all__ = ["Robot", "Coupling", "ContactPairs", "load_robot"]

# Geom types the library's own distance functions handle (see contacts.py).
_PLANE, _SPHERE, _CAPSULE, _BOX = (
    int(mujoco.mjtGeom.mjGEOM_PLANE),
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_BOX),
)
_PRIMITIVE = {_PLANE, _SPHERE, _CAPSULE, _BOX}
_F32_MAX = float(np.finfo(np.float32).max)
_HINGE, _SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)


class Coupling(NamedTuple):
    """Constant linear map from motor values to joint positions.

    Attributes:
      motor_names: the names of the motors, in the order of ``q``.
      A: (nq, n_motors) matrix.
      b: (nq,) offset, so that ``qpos = A @ q + b`` (radians / meters).
    """

    motor_names: tuple[str, ...]
    A: np.ndarray
    b: np.ndarray


class ContactPairs(NamedTuple):
    """The geom pairs whose distances the kinematics reports.

    Attributes:
      geom1, geom2: (npair,) geom ids.
      names: (npair,) ``"geomA|geomB"`` labels.
    """

    geom1: np.ndarray
    geom2: np.ndarray
    names: tuple[str, ...]


@dataclass(frozen=True, eq=False)
class Robot:
    """A robot model ready for batched kinematics.

    Build one with :func:`load_robot` (or :func:`ngik_jax.robots.icub`).

    Attributes:
      name: the model's name.
      mj_model: the compiled C MuJoCo model (host side).
      coupling: motor names and the ``qpos = A @ q + b`` map.
      lower, upper: (n_motors,) motor limits (radians or meters).
      home: (n_motors,) the home posture.
      home_weights: (n_motors,) per-motor weights of the home-posture cost.
      velocity_limits: (n_motors,) joint speed limits used to time plans.
      frame_names: names of all frames: sites first, then bodies.
      pairs: the declared contact pairs.
      contacts: ``"primitive"`` (the library's capsule/sphere/box distances) or
        ``"mjx"`` (MJX's general collision pipeline).
      kinematics: ``"tree"`` (the library's level-parallel pass, hinge and slide
        joints) or ``"mjx"`` (MJX's kinematics).
      model_hash: SHA-256 of the kinematics, geometry and coupling.

    Example:
      >>> import numpy as np, ngik_jax as nj
      >>> arm = nj.robots.two_link_arm()
      >>> arm.name, arm.n_motors, arm.motor_names, arm.mocap_names
      ('two_link_arm', 2, ('shoulder', 'elbow'), ('ball',))
      >>> arm.lower.tolist(), arm.upper.tolist()       # the joint range; unlimited hinges get [-pi, pi]
      ([-2.0, -3.141592653589793], [2.0, 3.141592653589793])
      >>> arm.frame("tip"), arm.motor("elbow"), arm.npair, arm.pairs.names   # the ball against both links
      (0, 1, 2, ('ball|upper', 'ball|fore'))
    """

    name: str
    mj_model: mujoco.MjModel
    coupling: Coupling
    lower: np.ndarray
    upper: np.ndarray
    home: np.ndarray
    home_weights: np.ndarray
    velocity_limits: np.ndarray
    frame_names: tuple[str, ...]
    pairs: ContactPairs
    contacts: str
    kinematics: str
    model_hash: str
    _frame_index: dict[str, int] = field(repr=False)
    _mjx: Any = field(default=None, repr=False)

    # ----------------------------------------------------------- sizes
    @property
    def motor_names(self) -> tuple[str, ...]:
        """Motor names in the order of a posture vector."""
        return self.coupling.motor_names

    @property
    def n_motors(self) -> int:
        """Dimension of motor space (41 for the iCub)."""
        return len(self.coupling.motor_names)

    @property
    def n_frames(self) -> int:
        """Number of frames (sites, then bodies) in :class:`~ngik_jax.Poses`."""
        return len(self.frame_names)

    @property
    def n_sites(self) -> int:
        """Number of sites (the first frames)."""
        return self.mj_model.nsite

    @property
    def npair(self) -> int:
        """Number of declared contact pairs (the length of ``Poses.contact_dist``)."""
        return len(self.pairs.geom1)

    @property
    def mocap_names(self) -> tuple[str, ...]:
        """Names of the movable world objects (MuJoCo mocap bodies)."""
        m = self.mj_model
        ids = [b for b in range(m.nbody) if m.body_mocapid[b] >= 0]
        ids.sort(key=lambda b: m.body_mocapid[b])
        return tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ids)

    @property
    def mjx_model(self):
        """The MJX model (built on first use; needs ``mujoco.mjx``)."""
        if self._mjx is None:
            from mujoco import mjx

            try:
                object.__setattr__(self, "_mjx", mjx.put_model(self.mj_model))
            except Exception as exc:  # MJX rejects some MuJoCo features
                raise ModelError(f"MJX cannot use model {self.name!r}: {exc}") from exc
        return self._mjx

    # ----------------------------------------------------------- names
    def frame(self, name: str) -> int:
        """Index of a site or body in the frame arrays of :class:`~ngik_jax.Poses`.

        Args:
          name: a site or body name; ``"site:NAME"`` or ``"body:NAME"`` picks one
            kind when a site and a body share a name (sites win otherwise).

        Raises:
          UnknownNameError: no such frame; the message lists close names.
        """
        if not isinstance(name, str):
            raise unknown_name("body or site", repr(name), self.frame_names)
        if name in self._frame_index:
            return self._frame_index[name]
        raise unknown_name("body or site", name, self.frame_names)

    def motor(self, name: str) -> int:
        """Index of a motor in the posture vector."""
        try:
            return self.motor_names.index(name)
        except ValueError:
            raise unknown_name("motor", name, self.motor_names) from None

    def geom(self, name: str) -> int:
        """Id of a geom by name."""
        gid = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            names = [self.mj_model.geom(i).name for i in range(self.mj_model.ngeom)]
            raise unknown_name("geom", name, [n for n in names if n])
        return gid

    def mocap(self, name: str) -> int:
        """Index of a movable world object in :class:`~ngik_jax.World` arrays."""
        names = self.mocap_names
        if name not in names:
            raise unknown_name("world object (mocap body)", name, names)
        return names.index(name)

    # ----------------------------------------------------------- postures
    def check_posture(self, q: Any, *, batch: bool = True) -> np.ndarray:
        """Validate a posture (or a batch) on the host and return it as float64.

        Args:
          q: (n_motors,) or, when ``batch``, (..., n_motors).

        Raises:
          ShapeError: the last axis is not ``n_motors``.
          InvalidParameterError: NaN or infinite entries.
        """
        arr = as_float64(q, f"posture for {self.name!r}")
        if arr.ndim == 0 or arr.shape[-1] != self.n_motors or (not batch and arr.ndim != 1):
            want = f"(..., {self.n_motors})" if batch else f"({self.n_motors},)"
            raise ShapeError(
                f"posture for {self.name!r} must have shape {want} "
                f"(motors: {self.n_motors}), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InvalidParameterError("posture contains NaN or infinite values")
        if np.any(np.abs(arr) > _F32_MAX):
            raise InvalidParameterError("posture has values beyond the float32 range (the device's)")
        return arr

    def qpos(self, q: np.ndarray) -> np.ndarray:
        """Joint positions (nq,) of a motor posture (host, NumPy)."""
        q = self.check_posture(q)
        return q @ self.coupling.A.T + self.coupling.b

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Clip a posture to the motor limits (host, NumPy)."""
        return np.clip(self.check_posture(q), self.lower, self.upper)

    def random_postures(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` postures drawn uniformly within the motor limits, (n, n_motors)."""
        return rng.uniform(self.lower, self.upper, size=(n, self.n_motors))


# --------------------------------------------------------------------- loading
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
    raise ModelError(
        f"a model is a path, an XML string or a mujoco.MjModel, got {type(source).__name__}"
    )


def _identity_coupling(m: mujoco.MjModel) -> tuple[Coupling, np.ndarray, np.ndarray]:
    """Motors = the hinge and slide joints; free and ball joints stay at qpos0."""
    cols, names, lower, upper = [], [], [], []
    for j in range(m.njnt):
        if int(m.jnt_type[j]) not in (_HINGE, _SLIDE):
            continue
        cols.append(m.jnt_qposadr[j])
        names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}")
        if m.jnt_limited[j]:
            lo, hi = m.jnt_range[j]
        elif int(m.jnt_type[j]) == _HINGE:
            lo, hi = -np.pi, np.pi
        else:
            lo, hi = -1.0, 1.0
        lower.append(lo)
        upper.append(hi)
    if not cols:
        raise ModelError("the model has no hinge or slide joint to move")
    A = np.zeros((m.nq, len(cols)))
    A[cols, np.arange(len(cols))] = 1.0
    b = m.qpos0.copy()
    b[cols] = 0.0
    return Coupling(tuple(names), A, b), np.array(lower), np.array(upper)


def _vector(value: Any, n: int, what: str, default: np.ndarray) -> np.ndarray:
    if value is None:
        return np.asarray(default, dtype=np.float64).copy()
    arr = as_float64(value, what)
    if arr.shape != (n,):
        raise ShapeError(f"{what} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{what} contains NaN or infinite values")
    return arr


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
    from mujoco.mjx._src import collision_driver  # the same filtering rules as MJX

    for a, b, pair_id in collision_driver.geom_pairs(m):
        if pair_id < 0:
            add(int(a), int(b))
    names = tuple(
        f"{m.geom(a).name or a}|{m.geom(b).name or b}" for a, b in zip(g1s, g2s)
    )
    return ContactPairs(np.array(g1s, dtype=np.int32), np.array(g2s, dtype=np.int32), names)


def _hash(m: mujoco.MjModel, coupling: Coupling, lower, upper) -> str:
    h = hashlib.sha256()
    for arr in (
        m.body_parentid, m.body_pos, m.body_quat, m.body_mocapid,
        m.jnt_type, m.jnt_bodyid, m.jnt_pos, m.jnt_axis, m.qpos0,
        m.geom_type, m.geom_bodyid, m.geom_size, m.geom_pos, m.geom_quat,
        m.site_bodyid, m.site_pos, m.site_quat, coupling.A, coupling.b, lower, upper,
    ):
        a = np.ascontiguousarray(arr)
        h.update(np.round(a.astype(np.float64), 9).tobytes() if a.dtype.kind == "f" else a.tobytes())
    h.update("\n".join(coupling.motor_names).encode())
    return h.hexdigest()


def load_robot(
    source: Any,
    *,
    coupling: Coupling | tuple[Any, np.ndarray, np.ndarray] | None = None,
    lower: Any = None,
    upper: Any = None,
    home: Any = None,
    home_weights: Any = None,
    velocity_limits: Any = None,
    name: str | None = None,
    contacts: str = "auto",
    kinematics: str = "auto",
) -> Robot:
    """Load a robot from an MJCF/URDF file, an XML string or a ``mujoco.MjModel``.

    Args:
      source: path to ``.xml``/``.urdf`` (URDF goes through MuJoCo's compiler),
        an XML string, or a compiled ``mujoco.MjModel``.
      coupling: ``(motor_names, A, b)`` with ``qpos = A @ q + b``; default: the
        identity over hinge and slide joints (free and ball joints fixed).
      lower, upper: (n_motors,) motor limits; default: the joint ranges
        (unlimited hinges get [-pi, pi], unlimited slides [-1, 1] m); with a
        coupling, a motor named after a joint takes that joint's range and
        any other motor gets [-pi, pi].
      home: (n_motors,) home posture; default: keyframe ``"home"`` when the model
        has one and no coupling is given, else the clipped zero posture.
      home_weights: (n_motors,) home-posture weights; default ones.
      velocity_limits: (n_motors,) speed limits (rad/s or m/s); default 1.0.
      name: the robot's name; default the model's (``<mujoco model=...>``).
      contacts: ``"primitive"``, ``"mjx"`` or ``"auto"`` (primitive when every
        declared pair is made of planes, spheres, capsules and boxes, with no
        box-box or plane-box pair; MJX otherwise).
      kinematics: ``"tree"``, ``"mjx"`` or ``"auto"`` (tree when every joint is
        a hinge or a slide; MJX otherwise).

    Returns:
      The :class:`Robot`.

    Raises:
      ModelError: the file is missing or malformed, or has nothing to move.
      ShapeError, InvalidParameterError: bad limits, home or coupling.

    Example:
      The shipped two-joint arm (the file behind
      :func:`ngik_jax.robots.two_link_arm`) loaded from its path, its motors
      its hinges (the default); a one-joint body from an MJCF string; and the
      arm's compiled model with one motor driving both joints through a
      coupling ``qpos = A @ q + b`` (limits are then given explicitly):

      >>> import numpy as np, models, ngik_jax as nj
      >>> arm = nj.load_robot(models.path(nj.robots.TWO_LINK_ARM))
      >>> arm.motor_names, arm.contacts, arm.kinematics
      (('shoulder', 'elbow'), 'primitive', 'tree')
      >>> nj.load_robot('<mujoco><worldbody><body><joint name="a"/><geom size=".1"/></body></worldbody></mujoco>').motor_names
      ('a',)
      >>> one = nj.load_robot(arm.mj_model, coupling=(["both"], [[1.0], [0.5]], [0.0, 0.0]),
      ...                     lower=[-1.0], upper=[1.0], name="one motor")
      >>> one.n_motors, one.qpos(np.array([0.4])).tolist()
      (1, [0.4, 0.2])
    """
    m, stem = _compile(source)
    default_coupling, dlo, dhi = _identity_coupling(m)
    if coupling is None:
        coup = default_coupling
    else:
        names, A, b = coupling
        names = tuple(str(n) for n in names)
        A = np.asarray(A, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        if A.shape != (m.nq, len(names)) or b.shape != (m.nq,):
            raise ShapeError(
                f"coupling A must be (nq={m.nq}, n_motors={len(names)}) and b ({m.nq},), "
                f"got {A.shape} and {b.shape}"
            )
        if len(set(names)) != len(names):
            raise ModelError("coupling motor names must be unique")
        coup = Coupling(names, A, b)
        # a motor named after a joint takes that joint's range by default; others get [-pi, pi]
        ranges = dict(zip(default_coupling.motor_names, zip(dlo, dhi)))
        dlo = np.array([ranges.get(nm, (-np.pi, np.pi))[0] for nm in names])
        dhi = np.array([ranges.get(nm, (-np.pi, np.pi))[1] for nm in names])
    n = len(coup.motor_names)
    lo = _vector(lower, n, "lower", dlo)
    hi = _vector(upper, n, "upper", dhi)
    if np.any(lo > hi):
        bad = [coup.motor_names[i] for i in np.nonzero(lo > hi)[0]]
        raise InvalidParameterError(f"lower > upper for motors {bad}")
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    if home is None and coupling is None and key >= 0:
        home = m.key_qpos[key][[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in coup.motor_names]]
    home_v = _vector(home, n, "home", np.clip(np.zeros(n), lo, hi))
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

    pairs = _pairs(m)
    if not isinstance(contacts, str) or contacts not in ("auto", "primitive", "mjx"):
        raise InvalidParameterError(f"contacts must be 'auto', 'primitive' or 'mjx', got {contacts!r}")
    supported = _primitive_supported(m, pairs)
    if contacts == "primitive" and not supported:
        raise ModelError(
            "the primitive contact path handles plane, sphere, capsule and box pairs "
            "(no box-box, plane-box); use contacts='mjx' for this model"
        )
    if not isinstance(kinematics, str) or kinematics not in ("auto", "tree", "mjx"):
        raise InvalidParameterError(f"kinematics must be 'auto', 'tree' or 'mjx', got {kinematics!r}")
    from ngik_jax import treefk

    if kinematics == "tree" and not treefk.supported(m):
        raise ModelError("the tree kinematics path handles hinge and slide joints only; use kinematics='mjx'")
    kin = "tree" if kinematics == "tree" or (kinematics == "auto" and treefk.supported(m)) else "mjx"
    backend = "primitive" if (contacts == "primitive" or (contacts == "auto" and supported)) else "mjx"
    robot_name = name or (m.names[: m.names.index(b"\0")].decode() if m.names else "") or stem
    return Robot(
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
    )


def _primitive_supported(m: mujoco.MjModel, pairs: ContactPairs) -> bool:
    for a, b in zip(pairs.geom1, pairs.geom2):
        ta, tb = int(m.geom_type[a]), int(m.geom_type[b])
        if ta not in _PRIMITIVE or tb not in _PRIMITIVE:
            return False
        if {ta, tb} <= {_BOX, _PLANE}:
            return False
    return True
