"""Vehicle mechanics over `traction`: operating slip, gradeability, energy per distance.

A vehicle of mass m (kg) on N equal wheels, with a drive efficiency eta (motor and gearbox),
on a soil whose gravity is g, in a condition (slope alpha, tow T_w). Per wheel:

    normal load     W_alpha = m g cos(alpha) / N                                   (N)
    required pull   F_alpha = (m g sin(alpha) + T_w) / N                           (N)
    operating slip  i* = the smallest i in [0, slip_max] with DP(i; W_alpha) = F_alpha
    gradeability    alpha_max = the smallest alpha in [0, 45 deg] with
                    DP(i_g; m g cos(alpha)/N) = m g sin(alpha)/N     (the vehicle alone, no tow)
    energy          e = N T(i*) / (r (1 - i*) eta)   (J/m; 1 Wh/km = 3.6 J/m)

(wheel speed omega = v / (r (1 - i*)), traction power N T omega / eta.) Both roots are
bracketed by scanning the residual on a grid (`SCAN_POINTS` slips or slopes, `scan_grid`) for its
first sign change and then solved by `roots.increasing_root` on that interval, from the zero of
the cubic through the four nearest grid values; derivatives of the
root and of everything evaluated there come from the implicit function theorem
(`jax.lax.custom_root`), never from the iterations.

Flags (bits of `flexwheel_jax.status`, per lane): STALLED (DP < F_alpha at every slip up to
slip_max: the wheels cannot deliver the pull), NO_DRIVE_NEEDED (DP(0) >= F_alpha: i* = 0; the
source's model gives DP(0) > 0 because its shear displacement is positive at zero slip, so
on level ground without tow it has no positive operating slip, and its energy is then that
of rolling at i = 0), LEVEL_GROUND_FAILS (gradeability: even alpha = 0 is not climbed at
i_g), GRADE_LIMIT (45 deg is climbed: alpha_max is reported as 45 deg), plus every flag of
the traction at the root.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from . import status as st
from .model import Model, as_model
from .params import Soil, Wheel, _check_field, _in_range, _is_concrete, _Range
from .quadrature import DEFAULT_NODES
from .roots import _tangent_solve, increasing_root
from .traction import Traction, traction_point

__all__ = ["Vehicle", "Condition", "OperatingPoint", "Gradeability", "VehicleRoot", "SCAN_POINTS", "MAX_SLOPE",
           "VEHICLE_RANGES", "validate_vehicle", "vehicle_in_range", "solve_vehicle_root", "scan_grid",
           "wheel_load", "required_pull", "operating_point", "gradeability", "energy_per_distance",
           "JOULES_PER_METRE_PER_WH_PER_KM"]

#: Grid points of the bracket scan (slip or slope; `scan_grid`).
SCAN_POINTS = 24
#: Largest slope of the gradeability search (rad): 45 deg.
MAX_SLOPE = 0.25 * math.pi
#: 1 Wh/km = 3600 J / 1000 m = 3.6 J/m.
JOULES_PER_METRE_PER_WH_PER_KM = 3.6


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Vehicle:
    """A rover: its mass, its number of driven wheels (which share the load equally), its drive efficiency.

    Attributes:
        mass: vehicle mass m (kg).
        wheel_count: number of wheels N (static integer).
        drive_efficiency: motor and gearbox efficiency eta in (0, 1] (-), for energy only.
    """

    mass: ArrayLike
    wheel_count: int = dataclasses.field(default=6, metadata=dict(static=True))
    drive_efficiency: ArrayLike = 1.0

    def replace(self, **changes) -> "Vehicle":
        return dataclasses.replace(self, **changes)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Condition:
    """An operating condition: slope alpha (rad, uphill > 0) and tow T_w (N, an extra drawbar load on the vehicle)."""

    slope: ArrayLike = 0.0
    tow: ArrayLike = 0.0

    def replace(self, **changes) -> "Condition":
        return dataclasses.replace(self, **changes)


#: Valid ranges (low, high, low closed, high closed, unit) of the vehicle's and the condition's
#: inputs and of the slips that bound or set its roots. A slope beyond +-90 deg leaves no normal
#: load (W = m g cos(alpha) / N <= 0); a negative slope is downhill, a negative tow a push.
VEHICLE_RANGES: dict[str, _Range] = {
    "Vehicle.mass": (0.0, math.inf, False, False, "kg"),
    "Vehicle.drive_efficiency": (0.0, 1.0, False, True, "-"),
    "Condition.slope": (-0.5 * math.pi, 0.5 * math.pi, False, False, "rad"),
    "Condition.tow": (-math.inf, math.inf, False, False, "N"),
    "slip_max": (0.0, 1.0, False, False, "-"),
    "slip": (0.0, 1.0, True, False, "-"),
}


def _vehicle_values(vehicle: Vehicle, condition: Condition | None, slip_max, slip) -> dict:
    values = {"Vehicle.mass": vehicle.mass, "Vehicle.drive_efficiency": vehicle.drive_efficiency}
    if condition is not None:
        values.update({"Condition.slope": condition.slope, "Condition.tow": condition.tow})
    values.update({name: v for name, v in (("slip_max", slip_max), ("slip", slip)) if v is not None})
    return values


def validate_vehicle(vehicle: Vehicle, condition: Condition | None = None, slip_max=None, slip=None) -> None:
    """Raise `ValueError` naming the field, its value and its valid range (`VEHICLE_RANGES`) for a
    concrete (non-traced) input of `operating_point` or `gradeability`; `wheel_count` (static)
    must be an integer >= 1 always. Traced values are flagged per lane by `vehicle_in_range`."""
    count = vehicle.wheel_count
    if isinstance(count, bool) or not isinstance(count, numbers.Integral) or count < 1:
        raise ValueError(f"Vehicle.wheel_count = {count!r} must be an integer >= 1")
    for name, value in _vehicle_values(vehicle, condition, slip_max, slip).items():
        if _is_concrete(value):
            _check_field("", name, value, VEHICLE_RANGES[name])


def vehicle_in_range(vehicle: Vehicle, condition: Condition | None = None, slip_max=None, slip=None) -> Array:
    """Per-lane boolean (traceable): every input of `validate_vehicle` finite and inside its range."""
    checks = [jnp.isfinite(v) & _in_range(v, VEHICLE_RANGES[name])
              for name, v in _vehicle_values(vehicle, condition, slip_max, slip).items()]
    return jnp.all(jnp.stack(jnp.broadcast_arrays(*checks)), axis=0)


def wheel_load(vehicle: Vehicle, soil: Soil, slope) -> Array:
    """W_alpha = m g cos(alpha) / N (N), the normal load per wheel on a slope alpha (rad)."""
    return vehicle.mass * soil.gravity * jnp.cos(slope) / vehicle.wheel_count


def required_pull(vehicle: Vehicle, soil: Soil, condition: Condition) -> Array:
    """F_alpha = (m g sin(alpha) + T_w) / N (N), the drawbar pull each wheel must deliver."""
    return (vehicle.mass * soil.gravity * jnp.sin(condition.slope) + condition.tow) / vehicle.wheel_count


def energy_per_distance(vehicle: Vehicle, wheel: Wheel, torque, slip) -> Array:
    """e = N T / (r (1 - i) eta) (J/m): traction energy per distance travelled."""
    return vehicle.wheel_count * torque / (wheel.radius * (1.0 - slip) * vehicle.drive_efficiency)


class OperatingPoint(NamedTuple):
    """The operating point of a vehicle in a condition (arrays, SI units).

    Attributes:
        slip: operating slip i* (-). traction: the `Traction` of one wheel there.
        load: W_alpha (N per wheel). required_pull: F_alpha (N per wheel).
        energy: e (J/m); `energy / JOULES_PER_METRE_PER_WH_PER_KM` is in Wh/km.
        status: flags (module docstring), 0 where the point is a regular root.
    """

    slip: Array
    traction: Traction
    load: Array
    required_pull: Array
    energy: Array
    status: Array

    @property
    def valid(self) -> Array:
        return self.status == 0


class Gradeability(NamedTuple):
    """The steepest slope the vehicle climbs at the gradeability slip (arrays).

    Attributes:
        slope: alpha_max (rad). traction: the `Traction` of one wheel there. status: flags.
    """

    slope: Array
    traction: Traction
    status: Array

    @property
    def valid(self) -> Array:
        return self.status == 0


def _inverse_cubic_guess(grid: Array, values: Array, index, secant) -> Array:
    """Start of the Newton iteration: the zero of the cubic x(R) through the four grid points
    around the bracket [grid[index], grid[index + 1]] (inverse interpolation, Lagrange form),
    where the residual increases over them and that zero lies inside the bracket; else `secant`.

    Its error is of the fourth order in the grid spacing (the secant's, of the second): on 14
    random designs of the default mission it leaves the Newton iteration at most two residual
    evaluations instead of five (docs/mission.md). Only the start changes: the root is the same
    safeguarded iteration's.

    Args: grid (P,), the scan's points (the unknown's unit: - for a slip, rad for a slope);
    values (P,), the dimensionless residual there; index, the bracket's lower grid index;
    secant, the fallback start (the unknown's unit).
    """
    if grid.shape[0] < 4:
        return secant
    first = jnp.clip(index - 1, 0, grid.shape[0] - 4)
    xs = jax.lax.dynamic_slice(grid, (first,), (4,))
    rs = jax.lax.dynamic_slice(values, (first,), (4,))
    increasing = jnp.all(rs[1:] > rs[:-1])
    guess = jnp.zeros_like(secant)
    for j in range(4):
        weight = jnp.ones_like(secant)
        for m in range(4):
            if m != j:
                weight = weight * rs[m] / jnp.where(increasing, rs[m] - rs[j], 1.0)
        guess = guess + weight * xs[j]
    inside = increasing & (guess > grid[index]) & (guess < grid[index + 1])
    return jnp.where(inside, guess, secant)


def _scan_root(residual, grid: Array):
    """Smallest root of an (eventually) increasing residual on [grid[0], grid[-1]] (implicit derivative).

    Inside the `custom_root` solve (so never differentiated) the residual is evaluated on the
    grid; the first interval where it goes from < 0 to >= 0 brackets the root, which
    `increasing_root` then solves from `_inverse_cubic_guess` (the secant where that is not
    usable). Returns (root, at_start, found,
    converged): at_start where residual(grid[0]) >= 0 (root = grid[0]), found where some
    interval changes sign (else root = grid[-1]). Those two kinds of lane are not roots, so
    their derivative is zero (double `where`), not the implicit-function one.
    """
    def solve(f, x0):
        values = jax.vmap(f)(grid)
        negative = values < 0
        crossing = negative[:-1] & ~negative[1:]
        at_start = ~negative[0]
        found = jnp.any(crossing) & ~at_start
        index = jnp.argmax(crossing)
        lower, upper = grid[index], grid[index + 1]
        low_value, high_value = values[index], values[index + 1]
        secant = lower - low_value * (upper - lower) / jnp.where(found, high_value - low_value, 1.0)
        guess = _inverse_cubic_guess(grid, values, index, secant)
        upper = jnp.where(found, upper, lower)       # no bracket: an empty one, one solver step
        # The residual is dimensionless (pull over load, O(1)): at |residual| <= 64 eps it is at its
        # rounding level (quadrature sums), where Newton steps only bounce; accept the iterate there.
        # A Newton step below sqrt(eps) |x| leaves the next iterate exact to ~eps |x| (quadratic
        # convergence): it is accepted without one more evaluation to confirm it (a bracket that
        # bisection narrows to sqrt(eps) |x| ends the iteration too).
        eps = float(jnp.finfo(jnp.result_type(guess)).eps)
        root, info = increasing_root(f, lower, upper, guess, check_upper=False, ftol=64 * eps,
                                     rtol=math.sqrt(eps))
        root = jnp.where(at_start, grid[0], jnp.where(found, root, grid[-1]))
        dtype = jnp.result_type(root)
        return root, jnp.stack([at_start.astype(dtype), found.astype(dtype), info.converged.astype(dtype)])

    root, aux = jax.lax.custom_root(residual, grid[0], solve, _tangent_solve, has_aux=True)
    aux = jax.lax.stop_gradient(aux)
    at_start, found, converged = aux[0] > 0.5, aux[1] > 0.5, aux[2] > 0.5
    root = jnp.where(found, root, jax.lax.stop_gradient(root))
    return root, at_start, found, converged


def _scan_flags(status, at_start, found, converged, start_flag, end_flag) -> Array:
    """The traction's flags plus those of a `_scan_root`: `start_flag` where the root is the grid's
    start, `end_flag` where the residual never changes sign, NOT_CONVERGED where the solve did not."""
    flags = status | jnp.where(at_start, start_flag, 0)
    flags |= jnp.where(at_start | found, 0, end_flag)
    flags |= jnp.where(converged | at_start | ~found, 0, st.NOT_CONVERGED)
    return flags.astype(jnp.int32)


class VehicleRoot(NamedTuple):
    """One root problem of the vehicle (arrays; vmap over them to solve several in one trace).

    Attributes:
        grade: True for a gradeability root (the unknown is the slope), False for an operating
            slip (the unknown is the slip).
        slope: alpha (rad) of an operating-slip root (unused for gradeability).
        tow: T_w (N) of an operating-slip root.
        slip: i_g (-) of a gradeability root (unused for an operating slip).
        upper: the end of the search: slip_max or MAX_SLOPE.
    """

    grade: Array
    slope: Array
    tow: Array
    slip: Array
    upper: Array


def _point(vehicle: Vehicle, soil: Soil, root: VehicleRoot, unknown):
    """(load W (N), slip i, required pull F (N)) at the value of the unknown (slip or slope)."""
    slope = jnp.where(root.grade, unknown, root.slope)
    slip = jnp.where(root.grade, root.slip, unknown)
    load = wheel_load(vehicle, soil, slope)
    pull = required_pull(vehicle, soil, Condition(slope=slope, tow=jnp.where(root.grade, 0.0, root.tow)))
    return load, slip, pull


def scan_grid(root: VehicleRoot, dtype) -> Array:
    """The `SCAN_POINTS` points of a root's bracket scan, from 0 to `root.upper` (rad for a slope,
    - for a slip), in `dtype`.

    Slopes (gradeability): evenly spaced, alpha_k = upper k / (P - 1). Slips (operating slip):
    quadratic, i_k = upper (k / (P - 1))^2, fine where drawbar pull rises steeply with slip
    (spacing 0.0018 at i = 0, 0.081 at i = 0.95 for upper = 0.95, against 0.041 evenly), so that
    the cubic start of the Newton iteration (`_inverse_cubic_guess`) is good at small operating
    slips too.
    """
    t = jnp.linspace(0.0, 1.0, SCAN_POINTS, dtype=dtype)
    return jnp.where(root.grade, t, t * t) * root.upper


def solve_vehicle_root(wheel: Wheel, soil: Soil, vehicle: Vehicle, root: VehicleRoot, model: Model,
                       nodes: int = DEFAULT_NODES):
    """The smallest root of one `VehicleRoot` (scalar, traceable; vmap it over several).

    Operating slip: (DP(i; W_alpha) - F_alpha) / W_alpha = 0 over i in [0, upper].
    Gradeability:  (m g sin(alpha) / N - DP(i_g; m g cos(alpha) / N)) / (m g / N) = 0 over alpha in [0, upper].
    One residual serves both (the `grade` flag selects the unknown), so a mission's operating
    points and its gradeability are one vmapped solve. Returns (unknown, load, slip, pull, flags):
    the root, the point there and the scan flags (STALLED/NO_DRIVE_NEEDED for an operating slip,
    GRADE_LIMIT/LEVEL_GROUND_FAILS for gradeability, NOT_CONVERGED), without the traction's flags.
    """
    level = vehicle.mass * soil.gravity / vehicle.wheel_count
    sign = jnp.where(root.grade, -1.0, 1.0)

    def residual(unknown):
        load, slip, pull = _point(vehicle, soil, root, unknown)
        pull_delivered = traction_point(wheel, soil, load, slip, model, nodes).drawbar_pull
        return sign * (pull_delivered - pull) / jnp.where(root.grade, level, load)

    unknown, at_start, found, converged = _scan_root(residual, scan_grid(root, jnp.result_type(level)))
    start_flag = jnp.where(root.grade, st.LEVEL_GROUND_FAILS, st.NO_DRIVE_NEEDED)
    end_flag = jnp.where(root.grade, st.GRADE_LIMIT, st.STALLED)
    flags = _scan_flags(jnp.zeros((), jnp.int32), at_start, found, converged, start_flag, end_flag)
    load, slip, pull = _point(vehicle, soil, root, unknown)
    return unknown, load, slip, pull, flags


def operating_point(wheel: Wheel, soil: Soil, vehicle: Vehicle, condition: Condition = Condition(),
                    model: Model | None = None, slip_max: float = 0.95,
                    nodes: int = DEFAULT_NODES) -> OperatingPoint:
    """The operating slip i* and the traction there (module docstring; scalar, traceable, vmap it).

    Args:
        wheel, soil: the wheel and the soil (its gravity is the environment's).
        vehicle: mass, wheel count, drive efficiency. condition: slope (rad) and tow (N).
        model: the `Model` of the traction (default `Model()`).
        slip_max: the largest slip searched (-), default 0.95.
        nodes: quadrature setting, as in `traction`.
    """
    model = as_model(model)
    validate_vehicle(vehicle, condition, slip_max=slip_max)
    inputs_valid = vehicle_in_range(vehicle, condition, slip_max=slip_max)
    vehicle = _placeholder_efficiency(vehicle)
    dtype = jnp.result_type(vehicle.mass, soil.gravity, condition.slope, float)
    root = VehicleRoot(grade=jnp.asarray(False), slope=jnp.asarray(condition.slope, dtype),
                       tow=jnp.asarray(condition.tow, dtype), slip=jnp.zeros((), dtype),
                       upper=jnp.asarray(slip_max, dtype))
    slip, load, _, pull, flags = solve_vehicle_root(wheel, soil, vehicle, root, model, nodes)
    result = traction_point(wheel, soil, load, slip, model, nodes)
    energy = energy_per_distance(vehicle, wheel, result.torque, slip)
    flags = flags | result.status | jnp.where(inputs_valid, st.OK, st.INVALID_INPUT)
    return OperatingPoint(slip=slip, traction=result, load=load, required_pull=pull, energy=energy,
                          status=flags.astype(jnp.int32))


def _placeholder_efficiency(vehicle: Vehicle) -> Vehicle:
    """The vehicle with a drive efficiency outside (0, 1] replaced by 1 (a finite placeholder: the
    lane is flagged INVALID_INPUT, and its energy and their gradients stay finite)."""
    efficiency = vehicle.drive_efficiency
    usable = jnp.isfinite(efficiency) & _in_range(efficiency, VEHICLE_RANGES["Vehicle.drive_efficiency"])
    return vehicle.replace(drive_efficiency=jnp.where(usable, efficiency, 1.0))


def gradeability(wheel: Wheel, soil: Soil, vehicle: Vehicle, model: Model | None = None,
                 slip: ArrayLike = 0.4, nodes: int = DEFAULT_NODES) -> Gradeability:
    """The steepest slope alpha_max in [0, 45 deg] the vehicle alone climbs at slip i_g (module docstring).

    Args:
        wheel, soil, vehicle, model, nodes: as in `operating_point`.
        slip: the gradeability slip i_g (-), default 0.4.
    """
    model = as_model(model)
    validate_vehicle(vehicle, slip=slip)
    inputs_valid = vehicle_in_range(vehicle, slip=slip)
    dtype = jnp.result_type(vehicle.mass, soil.gravity, slip, float)
    zero = jnp.zeros((), dtype)
    root = VehicleRoot(grade=jnp.asarray(True), slope=zero, tow=zero, slip=jnp.asarray(slip, dtype),
                       upper=jnp.asarray(MAX_SLOPE, dtype))
    slope, load, slip_g, _, flags = solve_vehicle_root(wheel, soil, vehicle, root, model, nodes)
    result = traction_point(wheel, soil, load, slip_g, model, nodes)
    flags = flags | result.status | jnp.where(inputs_valid, st.OK, st.INVALID_INPUT)
    return Gradeability(slope=slope, traction=result, status=flags.astype(jnp.int32))
