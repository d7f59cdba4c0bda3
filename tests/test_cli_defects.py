"""Issue 12, item 5: `flexwheel predict` with invalid slips, and progress output to a file or pipe.

1. A table whose every slip is invalid prints the reasons and exits 1 (was a TypeError in `cli._table`).
2. An invalid slip's reason does not widen the table's columns.
3. A progress bar on a stream that is not a terminal writes plain lines, never carriage returns.
4. (Found later) `--json` wrote the model's placeholder numbers at invalid slips, and exited 0 with
   no valid slip: now null, with the status and reasons, and the table's exit status.
5. (Found later) With stdout and stderr in one pipe (`2>&1 | tee log`), the plain progress lines came
   out of order (stdout buffered in blocks): stdout is flushed before each line.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import flexwheel_jax as fw
from flexwheel_jax import cli
from flexwheel_jax.status import MESSAGES, NO_STATIC_EQUILIBRIUM
from flexwheel_jax.sensitivity import progress_bar

ROOT = Path(__file__).resolve().parents[1]
HEADS = ["slip"] + [f"{short} [{unit}]" for _, short, unit, _ in cli.QUANTITIES]


def tables(stdout: str) -> list[list[str]]:
    """The printed tables (title, header, rows), without the inputs line."""
    return [block.splitlines() for block in stdout.split("\n\n")[1:]]


def test_every_slip_invalid_prints_reasons_and_exits_1(capsys):
    # three slips, as in the next test: the same compiled kernels serve both
    code = cli.main(["predict", "--load", "1e7", "--slip", "0", "0.3", "0.6"])
    out, err = capsys.readouterr()
    assert code == 1
    assert "Traceback" not in err and "no valid slip" in err
    found = tables(out)
    assert found
    for title, header, *rows in found:
        assert header.split()[0] == "slip" and len(rows) == 3
        for row, slip in zip(rows, ("0.00", "0.30", "0.60")):
            assert row.startswith(f"{slip}  invalid: ")
            assert any(message in row for message in MESSAGES.values())
    assert MESSAGES[NO_STATIC_EQUILIBRIUM] in out  # in words


def test_some_invalid_slips_keep_column_widths_and_exit_0(capsys):
    code = cli.main(["predict", "--load", "30000", "--slip", "0", "0.5", "0.9"])
    out, err = capsys.readouterr()
    assert code == 0 and "Traceback" not in err and "no valid slip" not in err
    with_invalid = 0
    for title, header, *rows in tables(out):
        valid = [row for row in rows if "invalid" not in row]
        invalid = [row for row in rows if "invalid" in row]
        assert valid, title
        cells = [row.split() for row in valid]
        widths = [max([len(h)] + [len(c[i]) for c in cells]) for i, h in enumerate(HEADS)]
        assert header == "  ".join(h.rjust(w) for h, w in zip(HEADS, widths)), title
        assert all(len(row) == len(header) for row in valid)
        for row in invalid:
            assert row.startswith("0.90  invalid: ") and any(message in row for message in MESSAGES.values())
        with_invalid += bool(invalid)
    assert with_invalid  # the lyasko tables have 0.9 invalid (soil above the axle)


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_writes_plain_lines_when_not_a_tty():
    stream = io.StringIO()
    bar = progress_bar(desc="sizing", unit=" iteration", file=stream, leave=False)
    for i in range(40):
        bar.set_postfix_str(f"augmented Lagrangian: best feasible {i}")
        bar.update(1)
    bar.close()
    assert list(progress_bar(range(0, 10, 3), desc="model evaluations", unit="batch", file=stream)) == [0, 3, 6, 9]
    out = stream.getvalue()
    assert "\r" not in out
    assert out.splitlines() == ["sizing: started", "sizing: done at iteration 40 (augmented Lagrangian: best feasible 39)",
                                "model evaluations: started", "model evaluations: done at batch 4 of 4"]
    terminal = Terminal()  # on a terminal it is still a tqdm bar
    bar = progress_bar(desc="sizing", unit=" iteration", file=terminal, leave=False)
    bar.update(1)
    bar.close()
    assert "\r" in terminal.getvalue()


def test_progress_lines_keep_their_order_with_stdout_in_one_pipe():
    program = ("from flexwheel_jax.sensitivity import progress_bar\n"
               "print('before')\n"
               "for _ in progress_bar(range(2), desc='work', unit='batch'):\n"
               "    print('inside')\n"
               "print('after')\n")
    environment = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}   # stdout buffered, as by default
    run = subprocess.run([sys.executable, "-c", program], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, timeout=120, env=environment)
    assert run.returncode == 0, run.stdout
    assert run.stdout.splitlines() == ["before", "work: started", "inside", "inside", "work: done at batch 2 of 2",
                                       "after"]


def test_optimizer_progress_to_a_non_tty_stderr_has_no_carriage_returns(capsys):
    import flexwheel_jax.design as fwd

    problem = fwd.load_problem(ROOT / "tests" / "data" / "smoke.toml")
    result = fwd.optimize(problem, fwd.Options(starts=2), progress=True)
    err = capsys.readouterr().err
    assert result.feasible
    assert "\r" not in err
    lines = [line for line in err.splitlines() if line.startswith("sizing")]
    assert lines[0] == "sizing: started" and lines[-1].startswith("sizing: done at iteration ") and len(lines) == 2


def test_json_of_invalid_slips_has_null_numbers_reasons_and_the_exit_status(capsys):
    """--json: an invalid slip's quantities are null (never the model's placeholders), with its status
    bits and reasons; a model with no valid slip exits 1, as its table does."""
    assert cli.main(["predict", "--load", "60000", "--slip", "0", "0.9", "--model", "flexible",
                     "--sinkage", "lyasko", "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)["results"]
    assert entry["valid"] == [True, False] and entry["status"][0] == 0 and entry["status"][1] != 0
    assert entry["reasons"][0] == [] and entry["reasons"][1] == fw.status.describe(entry["status"][1])
    assert entry["drawbar_pull"][1] is None and entry["sinkage"][1] is None
    assert isinstance(entry["drawbar_pull"][0], float)
    assert cli.main(["predict", "--load", "1e7", "--slip", "0.1", "0.5", "--model", "flexible", "--sinkage",
                     "lyasko", "--json"]) == 1
    captured = capsys.readouterr()
    (entry,) = json.loads(captured.out)["results"]
    assert not any(entry["valid"]) and all(v is None for v in entry["torque"]) and all(entry["reasons"])
    assert "no valid slip" in captured.err and "reasons in the JSON" in captured.err
