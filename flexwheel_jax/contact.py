"""Stresses and shear displacement along the contact AB | BC | CD, and their integrals (Eq. 13–24).

Each arc (front AB on [theta_c, theta_1], rear CD on [theta_c, theta_2]) is mapped to
s in [0, 1] by t = theta_edge - (theta_edge - theta_c) s, so the Bekker stress

    sigma(t) = k (r (cos t - cos theta_edge))^n                       (Eq. 16, 18)

is s^n times a smooth function; `quadrature.singular_weights` integrates it exactly for
polynomial smooth parts. The gap cos t - cos theta_edge = 2 sin(u/2) sin(theta_edge - u/2),
u = theta_edge - t, is evaluated in product form (no cancellation near the edge).

The flat section BC has a uniform stress and a shear displacement linear in x, so its
shear integral is taken in closed form.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .quadrature import gauss_legendre, singular_weights
from .soil_mechanics import safe_power, shear_mobilisation

__all__ = ["ArcIntegrals", "ArcNodes", "arc_nodes", "arc_normal_cos", "front_arc", "rear_arc", "flat_shear_integral"]


class ArcNodes(NamedTuple):
    """Quadrature nodes along one arc (arrays with a trailing node axis).

    Attributes:
        length: arc angle theta_edge - theta_c (rad).
        u: theta_edge - t at the nodes (rad).
        cos_t, sin_t: cos and sin of the node angles t.
        gap: cos t - cos theta_edge (-), >= 0.
        weights: Gauss–Legendre weights on [0, 1] for smooth integrands.
        singular: product-integration weights for integrands with an s^n factor.
    """

    length: Array
    u: Array
    cos_t: Array
    sin_t: Array
    gap: Array
    weights: Array
    singular: Array


class ArcIntegrals(NamedTuple):
    """Angle integrals of the stresses along one arc (Pa·rad), and the shear displacement at theta_c.

    Attributes:
        normal_sin: integral sigma sin t dt     (compaction, Eq. 26)
        normal_cos: integral sigma cos t dt     (vertical force, Eq. 11, 25)
        shear_cos: integral tau cos t dt        (thrust, Eq. 31)
        shear: integral tau dt                  (torque, Eq. 36)
        shear_sin: integral tau sin t dt        (vertical force, Eq. 25)
        displacement_at_flat: shear displacement j at t = theta_c (m)
    """

    normal_sin: Array
    normal_cos: Array
    shear_cos: Array
    shear: Array
    shear_sin: Array
    displacement_at_flat: Array


def arc_nodes(edge_angle: ArrayLike, flat_angle: ArrayLike, n: ArrayLike, nodes: int) -> ArcNodes:
    """Nodes on the arc [theta_c, theta_edge] (theta_edge = entry or exit angle, rad)."""
    dtype = jnp.result_type(edge_angle, flat_angle)
    s, w = gauss_legendre(nodes, dtype)
    edge = jnp.asarray(edge_angle)[..., None]
    length = jnp.maximum(edge_angle - flat_angle, 0.0)
    u = length[..., None] * s
    half_sin, half_cos = jnp.sin(0.5 * u), jnp.cos(0.5 * u)
    sin_u = 2.0 * half_sin * half_cos
    cos_u = 1.0 - 2.0 * half_sin**2
    cos_e, sin_e = jnp.cos(edge), jnp.sin(edge)
    cos_t = cos_e * cos_u + sin_e * sin_u
    sin_t = sin_e * cos_u - cos_e * sin_u
    gap = 2.0 * half_sin * (sin_e * half_cos - cos_e * half_sin)
    return ArcNodes(length, u, cos_t, sin_t, jnp.maximum(gap, 0.0), w, singular_weights(n, nodes, dtype))


def _stress(arc: ArcNodes, modulus, radius, n):
    """Bekker normal stress sigma = k (r gap)^n at the nodes (Pa), Eq. 16/18."""
    return modulus[..., None] * safe_power(radius[..., None] * arc.gap, n[..., None])


def arc_normal_cos(arc: ArcNodes, modulus, radius, n) -> Array:
    """integral_{theta_c}^{theta_edge} sigma cos t dt (Pa·rad): the arc support of Eq. 11 / B* r."""
    sigma = _stress(arc, modulus, radius, n)
    return arc.length * jnp.sum(arc.singular * sigma * arc.cos_t, axis=-1)


def _integrate(arc: ArcNodes, sigma, mobilisation, c, tan_phi, displacement_at_flat) -> ArcIntegrals:
    """Assemble the five arc integrals from stresses and shear mobilisation at the nodes.

    tau = c E + tan(phi) sigma E; the c E part is smooth (Gauss–Legendre), the sigma parts
    carry the s^n factor (product integration).
    """

    def smooth(f):
        return arc.length * jnp.sum(arc.weights * f, axis=-1)

    def singular(f):
        return arc.length * jnp.sum(arc.singular * f, axis=-1)

    c = c[..., None]
    tan_phi = tan_phi[..., None]
    frictional = sigma * mobilisation
    return ArcIntegrals(
        normal_sin=singular(sigma * arc.sin_t),
        normal_cos=singular(sigma * arc.cos_t),
        shear_cos=smooth(c * mobilisation * arc.cos_t) + singular(tan_phi * frictional * arc.cos_t),
        shear=smooth(c * mobilisation) + singular(tan_phi * frictional),
        shear_sin=smooth(c * mobilisation * arc.sin_t) + singular(tan_phi * frictional * arc.sin_t),
        displacement_at_flat=displacement_at_flat,
    )


def front_arc(entry_angle, flat_angle, slip, radius, modulus, n, c, phi, K, nodes: int) -> ArcIntegrals:
    """Integrals over the front arc AB, theta in [theta_c, theta_1].

    Shear displacement (Eq. 19): j = r[(theta_1 - t) - (1 - i)(sin theta_1 - sin t)],
    with sin theta_1 - sin t = 2 cos(theta_1 - u/2) sin(u/2).

    Args:
        entry_angle: theta_1 (rad). flat_angle: theta_c (rad). slip: i (-).
        radius: r (m). modulus: Bekker k = kc/B* + kphi (N/m^(n+2)).
        n, c (Pa), phi (rad), K (m): soil parameters.
        nodes: quadrature nodes on the arc (static).
    """
    arc = arc_nodes(entry_angle, flat_angle, n, nodes)
    edge = entry_angle[..., None]
    half_u = 0.5 * arc.u
    sin_difference = 2.0 * jnp.cos(edge - half_u) * jnp.sin(half_u)
    advance = (1.0 - slip)[..., None]
    displacement = radius[..., None] * (arc.u - advance * sin_difference)
    sin_difference_flat = 2.0 * jnp.cos(0.5 * (entry_angle + flat_angle)) * jnp.sin(0.5 * arc.length)
    displacement_at_flat = radius * (arc.length - (1.0 - slip) * sin_difference_flat)
    sigma = _stress(arc, modulus, radius, n)
    mobilisation = shear_mobilisation(displacement, K[..., None])
    return _integrate(arc, sigma, mobilisation, c, jnp.tan(phi), displacement_at_flat)


def rear_arc(exit_angle, flat_angle, slip, radius, modulus, n, c, phi, K, displacement_at_rear_flat, nodes: int) -> ArcIntegrals:
    """Integrals over the rear arc CD, theta in [theta_c, theta_2] (magnitudes behind the axle).

    Shear displacement: j = j_C + r[(t - theta_c) - (1 - i)(sin t - sin theta_c)],
    with j_C the displacement at the rear end C of the flat section.
    """
    arc = arc_nodes(exit_angle, flat_angle, n, nodes)
    from_flat = arc.length[..., None] - arc.u
    advance = (1.0 - slip)[..., None]
    displacement = displacement_at_rear_flat[..., None] + radius[..., None] * (
        from_flat - advance * (arc.sin_t - jnp.sin(flat_angle)[..., None])
    )
    sigma = _stress(arc, modulus, radius, n)
    mobilisation = shear_mobilisation(displacement, K[..., None])
    return _integrate(arc, sigma, mobilisation, c, jnp.tan(phi), displacement_at_rear_flat)


def flat_shear_integral(flat_stress, displacement_at_front, slip, length, c, phi, K) -> Array:
    """integral_0^{l_t} tau_BC dx (N/m) in closed form (Eq. 21, 23).

    With j = j_B + i x:  (c + sigma tan phi) [l - K e^{-j_B/K} (1 - e^{-i l/K}) / i],
    written as l [1 - e^{-j_B/K} (1 - e^{-a})/a], a = i l / K, with a series for small a.

    Args:
        flat_stress: sigma_BC (Pa). displacement_at_front: j_B (m). slip: i. length: l_t (m).
    """
    a = slip * length / K
    small = a < 1e-3
    a_safe = jnp.where(small, 1.0, a)
    relative_mean = jnp.where(small, 1.0 - a / 2.0 + a * a / 6.0, -jnp.expm1(-a_safe) / a_safe)
    mean_mobilisation = 1.0 - jnp.exp(-displacement_at_front / K) * relative_mean
    return (c + flat_stress * jnp.tan(phi)) * length * mean_mobilisation
