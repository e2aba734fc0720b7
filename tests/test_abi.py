"""The laws' one compiled interface (fuzzyctl.laws.abi) and the loops compiled once.

The buffer layout is checked against hand-built values; a law's entry called from
compiled code against its own call (bit for bit); "compiled once" by counting the loops'
compiled signatures across laws, plants and joint counts (not by timing)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from typing import NamedTuple

import numpy as np
import pytest
from numba import njit

from fuzzyctl.laws import abi
from fuzzyctl.laws.kernel import (
    CommandKernel,
    compiled_kernel,
    evaluate,
    law_call,
)


class Inner(NamedTuple):
    counts: np.ndarray  # int64, 2-d
    flags: np.ndarray  # bool
    scale: float


class Outer(NamedTuple):
    values: np.ndarray  # float64, 1-d
    inner: Inner
    small: np.ndarray  # int32
    steps: int
    on: bool


def _outer() -> Outer:
    return Outer(np.array([1.5, -2.0, 3.25]),
                 Inner(np.arange(6, dtype=np.int64).reshape(2, 3) - 2,
                       np.array([True, False, True, True, False]), 0.125),
                 np.array([7, -8, 9], dtype=np.int32), 41, True)


def test_the_buffer_is_laid_out_as_documented():
    value = _outer()
    buf = abi.flatten(value)
    # header: values (offset, 3), counts (offset, 2, 3), flags (offset, 5), scale,
    # small (offset, 3), steps, on -> 2 + 3 + 2 + 1 + 2 + 1 + 1 = 12 slots
    assert buf[1] == 3 and list(buf[3:5]) == [2, 3] and buf[6] == 5
    assert buf[7] == 0.125 and buf[9] == 3 and buf[10] == 41 and buf[11] == 1.0
    offsets = [int(buf[0]), int(buf[2]), int(buf[5]), int(buf[8])]
    assert offsets == [12, 15, 21, 22]  # 3 doubles, 6 int64, 5 bools in 1 word, 3 int32
    assert list(buf[12:15]) == [1.5, -2.0, 3.25]
    assert list(buf[15:21].view(np.int64)) == [-2, -1, 0, 1, 2, 3]
    assert buf.shape[0] == 22 + 2  # 12 bytes of int32 padded to 2 words


def _same(a, b) -> None:
    if isinstance(a, tuple):
        assert type(a) is type(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
    else:
        assert type(a)(b) == a


def test_compiled_unpack_rebuilds_the_value_and_writes_reach_the_python_views():
    value = _outer()
    table, views = abi.pack_rows([value, value._replace(steps=3)])
    _same(value, views[0])
    unpack = abi.unpacker(abi.structure(value))

    @njit
    def read_and_write(row):
        v = unpack(row)[0]
        v.values[1] = 99.0
        v.inner.counts[1, 2] = -5
        return v.steps, v.on, v.inner.scale, v.inner.flags[3], v.small[0], v.values.sum()

    steps, on, scale, flag, small, total = read_and_write(table[1])
    assert (steps, on, scale, flag, small) == (3, True, 0.125, True, 7)
    assert total == 1.5 + 99.0 + 3.25
    assert views[1].values[1] == 99.0 and views[1].inner.counts[1, 2] == -5
    assert views[0].values[1] == -2.0  # another row: untouched
    views[0].small[0] = 70  # and the other way round
    assert read_and_write(table[0])[4] == 70
    del views
    again = abi.views(table[0], value)  # the table outlives the calls (views own nothing)
    assert again.values[0] == 1.5 and again.small[0] == 70


def test_rows_of_different_structures_are_refused():
    with pytest.raises(ValueError, match="structures"):
        abi.pack_rows([_outer(), _outer()._replace(steps=1.5)])
    with pytest.raises(TypeError, match="NamedTuples, tuples, NumPy arrays and numbers"):
        abi.flatten(({"a": 1},))


@njit
def _through_loop(law, t, x, adaptive, ref, rate, z, alphas):
    return evaluate(law, t, x, adaptive, ref, rate, z, alphas)


@pytest.mark.parametrize(("name", "controller"), [
    ("ex1_pendulum", "afbc"), ("ex1_pendulum", "iafc"), ("ex1_pendulum", "ideal"),
    ("ex3_arm_tracking", "afbc")])
def test_a_law_in_a_compiled_loop_equals_its_own_call_bit_for_bit(name, controller):
    """The entry called from compiled code (as the loops call it) and from Python (the
    law's ``__call__``, which tests/test_laws_reference.py checks against the NumPy
    reference of each law); with its buffer written from the kernel's arrays."""
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.sim.analytic import reference_order

    config = load_experiment(name)
    law = config.build_controller(controller)
    call = law_call(compiled_kernel(law))
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = np.asarray(config.x0, float) + rng.normal(0, 0.05, len(config.x0))
        adaptive = law.initial_adaptive_state()
        adaptive = adaptive + rng.uniform(0, 0.1, adaptive.shape[0])
        ref = rng.normal(0, 0.2, reference_order(law) + 1)
        rate, z = np.zeros(adaptive.shape[0]), np.zeros(len(x))
        u = _through_loop(call, 0.7, x, adaptive, ref, rate, z, np.zeros(1))
        own = law(0.7, x, adaptive, ref)
        assert u == own.u and np.array_equal(rate, own.adaptive_rate)
        assert np.array_equal(z, own.z)


def test_a_command_is_read_where_it_is_written():
    command = np.array([0.0])
    call = law_call(CommandKernel(command))
    for value in (1.25, -3.0):
        command[0] = value
        out = _through_loop(call, 0.0, np.zeros(2), np.zeros(0), np.zeros(3), np.zeros(0),
                            np.zeros(2), np.zeros(1))
        assert out == value


def _signatures(dispatcher) -> int:
    """Compiled signatures, less those of the law at RK4's stages (``law_at = "stages"``:
    the loop's last argument, its stage work, not None; a variant another test compiles)."""
    from numba import types

    return sum(1 for sig in dispatcher.signatures
               if not (len(sig) > 20 and not isinstance(sig[-1], types.NoneType)))


def test_every_law_plant_and_joint_count_runs_in_one_compiled_loop(tmp_path):
    """One loop signature for the analytic simulator and one for the compiled MuJoCo
    engine, whatever the law (AFBC on floats and on jets, IAFC, ideal), the plant and the
    number of joints (1, 2, 6)."""
    import dataclasses

    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import rollout_mujoco
    from fuzzyctl.sim import analytic
    from fuzzyctl.sim.mujoco import compiled

    for name, controller in (("ex1_pendulum", "afbc"), ("ex1_pendulum", "iafc"),
                             ("ex1_pendulum", "ideal"), ("ex2_tracking", "afbc"),
                             ("ex3_arm_tracking", "afbc")):
        config = load_experiment(name)
        law = config.build_controller(controller)
        analytic.simulate(config.build_plant(), law, config.reference, config.x0,
                          dataclasses.replace(config.simulation, duration=0.05))
        if name != "ex2_tracking":
            rollout_mujoco(config, law, duration=0.05, engine="compiled")
    for name in ("robots/two_link_arm", "robots/jaco_arm"):
        config = load_experiment(name)
        rollout_mujoco(config, config.build_controller("afbc"), duration=0.02,
                       engine="compiled")
    assert _signatures(analytic._SIMULATE) == 1
    assert _signatures(compiled._COMPILED) == 1


USER_LAW = '''
import numpy as np
from numba import njit
from fuzzyctl.laws.kernel import CompiledLaw, law_call
from fuzzyctl.laws import abi

@njit(cache=True)
def pd_kernel(params, t, x, adaptive, ref, rate, z):
    z[0] = x[0] - ref[0]
    z[1] = x[1] - ref[1]
    return -params[0] * z[0] - params[1] * z[1]

entry = abi.user_entry(pd_kernel, np.array([2.0, 3.0]))
call = law_call(CompiledLaw(pd_kernel, np.array([2.0, 3.0])))
z = np.zeros(2)
u = abi.call_from_python(call, 0.0, np.array([1.0, 0.5]), np.zeros(0), np.zeros(3),
                         np.zeros(0), z)
print(entry.cache_hits, u)
'''


def test_a_users_compiled_law_is_loaded_from_the_disk_cache_by_another_process(tmp_path):
    (tmp_path / "user_law.py").write_text(textwrap.dedent(USER_LAW))
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    outs = [subprocess.run([sys.executable, str(tmp_path / "user_law.py")], env=env,
                           capture_output=True, text=True, check=True).stdout.split()
            for _ in range(2)]
    assert [o[0] for o in outs] == ["0", "1"]  # compiled, then loaded
    assert float(outs[1][1]) == -2.0 * 1.0 - 3.0 * 0.5
