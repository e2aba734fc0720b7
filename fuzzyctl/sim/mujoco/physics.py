"""What MuJoCo did in a run: its warnings, the physics log of every sample (contacts,
active limits, actuator forces, read from mjData by compiled code) and the model's bounds
on qpos."""

from __future__ import annotations

import ctypes
from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

from fuzzyctl.core.taylor import INLINE, JIT
from fuzzyctl.plants.mujoco.bounds import bound_arrays
from fuzzyctl.plants.mujoco.callback import callbacks_suspended
from fuzzyctl.sim.mujoco.native import _NATIVE_LOCK, CompiledEngineUnavailableError


def _warning_counts(data: mujoco.MjData) -> list[int]:
    return [int(data.warning[i].number) for i in range(len(data.warning))]


def _new_warnings(before: list[int], data: mujoco.MjData) -> list[str]:
    return [
        mujoco.mjtWarning(i).name
        for i, count in enumerate(_warning_counts(data))
        if count > before[i]
    ]


class PhysicsLog(NamedTuple):
    """What MuJoCo did, one row per sample (the Trajectory's physics arrays)."""

    qpos: np.ndarray  # every joint at t_k, for videos
    contacts: np.ndarray  # data.ncon during the step from t_k
    limits: np.ndarray  # data.nl (active joint-limit constraints) during the step from t_k
    actuator_force: np.ndarray  # each controlled actuator's force during the step from t_k


def _physics_log(steps: int, nq: int, n_joints: int = 1) -> PhysicsLog:
    count = steps + 1
    return PhysicsLog(np.empty((count, nq)), np.zeros(count, np.int32),
                      np.zeros(count, np.int32), np.zeros((count, n_joints)))


# data.ncon, ne, nf, nl, nefc: consecutive ints after data.timer in mjData (mjdata.h)
_NCON, _NL, _N_COUNTS = 0, 3, 5
_layout: dict = {}


def _counts_view(data: mujoco.MjData) -> np.ndarray:
    """An int32 view of (ncon, ne, nf, nl, nefc) inside ``data``, which compiled code reads
    after every step. The layout is checked once per process on a model with known counts.

    Raises:
        CompiledEngineUnavailableError: this MuJoCo's mjData has another layout.
    """
    view = _counts_after_timer(data)
    with _NATIVE_LOCK:  # once per process, whichever thread comes first
        if "checked" not in _layout:
            _layout["checked"] = _layout_matches()
    if not _layout["checked"]:
        raise CompiledEngineUnavailableError(
            f"MuJoCo {mujoco.__version__} lays out mjData's ncon/nl differently; use "
            "engine='callback'")
    return view


_PROBE = """<mujoco><worldbody><geom type="plane" size="5 5 .1"/>
<body pos="0 0 .05"><joint type="hinge" axis="0 1 0" limited="true" range="-.1 .1"/>
<geom type="box" size=".3 .1 .1"/></body>
<body pos="1 0 .08"><freejoint/><geom type="sphere" size=".1"/></body></worldbody></mujoco>"""


def _counts_after_timer(data: mujoco.MjData) -> np.ndarray:
    timer = data.timer.duration
    address = timer.__array_interface__["data"][0] + timer.strides[0] * timer.shape[0]
    return np.ctypeslib.as_array((ctypes.c_int * _N_COUNTS).from_address(address))


def _layout_matches() -> bool:
    with callbacks_suspended():
        model = mujoco.MjModel.from_xml_string(_PROBE)
        data = mujoco.MjData(model)
        data.qpos[0] = 0.5  # past its limit, the box and the sphere on the plane
        mujoco.mj_forward(model, data)
    view = _counts_after_timer(data)
    expected = [data.ncon, data.ne, data.nf, data.nl, data.nefc]
    return view.tolist() == expected and data.ncon > 0 and data.nl == 1


@njit(**INLINE)
def _outside_kernel(qpos, low, high):
    """The first qpos address outside [low, high] (the model's bounds), else -1."""
    for i in range(low.shape[0]):
        if not (low[i] <= qpos[i] <= high[i]):
            return i
    return -1


@njit(**JIT)
def _outside(qpos, low, high):
    return _outside_kernel(qpos, low, high)


@njit(**INLINE)
def _record_kernel(k, counts, force, actuators, phys):
    phys.contacts[k] = counts[_NCON]
    phys.limits[k] = counts[_NL]
    for j in range(actuators.shape[0]):
        phys.actuator_force[k, j] = force[actuators[j]]


@njit(**JIT)
def _record(k, counts, force, actuators, phys):
    """Row k of the physics log after the step from t_k (or the last forward at t_K)."""
    _record_kernel(k, counts, force, actuators, phys)


def _outside_message(bounds: dict, qpos: np.ndarray, t: float) -> str:
    """Which joint left the model's bounds (:func:`fuzzyctl.plants.mujoco.bounds.model_bounds`)."""
    low, high = bound_arrays(bounds)
    i = int(_outside(qpos, low, high))
    joint = next((j for j in bounds["joints"] if j["qpos"] == i), {"name": f"qpos[{i}]",
                                                                   "source": ""})
    return (f"failed: outside_bounds: joint {joint['name']!r} q = {qpos[i]:.4g} left "
            f"[{low[i]:.4g}, {high[i]:.4g}] ({joint['source']}) at t = {t:.3f} s")
