"""The closed loop compiled with numba: the AFBC law, its fuzzy basis and a MuJoCo rollout
that runs without Python per physics step.

:func:`fast_rollout_mujoco` is :func:`fuzzyctl.sim.mujoco.rollout_mujoco` for the paper's
controller, with every step (read the state, add the noise, reference, law, Euler step of
the adaptive state, motor step, write ``ctrl``, ``mj_step``, record, check) in one compiled
loop that calls MuJoCo's C ``mj_step`` directly. It follows the reference path operation for
operation, so the two trajectories are equal bit for bit (tests/test_fast.py checks x, u, z
and the adaptive state with ``assert_array_equal`` on Ex. 1 and Ex. 3, noise on). What that
takes:

* the same floating-point operations in the same order as the jet-based law of
  :class:`~fuzzyctl.laws.afbc.AdaptiveFuzzyBackstepping` (order 0: multiplications by
  1 / w and by 1 / sum, not divisions; the per-input max-shift of :meth:`FuzzyBasis.jet`),
  and NumPy's pairwise summation for every ``sum``;
* NumPy's own loops for ``exp``, ``tanh`` and ``sin``, called through
  ``ufunc._get_strided_loop`` (NumPy's SIMD ``exp`` and ``tanh`` differ from libm's in the
  last bit for a few per cent of arguments on AVX-512 machines), and libm's ``pow`` where
  NumPy scalars call it (``z ** 2``);
* the noise samples drawn in Python, with the same generator calls as the reference, and
  handed to the loop as an array.

The law only needs no derivatives when every phi_i is free of |d alpha_{i-1}/d x_l| varphi_l
terms, i.e. ``law.derivative_order == 0`` (the paper presets): each step's own bound
varphi_i = constant + gain |x_s| is fine, a nonzero bound on a step that a later fuzzy step
differentiates is not, and is refused with a :class:`ConfigError` pointing to the reference
path.

Input disturbance without a motor (Ex. 1's 0.01 sin 5t on the cart force): the reference
re-applies u + D(t) at every RK4 stage time from ``mjcb_control``. Here a numba ``cfunc``
does the same: it is installed through :func:`fuzzyctl.sim.callback.control_callback` for the
run and finds its state (held u, step time, disturbance) in the run's own ``data.userdata``
(a copy of the model is compiled with that many extra ``nuserdata``; the engine never
touches userdata). It reads time and userdata and writes ``ctrl`` through MuJoCo's public
``mj_getState`` / ``mj_setState``, and ignores calls for any MjData that does not carry its
tag; unlike the reference it cannot hand those calls to a Python callback installed before.
With a motor (or no disturbance) the command is constant over the step and no callback is
installed at all.

MuJoCo's C functions are linked by name (``llvmlite`` loads the ``libmujoco`` the Python
bindings use) and NumPy's loops are passed as addresses at run time, so every compiled
function is cached on disk (``cache=True``, numba's ``__pycache__`` beside this file or
``NUMBA_CACHE_DIR``): the first use on a machine compiles for ~12 s, later processes load
the cache in ~0.5 s (:func:`compile_all` does either up front; benchmarks/README.md).

Everything the compiled loop needs from the outside is checked or looked up at run time
(``mjtState`` bits, the libmujoco beside the bindings, NumPy's loops), and what it cannot
find raises :class:`FastPathUnavailableError` naming the reference path to use instead.
"""

from __future__ import annotations

import ctypes
import glob
import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np

try:
    import llvmlite.binding as _llvm
    from llvmlite import ir as _ir
    from numba import cfunc, njit, types
    from numba.core import cgutils as _cgutils
    from numba.extending import intrinsic
except ImportError as _error:  # pragma: no cover - depends on the environment
    raise ImportError(
        "fuzzyctl.fast needs numba (pip install numba==0.68.1); the reference paths "
        "(fuzzyctl.sim.analytic, fuzzyctl.sim.mujoco) work without it"
    ) from _error

from fuzzyctl.laws.afbc import AdaptiveFuzzyBackstepping
from fuzzyctl.sim.callback import control_callback
from fuzzyctl.laws.protocol import LawOutput, LawWrapper
from fuzzyctl.errors import ConfigError, DivergenceError, FuzzyctlError
from fuzzyctl.experiment import ExperimentConfig
from fuzzyctl.core.fuzzy import FuzzyBasis, GaussianMemberships
from fuzzyctl.models import load_spec
from fuzzyctl.mujoco_plant import INTEGRATORS, MujocoPlant, configured_model
from fuzzyctl.sim.mujoco import CallbackNotCalledError, plan_rollout, rollout_meta
from fuzzyctl.core.reference import SineSum
from fuzzyctl.trajectory import Trajectory
from fuzzyctl.variants import apply_overrides, compile_spec

__all__ = [
    "CompiledAFBC",
    "CompiledBasis",
    "FastPathUnavailableError",
    "compile_all",
    "fast_basis",
    "fast_model",
    "fast_rollout_mujoco",
]


class FastPathUnavailableError(FuzzyctlError, RuntimeError):
    """The compiled path cannot run in this environment (no libmujoco found beside the
    mujoco package, or a NumPy without ``ufunc._get_strided_loop``); use the reference path
    :func:`fuzzyctl.sim.mujoco.rollout_mujoco`."""


# ------------------------------------------------------------------ native entry points

_MJ_STATE_TIME = 1 << 0  # mjtState bits (mjtype.h); checked against the bindings below
_MJ_STATE_CTRL = 1 << 6
_MJ_STATE_USERDATA = 1 << 12

_mj_step = types.ExternalFunction("mj_step", types.void(types.intp, types.intp))
_mj_state_size = types.ExternalFunction("mj_stateSize", types.intc(types.intp, types.intc))
_mj_get_state = types.ExternalFunction(
    "mj_getState", types.void(types.intp, types.intp, types.intp, types.intc))
_mj_set_state = types.ExternalFunction(
    "mj_setState", types.void(types.intp, types.intp, types.intp, types.intc))

_EXP, _TANH, _SIN = 0, 1, 2  # rows of the loop table
_native: dict = {}


def _mujoco_library() -> str:
    folder = os.path.dirname(mujoco.__file__)
    exact = os.path.join(folder, f"libmujoco.so.{mujoco.__version__}")
    found = [exact] if os.path.exists(exact) else sorted(
        glob.glob(os.path.join(folder, "libmujoco*.so*"))
        + glob.glob(os.path.join(folder, "libmujoco*.dylib")))
    if not found:
        raise FastPathUnavailableError(
            f"no libmujoco shared library in {folder}; the compiled path links mj_step from "
            "it: use fuzzyctl.sim.mujoco.rollout_mujoco instead")
    return found[0]


def _ufunc_loop(ufunc: np.ufunc, keep: list) -> tuple[int, int, int]:
    """(strided loop, context, auxdata) addresses of NumPy's float64 loop of ``ufunc``."""
    try:
        _, info = ufunc._resolve_dtypes_and_context((np.dtype("f8"), np.dtype("f8")))
        ufunc._get_strided_loop(info)
    except AttributeError as error:
        raise FastPathUnavailableError(
            f"NumPy {np.__version__} has no ufunc._get_strided_loop; use the reference path"
        ) from error
    keep.append(info)  # the capsule owns the loop's auxdata: keep it alive
    get = ctypes.pythonapi.PyCapsule_GetPointer
    get.restype, get.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    pointer = get(info, b"numpy_1.24_ufunc_call_info")
    loop, context, auxdata = (ctypes.c_void_p * 3).from_address(pointer)
    return int(loop), int(context or 0), int(auxdata or 0)


def _ensure_native() -> np.ndarray:
    """Link libmujoco for the compiled code (once per process); NumPy's loop table."""
    if not _native:
        for name, bit in (("mjSTATE_TIME", _MJ_STATE_TIME), ("mjSTATE_CTRL", _MJ_STATE_CTRL),
                          ("mjSTATE_USERDATA", _MJ_STATE_USERDATA)):
            if int(getattr(mujoco.mjtState, name)) != bit:
                raise FastPathUnavailableError(f"MuJoCo {mujoco.__version__} changed {name}")
        _llvm.load_library_permanently(_mujoco_library())
        keep: list = []
        loops = np.array([_ufunc_loop(f, keep) for f in (np.exp, np.tanh, np.sin)],
                         dtype=np.int64)
        callback = cfunc(types.void(types.intp, types.intp), cache=True, nogil=True)(
            _control_callback)
        _native.update(loops=loops, keep=keep, callback=callback)
    return _native["loops"]


@intrinsic
def _unary_loop(typingctx, loop, x, out):
    """Run NumPy's strided loop ``loop`` (a row of the loop table) over x -> out."""
    sig = types.int32(loop, x, out)

    def codegen(context, builder, signature, args):
        i64, i8p = _ir.IntType(64), _ir.IntType(8).as_pointer()
        table, xa, oa = (context.make_array(t)(context, builder, a)
                         for t, a in zip(signature.args, args, strict=True))
        fn, ctx, aux = (builder.load(builder.gep(table.data, [_ir.Constant(i64, k)]))
                        for k in range(3))
        # cgutils.alloca_once: in the entry block, or every call in a loop grows the stack
        data = _cgutils.alloca_once(builder, i8p, size=2)
        builder.store(builder.bitcast(xa.data, i8p), builder.gep(data, [_ir.Constant(i64, 0)]))
        builder.store(builder.bitcast(oa.data, i8p), builder.gep(data, [_ir.Constant(i64, 1)]))
        dims = _cgutils.alloca_once(builder, i64)
        builder.store(builder.extract_value(xa.shape, 0), dims)
        strides = _cgutils.alloca_once(builder, i64, size=2)
        builder.store(builder.extract_value(xa.strides, 0),
                      builder.gep(strides, [_ir.Constant(i64, 0)]))
        builder.store(builder.extract_value(oa.strides, 0),
                      builder.gep(strides, [_ir.Constant(i64, 1)]))
        fnty = _ir.FunctionType(_ir.IntType(32),
                                [i8p, i8p.as_pointer(), i64.as_pointer(), i64.as_pointer(), i8p])
        return builder.call(builder.inttoptr(fn, fnty.as_pointer()),
                            [builder.inttoptr(ctx, i8p), data, dims, strides,
                             builder.inttoptr(aux, i8p)])

    return sig, codegen


# ------------------------------------------------------------------ compiled kernels

@njit(cache=True, nogil=True)
def _pairwise_block(a, lo, n):
    """NumPy's pairwise sum of a[lo:lo + n] for n <= 128 (umath loops_utils: a plain loop
    below 8 terms, else 8 accumulators)."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise(a, lo, n):
    """NumPy's pairwise sum of a[lo:lo + n]: above 128 terms it sums two halves (the first
    a multiple of 8 long) and adds them. The recursion is unrolled on an explicit stack
    (numba cannot cache recursive functions)."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    starts, counts = np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64)
    phases, values = np.zeros(64, dtype=np.int64), np.empty(64)
    starts[0], counts[0], depth, filled = lo, n, 1, 0
    while depth > 0:
        top = depth - 1
        count = counts[top]
        if count <= 128:
            values[filled] = _pairwise_block(a, starts[top], count)
            filled += 1
            depth -= 1
            continue
        half = count // 2
        half -= half % 8
        if phases[top] == 0:  # the first half
            phases[top] = 1
            starts[depth], counts[depth], phases[depth] = starts[top], half, 0
            depth += 1
        elif phases[top] == 1:  # the second half
            phases[top] = 2
            starts[depth], counts[depth] = starts[top] + half, count - half
            phases[depth] = 0
            depth += 1
        else:  # both done: first + second
            filled -= 1
            values[filled - 1] = values[filled - 1] + values[filled]
            depth -= 1
    return values[0]


@njit(cache=True, nogil=True)
def _np_sum(a, n):
    """``np.sum(a[:n])``: the reduction starts from the identity 0.0."""
    return 0.0 + _pairwise(a, 0, n)


@njit(cache=True, nogil=True)
def _sine_sum(t, amp, freq, phase, offset, shift, sin_loop, arg, out):
    """offset + sum_k amp_k sin(freq_k t + phase_k + shift), as SineSum.__call__ (shift 0)
    and SineSum.derivatives (shift 0.0 for y_m, pi/2 with amp * freq for y_m')."""
    count = amp.shape[0]
    for k in range(count):
        arg[k] = freq[k] * t + phase[k] + shift
    _unary_loop(sin_loop, arg[:count], out[:count])
    for k in range(count):
        out[k] = amp[k] * out[k]
    return offset + _np_sum(out, count)


# Columns of the law's parameter tables (one row per backstepping step).
_K, _COUPLING, _DEN_U, _DEN_R, _INV_LAM, _RATE_PSI, _RATE_THETA = 0, 1, 2, 3, 4, 5, 6
_SIG_PSI, _SIG_THETA, _PSI_NOM, _THETA_NOM, _B_CONST, _B_GAIN, _SQUARE = 7, 8, 9, 10, 11, 12, 13
_N_FLOAT = 14
_FUZZY, _B_STATE, _RULE_OFF, _N_RULES = 0, 1, 2, 3
_N_INT = 4


@njit(cache=True, nogil=True)
def _basis(i, x, mem_off, mem_cnt, centres, inv_widths, rules, rule_off, n_rules, loops,
           lm, grades, weight, xi):
    """xi of step i at x, as FuzzyBasis.jet at jet order 0; returns nothing, fills xi."""
    for j in range(i + 1):
        off, cnt = mem_off[i, j], mem_cnt[i, j]
        for c in range(cnt):
            u = (x[j] - centres[off + c]) * inv_widths[off + c]
            lm[c] = u * u * -0.5
        top = lm[0]
        for c in range(1, cnt):
            top = max(top, lm[c])
        for c in range(cnt):
            lm[c] = lm[c] - top
        _unary_loop(loops[_EXP], lm[:cnt], grades[j, :cnt])
    width = i + 1
    for rule in range(n_rules):
        base = rule_off + rule * width
        w = grades[0, rules[base]]
        for j in range(1, width):
            w = w * grades[j, rules[base + j]]
        weight[rule] = w
    inv = 1.0 / _np_sum(weight, n_rules)
    for rule in range(n_rules):
        xi[rule] = weight[rule] * inv


@njit(cache=True, nogil=True)
def _law(x, adaptive, ref0, ref1, feedforward, fp, ip, mem_off, mem_cnt, centres, inv_widths,
         rules, loops, lm, grades, weight, xi, tmp, rate, z):
    """u = alpha_n of the AFBC law at jet order 0; fills rate (2n) and z (n)."""
    n = x.shape[0]
    alpha = 0.0
    for i in range(n):
        zi = x[0] - ref0 if i == 0 else x[i] - alpha
        a = zi * -fp[i, _K]
        if i > 0:
            a = a - z[i - 1] * fp[i, _COUPLING]
        elif feedforward:
            a = a + ref1
        rate[2 * i] = 0.0
        rate[2 * i + 1] = 0.0
        if ip[i, _FUZZY]:
            psi, theta = adaptive[2 * i], adaptive[2 * i + 1]
            n_rules = ip[i, _N_RULES]
            _basis(i, x, mem_off, mem_cnt, centres, inv_widths, rules, ip[i, _RULE_OFF],
                   n_rules, loops, lm, grades, weight, xi)
            for rule in range(n_rules):
                weight[rule] = xi[rule] * xi[rule]
            sq = _np_sum(weight, n_rules)
            varphi = fp[i, _B_CONST]
            if fp[i, _B_GAIN] != 0.0:
                varphi = abs(x[ip[i, _B_STATE]]) * fp[i, _B_GAIN] + fp[i, _B_CONST]
            phi = math.sqrt(sq) + 1.0 + varphi
            s = phi * theta
            tmp[0] = s * zi * fp[i, _INV_LAM]
            _unary_loop(loops[_TANH], tmp[:1], tmp[1:2])
            a = a - sq * zi * (psi / fp[i, _DEN_U]) - s * (tmp[1] + 0.0)
            square = zi ** fp[i, _SQUARE]  # libm pow(z, 2.0), as NumPy's scalar z ** 2
            rate[2 * i] = fp[i, _RATE_PSI] * (
                sq * square / fp[i, _DEN_R] - fp[i, _SIG_PSI] * (psi - fp[i, _PSI_NOM]))
            rate[2 * i + 1] = fp[i, _RATE_THETA] * (
                phi * abs(zi) - fp[i, _SIG_THETA] * (theta - fp[i, _THETA_NOM]))
        z[i] = zi
        alpha = a
    return alpha


@njit(cache=True, nogil=True)
def _law_batch(x, adaptive, ref, feedforward, fp, ip, mem_off, mem_cnt, centres, inv_widths,
               rules, loops, lm, grades, weight, xi, tmp, u, rate, z):
    """The law at a batch of (x, adaptive, ref) rows."""
    for b in range(x.shape[0]):
        u[b] = _law(x[b], adaptive[b], ref[b, 0], ref[b, 1], feedforward, fp, ip, mem_off,
                    mem_cnt, centres, inv_widths, rules, loops, lm, grades, weight, xi, tmp,
                    rate[b], z[b])


@njit(cache=True, nogil=True)
def _basis_batch(x, mem_off, mem_cnt, centres, inv_widths, rules, n_rules, loops, lm, grades,
                 weight, out):
    i = x.shape[1] - 1
    for b in range(x.shape[0]):
        _basis(i, x[b], mem_off, mem_cnt, centres, inv_widths, rules, 0, n_rules, loops, lm,
               grades, weight, out[b])


# userdata slots of the control callback, counted from the END of data.userdata
_UD_MAGIC, _UD_DATA, _UD_ARMED, _UD_APPLIED, _UD_U, _UD_STEP_T, _UD_STEP_TIME = 1, 2, 3, 4, 5, 6, 7
_UD_CTRL, _UD_TERMS, _UD_OFFSET, _UD_CALLS, _UD_SIN = 8, 9, 10, 11, 14  # _UD_SIN: 3 slots
_UD_HEADER = 14
_MAGIC = 6.02214076e23 * 1.380649e-23  # an unlikely userdata value


def _control_callback(m, d):
    """mjcb_control for the compiled rollout: re-applies u + D(t) at every call's time.

    One ``mj_getState`` reads (time, ctrl, userdata) and one ``mj_setState`` writes (ctrl,
    userdata) back: MuJoCo lays the components out in the order of their mjtState bits.
    Compiled by :func:`_ensure_native` (a cfunc compiles when it is made, and its MuJoCo
    symbols must be linked first)."""
    size = _mj_state_size(m, _MJ_STATE_USERDATA)
    if size < _UD_HEADER:
        return
    nu = _mj_state_size(m, _MJ_STATE_CTRL)
    terms = (size - _UD_HEADER) // 3
    buf = np.empty(1 + nu + size + 2 * terms + 2)
    _mj_get_state(m, d, buf.ctypes.data, _MJ_STATE_TIME | _MJ_STATE_CTRL | _MJ_STATE_USERDATA)
    bits = buf.view(np.int64)
    end = 1 + nu + size  # userdata is buf[1 + nu:end]; slot s from its end is buf[end - s]
    if buf[end - _UD_MAGIC] != _MAGIC or bits[end - _UD_DATA] != d:
        return  # another model or data: not ours
    now = buf[0]
    if buf[end - _UD_ARMED] != 0.0:  # the first call of the step, at its start state
        buf[end - _UD_ARMED] = 0.0
        buf[end - _UD_STEP_TIME] = now
    buf[end - _UD_CALLS] += 1.0
    if buf[end - _UD_APPLIED] != 0.0:
        count = int(buf[end - _UD_TERMS])
        lo = end - _UD_HEADER - 3 * count
        t = buf[end - _UD_STEP_T] + (now - buf[end - _UD_STEP_TIME])
        dist = _sine_sum(t, buf[lo:lo + count], buf[lo + count:lo + 2 * count],
                         buf[lo + 2 * count:lo + 3 * count], buf[end - _UD_OFFSET], 0.0,
                         bits[end - _UD_SIN:end - _UD_SIN + 3], buf[end:end + count + 1],
                         buf[end + count + 1:end + 2 * count + 2])
        buf[1 + int(buf[end - _UD_CTRL])] = buf[end - _UD_U] + dist
    _mj_set_state(m, d, buf[1:].ctypes.data, _MJ_STATE_CTRL | _MJ_STATE_USERDATA)


# Loop status codes.
_OK, _BAD_CONTROL, _WARNED, _BAD_STATE, _BAD_ADAPTIVE, _NOT_CALLED = 0, 1, 2, 3, 4, 5


@njit(cache=True, nogil=True)
def _rollout(mptr, dptr, qpos, qvel, ctrl, userdata, warnings, jq, jv, ic,
             motor, torque0, steps, m_sub, noise_steps, noise, h, control_bound, bound,
             ref_a, ref_w, ref_p, ref_offset, ref_wa, feedforward,
             dist_a, dist_w, dist_p, dist_offset, callback,
             fp, ip, mem_off, mem_cnt, centres, inv_widths, rules, adaptive0, loops,
             t_log, x_log, y_log, ym_log, u_log, z_log, a_log):
    """The closed loop of rollout_mujoco, step for step. Returns (status, k, torque_next):
    k is the step that failed (status != _OK) and the samples 0..k are recorded."""
    n = x_log.shape[1]
    width = max(ref_a.shape[0], dist_a.shape[0], 1)
    arg, out = np.empty(width), np.empty(width)
    size = 1
    for i in range(n):
        for j in range(i + 1):
            size = max(size, mem_cnt[i, j])
    lm, grades = np.empty(size), np.empty((n, size))
    top = max(1, np.max(ip[:, _N_RULES]))
    weight, xi, tmp = np.empty(top), np.empty(top), np.empty(2)
    adaptive, adaptive_next = adaptive0.copy(), adaptive0.copy()
    rate, z, x, seen = np.zeros(2 * n), np.full(n, np.nan), np.empty(n), np.empty(n)
    warned = warnings.copy()
    u = np.nan
    mh = m_sub * h
    has_motor = motor.shape[0] > 0
    torque = torque_next = torque0
    value = 0.0
    end = userdata.shape[0]
    for k in range(steps + 1):
        t = k * h
        torque = torque_next
        if k % noise_steps == 0:
            value = noise[k // noise_steps]
        x[0], x[1] = qpos[jq], qvel[jv]
        if has_motor:
            x[2] = torque
        for i in range(n):
            seen[i] = x[i]
        seen[0] += value
        ref0 = _sine_sum(t, ref_a, ref_w, ref_p, 0.0, 0.0, loops[_SIN], arg, out) + ref_offset
        if k % m_sub == 0:
            adaptive[:] = adaptive_next
            ref1 = 0.0
            if feedforward:
                ref1 = _sine_sum(t, ref_wa, ref_w, ref_p, 0.0, np.pi / 2, loops[_SIN], arg,
                                 out)
            u = _law(seen, adaptive, ref0, ref1, feedforward, fp, ip, mem_off, mem_cnt,
                     centres, inv_widths, rules, loops, lm, grades, weight, xi, tmp, rate, z)
            for p in range(2 * n):
                adaptive_next[p] = adaptive[p] + mh * rate[p]
        t_log[k], y_log[k], ym_log[k], u_log[k] = t, seen[0], ref0, u
        x_log[k, :], z_log[k, :], a_log[k, :] = x, z, adaptive
        if not (np.isfinite(u) and abs(u) <= control_bound):
            return _BAD_CONTROL, k, torque_next
        if k == steps:
            break
        if has_motor:
            voltage = u + _sine_sum(t, dist_a, dist_w, dist_p, dist_offset, 0.0, loops[_SIN],
                                    arg, out)
            target = (voltage - motor[0] * qvel[jv]) / motor[1]
            torque_next = torque + (target - torque) * motor[2]
            ctrl[ic] = torque_next
        elif callback:
            userdata[end - _UD_U] = u
            userdata[end - _UD_STEP_T] = t
            userdata[end - _UD_APPLIED] = 1.0
            userdata[end - _UD_ARMED] = 1.0
        else:
            ctrl[ic] = u + _sine_sum(t, dist_a, dist_w, dist_p, dist_offset, 0.0, loops[_SIN],
                                     arg, out)
        _mj_step(mptr, dptr)
        if callback and userdata[end - _UD_ARMED] != 0.0:
            return _NOT_CALLED, k, torque_next
        for w in range(warnings.shape[0]):
            if warnings[w] > warned[w]:
                return _WARNED, k, torque_next
        ok = np.isfinite(qpos[jq]) and abs(qpos[jq]) <= bound[0]
        ok = ok and np.isfinite(qvel[jv]) and abs(qvel[jv]) <= bound[1]
        if has_motor:
            ok = ok and np.isfinite(torque_next) and abs(torque_next) <= bound[2]
        if not ok:
            return _BAD_STATE, k, torque_next
        for p in range(2 * n):
            if not np.isfinite(adaptive_next[p]):
                return _BAD_ADAPTIVE, k, torque_next
    return _OK, steps, torque_next


# ------------------------------------------------------------------ the law, packed


def _phases(signal: SineSum) -> np.ndarray:
    return (np.asarray(signal.phases, dtype=float) if signal.phases
            else np.zeros(len(signal.amplitudes)))


def supports(law) -> bool:
    """Can the compiled path run ``law``? (an AFBC law whose phi_i need no derivatives)"""
    return isinstance(law, AdaptiveFuzzyBackstepping) and law.derivative_order == 0


def _refuse_jets(law: AdaptiveFuzzyBackstepping) -> None:
    for i in range(1, law.order):
        if not law._uses_derivatives(i):
            continue
        nonzero = [l + 1 for l in range(i)
                   if law.steps[l].bound.constant != 0 or law.steps[l].bound.gain != 0]
        raise ConfigError(
            f"the compiled AFBC law needs no derivatives (law.derivative_order == 0), but "
            f"phi_{i + 1} contains |d alpha_{i}/d x_l| varphi_l terms because the disturbance "
            f"bound of step(s) {nonzero} is nonzero: use the reference path "
            "(fuzzyctl.sim.mujoco.rollout_mujoco or fuzzyctl.sim.analytic.simulate with "
            "AdaptiveFuzzyBackstepping), or set those bounds to zero")


@dataclass(frozen=True, eq=False)
class _Packed:
    fp: np.ndarray
    ip: np.ndarray
    mem_off: np.ndarray
    mem_cnt: np.ndarray
    centres: np.ndarray
    inv_widths: np.ndarray
    rules: np.ndarray
    feedforward: bool

    def work(self) -> tuple[np.ndarray, ...]:
        size = max(1, int(self.mem_cnt.max()))
        top = max(1, int(self.ip[:, _N_RULES].max()))
        n = self.fp.shape[0]
        return np.empty(size), np.empty((n, size)), np.empty(top), np.empty(top), np.empty(2)

    def kernel_args(self) -> tuple:
        return (self.fp, self.ip, self.mem_off, self.mem_cnt, self.centres, self.inv_widths,
                self.rules)


def _pack(law: AdaptiveFuzzyBackstepping) -> _Packed:
    if not isinstance(law, AdaptiveFuzzyBackstepping):
        raise ConfigError(
            f"the compiled path runs the AFBC law (AdaptiveFuzzyBackstepping) only, got "
            f"{type(law).__name__}: use fuzzyctl.sim.mujoco.rollout_mujoco for it")
    _refuse_jets(law)
    n = law.order
    fp = np.zeros((n, _N_FLOAT))
    ip = np.zeros((n, _N_INT), dtype=np.int64)
    mem_off = np.zeros((n, n), dtype=np.int64)
    mem_cnt = np.zeros((n, n), dtype=np.int64)
    centres: list[float] = []
    inv_widths: list[float] = []
    rules: list[np.ndarray] = []
    offset = 0
    for i, step in enumerate(law.steps):
        # the reference's own expressions (Python floats), so the constants are identical
        fp[i, _K], fp[i, _COUPLING] = step.k, step.coupling
        fp[i, _DEN_U] = 4.0 * step.gamma**law.gamma_power
        fp[i, _DEN_R] = 4.0 * step.gamma**2
        fp[i, _INV_LAM] = 1.0 / step.lam
        fp[i, _RATE_PSI], fp[i, _RATE_THETA] = step.rate_psi, step.rate_theta
        fp[i, _SIG_PSI], fp[i, _SIG_THETA] = step.sigma_psi, step.sigma_theta
        fp[i, _PSI_NOM], fp[i, _THETA_NOM] = step.psi_nominal, step.theta_nominal
        fp[i, _B_CONST], fp[i, _B_GAIN] = step.bound.constant, step.bound.gain
        fp[i, _SQUARE] = 2.0
        basis = law.bases[i]
        if basis is None:
            continue
        index = i if step.bound.state is None else step.bound.state
        if step.bound.gain != 0.0 and not 0 <= index < n:
            raise ConfigError(f"disturbance bound state index {index} outside 0..{n - 1}")
        ip[i, _FUZZY], ip[i, _B_STATE] = 1, index
        ip[i, _RULE_OFF], ip[i, _N_RULES] = offset, basis.n_rules
        for j, memberships in enumerate(basis.inputs):
            mem_off[i, j], mem_cnt[i, j] = len(centres), len(memberships.centres)
            centres.extend(memberships.centres)
            inv_widths.extend(1.0 / np.asarray(memberships.widths))  # as FuzzyBasis.jet
        rules.append(basis.rule_index.reshape(-1))
        offset += basis.rule_index.size
    return _Packed(
        fp, ip, mem_off, mem_cnt, np.array(centres, dtype=float),
        np.array(inv_widths, dtype=float),
        np.concatenate(rules).astype(np.int64) if rules else np.zeros(1, dtype=np.int64),
        bool(law.feedforward))


class CompiledAFBC(LawWrapper):
    """The AFBC law compiled: the same :class:`~fuzzyctl.laws.protocol.ControlLaw` as ``law``, bit
    for bit, for laws with ``derivative_order == 0``.

    Usable wherever a law is (e.g. :func:`fuzzyctl.sim.analytic.simulate`); :meth:`batch`
    evaluates many states in one compiled call.

    Raises:
        ConfigError: ``law`` is not an AdaptiveFuzzyBackstepping, or needs jets.
    """

    def __init__(self, law: AdaptiveFuzzyBackstepping):
        self._packed = _pack(law)
        self.law = law
        self._loops = _ensure_native()
        self._work = self._packed.work()

    def batch(self, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray):
        """u (B,), adaptive rates (B, 2n) and z (B, n) at rows of x (B, n), adaptive (B, 2n)
        and ref (B, >= 2) = [y_m, y_m', ...]."""
        n = self.order
        x = np.ascontiguousarray(x, dtype=float)
        adaptive = np.ascontiguousarray(adaptive, dtype=float)
        ref = np.ascontiguousarray(ref, dtype=float)
        if x.ndim != 2 or x.shape[1] != n:
            raise ValueError(f"x must have shape (B, {n}), got {x.shape}")
        if adaptive.shape != (x.shape[0], 2 * n):
            raise ValueError(f"adaptive must have shape ({x.shape[0]}, {2 * n}), got "
                             f"{adaptive.shape}")
        if ref.ndim != 2 or ref.shape[0] != x.shape[0] or ref.shape[1] < 2:
            raise ValueError(f"ref must have shape ({x.shape[0]}, >= 2), got {ref.shape}")
        b = x.shape[0]
        u, rate, z = np.empty(b), np.empty((b, 2 * n)), np.empty((b, n))
        p = self._packed
        _law_batch(x, adaptive, ref, p.feedforward, *p.kernel_args(), self._loops,
                   *self._work, u, rate, z)
        return u, rate, z

    def __call__(self, t: float, x: np.ndarray, adaptive: np.ndarray,
                 ref: np.ndarray) -> LawOutput:
        x, adaptive, ref = self.law._check(x, adaptive, ref)
        u, rate, z = self.batch(x[None], adaptive[None], ref[None, :2])
        return LawOutput(float(u[0]), rate[0], z[0])


class CompiledBasis:
    """A :class:`FuzzyBasis` compiled: ``CompiledBasis(basis)(x)`` is xi(x) for states x
    of shape (..., n_inputs), packed once at construction.

    The same operations as :meth:`FuzzyBasis.jet` at order 0 (what the law evaluates), so
    it equals ``basis.jet`` bit for bit, and ``basis(x)`` to ~1e-16 on the memberships'
    range (the two log-space formulas round differently; far outside the range they
    differ by about |log w| * eps, as ``basis.jet`` and ``basis(x)`` do).
    """

    def __init__(self, basis: FuzzyBasis | tuple[GaussianMemberships, ...]):
        self.basis = basis if isinstance(basis, FuzzyBasis) else FuzzyBasis(basis)
        counts = [len(m.centres) for m in self.basis.inputs]
        n = self.basis.n_inputs
        mem_off = np.zeros((n, n), dtype=np.int64)
        mem_cnt = np.zeros((n, n), dtype=np.int64)
        mem_off[n - 1], mem_cnt[n - 1] = np.cumsum([0] + counts[:-1]), counts
        top = max(counts)
        self._args = (
            mem_off, mem_cnt,
            np.concatenate([np.asarray(m.centres, dtype=float) for m in self.basis.inputs]),
            np.concatenate([1.0 / np.asarray(m.widths) for m in self.basis.inputs]),
            self.basis.rule_index.reshape(-1).astype(np.int64), self.basis.n_rules,
            _ensure_native(), np.empty(top), np.empty((n, top)), np.empty(self.basis.n_rules))

    @property
    def n_rules(self) -> int:
        return self.basis.n_rules

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(self.basis._check(x), dtype=float)
        flat = x.reshape(-1, self.basis.n_inputs)
        out = np.empty((flat.shape[0], self.basis.n_rules))
        _basis_batch(flat, *self._args, out)
        return out.reshape(x.shape[:-1] + (self.basis.n_rules,))


def fast_basis(basis: FuzzyBasis | tuple[GaussianMemberships, ...], x: np.ndarray) -> np.ndarray:
    """``CompiledBasis(basis)(x)``: xi at states x (..., n_inputs), compiled (pack the
    basis once with :class:`CompiledBasis` to call it often)."""
    return CompiledBasis(basis)(x)


# ------------------------------------------------------------------ the rollout


def _needs_callback(config: ExperimentConfig) -> bool:
    """An input disturbance without a motor: u + D(t) changes over the RK4 stages."""
    return config.mujoco.motor is None and len(config.mujoco.input_disturbance.amplitudes) > 0


def _userdata_needed(config: ExperimentConfig) -> int:
    return _UD_HEADER + 3 * len(config.mujoco.input_disturbance.amplitudes)


def fast_model(config: ExperimentConfig) -> mujoco.MjModel:
    """The experiment's MjModel as :func:`fast_rollout_mujoco` needs it, with the config's
    step and integrator: compile it once here and pass it as ``model=`` to many rollouts
    (compiling costs ~30 ms, copying ~4 ms; a rollout given this model uses it as it is).

    With an input disturbance and no motor, the model gets room for the control callback's
    state at the end of ``userdata`` (``nuserdata`` larger by :func:`_userdata_needed`).

    Raises:
        ConfigError: no ``[mujoco]`` table, or an unknown integrator.
        ModelError: the model cannot be found or compiled.
    """
    mj = _mujoco_table(config)
    spec = apply_overrides(load_spec(mj.model), mj.overrides)  # the same model as the
    if _needs_callback(config):                                # reference path builds
        spec.nuserdata = spec.nuserdata + _userdata_needed(config)
    return configured_model(mj, compile_spec(spec))


def _plant(mj, model: mujoco.MjModel) -> MujocoPlant:
    """The plant on ``model``: as it is when it already has the config's step and
    integrator (the rollout only reads the model), else on a configured copy."""
    if (mj.integrator in INTEGRATORS and model.opt.timestep == mj.physics_step
            and model.opt.integrator == INTEGRATORS[mj.integrator]):
        return MujocoPlant(model, joint=mj.joint, actuator=mj.actuator, motor=mj.motor)
    return MujocoPlant.from_config(mj, model)


def _mujoco_table(config: ExperimentConfig):
    if config.mujoco is None:
        raise ConfigError(
            f"experiment {config.name!r} has no [mujoco] table (model, joint, actuator); add "
            "one to run it on MuJoCo")
    return config.mujoco


def _write_context(data: mujoco.MjData, plant: MujocoPlant, disturbance: SineSum,
                   loops: np.ndarray) -> None:
    ud = data.userdata
    bits = ud.view(np.int64)
    end, count = ud.shape[0], len(disturbance.amplitudes)
    ud[:] = 0.0
    ud[end - _UD_MAGIC] = _MAGIC
    bits[end - _UD_DATA] = data._address
    ud[end - _UD_CTRL] = plant._ctrl
    ud[end - _UD_TERMS] = count
    ud[end - _UD_OFFSET] = disturbance.offset
    bits[end - _UD_SIN:end - _UD_SIN + 3] = loops[_SIN]
    lo = end - _UD_HEADER - 3 * count
    ud[lo:lo + count] = disturbance.amplitudes
    ud[lo + count:lo + 2 * count] = disturbance.frequencies
    ud[lo + 2 * count:lo + 3 * count] = _phases(disturbance)


def fast_rollout_mujoco(
    config: ExperimentConfig,
    law: AdaptiveFuzzyBackstepping,
    *,
    duration: float | None = None,
    seed: int | None = None,
    model: mujoco.MjModel | None = None,
) -> Trajectory:
    """:func:`~fuzzyctl.sim.mujoco.rollout_mujoco` for the AFBC law, compiled.

    Same arguments (without ``progress`` and ``on_step``: nothing runs in Python during
    the loop), the same Trajectory bit for bit (meta also says ``"engine": "numba"``), the
    same errors and divergence messages.

    Args:
        model: a compiled MjModel to use instead of compiling ``config.mujoco.model``;
            make it with :func:`fast_model` to reuse one model over many rollouts. It is
            never changed: one with another step or integrator is copied first, as the
            reference path always does.

    Raises:
        ConfigError: as the reference path, and for a law other than the AFBC or one that
            needs jets (some varphi_l != 0 under a later fuzzy step).
        DivergenceError: the run left its bounds; carries the partial trajectory.
        CallbackNotCalledError: something replaced the control callback during the run.
        FastPathUnavailableError: no libmujoco to link against.
    """
    mj = _mujoco_table(config)
    packed = _pack(law)
    loops = _ensure_native()
    disturbance = mj.input_disturbance
    callback = _needs_callback(config)
    if model is None:
        model = fast_model(config)
    elif callback and model.nuserdata < _userdata_needed(config):
        raise ConfigError(
            f"with an input disturbance and no motor the compiled rollout keeps its callback "
            f"state in data.userdata: the model needs nuserdata >= {_userdata_needed(config)}, "
            f"it has {model.nuserdata}; build it with fuzzyctl.fast.fast_model(config)")
    plant = _plant(mj, model)
    h, steps, substeps, noise_steps, seed, x0, bound = plan_rollout(
        config, plant, law, duration=duration, seed=seed)
    sim = config.simulation
    noise_std = float(np.sqrt(sim.noise_variance))
    draws = steps // noise_steps + 1
    noise = (np.random.default_rng(seed).normal(0.0, noise_std, size=draws) if noise_std > 0
             else np.zeros(draws))  # the reference's draws: one normal(0, std) per sample

    data = mujoco.MjData(plant.model)
    plant.set_state(data, x0)
    if callback:
        _write_context(data, plant, disturbance, loops)
    if plant.motor is not None:
        motor = plant.motor
        motor_params = np.array([motor.back_emf, motor.resistance,
                                 -math.expm1(-h / motor.time_constant)])
    else:
        motor_params = np.zeros(0)
    reference = config.reference
    ref_a = np.asarray(reference.amplitudes, dtype=float)
    ref_w = np.asarray(reference.frequencies, dtype=float)
    count, n, p = steps + 1, plant.order, 2 * plant.order
    logs = (np.empty(count), np.empty((count, n)), np.empty(count), np.empty(count),
            np.full(count, np.nan), np.full((count, n), np.nan), np.empty((count, p)))
    warnings = data.warning.number
    before = warnings.copy()
    args = (
        plant.model._address, data._address, data.qpos, data.qvel, data.ctrl, data.userdata,
        warnings, plant._qpos, plant._qvel, plant._ctrl, motor_params,
        float(x0[2]) if plant.motor is not None else 0.0, steps, substeps, noise_steps, noise,
        h, float(sim.control_bound), np.ascontiguousarray(bound),
        ref_a, ref_w, _phases(reference), float(reference.offset), ref_a * ref_w,
        packed.feedforward, np.asarray(disturbance.amplitudes, dtype=float),
        np.asarray(disturbance.frequencies, dtype=float), _phases(disturbance),
        float(disturbance.offset), callback, *packed.kernel_args(),
        np.array(law.initial_adaptive_state(), dtype=float), loops, *logs,
    )
    if callback:
        with control_callback(_native["callback"].ctypes):
            status, k, torque_next = _rollout(*args)
    else:
        status, k, torque_next = _rollout(*args)

    meta = rollout_meta(config, law, h, steps, substeps, noise_steps, seed) | {
        "engine": "numba"}

    def trajectory(samples: int, *, success: bool, message: str) -> Trajectory:
        t, x, y, y_m, u, z, a = (log[:samples].copy() for log in logs)
        return Trajectory(t=t, x=x, y=y, y_m=y_m, u=u, z=z, adaptive=a, success=success,
                          message=message, meta=dict(meta))

    if status == _OK:
        return trajectory(count, success=True, message="completed")
    t_next = (k + 1) * h
    if status == _NOT_CALLED:
        raise CallbackNotCalledError(
            f"MuJoCo did not call the rollout's control callback at step {k}: mjcb_control "
            "was replaced during the run (use fuzzyctl.sim.callback.control_callback, which "
            "restores it)")
    if status == _BAD_CONTROL:
        u = logs[4][k]
        message = (f"control became singular or unbounded (u = {u:.3g}, bound "
                   f"{sim.control_bound:g}) at t = {k * h:.3f} s")
    elif status == _WARNED:
        new = [mujoco.mjtWarning(i).name for i in range(len(before))
               if warnings[i] > before[i]]
        message = (f"MuJoCo warned {', '.join(new)} during the step to t = {t_next:.3f} s "
                   "(the simulation is unstable; MuJoCo resets the state after a bad qacc)")
    elif status == _BAD_STATE:
        x = plant.state(data, torque_next)
        message = (f"state {np.array2string(x, precision=3)} left |x| <= {bound} at "
                   f"t = {t_next:.3f} s")
    else:
        message = f"adaptive state became non-finite at t = {t_next:.3f} s"
    raise DivergenceError(message, trajectory(k + 1, success=False, message=message))


def compile_all() -> float:
    """Compile every kernel (or load it from numba's on-disk cache); returns the seconds.

    Runs the compiled law, the basis and two 0.02 s rollouts (Ex. 1 with its callback,
    Ex. 3 with the motor).
    """
    import time

    from fuzzyctl.experiment import load_experiment

    start = time.perf_counter()
    for name in ("ex1_pendulum", "ex3_arm_tracking"):
        config = load_experiment(name)
        law = config.build_controller("afbc")
        fast_rollout_mujoco(config, law, duration=0.02)
        compiled = CompiledAFBC(law)
        compiled(0.0, np.asarray(config.x0, dtype=float), law.initial_adaptive_state(),
                 config.reference.derivatives(0.0, 2))
    fast_basis((GaussianMemberships.evenly_spaced(1.0),) * 2, np.zeros((1, 2)))
    return time.perf_counter() - start
