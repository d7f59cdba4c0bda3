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
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

__all__ = ["DEFAULT_NODES", "gauss_legendre", "singular_weights"]

#: Default number of nodes per contact arc (chosen by measurement: see docs/model.md).
DEFAULT_NODES = 32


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
    k = jnp.arange(1, nodes, dtype=dtype)
    ratios = (alpha - k + 1.0) / (alpha + k + 1.0)
    moments = jnp.concatenate([jnp.ones((1,), dtype), jnp.cumprod(ratios)]) / (alpha + 1.0)
    weights = jnp.asarray(matrix, dtype) @ moments
    return weights * jnp.exp(-alpha * jnp.asarray(log_s, dtype))
