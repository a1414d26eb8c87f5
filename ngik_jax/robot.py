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

Robots are made by :func:`~ngik_jax.load_robot`, which lives in
:mod:`ngik_jax.loading` (compiling the model, choosing motors, limits, home
posture and contact pairs); ``from ngik_jax.robot import load_robot`` keeps
working.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import mujoco
import numpy as np

from ngik_jax import checks
from ngik_jax.errors import (
    InvalidParameterError,
    ModelError,
    ShapeError,
    as_float64,
    unknown_name,
)
from ngik_jax.geometry._mjx import mjx as _load_mjx

__all__ = ["Robot", "Coupling", "RotationMotors", "ContactPairs", "load_robot", "coupled_qpos", "geom_name"]  # noqa: F822

# defined in ngik_jax.loading (which imports this module): served on first use, see __getattr__
_LOADING = frozenset({"load_robot", "FREE_POSITION_RANGE"})

_F32_MAX = float(np.finfo(np.float32).max)


class RotationMotors(NamedTuple):
    """Three motors that turn a ball or free joint: a rotation vector.

    The joint's quaternion (qpos entries ``qpos_adr .. qpos_adr + 3``) is
    ``exp(r) * b[qpos_adr : qpos_adr + 4]`` (quaternion product), where ``r``
    is the rotation vector (rad) made of the three motors and ``b`` the
    coupling's offset: the rotation by ``|r|`` about ``r / |r|`` applied to the
    held orientation. For a free joint, ``r`` is in world coordinates; for a
    ball joint, in the coordinates of the joint's parent frame.

    Attributes:
      qpos_adr: qpos address of the joint's quaternion (``w, x, y, z``).
      motors: indices of the three motors (x, y, z components of ``r``).
    """

    qpos_adr: int
    motors: tuple[int, int, int]


class Coupling(NamedTuple):
    """The map from motor values to joint positions.

    ``qpos = A @ q + b``, then, for each of ``rotations``, the quaternion of a
    ball or free joint from a rotation vector of three motors (see
    :class:`RotationMotors`). The rows of ``A`` for a quaternion are zero.

    Attributes:
      motor_names: the names of the motors, in the order of ``q``.
      A: (nq, n_motors) matrix.
      b: (nq,) offset, so that ``qpos = A @ q + b`` (radians / meters).
      rotations: the ball and free joints turned by motors (none by default).
    """

    motor_names: tuple[str, ...]
    A: np.ndarray
    b: np.ndarray
    rotations: tuple[RotationMotors, ...] = ()


def _quat_exp_mul(r, qref, xp):
    """``exp(r) * qref`` for rotation vectors ``r`` (..., 3) and quaternions qref (4,)."""
    th2 = xp.sum(r * r, axis=-1)
    small = th2 < 1e-6
    th = xp.sqrt(xp.where(small, 1.0, th2))
    w = xp.where(small, 1.0 - th2 / 8.0, xp.cos(0.5 * th))
    s = xp.where(small, 0.5 - th2 / 48.0, xp.sin(0.5 * th) / th)
    vx, vy, vz = s * r[..., 0], s * r[..., 1], s * r[..., 2]
    a, b, c, d = (qref[i] for i in range(4))
    return xp.stack(
        [
            w * a - vx * b - vy * c - vz * d,
            w * b + vx * a + vy * d - vz * c,
            w * c - vx * d + vy * a + vz * b,
            w * d + vx * c - vy * b + vz * a,
        ],
        axis=-1,
    )


def coupled_qpos(coupling: Coupling, q, A=None, b=None, xp=np):
    """Joint positions of motor values ``q`` (..., n_motors): ``A q + b`` and the rotations.

    ``xp`` is ``numpy`` (host) or ``jax.numpy`` (device); ``A`` and ``b``
    replace the coupling's arrays (e.g. float32 copies on the device).
    """
    A = coupling.A if A is None else A
    b = coupling.b if b is None else b
    qpos = q @ A.T + b
    for rot in coupling.rotations:
        adr = int(rot.qpos_adr)
        quat = _quat_exp_mul(q[..., list(rot.motors)], b[adr : adr + 4], xp)
        if xp is np:
            qpos = np.array(qpos)
            qpos[..., adr : adr + 4] = quat
        else:
            qpos = qpos.at[..., adr : adr + 4].set(quat)
    return qpos


class ContactPairs(NamedTuple):
    """The geom pairs whose distances the kinematics reports.

    Attributes:
      geom1, geom2: (npair,) geom ids.
      names: (npair,) ``"geomA|geomB"`` labels (an unnamed geom is
        ``BODY:geomK``, see :func:`geom_name`).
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
      pairs: the contact pairs whose distances the kinematics reports.
      contacts: ``"primitive"`` (the library's own distance functions) or
        ``"mjx"`` (MJX's general collision pipeline).
      kinematics: ``"tree"`` (the library's level-parallel pass) or ``"mjx"``
        (MJX's kinematics).
      model_hash: SHA-256 of the kinematics, geometry and coupling.
      dropped_pairs: MuJoCo's contact pairs left out because no motor can
        change their relative pose (see :func:`load_robot`).
      notes: why any part runs on MJX's slower path, and what it costs
        (empty on the fast path).
      broad_phase: a cost computes the exact distances of the GJK pair kinds
        only for pairs whose bounding capsules come within the largest
        distance its terms read (:mod:`ngik_jax.broadphase`); False: every
        pair exactly, always; a policy string (``"all"``, ``"meshes"``,
        ``"none"``, :data:`ngik_jax.broadphase.POLICIES`): which GJK kinds
        it culls, instead of the platform's default for True
        (:data:`ngik_jax.broadphase.PLATFORM_DEFAULT`).
      home_source: where :attr:`home` comes from: ``"given"`` (``home=``),
        ``"keyframe 'home'"``, ``"keyframe #0, the model's only keyframe"``,
        ``"the zero posture, clipped to the motor limits"``...
      home_contacts: names of the contact pairs that penetrate at the home
        posture (C MuJoCo, world objects where the model puts them); empty
        when home is clear (:func:`load_robot` warns otherwise).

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
    dropped_pairs: ContactPairs | None = field(default=None, repr=False)
    notes: tuple[str, ...] = ()
    broad_phase: bool | str = True
    home_source: str = "given"
    home_contacts: tuple[str, ...] = ()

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
            mjx = _load_mjx()

            try:
                object.__setattr__(self, "_mjx", mjx.put_model(self.mj_model))
            except Exception as exc:  # MJX rejects some MuJoCo features
                raise ModelError(f"MJX cannot use model {self.name!r}: {exc}") from exc
        return self._mjx

    def summary(self) -> str:
        """A few lines on the robot: motors, paths, contact pairs (kept and dropped), home, notes.

        The home line says where the home posture comes from (left out when
        ``home=`` was given) and names the pairs that penetrate there, if any.

        Example:
          >>> import ngik_jax as nj
          >>> print(nj.robots.two_link_arm().summary())   # doctest: +NORMALIZE_WHITESPACE
          two_link_arm: 2 motors (shoulder, elbow); kinematics 'tree', contacts 'primitive'
          contact pairs: 2 (2 sphere-capsule), none dropped
          home: the zero posture, clipped to the motor limits
        """
        m = self.mj_model
        names = short_list(list(self.motor_names), 8)
        lines = [
            (
                f"{self.name}: {self.n_motors} motors ({names}); kinematics {self.kinematics!r}, "
                f"contacts {self.contacts!r}"
            )
        ]
        kinds: dict[str, int] = {}
        for a, b in zip(self.pairs.geom1, self.pairs.geom2):
            ta, tb = sorted((int(m.geom_type[a]), int(m.geom_type[b])))
            label = "-".join(mujoco.mjtGeom(t).name.removeprefix("mjGEOM_").lower() for t in (ta, tb))
            kinds[label] = kinds.get(label, 0) + 1
        shown = ", ".join(f"{v} {k}" for k, v in sorted(kinds.items(), key=lambda kv: -kv[1]))
        dropped = self.dropped_pairs
        nd = 0 if dropped is None else len(dropped.geom1)
        line = f"contact pairs: {self.npair}" + (f" ({shown})" if kinds else "")
        if nd:
            touching = touching_pairs(self, dropped)
            line += f"; {nd} dropped: their relative pose cannot change with these motors" + (
                f" ({len(touching)} of them touch at every posture: {short_list(touching, 4)})" if touching else ""
            )
        else:
            line += ", none dropped"
        lines.append(line)
        if self.home_source != "given" or self.home_contacts:
            line = f"home: {self.home_source}"
            if self.home_contacts:
                line += f"; in collision: {penetrating_text(self.home_contacts)}"
            lines.append(line)
        lines += list(self.notes)
        return "\n".join(lines)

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
            if not isinstance(name, str):
                raise ValueError
            return self.motor_names.index(name)
        except ValueError:
            raise unknown_name("motor", name if isinstance(name, str) else repr(name), self.motor_names) from None

    @property
    def geom_names(self) -> tuple[str, ...]:
        """Every geom's name, by geom id: its own, or ``BODY:geomK`` for an
        unnamed one (see :func:`geom_name`)."""
        m = self.mj_model
        return tuple(geom_name(m, g) for g in range(m.ngeom))

    def geom(self, name: str) -> int:
        """Id of a geom by name (its own, or ``BODY:geomK`` for an unnamed geom, see :func:`geom_name`)."""
        if not isinstance(name, str):
            raise unknown_name("geom", repr(name), self.geom_names)
        gid = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid < 0:
            names = self.geom_names
            if name not in names:
                raise unknown_name("geom", name, names)
            gid = names.index(name)
        return gid

    def mocap(self, name: str) -> int:
        """Index of a movable world object in :class:`~ngik_jax.World` arrays."""
        names = self.mocap_names
        if not isinstance(name, str) or name not in names:
            raise unknown_name("world object (mocap body)", name, names)
        return names.index(name)

    # ----------------------------------------------------------- postures
    def check_posture(self, q: Any, *, batch: bool = True) -> np.ndarray:
        """Validate a posture (or a batch) on the host and return it as float64.

        Args:
          q: (n_motors,) or, when ``batch``, (..., n_motors).

        Raises:
          ShapeError: the last axis is not ``n_motors``.
          InvalidParameterError: not numbers (strings, booleans...), NaN or infinite entries.
        """
        arr = as_float64(q, f"posture for {self.name!r}", bools=False)
        if arr.ndim == 0 or arr.shape[-1] != self.n_motors or (not batch and arr.ndim != 1):
            want = f"(..., {self.n_motors})" if batch else f"({self.n_motors},)"
            raise ShapeError(
                f"posture for {self.name!r} must have shape {want} (motors: {self.n_motors}), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InvalidParameterError("posture contains NaN or infinite values")
        if np.any(np.abs(arr) > _F32_MAX):
            raise InvalidParameterError("posture has values beyond the float32 range (the device's)")
        return arr

    def qpos(self, q: np.ndarray) -> np.ndarray:
        """Joint positions (nq,) of a motor posture (host, NumPy)."""
        q = self.check_posture(q)
        return coupled_qpos(self.coupling, q)

    def frame_position(self, q: Any, name: str) -> np.ndarray:
        """World position (3,) of a site or body at one posture, by C MuJoCo on the host.

        No JAX and nothing to compile: for a single posture (a saved map's
        node, a plan's waypoint). World objects stand where the model puts
        them; batched work belongs to :func:`~ngik_jax.forward`.

        Args:
          q: (n_motors,) posture.
          name: a site or body name (see :meth:`frame`).

        Raises:
          ShapeError, InvalidParameterError: a bad posture; UnknownNameError: no such frame.

        Example:
          >>> import numpy as np, ngik_jax as nj
          >>> arm = nj.robots.two_link_arm()
          >>> np.round(arm.frame_position(np.zeros(2), "tip"), 3)   # both links along x
          array([0.6, 0. , 0. ])
        """
        index = self.frame(name)
        m = self.mj_model
        data = mujoco.MjData(m)
        data.qpos[:] = self.qpos(self.check_posture(q, batch=False))
        mujoco.mj_kinematics(m, data)
        return np.array(data.site_xpos[index] if index < m.nsite else data.xpos[index - m.nsite])

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Clip a posture to the motor limits (host, NumPy)."""
        return np.clip(self.check_posture(q), self.lower, self.upper)

    def random_postures(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` postures drawn uniformly within the motor limits, (n, n_motors).

        Raises:
          InvalidParameterError: ``rng`` is no ``numpy.random.Generator``, ``n``
            no integer >= 0, or the postures would not fit the host's memory.
        """
        checks.check_instance(rng, np.random.Generator, "rng", "a numpy.random.Generator (numpy.random.default_rng)")
        n = checks.check_int(n, "n", minimum=0)
        checks.check_memory(
            f"{n} random postures",
            8.0 * n * self.n_motors,
            (checks.host_memory_bytes(), "host memory"),
            "draw fewer at a time",
        )
        return rng.uniform(self.lower, self.upper, size=(n, self.n_motors))


def touching_pairs(robot: Robot, pairs: ContactPairs) -> list[str]:
    """Names of the pairs that penetrate at the home posture (C MuJoCo)."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos(robot.home)
    mujoco.mj_kinematics(m, d)
    out = []
    for a, b, nm in zip(pairs.geom1, pairs.geom2, pairs.names):
        try:
            dist = mujoco.mj_geomDistance(m, d, int(a), int(b), 1.0, None)
        except Exception:  # noqa: BLE001 - a pair type C MuJoCo has no distance for
            continue
        if dist < 0:
            out.append(nm)
    return out


def geom_name(m: mujoco.MjModel, g: int) -> str:
    """A geom's name: its own, or for an unnamed geom ``BODY:geomK``.

    ``BODY`` is the name of the geom's body (``body<id>`` when that is
    unnamed too; ``world`` for the world body) and ``K`` the geom's place
    among that body's geoms (0 for the first), so the name stays the same
    when geoms elsewhere in the model change. Contact pair names
    (:attr:`ContactPairs.names`), messages and :meth:`Robot.geom` use it.

    Example:
      >>> import mujoco
      >>> m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body name="arm"><joint/>'
      ...     '<geom name="a" size=".1"/><geom size=".1"/></body></worldbody></mujoco>')
      >>> geom_name(m, 0), geom_name(m, 1)
      ('a', 'arm:geom1')
    """
    g = int(g)
    own = m.geom(g).name
    if own:
        return own
    body = int(m.geom_bodyid[g])
    return f"{_body_name(m, body)}:geom{g - int(m.body_geomadr[body])}"


def _body_name(m: mujoco.MjModel, b: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"


def short_list(labels: list[str], k: int = 6) -> str:
    """The first ``k`` labels, comma-separated, and how many more (for messages)."""
    return ", ".join(labels[:k]) + (f" and {len(labels) - k} more" if len(labels) > k else "")


def penetrating_text(pairs: Sequence[str]) -> str:
    """``"N contact pairs penetrate (a, b...)"``: what messages say of pairs in collision."""
    n = len(pairs)
    return f"{n} contact pair{' penetrates' if n == 1 else 's penetrate'} ({short_list(list(pairs), 4)})"


def __getattr__(name: str):
    """``load_robot`` and ``FREE_POSITION_RANGE``, kept here for ``from ngik_jax.robot import load_robot``."""
    if name in _LOADING:
        from ngik_jax import loading

        return getattr(loading, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
