"""Risk measures of flexwheel_jax.design.statistics: values, gradients, bias, NaN safety, intervals."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import optimize, stats

from flexwheel_jax.design import statistics as rs

RNG = np.random.default_rng(20240607)
A = jnp.asarray(RNG.standard_normal(500))
B = jnp.asarray(RNG.standard_normal(500) * 3.0 + 1.0)


def stratified_normal(n):
    """A 'perfect' N(0, 1) sample: the normal quantiles at (i - 1/2)/n (no sampling noise)."""
    return stats.norm.ppf((np.arange(n) + 0.5) / n)


def central_difference(f, theta, step=1e-6):
    return (f(theta + step) - f(theta - step)) / (2 * step)


MEASURES = {
    "quantile upper": lambda x: rs.smoothed_quantile(x, 0.05, "upper"),
    "quantile lower": lambda x: rs.smoothed_quantile(x, 0.1, "lower"),
    "quantile fixed h": lambda x: rs.smoothed_quantile(x, 0.05, "upper", bandwidth=0.3),
    "cvar upper": lambda x: rs.cvar(x, 0.05, "upper"),
    "cvar lower": lambda x: rs.cvar(x, 0.0537, "lower"),
    "cvar objective smooth": lambda x: rs.cvar_objective(x, 4.0, 0.05, "upper", smoothing=0.2),
    "smoothed cvar upper": lambda x: rs.smoothed_cvar(x, 0.05, "upper"),
    "smoothed cvar lower": lambda x: rs.smoothed_cvar(x, 0.1, "lower", bandwidth=0.3),
    "exceedance": lambda x: rs.exceedance_probability(x, 5.0),
    "exceedance lower": lambda x: rs.exceedance_probability(x, -2.0, upper=False),
    "mean weighted": lambda x: rs.mean(x, jnp.linspace(0.0, 1.0, x.shape[0])),
}


@pytest.mark.parametrize("name", list(MEASURES))
def test_gradient_matches_central_difference(name):
    measure = MEASURES[name]
    f = lambda theta: measure(theta * A + B)         # x_i(theta) = theta a_i + b_i
    theta = 1.3
    grad = float(jax.grad(f)(theta))
    fd = float(central_difference(f, theta))
    assert np.isfinite(grad)
    assert grad == pytest.approx(fd, rel=1e-6, abs=1e-9)


def test_quantile_gradient_is_the_implicit_one():
    """At a fixed bandwidth dq/dx_i = phi_i / sum(phi_j), weights that sum to 1."""
    x = B
    h = 0.3
    q = rs.smoothed_quantile(x, 0.05, bandwidth=h)
    grad = jax.grad(lambda v: rs.smoothed_quantile(v, 0.05, bandwidth=h))(x)
    phi = stats.norm.pdf((np.asarray(x) - float(q)) / h)
    np.testing.assert_allclose(np.asarray(grad), phi / phi.sum(), rtol=1e-9, atol=1e-15)
    # With the data-dependent default bandwidth a shift of every sample still moves q by 1.
    assert float(jnp.sum(jax.grad(lambda v: rs.smoothed_quantile(v, 0.05))(x))) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("n, level", [(1000, 0.05), (1001, 0.05), (1000, 0.2)])
@pytest.mark.parametrize("tail", ["upper", "lower"])
def test_smoothed_quantile_tends_to_empirical_quantile(n, level, tail):
    """beta n not an integer: the order statistic; an integer: a point between the two."""
    x = np.random.default_rng(n).standard_normal(n)
    p = 1 - level if tail == "upper" else level
    empirical = np.quantile(x, p, method="averaged_inverted_cdf")
    q = [float(rs.smoothed_quantile(jnp.asarray(x), level, tail, bandwidth=h)) for h in (1e-2, 1e-4, 1e-7)]
    k = level * n
    if k != int(k):
        errors = [abs(v - empirical) for v in q]
        assert errors[-1] < 1e-6 and errors[-1] < errors[0]
    else:
        ordered = np.sort(x)
        gap = ordered[int(p * n) - 1], ordered[int(p * n)]     # x_(pn), x_(pn+1) ascending
        assert empirical == pytest.approx(0.5 * sum(gap), rel=1e-12)
        assert all(gap[0] - 1e-6 < v < gap[1] + 1e-6 for v in q[1:])


@pytest.mark.parametrize("tail, level", [("upper", 0.05), ("lower", 0.05), ("upper", 0.2)])
def test_smoothed_quantile_bias_on_a_normal_sample(tail, level):
    """Documented bias at Silverman's h: q_h = z sqrt(sigma^2 + h^2), further into the tail."""
    n = 2048
    x = stratified_normal(n)
    h = float(rs.silverman_bandwidth(jnp.asarray(x)))
    assert h == pytest.approx(1.06 * np.std(x) * n ** -0.2, rel=1e-12)
    z = stats.norm.ppf(1 - level) if tail == "upper" else stats.norm.ppf(level)
    q_h = float(rs.smoothed_quantile(jnp.asarray(x), level, tail))
    predicted = z * math.sqrt(1 + h * h)
    bias = predicted - z
    assert abs(bias) == pytest.approx(abs(z) * 0.026, rel=0.05)          # the docstring's 0.026 z sigma
    assert abs(bias) == pytest.approx(abs(z) * h * h / 2, rel=0.05)      # ~ z h^2 / (2 sigma)
    assert q_h == pytest.approx(predicted, abs=0.05 * abs(bias))
    empirical = np.quantile(x, 1 - level if tail == "upper" else level)
    assert np.sign(q_h - empirical) == np.sign(z)                         # conservative side
    assert abs(q_h - empirical) == pytest.approx(abs(bias), rel=0.1)


@pytest.mark.parametrize("tail", ["upper", "lower"])
@pytest.mark.parametrize("n, level", [(1000, 0.05), (1000, 0.0537), (333, 0.1), (50, 1.0)])
def test_cvar_formula_is_the_rockafellar_uryasev_optimum(tail, level, n):
    x = np.random.default_rng(7).gamma(2.0, 3.0, n)
    value = float(rs.cvar(jnp.asarray(x), level, tail))
    sign = 1.0 if tail == "upper" else -1.0          # upper: min_t F(t); lower: max_t G(t)
    ru = lambda t: sign * float(rs.cvar_objective(jnp.asarray(x), t, level, tail))
    grid = jnp.linspace(x.min(), x.max(), 5001)
    on_grid = jax.vmap(lambda t: sign * rs.cvar_objective(jnp.asarray(x), t, level, tail))(grid)
    best, spacing = float(jnp.min(on_grid)), float(grid[1] - grid[0])
    assert sign * value <= best + 1e-12
    assert best - sign * value <= spacing * max(1.0, 1.0 / level)
    result = optimize.minimize_scalar(ru, bounds=(x.min(), x.max()), method="bounded",
                                      options=dict(xatol=1e-10))
    assert sign * value == pytest.approx(result.fun, rel=1e-8, abs=1e-8)
    # Order-statistic form: the mean of the worst fraction.
    if level * n == int(level * n):
        tail_values = np.sort(x)[::-1][:int(level * n)] if tail == "upper" else np.sort(x)[:int(level * n)]
        assert value == pytest.approx(tail_values.mean(), rel=1e-12)


@pytest.mark.parametrize("tail", ["upper", "lower"])
def test_smoothed_cvar_is_the_ru_minimum_of_the_smoothed_distribution(tail):
    """CVaR_h = min_t F_h(t) (a grid over t), -> the sorted CVaR as h -> 0, and on a normal sample
    the documented bias: the distance from the mean grows by sqrt(1 + h^2/sigma^2)."""
    x = np.random.default_rng(5).gamma(2.0, 3.0, 800)
    h, level = 0.4, 0.1
    value = float(rs.smoothed_cvar(jnp.asarray(x), level, tail, bandwidth=h))
    y = x if tail == "upper" else -x
    ru = lambda t: t + h * np.mean((y - t) / h * stats.norm.cdf((y - t) / h) + stats.norm.pdf((y - t) / h)) / level
    best = optimize.minimize_scalar(ru, bounds=(y.min(), y.max()), method="bounded", options=dict(xatol=1e-10))
    assert (value if tail == "upper" else -value) == pytest.approx(best.fun, rel=1e-9)
    x = jnp.asarray(x)
    exact = float(rs.cvar(x, level, tail))
    assert float(rs.smoothed_cvar(x, level, tail, bandwidth=1e-6)) == pytest.approx(exact, rel=1e-6)
    n = 2048
    z = jnp.asarray(stratified_normal(n))
    hs = float(rs.silverman_bandwidth(z))
    sign = 1.0 if tail == "upper" else -1.0
    smooth = float(rs.smoothed_cvar(z, 0.1, tail))
    population = sign * stats.norm.pdf(stats.norm.ppf(0.9)) / 0.1
    assert smooth == pytest.approx(population * math.sqrt(1 + hs * hs), rel=2e-3)
    quantile = float(rs.smoothed_quantile(z, 0.1, tail))
    assert float(rs.smoothed_cvar(z, 0.1, tail, quantile=quantile)) == pytest.approx(smooth, rel=1e-12)


def test_traced_levels_share_one_compiled_quantile():
    levels = jnp.asarray([0.05, 0.1, 0.3])
    batched = jax.jit(jax.vmap(lambda p: rs.smoothed_quantile(B, p, "upper", bandwidth=0.2)))(levels)
    for p, q in zip([0.05, 0.1, 0.3], np.asarray(batched)):
        assert q == pytest.approx(float(rs.smoothed_quantile(B, p, "upper", bandwidth=0.2)), rel=1e-12)


def test_cvar_objective_smoothing_bound():
    x = jnp.asarray(B)
    for tail, sign in (("upper", 1.0), ("lower", -1.0)):
        for t in (-2.0, 1.0, 4.0):
            exact = float(rs.cvar_objective(x, t, 0.1, tail))
            smooth = float(rs.cvar_objective(x, t, 0.1, tail, smoothing=0.05))
            assert 0.0 <= sign * (smooth - exact) <= 0.05 * math.log(2) / 0.1 + 1e-12


def test_exceedance_probability_exact_and_smooth():
    n, threshold = 4096, 1.645
    x = jnp.asarray(stratified_normal(n))
    exact = float(rs.exceedance_probability_exact(x, threshold))
    assert exact == pytest.approx(np.mean(np.asarray(x) > threshold), abs=0)
    # h -> 0: the smooth probability is the indicator mean.
    assert float(rs.exceedance_probability(x, threshold, bandwidth=1e-9)) == pytest.approx(exact, abs=1e-12)
    # At Silverman's h: P(X + hZ > t) = 1 - Phi(t / sqrt(1 + h^2)), above the exact tail mass.
    h = float(rs.silverman_bandwidth(x))
    smooth = float(rs.exceedance_probability(x, threshold))
    assert smooth == pytest.approx(1 - stats.norm.cdf(threshold / math.sqrt(1 + h * h)), abs=2e-4)
    assert smooth > exact
    lower = float(rs.exceedance_probability(x, -threshold, upper=False))
    assert lower == pytest.approx(smooth, rel=1e-9)
    assert float(rs.exceedance_probability_exact(x, -threshold, upper=False)) == pytest.approx(exact, abs=0)


def test_invalid_samples_count_as_violations():
    x = jnp.asarray([0.0, 1.0, 2.0, 3.0, jnp.nan, -jnp.inf, 10.0, 0.5])
    valid = jnp.asarray([True, True, True, True, False, False, False, True])
    assert float(rs.exceedance_probability_exact(x, 2.5, valid=valid)) == pytest.approx(4 / 8)
    assert float(rs.exceedance_probability_exact(x, 2.5, upper=False, valid=valid)) == pytest.approx(7 / 8)
    f = lambda v: rs.exceedance_probability(v, 2.5, bandwidth=1e-6, valid=valid)
    assert float(f(x)) == pytest.approx(4 / 8, abs=1e-12)
    grad = jax.grad(lambda v: rs.exceedance_probability(v, 2.5, valid=valid))(x)
    assert bool(jnp.all(jnp.isfinite(grad)))
    np.testing.assert_array_equal(np.asarray(grad)[~np.asarray(valid)], 0.0)
    assert float(rs.exceedance_probability(x, 2.5, valid=jnp.zeros(8, bool))) == 1.0


FUNCTIONS = {
    "smoothed_quantile upper": lambda x: rs.smoothed_quantile(x, 0.05),
    "smoothed_quantile lower": lambda x: rs.smoothed_quantile(x, 0.05, "lower"),
    "cvar upper": lambda x: rs.cvar(x, 0.05),
    "cvar lower": lambda x: rs.cvar(x, 0.05, "lower"),
    "cvar_objective": lambda x: rs.cvar_objective(x, 2.0, 0.05),
    "smoothed_cvar": lambda x: rs.smoothed_cvar(x, 0.05),
    "cvar_objective smooth": lambda x: rs.cvar_objective(x, 2.0, 0.05, smoothing=0.1),
    "exceedance at the value": lambda x: rs.exceedance_probability(x, 2.0),
    "exceedance below": lambda x: rs.exceedance_probability(x, 1.0),
    "silverman_bandwidth": lambda x: rs.silverman_bandwidth(x),
    "mean": lambda x: rs.mean(x),
}


@pytest.mark.parametrize("constant", [2.0, 0.0])
@pytest.mark.parametrize("name", list(FUNCTIONS))
def test_constant_samples_give_no_nan(name, constant):
    x = jnp.full(64, constant)
    f = FUNCTIONS[name]
    value, grad = jax.jit(jax.value_and_grad(f))(x)
    assert bool(jnp.isfinite(value)) and bool(jnp.all(jnp.isfinite(grad)))
    if name.startswith(("smoothed", "cvar upper", "cvar lower", "mean")):
        assert float(value) == pytest.approx(constant, abs=1e-5)
        # A common shift moves the measure by 1 (up to the bandwidth floor's 1e-6 max|x| share).
        assert float(jnp.sum(grad)) == pytest.approx(1.0, rel=1e-5)


def test_float32_inputs_stay_float32():
    x = jnp.asarray(np.asarray(B), jnp.float32)
    for f in (FUNCTIONS["smoothed_quantile upper"], FUNCTIONS["cvar upper"], FUNCTIONS["exceedance below"]):
        value = f(x)
        assert value.dtype == jnp.float32 and bool(jnp.isfinite(value))


def test_bad_arguments_name_the_value():
    with pytest.raises(ValueError, match="level = 1.5 is outside"):
        rs.cvar(A, 1.5)
    with pytest.raises(ValueError, match="tail = 'middle'"):
        rs.smoothed_quantile(A, 0.05, "middle")
    with pytest.raises(ValueError, match=r"level = 1 is outside \(0, 1\)"):
        rs.smoothed_quantile(A, 1.0)


def test_wilson_interval_known_values():
    # Wilson (1927); e.g. R binom::binom.wilson(5, 10) = 0.2365931, 0.7634069.
    interval = rs.probability_interval(5, 10)
    assert interval.estimate == 0.5
    assert (interval.lower, interval.upper) == pytest.approx((0.2365931, 0.7634069), abs=1e-7)
    zero = rs.probability_interval(0, 10)
    z = stats.norm.ppf(0.975)
    assert (zero.lower, zero.upper) == pytest.approx((0.0, z * z / (10 + z * z)), abs=1e-12)
    full = rs.probability_interval(10, 10, confidence=0.9)
    assert full.upper == 1.0 and full.lower == pytest.approx(10 / (10 + stats.norm.ppf(0.95) ** 2), rel=1e-12)


def test_quantile_interval_order_statistics_and_coverage():
    n, level = 400, 0.05
    rng = np.random.default_rng(3)
    x = rng.standard_normal(n)
    interval = rs.quantile_interval(x, level)
    ordered = np.sort(x)
    low = int(stats.binom.ppf(0.025, n, 0.95))
    high = int(stats.binom.ppf(0.975, n, 0.95)) + 1
    assert (interval.lower, interval.upper) == (ordered[low - 1], ordered[high - 1])
    truth = stats.norm.ppf(0.95)
    covered = [(lambda i: i.lower <= truth <= i.upper)(rs.quantile_interval(rng.standard_normal(n), level))
               for _ in range(400)]
    assert 0.92 <= np.mean(covered) <= 0.995
    lower = rs.quantile_interval(x, level, tail="lower")
    assert lower.lower <= np.quantile(x, 0.05) <= lower.upper


def test_mean_and_cvar_intervals_cover():
    rng = np.random.default_rng(11)
    level, n = 0.05, 4000
    truth_cvar = -math.log(level) + 1.0          # CVaR of Exp(1): VaR + 1 (memorylessness)
    cvar_hits, mean_hits = [], []
    for _ in range(200):
        x = rng.exponential(1.0, n)
        c = rs.cvar_interval(x, level)
        m = rs.mean_interval(x)
        cvar_hits.append(c.lower <= truth_cvar <= c.upper)
        mean_hits.append(m.lower <= 1.0 <= m.upper)
        assert c.estimate == pytest.approx(float(rs.cvar(jnp.asarray(x), level)), rel=1e-12)
    assert 0.88 <= np.mean(cvar_hits) <= 0.99
    assert 0.9 <= np.mean(mean_hits) <= 0.99
    mirrored = rs.cvar_interval(-x, level, tail="lower")
    assert mirrored.estimate == pytest.approx(-c.estimate) and mirrored.lower == pytest.approx(-c.upper)
