"""Decentralised AFBC (issue 12): one joint's decentralised controller is the single-joint
law bit for bit; N joints are N independent laws on their slices of the stacked state."""

from __future__ import annotations

import numpy as np

from fuzzyctl.core.fuzzy import GaussianMemberships
from fuzzyctl.laws.afbc import AdaptiveFuzzyBackstepping, StepDesign
from fuzzyctl.laws.decentralised import DecentralisedAFBC


def _law(k: float = 4.0) -> AdaptiveFuzzyBackstepping:
    def mf(lo, hi):
        c = np.linspace(lo, hi, 5)
        return GaussianMemberships(tuple(c), ((c[1] - c[0]) / 2,) * 5)

    ranges = (mf(-2.0, 2.0), mf(-3.0, 3.0), mf(-10.0, 10.0))
    fuzzy = {"gamma": 0.8, "lam": 0.5, "rate_psi": 70.0, "rate_theta": 8.0,
             "psi_nominal": 0.2, "theta_nominal": 0.2}
    return AdaptiveFuzzyBackstepping(
        [StepDesign(k=8.0, fuzzy=False), StepDesign(k=k, memberships=ranges[:2], **fuzzy),
         StepDesign(k=4.0, memberships=ranges, **fuzzy)], gamma_power=1)


def test_the_decentralised_law_on_one_joint_is_the_single_joint_law_bit_for_bit():
    law = _law()
    one = DecentralisedAFBC([law])
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, adaptive, ref = rng.normal(size=3), rng.uniform(0, 2, size=6), rng.normal(size=4)
        got, want = one(0.0, x, adaptive, [ref]), law(0.0, x, adaptive, ref)
        assert got.u.tobytes() == np.float64(want.u).tobytes()
        assert got.adaptive_rate.tobytes() == want.adaptive_rate.tobytes()
        assert got.z.tobytes() == want.z.tobytes()


def test_two_joints_are_two_laws_on_their_slices():
    a, b = _law(), _law(k=6.0)
    both = DecentralisedAFBC([a, b], names=["shoulder", "elbow"])
    assert both.order == 6 and both.n_adapted == a.n_adapted + b.n_adapted
    rng = np.random.default_rng(5)
    x, adaptive, refs = rng.normal(size=6), rng.uniform(0, 2, size=12), rng.normal(size=(2, 4))
    out = both(0.0, x, adaptive, refs)
    for j, law in enumerate((a, b)):
        want = law(0.0, x[3 * j:3 * j + 3], adaptive[6 * j:6 * j + 6], refs[j])
        assert out.u[j] == want.u
        np.testing.assert_array_equal(out.z[3 * j:3 * j + 3], want.z)
