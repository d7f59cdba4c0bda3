"""Validation against measured single-wheel tests (`fw.validate`, `fw.cross_validate`, experiments/validation.py)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flexwheel_jax as fw
from flexwheel_jax import validation as fv

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "single_wheel_tests.csv"
needs_shared = pytest.mark.skipif(not SHARED.exists(), reason=f"shared data {SHARED} not present")


def test_metrics_on_hand_made_rows():
    predicted = dict(sinkage=np.array([0.011, 0.02, 0.03]), drawbar_pull=np.array([12.0, 5.0, -1.0]),
                     torque=np.array([2.0, 3.0, 4.0]))
    observed = dict(sinkage=np.array([0.010, np.nan, 0.03]), drawbar_pull=np.array([10.0, 10.0, 0.0]),
                    torque=np.array([np.nan, 2.0, 4.0]))
    load = np.array([100.0, 50.0, 100.0])
    m = fv.metrics(predicted, observed, load, np.array([0, 0, 0]))
    errors = np.array([0.02, -0.1, -0.01])
    assert m["median_dp_error"] == pytest.approx(0.02)
    assert m["mean_dp_error"] == pytest.approx(np.mean(np.abs(errors)))
    assert m["dp_bias"] == pytest.approx(np.mean(errors))
    assert m["relative_drawbar_pull"] == pytest.approx(np.mean([0.2, 0.5]))      # zero measurement skipped
    assert m["relative_sinkage"] == pytest.approx(np.mean([0.1, 0.0]))           # missing skipped
    assert m["relative_torque"] == pytest.approx(np.mean([0.5, 0.0]))
    flagged = fv.metrics(predicted, observed, load, np.array([0, 8, 0]))          # an invalid row is excluded
    assert flagged["invalid"] == 1 and flagged["median_dp_error"] == pytest.approx(0.015)


@pytest.fixture(scope="module")
def tests_data():
    if not SHARED.exists():
        pytest.skip(f"shared data {SHARED} not present")
    return fw.read_single_wheel_tests(SHARED)


@pytest.fixture(scope="module")
def report(tests_data):
    return fw.validate(tests_data)


@needs_shared
def test_rows_are_predicted_as_the_documented_wheel(tests_data, report):
    index = 8    # a lugged Ding row
    wheel = fw.Wheel(diameter=2 * tests_data.wheel_radius[index], width=tests_data.wheel_width[index], lam=1.0,
                     lug_height=tests_data.grouser_height[index], rebound=0.0)
    soil = fw.Soil(n=tests_data.n[index], kc=tests_data.kc[index], kphi=tests_data.kphi[index], c=tests_data.c[index],
                   phi=tests_data.phi[index], K=tests_data.K[index], density=tests_data.density[index],
                   gravity=tests_data.gravity[index])
    for label, model in report.models.items():
        point = fw.traction(wheel, soil, tests_data.load[index], tests_data.slip[index], model=model)
        assert report.predictions[label]["drawbar_pull"][index] == pytest.approx(float(point.drawbar_pull), rel=1e-12)


@needs_shared
def test_shared_data_findings(tests_data, report):
    """The issue's measured starting point: the source's rigid form misses by most of the load, Wong–Reece by < 10 %."""
    assert report.metric("source rigid") > 0.5
    assert report.metric("source rigid, no R_b/F_p") < 0.2
    assert report.metric("wong_reece") < 0.1
    assert report.metric("wong_reece + lugs") < report.metric("wong_reece")
    assert report.best() == "wong_reece + lugs"
    smooth = tests_data.grouser_height == 0
    # Lugs of zero height change nothing: the shear radius r + lug_effect * 0 is r. The two models
    # are two compiled programs, which may round the last bit differently (as the scalar and the
    # vectorised code do, test_jit_vmap): equal to 1e-13, not bit for bit.
    np.testing.assert_allclose(report.predictions["wong_reece"]["drawbar_pull"][smooth],
                               report.predictions["wong_reece + lugs"]["drawbar_pull"][smooth], rtol=1e-13, atol=0)
    assert all(r["invalid"] == 0 for r in report.summary if r["model"].startswith("wong_reece"))
    assert {r["dataset"] for r in report.summary} == {"ding2011", "wang_han_2016", "all"}
    rows = report.rows()
    assert len(rows["case"]) == len(tests_data) * len(report.models)
    assert "| dataset | model |" in report.table(markdown=True)


@needs_shared
def test_folds_split_every_wheel(tests_data):
    fold = fv.folds(tests_data)
    for _, rows in tests_data.wheels():
        ordered = rows[np.argsort(tests_data.slip[rows])]
        assert list(fold[ordered]) == [k % 2 for k in range(len(rows))]


def synthetic_tests(tmp_path, K, a0):
    """A file in the shared schema whose measurements are the Wong–Reece model itself (K, a0 given)."""
    soil = dict(n=1.1, kc=15600.0, kphi=2407400.0, c=250.0, phi_deg=31.9, K=0.011, density=1605.0, gravity=9.81)
    model = fw.Model(contact="wong_reece", a0=a0)
    header = ("dataset,case,wheel_radius,wheel_width,grouser_height,grouser_count,load,slip,drawbar_pull,sinkage,"
              "torque,n,kc,kphi,c,phi_deg,K,density,gravity")
    lines = [header]
    for h, count in ((0.0, 0), (0.01, 30)):
        wheel = fw.Wheel(diameter=0.3147, width=0.165, lam=1.0, lug_height=h, rebound=0.0)
        truth = fw.Soil(**{k: v for k, v in soil.items() if k != "phi_deg"}, phi=math.radians(soil["phi_deg"])).replace(K=K)
        for slip in (0.05, 0.15, 0.25, 0.35, 0.45, 0.55):
            tr = fw.traction(wheel, truth, 80.0, slip, model=model)
            values = [float(tr.drawbar_pull), float(tr.sinkage), float(tr.torque)]
            lines.append(",".join(["synthetic", f"h{h}_s{slip}", "0.15735", "0.165", str(h), str(count), "80.0",
                                   str(slip), *map(repr, values), *map(str, soil.values())]))
    path = tmp_path / "synthetic.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_cross_validation_recovers_a_known_model(tmp_path):
    """Measurements made by Wong–Reece with K = 16 mm, a0 = 0.35: the uncalibrated default (K 11 mm, a0 0.4)
    misses, the cross-validated fit predicts the held-out rows to the fit's precision."""
    path = synthetic_tests(tmp_path, K=0.016, a0=0.35)
    models = {"wong_reece": fw.Model(contact="wong_reece")}
    plain = fw.validate(path, models)
    calibrated = fw.cross_validate(path, models, parameters={"wong_reece": ("K", "a0")})
    assert plain.metric("wong_reece") > 0.01
    assert calibrated.metric("wong_reece") < 1e-5
    assert calibrated.kind == "calibrated (cross-validated)"
    assert len(calibrated.fits["wong_reece"]) == 2                    # two folds of one soil
    for fit in calibrated.fits["wong_reece"]:
        assert fit["values"]["K"] == pytest.approx(0.016, rel=1e-4)
        assert fit["values"]["a0"] == pytest.approx(0.35, rel=1e-4)
        assert len(fit["rows"]) == 6                                   # half of the 12 rows


def test_bad_file_is_reported_with_file_line_and_column(tmp_path):
    path = synthetic_tests(tmp_path, K=0.011, a0=0.4)
    lines = path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[15] = "95"                                                   # phi_deg
    lines[3] = ",".join(cells)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(fw.MeasurementError, match=r"bad.csv: line 4, column 'phi_deg': 95 is outside"):
        fw.validate(bad)


@needs_shared
def test_validation_script_quick(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "experiments" / "validation.py"), "--quick", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "best prediction: wong_reece + lugs" in out.stdout and "source rigid" in out.stdout
    # The printed table says what its columns are, as validation.md does.
    assert out.stdout.count("the sinkage, DP and torque columns are the source's metric") == 1
    assert "the sinkage, DP and torque columns are the source's metric" in (tmp_path / "validation.md").read_text()
    for name in ("validation.csv", "validation.md", "validation_curves.png", "validation_scatter.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    bad = subprocess.run([sys.executable, str(ROOT / "experiments" / "validation.py"), "--quick", "--data",
                          str(tmp_path / "missing.csv"), "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert bad.returncode == 2 and "missing.csv" in bad.stderr and "Traceback" not in bad.stderr
