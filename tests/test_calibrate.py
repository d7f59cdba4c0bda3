"""Calibration: recover known parameters from synthetic soil-bin data; data handling and errors."""

import math

import numpy as np
import pytest

import flexwheel_jax as fw
from flexwheel_jax import sensitivity as sens
from flexwheel_jax.calibrate import calibrate, load_data

WHEEL = fw.REFERENCE_WHEEL            # lam 0.75, rebound 0.3: the starting point
SOIL = fw.JLU_M1
LOAD = 4000.0
SLIPS = np.linspace(0.05, 0.8, 12)
TRUTH = dict(lam=0.68, rebound=0.42)


def synthetic(wheel, soil, slips=SLIPS, load=LOAD):
    y, status = sens.outputs_rows(sens.pack_parameters(wheel, soil, load, slips))
    assert np.all(status == 0)
    return {"slip": np.asarray(slips, float), "sinkage": y[:, 1].copy(), "drawbar_pull": y[:, 0].copy(),
            "torque": y[:, 2].copy()}


@pytest.fixture(scope="module")
def clean():
    return synthetic(WHEEL.replace(**TRUTH), SOIL)


def test_noise_free_data_give_the_true_parameters(clean):
    result = calibrate(clean, WHEEL, SOIL, LOAD)
    assert result.converged, result.message
    assert result.parameters == ("lam", "rebound")
    for name, value in TRUTH.items():
        assert result.values[name] == pytest.approx(value, rel=1e-9)
        assert result.stderr[name] < 1e-8
        assert result.initial[name] == pytest.approx(getattr(WHEEL, name))
    for q in ("sinkage", "drawbar_pull", "torque"):
        assert result.mean_relative_error[q] < 1e-9
    assert result.observations == 36 and result.dof == 34
    assert result.wheel.lam == pytest.approx(0.68, rel=1e-9)
    assert result.history[-1] <= result.history[0]
    assert np.all(result.row_status == 0)


def test_noisy_data_recover_the_truth_within_three_standard_errors(clean):
    rng = np.random.default_rng(2024)
    noisy = {k: (v if k == "slip" else v + 0.03 * np.sqrt(np.mean(v**2)) * rng.standard_normal(v.shape))
             for k, v in clean.items()}
    result = calibrate(noisy, WHEEL, SOIL, LOAD)
    assert result.converged, result.message
    for name, value in TRUTH.items():
        assert result.stderr[name] > 0
        assert abs(result.values[name] - value) < 3 * result.stderr[name], (name, result.values, result.stderr)
    # stderr = sqrt(diag(s^2 (J^T J)^-1)); the correlation matrix is consistent with it
    cov = result.covariance
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), [result.stderr["lam"], result.stderr["rebound"]])
    assert result.correlation[0, 1] == pytest.approx(cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1]))
    # the mean relative error is the documented mean |model - data| / |data|
    for q in ("sinkage", "drawbar_pull", "torque"):
        expected = np.mean(np.abs(result.residuals[q]) / np.abs(noisy[q]))
        assert result.mean_relative_error[q] == pytest.approx(expected, rel=1e-12)
        assert 0.005 < result.mean_relative_error[q] < 0.2


def test_csv_with_missing_cells_and_a_soil_parameter(tmp_path):
    truth_soil = SOIL.replace(phi=math.radians(32.0))
    data = synthetic(WHEEL.replace(lam=0.7), truth_soil)
    data["torque"][[1, 4]] = np.nan
    data["sinkage"][7] = np.nan
    path = tmp_path / "soilbin.csv"
    lines = ["# synthetic soil-bin test, SI units", "slip,sinkage,drawbar_pull,torque,comment"]
    for i in range(SLIPS.size):
        cells = [repr(float(data[c][i])) if np.isfinite(data[c][i]) else "" for c in
                 ("slip", "sinkage", "drawbar_pull", "torque")]
        lines.append(",".join(cells + ["run A"]))
    path.write_text("\n".join(lines) + "\n")

    parsed = load_data(path)
    assert set(parsed) == {"slip", "sinkage", "drawbar_pull", "torque"}
    assert np.isnan(parsed["torque"][1]) and np.isnan(parsed["sinkage"][7])

    from_csv = calibrate(path, WHEEL, SOIL, LOAD, params=("lam", "phi"))
    from_mapping = calibrate(data, WHEEL, SOIL, LOAD, params=("lam", "phi"))
    assert from_csv.observations == 36 - 3
    assert from_csv.values["lam"] == pytest.approx(0.7, rel=1e-9)
    assert from_csv.values["phi"] == pytest.approx(math.radians(32.0), rel=1e-9)
    assert from_csv.values == pytest.approx(from_mapping.values, rel=1e-12)
    assert np.isnan(from_csv.residuals["torque"][1]) and np.isfinite(from_csv.predicted["torque"][1])
    assert from_csv.soil.phi == pytest.approx(math.radians(32.0), rel=1e-9)


def test_per_row_loads_and_a_single_quantity(clean):
    truth = WHEEL.replace(**TRUTH)
    low = synthetic(truth, SOIL, load=3000.0)
    high = synthetic(truth, SOIL, load=5000.0)
    data = {"slip": np.concatenate([low["slip"], high["slip"]]),
            "drawbar_pull": np.concatenate([low["drawbar_pull"], high["drawbar_pull"]]),
            "load": np.concatenate([np.full(12, 3000.0), np.full(12, np.nan)])}  # NaN: the load argument
    result = calibrate(data, WHEEL, SOIL, 5000.0, bounds={"lam": (0.5, 0.9)})
    assert set(result.mean_relative_error) == {"drawbar_pull"}
    assert result.values == pytest.approx(TRUTH, rel=1e-8)
    assert result.bounds["lam"] == (0.5, 0.9) and result.bounds["rebound"] == (0.0, 1.0)


def test_a_parameter_the_data_cannot_see_is_reported_not_identifiable():
    """lug_effect only acts on a Wong–Reece wheel with lugs: under the source model its Jacobian
    column is zero, so J^T J is singular; the fit still ends (pseudo-inverse covariance) and says so."""
    data = synthetic(WHEEL.replace(lam=0.68), SOIL)
    result = calibrate(data, WHEEL, SOIL, LOAD, params=("lam", "lug_effect"))
    assert result.converged, result.message
    assert "J^T J is singular: some parameters are not identifiable" in result.message
    assert not result.condition_number < 1e14
    assert result.values["lam"] == pytest.approx(0.68, rel=1e-9)
    assert result.values["lug_effect"] == result.initial["lug_effect"]
    assert np.all(np.isfinite(result.covariance)) and np.all(np.isfinite(list(result.stderr.values())))


@pytest.mark.parametrize("data, params, kwargs, message", [
    ({"slip": [0.1, 0.2], "drawbar_pull": [1.0, 2.0]}, ("lam", "radius"), {}, "unknown parameter"),
    ({"slip": [0.1, 0.2], "drawbar_pull": [1.0, 2.0]}, ("load",), {}, "unknown parameter"),
    ({"drawbar_pull": [1.0, 2.0]}, ("lam",), {}, "no 'slip' column"),
    ({"slip": [0.1, 0.2], "thrust": [1.0, 2.0]}, ("lam",), {}, "none of the measured columns"),
    ({"slip": [], "torque": []}, ("lam",), {}, "empty"),
    ({"slip": [0.1, 0.2], "torque": [np.nan, np.nan]}, ("lam",), {}, "no measured values"),
    ({"slip": [0.1, 0.2, 0.3], "torque": [1.0, 2.0]}, ("lam",), {}, "different lengths"),
    ({"slip": [0.1, np.nan], "torque": [1.0, 2.0]}, ("lam",), {}, "slip is missing"),
    ({"slip": [0.1, 0.2], "torque": [1.0, 2.0]}, ("lam", "rebound"), {}, "more observations than parameters"),
    ({"slip": [0.1, 0.2, 0.3], "torque": [1.0, 2.0, 3.0], "width": [0.3] * 3}, ("width",), {}, "per row"),
    ({"slip": [0.1, 0.2, 0.3], "torque": [1.0, 2.0, 3.0]}, ("lam",), {"bounds": {"lam": (0.9, 0.8)}}, "lower bound"),
    ({"slip": [0.1, 0.2, 0.3], "torque": [1.0, 2.0, 3.0]}, ("lam",), {"bounds": {"phi": (0, 1)}}, "not fitted"),
    ({"slip": [0.1, 0.2, 1.3], "torque": [1.0, 2.0, 3.0]}, ("lam",), {}, "slip = 1.3"),
    ({"slip": [0.1, 0.2, 0.3], "torque": [1.0, 2.0, 3.0]}, (), {}, "params is empty"),
    ({"slip": [0.1, 0.2, 0.3], "torque": [1.0, 2.0, 3.0]}, ("a0",),
     {"model": fw.Model(contact="wong_reece", a0=0.95, a1=0.2)}, "a0 \\+ Model.a1 \\* slip = 1.01"),
])
def test_clear_errors(data, params, kwargs, message):
    with pytest.raises(ValueError, match=message):
        calibrate(data, WHEEL, SOIL, LOAD, params=params, **kwargs)


def test_csv_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        calibrate(tmp_path / "missing.csv", WHEEL, SOIL, LOAD)
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty"):
        calibrate(empty, WHEEL, SOIL, LOAD)
    header_only = tmp_path / "header.csv"
    header_only.write_text("slip,drawbar_pull\n")
    with pytest.raises(ValueError, match="no rows"):
        calibrate(header_only, WHEEL, SOIL, LOAD)
    bad = tmp_path / "bad.csv"
    bad.write_text("slip,drawbar_pull\n0.1,12\n0.2,abc\n")
    with pytest.raises(ValueError, match=r"line 3, column 'drawbar_pull': 'abc' is not a number"):
        calibrate(bad, WHEEL, SOIL, LOAD)
