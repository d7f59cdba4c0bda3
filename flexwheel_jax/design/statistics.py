"""Risk measures of a sampled quantity for robust design, and intervals to verify them.

The JAX functions take the n samples x_i of one output (any unit; the result has the
same unit) and are traceable, differentiable and NaN-free (constant samples included).
`level` is always a tail probability beta in (0, 1): "upper" is the tail of a minimised
quantity or of a limit (large x is bad), "lower" the tail of a maximised one (small x is bad).

    mean                  E[X]
    cvar                  CVaR_beta, Rockafellar & Uryasev, J. Risk 2 (2000) 21-41, Theorem 1:
                          upper: min_t  t + E[max(0, X - t)] / beta   (mean of the worst beta)
                          lower: -CVaR_beta(-X)
    smoothed_quantile     VaR_beta (P(X > q) = beta, upper) of the Gaussian-kernel-smoothed CDF
    smoothed_cvar         CVaR_beta of the same smoothed distribution: the RU function of X + hZ
                          at its optimal t = smoothed_quantile (smooth in x, for optimisation)
    exceedance_probability  P(X > threshold) with the indicator smoothed by Phi(./h)

The numpy helpers (`probability_interval`, `quantile_interval`, `mean_interval`,
`cvar_interval`) give confidence intervals of the same quantities from a verification sample.
"""

from __future__ import annotations

import functools
import math
from statistics import NormalDist
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr
from jaxtyping import Array, ArrayLike, Bool, Float

from ..roots import increasing_root

__all__ = [
    "TAILS",
    "Interval",
    "mean",
    "silverman_bandwidth",
    "cvar_objective",
    "cvar",
    "smoothed_quantile",
    "smoothed_cvar",
    "exceedance_probability",
    "exceedance_probability_exact",
    "probability_interval",
    "quantile_interval",
    "mean_interval",
    "cvar_interval",
]

TAILS = ("upper", "lower")


def _check(level: float, tail: str, closed: bool = False) -> float:
    if tail not in TAILS:
        raise ValueError(f"tail = {tail!r} is not one of {', '.join(TAILS)}")
    if isinstance(level, jax.core.Tracer):
        return level                    # a traced level (one compiled kernel for every level): unchecked
    level = float(level)
    if not (0.0 < level < 1.0 or (closed and level == 1.0)):
        raise ValueError(f"level = {level:g} is outside (0, 1{']' if closed else ')'} (a tail probability)")
    return level


def mean(values: Float[ArrayLike, " n"], weights: Float[ArrayLike, " n"] | None = None) -> Float[Array, ""]:
    """E[X] = sum(w x) / sum(w) (plain mean without weights); 0 where all weights are 0."""
    x = jnp.asarray(values)
    if weights is None:
        return jnp.mean(x)
    w = jnp.asarray(weights, x.dtype)
    total = jnp.sum(w)
    return jnp.sum(w * x) / jnp.where(total > 0, total, 1.0)


def silverman_bandwidth(values: Float[ArrayLike, " n"], valid: Bool[ArrayLike, " n"] | None = None) -> Float[Array, ""]:
    """Gaussian-kernel bandwidth h = max(1.06 s n^(-1/5), floor) (units of x).

    Silverman, Density Estimation for Statistics and Data Analysis (1986), Eq. (3.28); s is
    the standard deviation (ddof 0) of the (valid) samples, n their number. The floor
    1e-6 max|x| + sqrt(tiny) keeps h > 0 for constant samples (there it is what h, and its
    gradient, are made of); the square root is guarded so the gradient stays finite at s = 0.
    """
    x = jnp.asarray(values)
    w = jnp.ones(x.shape, x.dtype) if valid is None else jnp.asarray(valid).astype(x.dtype)
    x = jnp.where(w > 0, x, 0.0)
    n = jnp.maximum(jnp.sum(w), 1.0)
    centred = (x - jnp.sum(w * x) / n) * w
    var = jnp.sum(centred**2) / n
    std = jnp.where(var > 0, jnp.sqrt(jnp.where(var > 0, var, 1.0)), 0.0)
    floor = 1e-6 * jnp.max(jnp.abs(x)) + jnp.sqrt(jnp.finfo(x.dtype).tiny)
    return jnp.maximum(1.06 * std * n ** (-0.2), floor)


def cvar_objective(values: Float[ArrayLike, " n"], t: Float[ArrayLike, ""], level: float, tail: str = "upper",
                   smoothing: float | None = None) -> Float[Array, ""]:
    """The Rockafellar–Uryasev function of the auxiliary variable t (units of x).

        upper:  F(t) = t + mean(max(0, x - t)) / beta,  CVaR_beta = min_t F(t)
        lower:  G(t) = t - mean(max(0, t - x)) / beta,  CVaR_beta = max_t G(t)  (= -F_{-x}(-t))

    Optimise t jointly with the design, in the design's direction: minimise F for a
    minimised quantity (upper tail), maximise G for a maximised one (lower tail). The optimal
    t is VaR_beta. `smoothing` = h replaces max(0, u) by h softplus(u / h), a smooth upper
    bound exceeding it by at most h ln 2, so F rises (G falls) by at most h ln 2 / beta.
    """
    level = _check(level, tail, closed=True)
    x = jnp.asarray(values)
    t = jnp.asarray(t, x.dtype)
    excess = x - t if tail == "upper" else t - x
    plus = jnp.maximum(excess, 0.0) if smoothing is None else smoothing * jax.nn.softplus(excess / smoothing)
    sign = 1.0 if tail == "upper" else -1.0
    return t + sign * jnp.mean(plus) / level


def cvar(values: Float[ArrayLike, " n"], level: float, tail: str = "upper") -> Float[Array, ""]:
    """CVaR_beta, the RU function at its optimal t (units of x), from the sorted sample.

    Upper tail, x_(1) >= x_(2) >= ... sorted descending, k = floor(beta n):

        CVaR = (x_(1) + ... + x_(k) + (beta n - k) x_(k+1)) / (beta n)

    the mean of the worst fraction beta (the boundary sample weighted by its fraction);
    lower tail: -CVaR_beta(-x), the mean of the smallest fraction beta. beta = 1 gives the
    mean. Differentiable in x (a weighted sum of order statistics; the weights are fixed by
    n and beta).
    """
    level = _check(level, tail, closed=True)
    x = jnp.asarray(values)
    x = x if tail == "upper" else -x
    n = x.shape[0]
    scaled = level * n
    k = min(int(math.floor(scaled)), n - 1)
    ordered = -jnp.sort(-x)
    value = (jnp.sum(ordered[:k]) + (scaled - k) * ordered[k]) / scaled
    return value if tail == "upper" else -value


def smoothed_quantile(values: Float[ArrayLike, " n"], level: float, tail: str = "upper",
                      bandwidth: Float[ArrayLike, ""] | None = None) -> Float[Array, ""]:
    """VaR_beta of the Gaussian-kernel-smoothed empirical distribution (units of x).

    The root q of (upper tail: P(X > q) = beta; lower tail: P(X < q) = beta)

        upper:  mean(Phi((x_i - q) / h)) = beta        lower:  mean(Phi((q - x_i) / h)) = beta

    solved by `roots.increasing_root` (bracketed, safeguarded Newton inside
    `jax.lax.custom_root`), so the derivative is the implicit one, dq/dx_i =
    phi_i / sum(phi_j) (plus the bandwidth's share), never unrolled iterations.
    h defaults to `silverman_bandwidth` (which depends on x and is differentiated too).

    Bias: the smoothed CDF is F_h = F + (h^2/2) F'' + O(h^4), so in either tail the smoothed
    quantile is q_h = q - (h^2/2) f'(q) / f(q) + O(h^4): where the density falls off into
    the tail, q_h lies further into it than the true q (conservative). For a normal X,
    q_h = mu + z sqrt(sigma^2 + h^2) exactly in the population limit: a bias of
    z sigma (sqrt(1 + h^2/sigma^2) - 1) ~ z h^2 / (2 sigma), 0.026 z sigma at Silverman's h
    for n = 2048 (z = Phi^-1(1 - beta) upper, Phi^-1(beta) lower). As h -> 0 q_h tends to
    the empirical quantile ``np.quantile(x, 1 - beta, method="averaged_inverted_cdf")``
    (upper; beta lower) where beta n is not an integer; where it is, the residual is flat
    (0 to rounding) between the two order statistics around it and q_h is a point between them.
    """
    level = _check(level, tail)
    x = jnp.asarray(values)
    h = None if bandwidth is None else jnp.asarray(bandwidth, x.dtype)
    return _smoothed_quantile(x, h, level, tail)


@functools.partial(jax.jit, static_argnames=("tail",))
def _smoothed_quantile(x, h, level, tail):
    # Jitted so that eager calls reuse one compiled solve (the residual is a new closure per call).
    h = silverman_bandwidth(x) if h is None else h
    sign = 1.0 if tail == "upper" else -1.0

    def residual(q):                    # increasing in q: negative at `lower`, positive at `upper`
        tail_mass = jnp.mean(ndtr(sign * (x - q) / h))
        return sign * (level - tail_mass)

    fixed_x, fixed_h = jax.lax.stop_gradient(x), jax.lax.stop_gradient(h)
    lower = jnp.min(fixed_x) - 12.0 * fixed_h
    upper = jnp.max(fixed_x) + 12.0 * fixed_h
    p = 1.0 - level if tail == "upper" else level
    index = jnp.clip(jnp.floor(p * x.shape[0]).astype(jnp.int32), 0, x.shape[0] - 1)
    guess = jnp.sort(fixed_x)[index]
    root, _ = increasing_root(residual, lower, upper, guess, atol=1e-9 * fixed_h)
    return root


def smoothed_cvar(values: Float[ArrayLike, " n"], level: float, tail: str = "upper",
                  bandwidth: Float[ArrayLike, ""] | None = None,
                  quantile: Float[ArrayLike, ""] | None = None) -> Float[Array, ""]:
    """CVaR_beta of the Gaussian-kernel-smoothed distribution X + hZ (units of x).

    The Rockafellar–Uryasev function of the smoothed distribution (upper tail),

        F_h(t) = t + mean(E[(x_i + h Z - t)^+]) / beta = t + h mean(G((x_i - t) / h)) / beta,
        G(u) = u Phi(u) + phi(u),

    is convex in t with F_h'(t) = 1 - mean(Phi((x_i - t)/h)) / beta: its minimiser t* is the
    `smoothed_quantile` q_h, found exactly (a 1-D root) at every call. By Danskin's theorem the
    derivative of min_t F_h with respect to x (and h) is that of F_h at fixed t = t*, so t*
    carries no derivative (`stop_gradient`) and the auxiliary variable never reaches an
    optimiser: dCVaR_h/dx_i = Phi((x_i - t*)/h) / (beta n) (+ the bandwidth's share), a smooth
    version of the sorted formula's weights 1{x_i > VaR} / (beta n). Lower tail: -CVaR_h(-x).

    Bias: CVaR_h is the CVaR of X + hZ. For a normal X it is mu + sqrt(sigma^2 + h^2) phi(z)/beta
    (upper), so the distance from the mean grows by sqrt(1 + h^2/sigma^2) - 1 ~ h^2/(2 sigma^2),
    2.6 % at Silverman's h for n = 2048, the same relative bias as `smoothed_quantile`, on the
    conservative side. As h -> 0 it tends to `cvar`.

    `quantile`: the `smoothed_quantile` of the same values, level, tail and bandwidth when it is
    already known (it is then not solved again).
    """
    level = _check(level, tail)
    x = jnp.asarray(values)
    y = x if tail == "upper" else -x
    h = silverman_bandwidth(y) if bandwidth is None else jnp.asarray(bandwidth, x.dtype)
    if quantile is None:
        t = _smoothed_quantile(y, h, level, "upper")
    else:
        t = jnp.asarray(quantile, x.dtype) if tail == "upper" else -jnp.asarray(quantile, x.dtype)
    t = jax.lax.stop_gradient(t)
    u = (y - t) / h
    density = jnp.exp(-0.5 * u * u) / math.sqrt(2.0 * math.pi)
    value = t + h * jnp.mean(u * ndtr(u) + density) / level
    return value if tail == "upper" else -value


def exceedance_probability(values: Float[ArrayLike, " n"], threshold: Float[ArrayLike, ""],
                           bandwidth: Float[ArrayLike, ""] | None = None, upper: bool = True,
                           valid: Bool[ArrayLike, " n"] | None = None) -> Float[Array, ""]:
    """Smoothed P(X > threshold) (upper) or P(X < threshold), for a chance constraint P <= p (-).

        P_h = mean(Phi((x_i - threshold) / h))      (upper; Phi((threshold - x_i)/h) lower)

    = P(X + hZ > threshold), Z ~ N(0, 1): bias -(h^2/2) f'(threshold) + O(h^4) (upper;
    +(h^2/2) f' lower), positive (conservative) where the density falls off into the tail.
    A sample with valid = False counts as a violation (contribution 1, no gradient; its
    value may be NaN). h defaults to `silverman_bandwidth` of the valid samples.
    """
    x = jnp.asarray(values)
    ok = jnp.ones(x.shape, bool) if valid is None else jnp.asarray(valid, bool)
    h = None if bandwidth is None else jnp.asarray(bandwidth, x.dtype)
    return _exceedance(x, jnp.asarray(threshold, x.dtype), h, ok, bool(upper))


@functools.partial(jax.jit, static_argnames=("upper",))
def _exceedance(x, threshold, h, ok, upper):
    x = jnp.where(ok, x, threshold)
    h = silverman_bandwidth(x, ok) if h is None else h
    sign = 1.0 if upper else -1.0
    return jnp.mean(jnp.where(ok, ndtr(sign * (x - threshold) / h), 1.0))


def exceedance_probability_exact(values: Float[ArrayLike, " n"], threshold: Float[ArrayLike, ""],
                                 upper: bool = True, valid: Bool[ArrayLike, " n"] | None = None) -> Float[Array, ""]:
    """Fraction of samples with x > threshold (upper) or x < threshold; invalid samples count (-)."""
    x = jnp.asarray(values)
    ok = jnp.ones(x.shape, bool) if valid is None else jnp.asarray(valid, bool)
    hit = x > threshold if upper else x < threshold
    return jnp.mean((hit | ~ok).astype(x.dtype))


# --------------------------------------------------------------------- verification (numpy)


class Interval(NamedTuple):
    """A point estimate and its two-sided confidence interval (units of the quantity)."""

    estimate: float
    lower: float
    upper: float


def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence = {confidence:g} is outside (0, 1)")
    return NormalDist().inv_cdf(0.5 + 0.5 * confidence)


def probability_interval(count_true: int, n: int, confidence: float = 0.95) -> Interval:
    """Wilson score interval of a binomial probability (Wilson, JASA 22 (1927) 209):

        (p + z^2/(2n) -+ z sqrt(p (1 - p)/n + z^2/(4 n^2))) / (1 + z^2/n),  p = count_true / n.
    """
    if not (n >= 1 and 0 <= count_true <= n):
        raise ValueError(f"count_true = {count_true} of n = {n}: need n >= 1 and 0 <= count_true <= n")
    z = _z(confidence)
    p = count_true / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    lower = 0.0 if count_true == 0 else max(0.0, centre - half)
    upper = 1.0 if count_true == n else min(1.0, centre + half)
    return Interval(p, lower, upper)


def _binomial_cdf(n: int, p: float) -> np.ndarray:
    """P(B <= k), k = 0..n, B ~ Binomial(n, p), from the log-pmf recursion (0 < p < 1)."""
    k = np.arange(n)
    steps = np.log((n - k) / (k + 1.0)) + math.log(p) - math.log1p(-p)
    log_pmf = np.concatenate([[n * math.log1p(-p)], n * math.log1p(-p) + np.cumsum(steps)])
    pmf = np.exp(log_pmf - log_pmf.max())
    return np.cumsum(pmf) / pmf.sum()


def quantile_interval(values: ArrayLike, level: float, confidence: float = 0.95, tail: str = "upper") -> Interval:
    """Distribution-free interval of VaR_beta from order statistics (David & Nagaraja,
    Order Statistics (2003), Sec. 7.1). For the p-quantile (p = 1 - beta upper, beta lower)
    and x_(1) <= ... <= x_(n), B = #{x_i <= q} ~ Binomial(n, p): P(x_(l) <= q < x_(u)) =
    P(l <= B <= u - 1) >= confidence with l, u - 1 the alpha/2 and 1 - alpha/2 binomial
    quantiles. An end beyond the sample is -inf / inf. Estimate: the empirical quantile.
    """
    level = _check(level, tail)
    x = np.sort(np.asarray(values, np.float64).ravel())
    n = x.size
    p = 1.0 - level if tail == "upper" else level
    alpha = 1.0 - confidence
    _z(confidence)
    cdf = _binomial_cdf(n, p)
    low = int(np.searchsorted(cdf, 0.5 * alpha))                   # smallest l with F(l) >= alpha/2
    high = int(np.searchsorted(cdf, 1.0 - 0.5 * alpha)) + 1        # u = (smallest k with F(k) >= 1-alpha/2) + 1
    lo = x[low - 1] if low >= 1 else -math.inf
    hi = x[high - 1] if high <= n else math.inf
    estimate = float(np.quantile(x, p, method="averaged_inverted_cdf"))
    return Interval(estimate, float(lo), float(hi))


def mean_interval(values: ArrayLike, confidence: float = 0.95) -> Interval:
    """Normal-approximation interval of E[X]: mean -+ z s / sqrt(n) (s with ddof 1)."""
    x = np.asarray(values, np.float64).ravel()
    half = _z(confidence) * float(np.std(x, ddof=1)) / math.sqrt(x.size) if x.size > 1 else math.inf
    m = float(np.mean(x))
    return Interval(m, m - half, m + half)


def cvar_interval(values: ArrayLike, level: float, tail: str = "upper", confidence: float = 0.95) -> Interval:
    """Asymptotic-normal interval of CVaR_beta: cvar -+ z sqrt(Var(max(0, X - q)) / (beta^2 n)),
    q the empirical VaR_beta: the variance of the RU estimator at its optimal t, equal to
    (Var(X | tail) + (1 - beta)(CVaR - q)^2) / (beta n) (Manistre & Hancock, N. Am. Actuar.
    J. 9 (2005) 129-156). Lower tail: mirrored. Needs beta n >> 1 to hold.
    """
    level = _check(level, tail)
    x = np.asarray(values, np.float64).ravel()
    x = x if tail == "upper" else -x
    ordered = np.sort(x)[::-1]
    k = min(int(math.floor(level * x.size)), x.size - 1)
    estimate = float((ordered[:k].sum() + (level * x.size - k) * ordered[k]) / (level * x.size))
    q = float(np.quantile(x, 1.0 - level, method="averaged_inverted_cdf"))
    half = _z(confidence) * math.sqrt(float(np.var(np.maximum(x - q, 0.0))) / (level**2 * x.size))
    if tail == "lower":
        return Interval(-estimate, -estimate - half, -estimate + half)
    return Interval(estimate, estimate - half, estimate + half)
