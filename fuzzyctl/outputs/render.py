"""Videos of a saved rollout, rendered afterwards from its
:class:`~fuzzyctl.sim.trajectory.Trajectory`.

Nothing here runs physics: each frame poses a copy of the model at a recorded sample and
draws it offscreen (``mujoco.Renderer``, headless EGL by default, see :mod:`fuzzyctl.outputs.gl`).

What a frame shows (``width`` x ``height`` pixels of 3D view, then a plot strip below):

* the robot at the recorded pose: ``traj.qpos[k]`` when the run recorded it (MuJoCo runs),
  otherwise the model's ``qpos0`` with only the tracked joint set to ``x_1``;
* a green *ghost* of the reference pose: the same ``qpos`` with the tracked joint at
  ``y_m``; only the bodies that joint moves are drawn (a cart that the joint rides on is not
  doubled). It is added to the scene with ``mujoco.mjv_addGeoms`` from a second ``MjData``,
  re-coloured, drawn thicker (:data:`GHOST_INFLATE`) and pushed BEHIND the robot: each ghost
  geom is scaled about the camera's position (position and size by the same factor), which
  leaves its image exactly where it was but puts it deeper than the robot's own geom. So
  the robot is always drawn over it: the ghost shows as a green outline around the robot
  when tracking is perfect and as a separate shape when not, and never hides the robot;
* text, bottom left: time, ``x_1``, ``y_m``, the tracking error ``e = x_1 - y_m`` (rad and
  degrees for a hinge, m for a slide), the control ``u`` in its unit, and the position of
  every other joint the run recorded (the cart-pole's cart: the camera follows the cart, so
  its drift shows here); the ghost's legend top right;
* a plot strip of height ``plot_height(height)`` with two panels: the true ``x_1``, the
  measured ``y`` (when it differs, i.e. with noise) and ``y_m``, and below it ``u``, over
  the whole run, with a moving time cursor and the not-yet-reached part greyed. The static
  plot is drawn once with matplotlib (Agg, constrained layout: no label is clipped); the
  cursor is drawn per frame by pixel operations.

Frame-time rule: frame ``k`` shows time ``t_0 + k / fps`` for ``k = 0 .. N - 1`` with
``N = floor((t_end - t_0) fps) + 1`` (so 10 s at 30 fps gives 301 frames, and one sample
gives one frame); each frame shows the sample nearest that time (the earlier one on a tie).
See :func:`frame_samples`.

Speed (Mesa llvmpipe, 2 cores): about 14 frames/s at 640 x 480 with everything on. To get
there, floor reflections are off by default (they cost about 1.5x and mirror the robot into
the floor; ``reflection=True`` turns them on), the shadow map is capped at
:data:`SHADOW_SIZE` (the models ask for 4096, which doubles the render time) and
multisampling is off (``antialias=True``: smoother edges, about 2x the time).
:func:`render_video` also splits the frames over processes, one per CPU by default
(``workers``): each renders contiguous blocks of frames with its own renderer and one
llvmpipe thread; this process puts them back in order and encodes once. The pixels are the
same as in-process. One process already keeps more than one core partly busy (llvmpipe's
own threads, ffmpeg), so two cores give less than twice its speed.

Sizes must fit the model's offscreen buffer (``<visual><global offwidth offheight>``; the
packaged models allow 1280 x 720); MuJoCo's ``ValueError`` names the XML line otherwise.
Videos are H.264 MP4 (yuv420p), so ``render_video`` needs even ``width`` and ``height``;
ffmpeg is the one bundled with ``imageio-ffmpeg``.
"""

from __future__ import annotations

import contextlib
import copy
import math
import numbers
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from fuzzyctl.outputs.gl import RenderingUnavailableError, ensure_gl_backend, make_renderer

# Select headless EGL before mujoco loads, if nobody chose a backend yet. When mujoco is
# already loaded with an unusable backend, make_renderer raises the explanation at render.
with contextlib.suppress(RenderingUnavailableError):
    ensure_gl_backend()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from fuzzyctl.analysis.units import other_joints, trajectory_units  # noqa: E402
from fuzzyctl.config.camera import VideoConfig, check_camera, model_cameras  # noqa: E402
from fuzzyctl.core.io import atomic_path  # noqa: E402
from fuzzyctl.core.progress import progress_bar  # noqa: E402
from fuzzyctl.errors import ConfigError, ModelError  # noqa: E402
from fuzzyctl.plants.mujoco.models import joint_id  # noqa: E402
from fuzzyctl.sim.trajectory import Trajectory  # noqa: E402

GHOST_RGBA = (0.2, 1.0, 0.35, 0.55)
"""Colour of the reference-pose ghost (RGB, alpha): green against the models' orange links."""
GHOST_INFLATE = 1.7
"""The ghost's capsules and cylinders are this much thicker (spheres half as much more), so
that it shows as an outline around the robot (which is drawn over it) when tracking is
perfect."""
GHOST_DEPTH_MARGIN = 0.02
"""How far (m) the ghost's nearest point lies behind the farthest point of the robot's own
geom at the same pose, along the camera's view."""

SHADOW_SIZE = 1024
"""Shadow-map size (px) used at most: the models ask for 4096, which doubles the render time
with software EGL and looks the same at video sizes."""

ANTIALIAS_SAMPLES = 4
"""Multisamples per pixel with ``antialias=True`` (MuJoCo's default ``offsamples``). Off by
default: with software EGL 4x multisampling costs about 2x the frame time."""

_ROUND = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER))
_BALL = (int(mujoco.mjtGeom.mjGEOM_SPHERE), int(mujoco.mjtGeom.mjGEOM_ELLIPSOID))

_X1_COLOR = "#1f5fbf"
_YM_COLOR = "#d62728"
_Y_COLOR = "#7f9fcf"
_U_COLOR = "#2a7f3f"
_CURSOR_RGB = (40, 40, 40)


def plot_height(height: int) -> int:
    """Height (px) of the plot strip (two panels) under a ``height``-pixel 3D view: 3/8 of
    it, even, >= 48."""
    return max(48, 2 * round(3 * height / 16))


def frame_samples(t: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame times ``t_0 + k / fps`` (k = 0..N-1, N = floor((t_end - t_0) fps) + 1) and, for
    each, the index of the nearest sample of ``t`` (the earlier one on a tie).

    Raises:
        ConfigError: ``fps`` is not finite and positive.
        ValueError: ``t`` is empty, not 1-D, not finite or not strictly increasing.
    """
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not (
            math.isfinite(fps) and fps > 0):
        raise ConfigError(f"fps must be a finite number > 0, got {fps!r}")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"trajectory times must be a non-empty 1-D array, got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError("trajectory times must be finite and strictly increasing")
    count = math.floor((t[-1] - t[0]) * fps + 1e-9) + 1
    times = t[0] + np.arange(count) / fps
    if len(t) == 1:
        return times, np.zeros(count, dtype=int)
    right = np.clip(np.searchsorted(t, times), 1, len(t) - 1)
    left = right - 1
    nearest = np.where(times - t[left] <= t[right] - times, left, right)
    return times, nearest


@dataclass(frozen=True)
class _Track:
    """The tracked joint, resolved once."""

    qadr: int
    unit: str
    bodies: frozenset[int]


def _track(model: mujoco.MjModel, joint: str) -> _Track:
    jid = joint_id(model, joint)
    kind = int(model.jnt_type[jid])
    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    if kind not in (hinge, slide):
        raise ModelError(f"joint {joint!r} must be a hinge or slide joint (one qpos) to be "
                         f"x_1, but its type is {mujoco.mjtJoint(kind).name}")
    root = int(model.jnt_bodyid[jid])
    bodies = set()
    for body in range(model.nbody):
        b = body
        while b > 0 and b != root:
            b = int(model.body_parentid[b])
        if b == root:
            bodies.add(body)
    unit = "rad" if kind == hinge else "m"
    return _Track(int(model.jnt_qposadr[jid]), unit, frozenset(bodies))


def _check_trajectory(traj: Trajectory, model: mujoco.MjModel) -> None:
    k = len(traj.t)
    x = np.asarray(traj.x)
    if x.ndim != 2 or x.shape[0] != k or x.shape[1] < 1:
        raise ValueError(f"trajectory x must have shape (K, n) with K = {k}, got {x.shape}")
    for name in ("y", "y_m", "u"):
        shape = np.shape(getattr(traj, name))
        if shape != (k,):
            raise ValueError(f"trajectory {name} must have shape ({k},), got {shape}")
    if traj.qpos is not None and np.shape(traj.qpos) != (k, model.nq):
        raise ValueError(f"trajectory qpos must have shape (K, nq) = ({k}, {model.nq}) for "
                         f"this model, got {np.shape(traj.qpos)}")


#: What ``camera`` may be: a model camera's name or id, a spec's ``[video]`` table, or None
#: (the default of the module docstring).
Camera = str | int | VideoConfig | None

FIT_POSES = 24
"""Recorded poses (and as many reference poses) a fitted camera keeps in the frame."""
FIT_MARGIN = 1.12
"""A fitted camera stands this much farther back than the tightest fit."""
FIT_ELEVATION = (-80.0, -15.0)
"""A fitted camera looks down between these elevations (degrees): a little from above even
on an arm moving in a vertical plane (depth reads better), never straight down."""


def resolve_camera(model: mujoco.MjModel, camera: Camera, *, multi: bool = False,
                   aspect: float = 4 / 3, bodies: frozenset[int] = frozenset(),
                   poses: Callable[[], Iterable[np.ndarray]] | None = None,
                   window: float = 1.0) -> str | int | tuple:
    """What the renderer looks from: a camera's name or id, or a free camera as
    (lookat, distance, azimuth, elevation).

    ``camera`` None: a multi-joint run (``multi``) gets a free camera fitted to
    ``bodies`` over ``poses`` (a callable giving qpos arrays; :func:`fit_camera`, in the
    top ``window`` of the view), a
    one-joint run the model's ``side`` camera, else MuJoCo's default free camera (-1).
    A :class:`~fuzzyctl.config.camera.VideoConfig` names a camera, or fixes some of the free
    camera's values and leaves the rest fitted.

    Raises:
        ConfigError: no such camera; the message lists the model's cameras.
    """
    if isinstance(camera, VideoConfig):
        if camera.camera:
            return resolve_camera(model, camera.camera)
        return fit_camera(model, bodies, poses() if poses else [model.qpos0],
                          aspect=aspect, fixed=camera, window=window)
    if camera is None:
        if multi:
            return resolve_camera(model, VideoConfig(), aspect=aspect, bodies=bodies,
                                  poses=poses, window=window)
        has_side = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "side") >= 0
        return "side" if has_side else -1
    if isinstance(camera, str):
        return check_camera(model, camera)
    if isinstance(camera, bool) or not isinstance(camera, numbers.Integral) or not (
            -1 <= camera < model.ncam):
        raise ConfigError(f"camera {camera!r} is not a camera id in -1..{model.ncam - 1} "
                          f"(-1: MuJoCo's free camera; {', '.join(model_cameras(model))})")
    return int(camera)


def _arm_bodies(model: mujoco.MjModel, moved: frozenset[int]) -> frozenset[int]:
    """``moved`` (the bodies the tracked joints move) and their ancestors below the world:
    the whole arm, its base included."""
    out = set(moved)
    for body in moved:
        b = int(model.body_parentid[body])
        while b > 0:
            out.add(b)
            b = int(model.body_parentid[b])
    return frozenset(out)


def _visible_geoms(model: mujoco.MjModel, bodies: frozenset[int]) -> np.ndarray:
    """The geoms of ``bodies`` drawn by default (groups 0-2, not fully transparent)."""
    ids = np.arange(model.ngeom)
    keep = (np.isin(model.geom_bodyid, list(bodies)) & (model.geom_group <= 2)
            & (model.geom_rgba[:, 3] > 0))
    return ids[keep]


def fit_camera(model: mujoco.MjModel, bodies: frozenset[int], poses: Iterable[np.ndarray], *,
               aspect: float = 4 / 3, fixed: VideoConfig | None = None,
               window: float = 1.0) -> tuple[tuple[float, float, float], float, float, float]:
    """A free camera (lookat, distance, azimuth, elevation) that frames the geoms of
    ``bodies`` at every qpos of ``poses``.

    It looks along the normal of the plane the geoms spread least across (the side of an
    arm's plane of motion; from above for an arm moving in a horizontal plane), down by
    :data:`FIT_ELEVATION`, at the centre of their bounding box, from the nearest distance
    at which every corner of every geom's box (``model.geom_aabb``) is inside the view
    (``model.vis.global_.fovy``, ``aspect`` = width / height), times :data:`FIT_MARGIN`.
    ``window`` < 1: framed in that top share of the view's height (above the text box),
    the target lowered to put them there. ``fixed``'s values that are set are kept. No
    bodies: the model's ``stat.center`` and ``stat.extent``.
    """
    fixed = fixed or VideoConfig()
    window = min(max(float(window), 0.3), 1.0)
    geoms = _visible_geoms(model, bodies) if bodies else np.zeros(0, int)
    data = mujoco.MjData(model)
    points = []
    box = model.geom_aabb[geoms].reshape(-1, 2, 3)  # each geom's box: centre, half-sizes
    corners = box[:, None, 0] + box[:, None, 1] * _CORNERS[None]  # (geoms, 8, 3)
    for q in poses:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
        points.append((data.geom_xpos[geoms][:, None] + np.einsum(
            "gij,gkj->gki", rot, corners)).reshape(-1, 3))
    if geoms.size == 0 or not points:
        centre = np.asarray(model.stat.center, dtype=float)
        p = centre[None, :] + np.eye(3) * float(model.stat.extent)
        p = np.vstack([p, 2 * centre - p])
    else:
        p = np.vstack(points)
        centre = (p.min(axis=0) + p.max(axis=0)) / 2
    lookat = np.asarray(fixed.lookat if fixed.lookat is not None else centre, dtype=float)
    spread = p - p.mean(axis=0)
    normal = np.linalg.eigh(spread.T @ spread)[1][:, 0]  # the least-spread direction
    if normal[2] > 1e-9 or (abs(normal[2]) <= 1e-9 and normal[1] < 0):
        normal = -normal  # look down (or, level, along +y)
    azimuth = (fixed.azimuth if fixed.azimuth is not None else
               math.degrees(math.atan2(normal[1], normal[0])) if np.hypot(*normal[:2]) > 1e-6
               else 90.0)
    elevation = (fixed.elevation if fixed.elevation is not None else
                 float(np.clip(math.degrees(math.asin(np.clip(normal[2], -1, 1))),
                               *FIT_ELEVATION)))
    if fixed.distance is not None:
        distance = float(fixed.distance)
    else:
        az, el = math.radians(azimuth), math.radians(elevation)
        forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                            math.sin(el)])
        up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az),
                       math.cos(el)])
        right = np.cross(forward, up)
        offset = p - lookat
        tan_v = math.tan(math.radians(model.vis.global_.fovy) / 2)
        need = np.maximum(np.abs(offset @ up) / (tan_v * window),
                          np.abs(offset @ right) / (tan_v * aspect)) - offset @ forward
        distance = max(float(need.max()) * FIT_MARGIN, 1e-3)
        if fixed.lookat is None:  # the centre to the middle of the window
            lookat = lookat - up * (1 - window) * distance * tan_v
    return (tuple(float(v) for v in lookat), distance, float(azimuth), float(elevation))


_CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)


def _camera_object(camera: str | int | tuple) -> str | int | mujoco.MjvCamera:
    """The renderer's camera: a name or id as it is, a free camera as an ``MjvCamera``."""
    if not isinstance(camera, tuple):
        return camera
    lookat, distance, azimuth, elevation = camera
    view = mujoco.MjvCamera()
    view.type = mujoco.mjtCamera.mjCAMERA_FREE
    view.lookat[:] = lookat
    view.distance, view.azimuth, view.elevation = distance, azimuth, elevation
    return view


def _font_path() -> str:
    from matplotlib import font_manager

    # str(): matplotlib's FontPath does not pickle
    return str(font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans Mono")))


# Every field of an mjvGeom, to move one inside the scene's geom buffer.
_GEOM_FIELDS = ("type", "dataid", "objtype", "objid", "category", "matid", "texcoord", "segid",
                "size", "pos", "mat", "rgba", "emission", "specular", "shininess",
                "reflectance", "label", "camdist", "modelrbound", "transparent", "castshadow",
                "texid", "texrepeat", "texuniform")


def _copy_geom(dst: mujoco.MjvGeom, src: mujoco.MjvGeom) -> None:
    for name in _GEOM_FIELDS:
        if hasattr(src, name):
            setattr(dst, name, getattr(src, name))


def _depth_extent(geom: mujoco.MjvGeom, forward: np.ndarray) -> float:
    """Half the depth of ``geom`` along the unit view direction ``forward`` (m)."""
    rot = np.asarray(geom.mat, dtype=float).reshape(3, 3)  # columns: the geom's axes
    along = np.abs(rot.T @ forward)
    size = np.asarray(geom.size, dtype=float)
    if geom.type in _ROUND:  # radius around the axis, half-length along it
        return float(size[0] + along[2] * size[1])
    if geom.type == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        return float(size[0])
    if geom.type in (int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)):
        return float(along @ size)
    return float(max(geom.modelrbound, size.max()))


def _add_ghost(model: mujoco.MjModel, ghost: mujoco.MjData, option: mujoco.MjvOption,
               scene: mujoco.MjvScene, bodies: frozenset[int]) -> None:
    """Append the geoms of ``bodies`` posed by ``ghost`` to ``scene``, tinted, thicker and
    behind the robot: each is scaled about the camera (``scene.camera[0]``, set by
    ``update_scene``) by ``s = (d + e + margin) / (d - e_g)``, d its depth, e the depth
    half-extent of the geom at its own size and e_g that of the thickened ghost. A scaling
    about the centre of projection keeps the image, and puts the ghost's front (depth
    s (d - e_g)) behind the robot's back (d + e)."""
    camera = scene.camera[0]
    eye = np.asarray(camera.pos, dtype=float)
    forward = np.asarray(camera.forward, dtype=float)
    forward = forward / max(np.linalg.norm(forward), 1e-12)
    start = scene.ngeom
    mujoco.mjv_addGeoms(model, ghost, option, mujoco.MjvPerturb(),
                        mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
    keep = start
    for i in range(start, scene.ngeom):
        geom = scene.geoms[i]
        if geom.objtype != mujoco.mjtObj.mjOBJ_GEOM or model.geom_bodyid[geom.objid] not in bodies:
            continue
        if keep != i:
            _copy_geom(scene.geoms[keep], geom)
        target = scene.geoms[keep]
        extent = _depth_extent(target, forward)
        if target.type in _ROUND:  # capsule, cylinder: thicker, same length
            target.size[:2] *= GHOST_INFLATE
        elif target.type in _BALL:
            target.size[:] *= 1 + (GHOST_INFLATE - 1) / 2
        depth = float((np.asarray(target.pos) - eye) @ forward)
        ghost_extent = _depth_extent(target, forward)
        if depth - ghost_extent > 1e-6:  # in front of the camera: push it back
            scale = (depth + extent + GHOST_DEPTH_MARGIN) / (depth - ghost_extent)
            target.pos[:] = eye + (np.asarray(target.pos) - eye) * scale
            target.size[:] = np.asarray(target.size) * scale
        target.rgba[:] = GHOST_RGBA
        target.matid = -1
        target.emission = 0.25
        target.specular = 0.2
        target.castshadow = False
        target.transparent = True
        keep += 1
    scene.ngeom = keep


class _Plot:
    """The static plot strip (x_1, y and y_m above; u below), drawn once; ``frame(t)`` adds
    the cursor by pixel operations."""

    def __init__(self, traj: Trajectory, *, joint: str, unit: str, control_unit: str,
                 width: int, height: int):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from fuzzyctl.analysis.units import label

        t = np.asarray(traj.t, dtype=float)
        x1 = np.asarray(traj.x, dtype=float)[:, 0]
        y = np.asarray(traj.y, dtype=float)
        y_m = np.asarray(traj.y_m, dtype=float)
        u = np.asarray(traj.u, dtype=float)
        # Sizes below are in points, which scale with dpi: a 640 x 180 strip is the design.
        scale = max(min(width / 640, height / 180), 0.5)
        dpi = 100 * scale
        fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, layout="constrained")
        fig.get_layout_engine().set(w_pad=2 / 72, h_pad=1 / 72, hspace=0.0)
        FigureCanvasAgg(fig)
        ax, ax_u = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
        noisy = np.nanmax(np.abs(y - x1), initial=0.0) > 0
        if noisy:
            ax.plot(t, y, color=_Y_COLOR, lw=0.6, alpha=0.7, label="y (measured)")
        ax.plot(t, x1, color=_X1_COLOR, lw=1.6, label=f"x1 = {joint}")
        ax.plot(t, y_m, color=_YM_COLOR, lw=1.4, ls="--", label="y_m (reference)")
        _limits(ax, np.concatenate([x1, y_m]))
        ax_u.plot(t, u, color=_U_COLOR, lw=0.9)
        _limits(ax_u, u)
        ax_u.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
        ax_u.set_xlabel("t (s)", fontsize=9, labelpad=1)
        ax.set_ylabel(label("x1", unit), fontsize=9, labelpad=2)
        ax_u.set_ylabel(label("u", control_unit), fontsize=9, labelpad=2)
        for a in (ax, ax_u):
            a.tick_params(labelsize=8, length=3, width=0.6, pad=2)
            a.grid(True, lw=0.4, alpha=0.5)
            for spine in a.spines.values():
                spine.set_linewidth(0.6)
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=8, ncol=3,
                  frameon=False, handlelength=2.0, borderaxespad=0.1, columnspacing=1.2)
        fig.align_ylabels([ax, ax_u])
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        self.background = np.full((height, width, 3), 255, dtype=np.uint8)
        h, w = min(height, image.shape[0]), min(width, image.shape[1])
        self.background[:h, :w] = image[:h, :w]
        self._boxes = []
        for a in (ax, ax_u):
            box = a.get_window_extent()
            self._boxes.append(((int(math.ceil(box.x0)) + 1, int(math.floor(box.x1))),
                                (height - int(math.floor(box.y1)) + 1,
                                 height - int(math.ceil(box.y0)))))
        # Linear axes: data to pixels is one affine map per panel, kept as its matrix (the
        # strip is sent to worker processes, which then need no matplotlib).
        self._affines = [a.transData.frozen().get_matrix().copy() for a in (ax, ax_u)]
        self._height = height
        self._radius = max(2, round(3.5 * scale))
        self._cursor = max(2, round(2 * scale))
        self._series = ((0, y_m, _YM_COLOR), (0, x1, _X1_COLOR), (1, u, _U_COLOR))

    def _pixel(self, panel: int, point: tuple[float, float]) -> np.ndarray:
        return (self._affines[panel] @ np.array([point[0], point[1], 1.0]))[:2]

    def frame(self, time: float, sample: int) -> np.ndarray:
        panel = self.background.copy()
        for index, ((c0, c1), (r0, r1)) in enumerate(self._boxes):
            col = int(round(self._pixel(index, (time, 0.0))[0]))
            col = min(max(col, c0), c1 - 1)
            future = panel[r0:r1, col + 1:c1]
            future[:] = (future * 0.4 + 255 * 0.6).astype(np.uint8)
            panel[r0:r1, max(col + 1 - self._cursor, c0):col + 1] = _CURSOR_RGB
        for index, series, color in self._series:
            value = series[sample]
            if np.isfinite(value):
                col, row = self._pixel(index, (time, value))
                self._dot(panel, index, int(round(self._height - row)), int(round(col)), color)
        return panel

    def _dot(self, panel: np.ndarray, index: int, row: int, col: int, color: str) -> None:
        r = self._radius
        rows, cols = np.ogrid[-r:r + 1, -r:r + 1]
        mask = rows**2 + cols**2 <= r * r + r
        top, left = row - r, col - r
        (cmin, cmax), (rmin, rmax) = self._boxes[index]
        r0, c0 = max(top, rmin), max(left, cmin)
        r1 = min(row + r + 1, rmax)
        c1 = min(col + r + 1, cmax)
        if r0 >= r1 or c0 >= c1:
            return
        rgb = np.array([int(color[i:i + 2], 16) for i in (1, 3, 5)], dtype=np.uint8)
        region = panel[r0:r1, c0:c1]
        region[mask[r0 - top:r1 - top, c0 - left:c1 - left]] = rgb


def _limits(ax, values: np.ndarray) -> None:
    """y-limits around the finite values, padded by 8 %."""
    finite = values[np.isfinite(values)]
    low, high = (finite.min(), finite.max()) if finite.size else (-1.0, 1.0)
    pad = max(0.08 * (high - low), 1e-3)
    ax.set_ylim(low - pad, high + pad)


class _Overlay:
    """Time, x_1, y_m, the error, u and the other joints' positions, written bottom left;
    the ghost's legend top right. With ``tracked`` (a multi-joint run: each joint's name,
    unit and control unit) a table of every joint's q, y_m, error e and u instead."""

    def __init__(self, *, unit: str, control_unit: str, joints: tuple[tuple[str, str], ...],
                 width: int, height: int, ghost: bool,
                 tracked: tuple[tuple[str, str, str], ...] = ()):
        size = max(8, round(height / 34))
        if tracked:  # a row per joint: a smaller font keeps the box off the arm
            size = max(8, round(size * 0.85))
        self._font_file = _font_path()
        self._sizes = (size, max(7, round(size * 0.85)))
        self._font, self._small = (ImageFont.truetype(self._font_file, s) for s in self._sizes)
        self._unit, self._control_unit, self._joints = unit, control_unit, joints
        self._tracked = tracked
        self._names = max(len(n) for n in ("y_m", "joint", *(name for name, _ in joints),
                                           *(name for name, _, _ in tracked)))
        self._ghost = ghost
        self._pad = pad = max(3, size // 2)
        self._line_h = round(size * 1.25)
        probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
        # a fixed box: it never jitters
        n = len(tracked)
        widest = (self._table_lines(-8888.88, [-88.8888] * n, [88.8888] * n, [-88888.8] * n,
                                    [-8888.888] * len(joints)) if tracked else
                  self._lines(-8888.88, -88.8888, 88.8888, -88888.8, [-8888.888] * len(joints)))
        text_w = max(probe.textlength(line, font=self._font) for line in widest)
        text_h = self._line_h * (len(widest) - 1) + size
        self._box = (pad, height - pad * 3 - text_h, pad * 3 + text_w, height - pad)
        label = "ghost (behind): reference pose (y_m)"
        swatch = round(self._small.size * 0.9)
        right = width - pad
        left = right - probe.textlength(label, font=self._small) - swatch - 4 * pad
        self._legend = (label, (left, pad, right, pad * 3 + swatch),
                        (left + pad, pad * 2, left + pad + swatch, pad * 2 + swatch),
                        (left + 3 * pad + swatch, pad * 2))

    @property
    def top(self) -> float:
        """The text box's top edge (px from the top of the 3D view)."""
        return float(self._box[1])

    def __getstate__(self) -> dict:  # fonts do not pickle (Pillow 13): reopen them
        return {k: v for k, v in self.__dict__.items() if k not in ("_font", "_small")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._font, self._small = (ImageFont.truetype(self._font_file, s) for s in self._sizes)

    def _line(self, name: str, text: str) -> str:
        return f"{name:<{self._names}} = {text}"

    def _others(self, positions: list[float]) -> list[str]:
        return [self._line(name, f"{position:+8.3f} {unit}")
                for (name, unit), position in zip(self._joints, positions, strict=True)]

    def _lines(self, time: float, x1: float, y_m: float, u: float,
               positions: list[float]) -> list[str]:
        def value(v: float) -> str:
            text = f"{v:+8.4f} {self._unit}".rstrip()
            if self._unit == "rad":
                text += f" {math.degrees(v):+8.2f}\N{DEGREE SIGN}"
            return text

        line = self._line
        lines = [line("t", f"{time:8.2f} s"), line("x1", value(x1)), line("y_m", value(y_m)),
                 line("e", value(x1 - y_m)), line("u", f"{u:+8.3g} {self._control_unit}"),
                 *self._others(positions)]
        return [text.rstrip() for text in lines]

    def _table_lines(self, time: float, q: list[float], y_m: list[float], u: list[float],
                     positions: list[float]) -> list[str]:
        """t, a header, then per tracked joint: q, y_m, e = q - y_m (and in degrees for a
        hinge), u; then the other joints' positions."""
        w = self._names
        lines = [self._line("t", f"{time:8.2f} s"),
                 f"{'joint':<{w}} {'q':>8} {'y_m':>8} {'e = q - y_m':>12} {'(deg)':>8}  "
                 f"{'u':>8}"]
        for (name, unit, control), qj, rj, uj in zip(self._tracked, q, y_m, u, strict=True):
            e = qj - rj
            degrees = f"{math.degrees(e):+7.2f}\N{DEGREE SIGN}" if unit == "rad" else ""
            lines.append(f"{name:<{w}} {qj:+8.4f} {rj:+8.4f} {e:+8.4f} {unit:<3} "
                         f"{degrees:>8}  {uj:+8.3g} {control}")
        return [text.rstrip() for text in lines + self._others(positions)]

    def _error_span(self, line: str) -> tuple[int, int] | None:
        """The characters of ``line`` drawn in the error's colour: the whole line "e = ..."
        of one joint, the e columns of a table row."""
        if not self._tracked:
            return (0, len(line)) if line.startswith("e ") else None
        names = {name for name, _, _ in self._tracked}
        if line.split(" ", 1)[0] not in names:
            return None
        start = self._names + 1 + 2 * 9
        return start, start + 9 + 4 + 8

    def draw(self, frame: np.ndarray, time: float, x1: float | list[float],
             y_m: float | list[float], u: float | list[float],
             positions: list[float]) -> np.ndarray:
        image = Image.fromarray(frame)
        draw = ImageDraw.Draw(image, "RGBA")
        pad = self._pad
        draw.rounded_rectangle(self._box, radius=pad, fill=(0, 0, 0, 150))
        lines = (self._table_lines(time, x1, y_m, u, positions) if self._tracked
                 else self._lines(time, x1, y_m, u, positions))
        white, yellow = (255, 255, 255, 255), (255, 225, 110, 255)
        for i, line in enumerate(lines):
            x, y = (self._box[0] + pad, self._box[1] + pad + i * self._line_h)
            a, b = self._error_span(line) or (len(line), len(line))
            for text, color in ((line[:a], white), (line[a:b], yellow), (line[b:], white)):
                if text:
                    draw.text((x, y), text, font=self._font, fill=color)
                    x += draw.textlength(text, font=self._font)
        if self._ghost:
            label, box, swatch, position = self._legend
            draw.rounded_rectangle(box, radius=pad, fill=(0, 0, 0, 150))
            rgb = tuple(round(255 * c) for c in GHOST_RGBA[:3])
            draw.rectangle(swatch, fill=(*rgb, 255))
            draw.text(position, label, font=self._small, fill=(255, 255, 255, 255))
        return np.asarray(image)


def check_video_options(*, fps: float, width: int, height: int, plot: bool = True) -> int:
    """Refuse what :func:`render_video` cannot make (an odd or tiny size, a bad fps) before
    anything runs; returns the frame height (3D view and plot strip).

    Raises:
        ConfigError: naming the value and what to give.
    """
    frame_samples(np.zeros(1), fps)  # checks fps
    _check_size(width, height)
    total_height = height + (plot_height(height) if plot else 0)
    if width % 2 or total_height % 2:
        raise ConfigError(f"H.264 video needs even dimensions: width={width}, "
                          f"height={height} (frame height {total_height}); use even sizes")
    return total_height


def _check_size(width: int, height: int) -> None:
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 16:
            raise ConfigError(f"{name} must be an integer >= 16 pixels, got {value!r}")


class _Video:
    """One video's frames, rendered on demand: ``frame(k)`` for k = 0 .. ``len - 1``.

    Constructing it checks the arguments and draws the static plot strip and the overlay's
    layout; ``with`` opens the renderer (an OpenGL context). It pickles without the
    renderer: the parent of a pool builds it once, and each worker opens its own."""

    def __init__(self, traj: Trajectory, model: mujoco.MjModel, *, joint: str, fps: float,
                 width: int, height: int, camera: Camera, ghost: bool, overlay: bool,
                 plot: bool, reflection: bool, antialias: bool = False):
        _check_size(width, height)
        self.times, self._samples = frame_samples(traj.t, fps)
        # a multi-joint run: the ghost poses every joint at its y_m, the text lists every
        # joint, the strip shows the first (its view: Trajectory.joint)
        self._ghosts: list[tuple[int, np.ndarray]] = []
        self._rows: tuple[tuple[str, str, str], ...] = ()
        if traj.joints is not None:
            names = [j["joint"] for j in traj.joints]
            if joint not in names:
                raise ModelError(f"joint {joint!r} is not one of this run's joints {names}")
            tracks = [_track(model, name) for name in names]
            self._ghosts = [(tr.qadr, np.asarray(traj.y_m[:, i], dtype=float))
                            for i, tr in enumerate(tracks)]
            ghost_bodies = frozenset().union(*(tr.bodies for tr in tracks))
            self._rows = tuple((name, tr.unit, trajectory_units(traj.joint(name)).control)
                               for name, tr in zip(names, tracks, strict=True))
            self._all = (np.asarray(traj.error, dtype=float) + np.asarray(traj.y_m, float),
                         np.asarray(traj.y_m, dtype=float), np.asarray(traj.u, dtype=float))
            traj = traj.joint(joint)
        _check_trajectory(traj, model)
        self._track = _track(model, joint)
        self._ghost_bodies = ghost_bodies if self._ghosts else self._track.bodies
        self._x1 = np.asarray(traj.x, dtype=float)[:, 0]
        self._y_m = np.asarray(traj.y_m, dtype=float)
        self._qpos = None if traj.qpos is None else np.asarray(traj.qpos, dtype=float)
        samples = self._samples
        used = self._x1[samples] if self._qpos is None else self._qpos[samples]
        if not np.all(np.isfinite(used)) or (
                ghost and not np.all(np.isfinite(self._y_m[samples]))):
            raise ValueError("the trajectory has non-finite positions or references at the "
                             "rendered samples; render only its finite part")
        self._width, self._height = width, height
        self._ghost, self._reflection = ghost, reflection
        samples = ANTIALIAS_SAMPLES if antialias else 0
        if (model.vis.quality.shadowsize > SHADOW_SIZE
                or model.vis.quality.offsamples != samples):
            model = copy.copy(model)  # the caller's model is left alone
            model.vis.quality.shadowsize = min(model.vis.quality.shadowsize, SHADOW_SIZE)
            model.vis.quality.offsamples = samples
        self._model = model
        control_unit = trajectory_units(traj).control
        self._u = np.asarray(traj.u, dtype=float)
        # The other joints' readouts: only from a recorded qpos (else they sit at qpos0).
        tracked = {self._track.qadr} | {qadr for qadr, _ in self._ghosts}
        self._others = tuple(j for j in other_joints(model, self._track.qadr)
                             if j[1] not in tracked) if self._qpos is not None else ()
        self._strip = _Plot(traj, joint=joint, unit=self._track.unit,
                            control_unit=control_unit, width=width,
                            height=plot_height(height)) if plot else None
        self._text = _Overlay(unit=self._track.unit, control_unit=control_unit,
                              joints=tuple((n, unit) for n, _, unit in self._others),
                              width=width, height=height, ghost=ghost,
                              tracked=self._rows) if overlay else None
        # a fitted camera frames the robot above the text box
        above = self._text.top / height if self._text is not None else 1.0
        self._camera = resolve_camera(
            model, camera, multi=bool(self._rows), aspect=width / height, window=above,
            bodies=_arm_bodies(model, self._ghost_bodies), poses=self._poses)
        self._renderer: mujoco.Renderer | None = None

    def _poses(self, count: int = FIT_POSES) -> Iterator[np.ndarray]:
        """Up to ``count`` recorded poses spread over the video, each with its reference
        pose after it (what a fitted camera must keep in the frame)."""
        qpos0 = self._model.qpos0
        for k in np.unique(np.linspace(0, len(self._samples) - 1, count).round().astype(int)):
            k = self._samples[k]
            q = np.array(qpos0 if self._qpos is None else self._qpos[k], dtype=float)
            q[self._track.qadr] = self._x1[k]
            yield q
            q = q.copy()
            q[self._track.qadr] = self._y_m[k]
            for qadr, y_m in self._ghosts:
                q[qadr] = y_m[k]
            yield q

    def __len__(self) -> int:
        return len(self.times)

    _OPEN = ("_renderer", "_data", "_reference", "_option", "_view")  # made by __enter__

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in self._OPEN}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._renderer = None

    def __enter__(self) -> _Video:
        model = self._model
        self._view = _camera_object(self._camera)
        self._data = mujoco.MjData(model)
        self._reference = mujoco.MjData(model)
        self._option = mujoco.MjvOption()
        renderer = make_renderer(model, self._height, self._width)
        try:
            # A fresh renderer's first image can differ from all later ones (the cartpole's
            # floor comes out brighter), so render once and throw it away.
            mujoco.mj_forward(model, self._data)
            renderer.update_scene(self._data, camera=self._view, scene_option=self._option)
            renderer.render()
        except BaseException:
            renderer.close()
            raise
        self._renderer = renderer
        return self

    def __exit__(self, *exc: object) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index``: the same pixels whichever frames this renderer drew before."""
        model, data, renderer, track = self._model, self._data, self._renderer, self._track
        time, k = self.times[index], self._samples[index]
        data.qpos[:] = model.qpos0 if self._qpos is None else self._qpos[k]
        data.qpos[track.qadr] = self._x1[k]
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera=self._view, scene_option=self._option)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = self._reflection
        if self._ghost:
            self._reference.qpos[:] = data.qpos
            self._reference.qpos[track.qadr] = self._y_m[k]
            for qadr, y_m in self._ghosts:  # a multi-joint run: the whole reference pose
                self._reference.qpos[qadr] = y_m[k]
            mujoco.mj_forward(model, self._reference)
            _add_ghost(model, self._reference, self._option, renderer.scene,
                       self._ghost_bodies)
        frame = renderer.render()
        if self._text is not None:
            positions = [float(self._qpos[k, address]) for _, address, _ in self._others]
            if self._rows:  # every joint of a multi-joint run
                q, y_m, u = (list(a[k]) for a in self._all)
                frame = self._text.draw(frame, time, q, y_m, u, positions)
            else:
                frame = self._text.draw(frame, time, self._x1[k], self._y_m[k], self._u[k],
                                        positions)
        if self._strip is not None:
            frame = np.concatenate([frame, self._strip.frame(time, k)], axis=0)
        return frame


# ------------------------------------------------------------------ frames on all cores

MIN_FRAMES_PER_WORKER = 24
"""A video is split over at most ``frames // MIN_FRAMES_PER_WORKER`` processes, so one of
fewer than twice this (1.6 s at 30 fps) renders in-process: starting a pool (spawn, imports,
each worker's OpenGL context and shader compiles, about 1 to 2 s) costs what two workers
save on some 20 to 30 frames (llvmpipe, 2 cores; per-frame cost barely depends on size)."""

BLOCK_FRAMES = 8
"""Frames per task sent to a worker: contiguous blocks, handed out in order, a few in flight
per worker, so the parent encodes while the workers render and memory stays bounded."""

START_METHOD = "spawn"
"""Worker start method: a fork would copy this process's OpenGL/EGL state."""

_WORKER: dict = {}  # in a worker process: the video it renders, opened at its first block


def _worker_init(video: _Video) -> None:
    # Only stores the video: an initializer that raises leaves a broken pool and no message,
    # so the OpenGL setup waits for the first block (whose error then comes back).
    _WORKER["video"] = video
    # One software-rasteriser thread per process: the pool already has one process per
    # core, and llvmpipe's own threads would only contend with the other workers.
    os.environ.setdefault("LP_NUM_THREADS", "1")


def _worker_block(start: int, stop: int) -> np.ndarray:
    video = _WORKER["video"]
    if video._renderer is None:
        video.__enter__()  # kept open: the process's exit releases the OpenGL context
    return np.stack([video.frame(k) for k in range(start, stop)])


def _worker_count(workers: int | None, frames: int) -> int:
    """Processes to use for ``frames`` frames: ``workers`` (None = every CPU), fewer for a
    short video, and 1 inside a daemonic process (which cannot start children)."""
    import multiprocessing

    if workers is None:
        workers = os.cpu_count() or 1
    elif isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1 or None (every CPU), "
                          f"got {workers!r}")
    if multiprocessing.current_process().daemon:
        return 1
    return max(1, min(int(workers), frames // MIN_FRAMES_PER_WORKER))


def _terminate(pool: object) -> None:
    """Stop a ProcessPoolExecutor now: cancel what has not started, kill its workers."""
    terminate = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if terminate is not None:
        terminate()
        return
    processes = list((getattr(pool, "_processes", None) or {}).values())  # before shutdown
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(5)


def _pool_frames(video: _Video, workers: int, bar) -> Iterator[np.ndarray]:
    """The frames of ``video`` rendered by ``workers`` spawned processes, yielded in order."""
    import multiprocessing
    from collections import deque
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    count = len(video)
    blocks = iter([(start, min(start + BLOCK_FRAMES, count))
                   for start in range(0, count, BLOCK_FRAMES)])
    context = multiprocessing.get_context(START_METHOD)
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_init,
                               initargs=(video,))
    pending: deque = deque()
    block = None

    def submit() -> None:
        frames = next(blocks, None)
        if frames is not None:
            pending.append((frames, pool.submit(_worker_block, *frames)))

    try:
        for _ in range(3 * workers):
            submit()
        while pending:
            block, future = pending.popleft()
            try:
                chunk = future.result()
            except BrokenProcessPool:
                raise
            except Exception as error:
                error.add_note(f"(raised in a render worker process, rendering frames "
                               f"{block[0]}..{block[1] - 1}; workers=1 renders in this "
                               "process)")
                raise
            submit()
            bar.update(len(chunk))
            yield from chunk
    except BrokenProcessPool as error:
        _terminate(pool)
        where = "" if block is None else f" while rendering frames {block[0]}..{block[1] - 1}"
        raise RuntimeError(
            f"a render worker process died{where} (a crash, or killed, e.g. out of memory; "
            "its stderr may say more); workers=1 renders in this process") from error
    except BaseException:  # an error, KeyboardInterrupt, or the consumer closing early
        _terminate(pool)
        raise
    pool.shutdown(wait=True)


def _iter_frames(traj: Trajectory, model: mujoco.MjModel, *, progress: bool,
                 workers: int | None = 1, **options) -> Iterator[np.ndarray]:
    """The video's frames in order; checks the arguments at the first ``next``. With more
    than one worker (see :func:`_worker_count`) they come from a pool of processes, each
    rendering contiguous blocks with its own renderer: the same pixels as in-process."""
    video = _Video(traj, model, **options)
    count = _worker_count(workers, len(video))
    bar = progress_bar(total=len(video), desc="render", enabled=progress, unit="frame")
    with bar:
        if count > 1:
            yield from _pool_frames(video, count, bar)
            return
        with video:
            for index in range(len(video)):
                frame = video.frame(index)
                bar.update()
                yield frame


def render_frames(traj: Trajectory, model: mujoco.MjModel, *, joint: str, fps: float = 30,
                  width: int = 640, height: int = 480, camera: Camera = None,
                  ghost: bool = True, overlay: bool = True, plot: bool = True,
                  reflection: bool = False, antialias: bool = False, progress: bool = False,
                  workers: int | None = 1) -> np.ndarray:
    """Render the video's frames into memory: uint8 array (N, H, width, 3).

    ``H = height + plot_height(height)`` with ``plot``, else ``height``; N follows the
    frame-time rule of the module docstring (:func:`frame_samples`). Arguments as in
    :func:`render_video` (but ``workers`` defaults to 1, this process). Use it for short
    clips and tests; :func:`render_video` streams.
    """
    return np.stack(list(_iter_frames(
        traj, model, joint=joint, fps=fps, width=width, height=height, camera=camera,
        ghost=ghost, overlay=overlay, plot=plot, reflection=reflection, antialias=antialias,
        progress=progress, workers=workers)))


def render_video(traj: Trajectory, model: mujoco.MjModel, *, joint: str,
                 path: str | os.PathLike, fps: float = 30, width: int = 640, height: int = 480,
                 camera: Camera = None, ghost: bool = True, overlay: bool = True,
                 plot: bool = True, reflection: bool = False, antialias: bool = False,
                 progress: bool = False,
                 workers: int | None = None) -> Path:
    """Render ``traj`` on ``model`` to an H.264 MP4 at ``path``, written atomically.

    Args:
        traj: the saved rollout; ``traj.qpos`` is used when present.
        model: the model the run used (same ``nq`` as ``traj.qpos``).
        joint: the tracked hinge/slide joint, whose position is x_1; of a multi-joint run
            (``traj.joints``), the joint the text and the strip show, while the ghost
            poses every joint at its reference.
        path: output ``.mp4``; its folder is created. A partial file never appears.
        fps: frames per second; frame k shows the sample nearest ``t_0 + k / fps``.
        width, height: size of the 3D view (even; within the model's offwidth/offheight).
        camera: camera name or id; None = the model's ``side`` camera if it has one, else
            MuJoCo's default free camera.
        ghost: draw the reference pose (tracked joint at y_m) in green behind the robot.
        overlay: write time, x_1, y_m, the error e = x_1 - y_m, u and the other joints'
            positions (the cart) in the frame.
        plot: add the strip plot of x_1 (and noisy y) and y_m, and of u, with a time
            cursor below.
        reflection: draw floor reflections (about 1.5x slower with software EGL).
        antialias: 4x multisampling, smoother edges (about 2x slower with software EGL).
        progress: show a progress bar (on a terminal).
        workers: processes rendering frames (None = every CPU, 1 = this process only).
            Each renders contiguous blocks of frames with its own renderer ('spawn'ed:
            a script calling this with workers != 1 needs an ``if __name__ ==
            "__main__":`` guard); the frames are the same as in-process, encoded once
            here. A short video (fewer than ``2 * MIN_FRAMES_PER_WORKER`` frames) renders
            in this process. A worker's error is raised here, with a note saying so;
            Ctrl-C stops the workers.

    Returns:
        ``path``.

    Raises:
        ConfigError: odd or too small size, non-positive fps, workers < 1.
        ModelError: unknown joint, or not a hinge/slide.
        ValueError: trajectory arrays of the wrong shape, or a size beyond the model's
            offscreen buffer (the message names the XML to add).
        RenderingUnavailableError: no OpenGL here (see :mod:`fuzzyctl.outputs.gl`).
        RuntimeError: a worker process died (crashed or was killed).
    """
    import imageio_ffmpeg
    import mediapy

    total_height = check_video_options(fps=fps, width=width, height=height, plot=plot)
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    path = Path(path)
    frames = _iter_frames(traj, model, joint=joint, fps=fps, width=width, height=height,
                          camera=camera, ghost=ghost, overlay=overlay, plot=plot,
                          reflection=reflection, antialias=antialias, progress=progress,
                          workers=workers)
    with contextlib.closing(frames):  # renderer and workers released even if writing fails
        # The first frame before ffmpeg starts: bad input or no GL raises here, not inside
        # the writer (whose exit would report ffmpeg's complaint about an empty stream).
        first = next(frames)
        # The temporary file's name ends in .tmp, so the container is named explicitly.
        mp4 = ["-f", "mp4", "-movflags", "+faststart"]
        with atomic_path(path) as tmp, mediapy.VideoWriter(
                tmp, shape=(total_height, width), fps=fps, crf=20, encoded_format="yuv420p",
                ffmpeg_args=mp4) as out:
            out.add_image(first)
            for frame in frames:
                out.add_image(frame)
    return path


def render_frame(traj: Trajectory, model: mujoco.MjModel, *, joint: str, width: int = 640,
                 height: int = 480, camera: Camera = None, ghost: bool = True,
                 overlay: bool = True, plot: bool = True) -> np.ndarray:
    """The video frame of ``traj``'s last sample, uint8 (H, width, 3), drawn as
    :func:`render_video` draws its frames (the plot strip shows the run so far): what the
    Gymnasium environment's ``render()`` returns."""
    t = np.asarray(traj.t, dtype=float)
    fps = 1.0 / float(t[1] - t[0]) if len(t) > 1 else 1.0  # a frame at every sample
    video = _Video(traj, model, joint=joint, fps=fps, width=width, height=height,
                   camera=camera, ghost=ghost, overlay=overlay, plot=plot, reflection=False)
    with video:
        return video.frame(len(video) - 1)
