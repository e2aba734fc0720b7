"""The adaptive fuzzy backstepping law (Eqs. 27-29, 44-46, 52-54, 61-63)."""

import math

import numpy as np
import pytest

from fuzzyctl.backstepping import AdaptiveFuzzyBackstepping, DisturbanceBound, StepDesign
from fuzzyctl.errors import ConfigError
from fuzzyctl.fuzzy import GaussianMemberships

ONE = GaussianMemberships(centres=(0.0,), widths=(1.0,))  # a single rule: xi = 1


def fuzzy_steps(n: int) -> list[StepDesign]:
    """All steps fuzzy, varphi_i != 0 so phi_i contains |d alpha_{i-1}/d x_l| terms."""
    return [
        StepDesign(
            k=2.0 + i, coupling=1.0 + 0.5 * i, rate_psi=10.0, rate_theta=5.0, lam=0.5,
            memberships=tuple(GaussianMemberships.evenly_spaced(1.0 + l, 3) for l in range(i + 1)),
            bound=DisturbanceBound(constant=0.5, gain=0.7),
        )
        for i in range(n)
    ]


@pytest.mark.parametrize("n", [1, 2, 3])
def test_dalpha_dx_matches_finite_differences(n):
    law = AdaptiveFuzzyBackstepping(fuzzy_steps(n), gamma_power=2)
    assert law.derivative_order == n - 1
    rng = np.random.default_rng(n)
    ref = np.array([0.1, -0.2, 0.3, 0.05])
    eps = 1e-6
    for _ in range(5):
        x = rng.normal(scale=0.6, size=n)
        a = rng.uniform(0.1, 1.5, size=2 * n)
        alphas, _, _ = law.virtual_controls(x, a, ref, order=n)
        for i in range(n):
            fd = np.empty(n)
            for l in range(n):
                e = np.zeros(n)
                e[l] = eps
                hi = law.virtual_controls(x + e, a, ref, order=n)[0][i].value
                lo = law.virtual_controls(x - e, a, ref, order=n)[0][i].value
                fd[l] = (hi - lo) / (2 * eps)
            # central differences: error O(eps^2 f''') + round-off O(1e-16 |f| / eps)
            np.testing.assert_allclose(alphas[i].gradient, fd, rtol=1e-6, atol=1e-6)
            # alpha_i depends on x_1..x_i only (strict feedback)
            assert np.all(alphas[i].gradient[i + 1 :] == 0.0)


def test_default_order_gives_the_same_u_as_a_higher_order():
    law = AdaptiveFuzzyBackstepping(fuzzy_steps(3))
    x, a, ref = np.array([0.2, -0.1, 0.4]), np.full(6, 0.7), np.array([0.0, 0.1, 0.0, 0.0])
    u = law(0.0, x, a, ref).u
    alphas, _, _ = law.virtual_controls(x, a, ref, order=4)
    assert u == pytest.approx(float(alphas[-1].value), rel=1e-13)


def test_one_step_law_by_hand():
    step = StepDesign(k=2.0, gamma=0.8, lam=0.5, rate_psi=3.0, rate_theta=4.0,
                      sigma_psi=0.1, sigma_theta=0.2, psi_nominal=0.3, theta_nominal=0.25,
                      memberships=(ONE,), bound=DisturbanceBound(constant=0.5, gain=0.7))
    law = AdaptiveFuzzyBackstepping([step], gamma_power=2)
    x, psi, theta, ym = 0.3, 0.5, 0.4, 0.1
    out = law(0.0, np.array([x]), np.array([psi, theta]), np.array([ym, 0.0]))
    z = x - ym
    phi = 1 + 1 + 0.5 + 0.7 * abs(x)  # 1 + ||xi|| + varphi(|x_1|), Eq. (24)
    s = theta * phi
    u = -2.0 * z - psi / (4 * 0.8**2) * 1.0 * z - s * math.tanh(s * z / 0.5)
    assert out.u == pytest.approx(u, rel=1e-14)
    assert out.adaptive_rate[0] == pytest.approx(3.0 * (z * z / (4 * 0.64) - 0.1 * (psi - 0.3)))
    assert out.adaptive_rate[1] == pytest.approx(4.0 * (phi * abs(z) - 0.2 * (theta - 0.25)))
    assert out.z[0] == pytest.approx(z)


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
    assert law.n_adapted == 2


def test_feedforward_adds_ym_rate_to_alpha_1():
    base = [StepDesign(k=8.0, fuzzy=False)]
    ref = np.array([0.1, 0.3])
    plain = AdaptiveFuzzyBackstepping(base)(0.0, np.array([0.2]), np.zeros(2), ref).u
    ff = AdaptiveFuzzyBackstepping(base, feedforward=True)(0.0, np.array([0.2]), np.zeros(2), ref)
    assert ff.u - plain == pytest.approx(0.3)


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
