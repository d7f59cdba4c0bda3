"""Smoke tests: the sweep-based experiment scripts run with --quick into a temporary directory.

Each script runs in its own subprocess (as a user would run it; all scripts at once) and
must write its PNG and CSV files and say so; --help must work without computing anything.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import load_script

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"

SCRIPTS = {
    "traction_vs_slip.py": dict(
        files=["traction_vs_slip.png", "traction_vs_slip.csv"],
        columns=["sinkage_model", "wheel", "slip", "sinkage_m", "drawbar_pull_N", "torque_Nm", "status"],
        rows=4 * 9,
        stdout=["flexible", "rigid", "equilibrium"],
    ),
    "width_diameter.py": dict(
        files=["width_diameter_curves.png", "width_diameter_maps.png", "width_diameter.csv",
               "width_diameter_trends.txt", "width_diameter_gradients.png"],
        columns=["slip", "width_m", "diameter_m", "sinkage_m", "compaction_resistance_N",
                 "bulldozing_resistance_N", "drawbar_pull_N", "status"],
        rows=4 * 6 * 5,
        stdout=["sinkage falls with width", "bulldozing resistance rises with width",
                "drawbar pull rises with diameter", "width matters more for sinkage"],
    ),
}


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory):
    """Run every script with --quick, all at once (their compilations overlap on the cores)."""
    running = {}
    for script in SCRIPTS:
        work = tmp_path_factory.mktemp(script[:-3])
        env = dict(os.environ, MPLBACKEND="Agg", MPLCONFIGDIR=str(work / "mpl"))
        command = [sys.executable, str(EXPERIMENTS / script), "--quick", "--out", str(work / "out")]
        running[script] = (work / "out", subprocess.Popen(command, cwd=work, env=env, text=True,
                                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE))
    done = {}
    for script, (out, proc) in running.items():
        stdout, stderr = proc.communicate(timeout=600)
        done[script] = (out, proc.returncode, stdout, stderr)
    return done


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_script_quick_run_writes_outputs(script, quick_runs):
    spec = SCRIPTS[script]
    out, returncode, stdout, stderr = quick_runs[script]
    assert returncode == 0, stderr[-3000:]
    for name in spec["files"]:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
        assert f"wrote {path}" in stdout
    for text in spec["stdout"]:
        assert text in stdout
    csv_path = next(out / f for f in spec["files"] if f.endswith(".csv"))
    with csv_path.open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == spec["rows"]
    for column in spec["columns"]:
        assert column in rows[0], column
    for row in rows:  # valid rows carry finite numbers, flagged rows are empty, never "nan"
        assert "nan" not in {v.lower() for v in row.values()}
    png = next(out / f for f in spec["files"] if f.endswith(".png"))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_script_help(script, capsys):
    # In-process (no computation happens before argument parsing): fast.
    module = load_script(EXPERIMENTS / script, script[:-3])
    with pytest.raises(SystemExit) as exit_info:
        module.main(["--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert "--quick" in text and "--out" in text
