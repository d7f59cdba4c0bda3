"""Tests of flexwheel_jax.design: problems and TOML errors, mass model, optimiser, report, script.

Every optimisation here uses the same static shape (lyasko sinkage, one design slip, the
default mass-model class, 8 starts), so the optimiser's kernel compiles once for the whole
module; dense grids are evaluated with that same kernel. The size_wheel.py smoke test runs
in a subprocess started at the beginning of the module, so its compilation overlaps the
in-process tests.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import load_script, problem_file_error

import flexwheel_jax as fw
import flexwheel_jax.design as fwd
from flexwheel_jax.design.evaluate import design_quantities, prepare

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
MAIN_PROBLEM = ROOT / "optimize" / "problems" / "pressurized_rover.toml"
SCRIPT = ROOT / "optimize" / "size_wheel.py"
OPTIONS = fwd.Options(starts=8)
REQUIRED_JSON = ("diameter", "width", "lam", "objective", "drawbar_pull", "wheel_mass", "sinkage",
                 "deformation", "torque", "feasible", "active_limits", "multipliers", "iterations",
                 "evaluations")

# (problem file, expected active limits, grid points per variable). The grids span the
# whole box; they are finer along the width, where the rover's feasible set is thin.
OPTIMA = {
    "no_active_limit": (DATA / "no_active_limit.toml", set(), (11, 41, 6)),
    "two_active_limits": (MAIN_PROBLEM, {"wheel_mass", "sinkage"}, (41, 161, 2)),
    "one_active_limit": (DATA / "torque_limited.toml", {"torque"}, (81, 41, 1)),
}


# ----------------------------------------------------------------------------- fixtures

@pytest.fixture(scope="module", autouse=True)
def smoke_process(tmp_path_factory):
    """Start size_wheel.py on the smoke problem now; `test_size_wheel_script` collects it."""
    out = tmp_path_factory.mktemp("size_wheel")
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    cmd = [sys.executable, str(SCRIPT), str(DATA / "smoke.toml"), "--starts", "2", "--grid", "9",
           "--json", str(out / "smoke.json"), "--plot", str(out / "smoke.png"), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    yield dict(proc=proc, out=out)
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


@lru_cache(maxsize=None)
def solved(path: str):
    problem = fwd.load_problem(path)
    return fwd.optimize(problem, OPTIONS)


def grid_best(problem: fwd.Problem, points) -> tuple[float, np.ndarray]:
    """Best feasible objective on a uniform grid over the bounds (evaluated in batches with vmap)."""
    axes = [np.linspace(lo, hi, n) if lo < hi else np.array([lo])
            for (lo, hi), n in zip((problem.bounds[v] for v in fwd.VARIABLES), points)]
    designs = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ev = fwd.evaluate_designs(problem, designs, OPTIONS)
    assert np.all(np.isfinite(ev["objective"][ev["valid"]]))
    values = np.where(ev["feasible"], ev["objective"], -np.inf)
    k = int(np.argmax(values))
    return float(values[k]), designs[k]


# ----------------------------------------------------------------------------- mass model

def test_default_mass_model_formula():
    D, B, lam = 1.1, 0.35, 0.8
    expected = 5.0 + 23.6 * math.pi * D * lam * B + 3.0 * math.pi * D
    assert float(fwd.wheel_mass(D, B, lam)) == pytest.approx(expected, rel=1e-15)
    model = fwd.MassModel(hub=7.0, carcass_areal_density=30.0, rim_linear_density=2.0)
    assert float(model(D, B, lam)) == pytest.approx(7.0 + 30.0 * math.pi * D * lam * B + 2.0 * math.pi * D,
                                                    rel=1e-15)
    grad = jax.grad(lambda w: fwd.wheel_mass(D, w, lam))(B)
    assert float(grad) == pytest.approx(23.6 * math.pi * D * lam, rel=1e-14)


def test_mass_model_from_toml_and_user_function(tmp_path):
    text = MAIN_PROBLEM.read_text().replace("hub = 5.0", "hub = 6.5")
    path = tmp_path / "heavy_hub.toml"
    path.write_text(text)
    problem = fwd.load_problem(path)
    assert isinstance(problem.mass_model, fwd.MassModel)
    assert float(problem.mass_model.hub) == 6.5

    def user_mass(diameter, width, lam):
        return 2.0 + 40.0 * diameter * width

    custom = problem.replace(mass_model=user_mass)
    data, config = prepare(custom)
    assert data.mass is None and config.mass_fn is user_mass
    mass = jax.jit(lambda x, d: design_quantities(x, d, config)["wheel_mass"])(jnp.array([1.0, 0.3, 0.75]), data)
    assert float(mass) == pytest.approx(2.0 + 40.0 * 1.0 * 0.3, rel=1e-15)
    # Its kernels are never stored (the key cannot describe user code), and prefetching them,
    # as size_wheel.py and a robust warm-up do, is a no-op rather than an error.
    fwd.prefetch_values(custom, OPTIONS)
    from flexwheel_jax.design.optimizer import _Runner
    runner = _Runner(custom, OPTIONS)
    assert runner.kernel.store is False
    runner.prefetch()
    assert runner.kernel._calls == {}


def test_mass_model_parameters_reach_the_optimiser():
    base = solved(str(MAIN_PROBLEM))
    heavier = fwd.optimize(base.problem.replace(mass_model=fwd.MassModel(hub=6.0)), OPTIONS)
    assert heavier.status == "optimal" and "wheel_mass" in heavier.active_limits
    mass = 6.0 + 23.6 * math.pi * heavier.diameter * heavier.lam * heavier.width + 3.0 * math.pi * heavier.diameter
    assert heavier.wheel_mass == pytest.approx(mass, rel=1e-12)
    assert heavier.wheel_mass == pytest.approx(30.0, rel=1e-6)
    # One kg less for the carcass costs about the mass multiplier in drawbar pull.
    assert base.objective - heavier.objective == pytest.approx(base.multipliers["wheel_mass"], rel=0.05)


# ----------------------------------------------------------------------------- problems and TOML

def test_main_problem_file():
    problem = fwd.load_problem(MAIN_PROBLEM)
    assert problem.load == pytest.approx(10000.0 * 1.62 / 6)
    assert float(problem.soil.gravity) == 1.62
    assert float(problem.soil.phi) == pytest.approx(math.radians(34.6))
    assert problem.bounds == {"diameter": (0.8, 1.2), "width": (0.2, 0.55), "lam": (0.6, 0.9)}
    assert problem.objective == "drawbar_pull" and problem.slips == (0.2,)
    assert set(problem.limits) == set(fwd.LIMITS)


BASE = """
[soil]
preset = "JLU-M-1"
gravity = 1.62
[load]
wheel_load = 2700.0
[objective]
slip = 0.2
[variables]
diameter = [0.8, 1.2]
width = [0.2, 0.55]
lam = [0.6, 0.9]
[limits]
wheel_mass = 30.0
"""

BAD_FILES = {
    "unknown section": (BASE + "[optimizer]\nstarts = 3\n", "optimizer"),
    "unknown limit": (BASE.replace("wheel_mass = 30.0", "mass = 30.0"), "mass"),
    "negative limit": (BASE.replace("wheel_mass = 30.0", "wheel_mass = -3.0"), "wheel_mass"),
    "limit not a number": (BASE.replace("wheel_mass = 30.0", 'wheel_mass = "light"'), "wheel_mass"),
    "missing variable": (BASE.replace("lam = [0.6, 0.9]\n", ""), "lam"),
    "reversed bounds": (BASE.replace("width = [0.2, 0.55]", "width = [0.55, 0.2]"), "width"),
    "lam above one": (BASE.replace("lam = [0.6, 0.9]", "lam = [0.6, 1.3]"), "lam"),
    "three bounds": (BASE.replace("diameter = [0.8, 1.2]", "diameter = [0.8, 1.0, 1.2]"), "diameter"),
    "two loads": (BASE.replace("wheel_load = 2700.0", "wheel_load = 2700.0\nrover_mass = 1e4"), "rover_mass"),
    "no wheel count": (BASE.replace("wheel_load = 2700.0", "rover_mass = 1e4"), "wheel_count"),
    "bad wheel count": (BASE.replace("wheel_load = 2700.0", "rover_mass = 1e4\nwheel_count = 2.5"), "wheel_count"),
    "slip out of range": (BASE.replace("slip = 0.2", "slip = 1.2"), "slip"),
    "slip and slips": (BASE.replace("slip = 0.2", "slip = 0.2\nslips = [0.1]"), "slips"),
    "bad objective": (BASE.replace("slip = 0.2", 'slip = 0.2\nmaximize = "speed"'), "maximize"),
    "bad sinkage model": (BASE.replace("slip = 0.2", 'slip = 0.2\nsinkage_model = "bekker"'), "sinkage_model"),
    "bad contact": (BASE + '[model]\ncontact = "tracked"\n', "[model] contact: 'tracked' is not one of"),
    "lugs on the flexible wheel": (BASE + '[model]\ntread = "lugs"\n', "contact='wong_reece' only"),
    "a0 out of range": (BASE + '[model]\ncontact = "wong_reece"\na0 = 1.5\n', "[model] a0: 1.5 is outside"),
    "unknown model key": (BASE + '[model]\nsinkage_exponent = 1\n', "sinkage_exponent"),
    "rigid and contact": (BASE + '[wheel]\nrigid = true\n[model]\ncontact = "rigid"\n', "not both"),
    "two sinkage keys": (BASE.replace("slip = 0.2", 'slip = 0.2\nsinkage_model = "lyasko"') + '[model]\nsinkage = "lyasko"\n', "not both"),
    "bad preset": (BASE.replace('preset = "JLU-M-1"', 'preset = "regolith"'), "preset"),
    "phi in radians": (BASE.replace('preset = "JLU-M-1"', 'preset = "JLU-M-1"\nphi = 0.6'), "phi"),
    "phi out of range": (BASE.replace('preset = "JLU-M-1"', 'preset = "JLU-M-1"\nphi_deg = 95'), "phi_deg"),
    "incomplete soil": (BASE.replace('preset = "JLU-M-1"', "n = 1.0"), "kc"),
    "design variable in wheel": (BASE + "[wheel]\ndiameter = 1.0\n", "diameter"),
    "negative lug": (BASE + "[wheel]\nlug_height = -0.01\n", "lug_height"),
    "unknown mass key": (BASE + "[mass_model]\nspokes = 2.0\n", "spokes"),
    "no load": (BASE.replace("[load]\nwheel_load = 2700.0\n", ""), "load"),
    "not toml": ("[soil\npreset = 1\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_toml_errors_name_key_and_file(tmp_path, case):
    text, key = BAD_FILES[case]
    path, message = problem_file_error(tmp_path, case, text)
    assert path in message
    assert key in message


def test_missing_file_and_python_api_errors(tmp_path):
    with pytest.raises(fwd.ProblemError, match="no such problem file"):
        fwd.load_problem(tmp_path / "absent.toml")
    problem = fwd.load_problem(MAIN_PROBLEM)
    with pytest.raises(fwd.ProblemError, match="objective"):
        problem.replace(objective="speed")
    with pytest.raises(fwd.ProblemError, match="torque"):
        problem.replace(limits={"torque": 0.0})
    with pytest.raises(fwd.ProblemError, match="width"):
        problem.replace(bounds=dict(problem.bounds, width=(0.5, 0.3)))


# ----------------------------------------------------------------------------- optimum

@pytest.mark.parametrize("case", sorted(OPTIMA))
def test_optimum_matches_dense_grid(case):
    path, active, points = OPTIMA[case]
    result = solved(str(path))
    problem = result.problem
    assert result.status == "optimal", result.message
    assert result.feasible and result.converged
    assert set(result.active_limits) == active
    best, at = grid_best(problem, points)
    assert np.isfinite(best)
    assert abs(result.objective - best) <= 2e-3 * abs(best), (result.design, at)
    # The grid's best is a feasible design, so the optimum cannot be worse than it (beyond 0.2 %).
    assert result.objective >= best - 2e-3 * abs(best)
    # Feasible to 1e-6 relative, checked by an independent evaluation of the returned design.
    ev = fwd.evaluate_designs(problem, result.design[None, :], OPTIONS)
    assert ev["valid"][0]
    assert ev["violation"][0] <= 1e-6
    for name, limit in problem.limits.items():
        assert ev[name][0] <= limit * (1 + 1e-6)
    assert ev["objective"][0] == pytest.approx(result.objective, rel=1e-12)


def _gradient(problem, x, quantity_names, active_bounds):
    """Finite-difference gradient (physical units) of quantities at x; one-sided at active bounds."""
    span = np.asarray(problem.upper) - np.asarray(problem.lower)
    free = [i for i in range(3) if span[i] > 0]
    designs, recipes = [x.copy()], []
    for i in free:
        h = 1e-5 * span[i]
        name = fwd.VARIABLES[i]
        if f"{name} upper" in active_bounds:
            offsets, weights = [-h, -2 * h], np.array([3.0, -4.0, 1.0]) / (2 * h)   # f(x), f(x-h), f(x-2h)
        elif f"{name} lower" in active_bounds:
            offsets, weights = [h, 2 * h], -np.array([3.0, -4.0, 1.0]) / (2 * h)
        else:
            offsets, weights = [h, -h], None
        idx = []
        for off in offsets:
            d = x.copy()
            d[i] += off
            idx.append(len(designs))
            designs.append(d)
        recipes.append((i, idx, weights, h))
    ev = fwd.evaluate_designs(problem, np.array(designs), OPTIONS)
    grads = {}
    for name in quantity_names:
        g = np.zeros(3)
        values = ev[name]
        for i, idx, weights, h in recipes:
            if weights is None:
                g[i] = (values[idx[0]] - values[idx[1]]) / (2 * h)
            else:
                g[i] = weights @ np.array([values[0], values[idx[0]], values[idx[1]]])
        grads[name] = g
    return grads


@pytest.mark.parametrize("case", sorted(OPTIMA))
def test_kkt_conditions_at_returned_point(case):
    """grad objective - sum_k pi_k grad c_k = bound reactions, with pi_k the reported multipliers."""
    result = solved(str(OPTIMA[case][0]))
    problem = result.problem
    x = result.design
    names = ["objective"] + list(problem.limits)
    grads = _gradient(problem, x, names, result.active_bounds)
    residual = grads["objective"].copy()
    for name in problem.limits:
        pi = result.multipliers[name]
        assert pi >= 0.0
        if name not in result.active_limits:
            assert pi == 0.0  # complementarity: an inactive limit has no multiplier
        residual -= pi * grads[name]
    span = np.asarray(problem.upper) - np.asarray(problem.lower)
    scaled = residual * span / abs(result.objective)
    for i, name in enumerate(fwd.VARIABLES):
        if span[i] == 0:
            continue
        if f"{name} upper" in result.active_bounds:
            assert scaled[i] >= -1e-5           # the objective would rise beyond the upper bound
        elif f"{name} lower" in result.active_bounds:
            assert scaled[i] <= 1e-5
        else:
            assert abs(scaled[i]) <= 1e-5, (name, scaled)
    assert result.kkt["stationarity"] <= OPTIONS.kkt_tolerance
    assert result.kkt["feasibility"] <= OPTIONS.feasibility_tolerance
    assert result.kkt["complementarity"] <= OPTIONS.kkt_tolerance


def test_mass_multiplier_is_the_value_of_one_more_kg():
    base = solved(str(MAIN_PROBLEM))
    problem = base.problem
    delta = 0.05
    up = fwd.optimize(problem.replace(limits=dict(problem.limits, wheel_mass=30.0 + delta)), OPTIONS)
    down = fwd.optimize(problem.replace(limits=dict(problem.limits, wheel_mass=30.0 - delta)), OPTIONS)
    slope = (up.objective - down.objective) / (2 * delta)
    assert base.multipliers["wheel_mass"] == pytest.approx(slope, rel=0.01)
    sentence = [s for s in base.multiplier_sentences if s.startswith("one more kg of wheel mass")]
    assert sentence and "N of drawbar pull" in sentence[0]


def test_float32_optimum_is_within_the_documented_accuracy():
    """docs/mission.md, "float32": with x64 off `optimize` warns, loosens its tolerances (KKT 1e-3,
    feasibility 1e-4) and still finds the float64 optimum of the default problem: its objective
    within 1e-4 relative, the design within 5e-4 relative (an active limit may be exceeded by 1e-4
    of itself, and the design moves with it), the same active limits, met to 1e-4."""
    wide = solved(str(MAIN_PROBLEM))
    with jax.enable_x64(False):
        problem = fwd.load_problem(MAIN_PROBLEM)
        with pytest.warns(UserWarning, match="runs in float32") as record:
            narrow = fwd.optimize(problem, OPTIONS)
    assert [w.filename for w in record if "float32" in str(w.message)] == [__file__]   # the caller's line
    assert narrow.status == "optimal" and narrow.feasible and narrow.kkt["kkt_tolerance"] == 1e-3
    assert narrow.objective == pytest.approx(wide.objective, rel=1e-4)
    np.testing.assert_allclose(narrow.design, wide.design, rtol=5e-4)
    assert narrow.active_limits == wide.active_limits


def test_returns_best_feasible_start_and_report():
    result = solved(str(MAIN_PROBLEM))
    assert len(result.starts) == OPTIONS.starts
    feasible = [s["objective"] for s in result.starts if s["feasible"]]
    assert result.objective == pytest.approx(max(feasible), rel=1e-12)
    assert result.evaluations > 0 and result.iterations >= 1
    assert result.path.shape[1] == 3 and len(result.path) >= 2
    data = json.loads(result.to_json())
    for key in REQUIRED_JSON:
        assert key in data
    assert data["active_limits"] == ["wheel_mass", "sinkage"]
    table = result.table()
    for word in ("diameter", "width", "lam", "wheel_mass", "one more kg of wheel mass", "KKT"):
        assert word in table


def test_progress_callback():
    seen = []
    problem = solved(str(DATA / "no_active_limit.toml")).problem
    fwd.optimize(problem, OPTIONS, progress=seen.append)
    phases = {info["phase"] for info in seen}
    assert {"start", "augmented Lagrangian"} <= phases
    assert all(np.isfinite(info["objective"]) or info["phase"] == "phase 1" for info in seen)


# ----------------------------------------------------------------------------- infeasible

def test_infeasible_single_limit_report():
    result = fwd.optimize(fwd.load_problem(DATA / "infeasible_mass.toml"), OPTIONS)
    assert result.status == "infeasible" and not result.feasible
    assert [c["limits"] for c in result.conflicts] == [["wheel_mass"]]
    lightest = 5.0 + 23.6 * math.pi * 0.8 * 0.6 * 0.2 + 3.0 * math.pi * 0.8
    assert result.wheel_mass == pytest.approx(lightest, rel=1e-6)   # the least-violating design
    assert np.allclose(result.design, [0.8, 0.2, 0.6], atol=1e-6)
    assert "wheel_mass <= 15 kg" in result.message and f"{lightest:.4g}" in result.message
    assert "torque" not in " ".join(" ".join(c["limits"]) for c in result.conflicts)
    assert json.loads(result.to_json())["feasible"] is False


def test_infeasible_pair_of_limits_report():
    result = fwd.optimize(fwd.load_problem(DATA / "conflicting_limits.toml"), OPTIONS)
    assert result.status == "infeasible"
    assert [c["limits"] for c in result.conflicts] == [["wheel_mass", "sinkage"]]
    assert "wheel_mass <= 24 kg and sinkage <= 0.035 m" in result.message
    assert "cannot be met together" in result.table()
    # Each limit alone is reachable: the optimiser with one of them dropped finds a design.
    problem = result.problem
    for name in ("wheel_mass", "sinkage"):
        limits = {k: v for k, v in problem.limits.items() if k != name}
        assert fwd.optimize(problem.replace(limits=limits), OPTIONS).feasible


def test_a_witness_design_proves_a_subset_of_limits_feasible():
    """The infeasibility search skips the solve of a subset some evaluated design already meets."""
    from flexwheel_jax.design.optimizer import _met_by_a_witness

    rows = np.array([0, 1, 1, 2])                     # constraint rows of limits 0, 1 (two rows), 2
    witnesses = [np.array([[-0.1, 0.2, -0.3, -0.5],   # meets limits 0 and 2, not 1 (its first row)
                           [0.3, -0.1, -0.2, 0.4]])]  # meets limit 1 (both rows) only
    assert _met_by_a_witness((0, 2), witnesses, rows, 1e-7)
    assert _met_by_a_witness((1,), witnesses, rows, 1e-7)
    assert not _met_by_a_witness((0, 1), witnesses, rows, 1e-7)   # no single design meets both
    assert not _met_by_a_witness((1, 2), witnesses, rows, 1e-7)
    assert _met_by_a_witness((0, 1), witnesses, rows, 0.3)         # within a looser tolerance
    assert not _met_by_a_witness((0,), [np.zeros((0, 4))], rows, 1e-7)   # no valid design: no proof


def test_no_valid_design_report():
    result = fwd.optimize(fwd.load_problem(DATA / "no_valid_design.toml"), OPTIONS)
    assert result.status == "no valid design" and not result.feasible
    assert "no static equilibrium" in result.message
    json.loads(result.to_json())


# ----------------------------------------------------------------------------- script

def test_size_wheel_script(smoke_process):
    proc, out = smoke_process["proc"], smoke_process["out"]
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr[-3000:]
    assert "Traceback" not in stderr
    assert "status: optimal" in stdout and "timings: compile" in stdout
    data = json.loads((out / "smoke.json").read_text())
    for key in REQUIRED_JSON:
        assert key in data
    assert data["feasible"] is True
    assert data["lam"] == 0.8
    assert data["per_slip"]["slip"] == [0.1, 0.2]
    assert data["objective"] == pytest.approx(np.mean(data["per_slip"]["drawbar_pull"]), rel=1e-12)
    assert data["wheel_mass"] <= 30.0 * (1 + 1e-6)
    assert (out / "smoke.png").stat().st_size > 10_000
    spread = data["model_spread"]
    assert [r["model"] for r in spread[1:]] == [k for k, m in fwd.SPREAD_MODELS.items() if m != fw.Model(sinkage="equilibrium")]
    assert spread[0]["model"].startswith("(problem) flexible, equilibrium")
    assert spread[0]["drawbar_pull"] == pytest.approx(data["objective"], rel=1e-9)
    assert "model-form spread" in stdout and "wong_reece" in stdout
    # The spread runs in the background while the figure is drawn; the printed order stays the
    # result table, the spread, then the files written.
    order = [stdout.index(words) for words in ("status: optimal", "model-form spread", "wrote " + str(out / "smoke.json"),
                                              "wrote " + str(out / "smoke.png"), "timings: compile")]
    assert order == sorted(order)


def test_a_problem_under_wong_reece_with_lugs(tmp_path):
    """[model] in the problem file: the optimum is the Wong–Reece wheel's, at its own limits."""
    path = tmp_path / "wong_reece.toml"
    path.write_text(BASE.replace("[limits]", '[wheel]\nlug_height = 0.01\n[model]\ncontact = "wong_reece"\n'
                                 'tread = "lugs"\na0 = 0.45\n[limits]\nsinkage = 0.08\n'))
    problem = fwd.load_problem(path)
    assert problem.model == fw.Model(contact="wong_reece", tread="lugs", a0=0.45)
    result = fwd.optimize(problem, fwd.Options(starts=2))
    assert result.feasible
    wheel = problem.wheel.replace(diameter=result.diameter, width=result.width, lam=result.lam)
    point = fw.traction(wheel, problem.soil, problem.load, 0.2, model=problem.model)
    assert result.drawbar_pull == pytest.approx(float(point.drawbar_pull), rel=1e-10)
    assert result.sinkage <= 0.08 * (1 + 1e-6)
    assert "wong_reece + lugs" in result.table()
    assert json.loads(result.to_json())["problem"]["model"]["contact"] == "wong_reece"


def test_model_spread_reads_the_problems_own_row_from_the_optimum():
    """`model_spread(..., evaluated=result.per_slip)`: the problem's own row from the optimum's
    evaluation (size_wheel.py's path, one kernel fewer) equals the row evaluated again, and the
    other families are evaluated as before."""
    problem = fwd.load_problem(MAIN_PROBLEM)
    result = solved(str(MAIN_PROBLEM))
    assert set(result.per_slip) >= {"drawbar_pull", "sinkage", "torque", "bulldozing_resistance"}
    again = fwd.model_spread(problem, result.design)
    reused = fwd.model_spread(problem, result.design, evaluated=result.per_slip)
    assert [r["model"] for r in reused] == [r["model"] for r in again]
    for a, b in zip(again, reused):
        assert a["valid"] and b["valid"], a["model"]
        for name in ("drawbar_pull", "sinkage", "torque", "bulldozing_resistance"):
            assert b[name] == pytest.approx(a[name], rel=1e-10), (a["model"], name)
    fake = dict(result.per_slip, drawbar_pull=[0.0] * len(problem.slips))
    assert fwd.model_spread(problem, result.design, evaluated=fake)[0]["drawbar_pull"] == 0.0   # it is read
    assert fwd.model_spread(problem, result.design, evaluated=fake)[1] == reused[1]             # only the first


def test_the_spreads_kernels_compile_in_a_process_of_their_own(tmp_path, monkeypatch):
    """`fwd.start_model_spread_process` (a cold size_wheel.py): another process compiles the spread's
    kernels into an empty store with this process's settings; this process then loads their
    executables (no entry read, no trace) and gets the same rows, bit for bit, as with its own
    kernels. With the kernels stored, or the store off, no process starts."""
    from flexwheel_jax import kernel_store

    problem = fwd.load_problem(MAIN_PROBLEM)
    result = solved(str(MAIN_PROBLEM))
    expected = fwd.model_spread(problem, result.design, evaluated=result.per_slip)    # the run's own kernels
    previous = kernel_store.directory()
    kernel_store.enable(tmp_path / "exported")
    monkeypatch.setattr(sys.modules["flexwheel_jax.traction"], "_TRACTION_MAPS", {})    # no kernel in memory
    try:
        assert not fwd.model_spread_stored(problem, evaluated=True)
        process = fwd.start_model_spread_process(problem, evaluated=True)
        assert process is not None
        monkeypatch.setattr(kernel_store, "_read", lambda path: pytest.fail("an entry was read, not an executable"))
        monkeypatch.setattr(kernel_store.StoredJit, "_flat", lambda *a: pytest.fail("a kernel was traced"))
        assert fwd.wait_for_model_spread_process(process, problem, evaluated=True) == 0
        rows = fwd.model_spread(problem, result.design, evaluated=result.per_slip)
        assert fwd.model_spread_stored(problem, evaluated=True)
        assert not fwd.model_spread_stored(problem)            # the problem's own model's kernel was not asked for
        assert fwd.start_model_spread_process(problem, evaluated=True) is None
        kernel_store.disable()
        assert fwd.start_model_spread_process(problem, evaluated=True) is None
    finally:
        kernel_store.enable(previous) if previous is not None else kernel_store.disable()
    assert rows == expected


def test_the_spread_process_gets_only_what_its_kernels_need(tmp_path, monkeypatch):
    """The process is given the wheel, soil, load, slips and models (so a problem whose mass model
    is a local function, which does not pickle, still gets one) with this process's settings; when
    no process can be started there is none (the kernels then compile here)."""
    from flexwheel_jax import kernel_store

    spread = sys.modules["flexwheel_jax.design.spread"]

    def user_mass(diameter, width, lam):
        return 2.0 + 40.0 * diameter * width

    problem = fwd.load_problem(MAIN_PROBLEM).replace(mass_model=user_mass)
    given = []

    class Recorded:
        def __init__(self, command, stdin, stdout, stderr, env):
            self.stdin, self.env = self, env

        def write(self, payload):
            given.append(pickle.loads(payload))

        def close(self):
            pass

    previous = kernel_store.directory()
    kernel_store.enable(tmp_path / "exported")
    monkeypatch.setattr(sys.modules["flexwheel_jax.traction"], "_TRACTION_MAPS", {})
    try:
        monkeypatch.setattr(spread.subprocess, "Popen", Recorded)
        process = fwd.start_model_spread_process(problem, evaluated=True)
        (settings,) = given
        assert process.env["FLEXWHEEL_CACHE_DIR"] == str(tmp_path)
        assert settings["x64"] is True and settings["promotion"] == str(jax.config.jax_numpy_dtype_promotion)
        wheel, soil, load, slips = settings["arguments"]
        assert wheel == problem.wheel and soil == problem.soil and load == problem.load
        np.testing.assert_array_equal(slips, problem.slips)
        assert settings["models"] == [m for m in fwd.SPREAD_MODELS.values() if m != problem.model]

        def no_interpreter(*args, **kwargs):
            raise OSError("no interpreter")

        monkeypatch.setattr(spread.subprocess, "Popen", no_interpreter)
        assert fwd.start_model_spread_process(problem, evaluated=True) is None
    finally:
        kernel_store.enable(previous) if previous is not None else kernel_store.disable()


def test_a_failed_spread_process_leaves_the_spread_to_this_process():
    """size_wheel.py's spread waits for the spread's process (`fwd.wait_for_model_spread_process`);
    when that process failed (here one that exits with status 3 at once, storing nothing), the
    kernels load or compile in this process: the same rows."""
    script = load_script(SCRIPT, "size_wheel_spread")
    problem = fwd.load_problem(MAIN_PROBLEM)
    result = solved(str(MAIN_PROBLEM))
    failed = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    loads = script._in_background(fwd.wait_for_model_spread_process, failed, problem, evaluated=True)
    rows = script._spread_in_background(problem, result, loads).result(timeout=600)
    assert loads.result() == 3
    assert rows == fwd.model_spread(problem, result.design, evaluated=result.per_slip)


BAD_OPTIONS = {
    "starts": (0, "Options.starts = 0 is outside [1, inf)"),
    "kkt_tolerance": (-1e-6, "Options.kkt_tolerance = -1e-06 is outside (0, inf)"),
    "feasibility_tolerance": (math.nan, "Options.feasibility_tolerance = nan is outside (0, inf)"),
    "report_feasibility_tolerance": (math.inf, "Options.report_feasibility_tolerance = inf is outside (0, inf)"),
    "max_outer": (2.5, "Options.max_outer = 2.5 must be an integer"),
    "max_inner": (0, "Options.max_inner = 0 is outside [1, inf)"),
    "gradient_tolerance": (-1.0, "Options.gradient_tolerance = -1.0 is outside [0, inf)"),
    "penalty_initial": (0.0, "Options.penalty_initial = 0.0 is outside (0, inf)"),
    "penalty_growth": (0.5, "Options.penalty_growth = 0.5 is outside [1, inf)"),
    "penalty_max": (10.0, "Options.penalty_max = 10.0 is below Options.penalty_initial = 100.0"),
    "memory_size": (True, "Options.memory_size = True must be an integer"),
    "nodes": (1, "Options.nodes = 1 is outside [2, inf)"),
    "seed": (-1, "Options.seed = -1 is outside [0, inf)"),
    "lanes": ("8", "Options.lanes = '8' must be an integer"),
    "verify": (1, "Options.verify = 1 must be True or False"),
}


@pytest.mark.parametrize("field", sorted(BAD_OPTIONS))
def test_bad_options_name_the_field_its_value_and_the_range(field):
    value, message = BAD_OPTIONS[field]
    with pytest.raises(ValueError) as error:
        fwd.Options(**{field: value})
    assert message in str(error.value)
    with pytest.raises(ValueError):
        OPTIONS.replace(**{field: value})                     # replace checks too


def test_edge_options_are_accepted():
    options = fwd.Options(gradient_tolerance=0.0, active_tolerance=0.0, penalty_growth=1.0, penalty_max=math.inf,
                          lanes=0, seed=0, starts=np.int64(3), kkt_tolerance=np.float32(1e-5))
    assert options.starts == 3 and options.penalty_max == math.inf


def test_the_penalty_grows_where_the_limits_excess_falls_slowly_up_to_its_cap():
    """`penalty_growth` and `penalty_max`: rho x growth on the active lanes whose limit excess fell by
    less than 4x, capped at penalty_max; a lane whose excess fell faster, or that is not active,
    keeps its rho; a growth of 1 keeps every rho."""
    from flexwheel_jax.design.optimizer import _grown_penalty

    rho = np.array([100.0, 100.0, 100.0, 3e7, 100.0])
    active = np.array([True, True, False, True, True])
    excess = np.array([0.5, 0.2, 0.5, 0.5, 0.0])
    previous = np.array([1.0, 1.0, 1.0, 1.0, 0.0])
    options = fwd.Options(penalty_growth=10.0, penalty_max=1e8)
    np.testing.assert_array_equal(_grown_penalty(rho, active, excess, previous, options),
                                  [1000.0, 100.0, 100.0, 1e8, 100.0])
    np.testing.assert_array_equal(_grown_penalty(rho, active, excess, previous, options.replace(penalty_growth=1.0)),
                                  rho)


def test_size_wheel_script_bad_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("wheel_mass = 30.0", "mass = 30.0"))
    proc = subprocess.run([sys.executable, str(SCRIPT), str(bad), "--no-plot"], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT, timeout=300)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert str(bad) in proc.stderr and "'mass'" in proc.stderr


def test_evaluate_designs_reports_progress_in_plain_lines_off_a_terminal(capsys):
    problem = fwd.load_problem(MAIN_PROBLEM)
    designs = np.array([[0.9, 0.3, 0.7], [1.0, 0.35, 0.8], [1.1, 0.4, 0.9]] * 4)   # 12 designs, 2 batches of 8
    quiet = fwd.evaluate_designs(problem, designs, OPTIONS)
    capsys.readouterr()
    shown = fwd.evaluate_designs(problem, designs, OPTIONS, progress=True)
    err = capsys.readouterr().err
    assert err.splitlines() == ["evaluating 12 designs: started", "evaluating 12 designs: done at batch 2 of 2"]
    assert "\r" not in err
    for key, value in quiet.items():
        np.testing.assert_array_equal(shown[key], value, err_msg=key)


def test_size_wheel_figure_grid_defaults_by_problem_kind():
    script = load_script(SCRIPT, "size_wheel_script")    # no side effects: main() runs only as __main__
    problems = ROOT / "optimize" / "problems"
    grids = {name: script.default_grid(fwd.load_problem(problems / f"{name}.toml"))
             for name in ("pressurized_rover", "pressurized_rover_robust", "pressurized_rover_mission",
                          "pressurized_rover_mission_robust")}
    assert grids == {"pressurized_rover": 41, "pressurized_rover_robust": 21, "pressurized_rover_mission": 41,
                     "pressurized_rover_mission_robust": 11}


def test_the_values_kernel_evaluates_a_grid_as_the_optimizer_kernel_does():
    """evaluate_designs(kernel="values") (the size_wheel figure's path) against the optimiser's
    kernel: same keys, same flags, the same values to rounding (one is the primal of a jacfwd)."""
    problem = fwd.load_problem(MAIN_PROBLEM)
    rng = np.random.default_rng(7)
    # a (5, 7) grid, some designs outside the bounds (clipped by both paths)
    designs = rng.uniform(np.array(problem.lower) - 0.05, np.array(problem.upper) + 0.05, (5, 7, 3))
    through_optimizer = fwd.evaluate_designs(problem, designs, OPTIONS)
    through_values = fwd.evaluate_designs(problem, designs, OPTIONS, kernel="values")
    assert through_values.keys() == through_optimizer.keys()
    assert through_optimizer["feasible"].any() and not through_optimizer["feasible"].all()
    for key, expected in through_optimizer.items():
        assert through_values[key].shape == expected.shape, key
        if expected.dtype == bool or np.issubdtype(expected.dtype, np.integer):
            np.testing.assert_array_equal(through_values[key], expected, err_msg=key)
        else:
            np.testing.assert_allclose(through_values[key], expected, rtol=1e-12, atol=1e-12, err_msg=key)
    with pytest.raises(ValueError, match="kernel = 'fast' must be 'optimizer' or 'values'"):
        fwd.evaluate_designs(problem, designs, OPTIONS, kernel="fast")


def test_prefetch_values_loads_the_shape_every_values_grid_uses(monkeypatch):
    """`prefetch_values` starts the values kernel for the one shape (`VALUE_CHUNK` rows) that
    evaluate_designs(kernel="values") calls for any grid size, here 3 and 300 designs."""
    from flexwheel_jax.design.optimizer import VALUE_CHUNK
    from helpers import record_stored_kernels

    problem = fwd.load_problem(MAIN_PROBLEM)
    prefetched, called = record_stored_kernels(monkeypatch)
    fwd.prefetch_values(problem, OPTIONS)
    assert len(prefetched) == 1 and prefetched[0][0] == "values"
    assert prefetched[0][1][1][0].shape == (VALUE_CHUNK, 3)
    for count in (3, 300):
        called.clear()
        fwd.evaluate_designs(problem, np.tile(problem.lower, (count, 1)), OPTIONS, kernel="values")
        assert called and all(entry == prefetched[0] for entry in called)
