"""The compiled laws: their kernels, and what the closed loops call.

The kernels: the built-in laws' (AFBC, IAFC, ideal), a law of your own compiled with
numba (:class:`CompiledLaw`), and a command given from outside (:class:`CommandKernel`:
the Gymnasium environment's action). :func:`evaluate` runs a kernel by its type. The
closed loops never see a kernel's type: :func:`law_call` turns a kernel into a
:class:`~fuzzyctl.laws.abi.LawCall` (the address of the kernel's compiled entry and its
parameters, :mod:`fuzzyctl.laws.abi`), so every loop is compiled once for all laws and
each law once for all loops. A law written in Python has no kernel; :class:`PythonLaw`
runs it through :func:`evaluate` in the simulators' Python paths (the analytic
simulator's, the MuJoCo callback engine's)."""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import numba
import numpy as np
from numba.extending import overload

from fuzzyctl.core.taylor import JIT, private_space
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws import abi
from fuzzyctl.laws.abi import LawCall, call_law
from fuzzyctl.laws.afbc import AFBCKernel, afbc
from fuzzyctl.laws.iafc import IAFCKernel, iafc
from fuzzyctl.laws.ideal import IdealKernel, ideal


class CompiledLaw(NamedTuple):
    """The kernel of a law of your own (what its ``kernel()`` returns): compiled into the
    closed loops like the built-in laws.

    Attributes:
        function: a numba ``@njit`` function ``function(params, t, x, adaptive, ref, rate,
            z) -> u`` with the arguments of :class:`fuzzyctl.laws.protocol.ControlLaw`'s
            call (t in s, x the measured state (n,), adaptive (p,), ref = [y_m, y_m', ...])
            that writes the adaptive state's time derivative into ``rate`` (p,) and its
            error variables into ``z`` (n,), and returns u.
        params: its parameters: anything numba takes (a float array, a tuple of numbers
            and arrays, a NamedTuple).

    Its entry (:func:`fuzzyctl.laws.abi.user_entry`) is compiled once per version of
    the function's source and kept in numba's on-disk cache: another process loads it.
    """

    function: Any
    params: Any


class CommandKernel(NamedTuple):
    """u given from outside the loop, ``command[0]`` (the Gymnasium environment writes its
    action there before each control period)."""

    command: np.ndarray


KERNELS = (AFBCKernel, IAFCKernel, IdealKernel, CompiledLaw, CommandKernel)


class PythonLaw:
    """A law without a kernel, run by :func:`evaluate` in Python: its call
    ``law(t, x, adaptive, ref) -> LawOutput`` (copies of the arrays), the outputs checked
    and written into rate and z."""

    def __init__(self, law) -> None:
        self.law = law
        self.name = type(law).__name__

    def evaluate(self, t, x, adaptive, ref, rate, z) -> float:
        out = self.law(float(t), x.copy(), adaptive.copy(), ref.copy())
        try:
            u, adaptive_rate, errors = out
        except (TypeError, ValueError):
            raise ConfigError(f"the law {self.name} returned {type(out).__name__}; a law "
                              "returns LawOutput(u, adaptive_rate, z)") from None
        adaptive_rate = np.asarray(adaptive_rate, dtype=float).reshape(-1)
        errors = np.asarray(errors, dtype=float).reshape(-1)
        for what, got, want in (("adaptive_rate", adaptive_rate, rate), ("z", errors, z)):
            if got.shape != want.shape:
                raise ConfigError(f"the law {self.name} returned {what} of shape {got.shape}"
                                  f", expected {want.shape}")
        rate[:] = adaptive_rate
        z[:] = errors
        return float(u)


def evaluate(law, t, x, adaptive, ref, rate, z, alphas):
    """u of ``law`` (a kernel, or a :class:`PythonLaw` outside compiled code) at time t
    and (x, adaptive, ref = [y_m, y_m', ...]); writes the adaptive rates into rate, the
    error variables into z; ``alphas`` is the AFBC's virtual-control buffer
    (:func:`alpha_buffer`)."""
    if isinstance(law, AFBCKernel):
        return afbc(law, x, adaptive, ref, rate, z, alphas)
    if isinstance(law, IAFCKernel):
        return iafc(law, x, adaptive, ref, rate, z)
    if isinstance(law, IdealKernel):
        return ideal(law, x, ref, z)
    if isinstance(law, CompiledLaw):
        return law.function(law.params, t, x, adaptive, ref, rate, z)
    if isinstance(law, CommandKernel):
        return law.command[0]
    if isinstance(law, LawCall):
        raise ConfigError("a LawCall runs in compiled code only")
    return law.evaluate(t, x, adaptive, ref, rate, z)


@overload(evaluate, jit_options=JIT, inline="always")
def _evaluate(law, t, x, adaptive, ref, rate, z, alphas):
    cls = getattr(law, "instance_class", None)
    if cls is AFBCKernel:
        return lambda law, t, x, adaptive, ref, rate, z, alphas: afbc(
            law, x, adaptive, ref, rate, z, alphas)
    if cls is IAFCKernel:
        return lambda law, t, x, adaptive, ref, rate, z, alphas: iafc(
            law, x, adaptive, ref, rate, z)
    if cls is IdealKernel:
        return lambda law, t, x, adaptive, ref, rate, z, alphas: ideal(law, x, ref, z)
    if cls is CompiledLaw:
        return lambda law, t, x, adaptive, ref, rate, z, alphas: law.function(
            law.params, t, x, adaptive, ref, rate, z)
    if cls is CommandKernel:
        return lambda law, t, x, adaptive, ref, rate, z, alphas: law.command[0]
    if cls is LawCall:
        return lambda law, t, x, adaptive, ref, rate, z, alphas: call_law(
            law, t, x, adaptive, ref, rate, z)
    return None


def compiled_kernel(law):
    """The law's compiled kernel (``law.kernel()``: a built-in law's, or a
    :class:`CompiledLaw`), or None for a law written in Python (the simulators' Python
    paths run it). A built-in law's jets get an arena of their own, so that runs of one
    law object side by side (threads) never share one.

    Raises:
        ConfigError: ``kernel()`` returned a CompiledLaw whose function is not compiled.
    """
    make = getattr(law, "kernel", None)
    kernel = make() if callable(make) else None
    if isinstance(kernel, CompiledLaw) and not hasattr(kernel.function, "py_func"):
        raise ConfigError(
            f"{type(law).__name__}.kernel() returned a CompiledLaw whose function "
            f"{getattr(kernel.function, '__name__', kernel.function)!r} is not compiled: "
            "decorate it with numba's @njit, or give the law no kernel() (it then runs "
            "in Python)")
    if isinstance(kernel, AFBCKernel | IdealKernel) and kernel.space.order > 0:
        kernel = kernel._replace(space=private_space(kernel.space))
    return kernel if isinstance(kernel, KERNELS) else None


def runnable(law):
    """What the simulators evaluate for ``law``: its compiled kernel, else a
    :class:`PythonLaw` (the Python paths)."""
    kernel = compiled_kernel(law)
    return PythonLaw(law) if kernel is None else kernel


def require_kernel(law, where: str):
    kernel = compiled_kernel(law)
    if kernel is None:
        raise ConfigError(
            f"{where} runs compiled laws (afbc, iafc, ideal, or a law whose kernel() gives a "
            f"CompiledLaw); {type(law).__name__} is a Python law: run it on MuJoCo with "
            "engine='callback', or on the analytic backend (its Python path)")
    return kernel


def alpha_buffer(kernel) -> np.ndarray:
    """Work space for the AFBC's virtual controls (a dummy for the other laws)."""
    return kernel.seed.copy() if isinstance(kernel, AFBCKernel) else np.zeros(1)


def python_call(law, t, x, adaptive, ref, rate, z) -> float:
    """A built-in law's ``__call__``: its compiled entry called from Python
    (:func:`fuzzyctl.laws.abi.call_from_python`), the code the loops run, compiled once.
    The law keeps its entry's parameters for this process (a copy of the law in another
    process makes its own); under NUMBA_DISABLE_JIT, :func:`evaluate` in Python."""
    if numba.config.DISABLE_JIT:
        kernel = law.kernel()
        return evaluate(kernel, t, x, adaptive, ref, rate, z, alpha_buffer(kernel))
    cached = getattr(law, "_python_call", None)
    if cached is None or cached[0] != os.getpid():  # the kernel packed once, not per call
        cached = law._python_call = (os.getpid(), law_call(law.kernel()))
    return abi.call_from_python(cached[1], t, x, adaptive, ref, rate, z)


def law_call(kernel, alphas: np.ndarray | None = None) -> LawCall:
    """What the compiled loops run for a compiled ``kernel``: the address of its entry,
    compiled once per kernel structure and cached on disk (:mod:`fuzzyctl.laws.abi`), and
    its parameters in a buffer of their own (``alphas``: the AFBC's work buffer,
    :func:`alpha_buffer`). A :class:`CommandKernel`'s buffer holds the address of its
    ``command`` array (written from outside between calls)."""
    if isinstance(kernel, CommandKernel):
        return LawCall(abi.command_entry().address, abi.command_params(kernel.command))
    if isinstance(kernel, CompiledLaw):
        return LawCall(abi.user_entry(kernel.function, kernel.params).address,
                       abi.flatten(kernel.params))
    value = (kernel, alpha_buffer(kernel) if alphas is None else alphas)
    return LawCall(abi.builtin_entry(value, evaluate).address, abi.flatten(value))
