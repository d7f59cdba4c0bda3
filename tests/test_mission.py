"""Mission problems and Pareto fronts (issue 10, items 2 and 3).

Every optimisation here uses the default mission problem with the lyasko sinkage
(`helpers.fast_mission_text`: same shapes, a third of the compile time of the equilibrium
sinkage), 8 lanes, so one compiled kernel serves the module; grids go through the value-only
kernel (`evaluate_values`). The script test runs the same problem and shapes, so it loads the
kernels from the run's compilation cache.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexwheel_jax as fw
import flexwheel_jax.design as fwd
from flexwheel_jax.design.optimizer import VALUE_CHUNK
from helpers import fast_mission_text, load_script

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "optimize" / "problems" / "pressurized_rover_mission.toml"
OPTIONS = fwd.Options(starts=8)


@pytest.fixture(scope="module")
def fast_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mission") / "mission_lyasko.toml"
    path.write_text(fast_mission_text())
    return path


@pytest.fixture(scope="module")
def problem(fast_file):
    return fwd.load_problem(fast_file)


@pytest.fixture(scope="module")
def optimum(problem):
    return fwd.optimize(problem, OPTIONS)


@pytest.fixture(scope="module")
def front_run(problem):
    """The 6-point front and its progress output (plain lines: stderr is not a terminal here)."""
    log = io.StringIO()
    with contextlib.redirect_stderr(log):
        front = fwd.pareto_front(problem, OPTIONS, points=6, progress=True)
    return front, log.getvalue()


@pytest.fixture(scope="module")
def front(front_run):
    return front_run[0]


def _write(tmp_path, text: str) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text(text)
    return path


def _mission_text(**replace) -> str:
    text = MISSION.read_text()
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


# ----------------------------------------------------------------------------- schema


def test_default_mission_problem_reads():
    problem = fwd.load_problem(MISSION)
    assert problem.model.sinkage == "equilibrium" and problem.model.bulldozing == "none"
    assert problem.mission is not None and problem.objective == "mission_energy" and problem.sense == -1.0
    assert problem.mission.names == ("level", "crater_wall")
    assert problem.mission.shares == pytest.approx((0.8, 0.2))
    assert problem.mission.conditions[1].slope == pytest.approx(math.radians(15.0))
    assert problem.limits["gradeability"] == pytest.approx(math.radians(20.0))
    assert problem.limit_names[-2:] == ("slip_limit[level]", "slip_limit[crater_wall]")
    assert problem.pareto == (("total_wheel_mass", "mission_energy"), 16)
    assert "condition crater_wall: slope 15 deg" in problem.describe()


@pytest.mark.parametrize("change, words", [
    (("[vehicle]", "[load]\nwheel_load = 2700.0\n\n[vehicle]"), "give either [load]"),
    (("slope_deg = 15.0", "slope_deg = 60.0"), "[conditions 2] slope_deg: 60 is outside [0, 45] deg"),
    (("slip_limit = 0.4 ", "slip_limit = 1.2 "), "[conditions 2] slip_limit: 1.2 is outside (0, 0.95]"),
    (("share = 0.2", "shar = 0.2"), "unknown key [conditions 2] 'shar'"),
    (("share = 0.2", ""), "[conditions 2] share: missing"),
    (('minimize = "mission_energy"', 'minimize = "gradeability"'), "[objective] minimize: 'gradeability' is not one of"),
    (('minimize = "mission_energy"', 'maximize = "drawbar_pull"'), "[objective] maximize: 'drawbar_pull' is not one of gradeability"),
    (("gradeability = 20.0 ", "gradeability = 50.0 "), "[limits] gradeability: 50 is outside (0, 45] deg"),
    (("wheel_count = 6", "wheel_count = 0"), "[vehicle] wheel_count: expected a positive integer, got 0"),
    (("drive_efficiency = 0.8", "drive_efficiency = 1.5"), "[vehicle] drive_efficiency: 1.5 is outside (0, 1]"),
    (('objectives = ["total_wheel_mass", "mission_energy"]', 'objectives = ["mission_energy", "mission_energy"]'),
     "[pareto] objectives: expected two different names"),
    (("points = 16", "points = 2"), "[pareto] points: expected an integer in [3, 256], got 2"),
    (('name = "crater_wall"', 'name = "level"'), "[conditions 2] name: 'level' is used by an earlier condition"),
])
def test_mission_schema_errors_name_the_key(tmp_path, change, words):
    path = _write(tmp_path, _mission_text(**{change[0]: change[1]}))
    with pytest.raises(fwd.ProblemError) as error:
        fwd.load_problem(path)
    assert str(path) in str(error.value) and words in str(error.value)


def test_mission_limits_need_a_vehicle(tmp_path):
    text = (ROOT / "optimize" / "problems" / "pressurized_rover.toml").read_text()
    path = _write(tmp_path, text.replace("torque = 1500.0 ", "gradeability = 20.0\ntorque = 1500.0 "))
    with pytest.raises(fwd.ProblemError, match=r"\[limits\] gradeability: is a mission limit"):
        fwd.load_problem(path)
    path = _write(tmp_path, text + "\n[pareto]\nobjectives = [\"total_wheel_mass\", \"mission_energy\"]\n")
    with pytest.raises(fwd.ProblemError, match=r"\[pareto\] needs a mission"):
        fwd.load_problem(path)


def test_conditions_are_required(tmp_path):
    text = _mission_text()
    text = text[: text.index("[[conditions]]")] + text[text.index("[objective]"):]
    with pytest.raises(fwd.ProblemError, match=r"\[\[conditions\]\] is missing"):
        fwd.load_problem(_write(tmp_path, text))


# ----------------------------------------------------------------------------- quantities


def test_mission_quantities_match_the_vehicle_functions(problem, optimum):
    """The design path (one vmapped root solve) against fw.operating_point / fw.gradeability."""
    wheel = problem.wheel.replace(diameter=optimum.diameter, width=optimum.width, lam=optimum.lam)
    vehicle = problem.mission.vehicle
    energies = []
    operating_point = jax.jit(lambda c: fw.operating_point(wheel, problem.soil, vehicle, c, problem.model))
    for condition, row in zip(problem.mission.conditions, optimum.conditions):
        point = operating_point(fw.Condition(slope=jnp.asarray(condition.slope)))
        assert int(point.status) == row["flags"]
        assert float(point.slip) == pytest.approx(row["operating_slip"], rel=1e-10, abs=1e-13)
        assert float(point.traction.torque) == pytest.approx(row["torque"], rel=1e-10)
        assert float(point.traction.sinkage) == pytest.approx(row["sinkage"], rel=1e-10)
        # e = N T / (r (1 - i) eta), in Wh/km
        energy = 6 * row["torque"] / (0.5 * optimum.diameter * (1 - row["operating_slip"]) * 0.8) / 3.6
        assert row["energy"] == pytest.approx(energy, rel=1e-12)
        energies.append(row["energy"])
    assert optimum.mission_energy == pytest.approx(0.8 * energies[0] + 0.2 * energies[1], rel=1e-12)
    grade = jax.jit(lambda: fw.gradeability(wheel, problem.soil, vehicle, problem.model, slip=0.4))()
    assert math.degrees(float(grade.slope)) == pytest.approx(optimum.gradeability, rel=1e-10)
    assert optimum.total_wheel_mass == pytest.approx(6 * optimum.wheel_mass, rel=1e-14)


def test_slip_limit_row_is_the_operating_slip_limit(problem):
    """DP(L; W) >= F exactly where the operating slip is <= L (the smooth row's meaning)."""
    rng = np.random.default_rng(3)
    # one chunk of the value kernel: the grids below use the same compiled shape
    designs = rng.uniform(problem.lower, problem.upper, (VALUE_CHUNK, 3))
    tight = problem.replace(mission=fwd.Mission(
        vehicle=problem.mission.vehicle, conditions=tuple(
            fwd.MissionCondition(name=c.name, slope=c.slope, share=c.share, slip_limit=lim)
            for c, lim in zip(problem.mission.conditions, (0.01, 0.03))),
        gradeability_slip=0.4))
    values = fwd.evaluate_values(tight, designs)
    rows = values["constraints"][:, -2:]
    slips = values["operating_slip"]
    ok = values["valid"]
    limits = np.array([0.01, 0.03])
    assert ok.all()
    # away from the boundary (where the rounding of either side could flip it) the signs agree
    clear = np.abs(slips - limits) > 1e-6
    assert clear.mean() > 0.9
    assert np.array_equal((rows <= 0)[clear], (slips <= limits)[clear])
    assert 0 < (slips <= limits).sum() < slips.size          # both kinds occur


# ----------------------------------------------------------------------------- optimum


def test_mission_optimum_against_a_dense_grid(problem, optimum):
    assert optimum.status == "optimal" and optimum.feasible
    D, B, L = (np.linspace(lo, hi, n) for (lo, hi), n in zip((problem.bounds[v] for v in fwd.VARIABLES), (41, 15, 13)))
    grid = np.stack(np.meshgrid(D, B, L, indexing="ij"), -1).reshape(-1, 3)
    values = fwd.evaluate_values(problem, grid)
    best = np.min(np.where(values["feasible"], values["mission_energy"], np.inf)) / 3.6
    assert np.isfinite(best)
    # no feasible grid design beats the optimum; the optimum is within the grid's resolution of the best
    assert optimum.mission_energy <= best * (1 + 1e-9)
    assert optimum.mission_energy >= best * (1 - 0.01)
    # the default mission's two active limits (issue 10, item 5): the mass budget and the deflection
    assert optimum.limits["wheel_mass"]["active"] and optimum.limits["deformation"]["active"]


def test_mission_grid_through_the_values_kernel_matches_the_optimizer_kernel(problem, optimum):
    """The size_wheel figure's path for a mission (evaluate_designs(kernel="values")) gives the
    optimiser kernel's per-condition quantities and flags."""
    designs = np.array([optimum.design, problem.lower, problem.upper, [1.0, 0.3, 0.75]])
    through_optimizer = fwd.evaluate_designs(problem, designs, OPTIONS)
    through_values = fwd.evaluate_designs(problem, designs, OPTIONS, kernel="values")
    assert through_values.keys() == through_optimizer.keys()
    assert "condition_sinkage" in through_values and through_optimizer["valid"].all()
    for key, expected in through_optimizer.items():
        if expected.dtype == bool or np.issubdtype(expected.dtype, np.integer):
            np.testing.assert_array_equal(through_values[key], expected, err_msg=key)
        else:
            np.testing.assert_allclose(through_values[key], expected, rtol=1e-10, atol=1e-10, err_msg=key)


def test_mission_optimum_against_a_zoomed_grid(problem, optimum):
    """Within 0.1 %: a dense grid around the optimum (the diameter on its bound) has no better
    feasible design, and its best feasible design is within 0.1 % of the optimum."""
    D0, B0, L0 = optimum.design
    D = np.array([D0]) if problem.bounds["diameter"][0] == D0 else np.linspace(D0 - 0.02, D0 + 0.02, 9)
    B = np.linspace(B0 - 0.03, B0 + 0.03, 41)
    L = np.linspace(max(L0 - 0.05, 0.6), min(L0 + 0.05, 0.9), 41)
    grid = np.stack(np.meshgrid(D, B, L, indexing="ij"), -1).reshape(-1, 3)
    values = fwd.evaluate_values(problem, grid)
    feasible = values["feasible"]
    assert feasible.sum() > 50
    best = np.min(np.where(feasible, values["mission_energy"], np.inf)) / 3.6
    assert optimum.mission_energy <= best * (1 + 1e-9)
    assert optimum.mission_energy >= best * (1 - 1e-3)
    assert all(not info["violated"] for info in optimum.limits.values())


def test_mission_multiplier_against_reoptimisation(problem, optimum):
    """d energy*/d wheel-mass budget from the multiplier against central re-optimisation."""
    step = 0.05
    up = fwd.optimize(problem.replace(limits=dict(problem.limits, wheel_mass=30.0 + step)), OPTIONS)
    down = fwd.optimize(problem.replace(limits=dict(problem.limits, wheel_mass=30.0 - step)), OPTIONS)
    slope_wh = (up.mission_energy - down.mission_energy) / (2 * step)                 # Wh/km per kg
    multiplier_wh = optimum.multipliers["wheel_mass"] / 3.6
    assert multiplier_wh < 0
    assert multiplier_wh == pytest.approx(slope_wh, rel=2e-3)
    assert any("one more kg of wheel mass changes mission_energy by" in s for s in optimum.multiplier_sentences)


def test_mission_result_json_fields(optimum, tmp_path):
    payload = json.loads(optimum.to_json(tmp_path / "r.json"))
    for key in ("total_wheel_mass", "mission_energy", "gradeability", "conditions"):
        assert key in payload
    row = payload["conditions"][1]
    assert set(row) >= {"name", "slope_deg", "load", "required_pull", "operating_slip", "sinkage", "torque",
                        "energy", "flags"}
    assert row["name"] == "crater_wall" and row["slope_deg"] == pytest.approx(15.0)
    assert row["load"] == pytest.approx(10000 * 1.62 * math.cos(math.radians(15)) / 6, rel=1e-12)
    assert row["required_pull"] == pytest.approx(10000 * 1.62 * math.sin(math.radians(15)) / 6, rel=1e-12)
    assert payload["objective_unit"] == "Wh/km"
    assert "crater_wall" in optimum.table()


def test_infeasible_mission_names_the_conflicting_limits(problem):
    hard = problem.replace(limits=dict(problem.limits, gradeability=math.radians(44.0), wheel_mass=20.0))
    result = fwd.optimize(hard, OPTIONS)
    assert result.status == "infeasible" and not result.feasible
    assert result.conflicts
    named = {n for c in result.conflicts for n in c["limits"]}
    assert "gradeability" in named
    assert "cannot be met together" in result.message and "gradeability >= 44 deg" in result.message


def test_size_wheel_on_an_infeasible_mission_with_a_front_reports_it_without_a_traceback(
        tmp_path, fast_file, capsys):
    """A mission whose limits cannot be met, with a front asked for: the infeasibility report, a line
    saying why there is no front, exit status 1 (the front's ProblemError was a traceback)."""
    infeasible = tmp_path / "infeasible.toml"
    text, swaps = re.subn(r"^wheel_mass = [0-9.]+", "wheel_mass = 5.0", fast_file.read_text(), flags=re.M)
    assert swaps == 1
    infeasible.write_text(text)
    size_wheel = load_script(ROOT / "optimize" / "size_wheel.py", "size_wheel_script")
    status = size_wheel.main([str(infeasible), "--points", "3", "--no-plot", "--quiet", "--json", str(tmp_path / "r.json")])
    out = capsys.readouterr()
    assert status == 1
    assert "status: infeasible" in out.out and "no Pareto front: no design meets the limits" in out.out
    assert "Traceback" not in out.err
    assert json.loads((tmp_path / "r.json").read_text())["status"] == "infeasible"
    assert not (tmp_path / "r_pareto.json").exists()


def test_stalled_condition_is_an_unmet_slip_limit_not_a_crash(problem):
    """An 80 deg wall stalls every wheel in the box: the report says so, nothing raises."""
    steep = problem.replace(mission=fwd.Mission(
        vehicle=problem.mission.vehicle, conditions=(
            problem.mission.conditions[0],
            fwd.MissionCondition(name="cliff", slope=math.radians(80.0), share=0.2, slip_limit=0.4)),
        gradeability_slip=0.4))
    result = fwd.optimize(steep, OPTIONS)
    assert not result.feasible
    assert any("slip_limit[cliff]" in c["limits"] for c in result.conflicts)
    cliff = result.conditions[1]
    assert cliff["flags"] & fw.status.STALLED


# ----------------------------------------------------------------------------- Pareto


def test_pareto_front_is_non_dominated_and_monotone(front):
    values = front.values()
    assert len(values) >= 5
    assert fwd.non_dominated(front.minimisation_values()).all()
    order = np.argsort(values[:, 1])
    assert np.all(np.diff(values[order, 1]) > 0) and np.all(np.diff(values[order, 0]) < 0)
    assert all(p["feasible"] for p in front.points)


def test_pareto_trade_off_slope_matches_the_front(front):
    """The epsilon multiplier dA*/deps against the secant of neighbouring front points."""
    points = front.points
    for k in range(1, len(points) - 1):
        p = points[k]
        if p["trade_off"] is None:
            continue
        left, right = points[k - 1], points[k + 1]
        secant_left = (p["total_wheel_mass"] - left["total_wheel_mass"]) / (p["mission_energy"] - left["mission_energy"])
        secant_right = (right["total_wheel_mass"] - p["total_wheel_mass"]) / (right["mission_energy"] - p["mission_energy"])
        # a convex front: the tangent slope lies between the two secants (2 % margin for their rounding)
        low, high = sorted((secant_left, secant_right))
        assert low - 0.02 * abs(low) <= p["trade_off"] <= high + 0.02 * abs(high)


def test_pareto_extremes_are_the_single_objective_optima(problem, front, optimum):
    energies = front.values()[:, 1]
    assert energies.min() == pytest.approx(optimum.mission_energy, rel=1e-7)
    lightest = fwd.optimize(problem.replace(objective="total_wheel_mass"), OPTIONS)
    assert front.values()[:, 0].min() == pytest.approx(lightest.total_wheel_mass, rel=1e-7)


def test_pareto_points_against_single_epsilon_solves(problem, front):
    """Each interior point against its own multi-start epsilon-constraint solve."""
    for point in front.points[1:-1]:
        if point["epsilon"] is None:
            continue
        single = problem.replace(objective="total_wheel_mass",
                                 limits=dict(problem.limits, mission_energy=point["epsilon"] * 3.6))
        result = fwd.optimize(single, OPTIONS)
        assert result.status == "optimal"
        assert point["total_wheel_mass"] == pytest.approx(result.total_wheel_mass, rel=1e-6)
        assert point["mission_energy"] == pytest.approx(result.mission_energy, rel=1e-6)


def test_pareto_front_is_reproducible(problem, front):
    again = fwd.pareto_front(problem, OPTIONS, points=6)
    np.testing.assert_array_equal(again.values(), front.values())
    other_seed = fwd.pareto_front(problem, OPTIONS.replace(seed=3), points=6)
    np.testing.assert_allclose(other_seed.values(), front.values(), rtol=1e-6)


def test_pareto_front_reuses_the_optimum_as_its_end(problem, front, optimum):
    """`optimum=` (size_wheel.py passes the optimum it has just found): that extreme is not solved
    again, and the front is the one traced without it."""
    assert problem.objective == "mission_energy"
    seen = []
    reused = fwd.pareto_front(problem, OPTIONS, points=6, progress=seen.append, optimum=optimum)
    assert "front end: least mission_energy" not in {info["solve"] for info in seen}
    assert "front end: least total_wheel_mass" in {info["solve"] for info in seen}
    np.testing.assert_array_equal(reused.values(), front.values())
    assert reused.evaluations == front.evaluations
    assert reused.results[0] is optimum


@pytest.mark.parametrize("change, words", [
    (dict(problem=lambda p: p.replace(limits=dict(p.limits, wheel_mass=29.0))), "another problem"),
    (dict(options=OPTIONS.replace(seed=3)), "other starts"),
    (dict(options=OPTIONS.replace(starts=4)), "other starts"),
    (dict(options=OPTIONS.replace(kkt_tolerance=1e-4)), "kkt_tolerance = 1e-06"),
    (dict(objectives=("total_wheel_mass", "gradeability")), "neither of the front's objectives"),
])
def test_pareto_front_refuses_an_optimum_that_is_not_its_extreme(problem, optimum, change, words):
    front_problem = change.get("problem", lambda p: p)(problem)
    with pytest.raises(ValueError, match=words):
        fwd.pareto_front(front_problem, change.get("options", OPTIONS), points=6,
                         objectives=change.get("objectives"), optimum=optimum)


def test_hypervolume_2d():
    points = np.array([[1.0, 3.0], [2.0, 2.0], [3.0, 1.0], [2.5, 2.5]])
    # staircase area against (4, 4): 3*1 + 2*1 + 1*1
    assert fwd.hypervolume_2d(points, [4.0, 4.0]) == pytest.approx(6.0)
    assert fwd.hypervolume_2d(points[:1], [0.5, 4.0]) == 0.0
    assert fwd.non_dominated(points).tolist() == [True, True, True, False]


def test_pareto_outputs(front, tmp_path):
    front.to_json(tmp_path / "f.json")
    front.to_csv(tmp_path / "f.csv")
    payload = json.loads((tmp_path / "f.json").read_text())
    assert payload["objectives"] == ["total_wheel_mass", "mission_energy"]
    assert payload["units"] == ["kg", "Wh/km"]
    assert len(payload["points"]) == len(front.points)
    lines = (tmp_path / "f.csv").read_text().splitlines()
    assert lines[0].startswith("total_wheel_mass (kg),mission_energy (Wh/km)")
    assert len(lines) == 1 + len(front.points)


def test_pareto_table_names_columns_in_full_with_units(front):
    # The trade-off column's heading was once cut to "dtotal_/dmissio"; now every heading is whole,
    # a row of units follows, and each point's slope sits in its own column (blank at the extremes).
    lines = front.table().splitlines()
    heads, units = lines[1].split(), lines[2].split()
    assert heads[:6] == ["total_wheel_mass", "mission_energy", "diameter", "width", "lam", "trade-off"]
    assert units == ["[kg]", "[Wh/km]", "[m]", "[m]", "[-]", "[kg", "per", "Wh/km]"]
    end = lines[1].index("trade-off") + len("trade-off")
    rows = lines[3:3 + len(front.points)]
    for row, point in zip(rows, front.points):
        slope = row[:end].split()[5:]
        if point["trade_off"] is None:
            assert slope == []
        else:
            assert float(slope[0]) == pytest.approx(point["trade_off"], rel=1e-3)
    assert lines[-1].startswith("trade-off: d total_wheel_mass / d mission_energy")


def test_pareto_table_columns_line_up_their_decimal_points(front):
    # The objectives were printed with 6 significant digits each ("180", "174.93", "170.086"), so
    # their decimal points wandered; now a column has one count of decimals (6 significant digits at
    # its largest value, 4 for the trade-off), and the numbers are the front's.
    rows = [row.split()[:5] for row in front.table().splitlines()[3:3 + len(front.points)]]
    for column, name in enumerate(("total_wheel_mass", "mission_energy", "diameter", "width", "lam")):
        cells = [row[column] for row in rows]
        decimals = {len(c.split(".")[1]) if "." in c else 0 for c in cells}
        assert len(decimals) == 1, (name, cells)
        digits = decimals.pop()
        for cell, point in zip(cells, front.points):
            assert float(cell) == pytest.approx(point[name], abs=0.51 * 10.0 ** -digits)
    mass = [row[0] for row in rows]
    assert max(len(c.split(".")[0].lstrip("-")) + len(c.split(".")[1]) for c in mass) == 6
    slopes = [row.split()[5] for row, p in zip(front.table().splitlines()[3:], front.points) if p["trade_off"] is not None]
    assert len({len(c.split(".")[1]) for c in slopes}) == 1, slopes


def test_pareto_progress_callback_is_told_which_solve(problem):
    seen = []
    front = fwd.pareto_front(problem, OPTIONS, points=3, progress=seen.append)
    assert len(front.points) >= 2
    solves = [info["solve"] for info in seen]
    assert solves[0] == "front end: least total_wheel_mass" and solves[-1] == "front: 1 interior point"
    assert set(solves) == {"front end: least total_wheel_mass", "front end: least mission_energy",
                           "front: 1 interior point"}
    assert {"phase", "iteration", "objective", "violation", "converged"} <= set(seen[0])


def test_pareto_progress_names_each_solve(front_run):
    # A front's three solves each printed "sizing" and its epsilon lanes counted "converged starts 14"
    # with 8 starts: the lanes are the front's points. Each solve now says what it is.
    lines = front_run[1].splitlines()
    for label in ("front end: least total_wheel_mass", "front end: least mission_energy", "front: 4 interior points"):
        assert f"{label}: started" in lines, lines
    interior = [line for line in lines if line.startswith("front: 4 interior points: done")]
    assert len(interior) == 1 and "converged points 4 of 4" in interior[0], lines
    assert "best feasible" not in interior[0] and "starts" not in interior[0]
    assert not any(line.startswith("sizing") for line in lines)


def test_pareto_needs_a_mission():
    single = fwd.load_problem(ROOT / "optimize" / "problems" / "pressurized_rover.toml")
    with pytest.raises(fwd.ProblemError, match="needs a mission"):
        fwd.pareto_front(single)


@pytest.mark.parametrize("points", [0, 2, 257])
def test_pareto_points_out_of_range_is_an_error_not_the_default(points):
    # 0 used to fall back to the default 16 points (`points or default`); every value outside
    # [3, 256] is refused before any solve.
    mission = fwd.load_problem(ROOT / "optimize" / "problems" / "pressurized_rover_mission.toml")
    with pytest.raises(fwd.ProblemError, match=rf"\[pareto\] points = {points} must be an integer in \[3, 256\]"):
        fwd.pareto_front(mission, OPTIONS, points=points)


def test_size_wheel_mission_script(tmp_path, fast_file):
    out = tmp_path / "mission.json"
    run = subprocess.run([sys.executable, str(ROOT / "optimize" / "size_wheel.py"), str(fast_file), "--json", str(out),
                          "--plot", str(tmp_path / "mission.png"), "--points", "5", "--grid", "9", "--quiet"],
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Pareto front: total_wheel_mass (kg) against mission_energy (Wh/km)" in run.stdout
    payload = json.loads(out.read_text())
    assert payload["status"] == "optimal" and len(payload["conditions"]) == 2
    assert len(payload["pareto"]["points"]) >= 4
    for suffix in ("_pareto.json", "_pareto.csv"):
        assert (tmp_path / f"mission{suffix}").exists()
    assert (tmp_path / "mission_pareto.png").exists() and (tmp_path / "mission.png").exists()
