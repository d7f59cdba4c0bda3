"""Static balance of the flexible wheel (Eq. 1–11) and of the rigid-rim baseline.

Flexible wheel: the unknown is the half-angle theta_c of the flattened section BC
(deformation d = 2 r sin^2(theta_c/2)). For a trial theta_c,

    W1 = k1 d + k2 d^2                                   (Eq. 1, 3)
    p_g = W1 / (l_t B*) = (k1 + k2 d) tan(theta_c/2) / (2 B*)   (Eq. 5, 7; exact, no 0/0)
    z_e = (p_g / k)^(1/n),   k = kc/B* + kphi            (Eq. 4 with B -> B*)
    theta_1 = acos((r - d - z_e)/r)                      (Eq. 9)
    F1 = B* k r^(n+1) int_{theta_c}^{theta_1} (cos t - cos theta_1)^n cos t dt   (Eq. 11)

and the balance 2 F1 + W1 = W (Eq. 2) is solved by a bracketed Newton iteration with
implicit differentiation (`roots.increasing_root`). The bracket is theta_c in (0, theta_W]
where W1(d_W) = W: the residual is -W at 0 and >= 0 at d_W. The iteration runs on
log(theta_c) with the residual log((2 F1 + W1)/W) (the same root; nearly linear, so few steps).

Rigid wheel: d = 0, theta_c = 0, and W = 2 B* k r^(n+1) int_0^{theta_1} (...) cos t dt is
solved for theta_1 in (0, pi/2]; z_e = r (1 - cos theta_1).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from . import status as st
from .contact import arc_support, static_rule
from .geometry import angle_from_height, edge_from_angle, edge_from_height, hard_ground_load, sin_small
from .model import Model, as_model, contact_family
from .params import Soil, Wheel, as_input, canonicalize, is_concrete, validate_inputs
from .quadrature import DEFAULT_NODES
from .roots import increasing_root
from .soil_mechanics import bekker_modulus, safe_power

__all__ = ["StaticState", "static_sinkage", "solve_static", "flexible_balance", "rigid_balance", "broadcast_map"]

#: The log-space brackets span exp(-20) ~ 2e-9 of the upper angle (far below any root in the box).
_LOG_BRACKET = 20.0


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StaticState:
    """Static equilibrium of one wheel (arrays, SI units).

    Attributes:
        deformation: wheel deformation d (m).
        sinkage: static sinkage z_e (m), Eq. 4.
        entry_angle: static entry angle theta_1 (rad), Eq. 9.
        flat_angle: half-angle of the flat section theta_c (rad), Eq. 10.
        flat_length: l_t (m), Eq. 7.
        ground_pressure: p_g = k z_e^n (Pa), Eq. 5.
        arc_force: support of one arc F1 (N), Eq. 11.
        flat_force: support of the flat section W1 (N), Eq. 1, 3.
        modulus: Bekker modulus k = kc/B* + kphi (N/m^(n+2)).
        status: bit flags (`flexwheel_jax.status`), 0 when valid.
        steps: iteration steps used by the root solve.
    """

    deformation: Array
    sinkage: Array
    entry_angle: Array
    flat_angle: Array
    flat_length: Array
    ground_pressure: Array
    arc_force: Array
    flat_force: Array
    modulus: Array
    status: Array
    steps: Array

    @property
    def valid(self) -> Array:
        """True where the static state is physically represented (status == 0)."""
        return self.status == 0


def _log_tolerance(x) -> float:
    """Absolute tolerance of a log-angle iteration: 32 machine epsilons of the angle, relatively."""
    return 32.0 * float(jnp.finfo(jnp.result_type(x)).eps)


def flexible_balance(wheel: Wheel, soil: Soil, load, model=None, nodes: int = DEFAULT_NODES) -> StaticState:
    """Static balance of the flexible wheel, 2 F1 + W1 = W (Eq. 1–11; module docstring). Canonical scalar inputs."""
    radius = wheel.radius
    eq_width = wheel.equivalent_width
    modulus = bekker_modulus(soil.kc, soil.kphi, eq_width)
    rule = static_rule(soil.n, nodes, jnp.result_type(radius))
    inverse_n = 1.0 / soil.n

    def state(flat_angle):
        half_sin = sin_small(0.5 * flat_angle)          # theta_c/2 <= pi/4
        half_cos = jnp.sqrt(1.0 - half_sin * half_sin)
        half_tan = half_sin / half_cos
        deformation = 2.0 * radius * half_sin * half_sin
        flat_force = hard_ground_load(deformation, wheel.k1, wheel.k2)
        pressure = (wheel.k1 + wheel.k2 * deformation) * half_tan / (2.0 * eq_width)
        sinkage = safe_power(pressure / modulus, inverse_n)
        entry = edge_from_height(deformation + sinkage, radius)
        length = jnp.maximum(entry.angle - flat_angle, 0.0)
        arc_force = eq_width * radius * arc_support(entry.cos, entry.sin, length, rule, modulus, radius, soil.n)
        # l_t = 2 r sin(theta_c) = 4 r sin(theta_c/2) cos(theta_c/2) (Eq. 7), from the half angle.
        flat_len = 4.0 * radius * half_sin * half_cos
        return dict(deformation=deformation, sinkage=sinkage, entry_angle=entry.angle,
                    flat_force=flat_force, arc_force=arc_force, pressure=pressure,
                    below_axle=entry.below_axle, flat_length=flat_len)

    def residual(log_flat_angle):
        s = state(jnp.exp(log_flat_angle))
        return jnp.log((2.0 * s["arc_force"] + s["flat_force"]) / load)

    # Deformation at which the flat section alone carries the load: W1(d_W) = W.
    k1, k2 = wheel.k1, wheel.k2
    full_deformation = 2.0 * load / (k1 + jnp.sqrt(k1 * k1 + 4.0 * k2 * load))
    upper, fits = angle_from_height(full_deformation, radius)
    # Solved for log(theta_c) with the residual log((2 F1 + W1)/W): the supports are close to
    # power laws of theta_c, so the residual is close to linear and Newton from theta_W (where
    # the first evaluation is also the bracket check) converges in <= 7 steps over the design
    # box (docs/performance.md); same root as 2 F1 + W1 = W.
    log_upper = jnp.log(upper)
    log_flat_angle, info = increasing_root(residual, log_upper - _LOG_BRACKET, log_upper, log_upper,
                                           atol=_log_tolerance(log_upper), start_at_upper=True)
    flat_angle = jnp.exp(log_flat_angle)
    s = state(flat_angle)
    status = jnp.where(fits | info.bracketed, 0, st.NO_STATIC_EQUILIBRIUM)
    status |= jnp.where(s["below_axle"], 0, st.SOIL_ABOVE_AXLE_STATIC)
    status |= jnp.where(info.converged | ~info.bracketed, 0, st.NOT_CONVERGED)
    return StaticState(
        deformation=s["deformation"],
        sinkage=s["sinkage"],
        entry_angle=s["entry_angle"],
        flat_angle=flat_angle,
        flat_length=s["flat_length"],
        ground_pressure=s["pressure"],
        arc_force=s["arc_force"],
        flat_force=s["flat_force"],
        modulus=modulus,
        status=status.astype(jnp.int32),
        steps=info.steps,
    )


def rigid_balance(wheel: Wheel, soil: Soil, load, model=None, nodes: int = DEFAULT_NODES) -> StaticState:
    """Static balance of the rigid rim, W = 2 B* k r^(n+1) int_0^theta_1 (...) cos t dt (module docstring)."""
    radius = wheel.radius
    eq_width = wheel.equivalent_width
    modulus = bekker_modulus(soil.kc, soil.kphi, eq_width)
    zero = jnp.zeros_like(radius * load)
    rule = static_rule(soil.n, nodes, jnp.result_type(radius))

    def arc_force(entry_angle):
        cos_e, sin_e, _ = edge_from_angle(entry_angle)       # theta_1/2 <= pi/4
        return eq_width * radius * arc_support(cos_e, sin_e, entry_angle, rule, modulus, radius, soil.n)

    def residual(log_entry_angle):
        return jnp.log(2.0 * arc_force(jnp.exp(log_entry_angle)) / load)

    # log-space as for the flexible wheel, started from the small-angle estimate
    # W ~ 2 B* k r^(n+1) theta_1^(2n+1) 2^-n / (1 + n/2).
    n = soil.n
    estimate = (load * 2.0**n * (1.0 + 0.5 * n) / (2.0 * eq_width * modulus * radius ** (n + 1.0))) ** (1.0 / (2.0 * n + 1.0))
    log_upper = jnp.full_like(zero, math.log(0.5 * math.pi))
    guess = jnp.clip(jnp.log(estimate), log_upper - 0.5 * _LOG_BRACKET, log_upper)
    log_entry_angle, info = increasing_root(residual, log_upper - _LOG_BRACKET, log_upper, guess,
                                            atol=_log_tolerance(log_upper))
    entry_angle = jnp.exp(log_entry_angle)
    half_sin = edge_from_angle(entry_angle)[2]
    sinkage = 2.0 * radius * half_sin * half_sin          # r (1 - cos theta_1)
    status = jnp.where(info.bracketed, 0, st.SOIL_ABOVE_AXLE_STATIC)
    status |= jnp.where(info.converged | ~info.bracketed, 0, st.NOT_CONVERGED)
    return StaticState(
        deformation=zero,
        sinkage=sinkage,
        entry_angle=entry_angle,
        flat_angle=zero,
        flat_length=zero,
        ground_pressure=modulus * safe_power(sinkage, soil.n),
        arc_force=arc_force(entry_angle),
        flat_force=zero,
        modulus=modulus + zero,
        status=status.astype(jnp.int32),
        steps=info.steps,
    )


def solve_static(wheel: Wheel, soil: Soil, load, model: Model | None = None,
                 nodes: int = DEFAULT_NODES) -> StaticState:
    """Static balance of `model`'s contact family on canonical (same-dtype, in-range) inputs; traceable, no checks.

    Prefer `static_sinkage`, which validates and canonicalises. Scalar inputs only:
    batch with `jax.vmap`.
    """
    model = as_model(model)
    return contact_family(model).static(wheel, soil, load, model, nodes)


def static_sinkage(wheel: Wheel, soil: Soil, load: ArrayLike, *, model: Model | None = None,
                   nodes: int = DEFAULT_NODES, check: bool = True) -> StaticState:
    """Static sinkage and deformation of a wheel under a vertical load (Eq. 1–11).

    Args:
        wheel: the wheel (`Wheel`).
        soil: the soil (`Soil`).
        load: vertical wheel load W (N), > 0.
        model: the `Model` (default `Model()`, the flexible wheel); `Model(contact="rigid")`
            for the rigid rim. For `"wong_reece"` the static state is the rigid rim's (Wong–Reece
            itself has no separate static balance: its sinkage depends on slip).
        nodes: quadrature node setting (static); the static arc uses `quadrature.segment_nodes(nodes)[2]`.
        check: in an eager call, raise `ValueError` for out-of-range inputs and for
            states the model cannot represent. Under `jit`/`vmap` nothing is raised:
            read `result.status` / `result.valid`.

    Returns:
        A `StaticState`. Batched inputs (arrays) are mapped element-wise.
    """
    model = as_model(model)
    load = as_input(load)
    eager = check and is_concrete(wheel, soil, load, model)
    if eager:
        validate_inputs(wheel, soil, load, model=model)
    state = broadcast_map(lambda w, s, l, m: _static_jit(w, s, l, m, nodes), (wheel, soil, load, model))
    if eager:
        st.raise_for_status(state.status, "static_sinkage")
    return state


def _static_point(wheel, soil, load, model, nodes):
    wheel, soil, load, _, model, ok = canonicalize(wheel, soil, load, model=model)
    state = solve_static(wheel, soil, load, model, nodes)
    return dataclasses.replace(state, status=state.status | jnp.where(ok, 0, st.INVALID_INPUT).astype(jnp.int32))


_static_jit = jax.jit(_static_point, static_argnums=4)


def broadcast_map(fn, args):
    """Apply a scalar function element-wise over broadcast pytree arguments (vmap over a flat batch)."""
    leaves, treedef = jax.tree_util.tree_flatten(args)
    shape = jnp.broadcast_shapes(*[jnp.shape(leaf) for leaf in leaves])
    if shape == ():
        return fn(*args)
    size = 1
    for dim in shape:
        size *= dim
    flat = [jnp.reshape(jnp.broadcast_to(leaf, shape), (size,)) for leaf in leaves]
    out = jax.vmap(fn)(*jax.tree_util.tree_unflatten(treedef, flat))
    return jax.tree_util.tree_map(lambda x: jnp.reshape(x, shape + jnp.shape(x)[1:]), out)
