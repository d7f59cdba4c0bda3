"""Soil-mechanics factors against the values stated in the core issue."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import flexwheel_jax as fw
from flexwheel_jax.soil_mechanics import passive_factor, safe_power


def test_terzaghi_factors_at_33_degrees():
    factors = fw.terzaghi_factors(jnp.asarray(math.radians(33.0)))
    expected = dict(N_q=32.23, N_c=48.09, N_gamma=33.27, K_c=33.37, K_gamma=72.77)
    for name, value in expected.items():
        assert float(factors[name]) == pytest.approx(value, abs=0.006), name


def test_passive_factor_is_rankine():
    phi = math.radians(30.0)
    assert float(passive_factor(jnp.asarray(phi))) == pytest.approx(3.0, rel=1e-12)


def test_safe_power_has_finite_value_and_gradient_at_zero():
    import jax

    value, grad = jax.value_and_grad(lambda x: safe_power(x, 1.03))(jnp.asarray(0.0))
    assert float(value) == 0.0 and np.isfinite(float(grad))
    grad_n = jax.grad(lambda n: safe_power(jnp.asarray(0.0), n))(jnp.asarray(1.03))
    assert np.isfinite(float(grad_n))
