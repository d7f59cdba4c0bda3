"""Robust mission problems (issue 11 with issue 10's missions): statistics of mission energy and
gradeability, chance limits over the conditions, the verification on fresh samples.

Every optimisation and evaluation here has one shape (`helpers.robust_mission_text`: the robust
mission file with the lyasko sinkage, 64 design samples, 4 starts), so the robust mission kernel
compiles once for the module; grids go through the same kernel (`evaluate_designs`, zero
iterations) and gradients are checked on it too.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import assert_statistic_gradients, cached_runs, problem_file_error, robust_mission_text

import flexwheel_jax as fw
import flexwheel_jax.design as fwd
from flexwheel_jax.design import statistics as rs

ROOT = Path(__file__).resolve().parents[1]
MAIN = ROOT / "optimize" / "problems" / "pressurized_rover_mission_robust.toml"
OPTIONS = fwd.Options(starts=8)   # the nominal optimum then shares test_mission.py's 8-lane kernel
DEFORMATION, GRADEABILITY = "chance[deformation]", "chance[gradeability]"


problem, solved, runner = cached_runs(
    lambda: fwd.problem_from_dict(tomllib.loads(robust_mission_text()), source="robust_mission_small"), OPTIONS)


# ----------------------------------------------------------------------------- problem and schema

def test_robust_mission_file_reads():
    p = fwd.load_problem(MAIN)
    assert p.mission is not None and p.uncertainty.samples == 512 and p.model.sinkage == "equilibrium"
    assert p.statistic == "quantile" and p.statistic_label == "q0.9(mission_energy)"    # the upper tail
    assert p.chance == {"deformation": (0.0086, 0.05), "gradeability": (pytest.approx(math.radians(20.0)), 0.05)}
    assert "deformation" not in p.limits and "gradeability" not in p.limits and p.limits["sinkage"] == 0.05
    assert p.chance_kinds == fwd.MISSION_CHANCE_LIMITS
    assert p.limit_names[-5:] == tuple(fwd.chance_name(k) for k in fwd.MISSION_CHANCE_LIMITS)
    assert p.limit_names[-7:-5] == ("slip_limit[level]", "slip_limit[crater_wall]")
    text = p.describe()
    assert "P(gradeability < 20 deg) <= 0.05" in text and "P(deformation > 0.0086 m) <= 0.05" in text


BASE = robust_mission_text()
GRADE = "gradeability = { value = 20.0, probability = 0.05 }"
BAD = {
    "drawbar pull chance in a mission": (BASE.replace(GRADE, GRADE + "\ndrawbar_pull_min = { value = 0.0, probability = 0.05 }"),
                                         "[limits] drawbar_pull_min: is a single-point limit"),
    "gradeability above 45 deg": (BASE.replace(GRADE, "gradeability = { value = 50.0, probability = 0.05 }"),
                                  "[limits] gradeability.value: 50 is outside (0, 45] deg"),
    "energy probability out of range": (BASE.replace(GRADE, GRADE + "\nmission_energy = { value = 2000.0, probability = 0 }"),
                                        "[limits] mission_energy.probability: 0 is outside (0, 1)"),
    "chance wheel mass": (BASE.replace("wheel_mass = 30.0", "wheel_mass = { value = 30.0, probability = 0.1 }"),
                          "[limits] wheel_mass: takes a plain number: wheel_mass does not depend on the soil"),
    "pareto with uncertainty": (BASE + '\n[pareto]\nobjectives = ["total_wheel_mass", "mission_energy"]\n',
                                "[pareto] with [uncertainty]: robust Pareto fronts are not supported"),
    "bad statistic": (BASE.replace('statistic = "quantile"', 'statistic = "worst"'),
                      "[objective] statistic: 'worst' is not one of mean, quantile, cvar"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_names_file_section_and_key(tmp_path, case):
    text, expected = BAD[case]
    path, message = problem_file_error(tmp_path, case, text)
    assert expected in message and path in message, message


def test_python_api_errors():
    p = problem()
    with pytest.raises(fwd.ProblemError, match="unknown chance limit 'drawbar_pull_min' for a mission"):
        p.replace(chance={"drawbar_pull_min": (0.0, 0.05)})
    with pytest.raises(fwd.ProblemError, match="chance limit gradeability value = 0.9 rad is above 45 deg"):
        p.replace(chance={"gradeability": (0.9, 0.05)})
    with pytest.raises(fwd.ProblemError, match="robust Pareto fronts are not supported"):
        fwd.pareto_front(p, OPTIONS, points=4)


# ----------------------------------------------------------------------------- per-sample quantities

def test_sample_rows_match_direct_vehicle_mechanics():
    """The per-sample quantities behind the statistic and the chance rows against fw.operating_point and
    fw.gradeability on the same samples (vehicle mass scaled by W_i / W), and the rows' exact fractions."""
    p = problem()
    design = np.array([1.0, 0.3, 0.7])
    ev = fwd.evaluate_designs(p, design[None], OPTIONS)
    soils, loads = fwd.draw_samples(p.uncertainty, p.soil, p.load)
    wheel = p.wheel.replace(diameter=1.0, width=0.3, lam=0.7)
    every = np.arange(0, p.uncertainty.samples, 8)       # every 8th sample, through the public vehicle API

    slopes = jnp.asarray([c.slope for c in p.mission.conditions])
    tows = jnp.asarray([c.tow for c in p.mission.conditions])

    @jax.jit
    def direct(soil, load):
        vehicle = fw.Vehicle(mass=p.mission.vehicle.mass * load / p.load, wheel_count=6, drive_efficiency=0.8)
        points = jax.vmap(lambda slope, tow: fw.operating_point(wheel, soil, vehicle, fw.Condition(slope=slope, tow=tow),
                                                                model=p.model))(slopes, tows)
        energy = jnp.dot(jnp.asarray(p.mission.shares), points.energy)
        grade = fw.gradeability(wheel, soil, vehicle, slip=0.4, model=p.model).slope
        return jnp.max(points.traction.deformation), energy, grade

    take = lambda a: jnp.asarray(np.asarray(a)[every])
    deflection, energy, grade = jax.vmap(direct)(jax.tree_util.tree_map(take, soils), take(loads))
    verify = fwd.sample_outputs(p, design, soils, loads)
    np.testing.assert_allclose(verify["deformation"][::8], deflection, rtol=1e-10)
    np.testing.assert_allclose(verify["mission_energy"][::8], energy, rtol=1e-10)
    np.testing.assert_allclose(verify["gradeability"][::8], grade, rtol=1e-10)
    kinds = p.chance_kinds
    fraction = np.mean(verify["deformation"] > 0.0086)
    assert ev["chance_probability"][0, kinds.index("deformation")] == pytest.approx(fraction, abs=1e-12)
    assert ev["chance_probability"][0, kinds.index("gradeability")] == pytest.approx(
        np.mean(verify["gradeability"] < math.radians(20.0)), abs=1e-12)
    # The objective: the kernel-smoothed upper 10 % quantile of the per-sample energies (statistics module).
    smoothed = rs.smoothed_quantile(verify["mission_energy"], 0.1, "upper")
    assert ev["sample_objective_quantile"][0] == pytest.approx(float(smoothed), rel=1e-10)
    assert verify["valid"].all()


@pytest.mark.parametrize("statistic", fwd.STATISTICS)
def test_statistic_and_chance_gradients_match_central_differences(statistic):
    """The Jacobian through every sample's operating-slip and gradeability roots (implicit derivatives),
    the smoothed quantile and the CVaR, against central differences on the same fixed samples."""
    assert_statistic_gradients(runner(), statistic, np.array([0.45, 0.4, 0.5]),
                               ("objective", DEFORMATION, GRADEABILITY, "chance[mission_energy]"),
                               rtol=1e-4, atol_fraction=1e-6)


# ----------------------------------------------------------------------------- optimum and verification

def test_chance_constrained_mission_optimum_matches_dense_grid():
    result = solved()
    p = problem()
    assert result.status == "optimal", result.message
    assert DEFORMATION in result.active_limits
    chance = result.robust["design_samples"]["chance"][DEFORMATION]
    assert chance["smoothed_quantile"] == pytest.approx(0.0086, rel=1e-6)
    assert chance["exceedance_fraction"] <= chance["design_probability"]
    # A dense grid around the optimum (D on its upper bound or not), on the same samples.
    x = result.design
    axes = [np.linspace(max(x[0] - 0.04, 0.8), min(x[0] + 0.04, 1.2), 5),
            np.linspace(x[1] - 0.02, x[1] + 0.02, 9), np.linspace(x[2] - 0.04, x[2] + 0.04, 9)]
    designs = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ev = fwd.evaluate_designs(p, designs, OPTIONS)
    feasible = ev["feasible"]
    assert feasible.sum() > 20
    best = float(np.min(ev["objective"][feasible]))                  # minimised: the q0.9 of energy, J/m
    optimum = result.objective * 3.6                                  # Wh/km -> J/m
    assert abs(optimum - best) <= 5e-3 * abs(best)
    assert optimum <= best + 1e-9 * abs(best)                         # no feasible grid point beats it
    k = int(np.argmin(np.where(feasible, ev["objective"], np.inf)))
    assert ev["chance_probability"][k, p.chance_kinds.index("deformation")] <= 0.05


def test_verification_matches_a_plain_monte_carlo_loop():
    """The verification's counts and statistics against `sample_outputs` on the same fresh samples in
    small batches (checked itself against the vehicle functions above), for both designs."""
    result = solved()
    p = problem()
    soils, loads = fwd.verification_samples(p.uncertainty, p.soil, p.load)
    n = loads.shape[0]
    for label, design in (("robust", result.design), ("nominal", result.robust["nominal_design"]["design"])):
        batch = lambda tree, start: jax.tree_util.tree_map(lambda a: np.asarray(a)[start:start + 500], tree)
        parts = [fwd.sample_outputs(p, design, batch(soils, start), batch(loads, start)) for start in range(0, n, 500)]
        out = {k: np.concatenate([q[k] for q in parts]) for k in parts[0]}
        valid = out["valid"]
        stats = result.robust[label]
        checks = {DEFORMATION: out["deformation"] > 0.0086, GRADEABILITY: out["gradeability"] < math.radians(20.0),
                  "sinkage": out["sinkage"] > 0.05, "slip_limit[crater_wall]": out["slip_excess"][:, 1] > 0}
        for name, hit in checks.items():
            count = int(np.count_nonzero(hit | ~valid))
            assert stats["limits"][name]["violations"] == count, (label, name)
            interval = rs.probability_interval(count, n)
            assert stats["limits"][name]["violation_probability"]["upper"] == pytest.approx(interval.upper, rel=1e-12)
        filled = np.where(valid, out["mission_energy"], out["mission_energy"][valid].max())
        assert stats["objective"]["mean"]["estimate"] == pytest.approx(filled.mean(), rel=1e-10)
        assert stats["objective"]["statistic"]["estimate"] == pytest.approx(
            np.quantile(filled, 0.9, method="averaged_inverted_cdf"), rel=1e-10)
    # The nominal optimum meets 8.6 mm at the nominal soil only: it exceeds it far more often.
    robust_p = result.robust["robust"]["limits"][DEFORMATION]["violation_probability"]["estimate"]
    nominal_p = result.robust["nominal"]["limits"][DEFORMATION]["violation_probability"]["estimate"]
    assert robust_p < 0.1 and nominal_p > 2 * robust_p, (robust_p, nominal_p)


def test_result_report_json_and_figure(tmp_path):
    result = solved()
    data = json.loads(result.to_json())
    robust = data["robust"]
    assert robust["statistic"] == "quantile" and robust["design_samples"]["samples"] == 64
    assert data["problem"]["chance"]["deformation"] == {"value": 0.0086, "probability": 0.05}
    assert [c["name"] for c in data["conditions"]] == ["level", "crater_wall"]
    for design in ("robust", "nominal"):
        assert set(robust[design]["quantities"]) == {"mission_energy", "gradeability", "sinkage", "torque",
                                                     "deformation"}
        assert {DEFORMATION, GRADEABILITY, "sinkage", "slip_limit[level]"} <= set(robust[design]["limits"])
    table = result.table()
    for words in ("q0.9(mission_energy) *", "P(deformation > 0.0086 m) <= 0.05", "P(gradeability < 20 deg) <= 0.05",
                  "P(operating_slip[crater_wall] > 0.4)", "verified on 2048 fresh samples", "Wh/km"):
        assert words in table, words
    from flexwheel_jax.plotting import robust_figure

    robust_figure(result, tmp_path / "robust_mission.png")
    assert (tmp_path / "robust_mission.png").stat().st_size > 10_000


def test_infeasible_chance_limit_report():
    """A deflection chance limit no wheel within the bounds meets: the infeasibility report names it."""
    p = problem().replace(chance={"deformation": (0.005, 0.05), "gradeability": (math.radians(20.0), 0.05)})
    result = fwd.optimize(p, OPTIONS.replace(verify=False))
    assert result.status == "infeasible" and not result.feasible
    assert [DEFORMATION] in [c["limits"] for c in result.conflicts]
    assert "P(deformation > 0.005 m) <= 0.05" in result.message
    assert "the smallest 0.95 quantile of deformation within the bounds is" in result.message
    assert json.loads(result.to_json())["robust"]["design_samples"]["chance"][DEFORMATION]["limit"] == 0.005
