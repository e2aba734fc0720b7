"""libmujoco for compiled code: ``mj_step`` and its kin as numba externals, the library
linked once per process, and the compiled engine's ``mjcb_control`` (a cfunc)."""

from __future__ import annotations

import glob
import os
import threading

import llvmlite.binding as llvm
import mujoco
import numpy as np
from numba import cfunc, types

from fuzzyctl.errors import FuzzyctlError
from fuzzyctl.sim.entry import call_entry
from fuzzyctl.sim.mujoco.stages import (
    _MAGIC,
    _UD_CTRL,
    _UD_DATA,
    _UD_DOF,
    _UD_ENTRY,
    _UD_ENTRY_VALUE,
    _UD_HEADER,
    _UD_MAGIC,
    stage_command_kernel,
)

_MJ_STATE_TIME = 1 << 0  # mjtState bits (mjtype.h); checked against the bindings
_MJ_STATE_QVEL = 1 << 2
_MJ_STATE_CTRL = 1 << 6
_MJ_STATE_USERDATA = 1 << 12
_mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))
_mj_forward = types.ExternalFunction("mj_forward", types.void(types.intp, types.intp))
_mj_state_size = types.ExternalFunction("mj_stateSize", types.intc(types.intp, types.intc))
_mj_get_state = types.ExternalFunction(
    "mj_getState", types.void(types.intp, types.intp, types.intp, types.intc))
_mj_set_state = types.ExternalFunction(
    "mj_setState", types.void(types.intp, types.intp, types.intp, types.intc))
_native: dict = {}
_NATIVE_LOCK = threading.RLock()


class CompiledEngineUnavailableError(FuzzyctlError, RuntimeError):
    """The compiled engine cannot run here (no libmujoco beside the mujoco package, or a
    MuJoCo whose mjtState bits changed); use ``engine="callback"``."""


def _mujoco_library() -> str:
    folder = os.path.dirname(mujoco.__file__)
    exact = os.path.join(folder, f"libmujoco.so.{mujoco.__version__}")
    found = [exact] if os.path.exists(exact) else sorted(
        glob.glob(os.path.join(folder, "libmujoco*.so*"))
        + glob.glob(os.path.join(folder, "libmujoco*.dylib")))
    if not found:
        raise CompiledEngineUnavailableError(
            f"no libmujoco shared library in {folder}; the compiled engine links mj_step "
            "from it: use engine='callback'")
    return found[0]


def _ensure_native() -> dict:
    """Link libmujoco for the compiled code (once per process, whichever thread comes
    first); the compiled callback."""
    with _NATIVE_LOCK:
        return _native or _link_native()


def _link_native() -> dict:
    if not _native:
        for name, bit in (("mjSTATE_TIME", _MJ_STATE_TIME), ("mjSTATE_QVEL", _MJ_STATE_QVEL),
                          ("mjSTATE_CTRL", _MJ_STATE_CTRL),
                          ("mjSTATE_USERDATA", _MJ_STATE_USERDATA)):
            if int(getattr(mujoco.mjtState, name)) != bit:
                raise CompiledEngineUnavailableError(
                    f"MuJoCo {mujoco.__version__} changed {name}; use engine='callback'")
        llvm.load_library_permanently(_mujoco_library())
        _native["callback"] = cfunc(types.void(types.intp, types.intp), cache=True,
                                    nogil=True)(_staged_callback)
    return _native


def _staged_callback(m, d):
    """mjcb_control of the compiled engine when the command changes inside a step
    (:func:`fuzzyctl.sim.mujoco.stages.stage_mode`): :func:`stage_command_kernel` at each
    call, as the callback engine runs it. The step's context is in the run's own
    ``data.userdata``; calls for any other MjData are ignored."""
    size = _mj_state_size(m, _MJ_STATE_USERDATA)
    if size < _UD_HEADER:
        return
    nv = _mj_state_size(m, _MJ_STATE_QVEL)
    nu = _mj_state_size(m, _MJ_STATE_CTRL)
    buf = np.empty(1 + nv + nu + size)
    _mj_get_state(m, d, buf.ctypes.data,
                  _MJ_STATE_TIME | _MJ_STATE_QVEL | _MJ_STATE_CTRL | _MJ_STATE_USERDATA)
    ud = buf[1 + nv + nu:]
    if ud[size - _UD_MAGIC] != _MAGIC or ud.view(np.int64)[size - _UD_DATA] != d:
        return  # another model or data: not ours
    entry = ud.view(np.int64)[size - _UD_ENTRY]
    if entry != 0:  # law_at = "stages": the loop's _law_stage, on the run's own arrays
        call_entry(entry, ud.view(np.int64)[size - _UD_ENTRY_VALUE], buf[0])
        return
    command = stage_command_kernel(ud, buf[0], buf[1 + int(ud[size - _UD_DOF])])
    if np.isfinite(command):
        buf[1 + nv + int(ud[size - _UD_CTRL])] = command
    _mj_set_state(m, d, buf[1 + nv:].ctypes.data, _MJ_STATE_CTRL | _MJ_STATE_USERDATA)

