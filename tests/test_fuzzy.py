"""Fuzzy basis (Eqs. 12-16), its factorised norm, and the compiled Taylor jets
(fuzzyctl.core.taylor) that differentiate the laws."""

import math

import numpy as np
import pytest
from reference import fuzzy as ref_fuzzy
from reference.jet import JetSpace
from reference.jet import cos as ref_cos
from reference.jet import sin as ref_sin

from fuzzyctl.core import taylor
from fuzzyctl.core.fuzzy import FuzzyBasis, GaussianMemberships, norm_sq
from fuzzyctl.errors import ConfigError

RNG = np.random.default_rng(7)


def make_inputs(n_inputs: int) -> list[GaussianMemberships]:
    return [GaussianMemberships.evenly_spaced(1.0 + j, 3 + j) for j in range(n_inputs)]


def make_basis(n_inputs: int) -> FuzzyBasis:
    return FuzzyBasis(make_inputs(n_inputs))


# --------------------------------------------------------------------------- basis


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
def test_basis_matches_the_rule_by_rule_reference(n_inputs):
    """Eq. (14) rule by rule (tests/reference/fuzzy.py): same values, same rule order."""
    inputs = make_inputs(n_inputs)
    basis = FuzzyBasis(inputs)
    for x in RNG.normal(scale=1.5, size=(10, n_inputs)):
        np.testing.assert_allclose(basis(x), ref_fuzzy.basis(inputs, x), rtol=1e-13,
                                   atol=1e-16)


def test_basis_by_hand():
    """One input with memberships (c, w) = (-1, 1), (1, 0.5) at x = 0.2."""
    basis = FuzzyBasis([GaussianMemberships(centres=(-1.0, 1.0), widths=(1.0, 0.5))])
    mu = np.array([math.exp(-0.5 * 1.2**2), math.exp(-0.5 * (0.8 / 0.5) ** 2)])
    np.testing.assert_allclose(basis(np.array([0.2])), mu / mu.sum(), rtol=1e-14)


@pytest.mark.parametrize("n_inputs", [1, 2, 3])
def test_jacobian_matches_central_differences(n_inputs):
    basis = make_basis(n_inputs)
    x = RNG.normal(size=(10, n_inputs))
    xi, jac = basis.jacobian(x)
    np.testing.assert_allclose(xi, basis(x), rtol=1e-15)
    eps = 1e-6
    for j in range(n_inputs):
        step = np.zeros(n_inputs)
        step[j] = eps
        fd = (basis(x + step) - basis(x - step)) / (2 * eps)
        # central differences of a quantity in [0, 1]: error ~1e-10
        np.testing.assert_allclose(jac[..., j], fd, rtol=0, atol=1e-8)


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
    # far out, every grade underflows but the nearest rule takes the whole weight
    np.testing.assert_allclose(xi[0, 2 * 4 + 0], 1.0, atol=1e-14)  # rule (c = 1, c = -2)


# --------------------------------------------------------------------------- ||xi||^2


@pytest.mark.parametrize("n_inputs", [1, 2, 3])
def test_factorised_norm_equals_the_sum_over_rules(n_inputs):
    """||xi||^2 = prod_j (sum_c mu_jc^2) / (sum_c mu_jc)^2 (fuzzyctl.core.fuzzy) equals
    sum_l xi_l^2 over the rule grid, at order 0 and with derivatives (order 2)."""
    inputs = make_inputs(n_inputs)
    basis = FuzzyBasis(inputs)
    space0 = taylor.jet_space(n_inputs, 0)
    space2 = taylor.jet_space(n_inputs, 2)
    for x in RNG.normal(scale=1.5, size=(10, n_inputs)):
        got = norm_sq(space0, basis.table, 0, np.ascontiguousarray(x))
        assert got == pytest.approx(float(np.sum(basis(x) ** 2)), rel=1e-13)
        jet = norm_sq(space2, basis.table, 0, taylor.variables(space2, x))
        want = ref_fuzzy.norm_sq_jet(inputs, JetSpace(n_inputs, 2).variables(x)).coef
        np.testing.assert_allclose(jet, want, rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_norm_jet_with_unequal_widths_and_more_variables(order):
    """The jet of ||xi||^2 (built from each input's power series) against the sum over
    the rule grid on the reference jets: memberships of unequal widths (equal widths hide
    some errors in the series, a common factor cancelling in the ratio), a jet space with
    one variable more than the basis has inputs (the law's case: step i's basis over
    x_1..x_i, jets over x_1..x_n), up to order 3."""
    inputs = [GaussianMemberships((-1.0, 0.2, 1.5), (0.4, 0.9, 0.6)),
              GaussianMemberships((-2.0, 0.0, 0.5, 2.0), (1.2, 0.5, 0.8, 0.3))]
    basis = FuzzyBasis(inputs)
    space = taylor.jet_space(3, order)
    for x in RNG.normal(scale=1.0, size=(6, 3)):
        jet = norm_sq(space, basis.table, 0, taylor.variables(space, x))
        want = ref_fuzzy.norm_sq_jet(inputs, JetSpace(3, order).variables(x)[:2]).coef
        np.testing.assert_allclose(jet, want, rtol=1e-10, atol=1e-12)


def test_factorised_norm_far_outside_the_range():
    basis = make_basis(2)
    x = np.array([60.0, -70.0])
    got = norm_sq(taylor.jet_space(2, 0), basis.table, 0, x)
    assert got == pytest.approx(float(np.sum(basis(x) ** 2)), rel=1e-13)
    space = taylor.jet_space(2, 1)
    assert np.all(np.isfinite(norm_sq(space, basis.table, 0, taylor.variables(space, x))))


# --------------------------------------------------------------------------- taylor jets


def test_coefficient_layout_is_the_reference_layout():
    for n, order in ((1, 3), (2, 2), (3, 3)):
        monos = taylor.monomials(n, order)
        assert monos == JetSpace(n, order).monomials
        assert monos[0] == (0,) * n
        assert monos[1 : 1 + n] == [tuple(int(i == l) for i in range(n)) for l in range(n)]
        assert taylor.jet_space(n, order).size == len(monos)


def test_jet_second_derivatives_against_finite_differences():
    # f = sin(x) exp(y) / sqrt(1 + x^2) + tanh(x y) + cos(y): Hessian by finite differences.
    def f_num(v):
        x, y = v
        return np.sin(x) * np.exp(y) / np.sqrt(1 + x * x) + np.tanh(x * y) + np.cos(y)

    v0 = np.array([0.4, -0.3])
    sp = taylor.jet_space(2, 2)
    x, y = taylor.variables(sp, v0)
    root = taylor.sqrt(sp, taylor.shift(sp, taylor.mul(sp, x, x), 1.0))
    jet = taylor.add(sp,
        taylor.add(sp, taylor.mul(sp, taylor.mul(sp, taylor.sin(sp, x), taylor.exp(sp, y)),
                              taylor.reciprocal(sp, root)),
                   taylor.tanh(sp, taylor.mul(sp, x, y))),
        taylor.cos(sp, y))
    assert taylor.value(jet) == pytest.approx(f_num(v0), abs=1e-14)
    eps = 1e-4
    hess = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            ei, ej = np.eye(2)[i] * eps, np.eye(2)[j] * eps
            hess[i, j] = (f_num(v0 + ei + ej) - f_num(v0 + ei - ej) - f_num(v0 - ei + ej)
                          + f_num(v0 - ei - ej)) / (4 * eps * eps)
    # Taylor coefficients: c_(2,0) = f_xx / 2, c_(1,1) = f_xy, c_(0,2) = f_yy / 2.
    # Second differences with eps = 1e-4: error O(eps^2) + round-off 1e-16/eps^2 ~ 1e-8.
    coef = dict(zip(taylor.monomials(2, 2), jet, strict=True))
    assert coef[(2, 0)] * 2 == pytest.approx(hess[0, 0], abs=1e-6)
    assert coef[(1, 1)] == pytest.approx(hess[0, 1], abs=1e-6)
    assert coef[(0, 2)] * 2 == pytest.approx(hess[1, 1], abs=1e-6)
    # and the gradient, against closed forms
    s, c, e, r = math.sin(0.4), math.cos(0.4), math.exp(-0.3), math.sqrt(1.16)
    sech2 = 1 - math.tanh(-0.12) ** 2
    fx = c * e / r - s * e * 0.4 / r**3 + sech2 * -0.3
    fy = s * e / r + sech2 * 0.4 - math.sin(-0.3)
    assert coef[(1, 0)] == pytest.approx(fx, rel=1e-13)
    assert coef[(0, 1)] == pytest.approx(fy, rel=1e-13)


def test_jet_derivative_lowers_order_exactly():
    sp = taylor.jet_space(1, 3)
    (x,) = taylor.variables(sp, np.array([0.5]))
    cube = taylor.mul(sp, taylor.mul(sp, x, x), x)
    np.testing.assert_allclose(cube, [0.125, 0.75, 1.5, 1.0], rtol=1e-15)
    d = taylor.deriv(sp, cube, 0)  # 3 x^2 = 0.75 + 3 h + 3 h^2, top coefficient lost
    np.testing.assert_allclose(d, [0.75, 3.0, 3.0, 0.0], rtol=1e-15)
    dd = taylor.deriv(sp, d, 0)  # 6 x = 3 + 6 h
    np.testing.assert_allclose(dd, [3.0, 6.0, 0.0, 0.0], rtol=1e-15)
    # several variables: d/dy of x^2 y = x^2 (order 3 in 2 variables)
    sp2 = taylor.jet_space(2, 3)
    x, y = taylor.variables(sp2, np.array([0.5, -2.0]))
    dy = taylor.deriv(sp2, taylor.mul(sp2, taylor.mul(sp2, x, x), y), 1)
    coef = dict(zip(taylor.monomials(2, 3), dy, strict=True))
    assert (coef[(0, 0)], coef[(1, 0)], coef[(2, 0)]) == pytest.approx((0.25, 1.0, 1.0))
    assert all(v == 0.0 for m, v in coef.items() if m not in ((0, 0), (1, 0), (2, 0)))
    assert taylor.deriv(taylor.jet_space(2, 0), 1.5, 0) == 0.0  # order 0: no derivative


# f^(k)(v), k = 0..3, of each elementary function, typed from calculus.
CLOSED_FORMS = {
    "exp": lambda v: [math.exp(v)] * 4,
    "tanh": lambda v: (lambda t: [t, 1 - t * t, -2 * t * (1 - t * t),
                                  -2 * (1 - t * t) * (1 - 3 * t * t)])(math.tanh(v)),
    "sqrt": lambda v: [v**0.5, 0.5 * v**-0.5, -0.25 * v**-1.5, 0.375 * v**-2.5],
    "reciprocal": lambda v: [1 / v, -(v**-2), 2 * v**-3, -6 * v**-4],
    "sin": lambda v: [math.sin(v), math.cos(v), -math.sin(v), -math.cos(v)],
    "cos": lambda v: [math.cos(v), -math.sin(v), -math.cos(v), math.sin(v)],
}


@pytest.mark.parametrize("name", sorted(CLOSED_FORMS))
@pytest.mark.parametrize("v", [0.7, 1.9])
def test_elementary_functions_against_closed_forms(name, v):
    fn = getattr(taylor, name)
    d = CLOSED_FORMS[name](v)
    # order 0: plain floats
    assert fn(taylor.jet_space(1, 0), v) == pytest.approx(d[0], rel=1e-15)
    # order 3 in one variable: c_k = f^(k)(v) / k!
    sp = taylor.jet_space(1, 3)
    (x,) = taylor.variables(sp, np.array([v]))
    np.testing.assert_allclose(fn(sp, x), [d[k] / math.factorial(k) for k in range(4)],
                               rtol=1e-13)
    # order 3 in two variables, inner a = v + 2 x - 0.5 y (at x = y = 0, ... as offsets):
    # c_(i,j) = f^(i+j)(v) / (i+j)! * binom(i+j, i) 2^i (-0.5)^j
    sp2 = taylor.jet_space(2, 3)
    x, y = taylor.variables(sp2, np.array([0.0, 0.0]))
    inner = taylor.shift(sp2, taylor.add(sp2, taylor.scale(sp2, x, 2.0),
                                         taylor.scale(sp2, y, -0.5)), v)
    got = dict(zip(taylor.monomials(2, 3), fn(sp2, inner), strict=True))
    for (i, j), c in got.items():
        k = i + j
        want = d[k] / math.factorial(k) * math.comb(k, i) * 2.0**i * (-0.5) ** j
        assert c == pytest.approx(want, rel=1e-13, abs=1e-15), (i, j)


def test_products_and_compositions_match_the_reference_jets():
    """A mixed expression in 3 variables at order 3, coefficient by coefficient, against
    tests/reference/jet.py (an independent numpy implementation of the same algebra)."""
    x0 = np.array([0.3, -0.6, 1.1])
    sp = taylor.jet_space(3, 3)
    a, b, c = taylor.variables(sp, x0)
    ra, rb, rc = JetSpace(3, 3).variables(x0)
    got = taylor.sub(sp,
        taylor.mul(sp, taylor.tanh(sp, taylor.mul(sp, a, b)), taylor.sin(sp, c)),
        taylor.scale(sp, taylor.abs_(sp, taylor.mul(sp, b, taylor.exp(sp, c))), 0.7))
    want = (ra * rb).tanh() * ref_sin(rc) - (rb * rc.exp()).abs() * 0.7
    np.testing.assert_allclose(got, want.coef, rtol=1e-12, atol=1e-14)
    got2 = taylor.mul(sp, taylor.cos(sp, a), taylor.reciprocal(sp, taylor.shift(sp, c, 2.0)))
    want2 = ref_cos(ra) * (rc + 2.0).reciprocal()
    np.testing.assert_allclose(got2, want2.coef, rtol=1e-12, atol=1e-14)


def test_abs_flips_the_whole_jet_where_the_value_is_negative():
    sp = taylor.jet_space(2, 2)
    x, y = taylor.variables(sp, np.array([-0.5, 0.2]))
    p = taylor.mul(sp, x, y)  # -0.1 - ... : negative
    np.testing.assert_array_equal(taylor.abs_(sp, p), -p)
    np.testing.assert_array_equal(taylor.abs_(sp, taylor.scale(sp, p, -1.0)), -p)
    assert taylor.abs_(sp, -0.25) == 0.25
