"""Closed-loop behaviour of the analytic examples, baselines and the simulator contract."""

import numpy as np
import pytest

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.sim.analytic import SimulationSettings, simulate
from fuzzyctl.sim.trajectory import Trajectory

# The largest steps at which the paper's gains stay bounded with the output noise (the
# printed 0.01 s diverges for Ex. 2 and 3; see the IAE table), noise held 0.01 s as printed.
STABLE = {
    "ex1_pendulum": (),
    "ex2_tracking": ("simulation.step=0.005", "simulation.noise_period=0.01"),
    "ex2_regulation": ("simulation.step=0.005", "simulation.noise_period=0.01"),
    "ex3_arm_tracking": ("simulation.step=0.002", "simulation.noise_period=0.01"),
    "ex3_arm_regulation": ("simulation.step=0.002", "simulation.noise_period=0.01"),
}


def run(name: str, *overrides: str, controller: str | None = None) -> Trajectory:
    cfg = load_experiment(name, STABLE[name] + overrides)
    return simulate(cfg.build_plant(), cfg.build_controller(controller), cfg.reference,
                    np.array(cfg.x0), cfg.simulation)


@pytest.mark.parametrize("name", sorted(STABLE))
def test_paper_controller_keeps_every_signal_bounded(name):
    traj = run(name, "simulation.duration=6.0")
    assert traj.success
    late = traj.t >= 3.0
    # Theorem 5.1: uniformly ultimately bounded; the tracking error settles in a small
    # neighbourhood (the noise std is 0.03 rad, the references' amplitudes 0.1 to 0.8 rad).
    assert np.max(np.abs(traj.error[late])) < 0.25
    assert np.all(np.isfinite(traj.adaptive))
    fuzzy = np.abs(traj.adaptive).max(axis=0)
    assert np.all(fuzzy < 500.0), fuzzy
    # sigma-modification: estimates stay near their nominal values' scale, never negative
    # far (psi, thetahat start at psi0, theta0 >= 0 and their rates are positive when small).
    assert np.all(traj.adaptive > -1e-9)


def test_same_seed_same_numbers_other_seed_other_noise():
    a = run("ex2_tracking", "simulation.duration=1.0", "simulation.seed=3")
    b = run("ex2_tracking", "simulation.duration=1.0", "simulation.seed=3")
    c = run("ex2_tracking", "simulation.duration=1.0", "simulation.seed=4")
    for field in ("x", "y", "u", "adaptive"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.y, c.y)


def test_noise_enters_only_what_the_controller_measures():
    traj = run("ex2_tracking", "simulation.duration=2.0")
    noise = traj.y - traj.x[:, 0]
    assert np.std(noise) == pytest.approx(np.sqrt(0.001), rel=0.15)  # variance 0.001
    # held for 0.01 s = 2 steps of 0.005 s: consecutive pairs are equal
    np.testing.assert_allclose(noise[0:-1:2], noise[1::2], rtol=0, atol=1e-15)


def test_ideal_backstepping_obeys_its_lyapunov_bound():
    # Without D and noise, V = |z|^2 / 2 has V' = -sum k_i z_i^2 <= -2 k_min V.
    cfg = load_experiment("ex2_regulation", ("plant_params.disturbance_scale=0.0",
                                             "simulation.noise_variance=0.0",
                                             "simulation.duration=3.0"))
    traj = simulate(cfg.build_plant(), cfg.build_controller("ideal"), cfg.reference,
                    np.array(cfg.x0), cfg.simulation)
    norm = np.linalg.norm(traj.z, axis=1)
    bound = norm[0] * np.exp(-min(cfg.ideal.gains) * traj.t)
    assert np.all(norm <= bound * (1 + 1e-6) + 1e-12)
    assert norm[-1] < 1e-4


def test_ideal_backstepping_tracks_the_arm_reference_exactly_without_disturbance():
    cfg = load_experiment("ex3_arm_tracking", ("simulation.noise_variance=0.0",
                                               "simulation.duration=4.0"))
    traj = simulate(cfg.build_plant(), cfg.build_controller("ideal"), cfg.reference,
                    np.array(cfg.x0), cfg.simulation)
    norm = np.linalg.norm(traj.z, axis=1)
    assert np.all(norm <= norm[0] * np.exp(-4.0 * traj.t) * (1 + 1e-5) + 1e-9)


def test_iafc_has_fifty_parameters_and_projection_keeps_ghat_positive():
    cfg = load_experiment("ex1_pendulum", ("iafc.projection=true", "iafc.seed=5",
                                           "simulation.duration=3.0"))
    law = cfg.build_controller("iafc")
    assert law.n_adapted == 50 and cfg.build_controller("afbc").n_adapted == 2
    traj = simulate(cfg.build_plant(), law, cfg.reference, np.array(cfg.x0), cfg.simulation)
    theta_g = traj.adaptive[:, 25:]
    # continuous-time projection under RK4: may dip below epsilon by O(h^2) between checks
    assert np.all(theta_g >= 0.1 - 1e-5)


def test_iafc_without_projection_can_become_singular_and_keeps_the_partial_run():
    # seed 5 draws a ghat that crosses zero within a second (no projection, as in the paper)
    cfg = load_experiment("ex1_pendulum", ("iafc.seed=5", "simulation.duration=5.0"))
    with pytest.raises(DivergenceError) as info:
        simulate(cfg.build_plant(), cfg.build_controller("iafc"), cfg.reference,
                 np.array(cfg.x0), cfg.simulation)
    partial = info.value.trajectory
    assert not partial.success and 0 < len(partial) < 500
    assert np.all(np.isfinite(partial.x))
    assert partial.message


def test_trajectory_round_trips_through_npz(tmp_path):
    traj = run("ex1_pendulum", "simulation.duration=0.5")
    traj.meta = {"example": "ex1_pendulum"}
    path = traj.save(tmp_path / "run.npz")
    back = Trajectory.load(path)
    for field in ("t", "x", "y", "y_m", "u", "z", "adaptive"):
        np.testing.assert_array_equal(getattr(back, field), getattr(traj, field))
    assert back.meta == traj.meta and back.success
    assert not list(tmp_path.glob("*.tmp"))


def test_metrics_iae_two_ways():
    t = np.arange(0, 1.0 + 1e-9, 0.005)
    e = np.full_like(t, 0.1)
    traj = Trajectory(t=t, x=np.column_stack([e, 0 * e]), y=e, y_m=0 * e, u=0 * e,
                      z=np.zeros((len(t), 2)), adaptive=np.zeros((len(t), 0)))
    m = compute_metrics(traj, transient=0.5)
    assert m["iae"] == pytest.approx(0.1)  # integral of 0.1 over 1 s
    assert m["iae_sum"] == pytest.approx(0.1 * 101)  # 101 samples on the 0.01 s grid
    # a coarser step (0.02 s, dm_control's pendulum) keeps the 0.01 s grid: still 101
    # terms, each 0.02 s sample counted for the grid points it covers
    t = np.arange(0, 1.0 + 1e-9, 0.02)
    e = np.full_like(t, 0.1)
    coarse = Trajectory(t=t, x=np.column_stack([e, 0 * e]), y=e, y_m=0 * e, u=0 * e,
                        z=np.zeros((len(t), 2)), adaptive=np.zeros((len(t), 0)))
    assert compute_metrics(coarse, transient=0.5)["iae_sum"] == pytest.approx(0.1 * 101)


def test_zoh_holds_u_over_the_control_period():
    cfg = load_experiment("ex1_pendulum", ("simulation.duration=0.2", "simulation.step=0.005",
                                           "simulation.mode=\"zoh\"",
                                           "simulation.control_period=0.02"))
    traj = simulate(cfg.build_plant(), cfg.build_controller(), cfg.reference,
                    np.array(cfg.x0), cfg.simulation)
    u = traj.u[:-1].reshape(-1, 4)
    assert np.all(u == u[:, :1]) and not np.all(u == u[0, 0])


def test_bad_settings_and_names_give_clear_errors():
    with pytest.raises(ConfigError, match="whole multiple"):
        SimulationSettings(duration=1.0, step=0.01, mode="zoh", control_period=0.015)
    with pytest.raises(ConfigError, match="unknown experiment 'ex9'.*available: ex1_pendulum"):
        load_experiment("ex9")
    with pytest.raises(ConfigError, match="step must be finite and > 0"):
        load_experiment("ex1_pendulum", ("simulation.step=-0.01",))


def test_iafc_gains_make_the_printed_p_a_lyapunov_solution():
    # u = (-fhat + y_m'' + k_2 e + k_1 e') / ghat with k = (k_1, k_2) = (2, 1) as printed:
    # error dynamics e'' + 2 e' + e = 0, for which P = [[15, 5], [5, 5]] solves
    # A^T P + P A = -Q with Q = 10 I (Wang's example); the other reading gives no such P.
    cfg = load_experiment("ex1_pendulum")
    law = cfg.build_controller("iafc")
    m = law.basis.n_rules
    theta = np.concatenate([np.zeros(m), np.ones(m)])  # fhat = 0, ghat = 1
    x = np.array([0.03, -0.02])
    u = law(0.0, x, theta, np.array([0.0, 0.0, 0.0])).u
    assert u == pytest.approx(-(1.0 * x[0] + 2.0 * x[1]), rel=1e-14)
    a = np.array([[0.0, 1.0], [-1.0, -2.0]])  # E' = A E for E = (e, e')
    p = np.array(cfg.iafc.p_matrix)
    np.testing.assert_allclose(a.T @ p + p @ a, -10.0 * np.eye(2), atol=1e-12)
