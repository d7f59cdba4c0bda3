"""Smoke test: experiments/pareto_vs_nsga2.py --quick runs (in a subprocess, into a temporary directory),
writes its CSV, markdown and figure, and prints positive, finite hypervolumes for both methods."""

from __future__ import annotations

import csv
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import fast_mission_text

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "pareto_vs_nsga2.py"
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|nan|inf"


@pytest.mark.slow
def test_quick_run_writes_outputs_and_positive_hypervolumes(tmp_path):
    pytest.importorskip("pymoo")
    out = tmp_path / "out"
    env = dict(os.environ, MPLBACKEND="Agg", MPLCONFIGDIR=str(tmp_path / "mpl"))
    problem = tmp_path / "mission_lyasko.toml"
    problem.write_text(fast_mission_text())      # the kernels of tests/test_mission.py, from the run's cache
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(out), "--problem", str(problem)],
                          cwd=tmp_path, env=env,
                          text=True, capture_output=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("pareto_vs_nsga2.csv", "pareto_vs_nsga2.md", "pareto_vs_nsga2.png"):
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
        assert f"wrote {path}" in proc.stdout
    line = re.search(rf"hypervolume \(reference .*\): ours ({NUMBER}), NSGA-II (.*)", proc.stdout)
    assert line, proc.stdout[-3000:]
    values = [float(line.group(1))] + [float(v) for v in line.group(2).split(",")]
    assert all(math.isfinite(v) and v > 0 for v in values), values
    with (out / "pareto_vs_nsga2.csv").open() as handle:
        methods = {row["method"] for row in csv.DictReader(handle)}
    assert methods == {"epsilon-constraint", "NSGA-II"}
    markdown = (out / "pareto_vs_nsga2.md").read_text()
    assert "NSGA-II" in markdown and "epsilon-constraint" in markdown
    assert re.search(r"(MET|MISSED)", proc.stdout)
