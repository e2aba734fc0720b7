"""One entry point for the compiled laws: :func:`evaluate` picks the law by its kernel's
type (AFBC, IAFC, ideal) when numba compiles the loop that calls it, so a loop compiled for
one law contains only that law."""

from __future__ import annotations

import numpy as np
from numba.extending import overload

from fuzzyctl.core.taylor import JIT
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.afbc import AFBCKernel, afbc
from fuzzyctl.laws.iafc import IAFCKernel, iafc
from fuzzyctl.laws.ideal import IdealKernel, ideal

KERNELS = (AFBCKernel, IAFCKernel, IdealKernel)


def evaluate(law, x, adaptive, ref, rate, z, alphas):
    """u of the compiled ``law`` (a kernel) at (x, adaptive, ref = [y_m, y_m', ...]);
    writes the adaptive rates into rate, the error variables into z; ``alphas`` is the
    AFBC's virtual-control buffer (:func:`alpha_buffer`)."""
    if isinstance(law, AFBCKernel):
        return afbc(law, x, adaptive, ref, rate, z, alphas)
    if isinstance(law, IAFCKernel):
        return iafc(law, x, adaptive, ref, rate, z)
    return ideal(law, x, ref, z)


@overload(evaluate, jit_options=JIT, inline="always")
def _evaluate(law, x, adaptive, ref, rate, z, alphas):
    cls = getattr(law, "instance_class", None)
    if cls is AFBCKernel:
        return lambda law, x, adaptive, ref, rate, z, alphas: afbc(
            law, x, adaptive, ref, rate, z, alphas)
    if cls is IAFCKernel:
        return lambda law, x, adaptive, ref, rate, z, alphas: iafc(law, x, adaptive, ref, rate, z)
    if cls is IdealKernel:
        return lambda law, x, adaptive, ref, rate, z, alphas: ideal(law, x, ref, z)
    return None


def compiled_kernel(law):
    """The kernel of a built-in law (``law.kernel()``), or None for a law written in Python
    (it runs on the MuJoCo callback engine only)."""
    make = getattr(law, "kernel", None)
    kernel = make() if callable(make) else None
    return kernel if isinstance(kernel, KERNELS) else None


def require_kernel(law, where: str):
    kernel = compiled_kernel(law)
    if kernel is None:
        raise ConfigError(
            f"{where} runs the compiled laws (afbc, iafc, ideal); {type(law).__name__} is a "
            "Python law: run it on MuJoCo with engine='callback'")
    return kernel


def alpha_buffer(kernel) -> np.ndarray:
    """Work space for the AFBC's virtual controls (a dummy for the other laws)."""
    return kernel.seed.copy() if isinstance(kernel, AFBCKernel) else np.zeros(1)


def uses_jet_arrays(kernel) -> bool:
    """Does the law allocate (jets of order >= 1)? Then its loops need numba's reference
    counting (:func:`fuzzyctl.core.taylor.compile_twice`)."""
    if isinstance(kernel, IdealKernel):
        return True  # its jets span (x, y_m, ..) and it allocates at any order
    seed = getattr(kernel, "seed", None)
    return seed is not None and seed.ndim > 1
