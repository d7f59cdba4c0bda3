"""Robust design (issue 11): statistics and chance rows over soil samples, the optimum, its verification.

Every optimisation and evaluation here has one shape (tests/data/robust_small.toml: the robust main
job on 256 design samples, one design slip, 8 starts), so the robust kernel compiles once for the
module (and the size_wheel.py run at the end loads it from the run's compilation cache). Gradients
are checked with the optimiser's own kernel (zero iterations: one value and Jacobian per lane).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from helpers import assert_statistic_gradients, cached_runs, problem_file_error

import flexwheel_jax as fw
import flexwheel_jax.design as fwd
from flexwheel_jax.design import report
from flexwheel_jax.design import statistics as rs

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
SMALL = DATA / "robust_small.toml"
OPTIONS = fwd.Options(starts=8)
SINKAGE = "chance[sinkage]"


problem, solved, runner = cached_runs(lambda: fwd.load_problem(SMALL), OPTIONS)


# ----------------------------------------------------------------------------- problem and schema

def test_robust_problem_file_reads():
    p = problem()
    assert p.statistic == "quantile" and p.level == 0.1
    assert p.chance == {"sinkage": (0.045, 0.05)}
    assert "sinkage" not in p.limits and p.limits["wheel_mass"] == 40.0
    assert p.limit_names[-4:] == tuple(fwd.chance_name(k) for k in fwd.CHANCE_LIMITS)
    assert p.limit_value(SINKAGE) == 0.045 and p.limit_value("chance[torque]") is None
    assert p.uncertainty.samples == 256 and p.uncertainty.cov["phi"] == 0.1
    assert p.statistic_label == "q0.1(drawbar_pull)"
    assert "P(sinkage > 0.045 m) <= 0.05" in p.describe()
    main = fwd.load_problem(ROOT / "optimize" / "problems" / "pressurized_rover_robust.toml")
    assert main.uncertainty.samples == 2048 and main.uncertainty.confidence == 0.95
    assert main.uncertainty.design_probability(0.05) == pytest.approx(0.05 - 1.6448536 * (0.05 * 0.95 / 2048) ** 0.5)


BASE = SMALL.read_text()
LIMITS = 'sinkage = { value = 0.045, probability = 0.05 }'
BAD = {
    "probability 1.5": (BASE.replace(LIMITS, 'sinkage = { value = 0.045, probability = 1.5 }'),
                        "[limits] sinkage.probability: 1.5 is outside (0, 1)"),
    "negative value": (BASE.replace(LIMITS, 'sinkage = { value = -1, probability = 0.05 }'),
                       "[limits] sinkage.value: -1 is outside (0, inf)"),
    "no probability": (BASE.replace(LIMITS, 'sinkage = { value = 0.045 }'), "[limits] sinkage.probability: missing"),
    "unknown chance key": (BASE.replace(LIMITS, 'sinkage = { value = 0.045, probability = 0.05, tail = 1 }'),
                           "[limits] sinkage.tail"),
    "chance wheel mass": (BASE.replace("wheel_mass = 40.0", "wheel_mass = { value = 40.0, probability = 0.1 }"),
                          "[limits] wheel_mass: takes a plain number"),
    "drawbar pull as a number": (BASE.replace(LIMITS, LIMITS + "\ndrawbar_pull_min = 0.0"),
                                 "[limits] drawbar_pull_min: expected a chance limit"),
    "unknown cov field": (BASE.replace("density = 0.1 }", "density = 0.1, porosity = 0.2 }"),
                          "[uncertainty] cov.porosity: unknown field"),
    "negative cov": (BASE.replace("kc = 0.1,", "kc = -0.1,"), "[uncertainty] cov.kc: -0.1 is outside [0, inf)"),
    "not positive definite": (BASE.replace('distribution = "lognormal"', 'distribution = "lognormal"\n'
                                           'correlation = { "n,kc" = 0.9, "n,kphi" = 0.9, "kc,kphi" = -0.9 }'),
                              "[uncertainty] correlation: the correlation matrix is not positive definite"),
    "bad statistic": (BASE.replace('statistic = "quantile"', 'statistic = "median"'),
                      "[objective] statistic: 'median' is not one of mean, quantile, cvar"),
    "level out of range": (BASE.replace("level = 0.1 ", "level = 1.0 "), "[objective] level: 1 is outside (0, 1)"),
    "confidence out of range": (BASE.replace("seed = 0", "seed = 0\nconfidence = 0.3"),
                                "[uncertainty] confidence: 0.3 is outside (0.5, 1)"),
    "chance without uncertainty": (BASE[:BASE.index("[uncertainty]")].replace('statistic = "quantile"', ""),
                                   "[limits] sinkage: a chance limit { value = ..., probability = ... } needs an "
                                   "[uncertainty] section"),
    "statistic without uncertainty": (BASE[:BASE.index("[uncertainty]")].replace(LIMITS, "sinkage = 0.045"),
                                      "[objective] statistic: 'quantile' needs an [uncertainty] section"),
    "uncertainty with a Pareto front": ((ROOT / "optimize" / "problems" / "pressurized_rover_mission.toml").read_text()
                                        + BASE[BASE.index("[uncertainty]"):],
                                        "[pareto] with [uncertainty]: robust Pareto fronts are not supported"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_names_file_section_and_key(tmp_path, case):
    text, words = BAD[case]
    path, message = problem_file_error(tmp_path, case, text)
    assert path in message
    assert words in message, message


def test_python_api_errors():
    p = problem()
    with pytest.raises(fwd.ProblemError, match=r"chance limit sinkage probability = 1.5 is outside \(0, 1\)"):
        p.replace(chance={"sinkage": (0.045, 1.5)})
    with pytest.raises(fwd.ProblemError, match="unknown chance limit 'wheel_mass'"):
        p.replace(chance={"wheel_mass": (30.0, 0.1)})
    with pytest.raises(fwd.ProblemError, match="needs soil uncertainty"):
        p.replace(uncertainty=None)
    with pytest.raises(fwd.ProblemError, match="statistic = 'mode'"):
        p.replace(statistic="mode")
    with pytest.raises(fwd.ProblemError, match="leaves nothing to enforce"):
        p.replace(uncertainty=p.uncertainty.replace(samples=16, confidence=0.99), chance={"sinkage": (0.045, 0.01)})
    nominal = fwd.nominal_problem(p)
    assert nominal.uncertainty is None and nominal.chance == {} and nominal.limits["sinkage"] == 0.045


# ----------------------------------------------------------------------------- derivatives

@pytest.mark.parametrize("statistic", fwd.STATISTICS)
def test_statistic_and_chance_gradients_match_central_differences(statistic):
    """The Jacobian the optimiser uses (forward mode through the samples, the smoothed quantile's implicit
    derivative, the CVaR's Danskin gradient) against central differences on the same fixed samples."""
    assert_statistic_gradients(runner(), statistic, np.array([0.3, 0.62, 0.8]), ("objective", SINKAGE),
                               rtol=2e-5, atol_fraction=1e-7)


# ----------------------------------------------------------------------------- optimum

def test_chance_constrained_optimum_matches_dense_grid():
    result = solved()
    p = problem()
    assert result.status == "optimal", result.message
    assert set(result.active_limits) == {"wheel_mass", SINKAGE}
    # The design samples' own numbers: the smoothed quantile sits on the limit, the exact fraction below p.
    chance = result.robust["design_samples"]["chance"][SINKAGE]
    assert chance["smoothed_quantile"] == pytest.approx(0.045, rel=1e-6)
    assert chance["exceedance_fraction"] <= 0.05
    # A dense grid around the optimum (lam at and just below its upper bound), on the same samples.
    x = result.design
    axes = [np.linspace(x[0] - 0.06, x[0] + 0.06, 41), np.linspace(x[1] - 0.03, x[1] + 0.03, 41), [0.88, 0.9]]
    designs = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ev = fwd.evaluate_designs(p, designs, OPTIONS)
    feasible = ev["feasible"]
    assert feasible.sum() > 50
    best = float(np.max(ev["objective"][feasible]))
    assert abs(result.objective - best) <= 5e-3 * abs(best)
    assert result.objective >= best - 1e-9 * abs(best)     # no feasible grid point beats the optimum
    k = int(np.argmax(np.where(feasible, ev["objective"], -np.inf)))
    assert ev["chance_probability"][k, 0] <= 0.05          # the grid's best holds the probability too
    assert ev["sample_objective_quantile"][k] == pytest.approx(ev["objective"][k], rel=1e-12)


def test_result_report_and_json():
    result = solved()
    data = json.loads(result.to_json())
    robust = data["robust"]
    assert robust["statistic"] == "quantile" and robust["design_samples"]["samples"] == 256
    for design in ("robust", "nominal"):
        stats = robust[design]
        assert stats["samples"] == 4096
        assert set(stats["limits"]) == {SINKAGE, "torque", "deformation"}
        interval = stats["limits"][SINKAGE]["violation_probability"]
        assert interval["lower"] <= interval["estimate"] <= interval["upper"]
        assert stats["objective"]["statistic"]["lower"] <= stats["objective"]["statistic"]["upper"]
    assert robust["nominal"]["limits"][SINKAGE]["verdict"] == "violated"       # the nominal optimum sinks
    assert robust["nominal"]["limits"][SINKAGE]["violation_probability"]["estimate"] > 0.1
    assert data["problem"]["chance"] == {"sinkage": {"value": 0.045, "probability": 0.05}}
    assert "robust_samples" not in data
    table = result.table()
    for words in ("q0.1(drawbar_pull) *", "chance[sinkage]", "P(sinkage > 0.045 m) <= 0.05", "nominal design",
                  "verified on 4096 fresh samples", "of q0.1(drawbar_pull)"):
        assert words in table, words


def test_verification_intervals_print_their_bounds_like_their_estimates():
    # "1417.7 [1416.3, 1419]": each number had 5 significant digits of its own, so a bound could lose
    # its decimals. Now the three share one count of decimals (5 significant digits at the largest).
    result = solved()
    number = r"-?\d+(?:\.\d+)?"
    cells = [cell for row in report.robust_rows(result.robust, result.problem) for cell in row[2:]
             if re.fullmatch(rf"{number} \[{number}, {number}\]", cell)]
    assert len(cells) >= 8, cells
    for cell in cells:
        numbers = re.findall(number, cell)
        assert len(numbers) == 3, cell
        assert len({len(n.split(".")[1]) if "." in n else 0 for n in numbers}) == 1, cell
    stat = result.robust["robust"]["objective"]["statistic"]
    e, lo, hi = (float(x) for x in re.findall(number, report._cell(stat)))
    assert (e, lo, hi) == pytest.approx((stat["estimate"], stat["lower"], stat["upper"]), rel=1e-4)


def test_value_chunk_bounds_a_robust_calls_model_evaluations():
    # At 256 designs per call, a robust mission's values kernel (512 samples) asked XLA for 31 GB
    # (RESOURCE_EXHAUSTED). A robust problem's call now holds at most VALUE_CHUNK model evaluations
    # (designs x (samples + 1), at least one design), a power of two of designs.
    from flexwheel_jax.design.optimizer import VALUE_CHUNK, value_chunk

    assert value_chunk(problem().replace(uncertainty=None, statistic="mean", chance={})) == VALUE_CHUNK
    for samples in (2, 7, 64, 127, 255, 256, 512, 2048, 20000):
        p = problem().replace(uncertainty=dataclasses.replace(problem().uncertainty, samples=samples))
        chunk = value_chunk(p)
        assert chunk >= 1 and chunk & (chunk - 1) == 0, (samples, chunk)
        assert chunk * (samples + 1) <= VALUE_CHUNK or chunk == 1, (samples, chunk)
        assert 2 * chunk * (samples + 1) > VALUE_CHUNK, (samples, chunk)      # the largest such power


def test_values_kernel_matches_the_optimiser_kernel_on_a_robust_grid(monkeypatch):
    """The size_wheel figure's path for a robust problem (evaluate_designs(kernel="values"), a few
    designs per call, the shape `prefetch_values` loads) gives the optimiser kernel's numbers."""
    from flexwheel_jax.design.optimizer import value_chunk
    from helpers import record_stored_kernels

    p = problem()
    rng = np.random.default_rng(5)
    designs = rng.uniform(p.lower, p.upper, (5, 3))
    prefetched, called = record_stored_kernels(monkeypatch)
    fwd.prefetch_values(p, OPTIONS)
    through_values = fwd.evaluate_designs(p, designs, OPTIONS, kernel="values")
    assert prefetched and prefetched[0][1][1][0].shape == (value_chunk(p), 3)
    assert [entry for entry in called if entry[0] == "values"] and all(
        entry == prefetched[0] for entry in called if entry[0] == "values")
    through_optimizer = fwd.evaluate_designs(p, designs, OPTIONS, kernel="optimizer")
    assert np.array_equal(through_values["valid"], through_optimizer["valid"])
    assert np.array_equal(through_values["feasible"], through_optimizer["feasible"])
    for name in ("objective", "drawbar_pull", "sinkage", "torque", "violation", "sample_objective_quantile"):
        np.testing.assert_allclose(through_values[name], through_optimizer[name], rtol=1e-10, atol=1e-12,
                                   err_msg=name)
    np.testing.assert_allclose(through_values["chance_probability"], through_optimizer["chance_probability"],
                               rtol=0, atol=1e-12)


def test_size_wheel_out_of_memory_names_the_sizes_to_lower(tmp_path, monkeypatch, capsys):
    # XLA's RESOURCE_EXHAUSTED (a robust mission's values kernel once asked for 31 GB) ended in a
    # traceback. Now the script says what ran out and which sizes to lower, and exits with 1; any other
    # error still propagates. The solve is replaced by the error: nothing is compiled here.
    from helpers import load_script

    size_wheel = load_script(ROOT / "optimize" / "size_wheel.py", "size_wheel_out_of_memory")
    monkeypatch.setattr(size_wheel, "_prefetch", lambda *args, **kwargs: None)
    monkeypatch.setattr(fwd, "warm_up", lambda *args, **kwargs: 0.0)
    message = "RESOURCE_EXHAUSTED: Out of memory allocating 30831286472 bytes."

    def exhausted(*args, **kwargs):
        raise jax.errors.JaxRuntimeError(message)

    monkeypatch.setattr(fwd, "optimize", exhausted)
    argv = [str(SMALL), "--no-plot", "--quiet", "--starts", "4", "--json", str(tmp_path / "r.json")]
    assert size_wheel.main(argv) == 1
    err = capsys.readouterr().err
    assert f"error: out of memory ({message})" in err
    samples = problem().uncertainty.samples
    assert f"4 designs at once (--starts 4), each at {samples + 1} soils" in err
    assert f"[uncertainty] samples = {samples}" in err and "lower [uncertainty] samples or --starts" in err
    assert "Traceback" not in err

    def other(*args, **kwargs):
        raise jax.errors.JaxRuntimeError("INTERNAL: something else")

    monkeypatch.setattr(fwd, "optimize", other)
    with pytest.raises(jax.errors.JaxRuntimeError, match="INTERNAL"):
        size_wheel.main(argv)


def test_infeasible_chance_limit_report():
    p = problem().replace(chance={"sinkage": (0.02, 0.01)})
    result = fwd.optimize(p, OPTIONS.replace(verify=False))
    assert result.status == "infeasible" and not result.feasible
    assert [SINKAGE] in [c["limits"] for c in result.conflicts]
    assert "P(sinkage > 0.02 m) <= 0.01" in result.message
    assert "the smallest 0.99 quantile of sinkage within the bounds is" in result.message
    assert SINKAGE in result.violated_limits
    assert json.loads(result.to_json())["robust"]["design_samples"]["chance"][SINKAGE]["limit"] == 0.02


def test_plain_and_chance_limits_mixed(tmp_path):
    text = BASE.replace(LIMITS, "sinkage = 0.05\ntorque = { value = 1400.0, probability = 0.05 }\n"
                                "drawbar_pull_min = { value = 900.0, probability = 0.1 }").replace("torque = 1500.0", "")
    path = tmp_path / "mixed.toml"
    path.write_text(text)
    p = fwd.load_problem(path)
    assert p.limits == {"wheel_mass": 40.0, "sinkage": 0.05, "deformation": 0.02}
    assert p.chance == {"torque": (1400.0, 0.05), "drawbar_pull_min": (900.0, 0.1)}
    design = np.array([1.0, 0.35, 0.8])
    ev = fwd.evaluate_designs(p, design[None], OPTIONS)
    wheel = p.wheel.replace(diameter=1.0, width=0.35, lam=0.8)
    nominal = fw.traction(wheel, p.soil, p.load, 0.2, model=p.model)
    assert ev["sinkage"][0] == pytest.approx(float(nominal.sinkage), rel=1e-10)     # a plain limit: nominal soil
    soils, loads = fwd.draw_samples(p.uncertainty, p.soil, p.load)
    tr = fw.traction(wheel, soils, loads, 0.2, model=p.model, check=False)
    assert np.all(np.asarray(tr.status) == 0)
    assert ev["chance_probability"][0, 1] == pytest.approx(np.mean(np.asarray(tr.torque) > 1400.0), abs=1e-12)
    assert ev["chance_probability"][0, 3] == pytest.approx(np.mean(np.asarray(tr.drawbar_pull) < 900.0), abs=1e-12)
    g = ev["violation"][0]
    assert np.isfinite(g)
    result = fwd.optimize(p, OPTIONS.replace(verify=False))
    assert result.feasible, result.message
    assert {"sinkage", "chance[torque]", "chance[drawbar_pull_min]"} <= set(result.limits)
    assert result.limits["chance[drawbar_pull_min]"]["lower"] is True
    assert result.sinkage <= 0.05 * (1 + 1e-6)


# ----------------------------------------------------------------------------- verification

def test_verification_matches_a_plain_monte_carlo_loop():
    """The verification's counts and statistics against fw.traction on the same fresh samples, in batches."""
    result = solved()
    p = problem()
    soils, loads = fwd.verification_samples(p.uncertainty, p.soil, p.load)
    for label, design in (("robust", result.design), ("nominal", result.robust["nominal_design"]["design"])):
        wheel = p.wheel.replace(diameter=design[0], width=design[1], lam=design[2])
        dp, sinkage, torque, valid = [], [], [], []
        for start in range(0, loads.shape[0], 1000):
            part = fw.Soil(**{f.name: np.asarray(getattr(soils, f.name))[start:start + 1000]
                              for f in dataclasses.fields(fw.Soil)})
            tr = fw.traction(wheel, part, np.asarray(loads)[start:start + 1000], 0.2, model=p.model, check=False)
            dp.append(np.asarray(tr.drawbar_pull))
            sinkage.append(np.asarray(tr.sinkage))
            torque.append(np.asarray(tr.torque))
            valid.append(np.asarray(tr.status) == 0)
        dp, sinkage, torque, valid = map(np.concatenate, (dp, sinkage, torque, valid))
        stats = result.robust[label]
        n = loads.shape[0]
        for name, hit in ((SINKAGE, sinkage > 0.045), ("torque", torque > 1500.0)):
            count = int(np.count_nonzero(hit | ~valid))
            assert stats["limits"][name]["violations"] == count, (label, name)
            interval = rs.probability_interval(count, n)
            assert stats["limits"][name]["violation_probability"]["upper"] == pytest.approx(interval.upper, rel=1e-12)
        assert stats["invalid"] == int(np.count_nonzero(~valid))
        filled = np.where(valid, dp, dp[valid].min())
        assert stats["objective"]["mean"]["estimate"] == pytest.approx(filled.mean(), rel=1e-10)
        assert stats["objective"]["statistic"]["estimate"] == pytest.approx(
            np.quantile(filled, 0.1, method="averaged_inverted_cdf"), rel=1e-10)
    robust_check = result.robust["robust"]["limits"][SINKAGE]
    assert robust_check["verdict"] in ("holds", "not shown", "violated")
    assert result.robust_samples["robust"]["sinkage"].shape == (4096,)


def test_warm_up_loads_the_nominal_and_verification_kernels_in_the_background(monkeypatch):
    """A robust warm-up starts the nominal problem's and the verification's kernels loading (in the
    background, `StoredJit.prefetch`) before it compiles or loads its own."""
    from flexwheel_jax import kernel_store

    solved()
    prefetched, prefetch = [], kernel_store.StoredJit.prefetch

    def recording(self, *args):
        prefetched.append(self.name)
        return prefetch(self, *args)

    monkeypatch.setattr(kernel_store.StoredJit, "prefetch", recording)
    fwd.warm_up(problem(), OPTIONS)
    assert sorted(prefetched) == ["optimizer", "verification"]
    fwd.warm_up(problem(), dataclasses.replace(OPTIONS, verify=False))
    assert len(prefetched) == 2


def test_size_wheel_script_robust(tmp_path):
    """The script on the robust problem: table, JSON with the comparison, and the distributions figure."""
    solved()       # compiles the kernels first: the script loads them from the run's compilation cache
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    cmd = [sys.executable, str(ROOT / "optimize" / "size_wheel.py"), str(SMALL), "--grid", "5", "--quiet",
           "--json", str(tmp_path / "r.json"), "--plot", str(tmp_path / "r.png")]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "verified on 4096 fresh samples" in proc.stdout
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["robust"]["robust"]["limits"][SINKAGE]["violations"] == solved().robust["robust"]["limits"][
        SINKAGE]["violations"]
    assert (tmp_path / "r_robust.png").stat().st_size > 10_000
