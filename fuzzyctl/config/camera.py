"""Where a run's video looks from: a spec's ``[video]`` table, typed.

Either a camera of the model, by name::

    [video]
    camera = "side"

or a free camera (MuJoCo's ``mjCAMERA_FREE``: it looks at ``lookat`` from ``distance``
metres, turned ``azimuth`` degrees about the vertical and ``elevation`` degrees up from
the horizontal, negative looking down); any of the four left out is fitted to the robot
(:func:`fuzzyctl.outputs.framing.fit_camera`)::

    [video]
    azimuth = 90
    elevation = -20

With no ``[video]`` table a multi-joint run's video frames the whole arm (a fitted free
camera) and a one-joint run's uses the model's ``side`` camera (MuJoCo's default free
camera without one). This module compiles nothing; the camera's name is checked against
the model by :func:`check_camera` (when the video is rendered:
:func:`fuzzyctl.outputs.framing.resolve_camera`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from fuzzyctl.errors import ConfigError

if TYPE_CHECKING:
    import mujoco


@dataclass(frozen=True)
class VideoConfig:
    """A spec's ``[video]`` table (module docstring).

    Attributes:
        camera: a camera of the model, by name; "" = a free camera.
        lookat: the free camera's target (m, world frame); None = fitted.
        distance: from the target (m, > 0); None = fitted.
        azimuth: degrees about the vertical (0 looks along +x, 90 along +y); None = fitted.
        elevation: degrees from the horizontal, in [-90, 90] (negative: looking down);
            None = fitted.
    """

    camera: str = ""
    lookat: tuple[float, float, float] | None = None
    distance: float | None = None
    azimuth: float | None = None
    elevation: float | None = None

    def __post_init__(self) -> None:
        free = {k: v for k, v in (("lookat", self.lookat), ("distance", self.distance),
                                  ("azimuth", self.azimuth), ("elevation", self.elevation))
                if v is not None}
        if self.camera and free:
            raise ConfigError(
                f"video.camera = {self.camera!r} names a camera of the model; "
                f"{', '.join(f'video.{k}' for k in free)} describe a free camera: give one "
                "or the other")
        if self.lookat is not None and not all(math.isfinite(v) for v in self.lookat):
            raise ConfigError(f"video.lookat must be finite (m), got {list(self.lookat)}")
        if self.distance is not None and not (math.isfinite(self.distance)
                                              and self.distance > 0):
            raise ConfigError(f"video.distance must be finite and > 0 (m), got "
                              f"{self.distance}")
        if self.azimuth is not None and not math.isfinite(self.azimuth):
            raise ConfigError(f"video.azimuth must be finite (degrees), got {self.azimuth}")
        if self.elevation is not None and not (math.isfinite(self.elevation)
                                               and -90 <= self.elevation <= 90):
            raise ConfigError(f"video.elevation must be in [-90, 90] degrees, got "
                              f"{self.elevation}")

    @property
    def free(self) -> bool:
        """True for a free camera (no model camera named)."""
        return not self.camera


def model_cameras(model: mujoco.MjModel) -> list[str]:
    """The names of the model's cameras (``#id`` for an unnamed one)."""
    import mujoco

    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) or f"#{i}"
            for i in range(model.ncam)]


def check_camera(model: mujoco.MjModel, name: str) -> str:
    """``name`` if the model has a camera of that name.

    Raises:
        ConfigError: no such camera; the message lists the model's cameras.
    """
    import mujoco

    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
        raise ConfigError(f"no camera {name!r} in the model ({_listed(model)}); name one of "
                          "them, or give a free camera (video.lookat, distance, azimuth, "
                          "elevation)")
    return name


def _listed(model: mujoco.MjModel) -> str:
    names = model_cameras(model)
    return f"the model's cameras: {', '.join(names)}" if names else "the model has no camera"
