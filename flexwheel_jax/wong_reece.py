"""The classical driven rigid wheel of Wong and Reece (1967): stresses, integrals, vertical balance.

Wong, J.Y. and Reece, A.R. (1967), "Prediction of rigid wheel performance based on the
analysis of soil-wheel stresses, Part I", J. Terramechanics 4(1):81-98; Wong, *Theory of
Ground Vehicles*, ch. 4. SI units; angles from the downward vertical, r = D/2, b = lam B
(the library's equivalent width; validation uses lam = 1), k = k_c/b + k_phi:

    theta_2 = 0,   theta_m = (a0 + a1 i) theta_1                                   (angle of max. stress)
    front, theta_m <= t <= theta_1:  sigma = k r^n (cos t - cos theta_1)^n
    rear,  0 <= t < theta_m:         sigma = k r^n (cos(theta_1 - t (theta_1 - theta_m)/theta_m) - cos theta_1)^n
    j(t) = r_s [(theta_1 - t) - (1 - i)(sin theta_1 - sin t)],   tau = (c + sigma tan phi)(1 - e^(-j/K))
    W   = b r int_0^theta_1 sigma cos t dt + b r_s int_0^theta_1 tau sin t dt      (solved for theta_1)
    H   = b r_s int tau cos t dt,   R_c = b r int sigma sin t dt,   T = b r_s^2 int tau dt,
    DP  = H - R_c,   z = r (1 - cos theta_1).

r_s = r, or r + lug_effect * lug_height with `Model(tread="lugs")`: the soil between the
grousers moves with the wheel, so it is sheared on the cylinder through the grouser tips
(docs/model.md, "Lugs"). The source's bulldozing (Eq. 27) and tread (Eq. 32) terms, when a
`Model` switches them on, are added by `traction.traction_from_static` with z' = z_e = z and
q = k z^n.

Quadrature. Both regions map to s in [0, 1] with the same normal stress: in front
t = theta_1 - L s (L = theta_1 - theta_m), behind t = theta_m s, and in both
sigma(s) = k r^n (cos(theta_1 - L s) - cos theta_1)^n, which vanishes like s^n (at the entry
angle in front, at the exit angle theta_2 = 0 behind). So one set of nodes, with the graded
product-integration rule of the source's front arc (`quadrature.arc_rule`, s = v^2), serves
both regions and the power is evaluated once per node for both. Shear displacement and
the Janosi factor are evaluated at each region's own angles.

Vertical balance. theta_1 is the root of log(F_z(theta_1)/W) in log theta_1 on
(e^-20 pi/2, pi/2], started from the rigid rim's static entry angle scaled to a front-only
contact: bracketed Newton (`roots.increasing_root`) on the residual of a coarse rule (half the
nodes), then one Newton step of the full rule's residual (`roots.refined_root`); the derivative is the
implicit one of the full residual's root (`jax.lax.custom_root`). No root on (0, pi/2]
means the soil cannot carry the load below the axle: NO_DYNAMIC_EQUILIBRIUM; a final
balance off by more than 1e-10 of the load (64 machine epsilons in float32) is NOT_CONVERGED.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from . import status as st
from .contact import _log_near_one, _points
from .geometry import EdgeAngle, edge_from_angle
from .params import Soil, Wheel
from .quadrature import DEFAULT_NODES, FRONT_GRADING, arc_rule, node_sum
from .roots import exact_derivatives, refined_root_values
from .static import StaticState, rigid_balance
from .soil_mechanics import positive_power, safe_power
from .traction import ContactForces, equilibrium_flags, neighbour_start

__all__ = ["wong_reece_static", "wong_reece_contact", "wong_reece_sums", "wong_reece_nodes", "shear_radius", "start_angle"]

_LOG_BRACKET = 20.0
_HALF_PI = 0.5 * math.pi


def wong_reece_static(wheel: Wheel, soil: Soil, load, model, nodes: int = DEFAULT_NODES) -> StaticState:
    """The per-geometry part: the rigid rim's static balance (`static.rigid_balance`).

    Wong–Reece has no slip-independent balance of its own; the rigid rim's static entry
    angle only seeds the root search (`start_angle`), and its modulus k is reused.
    """
    return rigid_balance(wheel, soil, load, model, nodes)


def shear_radius(wheel: Wheel, model) -> Array:
    """r_s (m): the radius of the shear surface, r + lug_effect h for `tread="lugs"`, else r."""
    if model.tread == "lugs":
        return wheel.radius + model.lug_effect * wheel.lug_height
    return wheel.radius


def start_angle(static_angle, ratio, n):
    """Starting theta_1 (rad) from the rigid rim's static entry angle theta_s (both arcs loaded).

    Small angles, shear lift neglected: the symmetric contact carries 2 * 2^-n theta_s^(2n+1) B,
    the Wong–Reece contact 2^-n theta_1^(2n+1) J_a / (1 - a), with B = int_0^1 (1 - u^2)^n du and
    J_a = int_a^1 (1 - u^2)^n du taken at n = 1 (B = 2/3, J_a = (1 - a) - (1 - a^3)/3).
    Only a start: the root is found by `increasing_root`.
    """
    a = ratio
    j_a = (1.0 - a) - (1.0 - a * a * a) / 3.0
    factor = 2.0 * (2.0 / 3.0) * (1.0 - a) / j_a
    return static_angle * jnp.exp(jnp.log(factor) / (2.0 * n + 1.0))


def wong_reece_sums(theta1, slip, radius, shear_r, modulus, n, c, tan_phi, K, ratio, rule) -> dict[str, Array]:
    """The stress integrals over the contact for an entry angle theta_1 (rad), Pa·rad.

    Keys: normal_cos = int sigma cos t, normal_sin = int sigma sin t, shear = int tau,
    shear_cos = int tau cos t, shear_sin = int tau sin t, each over [0, theta_1] (front and
    rear region), with the equations of the module docstring. Scalars per point; `rule` is
    the graded `quadrature.ArcRule` shared by both regions (trailing node axis).

    Args:
        theta1: entry angle (rad). slip: i (-). radius: r (m). shear_r: r_s (m).
        modulus: k (N/m^(n+2)). n, c (Pa), tan_phi, K (m): soil. ratio: a = a0 + a1 i (-).
        rule: `quadrature.arc_rule(n, nodes, FRONT_GRADING, dtype)`.
    """
    dtype = jnp.result_type(theta1)
    floor = float(np.sqrt(np.finfo(dtype).tiny))
    edge_cos, edge_sin, _ = edge_from_angle(theta1)
    max_angle = ratio * theta1                                    # theta_m
    front_length = theta1 - max_angle                             # L
    col = lambda x: jnp.asarray(x)[..., None]
    front = _points(col(edge_cos), col(edge_sin), col(front_length), rule)
    # sigma_j / s_j^n = k (r gap_j / s_j)^n = k g_e^n y_j^n with g_e = r L sin theta_1 and
    # y_j in [0.45, 1] (as on the source's arcs, `contact.contact_sums`): one exp per node.
    edge_value = jnp.maximum(radius * front_length * edge_sin, floor)
    y = radius[..., None] * front.reduced_gap / edge_value[..., None]
    reduced_sigma = (modulus * positive_power(edge_value, n))[..., None] * jnp.exp(n[..., None] * _log_near_one(y))
    # Rear region: t = theta_m s.
    rear_angle = col(max_angle) * rule.s
    rear_cos, rear_sin, _ = edge_from_angle(rear_angle)
    # Shear displacement: front with sin theta_1 - sin t = 2 sin(u/2) cos(theta_1 - u/2) (no cancellation).
    advance = col(1.0 - slip)
    front_drop = 2.0 * front.half_sin * (col(edge_cos) * front.half_cos + col(edge_sin) * front.half_sin)
    front_j = col(shear_r) * (front.u - advance * front_drop)
    rear_j = col(shear_r) * ((col(theta1) - rear_angle) - advance * (col(edge_sin) - rear_sin))
    inverse_k = col(1.0 / K)
    front_mob = 1.0 - jnp.exp(-front_j * inverse_k)
    rear_mob = 1.0 - jnp.exp(-rear_j * inverse_k)
    normal_w = rule.singular * reduced_sigma                      # per node, both regions
    cohesion_w = rule.smooth * col(c)
    front_tau = col(front_length) * (cohesion_w * front_mob + col(tan_phi) * normal_w * front_mob)
    rear_tau = col(max_angle) * (cohesion_w * rear_mob + col(tan_phi) * normal_w * rear_mob)
    front_sigma = col(front_length) * normal_w
    rear_sigma = col(max_angle) * normal_w
    total = lambda f, r: node_sum(f + r)
    return dict(
        normal_cos=total(front_sigma * front.cos_t, rear_sigma * rear_cos),
        normal_sin=total(front_sigma * front.sin_t, rear_sigma * rear_sin),
        shear=total(front_tau, rear_tau),
        shear_cos=total(front_tau * front.cos_t, rear_tau * rear_cos),
        shear_sin=total(front_tau * front.sin_t, rear_tau * rear_sin),
    )


def wong_reece_nodes(nodes: int) -> tuple[int, int]:
    """(final, coarse) node counts of the shared Wong–Reece rule for the public setting `nodes`.

    final = 2 nodes / 3 (16 for the default 24: the front and rear regions share them, and both
    integrands are smoother than the source's front arc), coarse = nodes / 2 (12), at least 8.
    Chosen by measurement against the SciPy reference (docs/performance.md).
    """
    final = max(8, 2 * int(nodes) // 3)
    return final, min(final, max(8, int(nodes) // 2))


def _balance(static: StaticState, wheel: Wheel, soil: Soil, load, slip, model, start, nodes: int, linearised: bool):
    """(log theta_1, the full rule's `wong_reece_sums` at theta_1, `RootInfo`) of the vertical balance.

    Coarse Newton iterations stop at a 1e-3 log step (the next iterate is within ~1e-6); the
    full rule's Newton step squares that and absorbs the coarse rule's error (~1e-9 at 12 nodes).
    `linearised`: the sums come from that step's own jvp, linearised to the root
    (`roots.refined_root_values`); else from an evaluation at `refined_root`'s root, which carries
    the implicit derivative. `_wong_reece_balance` takes its value from the first and its
    derivatives from the second (they agree to ~1e-12 relative).
    """
    dtype = jnp.result_type(static.modulus)
    radius = wheel.radius
    shear_r = shear_radius(wheel, model)
    ratio = model.a0 + model.a1 * slip
    final_nodes, coarse = wong_reece_nodes(nodes)
    rule = arc_rule(soil.n, final_nodes, FRONT_GRADING, dtype)
    coarse_rule = arc_rule(soil.n, coarse, FRONT_GRADING, dtype)

    tan_phi = jnp.tan(soil.phi)

    def residual_and_sums(log_theta1, rule=rule):
        s = wong_reece_sums(jnp.exp(log_theta1), slip, radius, shear_r, static.modulus, soil.n, soil.c,
                            tan_phi, soil.K, ratio, rule)
        return jnp.log(_vertical(wheel, shear_r, s) / load), s

    log_upper = jnp.full_like(radius * load, math.log(_HALF_PI))
    guess = start_angle(static.entry_angle, ratio, soil.n)
    if start is not None:
        # theta_1 = 2 asin(sqrt(z' / 2r)) of the neighbour's sinkage z', where it is usable
        neighbour = jax.lax.stop_gradient(jnp.asarray(start, dtype))
        neighbour_angle = 2.0 * jnp.arcsin(jnp.sqrt(jnp.clip(neighbour / (2.0 * radius), 0.0, 0.5)))
        guess = neighbour_start(neighbour_angle, guess, _HALF_PI)
    guess = jnp.log(jnp.clip(guess, 1e-6, _HALF_PI))
    coarse_residual = lambda x: residual_and_sums(x, coarse_rule)[0]
    return refined_root_values(residual_and_sums, coarse_residual, log_upper - _LOG_BRACKET, log_upper, guess,
                               linearised=linearised, coarse_atol=max(1e-3, 1e3 * float(jnp.finfo(dtype).eps)))


_wong_reece_balance = exact_derivatives(functools.partial(_balance, linearised=True),
                                        functools.partial(_balance, linearised=False), nondiff_argnums=(7,))


def _vertical(wheel: Wheel, shear_r, s) -> Array:
    """F_z = b (r int sigma cos t + r_s int tau sin t) (N) of the sums `s`."""
    return wheel.equivalent_width * (wheel.radius * s["normal_cos"] + shear_r * s["shear_sin"])


def wong_reece_contact(static: StaticState, wheel: Wheel, soil: Soil, load, slip, model,
                       nodes: int = DEFAULT_NODES, start=None):
    """Contact forces of the Wong–Reece wheel at one slip (module docstring), a `traction.ContactForces`.

    Canonical scalar inputs (traceable, no raising). theta_1 solves the vertical balance
    (implicit derivative, `_balance`); flags: NO_DYNAMIC_EQUILIBRIUM (no root below the axle),
    SOIL_ABOVE_AXLE (theta_1 = pi/2), NOT_CONVERGED. `start` (m, optional): a neighbouring
    point's sinkage z' = r (1 - cos theta_1), where the iteration starts (`traction.neighbour_start`).
    """
    radius = wheel.radius
    shear_r = shear_radius(wheel, model)
    eq_width = wheel.equivalent_width
    k = static.modulus
    log_theta1, s, info = _wong_reece_balance(static, wheel, soil, load, slip, model, start, nodes)
    theta1 = jnp.exp(log_theta1)
    edge_cos, edge_sin, half_sin = edge_from_angle(theta1)
    sinkage = 2.0 * radius * half_sin * half_sin                # r (1 - cos theta_1)
    entry = EdgeAngle(angle=theta1, cos=edge_cos, sin=edge_sin, below_axle=theta1 < _HALF_PI)
    status = equilibrium_flags(info, _vertical(wheel, shear_r, s), load)
    status |= jnp.where(entry.below_axle, 0, st.SOIL_ABOVE_AXLE)
    zero = jnp.zeros_like(theta1)
    return ContactForces(
        sinkage=sinkage, static_sinkage=sinkage, entry=entry, exit_angle=zero, flat_angle=zero,
        deformation=zero, surcharge=k * safe_power(sinkage, soil.n),
        thrust=eq_width * shear_r * s["shear_cos"],
        compaction=eq_width * radius * s["normal_sin"],
        torque=eq_width * shear_r * shear_r * s["shear"],
        vertical=_vertical(wheel, shear_r, s),
        status=status.astype(jnp.int32))
