"""The compiled path (fuzzyctl.fast) against the reference path it replaces.

The compiled rollout repeats the reference rollout's floating-point operations in the same
order, so the contract (agreement to 1e-12 on x, u, z and the adaptive state) is met with
exact equality; the tests check both, so that a drift in the arithmetic is caught even
while it is still below 1e-12. Measured (MuJoCo 4.0.1, NumPy 2.4.6, numba 0.68.1): max
difference 0.0 on every array, Ex. 1 with noise and Ex. 3, 3 s each.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from fuzzyctl import fast
from fuzzyctl.backstepping import AdaptiveFuzzyBackstepping, DisturbanceBound
from fuzzyctl.callback import control_callback
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.experiment import ExperimentConfig, load_experiment
from fuzzyctl.fuzzy import FuzzyBasis, GaussianMemberships
from fuzzyctl.jet import JetSpace
from fuzzyctl.models import load_model
from fuzzyctl.mujoco_rollout import rollout_mujoco
from fuzzyctl.simulate import simulate

DURATION = 3.0
ARRAYS = ("t", "x", "y", "y_m", "u", "z", "adaptive")
RNG = np.random.default_rng(11)


def _with_noise(cfg: ExperimentConfig, variance: float = 0.001) -> ExperimentConfig:
    return dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, noise_variance=variance))


def _with_steps(cfg: ExperimentConfig, **changes) -> ExperimentConfig:
    """Change AFBC step tables: changes = {"step2": {"bound": ...}}."""
    steps = list(cfg.afbc.steps)
    for key, fields in changes.items():
        i = int(key.removeprefix("step")) - 1
        steps[i] = dataclasses.replace(steps[i], **fields)
    return dataclasses.replace(cfg, afbc=dataclasses.replace(cfg.afbc, steps=tuple(steps)))


def _ex1(**mujoco_changes) -> ExperimentConfig:
    cfg = _with_noise(load_experiment("ex1_pendulum"))
    return dataclasses.replace(cfg, mujoco=dataclasses.replace(cfg.mujoco, **mujoco_changes))


CASES = {
    # Ex. 1: cart-pole, 25 rules, input disturbance 0.01 sin 5t (the stage-time callback),
    # noise added (the file prints none).
    "ex1": lambda: _ex1(),
    # Ex. 3: arm with the motor, 25 + 125 rules, the file's noise (variance 0.001 every
    # 0.01 s), h = 0.001.
    "ex3": lambda: load_experiment("ex3_arm_tracking"),
    # held control (2 physics steps per period), the y_m' feedforward and a bound with a
    # state gain on the last step (still no derivatives needed)
    "ex1-held-feedforward-gain": lambda: _with_steps(
        dataclasses.replace(_ex1(control_period=0.02),
                            afbc=dataclasses.replace(_ex1().afbc, feedforward=True)),
        step2={"bound": DisturbanceBound(constant=0.5, gain=2.0, state=0)}),
}


@pytest.fixture(scope="module", params=list(CASES))
def pair(request):
    cfg = CASES[request.param]()
    law = cfg.build_controller("afbc")
    return fast.fast_rollout_mujoco(cfg, law, duration=DURATION), rollout_mujoco(
        cfg, law, duration=DURATION)


def test_fast_rollout_agrees_with_the_reference_to_1e_12(pair):
    got, want = pair
    assert got.success and want.success
    for name in ARRAYS:
        a, b = getattr(got, name), getattr(want, name)
        assert a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=name)


def test_fast_rollout_equals_the_reference_bit_for_bit(pair):
    """Stronger than the contract: if only this fails, an operation's order or a math
    function (NumPy's SIMD exp/tanh, libm's pow) now differs from the reference law's."""
    got, want = pair
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert got.meta == {**want.meta, "engine": "numba"}


def test_the_noise_is_on_and_the_arm_has_125_rules():
    cfg = CASES["ex3"]()
    law = cfg.build_controller("afbc")
    assert [b.n_rules if b is not None else 0 for b in law.bases] == [0, 25, 125]
    traj = fast.fast_rollout_mujoco(cfg, law, duration=0.05)
    noise = traj.y - traj.x[:, 0]
    assert np.all(noise[:10] == noise[0]) and noise[10] != noise[0]  # one sample per 0.01 s


# ------------------------------------------------------------------ what it refuses


def test_a_law_that_needs_jets_is_refused_with_the_reason():
    cfg = _with_steps(load_experiment("ex1_pendulum"),
                      step1={"bound": DisturbanceBound(constant=0.3)})
    law = cfg.build_controller("afbc")
    assert law.derivative_order == 1
    match = (r"needs no derivatives.*phi_2 contains \|d alpha_1/d x_l\| varphi_l.*"
             r"step\(s\) \[1\].*rollout_mujoco")
    with pytest.raises(ConfigError, match=match):
        fast.fast_rollout_mujoco(cfg, law, duration=0.1)
    with pytest.raises(ConfigError, match="needs no derivatives"):
        fast.CompiledAFBC(law)


def test_only_the_afbc_law_is_compiled():
    cfg = load_experiment("ex1_pendulum")
    with pytest.raises(ConfigError, match="AFBC law.*got IndirectAdaptiveFuzzy.*rollout_mujoco"):
        fast.fast_rollout_mujoco(cfg, cfg.build_controller("iafc"), duration=0.1)


def test_config_errors_are_the_reference_paths():
    cfg = load_experiment("ex1_pendulum")
    arm = load_experiment("ex3_arm_tracking")
    with pytest.raises(ConfigError, match="law is designed for order 2.*order 3"):
        fast.fast_rollout_mujoco(arm, cfg.build_controller(), duration=0.1)
    with pytest.raises(ConfigError, match=r"no \[mujoco\] table"):
        plain = load_experiment("ex2_tracking")
        fast.fast_rollout_mujoco(plain, plain.build_controller(), duration=0.1)
    with pytest.raises(ConfigError, match="duration must be finite"):
        fast.fast_rollout_mujoco(cfg, cfg.build_controller(), duration=-1.0)


def test_a_given_model_is_used_unchanged_and_needs_room_for_the_callback():
    cfg = load_experiment("ex1_pendulum")
    law = cfg.build_controller()
    plain = load_model("cartpole")
    with pytest.raises(ConfigError, match=r"nuserdata >= \d+, it has 0.*fast_model"):
        fast.fast_rollout_mujoco(cfg, law, duration=0.1, model=plain)
    model = fast.fast_model(cfg)
    assert model.opt.timestep == cfg.mujoco.timestep
    a = fast.fast_rollout_mujoco(cfg, law, duration=0.5, model=model)
    b = fast.fast_rollout_mujoco(cfg, law, duration=0.5)
    np.testing.assert_array_equal(a.x, b.x)
    finer = dataclasses.replace(cfg, mujoco=dataclasses.replace(cfg.mujoco, timestep=0.005))
    c = fast.fast_rollout_mujoco(finer, law, duration=0.5, model=model)  # a copy gets 0.005
    assert len(c) == 101 and c.meta["timestep"] == 0.005
    assert model.opt.timestep == cfg.mujoco.timestep  # the given model is never changed


# ------------------------------------------------------------------ divergence, callback


def _both(cfg: ExperimentConfig, duration: float = DURATION):
    law = cfg.build_controller("afbc")
    errors = []
    for run in (fast.fast_rollout_mujoco, rollout_mujoco):
        with pytest.raises(DivergenceError) as info:
            run(cfg, law, duration=duration)
        errors.append(info.value)
    return errors


def _same_partial(got: DivergenceError, want: DivergenceError) -> None:
    assert str(got) == str(want)
    a, b = got.trajectory, want.trajectory
    assert not a.success and a.message == b.message and len(a) == len(b)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_leaving_the_state_bound_stops_both_paths_at_the_same_sample():
    got, want = _both(_ex1(state_bound=(0.07, 100.0)))
    assert r"left |x| <=" in str(want)
    _same_partial(got, want)


def test_a_control_over_its_bound_stops_both_paths_at_the_same_sample():
    cfg = _ex1()
    cfg = dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, control_bound=0.5))
    got, want = _both(cfg)
    assert "singular or unbounded" in str(want)
    _same_partial(got, want)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # the reference z**2
def test_a_mujoco_warning_stops_both_paths_at_the_same_sample(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    cfg = _with_steps(_ex1(), step1={"k": 1e201})  # u ~ 1e200: finite, but a bad ctrl
    cfg = dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, control_bound=1e300))
    got, want = _both(cfg, duration=0.5)
    assert "mjWARN_BADCTRL" in str(want)
    _same_partial(got, want)


def test_the_previous_callback_is_back_after_a_run():
    cfg = load_experiment("ex1_pendulum")
    calls = []

    def mine(model, data):
        calls.append(1)

    with control_callback(mine):
        fast.fast_rollout_mujoco(cfg, cfg.build_controller(), duration=0.1)
        assert mujoco.get_mjcb_control() is mine
    assert mujoco.get_mjcb_control() is None
    assert calls == []  # the compiled run does not hand its own steps to it


# ------------------------------------------------------------------ the compiled pieces


@pytest.mark.parametrize("counts", [(5,), (5, 5), (5, 5, 5), (3, 4, 2), (7, 7, 7)])
def test_compiled_basis_equals_fuzzy_basis(counts):
    """Bit for bit with FuzzyBasis.jet (what the law evaluates); to 1e-15 with FuzzyBasis()
    on the memberships' range. The two log-space formulas (a max-shift per input and a
    product with 1 / sum, or one shift and a division) round log-weights differently, so
    far outside the range they differ by about |log w| * eps (1e-13 at 10x the range;
    FuzzyBasis.jet and FuzzyBasis() differ by as much)."""
    half = np.array([0.5 + j for j in range(len(counts))])
    basis = FuzzyBasis([GaussianMemberships.evenly_spaced(h, c)
                        for h, c in zip(half, counts, strict=True)])
    inside = RNG.uniform(-1.0, 1.0, size=(300, len(counts))) * half
    got = fast.fast_basis(basis, inside)
    assert got.shape == (300, basis.n_rules)
    np.testing.assert_allclose(got, basis(inside), rtol=0, atol=1.5e-15)
    far = RNG.normal(scale=4.0, size=(100, len(counts))) * half
    far[:5] *= 100.0  # every grade underflows: the max-shift keeps a partition of unity
    got_far = fast.fast_basis(basis, far)
    np.testing.assert_allclose(got_far, basis(far), rtol=0, atol=1e-12)
    np.testing.assert_allclose(got_far.sum(axis=-1), 1.0, rtol=0, atol=1e-14)
    space = JetSpace(len(counts), 0)
    for row in (*inside[:10], *far[:10]):
        jet = basis.jet(space.variables(row))
        np.testing.assert_array_equal(fast.fast_basis(basis, row[None])[0], jet.value)


def test_compiled_basis_keeps_the_batch_shape_and_checks_it():
    inputs = (GaussianMemberships.evenly_spaced(1.0),) * 2
    assert fast.fast_basis(inputs, np.zeros((3, 4, 2))).shape == (3, 4, 25)
    with pytest.raises(ValueError, match="trailing dimension of x must be 2"):
        fast.fast_basis(inputs, np.zeros((3, 3)))


@pytest.mark.parametrize("name", ["ex1_pendulum", "ex2_tracking", "ex3_arm_tracking"])
def test_compiled_law_equals_the_reference_law_bit_for_bit(name):
    law: AdaptiveFuzzyBackstepping = load_experiment(name).build_controller("afbc")
    compiled = fast.CompiledAFBC(law)
    n = law.order
    x = RNG.normal(scale=0.7, size=(300, n))
    adaptive = RNG.uniform(0.0, 2.0, size=(300, 2 * n))
    ref = RNG.normal(size=(300, 4))
    u, rate, z = compiled.batch(x, adaptive, ref)
    for b in range(300):
        want = law(0.0, x[b], adaptive[b], ref[b])
        assert u[b] == want.u
        np.testing.assert_array_equal(rate[b], want.adaptive_rate)
        np.testing.assert_array_equal(z[b], want.z)
    out = compiled(0.0, x[0], adaptive[0], ref[0])
    assert out.u == u[0] and compiled.order == n and compiled.n_adapted == law.n_adapted


def test_compiled_law_drops_into_the_analytic_simulator():
    cfg = load_experiment("ex2_tracking")
    law = cfg.build_controller("afbc")
    settings = dataclasses.replace(cfg.simulation, duration=1.0)
    args = (cfg.build_plant(), cfg.reference, np.array(cfg.x0), settings)
    want = simulate(args[0], law, *args[1:])
    got = simulate(args[0], fast.CompiledAFBC(law), *args[1:])
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


@pytest.mark.parametrize("size", [0, 1, 7, 8, 9, 25, 125, 128, 129, 300, 1000, 4099])
def test_pairwise_sum_is_numpys(size):
    a = RNG.normal(size=size) * 10.0 ** RNG.integers(-8, 8, size=size)
    assert fast._np_sum(a, size) == np.sum(a)


def test_a_long_compiled_run_does_not_grow_the_stack():
    """NumPy's loops are called with argument arrays on the stack: they must be allocated
    once per function (entry block), not per call, or a long loop overflows the stack."""
    law = load_experiment("ex1_pendulum").build_controller("afbc")
    compiled = fast.CompiledAFBC(law)
    count = 400_000  # ~1.2 million loop calls: 50 MB of stack if each call took 40 bytes
    x = np.tile([0.01, 0.0], (count, 1))
    u, _, _ = compiled.batch(x, np.tile(law.initial_adaptive_state(), (count, 1)),
                             np.zeros((count, 2)))
    assert np.all(u == u[0])


def test_the_compiled_callback_ignores_data_it_does_not_own():
    cfg = load_experiment("ex1_pendulum")
    fast._ensure_native()
    callback = fast._native["callback"].ctypes
    for model in (load_model("cartpole"), fast.fast_model(cfg)):  # no userdata; no tag
        data = mujoco.MjData(model)
        data.ctrl[:] = 1.5
        callback(model._address, data._address)
        assert np.all(data.ctrl == 1.5) and np.all(data.userdata == 0.0)


def test_runner_engines_give_the_same_trajectory_and_auto_falls_back():
    from fuzzyctl.runner import rollout

    cfg = load_experiment("ex1_pendulum", ("simulation.duration=1.0",))
    ref = rollout(cfg, backend="mujoco", engine="reference")
    for engine in ("fast", "auto"):
        other = rollout(cfg, backend="mujoco", engine=engine)
        assert other.meta.get("engine") == "numba"
        for name in ("x", "u", "z", "adaptive"):
            np.testing.assert_array_equal(getattr(other, name), getattr(ref, name))
    iafc = rollout(cfg, backend="mujoco", controller="iafc", engine="auto")
    assert iafc.meta.get("engine") != "numba" and iafc.success  # not compilable: reference
    with pytest.raises(ConfigError, match="unknown engine 'jit'"):
        rollout(cfg, backend="mujoco", engine="jit")


def test_a_sweep_run_on_the_fast_engine_records_the_reference_numbers():
    from fuzzyctl.experiment import read_experiment_data
    from fuzzyctl.sweep import execute_run

    payload = {"id": "x", "experiment_data": read_experiment_data("ex1_pendulum"),
               "backend": "mujoco", "controller": "afbc", "transient": 0.5,
               "overrides": ["simulation.duration=1.0"]}
    fast = execute_run({**payload, "engine": "fast"})
    ref = execute_run({**payload, "engine": "reference"})
    assert fast["status"] == ref["status"] == "ok"
    assert fast["metrics"] == ref["metrics"]


def test_the_fast_path_builds_the_same_model_variant_as_the_reference():
    cfg = load_experiment("ex1_pendulum", (
        "simulation.duration=1.0",
        'mujoco.overrides.bodies=[{name = "pole", mass_scale = 1.3, length_scale = 0.7}]',
        'mujoco.overrides.joints=[{name = "pole_hinge", frictionloss = 0.01}]'))
    nominal = load_experiment("ex1_pendulum", ("simulation.duration=1.0",))
    law = cfg.build_controller()
    ref = rollout_mujoco(cfg, law)
    got = fast.fast_rollout_mujoco(cfg, law)
    for name in ("x", "u", "z", "adaptive"):
        np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
    assert not np.array_equal(got.x, fast.fast_rollout_mujoco(nominal, law).x)
