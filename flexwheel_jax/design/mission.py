"""Mission problems: a rover (mass, wheel count, drive efficiency) in a set of conditions.

With a mission the per-wheel loads come from the vehicle and each condition (slope alpha,
tow T_w; `flexwheel_jax.vehicle`):

    W_c = m g cos(alpha_c) / N,   F_c = (m g sin(alpha_c) + T_w,c) / N            (N per wheel)
    i*_c  operating slip: the smallest i with DP(i; W_c) = F_c  (`fw.operating_point`)
    e_c = N T(i*_c) / (r (1 - i*_c) eta)                                            (J/m)

Quantities of a design x = (D, B, lam) (m, m, -):

    mission_energy    E = sum_c s_c e_c, shares s_c normalised to sum 1          (J/m; Wh/km = J/m / 3.6)
    total_wheel_mass  M = N m_wheel(D, B, lam)                                    (kg)
    gradeability      alpha_max at the gradeability slip i_g (`fw.gradeability`)  (rad)

Limits (rows g_j <= 0 of the scaled problem):

    wheel_mass, sinkage_c, deformation_c, torque_c, mission_energy   g = value / L - 1
    gradeability (lower limit alpha_L)     g = (m g sin(alpha_L) / N - DP(i_g; m g cos(alpha_L) / N)) / (m g / N)
    slip_limit[c] (operating slip <= L_c)  g = (F_c - DP(L_c; W_c)) / W_c

The last two are smooth forms of alpha_max >= alpha_L and i*_c <= L_c: where DP(L_c; W_c) >= F_c
the smallest root of DP = F_c lies at or below L_c, and where the vehicle delivers the pull of
alpha_L at i_g the climb residual is <= 0 there (alpha_max >= alpha_L when the residual first
changes sign above alpha_L, as it does for every model here). Unlike the roots, these rows stay
smooth and informative where a condition stalls, so a stalled design is an unmet limit, not a crash.

A design is valid when every traction it uses has status 0 apart from the vehicle's own
flags (STALLED: the slip-limit row is then violated; NO_DRIVE_NEEDED: i* = 0 and the energy is
that of rolling at zero slip; LEVEL_GROUND_FAILS, GRADE_LIMIT: alpha_max is 0 or 45 deg).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .. import status as st
from ..traction import traction_point
from ..vehicle import (JOULES_PER_METRE_PER_WH_PER_KM, MAX_SLOPE, Vehicle, VehicleRoot, energy_per_distance,
                       solve_vehicle_root, wheel_load)
from .schema import ProblemError

__all__ = ["MissionCondition", "Mission", "MissionData", "MISSION_OBJECTIVES", "MISSION_LIMITS",
           "OBJECTIVE_SENSE", "mission_data", "mission_quantities", "mission_rows", "SLIP_MAX",
           "VEHICLE_FLAGS"]

#: Largest slip of the operating-point search (-).
SLIP_MAX = 0.95
#: Objectives of a mission problem (SI units: J/m, kg, rad).
MISSION_OBJECTIVES = ("mission_energy", "total_wheel_mass", "gradeability")
#: +1 maximised, -1 minimised.
OBJECTIVE_SENSE = {"mission_energy": -1.0, "total_wheel_mass": -1.0, "gradeability": 1.0,
                   "drawbar_pull": 1.0, "drawbar_pull_coefficient": 1.0, "tractive_efficiency": 1.0}
#: Limits a mission adds to the single-point ones (gradeability is a lower limit).
MISSION_LIMITS = ("gradeability", "mission_energy")
#: The vehicle's own flags: informative, not a reason to reject a design.
VEHICLE_FLAGS = st.STALLED | st.NO_DRIVE_NEEDED | st.LEVEL_GROUND_FAILS | st.GRADE_LIMIT


@dataclasses.dataclass(frozen=True)
class MissionCondition:
    """One operating condition of a mission (SI units).

    Attributes:
        name: label used in reports and limit names (`slip_limit[name]`).
        slope: alpha (rad, uphill > 0), in [0, pi/2).
        tow: T_w (N), an extra drawbar load on the whole vehicle, >= 0.
        share: fraction of the mission distance (energy weight); None for an equal share.
        slip_limit: the operating slip may not exceed this (-), in (0, 0.95].
    """

    name: str
    slope: float = 0.0
    tow: float = 0.0
    share: Optional[float] = None
    slip_limit: float = SLIP_MAX


@dataclasses.dataclass(frozen=True)
class Mission:
    """A rover and its conditions.

    Attributes:
        vehicle: `fw.Vehicle` (mass kg, wheel_count, drive_efficiency).
        conditions: one or more `MissionCondition`s (names unique).
        gradeability_slip: i_g (-), the slip at which gradeability is measured.
    """

    vehicle: Vehicle
    conditions: tuple
    gradeability_slip: float = 0.4

    def __post_init__(self):
        conditions = tuple(self.conditions)
        if not conditions:
            raise ProblemError("Mission: give at least one condition")
        names = [c.name for c in conditions]
        if len(set(names)) != len(names):
            raise ProblemError(f"Mission: condition names must be unique, got {names}")
        for c in conditions:
            if not (0.0 <= c.slope < 0.5 * math.pi):
                raise ProblemError(f"Mission: condition {c.name!r}: slope {c.slope:g} rad is outside [0, pi/2)")
            if not (math.isfinite(c.tow) and c.tow >= 0.0):
                raise ProblemError(f"Mission: condition {c.name!r}: tow {c.tow:g} N must be >= 0")
            if not (0.0 < c.slip_limit <= SLIP_MAX):
                raise ProblemError(f"Mission: condition {c.name!r}: slip_limit {c.slip_limit:g} is outside (0, {SLIP_MAX}]")
            if c.share is not None and not (math.isfinite(c.share) and c.share >= 0.0):
                raise ProblemError(f"Mission: condition {c.name!r}: share {c.share:g} must be >= 0")
        given = [c.share for c in conditions if c.share is not None]
        if given and len(given) != len(conditions):
            raise ProblemError("Mission: give a share for every condition or for none (equal shares)")
        if given and sum(given) <= 0.0:
            raise ProblemError("Mission: the shares sum to 0; at least one condition needs a positive share")
        if not (0.0 < self.gradeability_slip < 1.0):
            raise ProblemError(f"Mission: gradeability_slip {self.gradeability_slip:g} is outside (0, 1)")
        if not (float(self.vehicle.mass) > 0.0 and 0.0 < float(self.vehicle.drive_efficiency) <= 1.0
                and self.vehicle.wheel_count >= 1):
            raise ProblemError("Mission: the vehicle needs mass > 0 kg, wheel_count >= 1 and drive_efficiency in (0, 1]")
        object.__setattr__(self, "conditions", conditions)

    @property
    def shares(self) -> tuple[float, ...]:
        """Distance fractions s_c (sum 1)."""
        raw = [1.0 if c.share is None else float(c.share) for c in self.conditions]
        total = sum(raw)
        return tuple(s / total for s in raw)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.conditions)

    @property
    def limit_names(self) -> tuple[str, ...]:
        """The per-condition slip-limit names, `slip_limit[<name>]`."""
        return tuple(f"slip_limit[{c.name}]" for c in self.conditions)

    def level_load(self, gravity: float) -> float:
        """m g / N (N per wheel on level ground)."""
        return float(self.vehicle.mass) * gravity / self.vehicle.wheel_count


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MissionData:
    """Traced numbers of a mission: the vehicle and the conditions as arrays of shape (n_conditions,)."""

    vehicle: Vehicle
    slopes: Float[Array, "c"]
    tows: Float[Array, "c"]
    shares: Float[Array, "c"]
    gradeability_slip: Float[Array, ""]


def mission_data(mission: Mission, arr) -> MissionData:
    """The traced `MissionData` of a `Mission` (`arr` casts a number or list to the working dtype)."""
    vehicle = Vehicle(mass=arr(float(mission.vehicle.mass)), wheel_count=mission.vehicle.wheel_count,
                      drive_efficiency=arr(float(mission.vehicle.drive_efficiency)))
    return MissionData(vehicle=vehicle, slopes=arr([c.slope for c in mission.conditions]),
                       tows=arr([c.tow for c in mission.conditions]), shares=arr(mission.shares),
                       gradeability_slip=arr(mission.gradeability_slip))


#: Positions in a mission's limit vector (`Problem.limit_names`): wheel_mass, sinkage, deformation,
#: torque (0-3, the single-point `LIMITS`), gradeability, mission_energy, then slip_limit[c] per condition.
GRADEABILITY_LIMIT, ENERGY_LIMIT, FIRST_SLIP_LIMIT = 4, 5, 6


def mission_rows(n_conditions: int) -> list[int]:
    """Index into the problem's limit names of each constraint row (module docstring order)."""
    c = n_conditions
    return ([0] + [1] * c + [2] * c + [3] * c + [GRADEABILITY_LIMIT, ENERGY_LIMIT]
            + [FIRST_SLIP_LIMIT + k for k in range(c)])


def mission_quantities(wheel, soil, mission: MissionData, limit_values, mass, model, nodes) -> dict[str, Array]:
    """Quantities and constraint rows of one design (module docstring; SI units, traceable).

    Args:
        wheel: the design's `Wheel`. soil: the soil. mission: `MissionData`.
        limit_values: values of the problem's limits (mission_rows order of names; SI).
        mass: wheel mass (kg). model, nodes: the traction model and quadrature setting.

    Returns a dict with `objectives` (mission_energy J/m, total_wheel_mass kg, gradeability rad),
    `rows` (the g_j before masking), per-condition arrays and `valid`, `status`.
    """
    vehicle = mission.vehicle
    count = mission.slopes.shape[0]
    dtype = mission.slopes.dtype
    # One vmapped root solve: the operating slip of every condition, then the gradeability.
    grade = jnp.arange(count + 1) == count
    roots = VehicleRoot(grade=grade, slope=jnp.append(mission.slopes, 0.0), tow=jnp.append(mission.tows, 0.0),
                        slip=jnp.full((count + 1,), mission.gradeability_slip, dtype),
                        upper=jnp.where(grade, MAX_SLOPE, SLIP_MAX).astype(dtype))
    unknown, loads, slips, pulls, root_flags = jax.vmap(
        lambda root: solve_vehicle_root(wheel, soil, vehicle, root, model, nodes))(roots)

    # One vmapped traction: at the roots, at each slip limit on its slope, at i_g on the slope limit.
    slip_limits = limit_values[FIRST_SLIP_LIMIT:FIRST_SLIP_LIMIT + count]
    slope_limit = limit_values[GRADEABILITY_LIMIT]
    check_loads = wheel_load(vehicle, soil, jnp.append(mission.slopes, slope_limit))
    check_slips = jnp.append(slip_limits, mission.gradeability_slip)
    tr = jax.vmap(lambda load, slip: traction_point(wheel, soil, load, slip, model, nodes))(
        jnp.concatenate([loads, check_loads]), jnp.concatenate([slips, check_slips]))
    at = lambda k: jax.tree_util.tree_map(lambda a: a[k], tr)
    point = at(slice(0, count))
    checks = at(slice(count + 1, None))
    point_status = root_flags[:count] | point.status
    grade_status = root_flags[count] | tr.status[count]
    point_energy = energy_per_distance(vehicle, wheel, point.torque, slips[:count])
    level_load = vehicle.mass * soil.gravity / vehicle.wheel_count
    slip_rows = (pulls[:count] - checks.drawbar_pull[:count]) / loads[:count]
    grade_row = (level_load * jnp.sin(slope_limit) - checks.drawbar_pull[count]) / level_load

    energy = jnp.sum(mission.shares * point_energy)
    total_mass = vehicle.wheel_count * mass
    ratio = lambda value, limit: value / limit - 1.0
    rows = jnp.concatenate([
        ratio(mass, limit_values[0])[None], ratio(point.sinkage, limit_values[1]),
        ratio(point.deformation, limit_values[2]), ratio(point.torque, limit_values[3]),
        grade_row[None], ratio(energy, limit_values[ENERGY_LIMIT])[None], slip_rows])
    flags = jnp.bitwise_or.reduce(point_status) | grade_status | jnp.bitwise_or.reduce(checks.status)
    valid = (flags & ~VEHICLE_FLAGS) == 0
    return dict(
        objectives=jnp.stack([energy, total_mass, unknown[count]]), rows=rows, valid=valid,
        status=flags.astype(jnp.int32), mission_energy=energy, total_wheel_mass=total_mass,
        gradeability=unknown[count], gradeability_status=grade_status, operating_slip=slips[:count],
        condition_load=loads[:count], required_pull=pulls[:count], condition_sinkage=point.sinkage,
        condition_torque=point.torque, condition_deformation=point.deformation,
        condition_drawbar_pull=point.drawbar_pull, condition_energy=point_energy,
        condition_status=point_status)


def wh_per_km(joules_per_metre) -> float:
    """J/m -> Wh/km (1 Wh/km = 3.6 J/m)."""
    return float(joules_per_metre) / JOULES_PER_METRE_PER_WH_PER_KM
