"""Smoke test of experiments/benchmark.py: the --quick run completes and reports every measurement.

The speed targets themselves are measured by the full benchmark, not asserted in tests
(timings depend on the machine); accuracy is asserted here because it does not.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


def test_quick_benchmark_reports_every_measurement(tmp_path):
    env = dict(os.environ, JAX_NUM_CPU_DEVICES="2")
    proc = subprocess.run([sys.executable, str(EXPERIMENTS / "benchmark.py"), "--quick", "--out", str(tmp_path)],
                          capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((tmp_path / "benchmark.json").read_text())
    assert result["config"]["devices"] == 2
    assert "commit" in result["config"]
    for model in ("lyasko", "equilibrium", "wong_reece"):
        forward = result["forward"][model]
        assert forward["points"] == 8**3 and forward["rate_per_s"] > 0 and forward["valid_fraction"] > 0.9
        accuracy = result["accuracy"][model]
        assert accuracy["validity_disagreements"] == 0
        assert accuracy["valid"] >= 8
        assert max(accuracy["max_error"].values()) <= 1e-8
    for key in ("scipy", "scipy_equilibrium", "scipy_wong_reece"):
        assert result[key]["rate_per_s"] > 0
        assert result[key]["max_drawbar_pull_error_vs_sweep"] <= 1e-8
    gradient = result["gradient"]
    for mode in ("jacfwd", "vjp"):
        assert gradient[mode]["compile_s"] > 0 and gradient[mode]["cost_vs_forward"] > 0
    assert gradient["best_mode"] in ("jacfwd", "vjp")
    assert result["gradient_sweep"]["cost_vs_forward"] > 0 and result["gradient_sweep"]["points"] == 8**3
    for row in ("forward, fw.sweep lyasko", "speed-up over SciPy", "max error vs SciPy, equilibrium",
                "gradient d DP/d(D, B, lam)", "compile, gradient", "forward, fw.sweep wong_reece",
                "max error vs SciPy, wong_reece", "fw.sweep(gradients=(D, B, lam))"):
        assert row in proc.stdout
    assert f"wrote {tmp_path / 'benchmark.json'}" in proc.stdout


def test_benchmark_help_runs_without_computing():
    proc = subprocess.run([sys.executable, str(EXPERIMENTS / "benchmark.py"), "--help"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0
    assert "--quick" in proc.stdout and "benchmark.json" in proc.stdout
