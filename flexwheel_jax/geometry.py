"""Contact geometry of the flattened wheel (Eq. 1, 7, 9, 10, 13–15).

Angles are positive magnitudes measured from the downward vertical through the axle (rad).
A rim point at angle t stands r (1 - cos t) above the rim's lowest undeformed point, so a
soil surface at height h above that point meets the rim at acos((r - h)/r) = 2 asin(sqrt(h/2r)).
The half-angle form is used because it keeps full relative precision for small angles.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

__all__ = ["EdgeAngle", "angle_from_height", "edge_from_angle", "edge_from_height", "hard_ground_load", "sin_small"]

# Taylor coefficients of sin x = x (1 + x^2 (c_1 + x^2 (c_2 + ...))), c_k = (-1)^k / (2k+1)!,
# through x^17: for |x| <= pi/4 the first omitted term is < 1e-19 (below float64 rounding).
_SIN_COEFFICIENTS = tuple((-1.0) ** k / float(math.factorial(2 * k + 1)) for k in range(8, 0, -1))


@jax.custom_jvp
def sin_small(x: ArrayLike) -> Array:
    """sin x for |x| <= pi/4 (half angles of contact arcs), as a polynomial (full float64 precision).

    Cheaper than the general `sin` (no range reduction). The contact arcs only need sin of
    half angles u/2 with u in [0, pi/2] (every angle of the model is in [0, pi/2]).
    Derivative cos x = sqrt(1 - sin^2 x) (custom JVP: one square root instead of the
    derivative of the polynomial, which matters in the gradients of the node loops).
    """
    x = jnp.asarray(x)
    x2 = x * x
    p = _SIN_COEFFICIENTS[0]
    for c in _SIN_COEFFICIENTS[1:]:
        p = p * x2 + c
    return x + x * x2 * p


@sin_small.defjvp
def _sin_small_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s = sin_small(x)
    return s, jnp.sqrt(1.0 - s * s) * dx



def angle_from_height(height: ArrayLike, radius: ArrayLike) -> tuple[Array, Array]:
    """Angle theta with r (1 - cos theta) = height, clamped to [0, pi/2].

    theta = acos((r - h)/r) = 2 asin(sqrt(h / (2 r)))   (Eq. 9, 10 and their dynamic forms).

    Args:
        height: h (m), e.g. deformation d for theta_c, d + z for the entry angle.
        radius: wheel radius r (m).

    Returns:
        (theta (rad), below_axle) where below_axle is False when h > r, i.e. the soil
        surface would stand above the axle (theta is then clamped to pi/2).
    """
    edge = edge_from_height(height, radius)
    return edge.angle, edge.below_axle


def edge_from_angle(angle: ArrayLike) -> tuple[Array, Array, Array]:
    """(cos theta, sin theta, sin(theta/2)) of an angle in [0, pi/2], from its half angle.

    sin(theta/2) is the polynomial `sin_small`; cos theta = 1 - 2 sin^2(theta/2) and
    sin theta = 2 sin(theta/2) cos(theta/2) keep full relative precision at small angles
    (r (1 - cos theta) = 2 r sin^2(theta/2) is the sinkage of a rim at entry angle theta).
    """
    half_sin = sin_small(0.5 * angle)
    half_cos = jnp.sqrt(1.0 - half_sin * half_sin)
    return 1.0 - 2.0 * half_sin * half_sin, 2.0 * half_sin * half_cos, half_sin


def hard_ground_load(deformation: ArrayLike, k1: ArrayLike, k2: ArrayLike) -> Array:
    """Load carried by the flattened section, W1 = k1 d + k2 d^2 (N), Eq. 1 and 3."""
    return (k1 + k2 * deformation) * deformation


class EdgeAngle(NamedTuple):
    """An arc end angle theta with its sine and cosine (computed without trigonometric calls).

    Attributes:
        angle: theta (rad), clamped to [0, pi/2].
        cos, sin: cos theta, sin theta.
        below_axle: False when the height exceeds the radius (theta clamped to pi/2).
    """

    angle: Array
    cos: Array
    sin: Array
    below_axle: Array


def edge_from_height(height: ArrayLike, radius: ArrayLike) -> EdgeAngle:
    """`angle_from_height` plus cos and sin of the angle, from q = sin(theta/2) = sqrt(h/2r).

    cos theta = 1 - 2 q^2 and sin theta = 2 q sqrt(1 - q^2) are exact identities, so only
    one inverse trigonometric call (the angle itself) is evaluated.
    """
    ratio = height / (2.0 * radius)
    below_axle = ratio <= 0.5
    ratio = jnp.clip(ratio, 0.0, 0.5)
    q = _sqrt_nonnegative(ratio)
    return EdgeAngle(angle=2.0 * jnp.arcsin(q), cos=1.0 - 2.0 * ratio,
                     sin=2.0 * q * jnp.sqrt(1.0 - ratio), below_axle=below_axle)


@jax.custom_jvp
def _sqrt_nonnegative(x):
    """sqrt(x) for x >= 0 with derivative 0 (not inf) at x = 0, and no select in the value.

    (A select in a per-point value is fused by XLA into every node loop that uses it and
    stops those loops from being vectorised.)
    """
    return jnp.sqrt(x)


@_sqrt_nonnegative.defjvp
def _sqrt_nonnegative_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    y = jnp.sqrt(x)
    positive = x > 0
    return y, jnp.where(positive, 0.5 / jnp.where(positive, y, 1.0), 0.0) * dx
