"""The disturbance library (fuzzyctl.sim.disturbance): each kind's statistics or shape, a
push's momentum change on a free body (impulse / mass, by hand), the dynamics entry of the
analytic cart-pole against a torque on MuJoCo's pole, seeds, bad names, sweep axes, and
Ex. 1's two readings of u + Delta."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from fuzzyctl.config.spec import check_run, load_experiment
from fuzzyctl.errors import ConfigError
from fuzzyctl.plants.analytic import CartPole
from fuzzyctl.plants.mujoco.models import model_path
from fuzzyctl.runner import rollout, rollout_mujoco
from fuzzyctl.sim.analytic import simulate
from fuzzyctl.sim.disturbance import (
    DYNAMICS,
    INPUT,
    OUTPUT,
    Disturbance,
    apply_wrenches,
    input_value,
    pack,
    total,
)
from fuzzyctl.sweep.spec import load_sweep

H = 0.01
STEPS = 40_000  # samples for the statistics: 4 sigma of a mean is 0.02 std


def values(d: Disturbance, entry: int, *, steps: int = STEPS, seed: int = 0,
           h: float = H) -> np.ndarray:
    """The disturbance at every sample k (at t_k), through the kernels."""
    plan = pack((d,), h=h, steps=steps, seed=seed, order=2, body_id=lambda name: 1)
    return np.array([total(plan, entry, 0, k, k * h) for k in range(steps + 1)])


# ------------------------------------------------------------------ kinds


def test_white_noise_has_its_mean_and_variance_and_a_new_draw_every_step():
    v = values(Disturbance(kind="white", entry="output", mean=0.3, std=0.5), OUTPUT)
    assert abs(v.mean() - 0.3) < 4 * 0.5 / math.sqrt(v.size)
    assert abs(v.var() / 0.25 - 1) < 4 * math.sqrt(2 / v.size)
    assert np.all(np.diff(v) != 0)
    lag = np.corrcoef(v[1:], v[:-1])[0, 1]  # white: no correlation between steps
    assert abs(lag) < 4 / math.sqrt(v.size)


def test_uniform_noise_stays_in_its_interval_with_its_mean_and_variance():
    v = values(Disturbance(kind="uniform", low=-1.0, high=3.0), INPUT)
    assert v.min() >= -1.0 and v.max() <= 3.0
    assert v.min() < -0.99 and v.max() > 2.99  # fills it
    sd = 4 / math.sqrt(12)
    assert abs(v.mean() - 1.0) < 4 * sd / math.sqrt(v.size)
    assert abs(v.var() / sd**2 - 1) < 0.05


@pytest.mark.parametrize("distribution", ["gaussian", "uniform"])
def test_held_noise_is_constant_over_each_period_and_new_after(distribution):
    d = Disturbance(kind="held", distribution=distribution, period=0.05, mean=1.0, std=2.0,
                    low=-1.0, high=1.0, start=0.02)
    v = values(d, INPUT, steps=10_000)
    assert np.all(v[:2] == 0)  # before start
    blocks = v[2:2 + 5 * 1999].reshape(-1, 5)  # 5 steps per 0.05 s period
    assert np.all(blocks == blocks[:, :1])
    assert np.all(np.diff(blocks[:, 0]) != 0)
    if distribution == "gaussian":
        assert abs(blocks[:, 0].std() - 2.0) < 0.15
    else:
        assert blocks.min() >= -1 and blocks.max() <= 1


def test_step_is_zero_before_its_start_its_value_on_its_window_and_zero_after():
    v = values(Disturbance(kind="step", value=-2.5, start=0.5, stop=1.25), INPUT, steps=200)
    t = np.arange(201) * H
    expected = np.where((t >= 0.5 - 1e-9) & (t < 1.25 - 1e-9), -2.5, 0.0)
    np.testing.assert_array_equal(v, expected)


def test_an_impulse_integrates_to_its_impulse_over_its_duration():
    for duration, steps in ((None, 1), (0.05, 5)):
        v = values(Disturbance(kind="impulse", impulse=0.8, start=0.3, duration=duration),
                   INPUT, steps=100)
        on = np.nonzero(v)[0]
        np.testing.assert_array_equal(on, np.arange(30, 30 + steps))
        assert math.isclose(v.sum() * H, 0.8, rel_tol=1e-12)


def test_periodic_is_the_sine_sum_at_every_time_asked():
    d = Disturbance(kind="periodic", amplitudes=(0.5, 0.2), frequencies=(3.0, 7.0),
                    phases=(0.1, -1.0), offset=0.25, start=0.1)
    plan = pack((d,), h=H, steps=100, seed=0, order=2)
    for k, t in ((5, 0.05), (20, 0.2), (20, 0.205), (60, 0.6075)):
        hand = 0.25 + 0.5 * math.sin(3 * t + 0.1) + 0.2 * math.sin(7 * t - 1.0)
        expected = hand if k >= 10 else 0.0
        assert math.isclose(input_value(plan, k, t), expected, rel_tol=0, abs_tol=1e-15)


def test_several_disturbances_add_up_each_on_its_own_entry():
    ds = (Disturbance(kind="step", value=1.0), Disturbance(kind="step", value=0.25),
          Disturbance(kind="step", entry="output", value=7.0),
          Disturbance(kind="step", entry="output", state=1, value=-3.0))
    plan = pack(ds, h=H, steps=10, seed=0, order=2)
    assert total(plan, INPUT, 0, 3, 0.03) == 1.25
    assert total(plan, OUTPUT, 0, 3, 0.03) == 7.0
    assert total(plan, OUTPUT, 1, 3, 0.03) == -3.0


def test_a_wrench_goes_to_its_body_along_its_direction():
    ds = (Disturbance(kind="step", entry="dynamics", value=2.0, body="b", direction=(0, 1, 0)),
          Disturbance(kind="step", entry="dynamics", value=3.0, body="b", torque=True,
                      direction=(0, 0, -1)))
    plan = pack(ds, h=H, steps=10, seed=0, order=2, body_id=lambda name: 2)
    xfrc = np.full((3, 6), 9.0)  # an old push on body 2 is replaced, body 1 left alone
    apply_wrenches(plan, 1, 0.01, xfrc)
    np.testing.assert_array_equal(xfrc[2], [0, 2, 0, 0, 0, -3])
    np.testing.assert_array_equal(xfrc[1], [9.0] * 6)
    assert plan.rows[0, 0] == DYNAMICS


def test_bad_disturbances_are_refused_naming_the_key():
    with pytest.raises(ConfigError, match="std is not a key of a step disturbance"):
        Disturbance(kind="step", std=1.0)
    with pytest.raises(ConfigError, match="held disturbance needs period"):
        Disturbance(kind="held", std=1.0)
    with pytest.raises(ConfigError, match="body is not a key .* on the input"):
        Disturbance(kind="step", body="pole")
    with pytest.raises(ConfigError, match=r"state 2 is outside the plant's 2 states"):
        pack((Disturbance(kind="step", entry="output", state=2),), h=H, steps=1, seed=0,
             order=2)
    with pytest.raises(ConfigError, match="period 0.015 must be a whole multiple"):
        pack((Disturbance(kind="held", period=0.015),), h=H, steps=1, seed=0, order=2)


# ------------------------------------------------------------------ seeds


def test_seeds_reproduce_and_differ():
    d = Disturbance(kind="white", std=1.0)
    a, b, c = (values(d, INPUT, steps=50, seed=s) for s in (3, 3, 4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    own = dataclasses.replace(d, seed=11)  # its own seed: the run's seed does not move it
    np.testing.assert_array_equal(values(own, INPUT, steps=50, seed=3),
                                  values(own, INPUT, steps=50, seed=4))


def test_the_legacy_measurement_noise_is_the_held_gaussian_it_always_was():
    """simulation.noise_variance is drawn from default_rng(seed), one draw per noise period,
    exactly as before the library (so the paper's tables do not move)."""
    plan = pack((), h=H, steps=20, seed=5, order=2, noise_variance=0.04, noise_steps=2)
    v = [total(plan, OUTPUT, 0, k, k * H) for k in range(21)]
    draws = np.random.default_rng(5).normal(0.0, 0.2, size=11)
    np.testing.assert_array_equal(v, np.repeat(draws, 2)[:21])


# ------------------------------------------------------------------ in the loops


def ex1(*overrides: str, duration: float = 1.0):
    cfg = load_experiment("ex1_pendulum", (f"simulation.duration={duration}", *overrides))
    return cfg


def _disturbances(*tables: str) -> str:
    return f"simulation.disturbances=[{', '.join(tables)}]"


def test_output_noise_is_what_the_law_sees_not_the_state():
    cfg = ex1(_disturbances('{kind="white", entry="output", std=0.01, seed=2}'))
    traj = rollout(cfg, backend="analytic")
    expected = values(Disturbance(kind="white", entry="output", std=0.01, seed=2), OUTPUT,
                      steps=100)
    np.testing.assert_allclose(traj.y - traj.x[:, 0], expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("engine", ["compiled", "callback"])
def test_an_input_step_reaches_the_actuator(engine):
    cfg = ex1(_disturbances('{kind="step", value=0.5, start=0.2}'), "mujoco.input_disturbance={}")
    traj = rollout(cfg, backend="mujoco", engine=engine)
    added = traj.actuator_force - traj.u
    t = traj.t[:-1]
    np.testing.assert_allclose(added[:-1], np.where(t >= 0.2 - 1e-9, 0.5, 0.0), atol=1e-12)


@pytest.mark.parametrize("experiment", ["ex1_pendulum", "ex3_arm_tracking"])
def test_both_engines_run_every_entry_at_once_bit_for_bit(experiment):
    """One disturbance implementation: the compiled engine (no Python per step) and the
    callback engine give the same trajectory with all three entries and a periodic input
    at the stages (Ex. 3: with the motor at RK4's stages)."""
    body = "pole" if experiment == "ex1_pendulum" else "link"
    cfg = load_experiment(experiment, ("simulation.duration=0.5", _disturbances(
        '{kind="periodic", amplitudes=[0.3], frequencies=[9.0], start=0.1}',
        '{kind="uniform", low=-0.2, high=0.4}', '{kind="held", entry="output", std=0.01, '
        'period=0.02}', f'{{kind="impulse", entry="dynamics", body="{body}", impulse=0.05, '
        'start=0.2, duration=0.02}', f'{{kind="white", entry="dynamics", body="{body}", '
        'std=0.5, torque=true, direction=[0, 1, 0]}')))
    law = cfg.build_controller()
    compiled = rollout_mujoco(cfg, law, engine="compiled")
    callback = rollout_mujoco(cfg, law, engine="callback")
    assert compiled.meta["engine"] == "compiled" and compiled.success
    for name in ("x", "y", "u", "qpos", "actuator_force"):
        np.testing.assert_array_equal(getattr(compiled, name), getattr(callback, name))


def _with_ball(mass: float = 2.0, izz: float = 0.05) -> mujoco.MjModel:
    """The Ex. 1 cart-pole with a free ball beside it that touches nothing."""
    xml = model_path("cartpole").read_text().replace("</worldbody>", f"""
    <body name="ball" pos="0 2 1"><freejoint name="ball_free"/>
      <inertial pos="0 0 0" mass="{mass}" diaginertia="0.1 0.1 {izz}"/>
      <geom type="sphere" size="0.1" contype="0" conaffinity="0"/></body></worldbody>""")
    model = mujoco.MjModel.from_xml_string(xml)
    model.opt.timestep = H
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    return model


@pytest.mark.parametrize("engine", ["compiled", "callback"])
def test_a_push_changes_a_free_bodys_momentum_by_its_impulse(engine):
    """A 0.3 N s push along x at t = 0.1 s on a free 2 kg ball: its velocity jumps by
    impulse / mass = 0.15 m/s (by hand), and it was at rest before."""
    model = _with_ball()
    cfg = ex1(_disturbances('{kind="impulse", entry="dynamics", impulse=0.3, start=0.1, '
                            'body="ball", direction=[1, 0, 0]}'),
              "mujoco.input_disturbance={}", duration=0.3)
    traj = rollout_mujoco(cfg, cfg.build_controller(), model=model, engine=engine)
    adr = model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "ball_free")]
    x = traj.qpos[:, adr]
    velocity = np.diff(x) / H
    np.testing.assert_allclose(velocity[:10], 0.0, atol=1e-15)
    np.testing.assert_allclose(velocity[11:], 0.3 / 2.0, rtol=1e-10)
    assert math.isclose(velocity[10], 0.3 / 2.0 / 2, rel_tol=1e-10)  # the push's own step


def test_a_torque_push_spins_a_free_body_by_impulse_over_inertia():
    model = _with_ball(izz=0.05)
    cfg = ex1(_disturbances('{kind="impulse", entry="dynamics", impulse=0.02, start=0.05, '
                            'body="ball", torque=true, direction=[0, 0, 1]}'),
              "mujoco.input_disturbance={}", duration=0.2)
    spin = []
    jnt = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "ball_free")
    dof = model.jnt_dofadr[jnt]
    rollout_mujoco(cfg, cfg.build_controller(), model=model, engine="callback",
                   on_step=lambda m, d, k: spin.append(float(d.qvel[dof + 5])))
    assert spin[3] == 0.0
    np.testing.assert_allclose(spin[6:], 0.02 / 0.05, rtol=1e-10)


def test_unknown_body_names_are_refused_listing_the_bodies():
    cfg = ex1(_disturbances('{kind="impulse", entry="dynamics", impulse=1.0, body="mast"}'))
    with pytest.raises(ConfigError, match="body 'mast': no such body; bodies: 'cart', 'pole'"):
        check_run(cfg, "mujoco")
    with pytest.raises(ConfigError, match="needs body = one of 'cart', 'pole'"):
        check_run(ex1(_disturbances('{kind="step", entry="dynamics", value=1.0}')), "mujoco")


def test_a_torque_on_the_pole_is_the_analytic_cartpoles_generalised_force():
    """The analytic dynamics entry, x_2' += Q / (m l^2 (4/3 - m cos^2 x_1 / (m_c + m))),
    against a second model of the physics: MuJoCo's pole pushed by a torque about its hinge
    axis (-y), the cart free. With u held (zoh) they agree to round-off."""
    push = ('{kind="step", entry="dynamics", value=0.05, start=0.3, stop=0.8, body="pole", '
            'torque=true, direction=[0, -1, 0]}')
    cfg = ex1(_disturbances(push), duration=1.5)
    law = cfg.build_controller()
    mj = rollout_mujoco(cfg, law)
    settings = dataclasses.replace(cfg.simulation, step=cfg.mujoco.timestep, mode="zoh")
    an = simulate(cfg.build_plant(), law, cfg.reference, np.array(cfg.x0), settings)
    free = simulate(cfg.build_plant(), law, cfg.reference, np.array(cfg.x0),
                    dataclasses.replace(settings, disturbances=()))
    assert np.max(np.abs(mj.x - an.x)) < 1e-12
    assert np.max(np.abs(free.x - an.x)) > 1e-4  # the push moved it


# ------------------------------------------------------------------ sweeps, Ex. 1's readings


def test_a_disturbance_parameter_is_a_sweep_axis():
    sweep = load_sweep({
        "experiment": "ex1_pendulum", "backend": "mujoco", "controllers": ["afbc"],
        "overrides": ["simulation.duration=1.0", _disturbances(
            '{kind="impulse", entry="dynamics", impulse=0.1, start=0.5, body="pole"}')],
        "grid": {"simulation.disturbances.0.impulse": [0.1, 0.4]}})
    assert [run.axes for run in sweep.runs] == [
        {"simulation.disturbances.0.impulse": 0.1}, {"simulation.disturbances.0.impulse": 0.4}]
    with pytest.raises(ConfigError, match="unknown config key simulation.disturbances.0.force"):
        load_sweep({"experiment": "ex1_pendulum", "overrides": [_disturbances(
            '{kind="step"}')], "grid": {"simulation.disturbances.0.force": [1.0]}})


def test_ex1_disturbance_enters_with_the_cart_force_or_on_x2_directly():
    """D_2 = g_2 Delta (with the force, the default) or Delta (on x_2'), Delta = 0.01 sin 5t;
    g_2 = cos x_1 / (m_c + m) / (l (4/3 - m cos^2 x_1 / (m_c + m))) by hand."""
    x, t = np.array([0.3, -0.2]), 0.7
    delta = 0.01 * math.sin(5 * t)
    c = math.cos(0.3)
    g2 = c / 1.1 / (0.5 * (4 / 3 - 0.1 * c * c / 1.1))
    bare = CartPole(disturbance_amplitude=0.0).dynamics(t, x, 2.0)
    force = CartPole().dynamics(t, x, 2.0)
    direct = CartPole(disturbance_entry="x2").dynamics(t, x, 2.0)
    assert math.isclose(force[1] - bare[1], g2 * delta, rel_tol=1e-12)
    assert math.isclose(direct[1] - bare[1], delta, rel_tol=1e-12)
    with pytest.raises(ConfigError, match=r"disturbance_entry must be one of \['force', 'x2'\]"):
        load_experiment("ex1_pendulum", ('plant_params.disturbance_entry="cart"',))
