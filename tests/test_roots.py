"""The scalar root finders (`flexwheel_jax.roots`): values, flags and implicit derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flexwheel_jax.roots import increasing_root, refined_root, refined_root_values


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


def test_refined_root_values_are_the_values_at_the_root_to_second_order():
    """The same root as `refined_root`, and values(x*) from the Newton step's own jvp, linearised from
    the coarse root to x*: off by values''/2 (x* - x_c)^2 only (here 1e-4 -> ~1e-8 relative)."""
    p = 2.0
    full = lambda x: jnp.exp(x) - p
    coarse = lambda x: jnp.exp(x) * (1.0 + 1e-4) - p
    values = lambda x: {"square": x * x, "exp3": jnp.exp(3.0 * x)}
    x, info = jax.jit(lambda: refined_root(full, coarse, -5.0, 5.0, 0.0, coarse_rtol=1e-3))()
    x2, got, info2 = jax.jit(lambda: refined_root_values(lambda x: (full(x), values(x)), coarse, -5.0, 5.0, 0.0,
                                                         coarse_rtol=1e-3))()
    assert float(x2) == float(x) and info2 == info
    step = 1e-4                                  # x* - x_c: the coarse root's offset, ln(1 + 1e-4)
    for name, want in values(x).items():
        second_order = {"square": 1.0, "exp3": 4.5 * float(want)}[name] * step * step
        assert abs(float(got[name]) - float(want)) <= 1.1 * second_order, name
        assert abs(float(got[name]) - float(want)) >= 0.5 * second_order, name    # linearised, not re-evaluated
