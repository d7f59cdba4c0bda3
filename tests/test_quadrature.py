"""Product-integration rule: exact for s^alpha * polynomial, accurate for analytic factors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad

from flexwheel_jax.quadrature import gauss_legendre, singular_weights


@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.03, 1.5, 2.7])
@pytest.mark.parametrize("degree", [0, 3, 11])
def test_exact_for_power_times_polynomial(alpha, degree):
    s, _ = gauss_legendre(16, jnp.float64)
    weights = singular_weights(alpha, 16, jnp.float64)
    values = np.asarray(s) ** (alpha + degree)
    assert float(weights @ values) == pytest.approx(1.0 / (alpha + degree + 1.0), rel=1e-13)


@pytest.mark.parametrize("alpha", [0.5, 1.03, 1.5])
def test_analytic_factor_against_adaptive_quadrature(alpha):
    f = lambda x: x**alpha * np.exp(-3.0 * x) * np.cos(2.0 * x)
    reference = quad(lambda x: np.exp(-3.0 * x) * np.cos(2.0 * x), 0, 1, weight="alg", wvar=(alpha, 0.0),
                     epsabs=1e-15, epsrel=1e-14)[0]
    s, _ = gauss_legendre(32, jnp.float64)
    value = singular_weights(alpha, 32, jnp.float64) @ f(np.asarray(s))
    assert float(value) == pytest.approx(reference, rel=1e-13)


def test_weights_are_differentiable_in_the_exponent():
    s, _ = gauss_legendre(24, jnp.float64)

    def integral(alpha):
        return singular_weights(alpha, 24, jnp.float64) @ jnp.power(s, alpha)

    # d/da 1/(a+1) = -1/(a+1)^2
    assert float(jax.grad(integral)(jnp.asarray(1.03))) == pytest.approx(-1.0 / 2.03**2, rel=1e-10)


def test_float32_weights():
    weights = singular_weights(jnp.float32(1.03), 32, jnp.float32)
    assert weights.dtype == jnp.float32
    s, _ = gauss_legendre(32, jnp.float32)
    assert float(weights @ s**1.03) == pytest.approx(1.0 / 2.03, rel=1e-5)


@pytest.mark.parametrize("grading", [1, 2, 3])
@pytest.mark.parametrize("n", [0.5, 1.03, 1.5])
def test_graded_rule_is_exact_for_its_two_integrand_classes(grading, n):
    """arc_rule: smooth weights integrate polynomials of v (s = v^p), reduced singular weights s^n times them."""
    from flexwheel_jax.quadrature import arc_rule

    rule = arc_rule(jnp.asarray(n), 12, grading, jnp.float64)
    s = np.asarray(rule.s)
    for degree in (0, 1, 4):
        # smooth part: integral_0^1 s^degree ds = 1/(degree+1), exact while p*degree + p - 1 < 2N
        assert float(rule.smooth @ s**degree) == pytest.approx(1.0 / (degree + 1.0), rel=1e-13)
        # singular part: the weights multiply f/s^n, here f = s^(n + degree)
        assert float(rule.singular @ s**degree) == pytest.approx(1.0 / (n + degree + 1.0), rel=1e-13)


def test_graded_rule_resolves_a_boundary_layer_better_than_the_plain_rule():
    """The Janosi-type layer 1 - exp(-s/eps) at s = 0: the graded rule (p = 2) gains digits at equal nodes."""
    from flexwheel_jax.quadrature import arc_rule

    n, eps = 1.03, 0.01
    f = lambda x: (1.0 - np.exp(-x / eps)) * np.cos(x)
    split = 20.0 * eps        # adaptive quadrature on the layer and beyond it
    reference = sum(quad(lambda x: f(x) * x**n, a, b, epsabs=0.0, epsrel=1e-13, limit=200)[0]
                    for a, b in ((0.0, split), (split, 1.0)))
    errors = {}
    for grading in (1, 2):
        rule = arc_rule(jnp.asarray(n), 24, grading, jnp.float64)
        errors[grading] = abs(float(rule.singular @ f(np.asarray(rule.s))) - reference) / reference
    assert errors[2] < 1e-11                 # measured 1.5e-13 (plain rule: 1.1e-9)
    assert errors[2] < errors[1] / 100.0


def test_graded_rule_weights_are_differentiable_in_the_exponent():
    from flexwheel_jax.quadrature import arc_rule

    def integral(n):
        rule = arc_rule(n, 16, 2, jnp.float64)
        return rule.singular @ rule.s**2          # integral s^(n+2) = 1/(n+3)

    assert float(jax.grad(integral)(jnp.asarray(1.03))) == pytest.approx(-1.0 / 4.03**2, rel=1e-10)


@pytest.mark.parametrize("shape", [(7,), (3, 32), (2, 5, 18)])
def test_node_sum_is_the_sum_over_the_trailing_axis(shape):
    """`node_sum` (a product with ones, for XLA's CPU backend) against jnp.sum, values and derivative."""
    from flexwheel_jax.quadrature import node_sum

    values = jnp.asarray(np.random.default_rng(len(shape)).normal(size=shape))
    np.testing.assert_allclose(np.asarray(jax.jit(node_sum)(values)), np.sum(np.asarray(values), axis=-1),
                               rtol=1e-13, atol=1e-13)
    weights = jnp.linspace(0.5, 1.5, shape[-1])
    grad = jax.grad(lambda v: jnp.sum(node_sum(v * weights) ** 2))(values)
    expected = 2.0 * np.sum(np.asarray(values * weights), axis=-1, keepdims=True) * np.asarray(weights)
    np.testing.assert_allclose(np.asarray(grad), expected, rtol=1e-12)
