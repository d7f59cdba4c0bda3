"""Reader for measured single-wheel test data (one CSV row per operating point).

The schema is that of ``single_wheel_tests.csv`` (the shared data set of digitised
single-wheel testbed measurements). The file is a comma-separated table with one header
line; ``csv`` quoting is honoured (a quoted cell may contain commas), lines whose first
non-blank character is ``#`` and blank lines are skipped (outside quoted cells), and a
UTF-8 byte-order mark and CRLF line endings are accepted. Columns may come in any order.

Required columns (every cell must hold a finite number, except ``dataset`` and ``case``
which must be non-empty text):

==================  ============  ==================================================
column              unit          valid range
==================  ============  ==================================================
``dataset``         text          source of the row, e.g. ``ding2011``
``case``            text          row id
``wheel_radius``    m             > 0
``wheel_width``     m             > 0
``grouser_height``  m             >= 0 (0 for a smooth wheel)
``grouser_count``   -             a non-negative integer (0 for a smooth wheel)
``load``            N             > 0 (vertical wheel load W)
``slip``            -             [0, 1), i = 1 - v/(omega r)
``n``               -             > 0 (Bekker sinkage exponent)
``kc``              N/m^(n+1)     any finite value (Bekker cohesive modulus)
``kphi``            N/m^(n+2)     > 0 (Bekker frictional modulus)
``c``               Pa            >= 0 (cohesion)
``phi_deg``         deg           (0, 90) (internal friction angle, in DEGREES)
``K``               m             > 0 (Janosi shear deformation modulus)
``density``         kg/m^3        > 0 (bulk density)
``gravity``         m/s^2         > 0 (9.81 in a soil bin on Earth)
==================  ============  ==================================================

and, per row, the Bekker modulus ``kc / wheel_width + kphi`` must be > 0 (``kc`` may be
negative, e.g. as a least-squares artefact of a bevameter fit).

Measured columns (``MEASURED_COLUMNS``): ``drawbar_pull`` (N), ``sinkage`` (m) and
``torque`` (N m). Each column must be present in the header, but a cell may be empty
(or ``nan``) where the quantity was not measured; it is then read as NaN. A measured
value must otherwise be finite.

Any other column (``soil``, ``quality``, ``source``, ...) is optional and kept verbatim as
text in `SingleWheelTests.extra`; columns with an empty header name are ignored.

All numeric values are stored in SI units as float64 NumPy arrays; the friction angle is
converted to radians and stored as ``phi`` (the unit of `flexwheel_jax.Soil.phi`).
Errors raise `MeasurementError` (a `ValueError`) naming the file and, where relevant, the
1-based CSV line, the column, the bad value and the valid range, e.g.::

    data.csv: line 7, column 'phi_deg': 95 is outside (0, 90) deg

This module uses only the standard library and NumPy.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
import os
from typing import Any, Iterator

import numpy as np

__all__ = [
    "REQUIRED_COLUMNS",
    "MEASURED_COLUMNS",
    "COLUMN_UNITS",
    "COLUMN_RANGES",
    "MeasurementError",
    "SingleWheelTests",
    "read_single_wheel_tests",
]

#: Columns every file must have, with a value in every row.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "dataset", "case",
    "wheel_radius", "wheel_width", "grouser_height", "grouser_count",
    "load", "slip",
    "n", "kc", "kphi", "c", "phi_deg", "K", "density", "gravity",
)
#: Columns every file must have; an empty cell means "not measured" (NaN).
MEASURED_COLUMNS: tuple[str, ...] = ("drawbar_pull", "sinkage", "torque")

_TEXT_COLUMNS = ("dataset", "case")
_NUMERIC_REQUIRED = tuple(c for c in REQUIRED_COLUMNS if c not in _TEXT_COLUMNS)

#: Unit of every numeric column as written in the file.
COLUMN_UNITS: dict[str, str] = {
    "wheel_radius": "m",
    "wheel_width": "m",
    "grouser_height": "m",
    "grouser_count": "-",
    "load": "N",
    "slip": "-",
    "drawbar_pull": "N",
    "sinkage": "m",
    "torque": "N m",
    "n": "-",
    "kc": "N/m^(n+1)",
    "kphi": "N/m^(n+2)",
    "c": "Pa",
    "phi_deg": "deg",
    "K": "m",
    "density": "kg/m^3",
    "gravity": "m/s^2",
}

_inf = math.inf
# (lower, upper, lower_inclusive, upper_inclusive, unit), as in flexwheel_jax.params.
#: Valid range of every required numeric column (values must also be finite).
COLUMN_RANGES: dict[str, tuple[float, float, bool, bool, str]] = {
    "wheel_radius": (0.0, _inf, False, False, "m"),
    "wheel_width": (0.0, _inf, False, False, "m"),
    "grouser_height": (0.0, _inf, True, False, "m"),
    "grouser_count": (0.0, _inf, True, False, "-"),
    "load": (0.0, _inf, False, False, "N"),
    "slip": (0.0, 1.0, True, False, "-"),
    "n": (0.0, _inf, False, False, "-"),
    "kc": (-_inf, _inf, False, False, "N/m^(n+1)"),
    "kphi": (0.0, _inf, False, False, "N/m^(n+2)"),
    "c": (0.0, _inf, True, False, "Pa"),
    "phi_deg": (0.0, 90.0, False, False, "deg"),
    "K": (0.0, _inf, False, False, "m"),
    "density": (0.0, _inf, False, False, "kg/m^3"),
    "gravity": (0.0, _inf, False, False, "m/s^2"),
}

# Dataclass field name -> CSV column (only phi differs).
_FIELD_COLUMNS: dict[str, str] = {
    **{c: c for c in _NUMERIC_REQUIRED if c != "phi_deg"},
    "phi": "phi_deg",
    **{c: c for c in MEASURED_COLUMNS},
}
_SOIL_FIELDS = ("n", "kc", "kphi", "c", "phi", "K", "density", "gravity")


class MeasurementError(ValueError):
    """A measurement file that is missing, unreadable or violates the schema."""


def _interval(rng) -> str:
    lo, hi, lo_in, hi_in, unit = rng
    fmt = lambda v: ("-inf" if v < 0 else "inf") if math.isinf(v) else f"{v:g}"
    return f"{'[' if lo_in else '('}{fmt(lo)}, {fmt(hi)}{']' if hi_in else ')'} {unit}"


def _in_range(x: float, rng) -> bool:
    lo, hi, lo_in, hi_in, _ = rng
    return (x >= lo if lo_in else x > lo) and (x <= hi if hi_in else x < hi)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)  # own copy
    a.flags.writeable = False
    return a


def _num(x: float) -> str:
    """Compact number for labels: integers above 10, two significant digits below."""
    return f"{x:.0f}" if abs(x) >= 10 else f"{x:.2g}"


@dataclasses.dataclass(frozen=True, eq=False)
class SingleWheelTests:
    """Measured single-wheel operating points, one entry per CSV row, in SI units.

    Every numeric attribute is a read-only float64 array of length ``len(self)``.
    Equality and hashing are by identity (the fields are arrays).

    Attributes:
        path: the file the rows were read from.
        dataset, case: source and row id of each row.
        wheel_radius, wheel_width, grouser_height: m.
        grouser_count: number of grousers (float array holding integers).
        load: vertical wheel load (N).
        slip: slip ratio (-).
        drawbar_pull (N), sinkage (m), torque (N m): measured; NaN where not measured.
        n, kc, kphi, c, K, density, gravity: soil parameters in the units of
            `flexwheel_jax.Soil`.
        phi: internal friction angle (rad), converted from the ``phi_deg`` column.
        lines: 1-based CSV line number where each row starts (int array).
        extra: any other column, as text: column name -> tuple of str.
    """

    path: str
    dataset: tuple[str, ...]
    case: tuple[str, ...]
    wheel_radius: np.ndarray
    wheel_width: np.ndarray
    grouser_height: np.ndarray
    grouser_count: np.ndarray
    load: np.ndarray
    slip: np.ndarray
    drawbar_pull: np.ndarray
    sinkage: np.ndarray
    torque: np.ndarray
    n: np.ndarray
    kc: np.ndarray
    kphi: np.ndarray
    c: np.ndarray
    phi: np.ndarray
    K: np.ndarray
    density: np.ndarray
    gravity: np.ndarray
    lines: np.ndarray
    extra: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.case)

    def __repr__(self) -> str:
        return (f"SingleWheelTests({self.path!r}, {len(self)} rows, "
                f"datasets={tuple(self.datasets())!r})")

    def _indices(self, mask_or_indices) -> np.ndarray:
        size = len(self)
        if isinstance(mask_or_indices, slice):
            return np.arange(size)[mask_or_indices]
        sel = np.asarray(mask_or_indices)
        if sel.dtype == bool:
            if sel.shape != (size,):
                raise ValueError(f"boolean mask of shape {sel.shape} does not match {size} rows")
            return np.flatnonzero(sel)
        if sel.size == 0:
            return np.zeros(0, dtype=int)
        if not np.issubdtype(sel.dtype, np.integer):
            raise TypeError(f"select() takes a boolean mask or integer indices, not {sel.dtype}")
        sel = np.atleast_1d(sel).ravel()
        if np.any((sel >= size) | (sel < -size)):
            raise IndexError(f"row index out of range for {size} rows: {sel.tolist()}")
        return sel

    def select(self, mask_or_indices) -> "SingleWheelTests":
        """A new `SingleWheelTests` with the rows picked by a boolean mask, indices or a slice."""
        idx = self._indices(mask_or_indices)
        pick = lambda t: tuple(t[i] for i in idx)
        arrays = {f: _readonly(getattr(self, f)[idx]) for f in _FIELD_COLUMNS}
        return SingleWheelTests(
            path=self.path,
            dataset=pick(self.dataset),
            case=pick(self.case),
            lines=_readonly(self.lines[idx]),
            extra={k: pick(v) for k, v in self.extra.items()},
            **arrays,
        )

    def datasets(self) -> list[str]:
        """Distinct dataset names, in order of first appearance."""
        return list(dict.fromkeys(self.dataset))

    def wheels(self) -> list[tuple[str, np.ndarray]]:
        """Group the rows by wheel test setup: one ``(label, row indices)`` per group.

        A group is one distinct (dataset, wheel_radius, wheel_width, grouser_height,
        grouser_count, load, soil parameters) combination, in order of first appearance;
        its rows are the slip sweep of one plot panel. Labels read e.g.
        ``"ding2011 R157 b165 smooth 80N"`` or ``"ding2011 R157 b165 30x10mm lugs 80N"``
        (radius and width in mm); clashing labels get the soil name or a ``#k`` suffix.
        """
        groups: dict[tuple, list[int]] = {}
        for i in range(len(self)):
            key = (self.dataset[i],
                   *(float(getattr(self, f)[i]) for f in
                     ("wheel_radius", "wheel_width", "grouser_height", "grouser_count", "load",
                      *_SOIL_FIELDS)))
            groups.setdefault(key, []).append(i)

        def label(rows: list[int]) -> str:
            i = rows[0]
            count, height = self.grouser_count[i], self.grouser_height[i]
            tread = ("smooth" if count == 0 and height == 0
                     else f"{count:.0f}x{_num(1e3 * height)}mm lugs")
            return (f"{self.dataset[i]} R{_num(1e3 * self.wheel_radius[i])} "
                    f"b{_num(1e3 * self.wheel_width[i])} {tread} {_num(self.load[i])}N")

        labels = [label(rows) for rows in groups.values()]
        soils = self.extra.get("soil")
        if soils is not None and len(set(labels)) < len(labels):
            labels = [
                f"{lab} ({soils[rows[0]]})" if labels.count(lab) > 1 and soils[rows[0]] else lab
                for lab, rows in zip(labels, groups.values())
            ]
        seen: dict[str, int] = {}
        unique = []
        for lab in labels:
            if labels.count(lab) > 1:
                seen[lab] = seen.get(lab, 0) + 1
                lab = f"{lab} #{seen[lab]}"
            unique.append(lab)
        return [(lab, np.asarray(rows, dtype=int)) for lab, rows in zip(unique, groups.values())]


def _records(handle) -> Iterator[tuple[int, list[str]]]:
    """Yield (line where the record starts, cells), skipping comment and blank lines."""
    state: dict[str, Any] = {"at_start": True, "start": 0, "line": 0}

    def lines():
        for raw in handle:
            state["line"] += 1
            if state["at_start"]:
                stripped = raw.strip()
                if not stripped or stripped.startswith("#"):
                    continue
                state["start"] = state["line"]
                state["at_start"] = False
            yield raw

    reader = csv.reader(lines(), strict=True)
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise _CsvError(state["start"] or state["line"], str(exc)) from exc
        yield state["start"], row
        state["at_start"] = True


class _CsvError(Exception):
    def __init__(self, line: int, message: str):
        super().__init__(message)
        self.line = line
        self.message = message


def read_single_wheel_tests(path: str | os.PathLike) -> SingleWheelTests:
    """Read and validate a single-wheel test CSV (schema in the module docstring).

    Raises:
        MeasurementError: the file is missing, unreadable or empty, a required or measured
            column is missing, or a cell is empty, non-numeric, non-finite or out of range;
            the message names the file, line, column, value and valid range.
    """
    name = os.fspath(path)
    fail = functools.partial(_fail, name)
    records = _read_records(name, fail)
    header_line, columns, named = _header(records, fail)
    rows = records[1:]
    if not rows:
        fail(f"no data rows after the header (line {header_line})")

    extra_columns = [c for c in named if c not in REQUIRED_COLUMNS and c not in MEASURED_COLUMNS]
    values: dict[str, list[float]] = {c: [] for c in (*_NUMERIC_REQUIRED, *MEASURED_COLUMNS)}
    text: dict[str, list[str]] = {c: [] for c in (*_TEXT_COLUMNS, *extra_columns)}
    lines: list[int] = []
    for line, cells in rows:
        row, short = _row_cells(line, cells, columns, header_line, fail)
        for col in named:
            cell = row[col]
            if col in text:
                if col in _TEXT_COLUMNS and not cell:
                    fail("empty cell in a required column" + (
                        f" (the row has only {len(cells)} cells)" if short else ""), line, col)
                text[col].append(cell)
            else:
                values[col].append(_number(cell, col, line, len(cells) if short else None, fail))
        _check_modulus(values["kc"][-1], values["kphi"][-1], values["wheel_width"][-1], line, fail)
        lines.append(line)

    arrays = {f: _readonly(np.asarray(values[c], dtype=np.float64))
              for f, c in _FIELD_COLUMNS.items()}
    arrays["phi"] = _readonly(np.deg2rad(arrays["phi"]))
    return SingleWheelTests(
        path=name,
        dataset=tuple(text["dataset"]),
        case=tuple(text["case"]),
        lines=_readonly(np.asarray(lines, dtype=np.int64)),
        extra={c: tuple(text[c]) for c in extra_columns},
        **arrays,
    )


def _fail(name: str, message: str, line: int | None = None, column: str | tuple[str, ...] | None = None):
    """Raise the `MeasurementError` "<file>: line L, column 'c': message" (the parts that are known)."""
    parts = [] if line is None else [f"line {line}"]
    if isinstance(column, str):
        parts.append(f"column {column!r}")
    elif column:
        parts.append(f"columns {' and '.join(map(repr, column))}")
    where = ", ".join(parts)
    raise MeasurementError(f"{name}: {where + ': ' if where else ''}{message}")


def _read_records(name: str, fail) -> list:
    """The file's (line number, cells) records: blank and '#' comment lines left out."""
    if not os.path.exists(name):
        fail("file not found (expected a single-wheel test CSV, see "
             "flexwheel_jax.measurements for the schema)")
    try:
        with open(name, newline="", encoding="utf-8-sig") as handle:
            records = list(_records(handle))
    except _CsvError as exc:
        fail(f"malformed CSV: {exc.message}", exc.line)
    except UnicodeDecodeError as exc:
        fail(f"not a UTF-8 text file ({exc.reason} at byte {exc.start})")
    except OSError as exc:
        fail(f"cannot read the file: {exc.strerror or exc}")
    if not records:
        fail("empty file: no header line (only blank or '#' comment lines, or nothing)")
    return records


def _header(records: list, fail) -> tuple[int, list[str], list[str]]:
    """(line number, column names, the non-empty ones) of the header, the first record: no
    duplicate names, every required and measured column present."""
    header_line, header = records[0]
    columns = [c.strip() for c in header]
    named = [c for c in columns if c]
    duplicates = sorted({c for c in named if named.count(c) > 1})
    if duplicates:
        fail(f"duplicate column(s) {', '.join(map(repr, duplicates))} in the header", header_line)
    missing = [c for c in REQUIRED_COLUMNS if c not in named]
    missing_measured = [c for c in MEASURED_COLUMNS if c not in named]
    problems = []
    if missing:
        problems.append(f"missing required column(s) {', '.join(map(repr, missing))}")
    if missing_measured:
        problems.append(f"missing measured column(s) {', '.join(map(repr, missing_measured))} "
                        "(the column must be present; leave a cell empty where not measured)")
    if problems:
        fail(f"{'; '.join(problems)}; columns found: {', '.join(named) or '(none)'}", header_line)
    return header_line, columns, named


def _row_cells(line: int, cells: list, columns: list, header_line: int, fail) -> tuple[dict, bool]:
    """({column: stripped cell} of one data row, short): a row shorter than the header is padded
    with empty cells (short = True); a longer one is an error."""
    if len(cells) > len(columns):
        surplus = cells[len(columns):]
        fail(f"{len(cells)} cells but the header (line {header_line}) has {len(columns)} "
             f"columns; extra cell(s) {surplus!r} after the last column {columns[-1]!r}",
             line)
    short = len(cells) < len(columns)
    cells = [c.strip() for c in cells] + [""] * (len(columns) - len(cells))
    return {col: cell for col, cell in zip(columns, cells) if col}, short


def _number(cell: str, col: str, line: int, short_cells: int | None, fail) -> float:
    """The value of a numeric cell in `col`'s unit (`COLUMN_UNITS`): NaN for an empty measured cell;
    a required cell must be a finite number in `COLUMN_RANGES` (grouser_count a non-negative
    integer). `short_cells`: the row's cell count where it is shorter than the header (for the
    message), else None."""
    unit = COLUMN_UNITS[col]
    if not cell:
        if col in MEASURED_COLUMNS:
            return math.nan
        fail(f"empty cell in a required column (expected a number in {unit})" + (
            f"; the row has only {short_cells} cells"
            if short_cells is not None else ""), line, col)
    try:
        value = float(cell)
    except ValueError:
        fail(f"{cell!r} is not a number (expected a number in {unit})", line, col)
    if col in MEASURED_COLUMNS:
        if math.isinf(value):
            fail(f"{cell!r} is not finite (leave the cell empty if not measured)",
                 line, col)
        return value
    if not math.isfinite(value):
        fail(f"{cell!r} is not a finite number (expected {unit})", line, col)
    rng = COLUMN_RANGES[col]
    if col == "grouser_count" and not (value >= 0 and value.is_integer()):
        fail(f"{cell} is not a non-negative integer (number of grousers; "
             "0 for a smooth wheel)", line, col)
    if not _in_range(value, rng):
        fail(f"{cell} is outside {_interval(rng)}", line, col)
    return value


def _check_modulus(kc: float, kphi: float, width: float, line: int, fail) -> None:
    """The row's Bekker modulus kc/b + kphi (N/m^(n+2), Eq. 1's k) must be positive."""
    modulus = kc / width + kphi
    if not modulus > 0:
        fail(f"Bekker modulus kc/wheel_width + kphi = {kc:g}/{width:g} + {kphi:g} = "
             f"{modulus:g} N/m^(n+2) must be > 0 (kc is too negative for this width)",
             line, ("kc", "kphi"))
