"""TOML schema helpers: the problem error and typed access to values, naming the file, section and key."""

from __future__ import annotations

import math
from typing import Mapping

__all__ = ["ProblemError"]


class ProblemError(ValueError):
    """A design problem that cannot be set up; the message names the file, section and key."""


class _Reader:
    """Typed access to TOML values with errors that name the file, section and key."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, section: str, key: str, message: str):
        where = f"[{section}] {key}" if section else key
        raise ProblemError(f"{self.source}: {where}: {message}")

    def unknown(self, section: str, table: Mapping, allowed, what="key"):
        for key in table:
            if key not in allowed:
                label = f"[{section}] " if section else ""
                raise ProblemError(f"{self.source}: unknown {what} {label}{key!r}; allowed: {', '.join(allowed)}")

    def number(self, section: str, key: str, value, *, low=None, low_inclusive=True, high=None,
               high_inclusive=True, unit="") -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(section, key, f"expected a number ({unit}), got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(section, key, f"expected a finite number ({unit}), got {value!r}")
        bad_low = low is not None and (value < low if low_inclusive else value <= low)
        bad_high = high is not None and (value > high if high_inclusive else value >= high)
        if bad_low or bad_high:
            left = "[" if low_inclusive else "("
            right = "]" if high_inclusive and high is not None else ")"
            lo = "-inf" if low is None else f"{low:g}"
            hi = "inf" if high is None else f"{high:g}"
            self.fail(section, key, f"{value:g} is outside {left}{lo}, {hi}{right} {unit}".rstrip())
        return value


def _range_number(reader: _Reader, section: str, key: str, value, rng) -> float:
    lo, hi, lo_in, hi_in, unit = rng
    return reader.number(section, key, value, low=None if math.isinf(lo) else lo, low_inclusive=lo_in,
                         high=None if math.isinf(hi) else hi, high_inclusive=hi_in, unit=unit)
