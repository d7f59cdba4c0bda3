"""Dynamic wheel–soil interaction: sinkage models, resistances, thrust, drawbar pull, torque (Eq. 12, 25–36).

Given the static state (deformation d, static sinkage z_e, theta_c, l_t, W1) and a slip i:

    z' = (1 + i)/(1 - 0.5 i) z_e                     ("lyasko", Eq. 12)   or
    F_z(z') = W                                      ("equilibrium", root with implicit derivative)
    theta_1 = acos((r - d - z')/r),  theta_2 = acos((r - d - rho z')/r)
    R_c = B* r [int_AB sigma_1 sin t dt - int_CD sigma_2 sin t dt]                       (Eq. 26)
    H   = B* r int_AB tau_1 cos t dt + B* int_0^{l_t} tau_BC dx + B* r int_CD tau_2 cos t dt   (Eq. 31)
    T   = B* r^2 int_AB tau_1 dt + B* r cos(theta_c) int_0^{l_t} tau_BC dx + B* r^2 int_CD tau_2 dt (Eq. 36)
    F_z = B* r int_AB (sigma_1 cos t + tau_1 sin t) dt + W1 + B* r int_CD (sigma_2 cos t - tau_2 sin t) dt (Eq. 25)
    R_b (Eq. 27–30, full width B),  F_p (Eq. 32–33, full width B, q = sigma_BC = k z'^n)
    DP = H + F_p - R_c - R_b                                                              (Eq. 34–35)

That is the source's contact family (`source_contact`, flexible or rigid). `traction_from_static`
composes whichever family the `Model` selects (`model.contact_family`: this one, or
`wong_reece.wong_reece_contact`) with the resistance terms the model switches on: R_b (Eq. 27)
for `bulldozing="source"`, F_p (Eq. 32) for `tread="source"`, each 0 otherwise.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from . import status as st
from .contact import ContactRule, computed_once, contact_rule, contact_sums, flat_shear, front_displacement_at_flat
from .geometry import edge_from_height
from .kernel_store import StoredJit
from .model import Model, as_model, contact_family
from .params import Soil, Wheel, _common_float_dtype, as_input, canonicalize, is_concrete, validate_inputs
from .quadrature import DEFAULT_NODES
from .roots import exact_derivatives, refined_root_values
from .soil_mechanics import friction_terms, passive_factor, safe_power
from .static import StaticState, broadcast_map, solve_static

__all__ = [
    "ContactForces",
    "Traction",
    "source_contact",
    "equilibrium_flags",
    "traction_point",
    "traction",
    "prefetch_traction",
    "traction_stored",
    "traction_from_static",
    "lyasko_sinkage",
    "bulldozing_resistance",
    "tread_thrust",
]

@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Traction:
    """Traction performance at one operating point (arrays, SI units).

    Attributes:
        sinkage: dynamic sinkage z' (m).
        entry_angle: theta_1 (rad). exit_angle: theta_2 (rad). flat_angle: theta_c (rad).
        deformation: wheel deformation d (m).
        thrust: H, shear thrust of the carcasses (N), Eq. 31.
        tread_thrust: F_p, passive thrust of one tread strip (N), Eq. 32.
        compaction_resistance: R_c (N), Eq. 26.
        bulldozing_resistance: R_b (N), Eq. 27.
        drawbar_pull: DP = H + F_p - R_c - R_b (N), Eq. 35.
        torque: driving torque T (N·m), Eq. 36.
        vertical_force: F_z, vertical soil reaction (N), Eq. 25 (equals the load for "equilibrium").
        status: bit flags (`flexwheel_jax.status`), 0 where valid.
    """

    sinkage: Array
    entry_angle: Array
    exit_angle: Array
    flat_angle: Array
    deformation: Array
    thrust: Array
    tread_thrust: Array
    compaction_resistance: Array
    bulldozing_resistance: Array
    drawbar_pull: Array
    torque: Array
    vertical_force: Array
    status: Array

    @property
    def valid(self) -> Array:
        """True where the model represents the operating point (status == 0)."""
        return self.status == 0


def lyasko_sinkage(static_sinkage: ArrayLike, slip: ArrayLike) -> Array:
    """Slip sinkage z' = (1 + i)/(1 - 0.5 i) z_e (m), Eq. 12 (Lyasko 2010)."""
    return (1.0 + slip) / (1.0 - 0.5 * slip) * static_sinkage


def bulldozing_resistance(width, entry_angle, sinkage, static_sinkage, soil: Soil) -> Array:
    """Bulldozing resistance R_b (N), Eq. 27–30, over the full width B.

    R_b = B sin(theta_1 + phi)/(2 sin theta_1 cos phi) (2 z' c K_c + gamma z'^2 K_gamma)
          + pi l^3 gamma (90 - phi_deg)/540 + c pi l^2/180 + c l^2 tan(45 deg + phi/2),
    l = z_e tan^2(45 deg - phi/2) (the static sinkage, Eq. 30).
    """
    return _bulldozing(width, jnp.cos(entry_angle), jnp.sin(entry_angle), sinkage, static_sinkage, soil,
                       friction_terms(soil.phi))


def _bulldozing(width, entry_cos, entry_sin, sinkage, static_sinkage, soil: Soil, terms) -> Array:
    """`bulldozing_resistance` with cos/sin of theta_1 and the friction-angle terms given.

    sin(theta_1 + phi) / (sin theta_1 cos phi) = 1 + tan(phi) cos(theta_1)/sin(theta_1).
    """
    phi, c, gamma = soil.phi, soil.c, soil.unit_weight
    wedge = 0.5 * width * (1.0 + terms["tan_phi"] * entry_cos / entry_sin)
    front = wedge * (2.0 * sinkage * c * terms["K_c"] + gamma * sinkage**2 * terms["K_gamma"])
    fracture = static_sinkage * terms["tan_down"] ** 2
    phi_deg = phi * (180.0 / math.pi)
    sides = (jnp.pi * fracture**3 * gamma * (90.0 - phi_deg) / 540.0
             + c * jnp.pi * fracture**2 / 180.0
             + c * fracture**2 * terms["tan_up"])
    return front + sides


def tread_thrust(width, lug_height, surcharge, soil: Soil) -> Array:
    """Passive thrust of one tread strip F_p = B (gamma h^2 N_phi/2 + q h N_phi + 2 c h N_phi) (N), Eq. 32–33."""
    return _tread(width, lug_height, surcharge, soil, passive_factor(soil.phi))


def _tread(width, lug_height, surcharge, soil: Soil, n_phi) -> Array:
    h = lug_height
    return width * n_phi * (0.5 * soil.unit_weight * h * h + surcharge * h + 2.0 * soil.c * h)


class _Setup(NamedTuple):
    """Everything of one operating point that does not depend on the dynamic sinkage."""

    contact: ContactRule
    terms: dict
    flat_cos: Array
    flat_sin: Array


def _setup(static: StaticState, wheel: Wheel, soil: Soil, nodes: int) -> _Setup:
    dtype = jnp.result_type(static.deformation)
    contact = contact_rule(soil.n, nodes, dtype)
    radius = wheel.radius
    # cos theta_c = 1 - d/r and sin theta_c = l_t/(2r) (Eq. 7, 10): no trigonometric call.
    return _Setup(contact=contact, terms=friction_terms(soil.phi),
                  flat_cos=1.0 - static.deformation / radius, flat_sin=static.flat_length / (2.0 * radius))


def _contact(static: StaticState, wheel: Wheel, soil: Soil, slip, sinkage, setup: _Setup):
    """Contact forces for a trial dynamic sinkage z' (m): both arcs (one node array each), plus BC in closed form."""
    radius = wheel.radius
    eq_width = wheel.equivalent_width
    k = static.modulus
    tan_phi = setup.terms["tan_phi"]
    advance = 1.0 - slip
    entry = edge_from_height(static.deformation + sinkage, radius)
    exit_ = edge_from_height(static.deformation + wheel.rebound * sinkage, radius)
    front_length = jnp.maximum(entry.angle - static.flat_angle, 0.0)
    rear_length = jnp.maximum(exit_.angle - static.flat_angle, 0.0)
    at_flat = front_displacement_at_flat(front_length, setup.flat_cos, setup.flat_sin,
                                         slip, radius)                           # j_B
    rear_start = at_flat + slip * static.flat_length                             # j_C = j_B + i l_t
    sums = contact_sums((entry.cos, entry.sin, front_length), (exit_.cos, exit_.sin, rear_length), slip, radius, k,
                        soil.n, soil.c, tan_phi, soil.K,
                        front_offset=-radius * advance * entry.sin,
                        rear_offset=rear_start + radius * (rear_length + advance * setup.flat_sin),
                        contact=setup.contact)
    flat_stress = k * safe_power(sinkage, soil.n)
    flat = flat_shear(flat_stress, at_flat, slip, static.flat_length, soil.c, tan_phi, soil.K)
    # Read by two or more outputs each: computed once (`contact.computed_once`), not inside every
    # output's fusion, and in forward mode every output's tangent (gradient sweeps: docs/performance.md).
    flat, flat_stress = computed_once(flat, flat_stress)
    arm = eq_width * radius
    return dict(
        entry=entry,
        exit_angle=exit_.angle,
        flat_stress=flat_stress,
        compaction=arm * sums.normal_sin,                                         # Eq. 26
        thrust=arm * sums.shear_cos + eq_width * flat,                             # Eq. 31
        torque=arm * radius * sums.shear + arm * setup.flat_cos * flat,            # Eq. 36
        vertical=arm * sums.vertical + static.flat_force,                          # Eq. 25
    )


class ContactForces(NamedTuple):
    """What a contact family (`model.contact_family`) returns for one operating point (SI units).

    The resistance terms (bulldozing, tread) are added by `traction_from_static`, once for
    every family.

    Attributes:
        sinkage: dynamic sinkage z' (m). static_sinkage: z_e (m), for the fracture length of Eq. 30.
        entry: `geometry.EdgeAngle` of the entry angle theta_1 (angle, cos, sin, below_axle).
        exit_angle: theta_2 (rad). flat_angle: theta_c (rad). deformation: d (m).
        surcharge: q, the normal stress under the wheel for the tread's Eq. 32 (Pa).
        thrust: H (N). compaction: R_c (N). torque: T (N·m). vertical: F_z (N).
        status: flags of the contact (sinkage solve, soil above the axle, ...).
    """

    sinkage: Array
    static_sinkage: Array
    entry: Any
    exit_angle: Array
    flat_angle: Array
    deformation: Array
    surcharge: Array
    thrust: Array
    compaction: Array
    torque: Array
    vertical: Array
    status: Array


#: Front-arc nodes of the coarse rule on which the equilibrium sinkage iterates (docs/performance.md).
EQUILIBRIUM_COARSE_NODES = 12
#: Relative Newton step below which the coarse iterations stop (`roots.refined_root`; 1e-3 saves
#: one iteration against 1e-6 at the same final accuracy, docs/performance.md).
EQUILIBRIUM_COARSE_RTOL = 1e-3


def equilibrium_start(static_sinkage, rebound, n):
    """Start of the equilibrium sinkage iteration (m): z' = z_e (2 / (1 + rho^(n+1/2)))^(1/(n+1/2)).

    At rest the two arcs of the static balance carry the load symmetrically; in motion the rear
    arc reaches only rho z'. With small angles each arc carries ~ z^(n+1/2), so the front must
    sink to that z' (shear lift and the flat section neglected: an overestimate by ~10 %).
    """
    power = n + 0.5
    return static_sinkage * safe_power(2.0 / (1.0 + safe_power(rebound, power)), 1.0 / power)


def equilibrium_flags(info, vertical, load):
    """Flags of a vertical-balance solve (`roots.refined_root`): NO_DYNAMIC_EQUILIBRIUM without a
    bracket, NOT_CONVERGED when the iterations did not converge or the final balance
    |F_z / W - 1| exceeds 1e-10 (64 machine epsilons in float32)."""
    tolerance = max(1e-10, 64.0 * float(jnp.finfo(jnp.result_type(vertical)).eps))
    balanced = jnp.abs(vertical / load - 1.0) <= tolerance
    flag = jnp.where(info.bracketed, 0, st.NO_DYNAMIC_EQUILIBRIUM)
    return flag | jnp.where((info.converged & balanced) | ~info.bracketed, 0, st.NOT_CONVERGED)


def neighbour_start(start, fallback, upper):
    """The Newton start of a vertical-balance solve: a neighbouring point's solution `start` where
    it is usable (finite, > 0; capped at `upper`), else the family's own start `fallback`.

    `start` only changes where the iteration begins (its value carries no derivative): the
    root, its flags and its implicit derivative are those of the same safeguarded solve.
    """
    if start is None:
        return fallback
    start = jax.lax.stop_gradient(jnp.asarray(start, jnp.result_type(fallback)))
    usable = jnp.isfinite(start) & (start > 0)
    return jnp.where(usable, jnp.minimum(jnp.where(usable, start, 1.0), upper), fallback)


def _equilibrium_solve(static, wheel, soil, load, slip, start, nodes, linearised):
    """(z', contact forces without `entry`, `RootInfo`) of the equilibrium sinkage F_z(z') = W.

    Newton on the coarse rule's residual until its step is below 1e-3 of z' (the next iterate is
    then within ~1e-6 of the coarse root, which is within 1e-8 of the full rule's over the design
    box, 1e-10 on the benchmark grid), then one step of the full rule's, which squares that
    distance to ~1e-12. `linearised`: the forces come from that step's own jvp, linearised to
    the root (the full rule runs once, not twice); else the root is `refined_root`'s, with its
    implicit derivative, and the forces are evaluated there (`roots.refined_root_values`).
    `_equilibrium_contact` takes its value from the first and its derivatives from the second;
    the two agree to ~1e-12 relative.
    """
    setup = _setup(static, wheel, soil, nodes)
    coarse = _setup(static, wheel, soil, EQUILIBRIUM_COARSE_NODES)

    def forces_at(z, setup=setup):
        forces = _contact(static, wheel, soil, slip, z, setup)
        del forces["entry"]                 # recomputed at the root by the caller (it holds a flag)
        return (forces["vertical"] - load) / load, forces

    upper = jnp.maximum(wheel.radius - static.deformation, 0.0)
    guess = neighbour_start(start, jnp.minimum(equilibrium_start(static.sinkage, wheel.rebound, soil.n),
                                               0.9 * upper), upper)
    coarse_residual = lambda z: forces_at(z, coarse)[0]
    return refined_root_values(forces_at, coarse_residual, jnp.zeros_like(upper), upper, guess,
                               linearised=linearised, coarse_rtol=EQUILIBRIUM_COARSE_RTOL)


_equilibrium_contact = exact_derivatives(functools.partial(_equilibrium_solve, linearised=True),
                                        functools.partial(_equilibrium_solve, linearised=False), nondiff_argnums=(6,))


def source_contact(static: StaticState, wheel: Wheel, soil: Soil, load, slip, model: Model,
                   nodes: int = DEFAULT_NODES, start=None) -> ContactForces:
    """The source's contact AB | BC | CD (flexible, or rigid with theta_c = 0) at one slip.

    The dynamic sinkage z' comes from `model.sinkage`: "lyasko" (Eq. 12) or "equilibrium"
    (the root of F_z(z') = W on (0, r - d], implicit derivative). `start` (m, optional): a
    neighbouring point's z' to start the equilibrium iteration from (`neighbour_start`;
    ignored by the Lyasko sinkage).
    """
    flag = jnp.zeros((), jnp.int32)
    if model.sinkage == "lyasko":
        sinkage = lyasko_sinkage(static.sinkage, slip)
        forces = _contact(static, wheel, soil, slip, sinkage, _setup(static, wheel, soil, nodes))
    else:
        sinkage, forces, info = _equilibrium_contact(static, wheel, soil, load, slip, start, nodes)
        forces["entry"] = edge_from_height(static.deformation + sinkage, wheel.radius)
        flag = equilibrium_flags(info, forces["vertical"], load)
    entry = forces["entry"]
    flag |= jnp.where(entry.below_axle, 0, st.SOIL_ABOVE_AXLE)
    return ContactForces(
        sinkage=sinkage, static_sinkage=static.sinkage, entry=entry, exit_angle=forces["exit_angle"],
        flat_angle=static.flat_angle, deformation=static.deformation, surcharge=forces["flat_stress"],
        thrust=forces["thrust"], compaction=forces["compaction"], torque=forces["torque"],
        vertical=forces["vertical"], status=(static.status | flag).astype(jnp.int32))


def traction_from_static(static: StaticState, wheel: Wheel, soil: Soil, load, slip,
                         model: Model | None = None, nodes: int = DEFAULT_NODES, start=None) -> Traction:
    """Dynamic traction from a solved static state, on canonical inputs (traceable, no checks).

    Composes `model`'s contact family (`model.contact_family`) with the resistance terms
    it selects: DP = H + F_p - R_c - R_b (Eq. 34–35), F_p = 0 unless `model.tread == "source"`
    and R_b = 0 unless `model.bulldozing == "source"`. Scalar inputs only (batch with
    `jax.vmap`); used by `traction` and by sweeps, which solve the static balance once per
    geometry and reuse it for every slip. `start` (m, optional): a neighbouring point's dynamic
    sinkage z', where the vertical-balance iteration of an "equilibrium" model starts
    (`neighbour_start`; sweeps pass the previous slip's); it changes the iteration count only.
    """
    model = as_model(model)
    forces = contact_family(model).dynamic(static, wheel, soil, load, slip, model, nodes, start=start)
    terms = friction_terms(soil.phi)
    zero = jnp.zeros_like(forces.thrust)
    entry = forces.entry
    bulldozing = (_bulldozing(wheel.width, entry.cos, entry.sin, forces.sinkage, forces.static_sinkage, soil, terms)
                  if model.bulldozing == "source" else zero)
    tread = (_tread(wheel.width, wheel.lug_height, forces.surcharge, soil, terms["N_phi"])
             if model.tread == "source" else zero)
    # Each read by drawbar pull and by its own output: computed once (as the flat shear in `_contact`).
    bulldozing, tread, thrust, compaction = computed_once(bulldozing, tread, forces.thrust, forces.compaction)
    return Traction(
        sinkage=forces.sinkage,
        entry_angle=entry.angle,
        exit_angle=forces.exit_angle,
        flat_angle=forces.flat_angle,
        deformation=forces.deformation,
        thrust=thrust,
        tread_thrust=tread,
        compaction_resistance=compaction,
        bulldozing_resistance=bulldozing,
        drawbar_pull=thrust + tread - compaction - bulldozing,
        torque=forces.torque,
        vertical_force=forces.vertical,
        status=forces.status,
    )


@functools.partial(jax.jit, static_argnums=5)
def traction_point(wheel: Wheel, soil: Soil, load, slip, model: Model | None = None,
                   nodes: int = DEFAULT_NODES) -> Traction:
    """Scalar traction of one wheel at one load and slip (traceable, never raising; vmap it).

    Args: wheel (`Wheel`), soil (`Soil`), load W (N), slip i (-), model (`Model`, default
    `Model()`; its coefficients may be traced, its options are static through its pytree
    structure), nodes (quadrature setting, static). Returns the `Traction` with the input-range
    flag (INVALID_INPUT) added to its status. Inputs are canonicalised (one float dtype) but not
    checked: `traction` is the checking, raising entry point.

    Staged as its own `jax.jit`, so a kernel that calls it several times (a root's bracket scan,
    its iterations and its linearisation, the final evaluation) traces the model once: JAX
    reuses the staged jaxpr for every call with the same shapes, and XLA inlines it.
    """
    wheel, soil, load, slip, model, ok = canonicalize(wheel, soil, load, slip, as_model(model))
    static = solve_static(wheel, soil, load, model, nodes)
    result = traction_from_static(static, wheel, soil, load, slip, model, nodes)
    return dataclasses.replace(result, status=result.status | jnp.where(ok, 0, st.INVALID_INPUT).astype(jnp.int32))


_TRACTION_MAPS: dict[tuple[int, bool, bool], StoredJit] = {}


def _traction_map(nodes: int, small: bool = False, sequential: bool = False) -> StoredJit:
    """`traction_point` element-wise over broadcast inputs, one jitted kernel per node setting, whose
    lowered kernels persist between processes when the scripts enable the store (`kernel_store`).
    `small`: the kernel of the padded small batches (`_small_batch`), a one-shot kernel (LLVM -O0
    under the fast compile options, `cache.one_shot_compiler_options`). `sequential`: the points
    one after the other (`jax.lax.map` over the flat padded batch, `_small_batch`'s layout)
    instead of vectorised (`jax.vmap`), for the smallest batches (`SEQUENTIAL_BATCH`)."""
    key = (nodes, small, sequential)
    if key not in _TRACTION_MAPS:
        if sequential:
            fn = lambda *args: jax.lax.map(lambda point: traction_point(*point, nodes), args)
        else:
            fn = lambda *args: broadcast_map(lambda w, s, l, i, m: traction_point(w, s, l, i, m, nodes), args)
        _TRACTION_MAPS[key] = StoredJit(fn, "traction", static_key=(nodes, sequential), one_shot=small)
    return _TRACTION_MAPS[key]


#: Eager `traction` calls of at most this many points run as one padded batch of a few sizes.
SMALL_BATCH = 1024
#: The smallest padded batch: a scalar call and a 53-point one share the 64-lane kernel.
_SMALLEST_BATCH = 64
#: Padded batches of at most this many points run their points one after the other (`jax.lax.map`)
#: instead of vectorised (`jax.vmap`). Batching the model's nested roots and custom derivatives
#: is most of a traction kernel's tracing, which holds the GIL while a script's other kernels
#: wait for their turn (`kernel_store._Turns`). 64 lanes at LLVM -O0 (ad-hoc script, one run
#: each): tracing 0.66 -> 0.36 s (lyasko), 1.74 -> 0.90 s (equilibrium), 1.21 -> 0.61 s
#: (Wong–Reece), compilation 0.5-0.8 -> 0.5-1.0 s, a call 1.2-1.4 -> 2.3-4.3 ms. At 1024 lanes
#: a call would take 59 ms instead of 17 ms (equilibrium), so larger batches stay vectorised.
SEQUENTIAL_BATCH = 64


def _padded_size(size: int) -> int:
    """The padded batch of a small call: the next power of two, at least `_SMALLEST_BATCH`."""
    return max(_SMALLEST_BATCH, 1 << (size - 1).bit_length())


def _small_batch(args: tuple):
    """(padded arguments, shape) of a small eager call (at most `SMALL_BATCH` points), or None
    for larger or empty calls.

    Every leaf is cast to the one float dtype `canonicalize` casts to, broadcast to the call's
    shape, flattened and padded (with copies of the first point, whose results are dropped) to
    `_padded_size` points. The compiled kernel then depends on the model's options and the padded
    size only: calls with other shapes, or with other leaves batched, reuse it instead of
    compiling their own.
    """
    leaves, treedef = jax.tree_util.tree_flatten(args)
    dtype = np.dtype(_common_float_dtype(leaves))   # the one float dtype `canonicalize` casts to
    leaves = [np.asarray(leaf, dtype) for leaf in leaves]
    shape = np.broadcast_shapes(*[leaf.shape for leaf in leaves])
    size = math.prod(shape)
    if size > SMALL_BATCH or size == 0:
        return None
    padded = _padded_size(size)
    flat = [np.broadcast_to(leaf, shape).reshape(size) for leaf in leaves]
    flat = [np.concatenate([leaf, np.repeat(leaf[:1], padded - size)]) for leaf in flat]
    return jax.tree_util.tree_unflatten(treedef, flat), shape


def _small_batch_kernel(nodes: int, padded: tuple) -> StoredJit:
    """The kernel of a padded small batch (`_small_batch`): sequential up to `SEQUENTIAL_BATCH` lanes."""
    lanes = jax.tree_util.tree_leaves(padded)[0].shape[0]
    return _traction_map(nodes, small=True, sequential=lanes <= SEQUENTIAL_BATCH)


def _small_batch_map(nodes: int, args: tuple):
    """The traction of a small eager call, computed on its padded batch (`_small_batch`, by
    `_small_batch_kernel`); None for larger or empty calls."""
    batch = _small_batch(args)
    if batch is None:
        return None
    padded, shape = batch
    size = math.prod(shape)
    out = jax.device_get(_small_batch_kernel(nodes, padded)(*padded))
    return jax.tree_util.tree_map(lambda x: jnp.asarray(x[:size].reshape(shape + x.shape[1:])), out)


def prefetch_traction(wheel: Wheel, soil: Soil, load: ArrayLike, slip: ArrayLike, *,
                      model: Model | None = None, nodes: int = DEFAULT_NODES) -> None:
    """Start loading, in a background thread, the compiled kernel that `traction` with arguments
    of these shapes will run, so that a process loads the kernels it will need side by side.

    Args: as `traction` (their values do not matter, only their shapes, dtypes and the model's
    choices). Returns None. Nothing happens when the kernel store is off (the library on import;
    the scripts and the command line turn it on), or for calls of more than `SMALL_BATCH` points.
    A warm `flexwheel predict` (four model families) loads its kernels 0.3-0.5 s sooner
    (docs/performance.md, "Warm runs").
    """
    call = _small_batch_call(wheel, soil, load, slip, model, nodes)
    if call is not None:
        kernel, batch = call
        kernel.prefetch(*batch)


def traction_stored(wheel: Wheel, soil: Soil, load: ArrayLike, slip: ArrayLike, *,
                    model: Model | None = None, nodes: int = DEFAULT_NODES) -> bool:
    """Whether `traction` with arguments of these shapes would load its compiled kernel from the
    kernel store (`kernel_store.StoredJit.stored`: an earlier process on this machine compiled it
    with this process's compile settings), rather than trace and compile it.

    Args: as `traction` (their values do not matter, only their shapes, dtypes and the model's
    choices). Returns False when the kernel store is off and for calls of more than `SMALL_BATCH`
    points (not stored).
    """
    call = _small_batch_call(wheel, soil, load, slip, model, nodes)
    return call is not None and call[0].stored(*call[1])


def _small_batch_call(wheel, soil, load, slip, model, nodes):
    """(kernel, padded arguments) of an eager `traction` call of these arguments, or None for
    traced arguments and calls of more than `SMALL_BATCH` points (`prefetch_traction`,
    `traction_stored`)."""
    args = (wheel, soil, load, slip, as_model(model))
    batch = _small_batch(args) if is_concrete(*args) else None
    return None if batch is None else (_small_batch_kernel(nodes, batch[0]), batch[0])


def traction(wheel: Wheel, soil: Soil, load: ArrayLike, slip: ArrayLike, *,
             model: Model | None = None, nodes: int = DEFAULT_NODES, check: bool = True) -> Traction:
    """Traction performance of a wheel on soil at a load and slip.

    Args:
        wheel: the wheel (`Wheel`).
        soil: the soil (`Soil`).
        load: vertical wheel load W (N), > 0.
        slip: slip ratio i = 1 - v/(omega r) (-), in [0, 1).
        model: which equations (`Model`; default `Model()`: the source's flexible wheel with
            Lyasko sinkage, bulldozing and tread thrust, Eq. 1–36). `Model(contact="rigid")`
            is the rigid-rim baseline, `Model(contact="wong_reece")` the classical Wong–Reece
            wheel. Its coefficients (a0, a1, lug_effect) may be arrays: they broadcast.
        nodes: quadrature nodes on the front arc (static; rear and static arcs use
            `quadrature.segment_nodes`; the default 24 gives ~1e-11 of the load, docs/performance.md).
        check: in an eager call, raise `ValueError` for out-of-range inputs and for states
            the model cannot represent. Under `jit`/`vmap`/`grad` nothing is raised: the
            result's `status`/`valid` flag each lane, whose numbers are then finite placeholders.

    Returns:
        A `Traction`. Array inputs broadcast against each other and are mapped element-wise.
        An eager call of at most `SMALL_BATCH` (1024) points runs on a padded batch of 64, 128,
        ..., 1024 lanes, so eager calls of other shapes reuse one compiled kernel per model
        (the 64-lane one evaluates its points one after the other, `SEQUENTIAL_BATCH`).
    """
    model = as_model(model)
    args = (wheel, soil, as_input(load), as_input(slip), model)
    concrete = is_concrete(*args)
    eager = check and concrete
    if eager:
        validate_inputs(*args)
    small = _small_batch_map(nodes, args) if concrete else None
    result = _traction_map(nodes)(*args) if small is None else small
    if eager:
        st.raise_for_status(result.status, f"traction ({model.label})")
    return result
