"""Stresses and shear displacement along the contact AB | BC | CD, and their integrals (Eq. 13–24).

Each arc (front AB on [theta_c, theta_1], rear CD on [theta_c, theta_2]) is mapped to
s in [0, 1] by t = theta_edge - (theta_edge - theta_c) s, so the Bekker stress

    sigma(t) = k (r (cos t - cos theta_edge))^n                       (Eq. 16, 18)

is s^n times a smooth function; product integration (`quadrature.arc_rule`) integrates it
exactly for polynomial smooth parts. The gap cos t - cos theta_edge = 2 sin(u/2) sin(theta_edge - u/2),
u = theta_edge - t, is evaluated in product form (no cancellation near the edge).

The flat section BC has a uniform stress and a shear displacement linear in x, so its
shear integral is taken in closed form.

How the arcs are evaluated (the fast path is this same code, see docs/performance.md):

* Each arc has a node array of its own (`ContactRule`, `contact_sums`), and all integrals of an
  arc share its nodes: per node, two `exp` (the Bekker power and the Janosi factor), a
  polynomial sine and a square root for the half angle u/2 <= pi/4 (`geometry.sin_small`), a
  short series for the logarithm of the gap relative to its edge value (`_log_near_one`), and
  arithmetic. The cosines and sines of the arc ends are algebraic in the heights
  (`geometry.edge_from_height`).
* What XLA would recompute in every loop that reads it is computed once: the per-point values
  (`_per_point`) and the half-angle sines and cosines (`_half_angle`), each through a `dot`
  (`computed_once`). The node angles' derivatives are a custom JVP (`_node_angles`): a few
  products per node and tangent instead of the derivatives of the polynomial and the root.
* The front arc, whose Janosi factor has a boundary layer at the entry edge (j/K ~ r L s/K
  reaches ~100 over the arc), uses the graded rule s = v^2 (`quadrature.FRONT_GRADING`) with
  `nodes` nodes; the rear and static arcs use the plain rule (p = 1) with nodes // 3
  (`quadrature.segment_nodes`; default 24 + 8 contact nodes, 8 static nodes).
* The singular weights depend on the soil exponent n only; when n is not batched they are
  computed once per call, not per point.
* No select (`where`) inside the node loops: XLA's CPU backend does not vectorise loops that
  contain one; guards are clamps (`positive_power`) instead.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .geometry import sin_small
from .quadrature import FRONT_GRADING, ArcRule, arc_rule, node_sum, segment_nodes
from .soil_mechanics import positive_power

__all__ = [
    "ArcPoints", "arc_points", "arc_support", "static_rule",
    "ContactRule", "ContactSums", "computed_once", "contact_rule", "contact_sums", "front_displacement_at_flat",
    "flat_shear",
]


class ArcPoints(NamedTuple):
    """Node quantities of one arc for a rule with nodes s_j (trailing node axis).

    Attributes:
        length: arc angle L = theta_edge - theta_c (rad), no node axis.
        u: theta_edge - t = L s_j (rad).
        cos_t, sin_t: cos and sin of the node angles t.
        reduced_gap: (cos t - cos theta_edge) / s_j (>= 0 up to rounding), smooth in s.
        half_sin, half_cos: sin(u/2) and cos(u/2).
    """

    length: Array
    u: Array
    cos_t: Array
    sin_t: Array
    reduced_gap: Array
    half_sin: Array
    half_cos: Array


def arc_points(edge_cos, edge_sin, length, rule: ArcRule) -> ArcPoints:
    """Node angles of the arc [theta_edge - L, theta_edge] from cos/sin of its edge and L (no trig calls)."""
    points = _points(jnp.asarray(edge_cos)[..., None], jnp.asarray(edge_sin)[..., None],
                     jnp.asarray(length)[..., None], rule)
    return points._replace(length=jnp.asarray(length))


def _reduced_stress(points: ArcPoints, modulus, radius, n):
    """sigma_j / s_j^n = k (r gap_j / s_j)^n (Pa): what the reduced singular weights multiply."""
    return modulus[..., None] * positive_power(radius[..., None] * points.reduced_gap, n[..., None])


def arc_support(edge_cos, edge_sin, length, rule: ArcRule, modulus, radius, n) -> Array:
    """integral_{theta_c}^{theta_edge} sigma cos t dt (Pa·rad): the arc support of Eq. 11 / B* r."""
    points = arc_points(edge_cos, edge_sin, length, rule)
    sigma = _reduced_stress(points, modulus, radius, n)
    return length * node_sum(rule.singular * sigma * points.cos_t)


class ContactRule(NamedTuple):
    """The node sets of the contact's two arcs.

    Attributes:
        front: the front arc AB's `ArcRule` (graded, `quadrature.FRONT_GRADING`).
        rear: the rear arc CD's `ArcRule` (plain).
    """

    front: ArcRule
    rear: ArcRule


def contact_rule(n, nodes: int, dtype) -> ContactRule:
    """The contact AB + CD node sets for the public node setting `nodes` (`quadrature.segment_nodes`).

    Front arc: graded rule (`quadrature.FRONT_GRADING`) with `nodes` nodes; rear arc: plain rule.
    """
    front_nodes, rear_nodes, _ = segment_nodes(nodes)
    return ContactRule(arc_rule(n, front_nodes, FRONT_GRADING, dtype), arc_rule(n, rear_nodes, 1, dtype))


def static_rule(n, nodes: int, dtype) -> ArcRule:
    """The plain rule of the static arc for the public node setting `nodes` (`quadrature.segment_nodes`)."""
    return arc_rule(n, segment_nodes(nodes)[2], 1, dtype)


class ContactSums(NamedTuple):
    """Signed sums over the nodes of a `ContactRule` (Pa·rad; rear arcs enter with rho = -1).

    With sigma (normal stress) and tau (shear stress) integrated over each arc's angle:
    normal_sin = sum_arcs rho int sigma sin t,  shear_cos = sum_arcs int tau cos t,
    shear = sum_arcs int tau,  vertical = sum_arcs (int sigma cos t + rho int tau sin t).
    For the contact AB + CD these are the bracketed sums of Eq. 26, 31, 36 and 25 (the vertical
    balance needs only the sum of its two integrals, so they are taken as one).
    """

    normal_sin: Array
    shear_cos: Array
    shear: Array
    vertical: Array


def contact_sums(front_edge, rear_edge, slip, radius, modulus, n, c, tan_phi, K, front_offset, rear_offset,
                 contact: ContactRule) -> ContactSums:
    """Node sums of the stresses over the front and the rear arc, evaluated on one shared node array.

    Each arc is given by (cos theta_edge, sin theta_edge, L) (`front_edge`, `rear_edge`, per point). Shear displacement at a node (Eq. 19, 20), with u = theta_edge - t:
        front: j = front_offset + r [u + (1 - i) sin t],   front_offset = -r (1 - i) sin theta_1,
        rear:  j = rear_offset  - r [u + (1 - i) sin t],   rear_offset = j_C + r L_2 + r (1 - i) sin theta_c,
    i.e. j = r[(theta_1 - t) - (1 - i)(sin theta_1 - sin t)] on AB and
    j = j_C + r[(t - theta_c) - (1 - i)(sin t - sin theta_c)] on CD.

    Stress at a node: sigma_j / s_j^n = k (r gap_j / s_j)^n = k g_e^n y_j^n, where
    g_e = r L sin(theta_edge) is the s -> 0 limit of r gap/s (one power per arc and point) and
    y_j = (r gap_j / s_j) / g_e = [sin(u/2)/(u/2)] [sin(theta_edge - u/2) / sin theta_edge] lies
    in [0.45, 1] on every arc (theta_edge <= pi/2), so log y_j is a short series (`_log_near_one`)
    instead of a general `log` (a scalar library call on XLA's CPU backend).

    Per node this leaves two `exp` (y^n and the Janosi factor 1 - exp(-j/K), written with
    `exp`: only its absolute accuracy matters in the integrals), a polynomial sine and a square
    root for the half angle, and arithmetic.
    """
    slip, radius, modulus, n, c, tan_phi, K = map(jnp.asarray, (slip, radius, modulus, n, c, tan_phi, K))
    dtype = jnp.result_type(radius, modulus)
    # Floor of the edge values g_e: sqrt(tiny) keeps 1/g_e and its derivative 1/g_e^2 finite
    # at a zero-length arc (rebound 0), where 0 * inf would put NaN into gradients.
    floor = float(np.sqrt(np.finfo(dtype).tiny))
    fe, re, (fo, ro) = _per_point(front_edge, rear_edge, (front_offset, rear_offset), dtype=dtype)

    def arc(edge_cos, edge_sin, length, offset):
        # The arc's stress scale k g_e^n and 1/g_e from its edge value g_e (floored for a
        # degenerate, zero-length arc). Computed after the `dot`: passing them through it too
        # made every optimiser kernel ~20 % larger (the power's derivatives were copied into more
        # loops), at no gain in speed.
        edge = jnp.maximum(radius * length * edge_sin, floor)
        return edge_cos, edge_sin, length, offset, modulus * positive_power(edge, n), 1.0 / edge

    shared = (radius, 1.0 - slip, c, tan_phi, 1.0 / K)
    front = _arc_sums(*arc(*fe, fo), 1.0, *shared, n, contact.front)
    rear = _arc_sums(*arc(*re, ro), -1.0, *shared, n, contact.rear)
    return ContactSums(normal_sin=front[0] - rear[0], shear_cos=front[1] + rear[1], shear=front[2] + rear[2],
                       vertical=front[3] + rear[3])


def _arc_sums(edge_cos, edge_sin, length, offset, scale, inverse_edge, rho, radius, advance, c, tan_phi,
              inverse_k, n, rule: ArcRule):
    """(int sigma sin t, int tau cos t, int tau, int sigma cos t + rho int tau sin t) over one arc
    (Pa·rad), rho = +1 on the front arc and -1 on the rear (the equations of `contact_sums`), from
    per-point values: scale = k g_e^n (Pa), inverse_edge = 1/g_e (1/m), advance = 1 - i,
    inverse_k = 1/K (1/m).

    The arcs are evaluated on node arrays of their own, so per-point values broadcast along the
    nodes as they are (on one shared array they needed a per-node blend, which XLA recomputes in
    every loop that reads them, and for the derivatives in every tangent's: docs/performance.md).
    """
    col = lambda x: jnp.asarray(x)[..., None]
    points = _points(col(edge_cos), col(edge_sin), col(length), rule)
    ratio = col(radius) * points.reduced_gap * col(inverse_edge)
    sigma = col(scale) * jnp.exp(col(n) * _log_near_one(ratio))
    displacement = col(offset) + rho * (col(radius) * (points.u + col(advance) * points.sin_t))
    mobilisation = 1.0 - jnp.exp(-displacement * col(inverse_k))
    normal = (col(length) * rule.singular) * sigma
    shear = (col(length) * rule.smooth) * (col(c) * mobilisation) + col(tan_phi) * (normal * mobilisation)
    return (node_sum(normal * points.sin_t), node_sum(shear * points.cos_t), node_sum(shear),
            node_sum(normal * points.cos_t + rho * (shear * points.sin_t)))


@jax.custom_jvp
def _log_near_one(y):
    """log y for y in [0.45, 1]: 2 atanh(f), f = (y - 1)/(y + 1) in [-0.38, 0], 20 terms (< 1e-16).

    Outside that range it stays finite and smooth (y = 0 at a zero-length arc).
    Derivative 1/y (custom JVP), with y floored at 1/4 in the derivative only so that it stays
    finite at a zero-length arc (y = 0, where the stress is ~1e-150 and multiplied by L = 0).
    """
    f = (y - 1.0) / (y + 1.0)
    f2 = f * f
    p = 1.0 / 41.0
    for k in range(19, -1, -1):
        p = p * f2 + 1.0 / (2 * k + 1)
    return 2.0 * f * p


@_log_near_one.defjvp
def _log_near_one_jvp(primals, tangents):
    (y,), (dy,) = primals, tangents
    return _log_near_one(y), dy * (1.0 / jnp.maximum(y, 0.25))


def _per_point(*groups, dtype):
    """The per-point values of `groups` (tuples of arrays), unchanged, through `computed_once`, so
    that XLA computes them once per point and the per-node loops read them.

    Otherwise XLA fuses their arithmetic (the edge angles' cos, sin and lengths, the displacement
    offsets) into every per-node loop that broadcasts them, and in forward mode into each
    tangent's loops too (docs/performance.md, "What each optimisation bought").
    """
    flat = [value for group in groups for value in group]
    rows = iter(computed_once(*[jnp.asarray(value, dtype) for value in flat]))
    return [tuple(next(rows) for _ in group) for group in groups]


def computed_once(*values):
    """`values` (arrays, broadcast to one shape) unchanged, through one `dot` of an identity matrix
    with their stack (one contiguous row each), so that XLA computes them once instead of inside
    every loop that reads them: a `dot` is not fused into its consumers. Exact for finite values
    (x * 1 plus zeros). Measured: docs/performance.md, "What each optimisation bought"."""
    values = jnp.broadcast_arrays(*values)
    shape = values[0].shape
    stacked = jnp.stack([v.reshape(-1) for v in values])
    stacked = jnp.eye(len(values), dtype=stacked.dtype) @ stacked
    return tuple(row.reshape(shape) for row in stacked)


def _half_angle(u):
    """(sin(u/2), cos(u/2)) for 0 <= u <= pi/2: `sin_small` and sqrt(1 - sin^2) (no cancellation),
    computed once per node (`computed_once`) rather than inside each loop that reads them (XLA
    treats the polynomial as cheap and would recompute it in every loop; in forward mode, in every
    tangent's). Their derivatives come from `_node_angles_jvp`."""
    half_sin = sin_small(0.5 * u)
    return computed_once(half_sin, jnp.sqrt(1.0 - half_sin * half_sin))


def _points(edge_cos, edge_sin, length, rule: ArcRule) -> ArcPoints:
    """`arc_points` for per-node columns of edge cos/sin and lengths (trailing node axis)."""
    return _node_angles(edge_cos, edge_sin, length, rule.s, rule.inv_s)


@jax.custom_jvp
def _node_angles(edge_cos, edge_sin, length, s, inv_s) -> ArcPoints:
    """The `ArcPoints` of the nodes s_j (`s`, `inv_s` = 1/s_j: constants of the rule).

    Derivatives (custom JVP, `_node_angles_jvp`) through the edge angle: the tangents of
    (cos theta_e, sin theta_e) enter as d theta_e = cos theta_e d sin theta_e - sin theta_e d cos theta_e
    (they are the cosine and sine of one angle wherever they come from: `geometry.edge_from_height`,
    `geometry.edge_from_angle`), so each node's tangent is a few products with t = theta_e - u.
    """
    u = length * s
    half_sin, half_cos = _half_angle(u)
    sin_u = 2.0 * half_sin * half_cos
    cos_u = 1.0 - 2.0 * half_sin * half_sin
    cos_t = edge_cos * cos_u + edge_sin * sin_u
    sin_t = edge_sin * cos_u - edge_cos * sin_u
    # May round to a tiny negative number at a degenerate (zero-length) arc: `positive_power` clamps it.
    reduced_gap = 2.0 * (half_sin * inv_s) * (edge_sin * half_cos - edge_cos * half_sin)
    return ArcPoints(length, u, cos_t, sin_t, reduced_gap, half_sin, half_cos)


@_node_angles.defjvp
def _node_angles_jvp(primals, tangents):
    """With t = theta_e - u and u = L s_j: dt = d theta_e - s_j dL, d cos t = -sin t dt,
    d sin t = cos t dt, d sin(u/2) = cos(u/2) du/2, d cos(u/2) = -sin(u/2) du/2, and
        d(gap/s_j) = [(sin theta_e - sin t) d theta_e + sin t du] / s_j
    with sin theta_e - sin t = 2 sin(u/2) cos(theta_e - u/2) in product form (no cancellation
    at the nodes next to the edge, where s_j ~ 1e-5). The tangents of s and 1/s are ignored
    (constants)."""
    edge_cos, edge_sin, length, s, inv_s = primals
    d_cos, d_sin, d_length = tangents[:3]
    points = _node_angles(edge_cos, edge_sin, length, s, inv_s)
    d_edge = edge_cos * d_sin - edge_sin * d_cos
    d_u = d_length * s
    d_t = d_edge - d_u
    half_du = 0.5 * d_u
    tangent = ArcPoints(length=d_length, u=d_u, cos_t=-points.sin_t * d_t, sin_t=points.cos_t * d_t,
                        reduced_gap=(2.0 * (points.half_sin * inv_s)
                                     * (edge_cos * points.half_cos + edge_sin * points.half_sin) * d_edge
                                     + inv_s * points.sin_t * d_u),
                        half_sin=points.half_cos * half_du, half_cos=-points.half_sin * half_du)
    return points, tangent


def front_displacement_at_flat(length, flat_cos, flat_sin, slip, radius):
    """j_B = r[(theta_1 - theta_c) - (1 - i)(sin theta_1 - sin theta_c)] (m), Eq. 19 at t = theta_c.

    sin theta_1 - sin theta_c = 2 cos(theta_c + L/2) sin(L/2) (no cancellation for small L).

    Args:
        length: L = theta_1 - theta_c (rad). flat_cos, flat_sin: cos and sin of theta_c.
        slip: i (-). radius: r (m).
    """
    half_sin_l = sin_small(0.5 * length)
    half_cos_l = jnp.sqrt(1.0 - half_sin_l * half_sin_l)
    sin_difference_flat = 2.0 * half_sin_l * (flat_cos * half_cos_l - flat_sin * half_sin_l)
    return radius * (length - (1.0 - slip) * sin_difference_flat)


def flat_shear(flat_stress, displacement_at_front, slip, length, c, tan_phi, K) -> Array:
    """integral_0^{l_t} tau_BC dx (N/m) over the flat section BC in closed form (Eq. 21, 23).

    With j = j_B + i x:  (c + sigma tan phi) [l - K e^{-j_B/K} (1 - e^{-i l/K}) / i],
    written as l [1 - e^{-j_B/K} (1 - e^{-a})/a], a = i l / K, with a series for small a.

    Args:
        flat_stress: sigma_BC (Pa). displacement_at_front: j_B (m). slip: i (-). length: l_t (m).
        c: cohesion (Pa). tan_phi: tan of the friction angle (-). K: shear modulus of Janosi (m).
    """
    a = slip * length / K
    small = a < 1e-3
    a_safe = jnp.where(small, 1.0, a)
    relative_mean = jnp.where(small, 1.0 - a / 2.0 + a * a / 6.0, -jnp.expm1(-a_safe) / a_safe)
    mean_mobilisation = 1.0 - jnp.exp(-displacement_at_front / K) * relative_mean
    return (c + flat_stress * tan_phi) * length * mean_mobilisation
