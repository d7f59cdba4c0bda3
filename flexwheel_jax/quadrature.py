"""Fixed-order quadrature on [0, 1] with an exact treatment of an s^alpha endpoint factor.

The contact integrals have the form

    integral_0^1 [A(s) + s^alpha B(s)] ds

with A, B smooth (analytic) and alpha = n, the Bekker exponent: along an arc, with
s = (theta_edge - t) / (theta_edge - theta_c), cos t - cos theta_edge = s * (smooth, > 0),
so the normal stress is s^n times a smooth function.

Smooth parts use N-point Gauss–Legendre. The s^alpha part uses *product integration*
on the same nodes: B is replaced by its degree-(N-1) interpolant in shifted Legendre
polynomials P~_k(s) = P_k(2s - 1), whose moments against s^alpha are exact,

    m_0 = 1/(alpha+1),   m_k = m_{k-1} (alpha - k + 1)/(alpha + k + 1),

so the rule is exact for s^alpha * (any polynomial of degree < N) and its weights are
smooth functions of alpha (differentiable with respect to the soil exponent n).

Graded rules (`arc_rule`). An integrand that also has a boundary layer at s = 0 (the
Janosi factor 1 - exp(-j/K) with j ~ s on the front arc rises over s ~ K/(r theta)) is
integrated after the substitution s = v^p (p = `grading`, an integer so that smooth
functions of s stay smooth in v):

    integral_0^1 [A(s) + s^n B(s)] ds = integral_0^1 p v^(p-1) A(v^p) dv
                                        + integral_0^1 v^(p(n+1)-1) p B(v^p) dv,

i.e. Gauss–Legendre in v for the smooth part and product integration with the exponent
alpha = p(n+1) - 1 for the singular part, on the same nodes. p = 1 is the plain rule.
The singular weights are returned *reduced*: they multiply f(s_j)/s_j^n (the caller
folds 1/s_j^n into the power it computes anyway: (r gap_j / s_j)^n), so no per-node
power of s_j is evaluated at run time.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

__all__ = ["DEFAULT_NODES", "ArcRule", "arc_rule", "gauss_legendre", "node_sum", "segment_nodes", "singular_weights"]


def node_sum(values: Float[ArrayLike, "... nodes"]) -> Float[Array, "..."]:
    """Sum over the trailing (quadrature node) axis, as a product with a vector of ones.

    The same as `jnp.sum(values, axis=-1)` up to the order of the additions. Written as a
    `dot` on purpose: for a `reduce` over a short trailing axis, XLA's CPU backend builds a
    YNNPACK fusion that made a flat, vmapped evaluation of the contact about 2.5x slower
    (equilibrium sinkage: 7.6 -> 2.9 us per point, lyasko 1.27 -> 0.83 us; column-by-column
    additions and a pairwise tree were measured too: docs/performance.md).
    """
    values = jnp.asarray(values)
    return values @ jnp.ones(values.shape[-1], values.dtype)


#: Default number of nodes on the front arc; the rear and static arcs use `segment_nodes`
#: (chosen by measurement: see docs/performance.md, "Accuracy against node counts").
DEFAULT_NODES = 24


@functools.lru_cache(maxsize=None)
def _rule(nodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(nodes)
    s = 0.5 * (x + 1.0)
    w = 0.5 * w
    # legendre[j, k] = P_k(x_j)
    legendre = np.polynomial.legendre.legvander(x, nodes - 1)
    k = np.arange(nodes)
    # Interpolation-to-moment matrix: weight_j(alpha) = sum_k M[j, k] m_k(alpha) / s_j^alpha
    matrix = w[:, None] * (2 * k[None, :] + 1) * legendre
    return s, w, matrix, np.log(s)


def gauss_legendre(nodes: int, dtype) -> tuple[Float[Array, " N"], Float[Array, " N"]]:
    """Gauss–Legendre nodes s_j and weights w_j on [0, 1] (weights sum to 1)."""
    s, w, _, _ = _rule(nodes)
    return jnp.asarray(s, dtype), jnp.asarray(w, dtype)


def singular_weights(alpha: ArrayLike, nodes: int, dtype) -> Float[Array, " N"]:
    """Weights V_j(alpha) with  sum_j V_j f(s_j) ~= integral_0^1 f(s) ds  for f = s^alpha * smooth.

    They are applied to the *full* integrand values f(s_j) (s^alpha included), which is what
    the contact module computes; internally V_j = (M m(alpha))_j / s_j^alpha.

    Args:
        alpha: the endpoint exponent (> -1), here the Bekker exponent n. Scalar, traceable.
        nodes: number of nodes N (static).
        dtype: floating dtype of the result.
    """
    _, _, matrix, log_s = _rule(nodes)
    alpha = jnp.asarray(alpha, dtype)
    weights = jnp.asarray(matrix, dtype) @ _moments(alpha, nodes, dtype)
    return weights * jnp.exp(-alpha * jnp.asarray(log_s, dtype))


def segment_nodes(nodes: int) -> tuple[int, int, int]:
    """Node counts (front arc, rear arc, static arc) for the public `nodes` setting.

    `nodes` is the count on the front arc AB, the hardest integrand (shear boundary layer);
    the rear arc CD and the static arc carry no such layer (the rear starts at the already
    mobilised j_C, the static arc has no shear) and use nodes // 3, at least 6
    (the default 24 gives 24 + 8 contact nodes and 8 static nodes).
    Chosen by measurement (docs/performance.md).
    """
    nodes = int(nodes)
    if nodes < 2:
        raise ValueError(f"nodes = {nodes} must be >= 2")
    other = max(6, nodes // 3)
    return nodes, other, other


#: Grading exponent p (s = v^p) of the front arc; 1 elsewhere (docs/performance.md).
FRONT_GRADING = 2


class ArcRule(NamedTuple):
    """A fixed-order rule on [0, 1] for integrands A(s) + s^n B(s) (see the module docstring).

    Attributes:
        s: nodes s_j in (0, 1), shape (N,).
        inv_s: 1 / s_j.
        smooth: weights for smooth integrands: sum_j smooth_j A(s_j) ~ integral_0^1 A.
        singular: reduced weights (..., N): sum_j singular_j f(s_j)/s_j^n ~ integral_0^1 f
            for f = s^n * smooth.
    """

    s: Array
    inv_s: Array
    smooth: Array
    singular: Array


@functools.lru_cache(maxsize=None)
def _graded(nodes: int, grading: int):
    v, w, matrix, _ = _rule(nodes)
    s = v**grading
    jacobian = grading * v ** (grading - 1)
    return s, 1.0 / s, w * jacobian, grading * matrix


def _moments(alpha, nodes: int, dtype):
    """Moments m_k = integral_0^1 s^alpha P~_k(s) ds, k < nodes: m_k = m_{k-1} (alpha - k + 1)/(alpha + k + 1).

    One cumulative product over the node axis (a few XLA kernels, whatever `nodes` is).
    """
    alpha = jnp.asarray(alpha, dtype)[..., None]
    k = jnp.arange(1, nodes, dtype=dtype)
    ratios = (alpha - k + 1.0) / (alpha + k + 1.0)
    ones = jnp.ones(ratios.shape[:-1] + (1,), dtype)
    return jnp.concatenate([ones, jnp.cumprod(ratios, axis=-1)], axis=-1) / (alpha + 1.0)


def arc_rule(n: ArrayLike, nodes: int, grading: int, dtype) -> ArcRule:
    """The graded product-integration rule for exponent n (traceable in n, any batch shape).

    Args:
        n: the endpoint exponent (the Bekker n > 0); scalar or batched array.
        nodes: N (static). grading: p (static integer >= 1).
        dtype: floating dtype.
    """
    s, inv_s, smooth, matrix = _graded(nodes, grading)
    n = jnp.asarray(n, dtype)
    alpha = grading * (n + 1.0) - 1.0
    singular = _moments(alpha, nodes, dtype) @ jnp.asarray(matrix.T, dtype)
    return ArcRule(jnp.asarray(s, dtype), jnp.asarray(inv_s, dtype), jnp.asarray(smooth, dtype), singular)
