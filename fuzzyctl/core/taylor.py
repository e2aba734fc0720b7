"""Truncated multivariate Taylor arithmetic ("jets"), compiled with numba.

The backstepping law needs d alpha_{i-1} / d x_l exactly (Eqs. 41, 51), and alpha_{i-1}
itself contains |d alpha_{i-2} / d x| through phi_{i-1}: for an order-n plant the first
virtual control must be differentiated n - 1 times. A jet of order K is the vector of
Taylor coefficients c_a = (d^a f)(x0) / a! over the multi-indices |a| <= K; arithmetic and
the few elementary functions the laws and plants use propagate them exactly (forward-mode
automatic differentiation of any order).

Two representations, one set of functions. A jet of order K >= 1 is a float64 array of
:attr:`JetSpace.size` coefficients (constant first, then the gradient: ``jet[1 + l]`` =
d/dx_l, then higher orders). A jet of order 0 is a plain float. Every function below works
on both: numba compiles a law once per representation (``@overload`` picks the float or
the array implementation from the argument's type, at compile time), so the same law
source is scalar code where no derivative is needed (the paper's presets) and exact
differentiation where one is. Under ``NUMBA_DISABLE_JIT=1`` the same functions run as
plain Python.

Binary operations take two jets of the same representation; a number and a jet combine
through :func:`scale` (c a) and :func:`shift` (a + c). Every operation but :func:`value`
takes the space first: a jet of order >= 1 is written into the space's arena (a ring of
rows, no allocation per operation; see :func:`row`), a float ignores it.
"""

from __future__ import annotations

import itertools
import math
from functools import cache
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.extending import overload

#: numba options of every compiled function in fuzzyctl: cached on disk, GIL released.
JIT = {"cache": True, "nogil": True}
#: ... and of the mid-sized kernels called in the inner loops (a plant's f_i, g_i, a law):
#: inlined into their caller by numba, since a call that passes arrays costs ~0.3 us in
#: reference counting, more than the arithmetic.
INLINE = {**JIT, "inline": "always"}
#: ... and of the closed loops: without numba's reference counting, which costs ~30 ns
#: per array touched per step, 3-7x the law itself. Such a loop must allocate nothing (its
#: work arrays come from the caller; a law's jets allocate in the law's own compiled
#: entry, :mod:`fuzzyctl.laws.abi`).
NO_REFCOUNT = {**JIT, "_nrt": False}


class JetSpace(NamedTuple):
    """The monomials of total degree <= ``order`` in ``n_vars`` variables, as tables.

    Attributes:
        n_vars, order, size: variables, truncation order, number of coefficients.
        mul_a, mul_b, mul_c: coefficient triples with monomial_a + monomial_b = monomial_c.
        deriv_src, deriv_scale: (n_vars, size): d/dx_l sends c[src] * scale to each slot.
        inv_factorial: 1 / k!, k = 0..order.
        exponents: (size, n_vars): the multi-index of each coefficient.
        tanh_poly: (order + 1, order + 2): d^k tanh(s)/ds^k = sum_j tanh_poly[k, j] t^j,
            t = tanh(s).
        arena, top: (ARENA_ROWS, size) and its next row: where the jets of order >= 1 are
            written (a ring, see :func:`row`); a law owns one (:func:`private_space`).
    """

    n_vars: int
    order: int
    size: int
    mul_a: np.ndarray
    mul_b: np.ndarray
    mul_c: np.ndarray
    deriv_src: np.ndarray
    deriv_scale: np.ndarray
    inv_factorial: np.ndarray
    exponents: np.ndarray
    tanh_poly: np.ndarray
    arena: np.ndarray
    top: np.ndarray


def monomials(n_vars: int, order: int) -> list[tuple[int, ...]]:
    """The multi-indices of a space in coefficient order (graded; e_1..e_n after 1)."""
    found = [a for degree in range(order + 1)
             for a in itertools.product(range(degree + 1), repeat=n_vars) if sum(a) == degree]
    found.sort(key=lambda a: (sum(a), tuple(-ai for ai in a)))
    return found


@cache
def jet_space(n_vars: int, order: int) -> JetSpace:
    """The tables of the jets of order ``order`` in ``n_vars`` variables (built once)."""
    if n_vars < 1 or order < 0:
        raise ValueError(f"need n_vars >= 1 and order >= 0, got {n_vars}, {order}")
    monos = monomials(n_vars, order)
    index = {a: k for k, a in enumerate(monos)}
    size = len(monos)
    triples = [(i, j, index[c]) for i, a in enumerate(monos) for j, b in enumerate(monos)
               if (c := tuple(x + y for x, y in zip(a, b, strict=True))) in index]
    mul = np.array(triples, dtype=np.int64).reshape(-1, 3)
    src = np.zeros((n_vars, size), dtype=np.int64)
    scale_ = np.zeros((n_vars, size))
    for var in range(n_vars):
        for k, b in enumerate(monos):
            up = tuple(bi + (i == var) for i, bi in enumerate(b))
            if up in index:
                src[var, k], scale_[var, k] = index[up], b[var] + 1
    poly = np.zeros((order + 1, order + 2))
    poly[0, 1] = 1.0  # P_0 = t;  P_{k+1} = P_k'(t) (1 - t^2)
    for k in range(order):
        nxt = np.polynomial.polynomial.polymul(np.polynomial.polynomial.polyder(poly[k]),
                                               [1.0, 0.0, -1.0])
        poly[k + 1, : len(nxt)] = nxt[: order + 2]
    tables = [mul[:, 0].copy(), mul[:, 1].copy(), mul[:, 2].copy(), src, scale_,
              np.array([1.0 / math.factorial(k) for k in range(order + 1)]),
              np.array(monos, dtype=np.int64).reshape(size, n_vars), poly]
    for table in tables:
        table.flags.writeable = False
    return JetSpace(n_vars, order, size, *tables, *_arena(size))


#: Rows of a space's arena: more than any one law evaluation writes (a few hundred jets).
ARENA_ROWS = 4096


def _arena(size: int) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((ARENA_ROWS, size)), np.zeros(1, dtype=np.int64)


def private_space(space: JetSpace) -> JetSpace:
    """``space`` with an arena of its own: every law kernel holds one, so that laws run
    side by side (threads of a sweep) never write into each other's jets."""
    return space._replace(**dict(zip(("arena", "top"), _arena(space.size), strict=True)))


def variables(space: JetSpace, x0: np.ndarray) -> np.ndarray:
    """Jets of the coordinates x_l = x0_l + h_l: a float array at order 0, else rows."""
    x0 = np.asarray(x0, dtype=float)
    if space.order == 0:
        return x0.copy()
    out = np.zeros((x0.shape[0], space.size))
    out[:, 0] = x0
    for var in range(min(x0.shape[0], space.n_vars)):
        out[var, 1 + var] = 1.0
    return out


def _dispatch(scalar, array):
    """One operation: ``scalar`` on floats (order 0), ``array`` on coefficient arrays.

    Returns the plain-Python function (what runs under ``NUMBA_DISABLE_JIT``) and
    registers the numba overload that chooses by the type of the first jet argument (each
    implementation is compiled once per signature, not inlined: inlining every call site
    made the closed loops take minutes to compile)."""
    array = getattr(array, "py_func", array)
    names = scalar.__code__.co_varnames[: scalar.__code__.co_argcount]
    first = names[1] if names[0] == "space" else names[0]
    signature = ", ".join(names)
    scope = {"np": np, "types": types, "scalar": scalar, "array": array}
    exec(  # the Python function and its typer need the implementations' own signature
        f"def python({signature}):\n"
        f"    return (scalar if np.ndim({first}) == 0 else array)({signature})\n"
        f"def typer({signature}):\n"
        f"    return scalar if isinstance({first}, types.Number) else array\n", scope)
    python = scope["python"]
    python.__name__ = python.__qualname__ = scalar.__name__.removeprefix("_").removesuffix(
        "_scalar")
    python.__module__, python.__doc__ = __name__, scalar.__doc__
    overload(python, jit_options=JIT)(scope["typer"])
    return python


# ------------------------------------------------------------------ access and linear


@njit(**JIT)
def row(space):
    """A fresh jet: the arena's next row, uninitialised. The arena is a ring of
    :data:`ARENA_ROWS` rows, so a jet stays valid for that many more jets: longer than
    one law evaluation, which is as long as the laws keep one (they copy what they
    return). No allocation: a jet per operation from the heap cost more than the
    arithmetic (about 10x on the laws on jets)."""
    i = space.top[0]
    space.top[0] = i + 1 if i + 1 < space.arena.shape[0] else 0
    return space.arena[i]


def _value_scalar(a):
    """The jet's value (its constant coefficient)."""
    return a


def _value_array(a):
    return a[0]


value = _dispatch(_value_scalar, _value_array)


def _const_like_scalar(space, a, c):
    """The constant c in the representation of jet a."""
    return c + 0.0 * a


def _const_like_array(space, a, c):
    out = row(space)
    out[:] = 0.0
    out[0] = c
    return out


const_like = _dispatch(_const_like_scalar, _const_like_array)


def _shift_scalar(space, a, c):
    """a + c for a number c."""
    return a + c


def _shift_array(space, a, c):
    out = row(space)
    out[:] = a
    out[0] += c
    return out


shift = _dispatch(_shift_scalar, _shift_array)


def _scale_scalar(space, a, c):
    """c a for a number c."""
    return a * c


def _scale_array(space, a, c):
    out = row(space)
    for k in range(a.shape[0]):
        out[k] = a[k] * c
    return out


scale = _dispatch(_scale_scalar, _scale_array)


def _add_scalar(space, a, b):
    """a + b."""
    return a + b


def _add_array(space, a, b):
    out = row(space)
    for k in range(a.shape[0]):
        out[k] = a[k] + b[k]
    return out


add = _dispatch(_add_scalar, _add_array)


def _sub_scalar(space, a, b):
    """a - b."""
    return a - b


def _sub_array(space, a, b):
    out = row(space)
    for k in range(a.shape[0]):
        out[k] = a[k] - b[k]
    return out


sub = _dispatch(_sub_scalar, _sub_array)


def _abs_scalar(space, a):
    """|a|: exact wherever a != 0 (the subgradient 0 at a = 0)."""
    return abs(a)


def _abs_array(space, a):
    sign = 1.0
    if a[0] < 0.0:
        sign = -1.0
    elif a[0] == 0.0:
        sign = 0.0
    out = row(space)
    for k in range(a.shape[0]):
        out[k] = a[k] * sign
    return out


abs_ = _dispatch(_abs_scalar, _abs_array)


def _deriv_scalar(space, a, var):
    """d a / d x_var: exact up to order ``order - 1`` (the top terms become 0); 0 at
    order 0."""
    return 0.0 * a


def _deriv_array(space, a, var):
    out = row(space)
    for k in range(a.shape[0]):
        out[k] = a[space.deriv_src[var, k]] * space.deriv_scale[var, k]
    return out


deriv = _dispatch(_deriv_scalar, _deriv_array)


# ------------------------------------------------------------------ products


def _mul_scalar(space, a, b):
    """a b."""
    return a * b


@njit(**JIT)
def _mul_array(space, a, b):
    out = row(space)
    out[:] = 0.0
    for t in range(space.mul_a.shape[0]):
        out[space.mul_c[t]] += a[space.mul_a[t]] * b[space.mul_b[t]]
    return out


mul = _dispatch(_mul_scalar, _mul_array)


@njit(**JIT)
def _compose(space, a, d):
    """f(a) from d[k] = f^(k)(a[0]), k = 0..order (Taylor composition): with h = a - a[0],
    f(a) = sum_k d[k] / k! h^k by Horner's rule (``order`` products by h)."""
    order = space.order
    out = row(space)
    out[:] = 0.0
    out[0] = d[order] * space.inv_factorial[order]
    for k in range(order - 1, -1, -1):
        nxt = row(space)
        nxt[:] = 0.0
        for t in range(space.mul_a.shape[0]):
            if space.mul_b[t] != 0:  # times h: a without its constant coefficient
                nxt[space.mul_c[t]] += out[space.mul_a[t]] * a[space.mul_b[t]]
        nxt[0] += d[k] * space.inv_factorial[k]
        out = nxt
    return out


def _exp_scalar(space, a):
    """exp(a)."""
    return math.exp(a)


def _exp_array(space, a):
    d = row(space)  # size >= order + 1: room for the derivatives
    d[:] = math.exp(a[0])
    return _compose(space, a, d)


exp = _dispatch(_exp_scalar, _exp_array)


def _tanh_scalar(space, a):
    """tanh(a)."""
    return math.tanh(a)


def _tanh_array(space, a):
    t = math.tanh(a[0])
    d = row(space)
    for k in range(space.order + 1):
        v = 0.0
        for j in range(space.order + 1, -1, -1):  # Horner on P_k(t)
            v = v * t + space.tanh_poly[k, j]
        d[k] = v
    return _compose(space, a, d)


tanh = _dispatch(_tanh_scalar, _tanh_array)


@njit(**JIT)
def _power_array(space, a, p):
    d = row(space)
    falling = 1.0
    for k in range(space.order + 1):
        d[k] = falling * a[0] ** (p - k)
        falling *= p - k
    return _compose(space, a, d)


def _sqrt_scalar(space, a):
    """sqrt(a), a > 0 where derivatives are taken."""
    return math.sqrt(a)


def _sqrt_array(space, a):
    return _power_array(space, a, 0.5)


sqrt = _dispatch(_sqrt_scalar, _sqrt_array)


def _reciprocal_scalar(space, a):
    """1 / a."""
    return 1.0 / a


def _reciprocal_array(space, a):
    return _power_array(space, a, -1.0)


reciprocal = _dispatch(_reciprocal_scalar, _reciprocal_array)


@njit(**JIT)
def _cycle(space, value, start):
    """d^k/ds^k of sin (start 0) or cos (start 1) at value, k = 0..order."""
    s, c = math.sin(value), math.cos(value)
    d = row(space)
    for k in range(space.order + 1):
        r = (start + k) % 4
        d[k] = s if r == 0 else (c if r == 1 else (-s if r == 2 else -c))
    return d


def _sin_scalar(space, a):
    """sin(a)."""
    return math.sin(a)


def _sin_array(space, a):
    return _compose(space, a, _cycle(space, a[0], 0))


sin = _dispatch(_sin_scalar, _sin_array)


def _cos_scalar(space, a):
    """cos(a)."""
    return math.cos(a)


def _cos_array(space, a):
    return _compose(space, a, _cycle(space, a[0], 1))


cos = _dispatch(_cos_scalar, _cos_array)


def _variables_rows(seed, x):
    out = np.zeros_like(seed)
    for var in range(x.shape[0]):
        out[var, 0] = x[var]
        if var < seed.shape[1] - 1:
            out[var, 1 + var] = 1.0
    return out


def variables_like(seed: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Jets of the coordinates at x in the representation of ``seed`` (what
    :func:`variables` gives at x = 0): x itself at order 0 (no copy), else rows of jets."""
    return x if seed.ndim == 1 else _variables_rows(seed, x)


@overload(variables_like, jit_options=JIT, inline="always")
def _variables_like(seed, x):
    if seed.ndim == 1:
        return lambda seed, x: x
    return _variables_rows
