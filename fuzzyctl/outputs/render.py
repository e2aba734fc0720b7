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
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from fuzzyctl.outputs.gl import RenderingUnavailableError, ensure_gl_backend, make_renderer

# Select headless EGL before mujoco loads, if nobody chose a backend yet. When mujoco is
# already loaded with an unusable backend, make_renderer raises the explanation at render.
with contextlib.suppress(RenderingUnavailableError):
    ensure_gl_backend()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from fuzzyctl.analysis.units import other_joints, trajectory_units  # noqa: E402
from fuzzyctl.core.io import atomic_path  # noqa: E402
from fuzzyctl.core.progress import progress_bar  # noqa: E402
from fuzzyctl.errors import ConfigError, ModelError  # noqa: E402
from fuzzyctl.outputs.frames import _pool_frames, _worker_count
from fuzzyctl.outputs.framing import FIT_POSES, Camera, _arm_bodies, _camera_object, resolve_camera
from fuzzyctl.outputs.overlay import GHOST_RGBA, _Overlay, _Plot
from fuzzyctl.plants.mujoco.models import joint_id  # noqa: E402
from fuzzyctl.sim.trajectory import Trajectory  # noqa: E402

# Select headless EGL before mujoco loads, if nobody chose a backend yet. When mujoco is
# already loaded with an unusable backend, make_renderer raises the explanation at render.
with contextlib.suppress(RenderingUnavailableError):
    ensure_gl_backend()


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


def _iter_frames(traj: Trajectory, model: mujoco.MjModel, *, progress: bool,
                 workers: int | None = 1, **options) -> Iterator[np.ndarray]:
    """The video's frames in order; checks the arguments at the first ``next``. With more
    than one worker (see :func:`~fuzzyctl.outputs.frames._worker_count`) they come from a pool of
    processes, each rendering contiguous blocks with its own renderer: the same pixels as
    in-process."""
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
