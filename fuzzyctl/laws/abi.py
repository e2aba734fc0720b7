"""One compiled interface for every law: the closed loops call a law through its address.

A closed loop compiled for one law's kernel type would contain that law: every (loop,
law) pair its own compilation, minutes in all. Instead a law is compiled once, on its own,
into a C function of one signature (:data:`SIGNATURE`)::

    double entry(double t, double *x, int64 n, double *adaptive, int64 p, double *ref,
                 int64 r, double *rate, double *z, double *params, int64 size)

(x and z of n entries, adaptive and rate of p, ref = [y_m, y_m', ...] of r) and the loops
get a :class:`LawCall`: that function's address and the law's parameters flattened into
one float64 buffer. Every loop is then compiled once for every law, and numba's on-disk
cache keeps each law's entry (the built-in laws' and a user's compiled law's) across
processes.

The buffer (:func:`flatten`): a header, then the arrays' bytes (each padded to 8 bytes).
The header holds, leaf by leaf in field order (nested NamedTuples and tuples depth
first), an array's data offset and shape, or a scalar's value. Which leaves there are and
their dtypes and dimensions is the kernel's *structure* (:func:`structure`): it is fixed
per kernel type, and :func:`unpacker` generates, once per structure, the compiled code
that rebuilds the kernel as views into the buffer. The law's work arrays (a jet arena,
the AFBC's virtual-control buffer) are in the buffer too: each run has its own.
"""

from __future__ import annotations

import ctypes
import hashlib
import inspect
import threading
from functools import cache
from typing import Any, NamedTuple

import numpy as np
from llvmlite import ir
from numba import carray, cfunc, njit, types
from numba.extending import intrinsic

from fuzzyctl.core.taylor import JIT

_DOUBLE = types.CPointer(types.float64)
#: The C signature of every law's entry (module docstring).
SIGNATURE = types.float64(types.float64, _DOUBLE, types.int64, _DOUBLE, types.int64, _DOUBLE,
                          types.int64, _DOUBLE, _DOUBLE, _DOUBLE, types.int64)
_FLOAT, _POINTER, _INT = ir.DoubleType(), ir.DoubleType().as_pointer(), ir.IntType(64)
_ENTRY_TYPE = ir.FunctionType(_FLOAT, [_FLOAT, _POINTER, _INT, _POINTER, _INT, _POINTER, _INT,
                                       _POINTER, _POINTER, _POINTER, _INT])


class LawCall(NamedTuple):
    """A law as the closed loops call it: the address of its compiled entry and its
    parameters (:func:`flatten`; the buffer is the law's own, work arrays included)."""

    address: int
    params: np.ndarray


@intrinsic
def _call(typingctx, address, t, x, adaptive, ref, rate, z, params):
    sig = types.float64(address, t, x, adaptive, ref, rate, z, params)

    def codegen(context, builder, signature, args):
        arrays = [context.make_array(ty)(context, builder, value)
                  for ty, value in zip(signature.args[2:], args[2:], strict=True)]
        x_, a_, r_, rate_, z_, p_ = arrays

        def length(arr):
            return builder.extract_value(arr.shape, 0)

        fn = builder.inttoptr(args[0], _ENTRY_TYPE.as_pointer())
        return builder.call(fn, [args[1], x_.data, length(x_), a_.data, length(a_), r_.data,
                                 length(r_), rate_.data, z_.data, p_.data, length(p_)])

    return sig, codegen


@intrinsic
def _as_pointer(typingctx, address):
    sig = _DOUBLE(address)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], _POINTER)

    return sig, codegen


@intrinsic
def _detached(typingctx, array):
    """``array`` as a view that owns nothing (no meminfo, no parent)."""
    sig = array(array)

    def codegen(context, builder, signature, args):
        source = context.make_array(signature.args[0])(context, builder, args[0])
        view = context.make_array(signature.return_type)(context, builder)
        context.populate_array(view, data=source.data, shape=source.shape,
                               strides=source.strides, itemsize=source.itemsize,
                               meminfo=None)
        return view._getvalue()

    return sig, codegen


@njit(**JIT, forceinline=True)
def call_law(law, t, x, adaptive, ref, rate, z):
    """u of the law behind ``law`` (a :class:`LawCall`) at (t, x, adaptive, ref); writes
    the adaptive rates into rate and the error variables into z. The arrays must be
    contiguous."""
    return _call(law.address, t, x, adaptive, ref, rate, z, law.params)


_C_ENTRY = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_double, ctypes.c_void_p, ctypes.c_int64,
                            ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64,
                            ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64)


@cache
def _c_entry(address: int):
    """The ctypes function at an entry's address (one per entry and process)."""
    return _C_ENTRY(address)


def call_from_python(law: LawCall, t: float, x: np.ndarray, adaptive: np.ndarray,
                     ref: np.ndarray, rate: np.ndarray, z: np.ndarray) -> float:
    """:func:`call_law` from Python (through ctypes, about a microsecond): a law's own
    ``__call__`` runs the code the loops run, compiled once. x, adaptive, ref: float64
    arrays; rate and z: contiguous float64 arrays it writes into."""
    for name, out in (("rate", rate), ("z", z)):
        if out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"{name} must be a contiguous float64 array")
    x, adaptive, ref = (np.ascontiguousarray(v, dtype=float) for v in (x, adaptive, ref))
    return _c_entry(law.address)(
        float(t), x.ctypes.data, x.shape[0], adaptive.ctypes.data, adaptive.shape[0],
        ref.ctypes.data, ref.shape[0], rate.ctypes.data, z.ctypes.data,
        law.params.ctypes.data, law.params.shape[0])


# ------------------------------------------------------------------ the buffer

_DTYPES = ("float64", "int64", "int32", "bool")


def structure(value: Any) -> tuple:
    """The structure of a kernel (module docstring): ``("tuple", class or None,
    children)``, ``("array", dtype, ndim)`` or ``("float" | "int" | "bool",)``."""
    if isinstance(value, tuple):
        cls = type(value) if hasattr(value, "_fields") else None
        return ("tuple", cls, tuple(structure(v) for v in value))
    if isinstance(value, np.ndarray):
        if value.dtype.name not in _DTYPES:
            raise TypeError(f"a law's kernel array of dtype {value.dtype} (supported: "
                            f"{', '.join(_DTYPES)})")
        return ("array", value.dtype.name, value.ndim)
    if isinstance(value, bool | np.bool_):
        return ("bool",)
    if isinstance(value, int | np.integer):
        return ("int",)
    if isinstance(value, float | np.floating):
        return ("float",)
    raise TypeError(f"a law's kernel holds a {type(value).__name__}: only NamedTuples, "
                    "tuples, NumPy arrays and numbers go through the compiled interface")


def _leaves(value: Any) -> list:
    if isinstance(value, tuple):
        return [leaf for v in value for leaf in _leaves(v)]
    return [value]


def _header_size(value: Any) -> int:
    return sum(1 + leaf.ndim if isinstance(leaf, np.ndarray) else 1
               for leaf in _leaves(value))


def flatten(value: Any) -> np.ndarray:
    """``value`` (a kernel: NamedTuples, tuples, arrays, numbers) as one float64 buffer
    (module docstring); the arrays are copied.

    Raises:
        TypeError: it holds something else."""
    structure(value)  # checks what it holds
    leaves = _leaves(value)
    head = _header_size(value)
    sizes = [-(-leaf.nbytes // 8) if isinstance(leaf, np.ndarray) else 0 for leaf in leaves]
    buffer = np.zeros(head + sum(sizes))
    at, end = 0, head
    for leaf, size in zip(leaves, sizes, strict=True):
        if isinstance(leaf, np.ndarray):
            buffer[at] = end
            buffer[at + 1:at + 1 + leaf.ndim] = leaf.shape
            at += 1 + leaf.ndim
            raw = np.ascontiguousarray(leaf).reshape(-1).view(np.uint8)
            buffer[end:end + size].view(np.uint8)[:raw.shape[0]] = raw
            end += size
        else:
            buffer[at] = float(leaf)
            at += 1
    return buffer


def _unpack_source(shape: tuple, names: dict) -> tuple[list[str], str]:
    """Lines that rebuild a value of structure ``shape`` from ``buf`` (header read from
    ``names['at']`` on) and the expression of the value."""
    lines: list[str] = []
    kind = shape[0]
    if kind == "tuple":
        parts = []
        for child in shape[2]:
            child_lines, expr = _unpack_source(child, names)
            lines += child_lines
            parts.append(expr)
        if shape[1] is None:
            return lines, "(" + "".join(p + ", " for p in parts) + ")"
        cls = f"cls{len(names['classes'])}"
        names["classes"][cls] = shape[1]
        return lines, f"{cls}({', '.join(parts)})"
    at = names["at"]
    leaf = f"v{names['count']}"
    names["count"] += 1
    if kind == "array":
        _, dtype, ndim = shape
        dims = [f"int(buf[{at + 1 + d}])" for d in range(ndim)]
        lines.append(f"    {leaf}_o = int(buf[{at}])")
        count = " * ".join(dims) if dims else "1"
        lines.append(f"    {leaf}_n = {count}")
        words = f"({leaf}_n * {np.dtype(dtype).itemsize} + 7) // 8"
        flat = f"buf[{leaf}_o:{leaf}_o + {words}]"
        if dtype != "float64":
            flat = f"{flat}.view(np.{'bool_' if dtype == 'bool' else dtype})[:{leaf}_n]"
        else:
            flat = f"{flat}[:{leaf}_n]"
        lines.append(f"    {leaf} = {flat}.reshape(({''.join(d + ', ' for d in dims)}))"
                     if ndim != 1 else f"    {leaf} = {flat}")
        names["at"] = at + 1 + ndim
        return lines, leaf
    names["at"] = at + 1
    cast = {"float": "buf[{}]", "int": "int(buf[{}])", "bool": "buf[{}] != 0.0"}[kind]
    return lines, cast.format(at)


def _rebuild(row: np.ndarray, value: Any, at: list) -> Any:
    """``value`` with each array replaced by its view into ``row`` (a :func:`flatten`
    buffer of it); ``at``: the header cursor."""
    if isinstance(value, tuple):
        parts = [_rebuild(row, v, at) for v in value]
        return type(value)(*parts) if hasattr(value, "_fields") else tuple(parts)
    i = at[0]
    if not isinstance(value, np.ndarray):
        at[0] = i + 1
        return value
    at[0] = i + 1 + value.ndim
    offset, count = int(row[i]), int(np.prod(value.shape))
    words = -(-count * value.dtype.itemsize // 8)
    return row[offset:offset + words].view(value.dtype)[:count].reshape(value.shape)


def views(buffer: np.ndarray, like: Any) -> Any:
    """The value a :func:`flatten` buffer of ``like`` holds, as views into ``buffer``
    (what a compiled law wrote into its work arrays, say)."""
    return _rebuild(buffer, like, [0])


def pack_rows(values: list) -> tuple[np.ndarray, list]:
    """Values of one structure (one per joint) as the rows of one float64 table (each a
    :func:`flatten` buffer, padded to the longest), and the values rebuilt as views into
    their rows: what Python writes into a view the compiled code reads from the table and
    back. A compiled loop takes the table, whatever the number of rows.

    Raises:
        ValueError: the values differ in structure.
    """
    shapes = {structure(v) for v in values}
    if len(shapes) != 1:
        raise ValueError(f"{len(values)} values of {len(shapes)} structures: a table's rows "
                         "have one")
    buffers = [flatten(v) for v in values]
    table = np.zeros((len(values), max(b.shape[0] for b in buffers)))
    for j, b in enumerate(buffers):
        table[j, :b.shape[0]] = b
    return table, [views(table[j], v) for j, v in enumerate(values)]


@cache
def unpacker(shape: tuple):
    """A compiled ``unpack(buf) -> (value,)`` for values of structure ``shape``, the value
    rebuilt as views into ``buf``."""
    names: dict = {"at": 0, "count": 0, "classes": {}}
    lines, expr = _unpack_source(shape, names)
    # a 1-tuple: compiled code without reference counting returns a new array view only
    # inside a tuple
    # the views are taken of a pointer, so that they own nothing: a caller with reference
    # counting then never releases the buffer's own array through them
    source = ("def unpack(whole):\n    buf = detached(whole)\n"
              + "\n".join(lines) + f"\n    return ({expr},)\n")
    scope = {"np": np, "detached": _detached, **names["classes"]}
    exec(source, scope)  # noqa: S102  (our own text, generated from the kernel's structure)
    # inlined by LLVM, not by numba's own inliner (which can drop writes through the
    # views it returns: numba issue 9778); no reference counting (the views own nothing)
    return njit(nogil=True, forceinline=True, _nrt=False)(scope["unpack"])


# ------------------------------------------------------------------ the entries


def _builtin_entry(t, xp, n, ap, p, rp, r, ratep, zp, bufp, size):
    kernel, alphas = UNPACK(carray(bufp, size))[0]  # noqa: F821  (set per structure)
    return evaluate(kernel, t, carray(xp, n), carray(ap, p), carray(rp, r),  # noqa: F821
                    carray(ratep, p), carray(zp, n), alphas)


def _user_entry(t, xp, n, ap, p, rp, r, ratep, zp, bufp, size):
    params = UNPACK(carray(bufp, size))[0]  # noqa: F821
    return FUNCTION(params, t, carray(xp, n), carray(ap, p), carray(rp, r),  # noqa: F821
                    carray(ratep, p), carray(zp, n))


def _command_entry(t, xp, n, ap, p, rp, r, ratep, zp, bufp, size):
    """u is the float at the address in params[0] (an array written from outside)."""
    address = carray(bufp, size).view(np.int64)[0]
    return carray(_as_pointer(address), 1)[0]


def command_params(command: np.ndarray) -> np.ndarray:
    """The parameters of :func:`command_entry` for ``command`` (which must outlive the
    run): its address."""
    if command.dtype != np.float64 or command.shape[0] < 1:
        raise ValueError("a command is a float64 array of at least one entry")
    return np.array([command.ctypes.data], dtype=np.int64).view(np.float64)


def _renamed(template, name: str, scope: dict):
    """``template`` under another name (numba's on-disk cache keeps functions apart by
    name) seeing ``scope`` as its globals."""
    code = template.__code__.replace(co_name=name, co_qualname=name)
    fn = type(template)(code, {**template.__globals__, **scope}, name)
    fn.__qualname__ = name
    return fn


_LOCK = threading.Lock()
_ENTRIES: dict[tuple, Any] = {}


def _digest(*parts: object) -> str:
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:16]


def _entry(key: tuple, make) -> Any:
    with _LOCK:
        if key not in _ENTRIES:
            _ENTRIES[key] = make()
        return _ENTRIES[key]


def _compiled_entry(template, name: str, scope: dict):
    return cfunc(SIGNATURE, cache=True, nogil=True)(_renamed(template, name, scope))


def command_entry():
    """The entry of a command given from outside (params[0] is u)."""
    return _entry(("command",), lambda: cfunc(SIGNATURE, cache=True, nogil=True)(
        _command_entry))


def builtin_entry(value: tuple, evaluate) -> Any:
    """The entry of a built-in law for ``value`` = (its kernel, its work buffer alphas):
    ``evaluate`` is :func:`fuzzyctl.laws.kernel.evaluate`."""
    shape = structure(value)

    def make():
        scope = {"UNPACK": unpacker(shape), "evaluate": evaluate}
        return _compiled_entry(_builtin_entry,
                               f"law_{type(value[0]).__name__}_{_digest(shape)}", scope)

    return _entry(("builtin", shape), make)


def user_entry(function, params: Any) -> Any:
    """The entry of a law of your own (:class:`fuzzyctl.laws.kernel.CompiledLaw`): its
    numba function and the structure of its parameters. Its name carries the function's
    module, name and source, so an edited law compiles anew and an unchanged one loads
    from numba's cache in any process."""
    shape = structure(params)
    py = function.py_func
    try:
        source = inspect.getsource(py)
    except (OSError, TypeError):
        source = repr(py.__code__.co_code)
    key = ("user", py.__module__, py.__qualname__, source, shape)

    def make():
        scope = {"UNPACK": unpacker(shape), "FUNCTION": function}
        return _compiled_entry(_user_entry, f"user_{py.__name__}_{_digest(*key)}", scope)

    return _entry(key, make)
