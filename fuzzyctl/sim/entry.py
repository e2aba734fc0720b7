"""A C entry point into a running compiled loop, for MuJoCo's ``mjcb_control``.

The compiled engine's callback (:func:`fuzzyctl.sim.mujoco.native._staged_callback`) is one
``cfunc`` for every run; with the law at RK4's stages it must run the law the loop was
compiled for, on that loop's arrays. :func:`entry_point`, called inside the compiled loop,
compiles ``fn(value, now)`` for the type of ``value`` (a NamedTuple of the loop's law, plan,
state and MjData arrays) into the loop itself, and returns the address of a C function
``void(void *value, double now)`` calling it and the address of a copy of ``value`` in the
loop's stack frame: both valid while that call of the loop runs (the loop stores them in
the run's ``data.userdata`` and clears them when it returns). :func:`call_entry` calls
them from the cfunc. numba's on-disk cache keeps the entry with the loop.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

_BYTE_POINTER = ir.IntType(8).as_pointer()
_ENTRY = ir.FunctionType(ir.VoidType(), [_BYTE_POINTER, ir.DoubleType()])


def entry_point_for(fn):
    """An intrinsic ``entry_point(value) -> (function address, value address)`` for the
    plain Python function ``fn(value, now)`` (module docstring)."""

    @intrinsic
    def entry_point(typingctx, value):
        sig = types.UniTuple(types.intp, 2)(value)

        def codegen(context, builder, sig, args):
            inner = types.void(sig.args[0], types.float64)
            compiled = context.compile_subroutine(builder, fn, inner)
            module = builder.module
            callee = cgutils.get_or_insert_function(
                module, context.call_conv.get_function_type(inner.return_type, inner.args),
                compiled.fndesc.llvm_func_name)
            name = "fuzzyctl_entry." + compiled.fndesc.llvm_func_name
            wrapper = module.globals.get(name)
            if wrapper is None:
                wrapper = ir.Function(module, _ENTRY, name)
                wrapper.linkage = "internal"
                body = ir.IRBuilder(wrapper.append_basic_block())
                typed = body.bitcast(wrapper.args[0],
                                     context.get_value_type(sig.args[0]).as_pointer())
                context.call_conv.call_function(body, callee, inner.return_type, inner.args,
                                                [body.load(typed), wrapper.args[1]])
                body.ret_void()
            slot = cgutils.alloca_once(builder, context.get_value_type(sig.args[0]))
            builder.store(args[0], slot)
            intp = context.get_value_type(types.intp)
            return context.make_tuple(builder, sig.return_type, [
                builder.ptrtoint(wrapper, intp), builder.ptrtoint(slot, intp)])

        return sig, codegen

    return entry_point


@intrinsic
def call_entry(typingctx, function, value, now):
    """Call the C function at address ``function`` with (``value``, ``now``)."""
    sig = types.void(types.intp, types.intp, types.float64)

    def codegen(context, builder, sig, args):
        target = builder.inttoptr(args[0], _ENTRY.as_pointer())
        builder.call(target, [builder.inttoptr(args[1], _BYTE_POINTER), args[2]])
        return context.get_dummy_value()

    return sig, codegen
