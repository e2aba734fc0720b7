"""The compiled laws and plants against plain numpy references, hand-computed values and the
paper's printed constants (/work/shared/paper/EQUATIONS.md).

tests/reference/ holds slow, obviously-correct numpy versions of every shared formula (the
pre-numba implementations, simplified). Each law is checked three ways, so that a wrong
shared formula fails somewhere even if library and reference agree:
  * library == reference on random states (all code paths, to round-off);
  * library AND reference == plain arithmetic typed here from EQUATIONS.md (28)-(29) etc.,
    at states chosen so that every sign and coefficient matters (z < 0, x < 0,
    psi != psi^0, gamma != 1, gamma^1 != gamma^2, ||xi|| != ||xi||^2);
  * the paper's presets (experiments/*.toml) == the printed laws of Section 6.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference.afbc import ReferenceAFBC
from reference.fuzzy import basis as ref_basis
from reference.iafc import ReferenceIAFC
from reference.ideal import ReferenceIdeal
from reference.plants import reference_plant

from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core import taylor
from fuzzyctl.core.fuzzy import GaussianMemberships
from fuzzyctl.laws.afbc import AdaptiveFuzzyBackstepping, DisturbanceBound, StepDesign
from fuzzyctl.laws.iafc import IndirectAdaptiveFuzzy
from fuzzyctl.laws.ideal import IdealBackstepping
from fuzzyctl.plants.analytic import CartPole, OneLinkArm, SecondOrderSystem

# Library and reference compute the same real numbers along different floating-point paths
# (factorised vs rule-grid ||xi||^2, compiled vs numpy jets): values agree to a few ulp
# (~1e-15 relative measured); 1e-12 leaves room and still catches any formula change.
RTOL = 1e-12
ATOL = 1e-12
# ... except where the law itself amplifies round-off: a few ulp of error in alpha_{i-1}
# (so in z_i) come out of u multiplied by |d u / d x| (up to ~1e5 at random states of the
# 3-step law, with s_3 = thetahat_3 phi_3 ~ 70: d tanh / d z ~ s^2 / lambda). So an output
# o is compared to RTOL |o| + ULP * mag * (1 + sum_l |d o / d x_l|), mag = the largest
# |alpha_i|, |x_l| (>= 1), the gradient from the reference's jets. Measured
# |error| / (mag * gain) <= 5e-16 over 2 x 300 states per case; ULP = 1e-14.
ULP = 1e-14


# --------------------------------------------------------------------------- helpers


def lib_alphas(law, x, adaptive, ref, order=None):
    """(alphas (n, size), z (n,)) from the library's virtual_controls."""
    alphas, z = law.virtual_controls(np.asarray(x, float), np.asarray(adaptive, float),
                                     np.asarray(ref, float), order=order)
    alphas = np.asarray(alphas, dtype=float)
    z = np.asarray(z, dtype=float)
    return alphas, (z[:, 0] if z.ndim == 2 else z)


def ref_alphas(law, x, adaptive, ref, order=None):
    """The same from the reference (jets -> the same coefficient layout)."""
    alphas, zs, _, _ = law.virtual_controls(x, adaptive, ref, order=order)
    return np.stack([a.coef for a in alphas]), np.array([float(z.value) for z in zs])


def steps_for(case: str, n: int) -> list[StepDesign]:
    """Designs whose constants differ from step to step (a mixed-up index fails)."""
    steps = []
    for i in range(n):
        if case == "no_bounds":
            bound = DisturbanceBound()
        elif case == "gain_only":  # varphi = 0.7 |x_i|: derivative terms, no constant
            bound = DisturbanceBound(gain=0.7)
        elif case == "bound_on_x1":  # varphi_i = 0.5 + 0.7 |x_1| (Ex. 2's 2 |x_1| kind)
            bound = DisturbanceBound(constant=0.5, gain=0.7, state=0)
        else:
            bound = DisturbanceBound(constant=0.5 + 0.1 * i, gain=0.7 - 0.2 * i)
        steps.append(StepDesign(
            k=2.0 + i, coupling=1.0 + 0.5 * i, fuzzy=not (case == "known_first" and i == 0),
            gamma=0.8 - 0.1 * i, lam=0.5 + 0.2 * i, rate_psi=10.0 + 5 * i,
            rate_theta=5.0 + i, sigma_psi=0.03 + 0.01 * i, sigma_theta=0.05 + 0.01 * i,
            psi_nominal=0.2 + 0.1 * i, theta_nominal=0.1 + 0.1 * i,
            memberships=tuple(GaussianMemberships.evenly_spaced(1.0 + 0.5 * l, 2 + l)
                              for l in range(i + 1)),
            bound=bound))
    return steps


DESIGNS = ("no_bounds", "bounded", "gain_only", "bound_on_x1", "known_first")
CASES = [(case, n, gp, ff)
         for n in (1, 2, 3)
         for case in DESIGNS
         for gp, ff in ((2, False), (1, True))
         if not (n == 1 and case in ("bound_on_x1", "known_first"))]


def random_inputs(rng, n):
    x = rng.normal(scale=0.8, size=n)
    adaptive = rng.uniform(0.1, 1.5, size=2 * n)
    ref = rng.normal(size=n + 1)
    return x, adaptive, ref


# --------------------------------------------------------------------------- AFBC vs reference


def assert_close_with_gain(got, want, jets, mag, what):
    """|got - want| <= RTOL |want| + ULP mag (1 + |gradient of the output's jet|_1)."""
    for k, (g, w, jet) in enumerate(zip(np.atleast_1d(got), np.atleast_1d(want), jets,
                                        strict=True)):
        gain = 1.0 + (np.abs(jet.gradient).sum() if jet is not None else 0.0)
        assert abs(g - w) <= RTOL * abs(w) + ULP * mag * gain, (what, k, g, w, gain)


@pytest.mark.parametrize(("case", "n", "gamma_power", "feedforward"), CASES)
def test_afbc_matches_the_numpy_reference(case, n, gamma_power, feedforward):
    steps = steps_for(case, n)
    law = AdaptiveFuzzyBackstepping(steps, gamma_power=gamma_power, feedforward=feedforward)
    ref_law = ReferenceAFBC(steps, gamma_power=gamma_power, feedforward=feedforward)
    assert law.order == n and law.n_adapted == 2 * sum(s.fuzzy for s in steps)
    np.testing.assert_array_equal(law.initial_adaptive_state(), ref_law.initial_adaptive_state())
    rng = np.random.default_rng([n, gamma_power, DESIGNS.index(case)])
    for _ in range(10):
        x, a, r = random_inputs(rng, n)
        got, want = law(0.0, x, a, r), ref_law(0.0, x, a, r)
        alphas, zs, _, _ = ref_law.virtual_controls(x, a, r, order=n)
        rates = ref_law.rate_jets(x, a, r, order=n)
        mag = max(1.0, np.abs(x).max(), *(abs(float(al.value)) for al in alphas))
        assert_close_with_gain(got.u, want.u, [alphas[-1]], mag, "u")
        assert_close_with_gain(got.adaptive_rate, want.adaptive_rate, rates, mag, "rate")
        assert_close_with_gain(got.z, want.z, zs, mag, "z")
        for k, jet in enumerate(rates):  # a step with a known model adapts nothing
            if jet is None:
                assert got.adaptive_rate[k] == 0.0
        # alpha_1..alpha_n and their gradients from jets of order n, the same way (the
        # gain of a gradient is its second-order coefficients); higher coefficients are
        # checked through u, which uses them (n = 3: d^2 alpha_1 / d x^2 enters phi_3).
        lib, lib_z = lib_alphas(law, x, a, r, order=n)
        want_a, want_z = ref_alphas(ref_law, x, a, r, order=n)
        assert lib.shape == want_a.shape == (n, len(taylor.monomials(n, n)))
        degree = np.array([sum(m) for m in taylor.monomials(n, n)])
        for i in range(n):
            row_scale = mag * max(1.0, np.abs(want_a[i, degree <= 1]).max())
            gain = 1.0 + np.abs(want_a[i, degree == 2]).sum()
            err = np.abs(lib[i, degree <= 1] - want_a[i, degree <= 1])
            assert np.all(err <= RTOL * np.abs(want_a[i, degree <= 1])
                          + ULP * row_scale * gain), (i, err)
        assert_close_with_gain(lib_z, want_z, zs, mag, "virtual_controls z")


# --------------------------------------------------------------------------- AFBC by hand


def two_gaussians(x: float) -> tuple[float, float]:
    """xi and ||xi||^2 of the memberships (c, w) = (-1, 1), (1, 0.5), typed by hand."""
    mu1 = math.exp(-0.5 * ((x + 1.0) / 1.0) ** 2)
    mu2 = math.exp(-0.5 * ((x - 1.0) / 0.5) ** 2)
    xi = (mu1 / (mu1 + mu2), mu2 / (mu1 + mu2))
    return xi, xi[0] ** 2 + xi[1] ** 2


TWO = GaussianMemberships(centres=(-1.0, 1.0), widths=(1.0, 0.5))
ONE = GaussianMemberships(centres=(0.3,), widths=(2.0,))  # a single rule: xi = 1


@pytest.mark.parametrize("impl", ["library", "reference"])
@pytest.mark.parametrize("gamma_power", [1, 2])
def test_one_step_law_and_adaptation_rates_by_hand(impl, gamma_power):
    step = StepDesign(k=2.0, gamma=0.8, lam=0.5, rate_psi=3.0, rate_theta=4.0,
                      sigma_psi=0.1, sigma_theta=0.2, psi_nominal=0.3, theta_nominal=0.25,
                      memberships=(TWO,), bound=DisturbanceBound(constant=0.5, gain=0.7))
    cls = AdaptiveFuzzyBackstepping if impl == "library" else ReferenceAFBC
    law = cls([step], gamma_power=gamma_power)
    x, psi, theta, ym = -0.3, 0.5, 0.4, 0.2
    out = law(0.0, np.array([x]), np.array([psi, theta]), np.array([ym, 0.7]))
    _, sq = two_gaussians(x)
    z = x - ym  # -0.5: |z| != z
    varphi = 0.5 + 0.7 * abs(x)  # 0.71: |x| != x
    phi = 1.0 + math.sqrt(sq) + varphi  # Eq. (24): ||xi||, not ||xi||^2
    s = theta * phi
    u = -2.0 * z - psi / (4 * 0.8**gamma_power) * sq * z - s * math.tanh(s * z / 0.5)
    rate_psi = 3.0 * (sq * z**2 / (4 * 0.8**2) - 0.1 * (psi - 0.3))  # Eq. (28): gamma^2
    rate_theta = 4.0 * (phi * abs(z) - 0.2 * (theta - 0.25))  # Eq. (29)
    assert out.u == pytest.approx(u, rel=1e-13)
    assert out.adaptive_rate[0] == pytest.approx(rate_psi, rel=1e-13)
    assert out.adaptive_rate[1] == pytest.approx(rate_theta, rel=1e-13)
    assert out.z[0] == pytest.approx(z, rel=1e-15)


@pytest.mark.parametrize("impl", ["library", "reference"])
def test_two_step_law_with_the_derivative_term_by_hand(impl):
    """phi_2 = 1 + ||xi_2|| + varphi_2 + |d alpha_1/d x_1| varphi_1 (Eq. 41), with
    d alpha_1 / d x_1 differentiated by hand (single rules: xi = 1, ||xi|| = 1)."""
    k1, k2, c2 = 2.0, 3.0, 1.5
    g1, g2, lam1, lam2 = 0.8, 0.6, 0.5, 0.7
    b1c, b1g, b2c, b2g = 0.4, 0.9, 0.3, 0.5
    steps = [
        StepDesign(k=k1, gamma=g1, lam=lam1, rate_psi=2.0, rate_theta=3.0, sigma_psi=0.1,
                   sigma_theta=0.2, psi_nominal=0.1, theta_nominal=0.2, memberships=(ONE,),
                   bound=DisturbanceBound(constant=b1c, gain=b1g)),
        StepDesign(k=k2, coupling=c2, gamma=g2, lam=lam2, rate_psi=5.0, rate_theta=7.0,
                   sigma_psi=0.3, sigma_theta=0.4, psi_nominal=0.5, theta_nominal=0.6,
                   memberships=(ONE, ONE), bound=DisturbanceBound(constant=b2c, gain=b2g)),
    ]
    cls = AdaptiveFuzzyBackstepping if impl == "library" else ReferenceAFBC
    law = cls(steps, gamma_power=2)
    x1, x2, ym = -0.4, 0.25, 0.1
    psi1, th1, psi2, th2 = 0.7, 0.9, 0.3, 1.1
    out = law(0.0, np.array([x1, x2]), np.array([psi1, th1, psi2, th2]),
              np.array([ym, 0.2, 0.0]))
    # step 1
    z1 = x1 - ym
    varphi1 = b1c + b1g * abs(x1)
    phi1 = 1.0 + 1.0 + varphi1
    s1 = th1 * phi1
    w1 = s1 * z1 / lam1
    a1 = psi1 / (4 * g1**2)
    alpha1 = -k1 * z1 - a1 * z1 - s1 * math.tanh(w1)
    ds1 = th1 * b1g * math.copysign(1.0, x1)  # d s1 / d x1, through varphi1 = ... |x1|
    dalpha1 = (-k1 - a1 - ds1 * math.tanh(w1)
               - s1 * (1 - math.tanh(w1) ** 2) * (ds1 * z1 + s1) / lam1)
    assert dalpha1 < 0  # so |d alpha_1 / d x_1| != d alpha_1 / d x_1 below
    # step 2
    z2 = x2 - alpha1
    varphi2 = b2c + b2g * abs(x2)
    phi2 = 1.0 + 1.0 + varphi2 + abs(dalpha1) * varphi1
    s2 = th2 * phi2
    u = -c2 * z1 - k2 * z2 - psi2 / (4 * g2**2) * z2 - s2 * math.tanh(s2 * z2 / lam2)
    rates = [2.0 * (z1**2 / (4 * g1**2) - 0.1 * (psi1 - 0.1)),
             3.0 * (phi1 * abs(z1) - 0.2 * (th1 - 0.2)),
             5.0 * (z2**2 / (4 * g2**2) - 0.3 * (psi2 - 0.5)),
             7.0 * (phi2 * abs(z2) - 0.4 * (th2 - 0.6))]
    assert out.u == pytest.approx(u, rel=1e-13)
    np.testing.assert_allclose(out.adaptive_rate, rates, rtol=1e-13)
    np.testing.assert_allclose(out.z, [z1, z2], rtol=1e-14)
    if impl == "library":
        alphas, _ = lib_alphas(law, [x1, x2], [psi1, th1, psi2, th2], [ym, 0.2, 0.0], order=2)
        assert alphas[0, 0] == pytest.approx(alpha1, rel=1e-13)
        assert alphas[0, 1] == pytest.approx(dalpha1, rel=1e-12)
        assert alphas[0, 2] == 0.0


# --------------------------------------------------------------------------- printed laws


def five_gaussians(half_range: float) -> GaussianMemberships:
    """The presets' memberships (not printed): 5 centres on +-h, width half the spacing."""
    return GaussianMemberships(centres=tuple(np.linspace(-half_range, half_range, 5)),
                               widths=(half_range / 4,) * 5)


def printed_step(z, z_prev, coupling, k, psi, theta, sq, phi, lam, rate_psi, rate_theta,
                 sigma, nominal_psi, nominal_theta):
    """One printed Section 6 step: '-c z_{i-1} - k z_i - psi/(4*0.8) ||xi||^2 z_i
    - theta phi tanh(theta phi z_i / lam)', 'psi' = G1 [||xi||^2 z_i^2/(4*0.8^2) - s (psi -
    psi0)]', 'theta' = G2 [phi |z_i| - s (theta - theta0)]'."""
    alpha = (-coupling * z_prev - k * z - psi / (4 * 0.8) * sq * z
             - theta * phi * math.tanh(theta * phi * z / lam))
    return alpha, (rate_psi * (sq * z * z / (4 * 0.8**2) - sigma * (psi - nominal_psi)),
                   rate_theta * (phi * abs(z) - sigma * (theta - nominal_theta)))


def test_example_1_preset_is_the_printed_law():
    law = load_experiment("ex1_pendulum").build_controller("afbc")
    x, ym = np.array([0.05, -0.3]), 0.02
    a = np.array([0.0, 0.0, 0.4, 0.6])
    out = law(0.0, x, a, np.array([ym, math.pi / 30, 0.0]))  # y_m' unused (no feedforward)
    h = math.pi / 6
    sq = float(np.sum(ref_basis([five_gaussians(h)] * 2, x) ** 2))
    z1 = x[0] - ym
    alpha1 = -8 * z1  # known step, no feedforward
    z2 = x[1] - alpha1
    phi2 = 1 + math.sqrt(sq) + 1.0  # varphi_2 = 1 (the preset's; not printed), varphi_1 = 0
    u, rates = printed_step(z2, z1, 1.0, 4.0, 0.4, 0.6, sq, phi2, 0.5, 70.0, 8.0, 0.03,
                            0.2, 0.2)
    assert out.u == pytest.approx(u, rel=1e-12)
    np.testing.assert_allclose(out.adaptive_rate, [0.0, 0.0, *rates], rtol=1e-12)


@pytest.mark.parametrize("name", ["ex2_tracking", "ex2_regulation"])
def test_example_2_preset_is_the_printed_law(name):
    law = load_experiment(name).build_controller("afbc")
    x, ym = np.array([0.3, -0.5]), 0.1
    a = np.array([0.3, 0.4, 0.5, 0.6])
    out = law(0.0, x, a, np.array([ym, 0.2, 0.0]))
    sq1 = float(np.sum(ref_basis([five_gaussians(1.0)], x[:1]) ** 2))
    sq2 = float(np.sum(ref_basis([five_gaussians(1.0), five_gaussians(2.0)], x) ** 2))
    z1 = x[0] - ym
    alpha1, rates1 = printed_step(z1, 0.0, 0.0, 4.0, 0.3, 0.4, sq1, 1 + math.sqrt(sq1), 0.5,
                                  90.0, 8.0, 0.03, 0.2, 0.2)
    z2 = x[1] - alpha1
    u, rates2 = printed_step(z2, z1, 1.0, 4.0, 0.5, 0.6, sq2, 1 + math.sqrt(sq2), 0.5,
                             70.0, 8.0, 0.03, 0.2, 0.2)
    assert out.u == pytest.approx(u, rel=1e-12)
    np.testing.assert_allclose(out.adaptive_rate, [*rates1, *rates2], rtol=1e-12)
    np.testing.assert_allclose(out.z, [z1, z2], rtol=1e-13)


@pytest.mark.parametrize("name", ["ex3_arm_tracking", "ex3_arm_regulation"])
def test_example_3_preset_is_the_printed_law(name):
    law = load_experiment(name).build_controller("afbc")
    x, ym = np.array([0.4, 0.2, -0.2]), 0.1
    a = np.array([0.0, 0.0, 0.6, 0.7, 0.2, 0.3])
    out = law(0.0, x, a, np.array([ym, 0.1, 0.0, 0.0]))
    sq2 = float(np.sum(ref_basis([five_gaussians(1.0), five_gaussians(2.0)], x[:2]) ** 2))
    sq3 = float(np.sum(ref_basis([five_gaussians(h) for h in (1.0, 2.0, 10.0)], x) ** 2))
    z1 = x[0] - ym
    alpha1 = -8 * z1
    z2 = x[1] - alpha1
    alpha2, rates2 = printed_step(z2, z1, 1.0, 4.0, 0.6, 0.7, sq2, 1 + math.sqrt(sq2), 0.4,
                                  75.0, 5.0, 0.05, 0.5, 0.5)
    z3 = x[2] - alpha2
    u, rates3 = printed_step(z3, z2, 4.0, 4.0, 0.2, 0.3, sq3, 1 + math.sqrt(sq3), 0.4,
                             60.0, 4.0, 0.05, 0.1, 0.1)  # printed '-4 z_2 - 4 z_3'
    assert out.u == pytest.approx(u, rel=1e-12)
    np.testing.assert_allclose(out.adaptive_rate, [0.0, 0.0, *rates2, *rates3], rtol=1e-12)
    np.testing.assert_allclose(out.z, [z1, z2, z3], rtol=1e-13)


# --------------------------------------------------------------------------- IAFC


def grid_2x2(x):
    """xi on the 2 x 2 grid of TWO x TWO, typed by hand: rule (a, b) = a * 2 + b."""
    p, _ = two_gaussians(x[0])
    q, _ = two_gaussians(x[1])
    return np.array([p[0] * q[0], p[0] * q[1], p[1] * q[0], p[1] * q[1]])


@pytest.mark.parametrize("impl", ["library", "reference"])
@pytest.mark.parametrize(
    ("k", "p_matrix", "k_e", "k_de", "pb"),
    [((2.0, 1.0), ((15.0, 5.0), (5.0, 5.0)), 1.0, 2.0, (5.0, 5.0)),  # printed: s^2 + 2s + 1
     ((3.0, 0.5), ((15.0, 4.0), (4.0, 6.0)), 0.5, 3.0, (4.0, 6.0))],  # k_1 on e', k_2 on e
)
def test_iafc_law_and_rates_by_hand(impl, k, p_matrix, k_e, k_de, pb):
    cls = IndirectAdaptiveFuzzy if impl == "library" else ReferenceIAFC
    law = cls((TWO, TWO), gamma_f=50.0, gamma_g=1.5, k=k, p_matrix=p_matrix)
    x = np.array([0.3, -0.2])
    ref = np.array([0.1, 0.4, -0.5])  # y_m, y_m', y_m''
    theta_f = np.array([0.5, -1.0, 1.5, 0.2])
    theta_g = np.array([1.2, 0.8, 2.0, 1.1])
    out = law(0.0, x, np.concatenate([theta_f, theta_g]), ref)
    xi = grid_2x2(x)
    e, de = ref[0] - x[0], ref[1] - x[1]  # Wang: e = y_m - x_1 (-0.2, 0.6)
    u = (-(theta_f @ xi) + ref[2] + k_e * e + k_de * de) / (theta_g @ xi)
    s = e * pb[0] + de * pb[1]  # E^T P b, b = (0, 1)
    assert out.u == pytest.approx(u, rel=1e-13)
    np.testing.assert_allclose(out.adaptive_rate[:4], -50.0 * s * xi, rtol=1e-13)
    np.testing.assert_allclose(out.adaptive_rate[4:], -1.5 * s * u * xi, rtol=1e-13)
    np.testing.assert_allclose(out.z, [x[0] - ref[0], x[1] - ref[1]], rtol=1e-15)


@pytest.mark.parametrize("impl", ["library", "reference"])
@pytest.mark.parametrize("ym_acc", [3.0, -0.5])
def test_iafc_projection_by_hand(impl, ym_acc):
    """Wang's projection: an entry of theta_g at or below epsilon may not decrease."""
    cls = IndirectAdaptiveFuzzy if impl == "library" else ReferenceIAFC
    law = cls((TWO, TWO), projection=True, epsilon=0.1)
    x, ref = np.array([0.3, -0.2]), np.array([0.1, 0.4, ym_acc])
    theta_f = np.array([0.5, -1.0, 1.5, 0.2])
    theta_g = np.array([0.05, 0.1, 2.0, 0.1])  # entries 0, 1, 3 at or below epsilon
    out = law(0.0, x, np.concatenate([theta_f, theta_g]), ref)
    xi = grid_2x2(x)
    e, de = -0.2, 0.6
    u = (-(theta_f @ xi) + ym_acc + 1.0 * e + 2.0 * de) / (theta_g @ xi)
    s = 5 * e + 5 * de
    raw = -1.0 * s * u * xi
    assert out.u == pytest.approx(u, rel=1e-13)
    if ym_acc > 0:
        assert np.all(raw < 0)  # decreasing: blocked at the bound, free above it
        expected = np.where(theta_g <= 0.1, 0.0, raw)
        assert expected[2] != 0.0
    else:
        assert np.all(raw > 0)  # increasing: never blocked
        expected = raw
    np.testing.assert_allclose(out.adaptive_rate[4:], expected, rtol=1e-13, atol=0)
    np.testing.assert_allclose(out.adaptive_rate[:4], -50.0 * s * xi, rtol=1e-13)


def test_example_1_iafc_preset_is_the_printed_comparison():
    """Ex. 1's IAFC: gamma_1 = 50, gamma_2 = 1, k = (2, 1), P = [[15, 5], [5, 5]], 25 + 25
    parameters drawn uniformly in [-2, 2], no projection (5 x 5 memberships not printed:
    the preset's 5 Gaussians on +-pi/6)."""
    law = load_experiment("ex1_pendulum").build_controller("iafc")
    printed = ReferenceIAFC((five_gaussians(math.pi / 6),) * 2, gamma_f=50.0, gamma_g=1.0,
                            k=(2.0, 1.0), p_matrix=((15.0, 5.0), (5.0, 5.0)),
                            projection=False, init_range=2.0, seed=0)
    assert law.n_adapted == 50
    theta0 = law.initial_adaptive_state()
    assert theta0.shape == (50,) and np.all(np.abs(theta0) <= 2.0)
    np.testing.assert_array_equal(theta0, printed.initial_adaptive_state())  # same draw
    rng = np.random.default_rng(8)
    for _ in range(5):
        x, r = rng.normal(scale=0.3, size=2), rng.normal(size=3)
        got, want = law(0.0, x, theta0, r), printed(0.0, x, theta0, r)
        assert got.u == pytest.approx(want.u, rel=RTOL, abs=ATOL)
        np.testing.assert_allclose(got.adaptive_rate, want.adaptive_rate, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("projection", [False, True])
def test_iafc_matches_the_reference_on_the_paper_grid(projection):
    ms = (GaussianMemberships.evenly_spaced(math.pi / 6, 5),) * 2
    law = IndirectAdaptiveFuzzy(ms, projection=projection, seed=4)
    ref_law = ReferenceIAFC(ms, projection=projection, seed=4)
    assert law.n_adapted == 50
    np.testing.assert_array_equal(law.initial_adaptive_state(), ref_law.initial_adaptive_state())
    rng = np.random.default_rng(5)
    for _ in range(20):
        x, r = rng.normal(scale=0.4, size=2), rng.normal(size=3)
        a = rng.uniform(-2, 2, size=50)
        if projection:
            a[25:] = np.abs(a[25:]) * (rng.uniform(size=25) > 0.3) + 0.05
        got, want = law(0.0, x, a, r), ref_law(0.0, x, a, r)
        assert got.u == pytest.approx(want.u, rel=RTOL, abs=ATOL)
        np.testing.assert_allclose(got.adaptive_rate, want.adaptive_rate, rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(got.z, want.z, rtol=RTOL, atol=ATOL)


# --------------------------------------------------------------------------- plants


def cartpole_xdot(t, x, u, g=9.8, mc=1.0, m=0.1, l=0.5, amp=0.01, freq=5.0):
    """Ex. 1 as typed from EQUATIONS.md, D = 0.01 sin 5t entering with the force."""
    x1, x2 = x
    den = l * (4 / 3 - m * math.cos(x1) ** 2 / (mc + m))
    f = (g * math.sin(x1) - m * l * x2**2 * math.cos(x1) * math.sin(x1) / (mc + m)) / den
    gg = (math.cos(x1) / (mc + m)) / den
    return np.array([x2, f + gg * (u + amp * math.sin(freq * t))]), (0.0, f), (1.0, gg)


def second_order_xdot(t, x, u, scale=1.0):
    """Ex. 2: D_1 = sin x_1, D_2 = 2 x_1 sin t."""
    x1, x2 = x
    f = (x1 * math.exp(-0.5 * x1), x1 * x2**2)
    g = (1 + x1**2, 3 + math.cos(x1 * x2))
    xdot = np.array([f[0] + g[0] * x2 + scale * math.sin(x1),
                     f[1] + g[1] * u + scale * 2 * x1 * math.sin(t)])
    return xdot, f, g


def arm_xdot(t, x, u, D=1.0, B=1.0, N=10.0, M=0.05, H=0.5, Km=10.0, tau_d=0.0):
    """Ex. 3: D q'' + B q' + N sin q = tau + tau_d, M tau' + H tau = u - K_m q'."""
    q, dq, tau = x
    xdot = np.array([dq, (tau + tau_d - B * dq - N * math.sin(q)) / D,
                     (u - Km * dq - H * tau) / M])
    f = (0.0, (-B * dq - N * math.sin(q)) / D, (-H * tau - Km * dq) / M)
    return xdot, f, (1.0, 1 / D, 1 / M)


@pytest.mark.parametrize(
    ("plant", "formula", "states"),
    [(CartPole(), cartpole_xdot, [(0.3, -1.2), (-0.7, 2.0)]),
     (CartPole(disturbance_amplitude=0.0), lambda t, x, u: cartpole_xdot(t, x, u, amp=0.0),
      [(0.3, -1.2)]),
     (SecondOrderSystem(), second_order_xdot, [(0.5, 0.5), (-1.1, 0.7)]),
     (SecondOrderSystem(disturbance_scale=0.0),
      lambda t, x, u: second_order_xdot(t, x, u, 0.0), [(0.5, 0.5)]),
     (OneLinkArm(), arm_xdot, [(0.4, 0.2, -0.2), (-1.3, -0.5, 2.0)]),
     (OneLinkArm(load_torque=0.4), lambda t, x, u: arm_xdot(t, x, u, tau_d=0.4),
      [(0.4, 0.2, -0.2)])],
)
def test_plant_dynamics_are_the_printed_equations(plant, formula, states):
    for x in states:
        for t, u in ((0.0, 0.0), (0.37, 1.5), (2.9, -3.0)):  # sin t, sin 5t nonzero
            x = np.array(x)
            xdot, f, g = formula(t, x, u)
            np.testing.assert_allclose(plant.dynamics(t, x, u), xdot, rtol=1e-13, atol=1e-15)
            lib_f, lib_g = plant.fg(x)
            np.testing.assert_allclose(lib_f, f, rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(lib_g, g, rtol=1e-13, atol=1e-15)
            ref = reference_plant(plant)
            np.testing.assert_allclose(ref.dynamics(t, x, u), xdot, rtol=1e-13, atol=1e-15)


# --------------------------------------------------------------------------- ideal backstepping


IDEAL = [(CartPole(), (3.0, 4.0)), (SecondOrderSystem(), (4.0, 2.5)),
         (OneLinkArm(), (8.0, 4.0, 3.0))]


@pytest.mark.parametrize(("plant", "gains"), IDEAL, ids=lambda v: type(v).__name__)
def test_ideal_backstepping_matches_the_reference(plant, gains):
    law = IdealBackstepping(plant, gains)
    ref_law = ReferenceIdeal(reference_plant(plant), gains)
    assert law.n_adapted == 0 and law.initial_adaptive_state().shape == (0,)
    rng = np.random.default_rng(11)
    for _ in range(20):
        x, r = rng.normal(scale=0.5, size=plant.order), rng.normal(size=plant.order + 1)
        got, want = law(0.3, x, np.zeros(0), r), ref_law(0.3, x, np.zeros(0), r)
        assert got.u == pytest.approx(want.u, rel=RTOL, abs=ATOL)
        np.testing.assert_allclose(got.z, want.z, rtol=RTOL, atol=ATOL)
        assert got.adaptive_rate.shape == (0,)


@pytest.mark.parametrize("impl", ["library", "reference"])
@pytest.mark.parametrize(("plant", "gains"), IDEAL, ids=lambda v: type(v).__name__)
def test_ideal_backstepping_gives_v_dot_minus_sum_k_z2(impl, plant, gains):
    """On the model (no disturbance) V = sum z_i^2 / 2 has V' = -sum k_i z_i^2 (KKK 1995).

    z' is a central difference along the flow: z(x + h x', y_m(t + h)) - z(x - h x',
    y_m(t - h)) over 2h, with y_m = 0.3 sin(1.3 t) (its derivatives exact). Error O(h^2):
    h = 1e-5 gives ~1e-9 relative; tolerance 1e-6."""
    quiet = {"CartPole": CartPole(disturbance_amplitude=0.0),
             "SecondOrderSystem": SecondOrderSystem(disturbance_scale=0.0),
             "OneLinkArm": OneLinkArm()}[type(plant).__name__]
    law = (IdealBackstepping(quiet, gains) if impl == "library"
           else ReferenceIdeal(reference_plant(quiet), gains))
    n = quiet.order

    def ref_at(t):  # y_m^(k) of 0.3 sin(1.3 t), k = 0..n
        return np.array([0.3 * 1.3**k * math.sin(1.3 * t + k * math.pi / 2)
                         for k in range(n + 1)])

    rng = np.random.default_rng(3)
    h = 1e-5
    for _ in range(5):
        t, x = rng.uniform(0, 5), rng.normal(scale=0.4, size=n)
        out = law(t, x, np.zeros(0), ref_at(t))
        xdot = quiet.dynamics(t, x, out.u)
        hi = law(t + h, x + h * xdot, np.zeros(0), ref_at(t + h)).z
        lo = law(t - h, x - h * xdot, np.zeros(0), ref_at(t - h)).z
        v_dot = float(out.z @ ((hi - lo) / (2 * h)))
        expected = -float(np.dot(gains, out.z**2))
        assert v_dot == pytest.approx(expected, rel=1e-6, abs=1e-9)
