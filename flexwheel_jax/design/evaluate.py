"""Design functions: objective and limits of a wheel design, from `fw.traction_point`.

For a design x = (D, B, lam) (m, m, -) on the problem's soil under its load W (N), at each
design slip i_s (traction per slip through `traction_point`, traceable and never raising):

    drawbar_pull             = mean_s DP_s                              (N)
    drawbar_pull_coefficient = mean_s DP_s / W                          (-)
    tractive_efficiency      = mean_s DP_s (1 - i_s) r / T_s,  r = D/2  (-)
    wheel_mass               = mass_model(D, B, lam)                    (kg)
    sinkage_s = z'_s (m),  deformation = d (m),  torque_s = T_s (N m)

The optimiser works in scaled coordinates z in [0, 1]^3, x = lower + (upper - lower) z,
and on the scaled functions

    f(z)   = -objective / S                    (S: objective scale, |objective| at the starts)
    g_j(z) = c_j / L_j - 1 <= 0                (one row per limit and slip; -1 if disabled)

rows: wheel_mass, sinkage at each slip, deformation, torque at each slip. Designs the model
cannot represent (any slip with status != 0) are flagged `valid = False`; their numbers are
finite placeholders that callers mask out.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..model import Model
from ..params import Soil, Wheel
from ..quadrature import DEFAULT_NODES
from ..traction import traction_point
from .mass import MassModel
from .problem import LIMITS, OBJECTIVES, Problem

__all__ = ["DesignData", "ModelConfig", "prepare", "limit_rows", "design_quantities", "placeholders",
           "scaled_functions", "functions_and_jacobian"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DesignData:
    """The traced numbers of a problem (one compiled kernel serves every problem of one shape).

    Attributes:
        lower, upper: bounds of (D m, B m, lam -); equal bounds fix a variable.
        soil: the soil. wheel: fixed wheel properties (its D, B, lam are replaced).
        load: per-wheel load W (N). slips: design slips (-), shape (n_slips,).
        limit_values: (wheel_mass kg, sinkage m, deformation m, torque N m); 1 where unused.
        limit_mask: 1.0 where the limit applies, 0.0 where it does not (same order).
        objective_weights: one-hot over `OBJECTIVES`.
        objective_scale: S (objective units), the objective's magnitude; f = -objective / S.
        mass: the `MassModel` when the problem uses one (else None; the function is static).
        model: the `fw.Model` (static choices in the tree structure, coefficients traced).
    """

    lower: Float[Array, "3"]
    upper: Float[Array, "3"]
    soil: Soil
    wheel: Wheel
    load: Float[Array, ""]
    slips: Float[Array, "n_slips"]
    limit_values: Float[Array, "4"]
    limit_mask: Float[Array, "4"]
    objective_weights: Float[Array, "3"]
    objective_scale: Float[Array, ""]
    mass: Optional[MassModel]
    model: Model

    def replace(self, **changes) -> "DesignData":
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Static (compile-time) part of a problem: quadrature nodes, custom mass function.

    (The `Model`'s static choices travel in `DesignData.model`'s tree structure.)
    """

    nodes: int = DEFAULT_NODES
    mass_fn: Optional[Callable] = None


def prepare(problem: Problem, objective_scale: float = 1.0, nodes: int = DEFAULT_NODES,
            dtype=None) -> tuple[DesignData, ModelConfig]:
    """Split a `Problem` into traced `DesignData` (in `dtype`, default float) and a static `ModelConfig`."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    arr = lambda v: jnp.asarray(np.asarray(v, dtype=np.float64), dtype)
    cast = lambda tree: jax.tree_util.tree_map(arr, tree)
    values = [problem.limits.get(name, 1.0) for name in LIMITS]
    mask = [1.0 if name in problem.limits else 0.0 for name in LIMITS]
    weights = [1.0 if name == problem.objective else 0.0 for name in OBJECTIVES]
    if isinstance(problem.mass_model, MassModel):
        mass, mass_fn = cast(problem.mass_model), None
    else:
        mass, mass_fn = None, problem.mass_model
    data = DesignData(
        lower=arr(problem.lower), upper=arr(problem.upper), soil=cast(problem.soil),
        wheel=cast(problem.wheel), load=arr(problem.load), slips=arr(problem.slips),
        limit_values=arr(values), limit_mask=arr(mask), objective_weights=arr(weights),
        objective_scale=arr(objective_scale), mass=mass, model=cast(problem.model))
    return data, ModelConfig(nodes=nodes, mass_fn=mass_fn)


def limit_rows(n_slips: int) -> np.ndarray:
    """Index into `LIMITS` of each constraint row: wheel_mass, sinkage x n_slips, deformation, torque x n_slips."""
    return np.array([0] + [1] * n_slips + [2] + [3] * n_slips)


def design_quantities(x: Float[Array, "3"], data: DesignData, config: ModelConfig) -> dict[str, Array]:
    """Physical quantities of one design x = (D, B, lam) (see the module docstring; SI units)."""
    diameter, width, lam = x[0], x[1], x[2]
    wheel = data.wheel.replace(diameter=diameter, width=width, lam=lam)
    run = lambda slip: traction_point(wheel, data.soil, data.load, slip, data.model, config.nodes)
    tr = jax.vmap(run)(data.slips)
    valid = jnp.all(tr.status == 0)
    status = jnp.bitwise_or.reduce(tr.status).astype(jnp.int32)
    radius = 0.5 * diameter
    positive = tr.torque > 0
    efficiency = jnp.where(positive, tr.drawbar_pull * (1.0 - data.slips) * radius
                           / jnp.where(positive, tr.torque, 1.0), 0.0)
    mass_fn = data.mass if config.mass_fn is None else config.mass_fn
    mass = jnp.asarray(mass_fn(diameter, width, lam), x.dtype)
    return dict(
        drawbar_pull=jnp.mean(tr.drawbar_pull),
        drawbar_pull_coefficient=jnp.mean(tr.drawbar_pull) / data.load,
        tractive_efficiency=jnp.mean(efficiency),
        wheel_mass=mass,
        deformation=tr.deformation[0],
        sinkage_per_slip=tr.sinkage,
        torque_per_slip=tr.torque,
        drawbar_pull_per_slip=tr.drawbar_pull,
        efficiency_per_slip=efficiency,
        valid=valid & (jnp.all(positive) | (data.objective_weights[2] == 0)),
        status=status,
    )


def scaled_functions(z: Float[Array, "3"], data: DesignData, config: ModelConfig):
    """(F, quantities): F = [f, g_1..g_m] of the scaled problem at z in [0, 1]^3 (module docstring)."""
    x = data.lower + (data.upper - data.lower) * z
    q = design_quantities(x, data, config)
    objective = sum(data.objective_weights[k] * q[name] for k, name in enumerate(OBJECTIVES))
    q["objective"] = objective
    f = -objective / data.objective_scale
    n = data.slips.shape[0]
    values = jnp.concatenate([q["wheel_mass"][None], q["sinkage_per_slip"], q["deformation"][None],
                              q["torque_per_slip"]])
    rows = limit_rows(n)
    limit = data.limit_values[rows]
    mask = data.limit_mask[rows]
    g = jnp.where(mask > 0, values / limit - 1.0, -1.0)
    return jnp.concatenate([f[None], g]), q


def functions_and_jacobian(z: Float[Array, "3"], data: DesignData, config: ModelConfig):
    """(F, J, quantities) with J = dF/dz (forward mode, 3 tangents through the implicit sinkage solve).

    Non-finite entries (only possible on invalid designs) are replaced by 0 and the design
    is flagged invalid, so no NaN ever reaches the optimiser.
    """
    jac, (F, q) = jax.jacfwd(lambda zz: _with_value(zz, data, config), has_aux=True)(z)
    finite = jnp.all(jnp.isfinite(F)) & jnp.all(jnp.isfinite(jac))
    q = dict(q, valid=q["valid"] & finite)
    F = jnp.where(jnp.isfinite(F), F, 0.0)
    jac = jnp.where(jnp.isfinite(jac), jac, 0.0)
    return F, jac, q


_SCALARS = ("objective", "drawbar_pull", "drawbar_pull_coefficient", "tractive_efficiency", "wheel_mass",
            "deformation")
_PER_SLIP = ("sinkage_per_slip", "torque_per_slip", "drawbar_pull_per_slip", "efficiency_per_slip")


def placeholders(n_slips: int, dtype) -> tuple[Array, Array, dict[str, Array]]:
    """Zero (F, J, quantities) with the structure `functions_and_jacobian` returns (for loop carries)."""
    m = 1 + len(limit_rows(n_slips))
    q = {k: jnp.zeros((), dtype) for k in _SCALARS}
    q.update({k: jnp.zeros((n_slips,), dtype) for k in _PER_SLIP})
    q["valid"] = jnp.asarray(False)
    q["status"] = jnp.zeros((), jnp.int32)
    return jnp.zeros((m,), dtype), jnp.zeros((m, 3), dtype), q


def _with_value(z, data, config):
    F, q = scaled_functions(z, data, config)
    return F, (F, q)
