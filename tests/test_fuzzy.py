"""Fuzzy basis (Eqs. 12-16) and the jets that differentiate it."""

import numpy as np
import pytest

from fuzzyctl.errors import ConfigError
from fuzzyctl.fuzzy import FuzzyBasis, GaussianMemberships
from fuzzyctl.jet import JetSpace, cos, sin

RNG = np.random.default_rng(7)


def make_basis(n_inputs: int) -> FuzzyBasis:
    return FuzzyBasis(
        [GaussianMemberships.evenly_spaced(1.0 + j, 3 + j) for j in range(n_inputs)]
    )


@pytest.mark.parametrize("n_inputs", [1, 2, 3])
def test_partition_of_unity_on_a_batch(n_inputs):
    basis = make_basis(n_inputs)
    x = RNG.normal(scale=2.0, size=(50, n_inputs))
    xi = basis(x)
    assert xi.shape == (50, basis.n_rules)
    assert basis.n_rules == int(np.prod([3 + j for j in range(n_inputs)]))
    np.testing.assert_allclose(xi.sum(axis=-1), 1.0, rtol=0, atol=1e-14)
    assert np.all(xi > 0)


@pytest.mark.parametrize("n_inputs", [1, 2, 3])
def test_jacobian_matches_central_differences(n_inputs):
    basis = make_basis(n_inputs)
    x = RNG.normal(size=(10, n_inputs))
    _, jac = basis.jacobian(x)
    eps = 1e-6
    for j in range(n_inputs):
        step = np.zeros(n_inputs)
        step[j] = eps
        fd = (basis(x + step) - basis(x - step)) / (2 * eps)
        np.testing.assert_allclose(jac[..., j], fd, rtol=0, atol=1e-8)


def test_jet_basis_matches_numpy_basis_and_jacobian():
    basis = make_basis(2)
    x0 = np.array([0.3, -0.7])
    space = JetSpace(2, 2)
    xi_jet = basis.jet(space.variables(x0))
    xi, jac = basis.jacobian(x0)
    np.testing.assert_allclose(xi_jet.value, xi, rtol=1e-13)
    np.testing.assert_allclose(xi_jet.gradient, jac, rtol=1e-10, atol=1e-14)


def test_jet_second_derivatives_against_closed_form():
    # f = sin(x) * exp(y) / (1 + x^2) ** 0.5 + tanh(x y): Hessian by finite differences.
    def f_num(v):
        x, y = v
        return np.sin(x) * np.exp(y) / np.sqrt(1 + x * x) + np.tanh(x * y) + np.cos(y)

    v0 = np.array([0.4, -0.3])
    space = JetSpace(2, 2)
    x, y = space.variables(v0)
    jet = sin(x) * y.exp() / (x * x + 1.0).sqrt() + (x * y).tanh() + cos(y)
    assert jet.value == pytest.approx(f_num(v0), abs=1e-14)
    eps = 1e-4
    hess = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            ei, ej = np.eye(2)[i] * eps, np.eye(2)[j] * eps
            hess[i, j] = (f_num(v0 + ei + ej) - f_num(v0 + ei - ej) - f_num(v0 - ei + ej)
                          + f_num(v0 - ei - ej)) / (4 * eps * eps)
    # Taylor coefficients: c_(2,0) = f_xx / 2, c_(1,1) = f_xy, c_(0,2) = f_yy / 2.
    coef = dict(zip(space.monomials, jet.coef, strict=True))
    assert coef[(2, 0)] * 2 == pytest.approx(hess[0, 0], abs=1e-6)
    assert coef[(1, 1)] == pytest.approx(hess[0, 1], abs=1e-6)
    assert coef[(0, 2)] * 2 == pytest.approx(hess[1, 1], abs=1e-6)


def test_jet_derivative_lowers_order_exactly():
    space = JetSpace(1, 3)
    (x,) = space.variables(np.array([0.5]))
    cube = x * x * x
    d = cube.deriv(0)  # 3 x^2: value 0.75, slope 3
    assert d.value == pytest.approx(0.75)
    assert d.gradient[0] == pytest.approx(3.0)


def test_bad_memberships_are_refused():
    with pytest.raises(ConfigError, match="widths must be finite and > 0"):
        GaussianMemberships(centres=(0.0, 1.0), widths=(1.0, 0.0))
    with pytest.raises(ConfigError, match="equal length"):
        GaussianMemberships(centres=(0.0, 1.0), widths=(1.0,))
    with pytest.raises(ConfigError, match="half_range must be finite and > 0"):
        GaussianMemberships.evenly_spaced(-1.0)
    with pytest.raises(ValueError, match="trailing dimension of x must be 2"):
        make_basis(2)(np.zeros((4, 3)))


def test_far_outside_the_membership_range_the_basis_stays_a_partition():
    basis = make_basis(2)
    xi = basis(np.array([[1e3, -1e4], [50.0, 0.0]]))
    assert np.all(np.isfinite(xi))
    np.testing.assert_allclose(xi.sum(axis=-1), 1.0, atol=1e-14)
    space = JetSpace(2, 1)
    jet = basis.jet(space.variables(np.array([60.0, -70.0])))
    assert np.all(np.isfinite(jet.coef))
