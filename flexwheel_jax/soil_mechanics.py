"""Soil mechanics: Bekker pressure, Janosi shear, Terzaghi and passive-pressure factors.

Plain functions of arrays; angles in radians, stresses in Pa, lengths in m.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "bekker_modulus",
    "bekker_pressure",
    "janosi_shear",
    "shear_mobilisation",
    "terzaghi_factors",
    "passive_factor",
    "safe_power",
]

_QUARTER_PI = 0.25 * jnp.pi


def safe_power(base: ArrayLike, exponent: ArrayLike) -> Array:
    """base^exponent for base >= 0, with a finite value and derivative at base = 0.

    Double-`where`: the power is taken of a guarded base so that neither the value nor
    the gradient is NaN at 0 (0^p = 0 for p > 0).
    """
    positive = base > 0
    guarded = jnp.where(positive, base, 1.0)
    return jnp.where(positive, jnp.exp(exponent * jnp.log(guarded)), 0.0)


def bekker_modulus(kc: ArrayLike, kphi: ArrayLike, width: ArrayLike) -> Array:
    """k = k_c/b + k_phi (N/m^(n+2)), the Bekker modulus of a plate of smaller side b (Eq. 4, 8)."""
    return kc / width + kphi


def bekker_pressure(modulus: ArrayLike, depth: ArrayLike, n: ArrayLike) -> Array:
    """Bekker pressure p = k z^n (Pa) at depth z (m) (Eq. 8, 16–18)."""
    return modulus * safe_power(depth, n)


def shear_mobilisation(displacement: ArrayLike, K: ArrayLike) -> Array:
    """Janosi mobilisation factor 1 - exp(-j/K) (-) for shear displacement j (m) (Eq. 22–24)."""
    return -jnp.expm1(-displacement / K)


def janosi_shear(normal_stress: ArrayLike, displacement: ArrayLike, c: ArrayLike, phi: ArrayLike, K: ArrayLike) -> Array:
    """Janosi shear stress tau = (c + sigma tan phi)(1 - exp(-j/K)) (Pa) (Eq. 22–24)."""
    return (c + normal_stress * jnp.tan(phi)) * shear_mobilisation(displacement, K)


def terzaghi_factors(phi: ArrayLike) -> dict[str, Float[Array, "..."]]:
    """Terzaghi bearing-capacity factors and the bulldozing moduli (Eq. 28–29).

    N_q = exp((3pi/2 - phi) tan phi) / (2 cos^2(pi/4 + phi/2)),
    N_c = (N_q - 1) cot phi,
    N_gamma = 2 (N_q + 1) tan phi / (1 + 0.4 sin 4 phi),
    K_c = (N_c - tan phi) cos^2 phi,  K_gamma = (2 N_gamma / tan phi + 1) cos^2 phi.

    Args:
        phi: friction angle (rad), in (0, pi/2).
    """
    tan_phi = jnp.tan(phi)
    cos2 = jnp.cos(phi) ** 2
    n_q = jnp.exp((1.5 * jnp.pi - phi) * tan_phi) / (2.0 * jnp.cos(_QUARTER_PI + 0.5 * phi) ** 2)
    n_c = (n_q - 1.0) / tan_phi
    n_gamma = 2.0 * (n_q + 1.0) * tan_phi / (1.0 + 0.4 * jnp.sin(4.0 * phi))
    return dict(
        N_q=n_q,
        N_c=n_c,
        N_gamma=n_gamma,
        K_c=(n_c - tan_phi) * cos2,
        K_gamma=(2.0 * n_gamma / tan_phi + 1.0) * cos2,
    )


def passive_factor(phi: ArrayLike) -> Array:
    """Rankine passive coefficient N_phi = tan^2(pi/4 + phi/2) (-) (Eq. 33)."""
    return jnp.tan(_QUARTER_PI + 0.5 * phi) ** 2
