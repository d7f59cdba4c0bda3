"""Checked command-line values for the scripts: argparse `type=` callables with a valid range.

A value outside its range stops a script while its arguments are parsed, before any computation,
with argparse's one error line naming the option, the value and the range (exit status 2):

    traction_vs_slip.py: error: argument --points: 0 is outside the valid range [2, inf)
    width_diameter.py: error: argument --check-slips: 1.5 is outside the valid range [0, 1) -

Physical quantities take their ranges from the library's own (`params.WHEEL_RANGES`,
`SOIL_RANGES`, `OPERATING_RANGES`), so a script accepts exactly what the model does.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable, Optional

from .params import OPERATING_RANGES, SOIL_RANGES, WHEEL_RANGES, _in_range, _interval, _Range

__all__ = ["count", "number", "quantity", "ordered", "output_directory", "check_writable"]


def _checked(convert: Callable[[str], float], rng: _Range, kind: str) -> Callable[[str], float]:
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        if not (math.isfinite(value) and _in_range(value, rng)):
            raise argparse.ArgumentTypeError(f"{text} is outside the valid range {_interval(rng).rstrip()}")
        return value

    parse.__name__ = kind.replace(" ", "_")        # argparse names the type in some messages
    return parse


def count(low: int = 1, high: Optional[int] = None) -> Callable[[str], int]:
    """An integer in [low, high] (no upper end when `high` is None): grid points, samples, repeats."""
    return _checked(int, (low, math.inf, True, False, "") if high is None else (low, high, True, True, ""),
                    "an integer")


def number(low: float = -math.inf, high: float = math.inf, *, low_closed: bool = True, high_closed: bool = True,
           unit: str = "") -> Callable[[str], float]:
    """A finite float in the interval from `low` to `high` (finite ends closed unless told; `unit` is printed)."""
    closed = (low_closed and math.isfinite(low), high_closed and math.isfinite(high))
    return _checked(float, (low, high, *closed, unit), "a number")


def quantity(name: str) -> Callable[[str], float]:
    """A float in the library's valid range of the wheel, soil or operating field `name` (SI units:
    "diameter", "width", "lam", ..., "gravity", "load", "slip")."""
    for ranges in (WHEEL_RANGES, SOIL_RANGES, OPERATING_RANGES):
        if name in ranges:
            return _checked(float, ranges[name], "a number")
    raise KeyError(f"no valid range for {name!r}")


def ordered(parser: argparse.ArgumentParser, low_name: str, low: float, high_name: str, high: float) -> None:
    """Stop with a usage error (exit status 2) unless `low` < `high`: e.g. ("--slip-min", 0.9,
    "--slip-max", 0.1), or ("--width MIN", 0.5, "MAX", 0.2) for one option's two values."""
    if not low < high:
        parser.error(f"{low_name} {low:g} must be below {high_name} {high:g}")


def _writable_directory(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create the directory {path}: {err.strerror}") from None


def check_writable(path: Path) -> None:
    """Create the directory of the output file `path` and check that the file can be written there
    (by opening it to append, and removing it again if it did not exist). Raises `ValueError` saying
    why not: a directory in its place, a directory that cannot be created, no permission."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a directory, not a file")
    _writable_directory(path.parent)
    existed = path.exists()
    try:
        with open(path, "a"):
            pass
    except OSError as err:
        raise ValueError(f"cannot write {path}: {err.strerror}") from None
    if not existed:
        path.unlink()


def output_directory(text: str) -> Path:
    """argparse type of --out: the directory, created (with its parents) and checked to be writable."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a file, not a directory")
    try:
        check_writable(path / ".flexwheel-write-check")      # creates the directory, writes nothing
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return path
