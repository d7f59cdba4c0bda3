"""Smoke test: the sensitivity, uncertainty and calibration scripts run with --quick.

Each script runs in a subprocess writing into a temporary directory. The subprocesses share
a persistent JAX compilation cache (also temporary), so the model functions they have in
common (the batched Jacobian, the batched forward model) compile once: sensitivity.py and
uncertainty.py run side by side (one per core), then calibrate_demo.py reuses the Jacobian.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import load_script

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"

OUTPUTS = {
    "sensitivity.py": ["sensitivity_reference.csv", "sensitivity_vs_slip.csv", "sensitivity_vs_slip.png",
                       "sensitivity_tornado.png"],
    "uncertainty.py": ["uncertainty_summary.json", "uncertainty_quantiles.csv", "uncertainty_histogram.png"],
    "calibrate_demo.py": ["calibration_synthetic_data.csv", "calibration_fit.json", "calibration_fit.png"],
}


def launch(script, out, cache_dir):
    env = dict(os.environ, MPLBACKEND="Agg", JAX_COMPILATION_CACHE_DIR=str(cache_dir),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0.5")
    return subprocess.Popen([sys.executable, str(EXPERIMENTS / script), "--quick", "--out", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    cache_dir = tmp_path_factory.mktemp("jax_cache")
    outs = {script: tmp_path_factory.mktemp(script.removesuffix(".py")) for script in OUTPUTS}
    results = {}
    first = {s: launch(s, outs[s], cache_dir) for s in ("sensitivity.py", "uncertainty.py")}
    for script, proc in first.items():
        stdout, stderr = proc.communicate(timeout=600)
        results[script] = (proc.returncode, stdout, stderr)
    proc = launch("calibrate_demo.py", outs["calibrate_demo.py"], cache_dir)
    stdout, stderr = proc.communicate(timeout=600)
    results["calibrate_demo.py"] = (proc.returncode, stdout, stderr)
    return {s: (outs[s], *results[s]) for s in OUTPUTS}


@pytest.mark.parametrize("script", list(OUTPUTS))
def test_script_runs_quick_and_writes_its_outputs(script, runs):
    out, code, stdout, stderr = runs[script]
    assert code == 0, stdout + stderr
    for name in OUTPUTS[script]:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
        assert f"wrote {path}" in stdout
    if script == "calibrate_demo.py":
        record = json.loads((out / "calibration_fit.json").read_text())
        assert record["converged"] and set(record["fitted"]) == {"lam", "rebound"}
        assert "recovered within 3 standard errors" in stdout
    if script == "uncertainty.py":
        record = json.loads((out / "uncertainty_summary.json").read_text())
        assert record["samples"] == 2000 and 0.0 <= record["probability_negative_drawbar_pull"] <= 1.0


@pytest.mark.parametrize("script", list(OUTPUTS))
def test_script_help(script, capsys):
    # --help is parsed in-process (the scripts parse arguments before computing anything).
    module = load_script(EXPERIMENTS / script, f"study_{script.removesuffix('.py')}")
    with pytest.raises(SystemExit) as exit_info:
        module.parse_args(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert "--quick" in text and "--out" in text and "experiments/out" in text
