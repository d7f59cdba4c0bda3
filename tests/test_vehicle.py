"""Vehicle mechanics (`flexwheel_jax.vehicle`): operating slip, gradeability, energy, flags, derivatives.

Roots are checked against an independent search on the SciPy reference (a dense grid for the
first sign change, then brentq), derivatives against central differences.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import flexwheel_jax as fw
import scipy_model
from flexwheel_jax import status as st
from flexwheel_jax import vehicle as fv
from helpers import central_difference

SOIL = fw.JLU_M1.replace(gravity=1.62)
ROVER = fv.Vehicle(mass=10000.0, wheel_count=6, drive_efficiency=0.8)
WHEEL = fw.Wheel(diameter=1.1, width=0.3, lam=0.9)
MODELS = {"flexible": fw.Model(), "wong_reece": fw.Model(contact="wong_reece")}


@functools.lru_cache(maxsize=None)
def compiled(kind: str, name: str):
    model = MODELS[name]
    if kind == "operating":
        return jax.jit(lambda w, s, v, c: fv.operating_point(w, s, v, c, model=model))
    return jax.jit(lambda w, s, v: fv.gradeability(w, s, v, model=model))


def reference_drawbar_pull(name, wheel, load, slip):
    w = dict(scipy_model.REFERENCE_WHEEL, diameter=float(wheel.diameter), width=float(wheel.width),
             lam=float(wheel.lam))
    soil = dict(scipy_model.JLU_M1, gravity=float(SOIL.gravity))
    if name == "wong_reece":
        return scipy_model.wong_reece(w, soil, load, slip)["drawbar_pull"]
    return scipy_model.traction(w, soil, load, slip)["drawbar_pull"]


def first_root(f, lo, hi, points):
    """The first sign change of f on a dense grid of [lo, hi], refined by brentq (None if none)."""
    grid = np.linspace(lo, hi, points)
    values = [f(x) for x in grid]
    for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:]):
        if fa < 0 <= fb:
            return brentq(f, a, b, xtol=1e-14, rtol=1e-15)
    return None


# (model, slope deg, tow N): operating slips from 0.05 to 0.58, where the slip scan's quadratic grid
# (`vehicle.scan_grid`) is fine (small slips) and where it is coarser than an even one (0.066 apart).
OPERATING_CASES = [(name, slope, 100.0) for name in MODELS for slope in (10.0, 20.0)] + [
    ("wong_reece", 20.0, 200.0),      # slip 0.35, near the stall
    ("flexible", 30.0, 8000.0),       # slip 0.58
]


@pytest.mark.parametrize("name, slope_deg, tow", OPERATING_CASES)
def test_operating_slip_matches_an_independent_root_search(name, slope_deg, tow):
    condition = fv.Condition(slope=math.radians(slope_deg), tow=tow)
    op = compiled("operating", name)(WHEEL, SOIL, ROVER, condition)
    assert int(op.status) == 0, st.describe(int(op.status))
    load = 10000.0 * 1.62 * math.cos(condition.slope) / 6
    pull = (10000.0 * 1.62 * math.sin(condition.slope) + tow) / 6
    assert float(op.load) == pytest.approx(load, rel=1e-14) and float(op.required_pull) == pytest.approx(pull, rel=1e-14)
    expected = first_root(lambda i: reference_drawbar_pull(name, WHEEL, load, i) - pull, 0.0, 0.95, 39)
    assert float(op.slip) == pytest.approx(expected, abs=1e-6)
    assert float(op.traction.drawbar_pull) == pytest.approx(pull, rel=1e-9)
    energy = 6 * float(op.traction.torque) / (0.55 * (1 - float(op.slip)) * 0.8)
    assert float(op.energy) == pytest.approx(energy, rel=1e-12)


@pytest.mark.parametrize("name", list(MODELS))
def test_gradeability_matches_an_independent_root_search(name):
    g = compiled("grade", name)(WHEEL, SOIL, ROVER)
    assert int(g.status) == 0, st.describe(int(g.status))
    weight = 10000.0 * 1.62 / 6

    def residual(alpha):
        return weight * math.sin(alpha) - reference_drawbar_pull(name, WHEEL, weight * math.cos(alpha), 0.4)

    expected = first_root(residual, 0.0, math.pi / 4, 31)
    assert float(g.slope) == pytest.approx(expected, abs=1e-6)


def test_derivatives_of_the_roots_match_finite_differences():
    # One compiled forward and one compiled Jacobian for every (output, input) pair: operating
    # slip and energy at 15 deg and gradeability, against width, diameter, lambda and rover mass.
    condition = fv.Condition(slope=math.radians(15.0))
    model = MODELS["flexible"]

    def outputs(x):
        wheel = WHEEL.replace(width=x[0], diameter=x[1], lam=x[2])
        rover = ROVER.replace(mass=x[3])
        op = fv.operating_point(wheel, SOIL, rover, condition, model=model)
        grade = fv.gradeability(wheel, SOIL, rover, model=model)
        return jnp.stack([op.slip, op.energy, grade.slope])

    def forward(x):
        # the same quantities through the scalar kernels the root-search tests compiled (Python
        # floats, as there: one signature), instead of a compiled forward of `outputs` of its own
        wheel = WHEEL.replace(width=float(x[0]), diameter=float(x[1]), lam=float(x[2]))
        rover = ROVER.replace(mass=float(x[3]))
        op = compiled("operating", "flexible")(wheel, SOIL, rover, condition)
        grade = compiled("grade", "flexible")(wheel, SOIL, rover)
        return np.array([float(op.slip), float(op.energy), float(grade.slope)])

    x0 = np.array([float(WHEEL.width), float(WHEEL.diameter), float(WHEEL.lam), 10000.0])
    jacobian = np.asarray(jax.jit(jax.jacfwd(outputs))(jnp.asarray(x0)))
    for k, name in enumerate(("operating slip", "energy", "gradeability")):
        for j in range(x0.size):
            along = lambda v, j=j: forward(np.where(np.arange(x0.size) == j, v, x0))[k]
            expected = central_difference(along, x0[j], 1e-4)
            assert jacobian[k, j] == pytest.approx(expected, rel=1e-6), (name, j)


def test_flags_say_what_the_model_cannot_do():
    op = compiled("operating", "flexible")
    stalled = op(WHEEL, SOIL, ROVER, fv.Condition(slope=math.radians(10.0), tow=50000.0))
    assert int(stalled.status) & st.STALLED and np.isfinite(float(stalled.energy))
    easy = compiled("operating", "wong_reece")(WHEEL, SOIL, ROVER, fv.Condition())
    assert int(easy.status) == st.NO_DRIVE_NEEDED and float(easy.slip) == 0.0
    # A light rover on a very cohesive soil under Wong–Reece (no bulldozing term) climbs 45 deg.
    steep = compiled("grade", "wong_reece")(WHEEL, SOIL.replace(c=2e4), ROVER.replace(mass=1000.0))
    assert int(steep.status) == st.GRADE_LIMIT and float(steep.slope) == pytest.approx(math.pi / 4)
    # The same soil under the source's bulldozing term (it grows with cohesion) holds even level ground.
    level = compiled("grade", "flexible")(WHEEL, SOIL.replace(c=2e5), ROVER.replace(mass=1000.0))
    assert int(level.status) & st.LEVEL_GROUND_FAILS and float(level.slope) == 0.0
    for sentence in (st.MESSAGES[st.STALLED], st.MESSAGES[st.NO_DRIVE_NEEDED]):
        assert sentence in " ".join(st.describe(st.STALLED | st.NO_DRIVE_NEEDED))


BAD_VEHICLE_INPUTS = [
    (dict(vehicle=ROVER.replace(mass=-1.0)), "Vehicle.mass = -1 is outside the valid range (0, inf) kg"),
    (dict(vehicle=ROVER.replace(wheel_count=0)), "Vehicle.wheel_count = 0 must be an integer >= 1"),
    (dict(vehicle=ROVER.replace(drive_efficiency=0.0)), "Vehicle.drive_efficiency = 0 is outside the valid range (0, 1] -"),
    (dict(vehicle=ROVER.replace(drive_efficiency=1.5)), "Vehicle.drive_efficiency = 1.5 is outside the valid range (0, 1] -"),
    (dict(condition=fv.Condition(slope=2.0)), "Condition.slope = 2 is outside the valid range (-1.5708, 1.5708) rad"),
    (dict(condition=fv.Condition(tow=math.inf)), "Condition.tow = inf is outside the valid range (-inf, inf) N"),
    (dict(slip_max=1.0), "slip_max = 1 is outside the valid range (0, 1) -"),
    (dict(slip=1.0), "slip = 1 is outside the valid range [0, 1) -"),
]


@pytest.mark.parametrize("change, words", BAD_VEHICLE_INPUTS, ids=[w.split(" =")[0] for _, w in BAD_VEHICLE_INPUTS])
def test_bad_vehicle_input_names_the_field_its_value_and_range(change, words):
    # Eager calls check before any computation (an efficiency of 0 used to give an infinite energy
    # with status 0, a wheel count of 0 a ZeroDivisionError).
    vehicle = change.get("vehicle", ROVER)
    with pytest.raises(ValueError) as refused:
        if "slip" in change:
            fv.gradeability(WHEEL, SOIL, vehicle, slip=change["slip"])
        else:
            fv.operating_point(WHEEL, SOIL, vehicle, change.get("condition", fv.Condition(slope=0.2)),
                               slip_max=change.get("slip_max", 0.95))
    assert str(refused.value) == words


def test_vehicle_inputs_out_of_range_are_flagged_per_lane_under_jit_without_nan():
    # Lanes: valid; efficiency 0; efficiency 1.5; slope beyond 90 deg; negative mass. Only the
    # valid lane is free of INVALID_INPUT, and every lane's energy and its derivative with respect
    # to the efficiency are finite (the invalid efficiency is replaced by a placeholder).
    mass = jnp.array([1e4, 1e4, 1e4, 1e4, -1.0])
    efficiency = jnp.array([0.8, 0.0, 1.5, 0.8, 0.8])
    slope = jnp.array([0.2, 0.2, 0.2, 2.0, 0.2])

    def energy(e, m, a):
        point = fv.operating_point(WHEEL, SOIL, fv.Vehicle(mass=m, drive_efficiency=e), fv.Condition(slope=a))
        return point.energy, point.status

    (value, status), slope_e = jax.jit(jax.vmap(jax.value_and_grad(energy, has_aux=True)))(efficiency, mass, slope)
    flagged = (np.asarray(status) & st.INVALID_INPUT) != 0
    np.testing.assert_array_equal(flagged, [False, True, True, True, True])
    assert np.all(np.isfinite(value)) and np.all(np.isfinite(slope_e))
    # The valid lane: e = N T / (r (1 - i) eta), so d e / d eta = -e / eta.
    assert float(slope_e[0]) == pytest.approx(-float(value[0]) / 0.8, rel=1e-12)


def test_conditions_batch_under_vmap():
    op = compiled("operating", "flexible")
    slopes = jnp.radians(jnp.array([5.0, 12.0, 18.0]))
    batched = jax.vmap(lambda a: op(WHEEL, SOIL, ROVER, fv.Condition(slope=a)))(slopes)
    for k, slope in enumerate(slopes):
        single = op(WHEEL, SOIL, ROVER, fv.Condition(slope=float(slope)))   # the scalar kernel of the tests above
        assert float(batched.slip[k]) == pytest.approx(float(single.slip), rel=1e-12)
    assert np.all(np.diff(np.asarray(batched.slip)) > 0)          # steeper needs more slip


def test_newton_start_is_the_zero_of_the_cubic_through_the_nearest_grid_values():
    # x(R) a cubic: the inverse interpolation through four grid values gives its zero exactly.
    # The zero lies inside a grid interval, not on a grid point, where rounding decides which
    # bracket holds it (at LLVM -O0, linspace(-0.3, 0.5, 9) put it just outside the chosen one).
    residuals = jnp.linspace(-0.35, 0.45, 9)
    inverse = lambda r: 0.2 + 0.5 * r + 0.3 * r**2 + 0.1 * r**3       # increasing (x' > 0 everywhere)
    grid = inverse(residuals)
    index = int(np.argmax(np.asarray(residuals)[1:] >= 0))               # bracket [grid[i], grid[i+1]]
    secant = jnp.asarray(-1.0)
    guess = fv._inverse_cubic_guess(grid, residuals, jnp.asarray(index), secant)
    np.testing.assert_allclose(float(guess), 0.2, rtol=0, atol=1e-14)
    # A window over which the residual does not increase: the secant start instead.
    bumpy = residuals.at[index + 2].set(residuals[index + 1])
    assert float(fv._inverse_cubic_guess(grid, bumpy, jnp.asarray(index), secant)) == -1.0


def test_scan_grid_is_quadratic_in_slip_and_even_in_slope():
    dtype = jnp.float64
    slips = fv.VehicleRoot(grade=jnp.asarray(False), slope=jnp.zeros(()), tow=jnp.zeros(()),
                           slip=jnp.zeros(()), upper=jnp.asarray(0.95))
    grid = np.asarray(fv.scan_grid(slips, dtype))
    t = np.linspace(0.0, 1.0, fv.SCAN_POINTS)
    np.testing.assert_allclose(grid, 0.95 * t**2, rtol=1e-15)
    slopes = np.asarray(fv.scan_grid(slips._replace(grade=jnp.asarray(True), upper=jnp.asarray(fv.MAX_SLOPE)), dtype))
    np.testing.assert_allclose(slopes, fv.MAX_SLOPE * t, rtol=1e-15)



@jax.jit
def _float32_outputs(wheel, soil, vehicle, condition):
    """Operating point, gradeability and d energy / d diameter of one design (float32 inputs)."""
    energy = lambda d: fv.operating_point(wheel.replace(diameter=d), soil, vehicle, condition).energy
    point = fv.operating_point(wheel, soil, vehicle, condition)
    grade = fv.gradeability(wheel, soil, vehicle)
    return dict(slip=point.slip, energy=point.energy, sinkage=point.traction.sinkage, status=point.status,
                slope=grade.slope, grade_status=grade.status, d_energy=jax.grad(energy)(wheel.diameter))


def test_float32_accuracy_matches_documented_bound():
    """docs/mission.md, "float32": with float32 inputs the operating slip, its energy and sinkage,
    the gradeability and d energy / d diameter stay float32 and finite, within the documented
    bounds of float64 (slip 1e-4, energy and sinkage 1e-4 relative, gradeability 1e-3 deg,
    derivative 1e-3 relative), with the same flags. float64 through the scalar kernels of the
    tests above (its derivative by central differences), float32 through one kernel of its own."""
    rng = np.random.default_rng(5)
    float32 = lambda tree: jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), tree)
    operating, grade = compiled("operating", "flexible"), compiled("grade", "flexible")
    valid = 0
    for _ in range(48):
        # Python floats, as the tests above pass: the float64 calls reuse their kernels' signature
        diameter, width, lam, slope, tow, mass = (float(rng.uniform(lo, hi)) for lo, hi in (
            (0.6, 1.6), (0.15, 0.6), (0.3, 1.0), (0.0, 25.0), (0.0, 300.0), (4000.0, 12000.0)))
        condition = fv.Condition(slope=math.radians(slope), tow=tow)
        rover = ROVER.replace(mass=mass)
        wheel = WHEEL.replace(diameter=diameter, width=width, lam=lam)
        narrow = _float32_outputs(float32(wheel), float32(SOIL), float32(rover), float32(condition))
        for name in ("slip", "energy", "sinkage", "slope", "d_energy"):
            assert narrow[name].dtype == jnp.float32 and np.isfinite(float(narrow[name])), name
        point, climb = operating(wheel, SOIL, rover, condition), grade(wheel, SOIL, rover)
        assert int(narrow["status"]) == int(point.status) and int(narrow["grade_status"]) == int(climb.status)
        assert abs(math.degrees(float(narrow["slope"]) - float(climb.slope))) < 1e-3
        if int(point.status) != 0:
            continue
        valid += 1
        energy = lambda d: float(operating(WHEEL.replace(diameter=d, width=width, lam=lam), SOIL, rover,
                                           condition).energy)
        assert abs(float(narrow["slip"]) - float(point.slip)) < 1e-4
        assert float(narrow["energy"]) == pytest.approx(float(point.energy), rel=1e-4)
        assert float(narrow["sinkage"]) == pytest.approx(float(point.traction.sinkage), rel=1e-4)
        assert float(narrow["d_energy"]) == pytest.approx(central_difference(energy, diameter, 1e-5), rel=1e-3)
    assert valid > 20
