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
