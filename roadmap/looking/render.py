"""Pictures of the robot: posture strips and GIFs of planned motions.

Two kinds of picture, both headless-safe (the third, a map drawn in its task
space, is :func:`roadmap.plot.plot_map`, also importable from here):

* :func:`render_postures`: the robot at a few postures (e.g. a plan's
  waypoints) as a grid of offscreen MuJoCo renders, one PNG.
* :func:`animate`: the planned motion as an animated GIF.

Rendering backend. MuJoCo's offscreen renderer needs an OpenGL context. The
context is chosen when the first picture is rendered, not when ``mujoco`` is
imported (so it works even when ``mujoco`` was imported without
``MUJOCO_GL``): the backend named by ``MUJOCO_GL`` first (``egl``, ``osmesa``
or ``glfw``), then EGL (GPU or Mesa's headless EGL), then OSMesa (software).
If none works, the robot is drawn with matplotlib from the model's geoms
(capsules, spheres, boxes...) at the poses MuJoCo computes, so pictures are
always produced; :func:`render_backend` says which one is in use.

Like the rest of :mod:`roadmap`, this module never imports jax: postures go
through :meth:`Robot.qpos` (NumPy) and C MuJoCo's ``mj_forward``.
"""

from __future__ import annotations

import ctypes.util
import importlib
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ngik_jax.errors import (
    InvalidParameterError,
    ShapeError,
    UnknownNameError,
    unknown_name,
)

from .plot import plot_map  # the public path roadmap.render.plot_map (defined in roadmap.plot)

__all__ = [
    "BACKENDS",
    "FREE_CAMERA",
    "animate",
    "camera_id",
    "camera_names",
    "default_camera",
    "draw_map",
    "draw_plan",
    "plot_map",
    "render_backend",
    "render_frames",
    "render_postures",
]

BACKENDS = ("auto", "mujoco", "matplotlib")
"""Values of the ``backend`` argument: ``"auto"`` (MuJoCo's OpenGL renderer
when a context can be made, else matplotlib), ``"mujoco"`` (fail if no GL
context) and ``"matplotlib"`` (always the drawing of the geoms)."""

FREE_CAMERA = "free"
"""The camera name of MuJoCo's free camera (``mjCAMERA_FREE``), which every
model has besides its own (unless one of them is called ``"free"``): it
looks at the robot, from the model's ``<visual><global azimuth elevation>``
(MuJoCo's defaults 90 and -45 degrees: from -y, 45 degrees above), at the
distance that fits the bounding box of the robot's moving geoms over the
drawn postures (and the targets) in its field of view (``<visual><global
fovy>``)."""

_GL_NAMES = ("egl", "osmesa", "glfw")
_QUALITIES = ("high", "fast")
_gl_state: dict[str, Any] = {"backend": None, "errors": []}
_TARGET_RGBA = (0.9, 0.1, 0.1, 0.85)


# --------------------------------------------------------------------------- #
# Robot pictures.
# --------------------------------------------------------------------------- #


def render_backend() -> str:
    """The backend robot pictures use: ``"egl"``, ``"osmesa"``, ``"glfw"``
    (MuJoCo's OpenGL renderer through that context) or ``"matplotlib"``.

    The first call probes the OpenGL contexts (a second or so); the answer is
    cached for the process.
    """
    if _gl_state["backend"] is None:
        ctx = _gl_context(16, 16)
        if ctx is not None:
            ctx.free()
    return _gl_state["backend"] or "matplotlib"


def camera_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """The cameras a picture of ``model`` can use: the model's own (an
    unnamed one as ``#K``, its id), then :data:`FREE_CAMERA` (unless a camera
    of the model takes that name)."""
    names = tuple(model.camera(i).name or f"#{i}" for i in range(model.ncam))
    return names if FREE_CAMERA in names else (*names, FREE_CAMERA)


def default_camera(model: mujoco.MjModel) -> str | int:
    """The camera of pictures drawn without one: the model's ``"front"``, else
    its first camera (by id), else :data:`FREE_CAMERA`."""
    names = [model.camera(i).name for i in range(model.ncam)]
    if "front" in names:
        return "front"
    return 0 if model.ncam else FREE_CAMERA


def render_frames(
    robot: Any,
    postures: Any,
    *,
    world: Any = None,
    camera: str | int | None = None,
    size: tuple[int, int] = (480, 360),
    targets: Any = None,
    backend: str = "auto",
    quality: str = "high",
) -> np.ndarray:
    """Render the robot at each posture, as images in memory.

    Args:
      robot: a :class:`~ngik_jax.Robot`.
      postures: (K, n_motors) motor-space postures, radians (or (n_motors,)).
      world: a :class:`~ngik_jax.World` (mocap poses of the world objects);
        None for the poses written in the model file.
      camera: a camera of the model, by name (the iCub scenes have
        ``"front"`` and ``"side"``; an unnamed one as ``"#K"``) or id, or
        :data:`FREE_CAMERA` (``"free"``: MuJoCo's free camera aimed at the
        robot, one view for all the postures); None (default):
        :func:`default_camera` (``"front"``, else the model's first camera,
        else ``"free"``: pictures work on a model without cameras).
      size: (width, height) of each image, pixels.
      targets: (P, 3) points (world frame, meters) to mark with small red
        spheres, e.g. a reach goal; or None.
      backend: one of :data:`BACKENDS`.
      quality: ``"high"`` (MuJoCo's shadows and reflections) or ``"fast"``
        (without them: 3 to 10 times faster with a software OpenGL).

    Returns:
      (K, height, width, 3) uint8 RGB images.

    Raises:
      ShapeError, InvalidParameterError: bad postures, size, targets, world.
      UnknownNameError: no such camera (the message lists
        :func:`camera_names`).
      RuntimeError: ``backend="mujoco"`` and no OpenGL context can be made.
    """
    q = np.asarray(robot.check_posture(postures))
    q = q[None] if q.ndim == 1 else q.reshape(-1, robot.n_motors)
    width, height = _check_size(robot.mj_model, size)
    cam = camera_id(robot.mj_model, camera)
    pts = _check_targets(targets)
    if backend not in BACKENDS:
        raise unknown_name("render backend", str(backend), BACKENDS)
    if quality not in _QUALITIES:
        raise unknown_name("render quality", str(quality), _QUALITIES)
    data = mujoco.MjData(robot.mj_model)
    _set_world(robot.mj_model, data, world)
    view = _View.fixed(robot.mj_model, cam) if cam >= 0 else _View.free(robot, data, q, pts)
    draw = None if backend == "matplotlib" else _mujoco_draw(robot.mj_model, width, height, quality)
    if draw is None and backend == "mujoco":
        raise RuntimeError("no OpenGL context for MuJoCo rendering: " + _gl_errors())
    draw = draw or _MplDraw(robot.mj_model, width, height)
    frames = np.empty((len(q), height, width, 3), np.uint8)
    try:
        for k, qk in enumerate(q):
            data.qpos[:] = robot.qpos(qk)
            mujoco.mj_forward(robot.mj_model, data)
            frames[k] = draw(data, view, pts)
    finally:
        draw.close()
    return frames


def render_postures(
    robot: Any,
    postures: Any,
    path: str | os.PathLike[str],
    *,
    world: Any = None,
    camera: str | int | Sequence[str | int] | None = None,
    size: tuple[int, int] = (480, 360),
    cols: int | None = None,
    labels: Sequence[str] | None = None,
    targets: Any = None,
    backend: str = "auto",
    quality: str = "high",
) -> np.ndarray:
    """Render the robot at postures along a plan as a grid of images (PNG).

    Tiles run left to right, top to bottom; each gets a label (default
    ``"k/K"``). The image is exactly ``cols * width`` by ``rows * height``
    pixels, unused tiles of the last row left white. With several cameras
    each camera's tiles form a block of rows, one block under the other.

    Args:
      robot: a :class:`~ngik_jax.Robot`.
      postures: (K, n_motors) postures, radians (e.g. ``plan.waypoints``).
      path: the PNG file to write (parent folders are created).
      world: a :class:`~ngik_jax.World`, or None for the model's poses.
      camera: camera name or id (``"front"``, ``"side"`` on the iCub;
        ``"free"`` on any model), or a list of them; None: the default of
        :func:`render_frames`.
      size: (width, height) of one tile, pixels.
      cols: tiles per row; default ``min(K, 4)`` for one camera, K for several.
      labels: K strings written on the tiles, or None for ``"k/K"``.
      targets: (P, 3) world points marked with red spheres, or None.
      backend: one of :data:`BACKENDS`.
      quality: ``"high"`` or ``"fast"`` (see :func:`render_frames`).

    Returns:
      The grid image, (rows * height, cols * width, 3) uint8.

    Raises:
      ShapeError, InvalidParameterError, UnknownNameError: see
      :func:`render_frames`; also wrong number of labels, cols < 1.
    """
    if camera is None:
        camera = default_camera(robot.mj_model)
    cameras = list(camera) if isinstance(camera, (list, tuple)) else [camera]
    k = len(np.asarray(robot.check_posture(postures)).reshape(-1, robot.n_motors))
    if not cameras:
        raise InvalidParameterError("camera must name at least one camera")
    cols = (min(k, 4) if len(cameras) == 1 else k) if cols is None else int(cols)
    if cols < 1:
        raise InvalidParameterError(f"cols must be >= 1, got {cols}")
    labels = [f"{i + 1}/{k}" for i in range(k)] if labels is None else [str(x) for x in labels]
    if len(labels) != k:
        raise InvalidParameterError(f"got {len(labels)} labels for {k} postures")
    blocks = []
    for cam in cameras:
        frames = render_frames(
            robot, postures, world=world, camera=cam, size=size, targets=targets, backend=backend, quality=quality
        )
        suffix = f"  ({cam})" if len(cameras) > 1 else ""
        blocks.append(_grid([_label(f, text + suffix) for f, text in zip(frames, labels)], cols))
    grid = np.concatenate(blocks, axis=0)
    _write_png(grid, path)
    return grid


def animate(
    robot: Any,
    dense_path: Any,
    path: str | os.PathLike[str],
    *,
    fps: float = 20.0,
    world: Any = None,
    times: Any = None,
    camera: str | int | None = None,
    size: tuple[int, int] = (320, 240),
    max_frames: int = 60,
    targets: Any = None,
    backend: str = "auto",
    quality: str = "fast",
) -> Path:
    """Write the planned motion as an animated GIF (looping).

    The path is subsampled to at most ``max_frames`` frames, always keeping
    the first and the last posture. With ``times`` the frames are evenly
    spaced in time and the GIF plays in real time (each frame lasting
    ``duration / (frames - 1)``, at least 20 ms); otherwise they are evenly
    spaced along the path and shown at ``fps``. With ``times`` each frame
    shows its time stamp.

    Args:
      robot: a :class:`~ngik_jax.Robot`.
      dense_path: (M, n_motors) postures, e.g. ``plan.path``.
      path: the GIF file to write (parent folders are created).
      fps: frames per second when ``times`` is None.
      world: a :class:`~ngik_jax.World`, or None for the model's poses.
      times: (M,) non-decreasing time stamps, seconds (``plan.times``), or None.
      camera: camera name or id, or ``"free"``; None: the default of
        :func:`render_frames`.
      size: (width, height) of the frames, pixels.
      max_frames: most frames in the GIF.
      targets: (P, 3) world points marked with red spheres, or None.
      backend: one of :data:`BACKENDS`.
      quality: ``"fast"`` (default: no shadows) or ``"high"``.

    Returns:
      The path of the written file.

    Raises:
      ShapeError, InvalidParameterError, UnknownNameError: bad input.
    """
    import imageio.v3 as iio

    q = np.asarray(robot.check_posture(dense_path)).reshape(-1, robot.n_motors)
    if not (math.isfinite(fps) and fps > 0):
        raise InvalidParameterError(f"fps must be > 0, got {fps!r}")
    if int(max_frames) < 2:
        raise InvalidParameterError(f"max_frames must be >= 2, got {max_frames!r}")
    pick, frame_s = _frame_schedule(len(q), times, int(max_frames), float(fps))
    frames = list(
        render_frames(
            robot, q[pick], world=world, camera=camera, size=size, targets=targets, backend=backend, quality=quality
        )
    )
    if times is not None:  # a clock in the corner
        t = np.asarray(times, np.float64).reshape(-1)
        frames = [_label(f, f"t = {t[i] - t[0]:.1f} s") for f, i in zip(frames, pick)]
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    ms = max(20, int(round(1000 * frame_s)))
    durations = [ms] * len(frames)
    durations[-1] = max(ms, 800)  # linger on the goal posture before looping
    iio.imwrite(out, frames, extension=".gif", duration=durations, loop=0)
    return out


def _frame_schedule(m: int, times: Any, max_frames: int, fps: float) -> tuple[np.ndarray, float]:
    """Indices of the frames to show and the time each one lasts (s)."""
    n = min(m, max_frames)
    if times is None:
        return np.unique(np.round(np.linspace(0, m - 1, n)).astype(np.int64)), 1.0 / fps
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if t.shape != (m,) or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise InvalidParameterError(f"times must be ({m},) finite and non-decreasing, got shape {np.shape(times)}")
    span = t[-1] - t[0]
    if n < 2 or span <= 0:
        return np.arange(n), 1.0 / fps
    want = np.linspace(t[0], t[-1], n)
    idx = np.clip(np.searchsorted(t, want), 0, m - 1)
    idx[-1] = m - 1
    return np.unique(idx), span / (n - 1)


def _check_size(model: mujoco.MjModel, size: Any) -> tuple[int, int]:
    try:
        width, height = (int(s) for s in size)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"size must be (width, height), got {size!r}") from None
    max_w, max_h = model.vis.global_.offwidth, model.vis.global_.offheight
    if not (16 <= width <= max_w and 16 <= height <= max_h):
        raise InvalidParameterError(
            f"image size {width}x{height} must be between 16x16 and the model's "
            f"offscreen buffer {max_w}x{max_h} (<visual><global offwidth/offheight>)"
        )
    return width, height


def camera_id(model: mujoco.MjModel, camera: str | int | None) -> int:
    """The id of a camera of ``model`` (see :func:`render_frames`), or -1 for :data:`FREE_CAMERA`.

    Raises:
      UnknownNameError: no such camera; the message lists :func:`camera_names`.
    """
    if camera is None:
        camera = default_camera(model)
    names = camera_names(model)
    if isinstance(camera, (int, np.integer)) and not isinstance(camera, bool):
        if 0 <= int(camera) < model.ncam:
            return int(camera)
        shown = ", ".join(repr(n) for n in names)
        raise UnknownNameError(f"camera id {camera} out of range: the model has {model.ncam} (cameras: {shown})")
    if not isinstance(camera, str):
        raise unknown_name("camera", repr(camera), names)
    own = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) if camera else -1
    if own >= 0:
        return own
    if camera.startswith("#") and camera[1:].isdigit() and int(camera[1:]) < model.ncam:
        return int(camera[1:])
    if camera == FREE_CAMERA:
        return -1
    raise unknown_name("camera", camera, names)


class _View:
    """Where a picture looks from: a fixed camera of the model (``cam >= 0``)
    or MuJoCo's free camera (``cam == -1``: lookat, distance, azimuth,
    elevation in degrees), and the field of view ``fovy`` (degrees)."""

    def __init__(self, cam: int, fovy: float, lookat=None, distance=0.0, azimuth=0.0, elevation=0.0) -> None:
        self.cam, self.fovy = cam, float(fovy)
        self.lookat, self.distance = np.zeros(3) if lookat is None else np.asarray(lookat, float), float(distance)
        self.azimuth, self.elevation = float(azimuth), float(elevation)

    @classmethod
    def fixed(cls, model: mujoco.MjModel, cam: int) -> _View:
        return cls(cam, float(model.cam_fovy[cam]))

    @classmethod
    def free(cls, robot: Any, data: mujoco.MjData, q: np.ndarray, targets: np.ndarray) -> _View:
        """MuJoCo's free camera (``mjv_defaultFreeCamera``: the model's
        azimuth and elevation) aimed at the centre of the bounding box of the
        robot's geoms over the postures ``q`` and the targets, far enough for
        the box's enclosing sphere to fit the field of view."""
        model = robot.mj_model
        cam = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(model, cam)
        lo, hi = _robot_box(robot, data, q, targets)
        fovy = float(model.vis.global_.fovy)
        if lo is None:  # nothing to look at: MuJoCo's own choice (the model's centre and extent)
            return cls(-1, fovy, np.array(cam.lookat), cam.distance, cam.azimuth, cam.elevation)
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.05)
        distance = radius / math.sin(math.radians(max(fovy, 10.0)) / 2)
        return cls(-1, fovy, (lo + hi) / 2, distance, cam.azimuth, cam.elevation)

    def towards_camera(self, data: mujoco.MjData) -> np.ndarray:
        """(3,) unit vector from the scene towards the camera."""
        if self.cam >= 0:
            return np.array(data.cam_xmat[self.cam]).reshape(3, 3)[:, 2]
        az, el = math.radians(self.azimuth), math.radians(self.elevation)
        return -np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def _robot_box(robot: Any, data: mujoco.MjData, q: np.ndarray, targets: np.ndarray):
    """(lo, hi) corners (3,) of the bounding box of the robot's visible geoms
    (those on moving bodies; every non-plane geom when none moves) over the
    postures ``q`` (K, n_motors), and of ``targets``; (None, None) when empty."""
    model = robot.mj_model
    moving = _moving_bodies(model)
    shown = [
        g
        for g in range(model.ngeom)
        if model.geom_rgba[g, 3] > 0 and int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE)
    ]
    geoms = np.array([g for g in shown if moving[model.geom_bodyid[g]]] or shown, dtype=int)
    points = [targets]
    if len(geoms):
        aabb = np.asarray(model.geom_aabb)[geoms]  # (G, 6): centre and half sizes in the geom's frame
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]  # (G, 8, 3) corners
        for qk in q:
            data.qpos[:] = robot.qpos(qk)
            mujoco.mj_kinematics(model, data)
            rot = np.asarray(data.geom_xmat)[geoms].reshape(-1, 3, 3)
            corners = np.einsum("gij,gkj->gki", rot, local) + np.asarray(data.geom_xpos)[geoms][:, None]
            points.append(corners.reshape(-1, 3))
    pts = np.concatenate(points)
    if not len(pts):
        return None, None
    return pts.min(0), pts.max(0)


def _check_targets(targets: Any) -> np.ndarray:
    if targets is None:
        return np.zeros((0, 3))
    p = np.asarray(targets, dtype=np.float64)
    p = p[None] if p.ndim == 1 else p
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"targets must have shape (P, 3), got {np.shape(targets)}")
    if not np.all(np.isfinite(p)):
        raise InvalidParameterError("targets hold NaN or infinite values")
    return p


def _set_world(model: mujoco.MjModel, data: mujoco.MjData, world: Any) -> None:
    """Copy a World's mocap poses into ``data`` (None: the model's poses)."""
    if world is None:
        return
    pos = np.asarray(world.mocap_pos, dtype=np.float64)
    quat = np.asarray(world.mocap_quat, dtype=np.float64)
    if pos.shape != (model.nmocap, 3) or quat.shape != (model.nmocap, 4):
        raise ShapeError(
            f"world must hold ({model.nmocap}, 3) positions and ({model.nmocap}, 4) "
            f"quaternions, got {pos.shape} and {quat.shape}"
        )
    data.mocap_pos[:] = pos
    data.mocap_quat[:] = quat


def _prefer_egl() -> None:
    """Headless rendering: ``MUJOCO_GL=egl`` where it is unset and libEGL exists.

    Set when a picture is rendered, not on import (an unusable value would
    break a later ``import mujoco`` elsewhere, so only where EGL exists).
    """
    if "MUJOCO_GL" not in os.environ and sys.platform.startswith("linux") and ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"


def _gl_context(width: int, height: int):
    """A current OpenGL context for offscreen MuJoCo rendering, or None."""
    if _gl_state["backend"] == "matplotlib":
        return None
    _prefer_egl()
    env = os.environ.get("MUJOCO_GL", "").lower().strip()
    order = (
        [_gl_state["backend"]]
        if _gl_state["backend"]
        else (([env] if env in _GL_NAMES else []) + [b for b in ("egl", "osmesa") if b != env])
    )
    for name in order:
        try:
            ctx = importlib.import_module(f"mujoco.{name}").GLContext(width, height)
            ctx.make_current()
        except Exception as exc:  # noqa: BLE001 - any failure means "try the next one"
            _gl_state["errors"].append(f"{name}: {type(exc).__name__}: {exc}")
            continue
        _gl_state["backend"] = name
        return ctx
    _gl_state["backend"] = "matplotlib"
    return None


def _mujoco_draw(model: mujoco.MjModel, width: int, height: int, quality: str):
    """MuJoCo's renderer on a fresh GL context, or None when none works
    (the failure is remembered: later pictures go straight to matplotlib)."""
    ctx = _gl_context(width, height)
    if ctx is None:
        return None
    try:
        return _MujocoDraw(model, ctx, width, height, quality == "high")
    except Exception as exc:  # noqa: BLE001 - e.g. an OpenGL too old for MuJoCo
        ctx.free()
        _gl_state["errors"].append(f"{_gl_state['backend']} renderer: {type(exc).__name__}: {exc}")
        _gl_state["backend"] = "matplotlib"
        return None


def _gl_errors() -> str:
    return "; ".join(_gl_state["errors"]) or "rendering disabled"


class _MujocoDraw:
    """MuJoCo's offscreen renderer (what ``mujoco.Renderer`` does) on a given
    GL context; ``__call__(data, view, targets) -> (H, W, 3) uint8``."""

    def __init__(self, model: mujoco.MjModel, ctx, width: int, height: int, effects: bool) -> None:
        self.model, self.ctx = model, ctx
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self.scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 200)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = effects
        self.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = effects
        self.option, self.perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
        self.camera = mujoco.MjvCamera()
        self.con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.con)
        self.rgb = np.empty((height, width, 3), np.uint8)

    def __call__(self, data: mujoco.MjData, view: _View, targets: np.ndarray) -> np.ndarray:
        self.ctx.make_current()
        if view.cam >= 0:
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self.camera.fixedcamid = view.cam
        else:
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            self.camera.lookat[:] = view.lookat
            self.camera.distance = view.distance
            self.camera.azimuth, self.camera.elevation = view.azimuth, view.elevation
        mujoco.mjv_updateScene(
            self.model, data, self.option, self.perturb, self.camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene
        )
        for p in targets:
            if self.scene.ngeom >= self.scene.maxgeom:
                break
            mujoco.mjv_initGeom(
                self.scene.geoms[self.scene.ngeom],
                mujoco.mjtGeom.mjGEOM_SPHERE,
                np.array([0.02, 0, 0]),
                p,
                np.eye(3).ravel(),
                np.array(_TARGET_RGBA),
            )
            self.scene.ngeom += 1
        mujoco.mjr_render(self.rect, self.scene, self.con)
        mujoco.mjr_readPixels(self.rgb, None, self.rect, self.con)
        return np.flipud(self.rgb).copy()

    def close(self) -> None:
        self.con.free()
        self.ctx.free()


class _MplDraw:
    """Fallback without OpenGL: the model's visible geoms as shaded polygons
    in a matplotlib 3-D view looking along the camera's direction."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        self.model, self.size = model, (width, height)
        show = np.asarray(mujoco.MjvOption().geomgroup) != 0
        self.geoms = [
            g
            for g in range(model.ngeom)
            if show[min(int(model.geom_group[g]), 5)]
            and model.geom_rgba[g, 3] > 0
            and int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE)
        ]
        moving = _moving_bodies(model)
        self.robot = [i for i, g in enumerate(self.geoms) if moving[model.geom_bodyid[g]]]

    def __call__(self, data: mujoco.MjData, view: _View, targets: np.ndarray) -> np.ndarray:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        w, h = self.size
        fig = Figure(figsize=(w / 100, h / 100), dpi=100, facecolor="white")
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0, 0, 1, 1), projection="3d")
        faces, colours = [], []
        towards = view.towards_camera(data)
        for g in self.geoms:
            quads = _geom_quads(self.model, data, g)
            normals = np.cross(quads[:, 1] - quads[:, 0], quads[:, 2] - quads[:, 0])
            normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
            shade = 0.45 + 0.55 * np.abs(normals @ _unit(towards + np.array([0, 0, 0.6])))
            rgba = np.tile(self.model.geom_rgba[g], (len(quads), 1))
            rgba[:, :3] *= shade[:, None]
            faces.append(quads)
            colours.append(rgba)
        if faces:
            ax.add_collection3d(
                Poly3DCollection(np.concatenate(faces), facecolors=np.concatenate(colours), edgecolors="none")
            )
        if len(targets):
            ax.scatter(*targets.T, color=_TARGET_RGBA, s=60, depthshade=False)
        focus = [faces[i].reshape(-1, 3) for i in self.robot] or [f.reshape(-1, 3) for f in faces]
        _frame_view(ax, np.concatenate(focus + [targets, np.zeros((0, 3))]), towards, view.fovy)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[:h, :w, :3].copy()

    def close(self) -> None:
        pass


def _unit(v: np.ndarray) -> np.ndarray:
    return v / (np.linalg.norm(v) + 1e-12)


def _moving_bodies(model: mujoco.MjModel) -> np.ndarray:
    """(nbody,) bool: bodies moved by a joint (the robot's links)."""
    moving = np.zeros(model.nbody, bool)
    for b in range(1, model.nbody):  # parents come before their children
        moving[b] = model.body_jntnum[b] > 0 or moving[model.body_parentid[b]]
    return moving


def _frame_view(ax, points: np.ndarray, view: np.ndarray, fovy: float) -> None:
    """Equal-scale limits around ``points`` (the robot), seen from the
    camera's direction with its field of view (degrees)."""
    if not len(points):
        points = np.zeros((1, 3))
    lo, hi = points.min(0), points.max(0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.05) * 1.1
    for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        set_lim(c - half, c + half)
    ax.set_box_aspect((1, 1, 1), zoom=1.25)
    ax.set_proj_type("persp", focal_length=1 / math.tan(math.radians(max(fovy, 10.0)) / 2))
    ax.view_init(elev=math.degrees(math.asin(np.clip(view[2], -1, 1))), azim=math.degrees(math.atan2(view[1], view[0])))
    ax.set_axis_off()


def _geom_quads(model: mujoco.MjModel, data: mujoco.MjData, g: int, n: int = 10) -> np.ndarray:
    """The surface of geom ``g`` as (F, 4, 3) world-frame quads."""
    t, s = int(model.geom_type[g]), np.array(model.geom_size[g])
    G = mujoco.mjtGeom
    if t == int(G.mjGEOM_BOX):
        local = _box_quads(s)
    elif t in (int(G.mjGEOM_SPHERE), int(G.mjGEOM_ELLIPSOID), int(G.mjGEOM_CAPSULE)):
        radii = s[[0, 0, 0]] if t != int(G.mjGEOM_ELLIPSOID) else s
        local = _round_quads(radii, s[1] if t == int(G.mjGEOM_CAPSULE) else 0.0, n)
    elif t == int(G.mjGEOM_CYLINDER):
        local = _cylinder_quads(s[0], s[1], n)
    else:  # meshes and others: their bounding box
        local = _box_quads(np.array(model.geom_rbound[g]) * np.ones(3) * 0.6)
    rot = np.array(data.geom_xmat[g]).reshape(3, 3)
    return local @ rot.T + np.array(data.geom_xpos[g])


def _box_quads(half: np.ndarray) -> np.ndarray:
    c = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half[:3]
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return c[np.array(idx)]


def _round_quads(radii: np.ndarray, half_length: float, n: int) -> np.ndarray:
    """An ellipsoid, or a capsule when ``half_length`` > 0 (axis z)."""
    u = np.linspace(0, 2 * np.pi, n + 1)
    v = np.concatenate([np.linspace(0, np.pi / 2, n // 2 + 1), np.linspace(np.pi / 2, np.pi, n // 2 + 1)])
    shift = np.where(np.arange(len(v)) <= n // 2, half_length, -half_length)
    x = radii[0] * np.outer(np.sin(v), np.cos(u))
    y = radii[1] * np.outer(np.sin(v), np.sin(u))
    z = radii[2] * np.outer(np.cos(v), np.ones_like(u)) + shift[:, None]
    return _grid_quads(np.stack([x, y, z], -1))


def _cylinder_quads(r: float, half_length: float, n: int) -> np.ndarray:
    u = np.linspace(0, 2 * np.pi, n + 1)
    ring = np.stack([r * np.cos(u), r * np.sin(u)], -1)
    rows = [
        np.column_stack([ring * k, np.full(len(u), z)])
        for z, k in ((half_length, 0.0), (half_length, 1.0), (-half_length, 1.0), (-half_length, 0.0))
    ]
    return _grid_quads(np.stack(rows))


def _grid_quads(p: np.ndarray) -> np.ndarray:
    """Quads of a (rows, cols, 3) parametric grid of points."""
    return np.stack([p[:-1, :-1], p[:-1, 1:], p[1:, 1:], p[1:, :-1]], 2).reshape(-1, 4, 3)


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    """Write ``text`` in the top-left corner of an image (white on dark)."""
    from PIL import Image, ImageDraw, ImageFont

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    try:
        font = ImageFont.load_default(size=max(12, frame.shape[0] // 22))
    except TypeError:  # Pillow < 10.1 has one fixed-size default font
        font = ImageFont.load_default()
    box = draw.textbbox((8, 6), text, font=font)
    draw.rectangle((box[0] - 4, box[1] - 3, box[2] + 4, box[3] + 3), fill=(0, 0, 0, 150))
    draw.text((8, 6), text, fill=(255, 255, 255, 255), font=font)
    return np.asarray(img)


def _grid(frames: Sequence[np.ndarray], cols: int) -> np.ndarray:
    """Tile equal-size images into rows of ``cols`` (white padding)."""
    h, w = frames[0].shape[:2]
    rows = math.ceil(len(frames) / cols)
    out = np.full((rows * h, cols * w, 3), 255, np.uint8)
    for k, f in enumerate(frames):
        r, c = divmod(k, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = f
    return out


def _write_png(image: np.ndarray, path: str | os.PathLike[str]) -> Path:
    import imageio.v3 as iio

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(out, image, extension=".png")
    return out


# --------------------------------------------------------------------------- #
# The pictures of a plan and of a map (what ``trm`` draws).
# --------------------------------------------------------------------------- #

PLAN_TILES = 8
"""Most postures :func:`draw_plan` and :func:`draw_map` show in one picture."""


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _attempt(pics: dict[str, Path], key: str, what: str, draw: Callable[[], Any], on_error) -> bool:
    """``pics[key] = draw()``; where it fails, ``on_error(message)`` (None: raise)."""
    try:
        pics[key] = Path(draw())
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of a picture: say which, carry on
        if on_error is None:
            raise
        on_error(f"cannot draw the {what}: {str(exc) or type(exc).__name__}")
        return False
    return True


def _tiles(k: int) -> np.ndarray:
    """At most PLAN_TILES waypoint indices, first and last included."""
    return np.unique(np.round(np.linspace(0, k - 1, min(k, PLAN_TILES))).astype(int))


def _tile_labels(plan: Any, pick: np.ndarray) -> list[str]:
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(plan.waypoints, axis=0), axis=1))])
    total = cum[-1] if cum[-1] > 0 else 1.0
    labels = []
    for i in pick:
        t = plan.duration * cum[i] / total  # the timing follows the path length closely
        what = "start" if i == 0 else ("goal" if i == len(plan.waypoints) - 1 else f"waypoint {i}")
        labels.append(f"{what}  t~{t:.1f} s")
    return labels


def draw_plan(
    roadmap: Any,
    map: str,
    robot: Any,
    plan: Any,
    goal: Any,
    out: str | os.PathLike[str],
    *,
    world: Any = None,
    cameras: Sequence[Any] = (),
    on_error: Callable[[str], Any] | None = None,
    progress: Callable[[int, int], Any] | None = None,
) -> dict[str, Path]:
    """The pictures of a plan on a map, as ``trm plan`` writes them.

    ``OUT/plan_map.png`` (the map in task space with the path, the start and
    the goal), and with ``cameras``: ``OUT/plan_postures.png`` (up to
    :data:`PLAN_TILES` postures along the plan, a row per camera, the goal
    marked for a position task) and ``OUT/plan.gif`` (the motion in real
    time, with the first camera).

    Args:
      roadmap, map: the roadmap and the map planned on.
      robot: the map's robot.
      plan: the :class:`~roadmap.Plan`.
      goal: (m,) the task-space goal.
      out: the folder (made if missing).
      world: the world the plan was made in (the table where it was moved).
      cameras: the robot pictures' cameras (see :func:`roadmap.spec_file.cameras`);
        empty: the map picture only.
      on_error: called with one line for each picture that cannot be drawn,
        which is then left out; None: the error is raised.
      progress: ``progress(done, 2)`` around the two robot pictures.

    Returns:
      The pictures drawn: ``{"map": path, "postures": path, "gif": path}``.
    """
    from .quality import task_frame_position, task_mask

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    desc = roadmap.meta.maps[map]
    goal = np.asarray(goal, np.float64)
    target = task_frame_position(robot, desc, plan.waypoints[-1])
    if target is not None:  # the 3-D goal: the coordinates the task leaves out are the hand's at the goal
        target[task_mask(desc)] = goal
        target = target[None]
    start = task_frame_position(robot, desc, plan.waypoints[0])
    start = None if start is None else start[task_mask(desc)]
    title = f"plan on map {map!r}: {_count(len(plan.nodes), 'roadmap node')}, {plan.duration:.1f} s"
    pics: dict[str, Path] = {}
    _attempt(
        pics,
        "map",
        "map with the plan",
        lambda: plot_map(
            roadmap, out / "plan_map.png", map=map, path_nodes=plan.nodes, goal=goal, start=start, title=title
        ),
        on_error,
    )
    if not cameras:
        return pics
    cameras = list(cameras)
    report = progress if progress is not None else (lambda done, total: None)
    report(0, 2)
    pick = _tiles(len(plan.waypoints))

    def postures() -> Path:
        render_postures(
            robot,
            plan.waypoints[pick],
            out / "plan_postures.png",
            world=world,
            camera=cameras,
            labels=_tile_labels(plan, pick),
            targets=target,
            size=(360, 270),
        )
        return out / "plan_postures.png"

    _attempt(pics, "postures", "postures along the plan", postures, on_error)
    report(1, 2)
    _attempt(
        pics,
        "gif",
        "animation",
        lambda: animate(
            robot, plan.path, out / "plan.gif", times=plan.times, world=world, camera=cameras[0], targets=target
        ),
        on_error,
    )
    report(2, 2)
    return pics


def draw_map(
    roadmap: Any,
    map: str,
    robot: Any,
    out: str | os.PathLike[str],
    *,
    camera: Any,
    dims: Sequence[int] | None = None,
    on_error: Callable[[str], Any] | None = None,
) -> dict[str, Path]:
    """The pictures of a map, as ``trm render`` writes them: ``OUT/MAP_map.png``
    (:func:`plot_map`) and, where the map has nodes, ``OUT/MAP_nodes.png``
    (up to :data:`PLAN_TILES` of its postures spread over its task space,
    :func:`~roadmap.quality.spread_points`, labelled with their task points).

    Args:
      roadmap, map: the roadmap and the map.
      robot: the map's robot.
      out: the folder.
      camera: the camera of the node postures.
      dims: the task coordinates to draw (see :func:`plot_map`).
      on_error: as :func:`draw_plan`'s.

    Returns:
      ``{"map": path, "nodes": path}``, of the pictures drawn.
    """
    from .quality import spread_points

    out = Path(out)
    pics: dict[str, Path] = {}
    _attempt(
        pics,
        "map",
        f"picture of map {map!r}",
        lambda: plot_map(roadmap, out / f"{map}_map.png", map=map, dims=dims),
        on_error,
    )
    ids = roadmap.nodes_in_map(map)
    if len(ids):
        pick = ids[spread_points(np.asarray(roadmap.tasks[map]), PLAN_TILES)]
        labels = [f"node {i}: t=(" + ", ".join(f"{v:.2f}" for v in roadmap.task_point(int(i))) + ")" for i in pick]
        path = out / f"{map}_nodes.png"

        def nodes() -> Path:
            render_postures(robot, roadmap.postures[pick], path, camera=camera, labels=labels, size=(400, 300))
            return path

        _attempt(pics, "nodes", f"node postures of map {map!r}", nodes, on_error)
    return pics
