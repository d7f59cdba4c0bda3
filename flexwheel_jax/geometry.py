"""Contact geometry of the flattened wheel (Eq. 1, 7, 9, 10, 13–15).

Angles are positive magnitudes measured from the downward vertical through the axle (rad).
A rim point at angle t stands r (1 - cos t) above the rim's lowest undeformed point, so a
soil surface at height h above that point meets the rim at acos((r - h)/r) = 2 asin(sqrt(h/2r)).
The half-angle form is used because it keeps full relative precision for small angles.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

__all__ = ["angle_from_height", "deformation_from_flat_angle", "flat_length", "hard_ground_load"]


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
    ratio = height / (2.0 * radius)
    below_axle = ratio <= 0.5
    ratio = jnp.clip(ratio, 0.0, 0.5)
    positive = ratio > 0
    root = jnp.where(positive, jnp.sqrt(jnp.where(positive, ratio, 1.0)), 0.0)
    return 2.0 * jnp.arcsin(root), below_axle


def deformation_from_flat_angle(flat_angle: ArrayLike, radius: ArrayLike) -> Array:
    """Deformation d = r (1 - cos theta_c) = 2 r sin^2(theta_c/2) (m), Eq. 10 inverted."""
    return 2.0 * radius * jnp.sin(0.5 * flat_angle) ** 2


def flat_length(flat_angle: ArrayLike, radius: ArrayLike) -> Array:
    """Length of the flattened section l_t = 2 sqrt(2 r d - d^2) = 2 r sin theta_c (m), Eq. 7."""
    return 2.0 * radius * jnp.sin(flat_angle)


def hard_ground_load(deformation: ArrayLike, k1: ArrayLike, k2: ArrayLike) -> Array:
    """Load carried by the flattened section, W1 = k1 d + k2 d^2 (N), Eq. 1 and 3."""
    return (k1 + k2 * deformation) * deformation
