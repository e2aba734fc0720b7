"""The one place that touches MuJoCo's process-global control callback (``mjcb_control``).

MuJoCo calls ``mjcb_control(model, data)`` once per Euler / implicit ``mj_step``, four
times per RK4 ``mj_step`` (the first at the start-of-step state, then at the stage times
t + h/2, t + h/2, t + h, with ``data.time`` set to them), and once in every ``mj_forward``
and ``mj_step1``. An exception raised by the callback propagates out of that MuJoCo call.

The callback is one global for the whole process (not per model, not per thread), so it is
only ever set through :func:`control_callback`, which puts the previous one back however
its body ends::

    model = load_model("cartpole")          # compile FIRST ...
    with control_callback(my_callback):     # ... then install
        mujoco.mj_step(model, data)

Compile before entering. Compiling a model (``MjSpec.compile``, ``MjModel.from_xml_path``,
:func:`fuzzyctl.plants.mujoco.models.load_model`) while a Python callback is installed fails with
``engine error: Python exception raised``: MuJoCo runs ``mj_forward`` on the new model
during compilation and the callback cannot be handed a model Python does not know yet.
If you must compile (or step a model the callback is not meant for) inside the body,
suspend the callback for that part with :func:`callbacks_suspended`::

    with control_callback(my_callback):
        ...
        with callbacks_suspended():         # no callback here; my_callback comes back
            variant = spec.compile()

:func:`control_callback` is not thread-safe: two threads stepping MuJoCo with different
callbacks would share the one global whatever this module does. A callback that is safe
for every model and data (compiled, it ignores the data that are not its own and never
raises), such as the compiled engine's, is installed instead with
:func:`shared_callback`: threads share it, it stays while any of them runs, and
:func:`callbacks_suspended` leaves it in place (a model compiles fine under it) where it suspends
any other callback.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import mujoco

ControlCallback = Callable[[mujoco.MjModel, mujoco.MjData], None]


@contextmanager
def control_callback(fn: ControlCallback | None) -> Iterator[ControlCallback | None]:
    """Install ``fn`` as MuJoCo's control callback for the body; ``None`` suspends it.

    Yields the callback that was installed before (None if there was none), so that ``fn``
    can hand it the calls that are not meant for it. On exit, normal or by any exception
    (raised in the body or propagated out of ``mj_step`` from ``fn``), that previous
    callback is installed again.

    Models must be compiled before entering (see the module docstring).
    """
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(fn)
    try:
        yield previous
    finally:
        mujoco.set_mjcb_control(previous)


_LOCK = threading.RLock()
_SHARED: dict = {"fn": None, "users": 0, "previous": None}


@contextmanager
def shared_callback(fn: ControlCallback) -> Iterator[None]:
    """Install ``fn``, a callback safe for every model and data, for the body; threads
    entering with the same ``fn`` share it, and the callback from before the first comes
    back when the last leaves.

    Raises:
        RuntimeError: another shared callback is installed.
    """
    with _LOCK:
        if _SHARED["users"] == 0:
            _SHARED["previous"] = mujoco.get_mjcb_control()
            _SHARED["fn"] = fn
            mujoco.set_mjcb_control(fn)
        elif _SHARED["fn"] is not fn:
            raise RuntimeError("another shared control callback is installed")
        _SHARED["users"] += 1
    try:
        yield
    finally:
        with _LOCK:
            _SHARED["users"] -= 1
            if _SHARED["users"] == 0:
                mujoco.set_mjcb_control(_SHARED["previous"])
                _SHARED["fn"] = _SHARED["previous"] = None


@contextmanager
def callbacks_suspended() -> Iterator[None]:
    """Around a model compilation or a forward of a model no callback is meant for: any
    callback suspended, except a shared one (safe for every model, and other threads' runs
    need it)."""
    with _LOCK:
        if _SHARED["users"] > 0:
            yield
        else:
            with control_callback(None):
                yield
