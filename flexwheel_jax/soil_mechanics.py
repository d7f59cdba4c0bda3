"""Soil mechanics: Bekker pressure, Janosi shear, Terzaghi and passive-pressure factors.

Plain functions of arrays; angles in radians, stresses in Pa, lengths in m.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "bekker_modulus",
    "bekker_pressure",
    "janosi_shear",
    "shear_mobilisation",
    "terzaghi_factors",
    "passive_factor",
    "friction_terms",
    "safe_power",
    "positive_power",
    "vector_log",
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


def positive_power(base: ArrayLike, exponent: ArrayLike) -> Array:
    """base^exponent for base >= 0 without a select: exp(exponent * log(max(base, tiny))).

    For the node arrays of the contact integrals. Finite value and derivative everywhere
    (at base <= tiny, the smallest normal number of the dtype, the value is tiny^exponent,
    ~1e-150 or less in float64, and the derivative with respect to base is 0). Unlike the
    double-`where` of `safe_power` it keeps XLA's CPU loops vectorised (a select around
    `log`/`exp` makes them scalar), and it uses `vector_log` (docs/performance.md).
    """
    base = jnp.asarray(base)
    tiny = jnp.finfo(base.dtype).tiny if jnp.issubdtype(base.dtype, jnp.floating) else jnp.finfo(float).tiny
    return jnp.exp(exponent * vector_log(jnp.maximum(base, tiny)))


# Natural log for positive normal numbers from the exponent and mantissa bits: x = m 2^e with
# m in [sqrt(1/2), sqrt(2)), log x = e log 2 + 2 atanh(f), f = (m - 1)/(m + 1), |f| <= 0.1716,
# 2 atanh(f) = 2 f (1 + f^2/3 + f^4/5 + ...), truncated where the next term is below rounding.
_LOG_FORMATS = {
    # dtype: (int dtype, mantissa bits, exponent bias, series terms)
    "float64": (jnp.int64, 52, 1023, 12),
    "float32": (jnp.int32, 23, 127, 6),
}
_LN2_HI = 6.93147180369123816490e-01   # log 2 split so that e * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10


@jax.custom_jvp
def vector_log(x: ArrayLike) -> Array:
    """log(x) for positive normal floats (float32/float64), written with arithmetic and bit operations.

    Same accuracy as `jnp.log` (about 1 ulp), but XLA's CPU backend vectorises it, whereas
    its float64 `log` is a scalar library call (~7 ns per element against ~1.5 ns here; the
    power (r gap)^n at every quadrature node is the model's most frequent operation).
    Not for zero, negative, subnormal, infinite or NaN inputs (callers clamp to >= tiny).
    Other dtypes fall back to `jnp.log`. Derivative 1/x (custom JVP).
    """
    x = jnp.asarray(x)
    fmt = _LOG_FORMATS.get(jnp.dtype(x.dtype).name)
    if fmt is None:
        return jnp.log(x)
    int_dtype, mantissa_bits, bias, terms = fmt
    bits = jax.lax.bitcast_convert_type(x, int_dtype)
    one_bits = jnp.asarray(bias << mantissa_bits, int_dtype)
    mantissa_mask = jnp.asarray((1 << mantissa_bits) - 1, int_dtype)
    exponent = (bits >> mantissa_bits) - bias
    mantissa = jax.lax.bitcast_convert_type((bits & mantissa_mask) | one_bits, x.dtype)   # in [1, 2)
    big = (mantissa > math.sqrt(2.0)).astype(x.dtype)                                     # 0/1, no select
    mantissa = mantissa * (1.0 - 0.5 * big)
    e = exponent.astype(x.dtype) + big
    f = (mantissa - 1.0) / (mantissa + 1.0)
    f2 = f * f
    series = jnp.asarray(1.0 / (2 * terms + 1), x.dtype)
    for k in range(terms - 1, -1, -1):
        series = series * f2 + 1.0 / (2 * k + 1)
    return (2.0 * f * series + e * _LN2_LO) + e * _LN2_HI


@vector_log.defjvp
def _vector_log_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    return vector_log(x), dx / x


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

    Evaluated from sin phi and cos phi only (2 cos^2(pi/4 + phi/2) = 1 - sin phi,
    sin 4 phi = 4 sin phi cos phi (1 - 2 sin^2 phi)): three transcendental calls.

    Args:
        phi: friction angle (rad), in (0, pi/2).
    """
    sin_phi, cos_phi = jnp.sin(phi), jnp.cos(phi)
    return _terzaghi(phi, sin_phi, cos_phi)


def _terzaghi(phi, sin_phi, cos_phi):
    tan_phi = sin_phi / cos_phi
    cos2 = cos_phi * cos_phi
    n_q = jnp.exp((1.5 * jnp.pi - phi) * tan_phi) / (1.0 - sin_phi)
    n_c = (n_q - 1.0) / tan_phi
    sin_4phi = 4.0 * sin_phi * cos_phi * (1.0 - 2.0 * sin_phi * sin_phi)
    n_gamma = 2.0 * (n_q + 1.0) * tan_phi / (1.0 + 0.4 * sin_4phi)
    return dict(
        N_q=n_q,
        N_c=n_c,
        N_gamma=n_gamma,
        K_c=(n_c - tan_phi) * cos2,
        K_gamma=(2.0 * n_gamma / tan_phi + 1.0) * cos2,
    )


def passive_factor(phi: ArrayLike) -> Array:
    """Rankine passive coefficient N_phi = tan^2(pi/4 + phi/2) = (1 + sin phi)/(1 - sin phi) (-) (Eq. 33)."""
    return _passive(jnp.sin(phi))


def _passive(sin_phi):
    return (1.0 + sin_phi) / (1.0 - sin_phi)


def friction_terms(phi: ArrayLike) -> dict[str, Array]:
    """Every function of the friction angle the traction model needs, from one sin and one cos.

    Keys: tan_phi, sin_phi, cos_phi, N_phi (Eq. 33), tan_up = tan(pi/4 + phi/2),
    tan_down = tan(pi/4 - phi/2) (Eq. 27, 30), and the Terzaghi factors (Eq. 28–29).
    """
    sin_phi, cos_phi = jnp.sin(phi), jnp.cos(phi)
    terms = _terzaghi(phi, sin_phi, cos_phi)
    terms.update(
        tan_phi=sin_phi / cos_phi,
        sin_phi=sin_phi,
        cos_phi=cos_phi,
        N_phi=_passive(sin_phi),
        tan_up=(1.0 + sin_phi) / cos_phi,
        tan_down=cos_phi / (1.0 + sin_phi),
    )
    return terms
