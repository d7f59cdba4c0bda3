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

A mission problem (`Problem.mission`, `design.mission`) has its own quantities and rows
(`mission.mission_quantities`); its objective is minimised or maximised (f = -sense objective/S,
sense = +1 maximised, -1 minimised). The limit vector follows `Problem.limit_names`.

A robust problem (`Problem.uncertainty`, `design.robust`) carries its soil samples in
`DesignData.samples`: the quantities above (or a mission's) are evaluated at the nominal soil
(the plain limits' rows) and on every sample; the objective becomes the statistic over the
samples and the chance rows `chance[<quantity>]` follow the single-point (or mission) rows.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..kernel_store import StoredJit
from ..model import Model
from ..params import Soil, Wheel
from ..quadrature import DEFAULT_NODES
from ..traction import traction_point
from .mass import MassModel
from .mission import FIRST_SLIP_LIMIT, MISSION_OBJECTIVES, MissionData, mission_data, mission_quantities, mission_rows
from .problem import CHANCE_LIMITS, LIMITS, MISSION_CHANCE_LIMITS, OBJECTIVES, Problem
from .robust import SampleData, mission_sample_values, robust_functions, sample_data, sample_values

__all__ = ["DesignData", "ModelConfig", "prepare", "limit_rows", "problem_rows", "design_quantities",
           "mission_design_quantities", "sample_quantities", "mission_sample_quantities", "placeholders",
           "scaled_functions", "functions_and_jacobian", "stored_kernel"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class DesignData:
    """The traced numbers of a problem (one compiled kernel serves every problem of one shape).

    Attributes:
        lower, upper: bounds of (D m, B m, lam -); equal bounds fix a variable.
        soil: the soil. wheel: fixed wheel properties (its D, B, lam are replaced).
        load: per-wheel load W (N). slips: design slips (-), shape (n_slips,).
        limit_values: values of `Problem.limit_names` (SI); placeholders where unused.
        limit_mask: 1.0 where the limit applies, 0.0 where it does not (same order).
        objective_weights: one-hot over `OBJECTIVES` (or `MISSION_OBJECTIVES` for a mission).
        objective_scale: S (objective units), the objective's magnitude; f = -sense objective / S.
        mass: the `MassModel` when the problem uses one (else None; the function is static).
        model: the `fw.Model` (static choices in the tree structure, coefficients traced).
        objective_sense: +1 maximised, -1 minimised.
        mission: `MissionData` for a mission problem, else None.
        samples: `robust.SampleData` (soil samples, statistic, chance probabilities) for a robust
            problem, else None.
    """

    lower: Float[Array, "3"]
    upper: Float[Array, "3"]
    soil: Soil
    wheel: Wheel
    load: Float[Array, ""]
    slips: Float[Array, "n_slips"]
    limit_values: Float[Array, "limits"]
    limit_mask: Float[Array, "limits"]
    objective_weights: Float[Array, "3"]
    objective_scale: Float[Array, ""]
    mass: Optional[MassModel]
    model: Model
    objective_sense: Float[Array, ""] = 1.0
    mission: Optional[MissionData] = None
    samples: Optional[SampleData] = None

    def replace(self, **changes) -> "DesignData":
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Static (compile-time) part of a problem: quadrature nodes, custom mass function.

    (The `Model`'s static choices travel in `DesignData.model`'s tree structure.)
    """

    nodes: int = DEFAULT_NODES
    mass_fn: Optional[Callable] = None


def stored_kernel(fn: Callable, name: str, config: ModelConfig, static_key: tuple = (),
                  one_shot: bool = False) -> StoredJit:
    """`jax.jit(fn)` whose lowered kernels persist between processes (`kernel_store.StoredJit`), unless
    the problem's mass model is a Python function (its code is not part of the store's key: the
    kernel is then the plain `jax.jit`, and its `prefetch` does nothing). `one_shot`: as for
    `StoredJit`."""
    return StoredJit(fn, name, static_key=(config.nodes,) + tuple(static_key), store=config.mass_fn is None,
                     one_shot=one_shot)


def prepare(problem: Problem, objective_scale: float = 1.0, nodes: int = DEFAULT_NODES,
            dtype=None) -> tuple[DesignData, ModelConfig]:
    """Split a `Problem` into traced `DesignData` (in `dtype`, default float) and a static `ModelConfig`."""
    dtype = jnp.result_type(float) if dtype is None else dtype
    arr = lambda v: jnp.asarray(np.asarray(v, dtype=np.float64), dtype)
    cast = lambda tree: jax.tree_util.tree_map(arr, tree)
    names = problem.limit_names
    placeholder = {"gradeability": 0.0}      # a level-ground check where no gradeability limit is set
    values = [problem.limit_value(n) if problem.limit_value(n) is not None else placeholder.get(n, 1.0)
              for n in names]
    mask = [1.0 if problem.limit_value(n) is not None else 0.0 for n in names]
    kinds = OBJECTIVES if problem.mission is None else MISSION_OBJECTIVES
    weights = [1.0 if name == problem.objective else 0.0 for name in kinds]
    if isinstance(problem.mass_model, MassModel):
        mass, mass_fn = cast(problem.mass_model), None
    else:
        mass, mass_fn = None, problem.mass_model
    data = DesignData(
        lower=arr(problem.lower), upper=arr(problem.upper), soil=cast(problem.soil),
        wheel=cast(problem.wheel), load=arr(problem.load), slips=arr(problem.slips),
        limit_values=arr(values), limit_mask=arr(mask), objective_weights=arr(weights),
        objective_scale=arr(objective_scale), mass=mass, model=cast(problem.model),
        objective_sense=arr(problem.sense),
        mission=None if problem.mission is None else mission_data(problem.mission, arr),
        samples=None if problem.uncertainty is None else sample_data(problem, arr))
    return data, ModelConfig(nodes=nodes, mass_fn=mass_fn)


def limit_rows(n_slips: int, chance: bool = False) -> np.ndarray:
    """Index into the limit names of each constraint row: wheel_mass, sinkage x n_slips, deformation,
    torque x n_slips, then (`chance`, a robust problem) one row per `CHANCE_LIMITS` name."""
    rows = [0] + [1] * n_slips + [2] + [3] * n_slips
    return np.array(rows + (list(range(len(LIMITS), len(LIMITS) + len(CHANCE_LIMITS))) if chance else []))


def robust_mission_rows(n_conditions: int) -> np.ndarray:
    """`mission_rows`, then one row per `MISSION_CHANCE_LIMITS` name (a robust mission)."""
    first = FIRST_SLIP_LIMIT + n_conditions
    return np.array(mission_rows(n_conditions) + list(range(first, first + len(MISSION_CHANCE_LIMITS))))


def problem_rows(problem: Problem) -> np.ndarray:
    """Index into `problem.limit_names` of each constraint row (single-point or mission order)."""
    if problem.mission is None:
        return limit_rows(len(problem.slips), problem.uncertainty is not None)
    if problem.uncertainty is not None:
        return robust_mission_rows(len(problem.mission.conditions))
    return np.array(mission_rows(len(problem.mission.conditions)))


def design_quantities(x: Float[Array, "3"], data: DesignData, config: ModelConfig) -> dict[str, Array]:
    """Physical quantities of one design x = (D, B, lam) (see the module docstring; SI units)."""
    diameter, width, lam = x[0], x[1], x[2]
    wheel = data.wheel.replace(diameter=diameter, width=width, lam=lam)
    run = lambda slip: traction_point(wheel, data.soil, data.load, slip, data.model, config.nodes)
    if data.slips.shape[0] == 1:        # one slip: no batching pass over the model (tracing)
        tr = jax.tree_util.tree_map(lambda a: a[None], run(data.slips[0]))
    else:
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
        bulldozing_resistance_per_slip=tr.bulldozing_resistance,
        efficiency_per_slip=efficiency,
        valid=valid & (jnp.all(positive) | (data.objective_weights[2] == 0)),
        status=status,
    )


def mission_design_quantities(x: Float[Array, "3"], data: DesignData, config: ModelConfig) -> dict[str, Array]:
    """Quantities and raw constraint rows of one design of a mission problem (`mission.mission_quantities`)."""
    diameter, width, lam = x[0], x[1], x[2]
    wheel = data.wheel.replace(diameter=diameter, width=width, lam=lam)
    mass_fn = data.mass if config.mass_fn is None else config.mass_fn
    mass = jnp.asarray(mass_fn(diameter, width, lam), x.dtype)
    q = mission_quantities(wheel, data.soil, data.mission, data.limit_values, mass, data.model, config.nodes)
    q["wheel_mass"] = mass
    return q


def mission_sample_quantities(x: Float[Array, "3"], data: DesignData, config: ModelConfig, soils: Soil,
                              loads: Float[Array, " n"]) -> dict[str, Array]:
    """`mission_design_quantities` of one design on every soil sample (soils with fields of shape (n,);
    arrays with a leading sample axis) and its per-sample objective `objective`. `loads` (N) are
    level-ground wheel loads: the vehicle mass of sample i is m W_i / W (a load cov is payload uncertainty)."""
    def one(soil, load):
        vehicle = data.mission.vehicle
        mission = dataclasses.replace(data.mission, vehicle=vehicle.replace(mass=vehicle.mass * (load / data.load)))
        return mission_design_quantities(x, data.replace(soil=soil, mission=mission, samples=None), config)
    q = jax.vmap(one)(soils, loads)
    q["objective"] = q["objectives"] @ data.objective_weights
    return q


def sample_quantities(x: Float[Array, "3"], data: DesignData, config: ModelConfig, soils: Soil,
                      loads: Float[Array, " n"]) -> dict[str, Array]:
    """`design_quantities` of one design on every soil sample (soils with fields of shape (n,), loads N;
    arrays with a leading sample axis) and its per-sample objective `objective` (objective units)."""
    one = lambda soil, load: design_quantities(x, data.replace(soil=soil, load=load, samples=None), config)
    q = jax.vmap(one)(soils, loads)
    q["objective"] = sum(data.objective_weights[k] * q[name] for k, name in enumerate(OBJECTIVES))
    return q


def _nominal_and_samples(per_sample_quantities: Callable, data: DesignData) -> tuple[dict, dict]:
    """(nominal quantities, per-sample quantities) from `per_sample_quantities(soils, loads)` (a
    `sample_quantities` or `mission_sample_quantities`) with the nominal soil and load as one more lane
    before the samples: one graph to compile, not two. The nominal lane's `objective` is dropped."""
    prepend = lambda nominal, batch: jnp.concatenate([jnp.reshape(nominal, (1,)), batch])
    soils = jax.tree_util.tree_map(prepend, data.soil, data.samples.soils)
    both = per_sample_quantities(soils, prepend(data.load, data.samples.loads))
    q = jax.tree_util.tree_map(lambda a: a[0], both)
    q.pop("objective")
    return q, jax.tree_util.tree_map(lambda a: a[1:], both)


def _with_chance_rows(q: dict, raw, per_sample: dict, values: dict, first: int, kinds: tuple[str, ...],
                      data: DesignData):
    """(statistic, raw rows with the chance rows of `kinds` appended) of a robust problem; adds the
    `robust_functions` report quantities to q and its samples' validity to q["valid"]. `first` is the
    position of the first chance limit in the limit vector, `values` the per-sample limited quantities."""
    chance = data.limit_values[first:first + len(kinds)]
    statistic, chance_raw, robust = robust_functions(values, per_sample["valid"], per_sample["objective"],
                                                     data.samples, chance, kinds, data.load, data.objective_sense)
    samples_valid = robust.pop("samples_valid")
    q.update(robust, valid=q["valid"] & samples_valid)
    return statistic, jnp.concatenate([raw, chance_raw])


def _single_point_functions(x, data: DesignData, config: ModelConfig):
    """(objective, raw rows g, row indices, quantities) of a single-point problem, robust or not."""
    if data.samples is None:
        q = design_quantities(x, data, config)
    else:
        q, per_sample = _nominal_and_samples(
            lambda soils, loads: sample_quantities(x, data, config, soils, loads), data)
    objective = sum(data.objective_weights[k] * q[name] for k, name in enumerate(OBJECTIVES))
    values = jnp.concatenate([q["wheel_mass"][None], q["sinkage_per_slip"], q["deformation"][None],
                              q["torque_per_slip"]])
    rows = limit_rows(data.slips.shape[0])
    raw = values / data.limit_values[rows] - 1.0
    if data.samples is None:
        return objective, raw, rows, q
    objective, raw = _with_chance_rows(q, raw, per_sample, sample_values(per_sample), len(LIMITS), CHANCE_LIMITS,
                                       data)
    return objective, raw, limit_rows(data.slips.shape[0], True), q


def _mission_functions(x, data: DesignData, config: ModelConfig):
    """(objective, raw rows g, row indices, quantities) of a mission problem, robust or not."""
    count = data.mission.slopes.shape[0]
    if data.samples is None:
        q = mission_design_quantities(x, data, config)
    else:
        q, per_sample = _nominal_and_samples(
            lambda soils, loads: mission_sample_quantities(x, data, config, soils, loads), data)
    objective = jnp.dot(data.objective_weights, q.pop("objectives"))
    raw = q.pop("rows")
    if data.samples is None:
        return objective, raw, np.array(mission_rows(count)), q
    objective, raw = _with_chance_rows(q, raw, per_sample, mission_sample_values(per_sample),
                                       FIRST_SLIP_LIMIT + count, MISSION_CHANCE_LIMITS, data)
    return objective, raw, robust_mission_rows(count), q


def scaled_functions(z: Float[Array, "3"], data: DesignData, config: ModelConfig):
    """(F, quantities): F = [f, g_1..g_m] of the scaled problem at z in [0, 1]^3 (module docstring)."""
    x = data.lower + (data.upper - data.lower) * z
    if data.mission is None:
        objective, raw, rows, q = _single_point_functions(x, data, config)
    else:
        objective, raw, rows, q = _mission_functions(x, data, config)
    q["objective"] = objective
    f = -data.objective_sense * objective / data.objective_scale
    g = jnp.where(data.limit_mask[rows] > 0, raw, -1.0)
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




def placeholders(data: DesignData, config: ModelConfig) -> tuple[Array, Array, dict[str, Array]]:
    """Zero (F, J, quantities) with the structure `functions_and_jacobian` returns (for loop carries).

    The shapes come from the values alone (`scaled_functions`; J is F's rows by the 3 design
    variables): tracing the Jacobian here as well would trace the model's forward-mode pass a
    second time, beside the optimiser loop's own (docs/performance.md, "Tracing the optimiser's
    kernel")."""
    z = jnp.zeros((3,), data.lower.dtype)
    F, q = jax.eval_shape(lambda zz: scaled_functions(zz, data, config), z)
    zeros = lambda s: jnp.zeros(s.shape, s.dtype)
    return zeros(F), jnp.zeros(F.shape + z.shape, F.dtype), jax.tree_util.tree_map(zeros, q)


def _with_value(z, data, config):
    F, q = scaled_functions(z, data, config)
    return F, (F, q)
