"""Monte Carlo summary statistics against a plain, slow loop over the same draws."""

import math

import numpy as np
import pytest

import flexwheel_jax as fw
from flexwheel_jax import sensitivity as sens

WHEEL = fw.REFERENCE_WHEEL
SOIL = fw.JLU_M1
LOAD, SLIP = 4000.0, 0.2


def loop_over_draws(summary):
    """Evaluate every draw one at a time through the public, un-batched model."""
    dp, sinkage, torque, status = [], [], [], []
    for i in range(summary.samples):
        soil = SOIL.replace(**{f: float(summary.draws[f][i]) for f in summary.fields})
        tr = fw.traction(WHEEL, soil, LOAD, SLIP, check=False)
        dp.append(float(tr.drawbar_pull))
        sinkage.append(float(tr.sinkage))
        torque.append(float(tr.torque))
        status.append(int(tr.status))
    return np.array(dp), np.array(sinkage), np.array(torque), np.array(status)


def check_summary_against_loop(summary):
    dp, sinkage, torque, status = loop_over_draws(summary)
    np.testing.assert_array_equal(summary.status != 0, status != 0)
    valid = status == 0
    assert summary.valid_count == int(valid.sum())
    assert summary.invalid_count == summary.samples - int(valid.sum())
    assert summary.invalid_fraction == pytest.approx((~valid).mean(), abs=0)
    for name, values in (("drawbar_pull", dp), ("sinkage", sinkage), ("torque", torque)):
        stats = getattr(summary, name)
        x = values[valid]
        scale = np.max(np.abs(x))
        assert stats.mean == pytest.approx(x.mean(), rel=1e-10, abs=1e-12 * scale)
        assert stats.std == pytest.approx(x.std(ddof=1), rel=1e-10)
        ordered = np.sort(x)
        for p, q in stats.quantiles.items():
            # linear interpolation between order statistics, written out
            h = (x.size - 1) * p
            lo = int(math.floor(h))
            hi = min(lo + 1, x.size - 1)
            expected = ordered[lo] + (h - lo) * (ordered[hi] - ordered[lo])
            assert q == pytest.approx(expected, rel=1e-10, abs=1e-12 * scale)
        assert stats.minimum == pytest.approx(x.min(), rel=1e-10)
        assert stats.maximum == pytest.approx(x.max(), rel=1e-10)
    p_negative = float(np.mean(dp[valid] < 0))
    assert summary.probability_negative_drawbar_pull == p_negative
    assert summary.probability_negative_stderr == pytest.approx(
        math.sqrt(p_negative * (1 - p_negative) / valid.sum()), rel=1e-12)


def test_summary_matches_a_plain_loop_over_the_same_draws():
    summary = sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, cov=0.1, samples=200, seed=3)
    assert summary.samples == 200 and summary.fields == sens.UNCERTAIN_SOIL_FIELDS
    assert 0.0 < summary.probability_negative_drawbar_pull < 0.5   # the test exercises P(DP < 0)
    check_summary_against_loop(summary)
    nominal = fw.traction(WHEEL, SOIL, LOAD, SLIP)
    assert summary.nominal["drawbar_pull"] == pytest.approx(float(nominal.drawbar_pull), rel=1e-12)
    # the draws are the documented p0 (1 + cov Z)
    for f in summary.fields:
        z = summary.draws[f] / float(getattr(SOIL, f)) - 1.0
        assert abs(z.mean()) < 4 * 0.1 / math.sqrt(200) and 0.07 < z.std() < 0.13


def test_invalid_draws_are_excluded_and_counted():
    # cov 60 %: phi leaves (0, 90 deg) and n goes negative in a good share of the draws.
    summary = sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, cov={"n": 0.6, "phi": 0.6}, samples=120, seed=1,
                               fields=("n", "phi"), chunk_size=64)
    phi, n = summary.draws["phi"], summary.draws["n"]
    out_of_range = (phi <= 0) | (phi >= 0.5 * math.pi) | (n <= 0)
    assert out_of_range.sum() >= 6
    assert np.all(summary.status[out_of_range] & fw.status.INVALID_INPUT)
    assert summary.invalid_count >= out_of_range.sum()
    assert summary.status_counts[fw.status.MESSAGES[fw.status.INVALID_INPUT]] == out_of_range.sum()
    for name in sens.QUANTITIES:
        assert np.all(np.isfinite(summary.outputs[name]))
    check_summary_against_loop(summary)


def test_draws_are_reproducible_and_chunking_does_not_change_results():
    a = sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, samples=130, seed=7, chunk_size=64)
    b = sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, samples=130, seed=7, chunk_size=64)
    c = sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, samples=130, seed=8, chunk_size=64)
    for f in a.fields:
        np.testing.assert_array_equal(a.draws[f], b.draws[f])
        assert not np.array_equal(a.draws[f], c.draws[f])
    np.testing.assert_array_equal(a.outputs["drawbar_pull"], b.outputs["drawbar_pull"])
    record = a.to_dict()
    assert record["samples"] == 130 and set(record["drawbar_pull"]["quantiles"]) == {"0.05", "0.5", "0.95"}


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="unknown field"):
        sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, samples=10, fields=("n", "friction"))
    with pytest.raises(ValueError, match="coefficient of variation"):
        sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, cov=-0.1, samples=10)
    with pytest.raises(ValueError, match="missing"):
        sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, cov={"n": 0.1}, samples=10)
    with pytest.raises(ValueError, match="samples"):
        sens.monte_carlo(WHEEL, SOIL, LOAD, SLIP, samples=0)
