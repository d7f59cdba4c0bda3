"""The scalar root finders (`flexwheel_jax.roots`): values, flags and implicit derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flexwheel_jax.roots import increasing_root, refined_root


def test_increasing_root_value_and_implicit_derivative():
    """x* = p^(1/3) of x^3 - p on (0, 2]: value, and dx*/dp = 1/(3 p^(2/3)) from custom_root."""

    def root(p):
        x, info = increasing_root(lambda x: x**3 - p, 0.0, 2.0, 1.0)
        return x, info

    x, info = jax.jit(root)(jnp.asarray(3.0))
    assert bool(info.bracketed) and bool(info.converged)
    assert float(x) == pytest.approx(3.0 ** (1 / 3), rel=1e-14)
    slope = jax.grad(lambda p: root(p)[0])(jnp.asarray(3.0))
    assert float(slope) == pytest.approx(1.0 / (3.0 * 3.0 ** (2 / 3)), rel=1e-12)


def test_increasing_root_without_a_root_is_flagged():
    x, info = jax.jit(lambda p: increasing_root(lambda x: x - p, 0.0, 1.0, 0.5))(jnp.asarray(1.5))
    assert not bool(info.bracketed) and float(x) == 1.0      # the finite placeholder `upper`


def test_refined_root_finishes_the_coarse_root_with_one_newton_step():
    """The coarse residual's root is off by 1e-4; one Newton step of the full residual removes it
    to second order, and the derivative is the full residual's implicit one."""

    def root(p):
        full = lambda x: jnp.exp(x) - p
        coarse = lambda x: jnp.exp(x) * (1.0 + 1e-4) - p
        return refined_root(full, coarse, -5.0, 5.0, 0.0, coarse_rtol=1e-3)

    x, info = jax.jit(root)(jnp.asarray(2.0))
    assert bool(info.bracketed) and bool(info.converged)
    assert float(x) == pytest.approx(np.log(2.0), abs=1e-8)        # (1e-4)^2 / 2: the second-order rest
    # the implicit derivative 1 / F'(x) of the full residual, at the returned x
    assert float(jax.grad(lambda p: root(p)[0])(jnp.asarray(2.0))) == pytest.approx(float(jnp.exp(-x)), rel=1e-12)


def test_refined_root_beyond_the_bracket_is_no_root():
    """The coarse residual has its root inside (0, 1], the full one just beyond 1: no root."""
    full = lambda x: x - 1.0005
    coarse = lambda x: x - 0.9999
    x, info = jax.jit(lambda: refined_root(full, coarse, 0.0, 1.0, 0.5, coarse_rtol=1e-3))()
    assert not bool(info.bracketed) and float(x) == 1.0
    x, info = jax.jit(lambda: refined_root(lambda x: x - 0.9995, coarse, 0.0, 1.0, 0.5, coarse_rtol=1e-3))()
    assert bool(info.bracketed) and float(x) == pytest.approx(0.9995, abs=1e-14)
