"""The adaptive fuzzy backstepping law (Eqs. 27-29, 44-46, 52-54, 61-63): structure,
exact derivatives against finite differences, the printed variants and validation.

Values against the numpy reference and by hand: tests/test_laws_reference.py.
"""

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from reference.afbc import ReferenceAFBC

from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core import taylor
from fuzzyctl.core.fuzzy import GaussianMemberships
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws import abi
from fuzzyctl.laws.afbc import AdaptiveFuzzyBackstepping, DisturbanceBound, StepDesign
from fuzzyctl.laws.kernel import alpha_buffer, compiled_kernel, law_call
from fuzzyctl.sim.analytic import simulate

ONE = GaussianMemberships(centres=(0.0,), widths=(1.0,))  # a single rule: xi = 1


def fuzzy_steps(n: int, bounded: bool = True) -> list[StepDesign]:
    """All steps fuzzy; with ``bounded`` varphi_i != 0, so phi_i contains
    |d alpha_{i-1}/d x_l| terms."""
    return [
        StepDesign(
            k=2.0 + i, coupling=1.0 + 0.5 * i, rate_psi=10.0, rate_theta=5.0, lam=0.5,
            memberships=tuple(GaussianMemberships.evenly_spaced(1.0 + l, 3) for l in range(i + 1)),
            bound=DisturbanceBound(constant=0.5, gain=0.7) if bounded else DisturbanceBound(),
        )
        for i in range(n)
    ]


def alphas_at(law, x, a, ref, order=None) -> np.ndarray:
    if isinstance(law, ReferenceAFBC):
        return np.stack([j.coef for j in law.virtual_controls(x, a, ref, order=order)[0]])
    return np.asarray(law.virtual_controls(x, a, ref, order=order)[0], dtype=float)


@pytest.mark.parametrize("impl", ["library", "reference"])
@pytest.mark.parametrize("bounded", [False, True])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_dalpha_dx_matches_finite_differences(n, bounded, impl):
    steps = fuzzy_steps(n, bounded)
    law = AdaptiveFuzzyBackstepping(steps) if impl == "library" else ReferenceAFBC(steps)
    lib = AdaptiveFuzzyBackstepping(steps)
    assert lib.derivative_order == (n - 1 if bounded else 0)
    # alpha values are exact at the law's own jet order (0 without bounds: plain floats);
    # the gradient needs one order more.
    value_order, grad_order = lib.derivative_order, lib.derivative_order + 1
    rng = np.random.default_rng(n)
    ref = np.array([0.1, -0.2, 0.3, 0.05])
    eps = 1e-6
    for _ in range(5):
        x = rng.normal(scale=0.6, size=n)
        a = rng.uniform(0.1, 1.5, size=2 * n)
        grad = alphas_at(law, x, a, ref, order=grad_order)[:, 1 : 1 + n]
        fd = np.empty((n, n))
        for l in range(n):
            e = np.zeros(n)
            e[l] = eps
            hi = alphas_at(law, x + e, a, ref, order=value_order)[:, 0]
            lo = alphas_at(law, x - e, a, ref, order=value_order)[:, 0]
            fd[:, l] = (hi - lo) / (2 * eps)
        # central differences: error O(eps^2 f''') + round-off O(1e-16 |f| / eps) ~ 1e-9
        np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6)
        # alpha_i depends on x_1..x_i only (strict feedback): exact zeros
        assert np.all(np.triu(grad, 1) == 0.0)


@pytest.mark.parametrize("bounded", [False, True])
def test_virtual_controls_layout_and_order_independence(bounded):
    """alphas is (n, size) in taylor.monomials order; values do not depend on the jet order
    once it is >= derivative_order, and u is the last alpha's value."""
    law = AdaptiveFuzzyBackstepping(fuzzy_steps(3, bounded))
    x, a, ref = np.array([0.2, -0.1, 0.4]), np.full(6, 0.7), np.array([0.0, 0.1, 0.0, 0.0])
    u = law(0.0, x, a, ref).u
    default = alphas_at(law, x, a, ref)
    assert default.shape == (3, len(taylor.monomials(3, law.derivative_order)))
    for order in range(law.derivative_order, 5):
        alphas = alphas_at(law, x, a, ref, order=order)
        assert alphas.shape == (3, len(taylor.monomials(3, order)))
        np.testing.assert_allclose(alphas[:, 0], default[:, 0], rtol=1e-13)
        assert u == pytest.approx(alphas[-1, 0], rel=1e-13)
    if not bounded:
        assert alphas_at(law, x, a, ref, order=0).shape == (3, 1)
    z = np.asarray(law.virtual_controls(x, a, ref)[1], dtype=float)
    np.testing.assert_allclose(z.reshape(3, -1)[:, 0], law(0.0, x, a, ref).z, rtol=1e-15)


def test_derivative_order_counts_the_steps_that_need_d_alpha_dx():
    # Ex. 1's shape: known first step with varphi_1 != 0: phi_2 needs d alpha_1/d x_1.
    known = [StepDesign(k=8.0, fuzzy=False, bound=DisturbanceBound(constant=0.5)),
             StepDesign(k=4.0, memberships=(ONE, ONE))]
    assert AdaptiveFuzzyBackstepping(known).derivative_order == 1
    # varphi_1 = 0: no derivative term in phi_2, plain numbers suffice
    quiet = [StepDesign(k=8.0, fuzzy=False), StepDesign(k=4.0, memberships=(ONE, ONE),
                                                        bound=DisturbanceBound(constant=1.0))]
    assert AdaptiveFuzzyBackstepping(quiet).derivative_order == 0
    assert AdaptiveFuzzyBackstepping(fuzzy_steps(3)).derivative_order == 2


def test_two_step_law_by_hand_with_known_first_step_and_printed_variants():
    steps = [
        StepDesign(k=8.0, fuzzy=False, bound=DisturbanceBound(constant=0.5)),
        StepDesign(k=4.0, coupling=4.0, gamma=0.8, lam=0.4, rate_psi=75.0, rate_theta=5.0,
                   sigma_psi=0.05, sigma_theta=0.05, psi_nominal=0.5, theta_nominal=0.5,
                   memberships=(ONE, ONE), bound=DisturbanceBound(constant=0.2)),
    ]
    law = AdaptiveFuzzyBackstepping(steps, gamma_power=1)  # psi/(4 * 0.8) as printed
    x1, x2, ym, psi, theta = 0.4, 0.2, 0.1, 0.6, 0.7
    out = law(0.0, np.array([x1, x2]), np.array([0.0, 0.0, psi, theta]),
              np.array([ym, 0.3, 0.0]))
    z1 = x1 - ym
    z2 = x2 - (-8.0 * z1)
    phi = 1 + 1 + 0.2 + abs(-8.0) * 0.5  # Eq. (41) with d alpha_1/d x_1 = -8
    s = theta * phi
    u = -4.0 * z1 - 4.0 * z2 - psi / (4 * 0.8) * z2 - s * math.tanh(s * z2 / 0.4)
    assert out.u == pytest.approx(u, rel=1e-14)
    np.testing.assert_allclose(out.z, [z1, z2], rtol=1e-15)
    assert out.adaptive_rate[:2].tolist() == [0.0, 0.0]  # known step: nothing adapts
    assert out.adaptive_rate[2] == pytest.approx(
        75.0 * (z2 * z2 / (4 * 0.8**2) - 0.05 * (psi - 0.5)), rel=1e-14)
    assert out.adaptive_rate[3] == pytest.approx(
        5.0 * (phi * abs(z2) - 0.05 * (theta - 0.5)), rel=1e-14)
    assert law.n_adapted == 2


def test_feedforward_adds_ym_rate_to_alpha_1():
    base = [StepDesign(k=8.0, fuzzy=False)]
    ref = np.array([0.1, 0.3])
    plain = AdaptiveFuzzyBackstepping(base)(0.0, np.array([0.2]), np.zeros(2), ref).u
    ff = AdaptiveFuzzyBackstepping(base, feedforward=True)(0.0, np.array([0.2]), np.zeros(2), ref)
    assert ff.u - plain == pytest.approx(0.3)


def test_initial_adaptive_state_and_counts():
    steps = [StepDesign(k=8.0, fuzzy=False, psi_nominal=0.3),
             StepDesign(k=4.0, memberships=(ONE, ONE), psi_nominal=0.2, theta_nominal=0.4,
                        psi_init=1.5)]
    law = AdaptiveFuzzyBackstepping(steps)
    assert law.order == 2 and law.n_adapted == 2
    np.testing.assert_array_equal(law.initial_adaptive_state(), [0.3, 0.0, 1.5, 0.4])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"k": 1.0, "gamma": 0.0}, "gamma must be finite and > 0"),
        ({"k": 1.0, "gamma": -1.0}, "gamma must be finite and > 0"),
        ({"k": 1.0, "lam": 0.0}, "lam must be finite and > 0"),
        ({"k": -1.0}, "k must be finite and > 0"),
        ({"k": 1.0, "rate_psi": 0.0}, "rate_psi must be finite and > 0"),
        ({"k": 1.0, "psi_nominal": -0.1}, "psi_nominal must be finite and >= 0"),
    ],
)
def test_bad_design_constants_are_refused(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        StepDesign(memberships=(ONE,), **kwargs)


def test_wrong_dimensions_are_refused():
    with pytest.raises(ConfigError, match="step 2 needs memberships for x_1..x_2"):
        AdaptiveFuzzyBackstepping([StepDesign(k=1.0, memberships=(ONE,))] * 2)
    law = AdaptiveFuzzyBackstepping([StepDesign(k=1.0, memberships=(ONE,))])
    with pytest.raises(ValueError, match=r"x must have shape \(1,\)"):
        law(0.0, np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match=r"adaptive state must have shape \(2,\)"):
        law(0.0, np.zeros(1), np.zeros(3), np.zeros(2))
    with pytest.raises(ConfigError, match="gamma_power must be 1 or 2"):
        AdaptiveFuzzyBackstepping([StepDesign(k=1.0, memberships=(ONE,))], gamma_power=3)
    with pytest.raises(ConfigError, match="disturbance bound must be nonnegative"):
        DisturbanceBound(gain=-1.0)


# --------------------------------------------------------------------------- jet arena


def _phi_law(cfg):
    bound = DisturbanceBound(constant=1e-3, gain=1e-3)
    steps = [dataclasses.replace(s, bound=bound) for s in cfg.afbc.steps]
    return AdaptiveFuzzyBackstepping(steps, gamma_power=cfg.afbc.gamma_power)


@pytest.mark.parametrize("name, controller", [("ex3_arm_tracking", "afbc_phi"),
                                              ("ex3_arm_tracking", "ideal")])
def test_a_law_evaluation_stays_well_inside_its_jet_ring(name, controller):
    """The jets live in a ring of taylor.ARENA_ROWS rows (fuzzyctl.core.taylor.row): one
    evaluation of the largest shipped laws on jets (Ex. 3, n = 3, order 2) must write far
    fewer rows, or a jet still in use could be overwritten."""
    cfg = load_experiment(name)
    law = _phi_law(cfg) if controller == "afbc_phi" else cfg.build_controller(controller)
    kernel = compiled_kernel(law)
    call = law_call(kernel)  # what the loops and the law's own call run
    space = abi.views(call.params, (kernel, alpha_buffer(kernel)))[0].space
    x = np.array(cfg.x0, dtype=float)
    ref = cfg.reference.derivatives(0.0, law.order)
    adaptive = law.initial_adaptive_state()
    before = int(space.top[0])
    abi.call_from_python(call, 0.0, x, adaptive, ref, np.zeros(adaptive.shape[0]),
                         np.zeros(law.order))
    used = int(space.top[0]) - before
    assert 20 < used < taylor.ARENA_ROWS // 8, used


def test_runs_of_one_law_on_jets_side_by_side_share_no_jets():
    """Four threads run one ideal-backstepping object at once (the compiled loops release
    the GIL); each run has its own arena (laws.kernel.compiled_kernel), so every run
    equals the run made alone, bit for bit."""
    cfg = load_experiment("ex1_pendulum")
    law = cfg.build_controller("ideal")
    settings = dataclasses.replace(cfg.simulation, duration=3.0, noise_variance=0.0)
    plant, x0 = cfg.build_plant(), np.array(cfg.x0, dtype=float)

    def run(_):
        return simulate(plant, law, cfg.reference, x0, settings).x

    alone = run(None)
    with ThreadPoolExecutor(2) as pool:
        side_by_side = list(pool.map(run, range(4)))
    for got in side_by_side:
        np.testing.assert_array_equal(got, alone)
