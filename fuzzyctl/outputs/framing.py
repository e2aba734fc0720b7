"""Where a video's camera looks from: a model camera, a spec's ``[video]`` table, or a
free camera fitted to the robot (:func:`fit_camera`) so the whole arm stays in the frame
(:func:`resolve_camera`). Used by :mod:`fuzzyctl.outputs.render`.
"""

from __future__ import annotations

import contextlib
import math
import numbers
from collections.abc import Callable, Iterable

from fuzzyctl.outputs.gl import RenderingUnavailableError, ensure_gl_backend

# Select headless EGL before mujoco loads, if nobody chose a backend yet. When mujoco is
# already loaded with an unusable backend, make_renderer raises the explanation at render.
with contextlib.suppress(RenderingUnavailableError):
    ensure_gl_backend()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from fuzzyctl.config.camera import VideoConfig, check_camera, model_cameras  # noqa: E402
from fuzzyctl.errors import ConfigError  # noqa: E402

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
