"""Regression tests for bugs that once left the whole suite green (issue 10, item 6).

Every expected value here is independent of the library: typed from the paper
(docs/EQUATIONS.md, ../shared/paper), computed by hand in plain numpy, or a property
of the file system. None compares the code with itself. Each test names the bug it
guards in its docstring.
"""

from __future__ import annotations

import dataclasses
import datetime as real_datetime
import json
import math
import os
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from fuzzyctl.config.experiment import ExperimentConfig, experiments_dir
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core import io as fio
from fuzzyctl.core.reference import SineSum
from fuzzyctl.laws.afbc import DisturbanceBound
from fuzzyctl.laws.protocol import LawOutput
from fuzzyctl.outputs import results
from fuzzyctl.runner import rollout_mujoco
from fuzzyctl.sim.analytic import simulate
from fuzzyctl.sim.trajectory import Trajectory

PI = math.pi


# --------------------------------------------------------------------------- hand helpers


def gaussians(half_range: float, count: int = 5) -> tuple[np.ndarray, float]:
    """The presets' (unprinted) reading of Fig. 2: ``count`` Gaussians centred evenly on
    [-half_range, half_range], width half the spacing (neighbours cross at exp(-1/2))."""
    centres = np.linspace(-half_range, half_range, count)
    return centres, (centres[1] - centres[0]) / 2


def grades(value: float, half_range: float) -> np.ndarray:
    """mu_k(value) = exp(-((value - c_k) / w)^2 / 2)."""
    centres, width = gaussians(half_range)
    return np.exp(-0.5 * ((value - centres) / width) ** 2)


def xi_grid(x: np.ndarray, half_ranges: tuple[float, ...]) -> np.ndarray:
    """Eq. (14) on the full rule grid, rules in row-major order (input 1 slowest)."""
    weights = np.ones(1)
    for value, half in zip(x, half_ranges, strict=True):
        weights = np.outer(weights, grades(value, half)).ravel()
    return weights / weights.sum()


def one_step(cfg: ExperimentConfig, law, path: str) -> Trajectory:
    """Sample 0 and 1 of ``law`` on ``cfg`` along one path: the analytic simulator in
    "zoh" mode (adaptive state: one Euler step, as on MuJoCo) or a MuJoCo engine."""
    if path == "analytic":
        settings = dataclasses.replace(cfg.simulation, mode="zoh", duration=cfg.simulation.step)
        return simulate(cfg.build_plant(), law, cfg.reference, np.array(cfg.x0), settings)
    return rollout_mujoco(cfg, law, duration=cfg.mujoco.timestep, engine=path)


def step_of(cfg: ExperimentConfig, path: str) -> float:
    return cfg.simulation.step if path == "analytic" else cfg.mujoco.timestep


PATHS = ("analytic", "compiled", "callback")


# --------------------------------------------------------------------------- 1. IAFC rate


P_PRINTED = np.array([[15.0, 5.0], [5.0, 5.0]])  # Ex. 1: P = [[15, 5], [5, 5]]
B = np.array([0.0, 1.0])  # b = (0, 1)^T
PI6 = PI / 6  # the preset's 5 Gaussians on +-pi/6 per input (not printed)


def iafc_by_hand(x: np.ndarray, theta: np.ndarray, ref: np.ndarray,
                 p_matrix: np.ndarray = P_PRINTED) -> tuple[float, np.ndarray]:
    """Wang's IAFC with Ex. 1's printed constants: gamma_1 = 50, gamma_2 = 1, k = (2, 1)
    read as s^2 + 2 s + 1 (k^T E = 1 e + 2 e'), E = (e, e'), e = y_m - x_1,

        u = (-theta_f xi + y_m'' + k^T E) / (theta_g xi),
        theta_f' = -gamma_1 E^T P b xi,    theta_g' = -gamma_2 E^T P b xi u."""
    xi = xi_grid(x, (PI6, PI6))
    theta_f, theta_g = theta[:25], theta[25:]
    e = np.array([ref[0] - x[0], ref[1] - x[1]])
    u = (-(theta_f @ xi) + ref[2] + 1.0 * e[0] + 2.0 * e[1]) / (theta_g @ xi)
    s = e @ p_matrix @ B  # E^T P b: P's SECOND column ((5, 5) for the printed P)
    return u, np.concatenate([-50.0 * s * xi, -1.0 * s * u * xi])


# The printed P has P b = (5, 5): a swap of its entries would not show; the second P does.
@pytest.mark.parametrize("p_matrix", [P_PRINTED, np.array([[15.0, 4.0], [4.0, 6.0]])],
                         ids=["printed", "unequal-column"])
def test_iafc_rate_by_hand_uses_p_times_b(p_matrix):
    """Bug: IAFC adapted with the wrong column of P (IAE changed 37-55 %). At Ex. 1's
    x(0) the two columns of the printed P give E^T P b = 5 e + 5 e' vs 15 e + 5 e'."""
    cfg = load_experiment("ex1_pendulum")
    cfg = dataclasses.replace(cfg, iafc=dataclasses.replace(
        cfg.iafc, p_matrix=tuple(map(tuple, p_matrix.tolist()))))
    law = cfg.build_controller("iafc")
    x = np.array([-PI / 60, 0.0])
    ref = np.array([0.0, PI / 30, 0.0])  # y_m = (pi/30) sin t at t = 0
    theta = np.concatenate([np.linspace(-1.0, 1.5, 25), 1.0 + 0.5 * np.cos(np.arange(25))])
    out = law(0.0, x, theta, ref)
    u, rate = iafc_by_hand(x, theta, ref, p_matrix)
    assert out.u == pytest.approx(u, rel=1e-12)
    np.testing.assert_allclose(out.adaptive_rate, rate, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("path", PATHS)
def test_iafc_first_adaptation_step_by_hand_on_every_simulator(path):
    """Bug: the wrong column of P, seen where it matters: the compiled loops' first
    Euler step of theta from Ex. 1's x(0) is h times the hand-computed rate."""
    cfg = load_experiment("ex1_pendulum")
    traj = one_step(cfg, cfg.build_controller("iafc"), path)
    h = step_of(cfg, path)
    np.testing.assert_array_equal(traj.x[0], [-PI / 60, 0.0])
    u, rate = iafc_by_hand(traj.x[0], traj.adaptive[0], np.array([0.0, PI / 30, 0.0]))
    assert traj.u[0] == pytest.approx(u, rel=1e-12)
    np.testing.assert_allclose(traj.adaptive[1] - traj.adaptive[0], h * rate,
                               rtol=1e-9, atol=1e-15)


# --------------------------------------------------------------------------- 2. plants


def ex1_xdot(t: float, x: np.ndarray, u: float) -> np.ndarray:
    """Ex. 1 as printed: g = 9.8, m_c = 1, m = 0.1, l = 0.5, D = 0.01 sin 5t with u."""
    x1, x2 = x
    den = 0.5 * (4 / 3 - 0.1 * math.cos(x1) ** 2 / 1.1)
    f = (9.8 * math.sin(x1) - 0.1 * 0.5 * x2**2 * math.cos(x1) * math.sin(x1) / 1.1) / den
    g = math.cos(x1) / 1.1 / den
    return np.array([x2, f + g * (u + 0.01 * math.sin(5 * t))])


def ex2_xdot(t: float, x: np.ndarray, u: float) -> np.ndarray:
    """Ex. 2 as printed: D_1 = sin x_1, D_2 = 2 x_1 sin t."""
    x1, x2 = x
    return np.array([x1 * math.exp(-0.5 * x1) + (1 + x1**2) * x2 + math.sin(x1),
                     x1 * x2**2 + (3 + math.cos(x1 * x2)) * u + 2 * x1 * math.sin(t)])


def ex3_xdot(t: float, x: np.ndarray, u: float) -> np.ndarray:
    """Ex. 3 as printed: D q'' + B q' + N sin q = tau, M tau' + H tau = u - K_m q' with
    D = 1, B = 1, N = 10, M = 0.05, H = 0.5, K_m = 10."""
    q, dq, tau = x
    return np.array([dq, tau - dq - 10 * math.sin(q), (u - 10 * dq - 0.5 * tau) / 0.05])


def test_ex2_dynamics_at_one_state_by_hand():
    """Bug: Ex. 2's D_2 = 2 x_1 sin t became x_1 sin t. At x = (0.5, -0.3), t = 1.2,
    u = 0.7 the printed plant gives these numbers (typed by hand)."""
    plant = load_experiment("ex2_tracking").build_plant()
    x, t, u = np.array([0.5, -0.3]), 1.2, 0.7
    x1dot = 0.5 * math.exp(-0.25) + 1.25 * -0.3 + math.sin(0.5)
    x2dot = 0.5 * 0.09 + (3 + math.cos(-0.15)) * 0.7 + 2 * 0.5 * math.sin(1.2)
    np.testing.assert_allclose(plant.dynamics(t, x, u), [x1dot, x2dot], rtol=1e-14)


def test_ex2_disturbance_alone_is_two_x1_sin_t():
    """Bug: D_2 = 2 x_1 sin t -> x_1 sin t. D_2 is x_2' minus its value at t = 0
    (sin 0 = 0): 2 * 0.8 * sin(2) at x_1 = 0.8; D_1 = sin x_1 is what scale 0 removes."""
    cfg = load_experiment("ex2_regulation")
    plant = cfg.build_plant()
    x = np.array([0.8, 0.4])
    d2 = plant.dynamics(2.0, x, 0.3)[1] - plant.dynamics(0.0, x, 0.3)[1]
    assert d2 == pytest.approx(2 * 0.8 * math.sin(2.0), rel=1e-13)
    bare = dataclasses.replace(plant, disturbance_scale=0.0)
    d = plant.dynamics(2.0, x, 0.3) - bare.dynamics(2.0, x, 0.3)
    np.testing.assert_allclose(d, [math.sin(0.8), 2 * 0.8 * math.sin(2.0)], rtol=1e-13)


def rk4_step(xdot: Callable, t: float, x: np.ndarray, u: float, h: float) -> np.ndarray:
    """One classical RK4 step with u held."""
    k1 = xdot(t, x, u)
    k2 = xdot(t + h / 2, x + h / 2 * k1, u)
    k3 = xdot(t + h / 2, x + h / 2 * k2, u)
    k4 = xdot(t + h, x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.mark.parametrize(("name", "xdot"), [("ex1_pendulum", ex1_xdot),
                                            ("ex2_tracking", ex2_xdot),
                                            ("ex3_arm_tracking", ex3_xdot)])
def test_the_analytic_simulator_integrates_the_printed_plant(name, xdot):
    """Bug: Ex. 2's disturbance changed inside the compiled simulator. In "zoh" mode every
    step of the analytic simulator is one RK4 step of the printed plant with u held:
    checked from every recorded sample of a 1 s run (t up to 1 s, so sin t and sin 5t
    are far from 0)."""
    cfg = load_experiment(name)
    settings = dataclasses.replace(cfg.simulation, mode="zoh", duration=1.0)
    traj = simulate(cfg.build_plant(), cfg.build_controller(), cfg.reference,
                    np.array(cfg.x0), settings)
    assert traj.success, traj.message
    h = settings.step
    for k in range(0, len(traj) - 1, 7):
        want = rk4_step(xdot, traj.t[k], traj.x[k], traj.u[k], h)
        np.testing.assert_allclose(traj.x[k + 1], want, rtol=1e-12, atol=1e-13,
                                   err_msg=f"step {k}")


# --------------------------------------------------------------------------- 3. printed values


EX1_STEP2 = {"k": 4.0, "coupling": 1.0, "gamma": 0.8, "lam": 0.5, "rate_psi": 70.0,
             "rate_theta": 8.0, "sigma_psi": 0.03, "sigma_theta": 0.03, "psi_nominal": 0.2,
             "theta_nominal": 0.2, "fuzzy": True}
EX2_STEP1 = {k: v for k, v in EX1_STEP2.items() if k != "coupling"} | {"rate_psi": 90.0}
EX2_STEP2 = EX1_STEP2
EX3_STEP2 = {"k": 4.0, "coupling": 1.0, "gamma": 0.8, "lam": 0.4, "rate_psi": 75.0,
             "rate_theta": 5.0, "sigma_psi": 0.05, "sigma_theta": 0.05, "psi_nominal": 0.5,
             "theta_nominal": 0.5, "fuzzy": True}
EX3_STEP3 = {**EX3_STEP2, "coupling": 4.0, "rate_psi": 60.0, "rate_theta": 4.0,
             "psi_nominal": 0.1, "theta_nominal": 0.1}  # u prints -4 z_2: coupling 4
KNOWN_STEP1 = {"k": 8.0, "fuzzy": False}  # alpha_1 = -8 z_1
PRINTED_LAW = {"afbc.gamma_power": 1, "afbc.feedforward": False}  # psi/(4*0.8), no y_m'

EX1 = {
    "x0": (-PI / 60, 0.0), "reference.amplitudes": (PI / 30,), "reference.frequencies": (1.0,),
    "plant.gravity": 9.8, "plant.cart_mass": 1.0, "plant.pole_mass": 0.1,
    "plant.half_length": 0.5, "plant.disturbance_amplitude": 0.01,
    "plant.disturbance_frequency": 5.0, "paper.step": 0.01,
    "simulation.noise_variance": 0.0,  # Ex. 1 prints no output noise
    "mujoco.input_disturbance.amplitudes": (0.01,),
    "mujoco.input_disturbance.frequencies": (5.0,),
    "iafc.gamma_f": 50.0, "iafc.gamma_g": 1.0, "iafc.k": (2.0, 1.0),
    "iafc.p_matrix": ((15.0, 5.0), (5.0, 5.0)), "iafc.init_range": 2.0,
    "iafc.projection": False, "iafc.rules": 25, "afbc.steps": 2, **PRINTED_LAW,
    **{f"afbc.steps.0.{k}": v for k, v in KNOWN_STEP1.items()},
    **{f"afbc.steps.1.{k}": v for k, v in EX1_STEP2.items()},
}
EX2 = {
    "plant.disturbance_scale": 1.0, "simulation.noise_variance": 0.001, "paper.step": 0.01,
    "afbc.steps": 2, **PRINTED_LAW,
    **{f"afbc.steps.0.{k}": v for k, v in EX2_STEP1.items()},
    **{f"afbc.steps.1.{k}": v for k, v in EX2_STEP2.items()},
}
EX3 = {
    "x0": (0.4, 0.2, -0.2), "plant.inertia": 1.0, "plant.damping": 1.0,
    "plant.gravity_torque": 10.0, "plant.inductance": 0.05, "plant.resistance": 0.5,
    "plant.back_emf": 10.0, "plant.load_torque": 0.0, "simulation.noise_variance": 0.001,
    "paper.step": 0.01, "mujoco.motor.inductance": 0.05, "mujoco.motor.resistance": 0.5,
    "mujoco.motor.back_emf": 10.0, "afbc.steps": 3, **PRINTED_LAW,
    **{f"afbc.steps.0.{k}": v for k, v in KNOWN_STEP1.items()},
    **{f"afbc.steps.1.{k}": v for k, v in EX3_STEP2.items()},
    **{f"afbc.steps.2.{k}": v for k, v in EX3_STEP3.items()},
}
# Plant specs: no paper example of their own; the controller derived for them is Ex. 1's
# (n = 2) or Ex. 3's (n = 3) printed law, with the theory's coupling 1 in u (open point 2),
# the y_m' feedforward, and its actuating step (index 1) carried over to the joint's input
# gain G (CARRIED below): pinned here are the constants the carry-over leaves as printed.
UNSCALED = ("gamma", "fuzzy")


DERIVED_EX1 = {"afbc.steps": 2, "afbc.gamma_power": 1, "afbc.feedforward": True,
               "afbc.steps.0.fuzzy": False,  # k_1 from the control period: below
               **{f"afbc.steps.1.{k}": EX1_STEP2[k] for k in UNSCALED}}
DERIVED_EX3 = {"afbc.steps": 3, "afbc.gamma_power": 1, "afbc.feedforward": True,
               **{f"afbc.steps.0.{k}": v for k, v in KNOWN_STEP1.items()},
               **{f"afbc.steps.1.{k}": EX3_STEP2[k] for k in UNSCALED},
               **{f"afbc.steps.2.{k}": v for k, v in {**EX3_STEP3, "coupling": 1.0}.items()}}


def derived_per_joint(joints: int) -> dict:
    """A multi-joint spec's designs: every joint gets Ex. 1's law (n = 2, no motor)."""
    return {f"mujoco.joints.{j}.afbc.{key[len('afbc.'):]}": value for j in range(joints)
            for key, value in DERIVED_EX1.items() if key != "afbc.steps"}


PRINTED: dict[str, dict] = {
    "ex1_pendulum": EX1,
    "ex2_tracking": {**EX2, "x0": (0.2, 0.0), "paper.iae": 91.15,
                     "reference.amplitudes": (PI / 5, 0.3 * PI / 5),
                     "reference.frequencies": (1.0, 3.0)},
    "ex2_regulation": {**EX2, "x0": (0.5, 0.5), "paper.iae": 7.85,
                       "reference.amplitudes": (), "reference.offset": 0.0},
    "ex3_arm_tracking": {**EX3, "paper.iae": 223.5,
                         "reference.amplitudes": (PI / 5, 0.5 * PI / 5),
                         "reference.frequencies": (0.5, 1.5)},
    "ex3_arm_regulation": {**EX3, "paper.iae": 6.88, "reference.amplitudes": (),
                           "reference.offset": 0.0},
    "robots/dmc_cartpole": DERIVED_EX1,
    "robots/dmc_pendulum": DERIVED_EX1,
    # the file's motor: K_t = K_e = 0.1 N m/A, R = 0.8 ohm, L = 2.5 mH behind a 20:1 gear:
    # M = L / K_t, H = R / K_t, K_m = 20 K_e
    "robots/geared_arm": {**DERIVED_EX3, "mujoco.motor.inductance": 2.5e-3 / 0.1,
                          "mujoco.motor.resistance": 0.8 / 0.1,
                          "mujoco.motor.back_emf": 20 * 0.1},
    "robots/two_link_arm": derived_per_joint(2),
    "robots/dmc_reacher": derived_per_joint(2),
    "robots/jaco_arm": derived_per_joint(6),
    # designs found by `fuzzyctl tune`: nothing printed (tests/test_tune.py checks them)
    "robots/two_link_arm_tuned": {}, "robots/dmc_reacher_tuned": {}, "robots/jaco_arm_tuned": {},
}


def shipped_experiments() -> list[str]:
    """Every experiment file shipped, as load_experiment names (robots/ included)."""
    root = experiments_dir()
    return sorted(str(p.relative_to(root).with_suffix("")) for p in
                  [*root.glob("*.toml"), *root.glob("robots/*.toml")])


def lookup(cfg: ExperimentConfig, key: str):
    """A pinned value of ``cfg``: dotted attributes and list indices; "plant" is the
    built analytic plant, "afbc.steps" / "iafc.rules" are counts."""
    if key == "afbc.steps":
        return len(cfg.afbc.steps)
    if key == "iafc.rules":
        return math.prod(len(m.centres) for m in cfg.iafc.memberships)
    node = cfg
    for i, part in enumerate(key.split(".")):
        if i == 0 and part == "plant":
            node = cfg.build_plant()
        elif part.isdigit():
            node = node[int(part)]
        else:
            node = getattr(node, part)
    return node


def same(got, printed) -> bool:
    """Booleans and integers exactly (type included), numbers to round-off."""
    if isinstance(printed, bool | int):
        return type(got) is type(printed) and got == printed
    return np.shape(got) == np.shape(printed) and np.allclose(
        np.asarray(got, dtype=float), np.asarray(printed, dtype=float), rtol=1e-15, atol=0.0)


def test_every_experiment_file_has_pinned_printed_values():
    """A new experiment file must say here which printed values it carries."""
    assert shipped_experiments() == sorted(PRINTED)


@pytest.mark.parametrize("name", sorted(PRINTED))
def test_experiment_file_carries_the_printed_values(name):
    """Bug: Ex. 3's printed coupling 4 became 1 in its file and nothing failed. Every
    printed constant of every experiment file, typed from the paper."""
    cfg = load_experiment(name)
    wrong = {key: (lookup(cfg, key), printed) for key, printed in PRINTED[name].items()
             if not same(lookup(cfg, key), printed)}
    assert not wrong, f"{name}: (file, printed) differ: {wrong}"


#: The derived specs' actuating steps: (spec, its designs' path, the printed step).
CARRIED = [(name, joint, paper)
           for name, joints, paper in (
               ("robots/dmc_cartpole", [None], EX1_STEP2),
               ("robots/dmc_pendulum", [None], EX1_STEP2),
               ("robots/geared_arm", [None], EX3_STEP2),
               ("robots/two_link_arm", [0, 1], EX1_STEP2),
               ("robots/dmc_reacher", [0, 1], EX1_STEP2),
               ("robots/jaco_arm", range(6), EX1_STEP2))
           for joint in joints]


@pytest.mark.parametrize(("name", "joint", "paper"), CARRIED)
def test_a_derived_k1_is_a_fifth_of_the_sampled_inner_loops_rate(name, joint, paper):
    """k_1 = (0.5 x 0.75^2 / T) / 5 within [8, 40] (the paper's 8 with a motor): the
    inner loop's rate at the design's loop gain 0.5 and phi = 1.5, over 5."""
    cfg = load_experiment(name)
    afbc = cfg.afbc if joint is None else cfg.mujoco.joints[joint].afbc
    period = cfg.mujoco.control_period or cfg.mujoco.physics_step
    motor = (cfg.mujoco.motor if joint is None else cfg.mujoco.joints[joint].motor)
    want = 8.0 if motor is not None else min(max(8.0, 0.5 * 0.75**2 / period / 5), 40.0)
    assert afbc.steps[0].k == pytest.approx(want, rel=1e-5)


@pytest.mark.parametrize(("name", "joint", "paper"), CARRIED)
def test_a_derived_step_is_the_printed_one_carried_over_by_the_input_gain(name, joint, paper):
    """alpha_n / G: with G = printed k / derived k, every other constant is the printed one
    times (or, for delta, over) the same G; lambda and thetahat^0 only grow, from the
    robot's needed command (fuzzyctl.config.design.scaled_step)."""
    cfg = load_experiment(name)
    afbc = cfg.afbc if joint is None else cfg.mujoco.joints[joint].afbc
    step = afbc.steps[1]
    g = paper["k"] / step.k
    assert g > 0
    back = {"coupling": step.coupling * g, "rate_psi": step.rate_psi * g,
            "rate_theta": step.rate_theta * g, "sigma_psi": step.sigma_psi / g,
            "sigma_theta": step.sigma_theta / g, "psi_nominal": step.psi_nominal * g}
    assert back == pytest.approx({k: paper[k] for k in back}, rel=1e-5)
    assert step.lam * g >= paper["lam"] * (1 - 1e-5)
    assert step.theta_nominal * g >= paper["theta_nominal"] * (1 - 1e-5)


# --------------------------------------------------------------------------- 4. gamma_power


def ex1_with(gamma_power: int, jets: bool) -> ExperimentConfig:
    """Ex. 1 with gamma_power p and known bounds set here (the paper prints none): on
    floats varphi_1 = 0, varphi_2 = 1; on jets varphi_1 = 0.2 + 0.5 |x_1| and varphi_2 =
    0.5 + 2 |x_1|, so that phi_2 holds |d alpha_1/d x_1| varphi_1 and the law runs on
    jets of order 1."""
    cfg = load_experiment("ex1_pendulum")
    bounds = ((DisturbanceBound(0.2, 0.5), DisturbanceBound(0.5, 2.0, 0)) if jets
              else (DisturbanceBound(), DisturbanceBound(1.0)))
    steps = tuple(dataclasses.replace(step, bound=bound)
                  for step, bound in zip(cfg.afbc.steps, bounds, strict=True))
    afbc = dataclasses.replace(cfg.afbc, gamma_power=gamma_power, steps=steps)
    return dataclasses.replace(cfg, afbc=afbc)


def ex1_afbc_by_hand(x: np.ndarray, psi: float, theta: float, gamma_power: int,
                     jets: bool) -> tuple[float, np.ndarray]:
    """u and (psi_2', thetahat_2') of Ex. 1's printed law at t = 0 (y_m = 0,
    y_m' = pi/30, not fed forward): alpha_1 = -8 z_1,
    u = -z_1 - 4 z_2 - psi/(4 0.8^p) |xi|^2 z_2 - theta phi tanh(theta phi z_2 / 0.5),
    psi' = 70 [|xi|^2 z_2^2 / (4 0.8^2) - 0.03 (psi - 0.2)],
    theta' = 8 [phi |z_2| - 0.03 (theta - 0.2)], phi = 1 + |xi| + varphi_2 (+ 8 varphi_1:
    |d alpha_1 / d x_1| = 8) with :func:`ex1_with`'s bounds."""
    z1 = x[0] - 0.0
    z2 = x[1] - (-8.0 * z1)
    xi = xi_grid(x, (PI6, PI6))
    sq = float(xi @ xi)
    if jets:
        phi = 1.0 + math.sqrt(sq) + (0.5 + 2.0 * abs(x[0])) + 8.0 * (0.2 + 0.5 * abs(x[0]))
    else:
        phi = 1.0 + math.sqrt(sq) + 1.0
    s = theta * phi
    u = (-z1 - 4.0 * z2 - psi / (4 * 0.8**gamma_power) * sq * z2
         - s * math.tanh(s * z2 / 0.5))
    rates = np.array([0.0, 0.0, 70.0 * (sq * z2**2 / (4 * 0.8**2) - 0.03 * (psi - 0.2)),
                      8.0 * (phi * abs(z2) - 0.03 * (theta - 0.2))])
    return u, rates


@pytest.mark.parametrize("jets", [False, True], ids=["floats", "jets"])
@pytest.mark.parametrize("gamma_power", [1, 2])
@pytest.mark.parametrize("path", PATHS)
def test_gamma_power_reaches_every_law_path(path, gamma_power, jets):
    """Bug: the compiled law ignored gamma_power = 2. u at Ex. 1's x(0) and the first
    adaptation step, by hand, on the analytic simulator and both MuJoCo engines, with
    the law on floats and on jets."""
    cfg = ex1_with(gamma_power, jets)
    law = cfg.build_controller()
    assert law.derivative_order == int(jets)
    traj = one_step(cfg, law, path)
    a0 = traj.adaptive[0]
    np.testing.assert_array_equal(a0[2:], [0.2, 0.2])  # psi_2, thetahat_2: nominal
    u, rates = ex1_afbc_by_hand(traj.x[0], a0[2], a0[3], gamma_power, jets)
    other, _ = ex1_afbc_by_hand(traj.x[0], a0[2], a0[3], 3 - gamma_power, jets)
    assert abs(u - other) > 1e-4  # p matters at this state
    assert traj.u[0] == pytest.approx(u, rel=1e-12)
    np.testing.assert_allclose(traj.adaptive[1] - a0, step_of(cfg, path) * rates,
                               rtol=1e-9, atol=1e-16)


# --------------------------------------------------------------------------- 5. atomic writes


class MidwayFailure(OSError):
    """The disk filled up half way through a write."""


def fail_midway(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make every Path.write_text / write_bytes write half its data, then fail."""
    real_text, real_bytes = Path.write_text, Path.write_bytes

    def half_text(self: Path, data: str, *args, **kwargs) -> int:
        real_text(self, data[: len(data) // 2], *args, **kwargs)
        raise MidwayFailure(28, "No space left on device")

    def half_bytes(self: Path, data: bytes) -> int:
        real_bytes(self, data[: len(data) // 2])
        raise MidwayFailure(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", half_text)
    monkeypatch.setattr(Path, "write_bytes", half_bytes)


OLD = '{\n  "old": "complete"\n}\n'


@pytest.mark.parametrize("writer", ["write_text", "write_json"])
def test_a_write_failing_midway_keeps_the_old_file_and_leaves_no_temp(
        tmp_path, monkeypatch, writer):
    """Bug: a non-atomic write_text left half a file when the write failed."""
    target = tmp_path / "metrics.json"
    target.write_text(OLD)
    fail_midway(monkeypatch)
    with pytest.raises(MidwayFailure):
        if writer == "write_text":
            fio.write_text(target, '{"new": "' + "x" * 1000 + '"}\n')
        else:
            fio.write_json(target, {"new": "x" * 1000})
    monkeypatch.undo()
    assert target.read_text() == OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


def test_a_failing_rename_keeps_the_old_file_and_leaves_no_temp(tmp_path, monkeypatch):
    """The last step of an atomic write failing (os.replace) changes nothing either."""
    target = tmp_path / "config.json"
    target.write_text(OLD)

    def refuse(src, dst) -> None:
        raise MidwayFailure(5, "Input/output error")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(MidwayFailure):
        fio.write_json(target, {"new": 1})
    monkeypatch.undo()
    assert target.read_text() == OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json"]


def test_atomic_path_body_failing_midway_keeps_the_old_file(tmp_path):
    """A writer given the temporary path (np.savez, a video encoder) that fails after
    writing part of its output: the target keeps its old bytes, the part is removed."""
    target = tmp_path / "trajectory.npz"
    target.write_bytes(b"old complete bytes")
    with pytest.raises(MidwayFailure), fio.atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp != target
        with open(tmp, "wb") as handle:
            handle.write(b"PK\x03\x04 half a zip")
        raise MidwayFailure(28, "No space left on device")
    assert target.read_bytes() == b"old complete bytes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trajectory.npz"]


def test_a_completed_atomic_write_replaces_the_file_and_leaves_no_temp(tmp_path):
    target = tmp_path / "metrics.json"
    target.write_text(OLD)
    fio.write_json(target, {"iae": 1.5})
    assert json.loads(target.read_text()) == {"iae": 1.5}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


# --------------------------------------------------------------------------- 6. frozen clock


FROZEN = real_datetime.datetime(2026, 1, 2, 3, 4, 5, tzinfo=real_datetime.UTC)


class FrozenDatetime(real_datetime.datetime):
    """datetime whose now() is always FROZEN."""

    @classmethod
    def now(cls, tz=None):  # type: ignore[override]
        return FROZEN if tz is None else FROZEN.astimezone(tz)

    @classmethod
    def utcnow(cls):  # type: ignore[override]
        return FROZEN.replace(tzinfo=None)


@pytest.fixture
def frozen_clock(monkeypatch: pytest.MonkeyPatch) -> str:
    """Freeze the clock results.py reads; returns the stamp every run id then starts
    with. (Two runs in the same second: the collision the old test never produced.)"""
    clock = results.datetime
    if isinstance(clock, types.ModuleType):  # `import datetime`
        fake = types.SimpleNamespace(**{k: getattr(real_datetime, k) for k in dir(real_datetime)
                                        if not k.startswith("__")})
        fake.datetime = FrozenDatetime
        monkeypatch.setattr(results, "datetime", fake)
    else:  # `from datetime import datetime`
        monkeypatch.setattr(results, "datetime", FrozenDatetime)
    return "20260102T030405Z"


def test_two_runs_in_the_same_second_get_distinct_folders(tmp_path, frozen_clock):
    """Bug: the run-folder no-overwrite check removed went unnoticed."""
    first = results.new_run_dir(tmp_path, "ex1_pendulum", "analytic-afbc-seed0")
    (first / "metrics.json").write_text("first run")
    second = results.new_run_dir(tmp_path, "ex1_pendulum", "analytic-afbc-seed0")
    third = results.new_run_dir(tmp_path, "ex1_pendulum", "analytic-afbc-seed0")
    assert frozen_clock in first.name and frozen_clock in second.name  # really collided
    assert len({first, second, third}) == 3
    assert all(p.is_dir() for p in (first, second, third))
    assert (first / "metrics.json").read_text() == "first run"
    assert not (second / "metrics.json").exists() and not (third / "metrics.json").exists()


def test_two_cli_runs_in_the_same_second_never_overwrite(tmp_path, monkeypatch, frozen_clock):
    """The same collision end to end: the second run gets its own complete folder and
    the first run's files keep their bytes. (Plots skipped: ~3 s each, beside the point.)"""
    import fuzzyctl.runner
    from fuzzyctl.cli import main

    monkeypatch.setattr(fuzzyctl.runner, "_write_plots", lambda *args, **kwargs: [])
    argv = ["run", "ex2_regulation", "--duration", "0.05", "--out", str(tmp_path)]
    assert main(argv) == 1  # 0.05 s is too short to judge: exit 1, its folder complete
    (first,) = (tmp_path / "ex2_regulation").iterdir()
    before = {p.name: p.read_bytes() for p in first.iterdir()}
    assert main(argv) == 1
    runs = sorted((tmp_path / "ex2_regulation").iterdir())
    assert len(runs) == 2 and all(frozen_clock in p.name for p in runs)
    (second,) = [p for p in runs if p != first]
    assert {p.name: p.read_bytes() for p in first.iterdir()} == before
    assert {p.name for p in second.iterdir()} == set(before)


# --------------------------------------------------------------------------- 7. motor + disturbance


DISTURBANCE = SineSum(amplitudes=(3.0,), frequencies=(7.0,), phases=(0.5,))  # volts


def ex3_with_disturbance(integrator: str = "Euler") -> ExperimentConfig:
    """Ex. 3 on MuJoCo (motor M = 0.05, H = 0.5, K_m = 10) with an input disturbance of
    3 sin(7t + 0.5) V on the armature voltage, no noise."""
    cfg = load_experiment("ex3_arm_regulation")
    return dataclasses.replace(
        cfg, simulation=dataclasses.replace(cfg.simulation, noise_variance=0.0),
        mujoco=dataclasses.replace(cfg.mujoco, input_disturbance=DISTURBANCE,
                                   integrator=integrator))


def motor_by_hand(tau: float, u: float, dq: float, h: float) -> float:
    """M tau' + H tau = v - K_m q' over one step with v, q' held, solved exactly:
    tau + (tau_inf - tau)(1 - exp(-h H / M)), tau_inf = (v - K_m q') / H."""
    target = (u - 10.0 * dq) / 0.5
    return tau + (target - tau) * (1.0 - math.exp(-h * 0.5 / 0.05))


def arm_rk4_by_hand(x: np.ndarray, voltage, t: float, h: float) -> np.ndarray:
    """One classical RK4 step of Ex. 3 (D = 1, B = 1, N = 10, M = 0.05, H = 0.5,
    K_m = 10): q'' = tau - q' - 10 sin q, tau' = (v(t) - 0.5 tau - 10 q') / 0.05."""
    def f(t, x):
        return np.array([x[1], x[2] - x[1] - 10.0 * math.sin(x[0]),
                         (voltage(t) - 0.5 * x[2] - 10.0 * x[1]) / 0.05])
    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class ConstantVoltage:
    """A law written in Python: u = 2 V, no adaptive state."""

    order, n_adapted = 3, 0

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)

    def __call__(self, t, x, adaptive, ref) -> LawOutput:
        return LawOutput(2.0, np.zeros(0), np.zeros(3))


@pytest.mark.parametrize("engine", ["callback", "compiled"])
def test_the_motor_at_rk4_stages_sees_the_disturbance_at_each_stage(engine):
    """Under RK4 the motor torque is integrated at MuJoCo's four stages with the voltage
    u + 3 sin(7 t + 0.5) at each stage's time: the whole arm follows a hand RK4 of Ex. 3.
    (A constant 2 V on the compiled engine: the ideal law is not needed, AFBC's u is held,
    so the check takes the recorded u.)"""
    cfg = ex3_with_disturbance("RK4")
    controller = ConstantVoltage() if engine == "callback" else cfg.build_controller()
    traj = rollout_mujoco(cfg, controller, duration=0.2, engine=engine)
    assert traj.success and traj.meta["stages"] == "motor"
    h = cfg.mujoco.timestep
    for k in range(len(traj) - 1):
        def voltage(t, u=traj.u[k]):
            return u + 3.0 * math.sin(7.0 * t + 0.5)
        want = arm_rk4_by_hand(traj.x[k], voltage, traj.t[k], h)
        np.testing.assert_allclose(traj.x[k + 1], want, rtol=1e-12, atol=1e-12,
                                   err_msg=f"step {k}")


@pytest.mark.parametrize(("law", "engine"), [("python", "callback"), ("afbc", "callback"),
                                             ("afbc", "compiled")])
def test_the_motor_sees_the_input_disturbance(law, engine):
    """Bug: the callback path dropped the input disturbance of a motor plant. Under Euler
    (the motor advanced once per step) the motor torque x_3 of every step is the exact
    solution of Ex. 3's motor equation for the voltage u + 3 sin(7 t_k + 0.5) held over
    the step."""
    cfg = ex3_with_disturbance()
    controller = ConstantVoltage() if law == "python" else cfg.build_controller()
    traj = rollout_mujoco(cfg, controller, duration=0.05, engine=engine)
    assert traj.success and traj.meta["engine"] == engine
    assert traj.meta["stages"] == "none"
    h = cfg.mujoco.timestep
    assert traj.x[0, 2] == -0.2  # x(0) = (0.4, 0.2, -0.2)
    gap = 0.0
    for k in range(len(traj) - 1):
        v = traj.u[k] + 3.0 * math.sin(7.0 * traj.t[k] + 0.5)
        want = motor_by_hand(traj.x[k, 2], v, traj.x[k, 1], h)
        assert traj.x[k + 1, 2] == pytest.approx(want, rel=1e-12, abs=1e-12), f"step {k}"
        gap = max(gap, abs(want - motor_by_hand(traj.x[k, 2], traj.u[k], traj.x[k, 1], h)))
    assert gap > 0.01  # the disturbance moves the torque by far more than round-off
