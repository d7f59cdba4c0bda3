"""The `flexwheel predict` CLI, and the package's walls (no x64 on import, physics imports no drivers)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "JAX_PLATFORMS": "cpu"}


def run(*args, check=True):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT, env=ENV,
                          check=check, timeout=600)


def test_predict_json_matches_library():
    out = run("-m", "flexwheel_jax.cli", "predict", "--slip", "0.2", "--model", "flexible", "--sinkage", "lyasko", "--json")
    payload = json.loads(out.stdout)
    (entry,) = payload["results"]
    import flexwheel_jax as fw

    expected = fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, 0.2)
    assert entry["drawbar_pull"][0] == pytest.approx(float(expected.drawbar_pull), rel=1e-12)
    assert entry["valid"] == [True]


def test_predict_table_and_bad_input_message():
    out = run("-m", "flexwheel_jax.cli", "predict", "--slip", "0", "0.4", "--gravity", "1.62", "--sinkage",
              "equilibrium", "--model", "rigid", "--model", "wong_reece+lugs", "--float32")
    assert "rigid wheel, equilibrium sinkage" in out.stdout and "DP [N]" in out.stdout
    assert "wong_reece + lugs (Wong–Reece)" in out.stdout and "flexible wheel" not in out.stdout
    clash = run("-m", "flexwheel_jax.cli", "predict", "--model", "flexible", "--tread", "none", "--a0", "1.5",
                check=False)
    assert clash.returncode == 2 and "Model.a0 = 1.5" in clash.stderr and "Traceback" not in clash.stderr
    bad = run("-m", "flexwheel_jax.cli", "predict", "--width", "-0.2", check=False)
    assert bad.returncode == 2
    assert "Wheel.width = -0.2" in bad.stderr and "Traceback" not in bad.stderr


def test_import_does_not_enable_x64_and_physics_imports_no_drivers():
    code = (
        "import sys, jax, flexwheel_jax as fw\n"
        "assert not jax.config.jax_enable_x64\n"
        "assert 'matplotlib' not in sys.modules, 'physics imported matplotlib'\n"
        "assert 'optax' not in sys.modules and 'flexwheel_jax.design' not in sys.modules, 'imported the optimiser'\n"
        "r = fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, 0.2)\n"
        "assert r.drawbar_pull.dtype == jax.numpy.float32\n"
        "print(float(r.drawbar_pull))\n"
    )
    code += "import flexwheel_jax.design as fwd\nassert fw.design is fwd and fw.design.Options\n"
    out = run("-c", code)
    import flexwheel_jax as fw

    float64 = float(fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, 0.2).drawbar_pull)
    # float32 accuracy (docs/model.md): forces within 1e-4 of the load
    assert abs(float(out.stdout) - float64) < 1e-4 * 4000.0
