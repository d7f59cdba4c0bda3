"""Command-line values of the scripts (`flexwheel_jax.script_arguments`): a value outside its range
stops a script while its arguments are parsed, before any computation, with one error line that
names the option, the value and the range (exit status 2); output paths that cannot be written
are refused before the work, not after it."""

import argparse
import math
from pathlib import Path

import pytest
from helpers import load_script
from hypothesis import given
from hypothesis import strategies as st

from flexwheel_jax import params
from flexwheel_jax import script_arguments as arg

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
SIZE_WHEEL = ROOT / "optimize" / "size_wheel.py"
MISSION = ROOT / "optimize" / "problems" / "pressurized_rover_mission.toml"


# ----------------------------------------------------------------------------- the types

@given(st.integers(-50, 50), st.integers(-5, 5), st.one_of(st.none(), st.integers(5, 20)))
def test_count_accepts_exactly_the_integers_in_its_range(value, low, high):
    parse = arg.count(low, high)
    inside = value >= low and (high is None or value <= high)
    if inside:
        assert parse(str(value)) == value
    else:
        with pytest.raises(argparse.ArgumentTypeError, match=f"^{value} is outside the valid range \\[{low}, "):
            parse(str(value))


@pytest.mark.parametrize("text", ["x", "1.5", "", "nan"])
def test_count_refuses_text_that_is_no_integer(text):
    with pytest.raises(argparse.ArgumentTypeError, match="is not an integer"):
        arg.count(1)(text)


@given(st.floats(-3.0, 3.0), st.booleans(), st.booleans())
def test_number_honours_open_and_closed_ends(value, low_closed, high_closed):
    parse = arg.number(-1.0, 1.0, low_closed=low_closed, high_closed=high_closed)
    inside = (value >= -1.0 if low_closed else value > -1.0) and (value <= 1.0 if high_closed else value < 1.0)
    if inside:
        assert parse(repr(value)) == value
    else:
        with pytest.raises(argparse.ArgumentTypeError, match="is outside the valid range"):
            parse(repr(value))
    for end, closed in ((-1.0, low_closed), (1.0, high_closed)):
        assert _accepts(parse, repr(end)) == closed


@pytest.mark.parametrize("text", ["nan", "inf", "-inf"])
def test_number_refuses_values_that_are_not_finite(text):
    with pytest.raises(argparse.ArgumentTypeError, match="is outside the valid range \\[0, inf\\)"):
        arg.number(0.0)(text)


def _accepts(parse, text: str) -> bool:
    try:
        parse(text)
    except argparse.ArgumentTypeError:
        return False
    return True


@pytest.mark.parametrize("ranges", [params.WHEEL_RANGES, params.SOIL_RANGES, params.OPERATING_RANGES])
def test_quantity_accepts_what_the_model_accepts(ranges):
    # At and beside each end of every field's range, the script accepts a value exactly when the
    # library's own range check does.
    for name, rng in ranges.items():
        probes = [v for v in (rng[0], rng[1], rng[0] - 0.5, rng[1] + 0.5, rng[0] + 0.25, -1.0, 0.0, 0.5, 1.0, 2.0)
                  if math.isfinite(v)]
        for value in probes:
            assert _accepts(arg.quantity(name), repr(value)) == bool(params._in_range(value, rng)), (name, value)


@pytest.mark.parametrize("name, text, words", [("lam", "1.5", "1.5 is outside the valid range (0, 1] -"),
                                               ("density", "-3", "-3 is outside the valid range (0, inf) kg/m^3"),
                                               ("slip", "1", "1 is outside the valid range [0, 1) -")])
def test_quantity_names_the_librarys_interval_and_unit(name, text, words):
    with pytest.raises(argparse.ArgumentTypeError) as refused:
        arg.quantity(name)(text)
    assert str(refused.value) == words


def test_quantity_of_an_unknown_field():
    with pytest.raises(KeyError, match="no valid range for 'colour'"):
        arg.quantity("colour")


def test_ordered_stops_with_both_options_and_values(capsys):
    parser = argparse.ArgumentParser(prog="study.py")
    arg.ordered(parser, "--slip-min", 0.1, "--slip-max", 0.8)          # in order: nothing happens
    with pytest.raises(SystemExit) as stop:
        arg.ordered(parser, "--slip-min", 0.9, "--slip-max", 0.1)
    assert stop.value.code == 2
    assert "study.py: error: --slip-min 0.9 must be below --slip-max 0.1" in capsys.readouterr().err


def test_check_writable(tmp_path):
    target = tmp_path / "new" / "deeper" / "result.json"
    arg.check_writable(target)
    assert target.parent.is_dir() and not target.exists()          # the directory is made, the file is not
    target.write_text("{}")
    arg.check_writable(target)
    assert target.read_text() == "{}"                              # an existing file is left as it was
    with pytest.raises(ValueError, match="is a directory, not a file"):
        arg.check_writable(tmp_path)
    blocker = tmp_path / "plain_file"
    blocker.write_text("")
    with pytest.raises(ValueError, match=f"cannot create the directory {blocker}"):
        arg.check_writable(blocker / "result.json")


def test_output_directory(tmp_path):
    made = arg.output_directory(str(tmp_path / "a" / "b"))
    assert made == tmp_path / "a" / "b" and made.is_dir() and not any(made.iterdir())
    (tmp_path / "file").write_text("")
    with pytest.raises(argparse.ArgumentTypeError, match="is a file, not a directory"):
        arg.output_directory(str(tmp_path / "file"))
    with pytest.raises(argparse.ArgumentTypeError, match="cannot create the directory"):
        arg.output_directory(str(tmp_path / "file" / "out"))


# ----------------------------------------------------------------------------- the scripts

BAD_ARGUMENTS = [
    ("traction_vs_slip.py", ["--points", "1"], "argument --points: 1 is outside the valid range [2, inf)"),
    ("traction_vs_slip.py", ["--slip-max", "1.5"], "argument --slip-max: 1.5 is outside the valid range (0, 1)"),
    ("traction_vs_slip.py", ["--diameter", "-1"], "argument --diameter: -1 is outside the valid range (0, inf) m"),
    ("sensitivity.py", ["--slip-points", "0"], "argument --slip-points: 0 is outside the valid range [2, inf)"),
    ("sensitivity.py", ["--perturbation", "-1"], "argument --perturbation: -1 is outside the valid range (0, 1)"),
    ("sensitivity.py", ["--top", "0"], "argument --top: 0 is outside the valid range [1, inf)"),
    ("sensitivity.py", ["--slip-min", "0.9", "--slip-max", "0.1"], "--slip-min 0.9 must be below --slip-max 0.1"),
    ("sensitivity.py", ["--width", "-2"], "argument --width: -2 is outside the valid range (0, inf) m"),
    ("sensitivity.py", ["--slip", "1.5"], "argument --slip: 1.5 is outside the valid range [0, 1) -"),
    ("uncertainty.py", ["--samples", "0"], "argument --samples: 0 is outside the valid range [1, inf)"),
    ("uncertainty.py", ["--bins", "0"], "argument --bins: 0 is outside the valid range [1, inf)"),
    ("uncertainty.py", ["--cov", "-0.1"], "argument --cov: -0.1 is outside the valid range [0, inf)"),
    ("uncertainty.py", ["--chunk-size", "0"], "argument --chunk-size: 0 is outside the valid range [1, inf)"),
    ("uncertainty.py", ["--fields", "colour"], "argument --fields: invalid choice: 'colour'"),
    ("uncertainty.py", ["--load", "0"], "argument --load: 0 is outside the valid range (0, inf) N"),
    ("calibrate_demo.py", ["--rows", "0"], "argument --rows: 0 is outside the valid range [2, inf)"),
    ("calibrate_demo.py", ["--noise", "-1"], "argument --noise: -1 is outside the valid range [0, inf)"),
    ("calibrate_demo.py", ["--missing", "1.5"], "argument --missing: 1.5 is outside the valid range [0, 1)"),
    ("calibrate_demo.py", ["--slip-min", "0.9", "--slip-max", "0.1"], "--slip-min 0.9 must be below --slip-max 0.1"),
    ("validation.py", ["--points", "0"], "argument --points: 0 is outside the valid range [2, inf)"),
    ("width_diameter.py", ["--points", "0", "5"], "argument --points: 0 is outside the valid range [2, inf)"),
    ("width_diameter.py", ["--width", "0.5", "0.2"], "--width MIN 0.5 must be below MAX 0.2"),
    ("width_diameter.py", ["--check-slips", "1.5"], "argument --check-slips: 1.5 is outside the valid range [0, 1) -"),
    ("profile_model.py", ["--repeats", "0"], "argument --repeats: 0 is outside the valid range [1, inf)"),
    ("slsqp_comparison.py", ["--starts", "0"], "argument --starts: 0 is outside the valid range [1, inf)"),
    ("robust_design.py", ["--starts", "0"], "argument --starts: 0 is outside the valid range [1, inf)"),
    ("pareto_vs_nsga2.py", ["--points", "2"], "argument --points: 2 is outside the valid range [3, 256]"),
    ("benchmark.py", ["--grid", "1"], "argument --grid: 1 is outside the valid range [2, inf)"),
    ("benchmark.py", ["--devices", "0"], "argument --devices: 0 is outside the valid range [1, inf)"),
]


@pytest.mark.parametrize("script, argv, words", BAD_ARGUMENTS,
                         ids=[f"{s.removesuffix('.py')}{''.join(a[:1])}" for s, a, _ in BAD_ARGUMENTS])
def test_script_stops_at_a_bad_value_with_one_error_line(script, argv, words, capsys, tmp_path):
    module = load_script(EXPERIMENTS / script, f"arguments_{script.removesuffix('.py')}")
    with pytest.raises(SystemExit) as stop:
        module.parse_args(argv + ["--out", str(tmp_path / "out")])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert f": error: {words}" in err, err
    assert "Traceback" not in err and err.count("error:") == 1


def test_out_that_cannot_be_a_directory_stops_the_study(tmp_path, capsys):
    (tmp_path / "taken").write_text("")
    module = load_script(EXPERIMENTS / "traction_vs_slip.py", "arguments_traction_vs_slip")
    with pytest.raises(SystemExit) as stop:
        module.parse_args(["--out", str(tmp_path / "taken")])
    assert stop.value.code == 2
    assert f"argument --out: {tmp_path / 'taken'} is a file, not a directory" in capsys.readouterr().err


SIZE_WHEEL_BAD = [
    (["--starts", "0"], "argument --starts: 0 is outside the valid range [1, inf)"),
    (["--grid", "1"], "argument --grid: 1 is outside the valid range [2, inf)"),
    ([str(MISSION), "--points", "0"], "argument --points: 0 is outside the valid range [3, 256]"),
    (["--points", "8"], "--points needs a mission problem ([vehicle] and [[conditions]])"),
    (["--plot", "{tmp}/figure.xyz"], "--plot {tmp}/figure.xyz: matplotlib cannot write '.xyz' figures; use one of"),
    (["--plot", "{tmp}"], "--plot: {tmp} is a directory, not a file"),
    (["--json", "{tmp}/file/result.json"], "--json: cannot create the directory {tmp}/file"),
]


@pytest.mark.parametrize("argv, words", SIZE_WHEEL_BAD, ids=[" ".join(a[-2:]) for a, _ in SIZE_WHEEL_BAD])
def test_size_wheel_refuses_bad_options_before_any_work(argv, words, tmp_path, capsys):
    # In-process: every one of these stops before the first compilation (the optimiser's kernel
    # would take seconds), with one error line and exit status 2, and writes nothing.
    (tmp_path / "file").write_text("")
    script = load_script(SIZE_WHEEL, "arguments_size_wheel")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    try:
        status = script.main(argv + ["--quiet"])
    except SystemExit as stop:
        status = stop.code
    assert status == 2
    captured = capsys.readouterr()
    assert words.replace("{tmp}", str(tmp_path)) in captured.err, captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
