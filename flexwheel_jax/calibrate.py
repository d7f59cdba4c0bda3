"""Calibration of model parameters to soil-bin measurements by weighted least squares.

Data: rows of a soil-bin test, columns (SI units)

    slip          slip ratio i (-), required in every row
    sinkage       dynamic sinkage z' (m)           } at least one of these columns;
    drawbar_pull  drawbar pull DP (N)              } any cell may be missing
    torque        driving torque T (N·m)           } (NaN or an empty CSV cell)
    load          vertical load W (N)              } optional per-row test conditions;
    diameter      wheel diameter D (m)             } a missing cell falls back to the
    width         wheel width B (m)                } `load` argument / the `wheel`'s field
    lug_height    lug (grouser) height h (m)       }

Model and fit: for the chosen parameters p (any float fields of `Wheel` or `Soil`, or the
`Model`'s coefficients a0, a1, lug_effect; default lam and rebound) the scaled residuals are

    r_kq = (y_q(p; row k) - y_kq) / s_q        for every observed (row k, quantity q),

with s_q the quantity's scale (default: the RMS of its measured values, so sinkage in m
and forces in N weigh alike; or given, e.g. the measurement standard deviations). The
cost 0.5 sum r^2 is minimised by Levenberg–Marquardt (Marquardt's diagonal scaling,
Nielsen's damping update) with the Jacobian from one `jax.jacfwd` of the model per
iteration (`sensitivity.sensitivity_rows`). Bounds are enforced by a smooth
reparametrisation p = T(u):

    (lo, hi) both finite:  p = lo + (hi - lo) sigmoid(u)
    lo only / hi only:     p = lo + exp(u)   /   p = hi - exp(u)
    unbounded:             p = p0 + max(|p0|, 1) u

so the bounds are never reached; a value that ends within 1e-6 (relative to the range, or to
the value for a one-sided bound) of a bound is flagged in `at_bound`, and its standard error
is then not meaningful.

Uncertainty: with J = dr/dp at the solution (physical parameters), m observations and
k parameters, s^2 = sum r^2 / (m - k) and

    cov(p) = s^2 (J^T J)^-1,     stderr = sqrt(diag cov).

Figures of merit: the mean relative error per quantity, mean_k |y_model - y_data| / |y_data|
over the observed rows with y_data != 0 (the source reports 13.9 % for sinkage, 11.5 %
for drawbar pull and 14.8 % for torque for its own model). Rows with a drawbar pull near
zero dominate that mean; `rms_error` gives the absolute RMS error too.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from . import status as st
from .model import MODEL_RANGES, Model, as_model
from .params import SOIL_RANGES, WHEEL_RANGES, Soil, Wheel, validate_inputs
from .quadrature import DEFAULT_NODES
from .sensitivity import PARAMETERS, QUANTITIES, pack_parameters, sensitivity_rows

__all__ = ["CalibrationResult", "calibrate", "load_data", "DATA_QUANTITIES", "CONDITION_COLUMNS",
           "default_bounds"]

#: Measured quantities a data set may contain (names of `Traction` fields), with units.
DATA_QUANTITIES: dict[str, str] = {"sinkage": "m", "drawbar_pull": "N", "torque": "N·m"}
#: Optional per-row test conditions.
CONDITION_COLUMNS: dict[str, str] = {"load": "N", "diameter": "m", "width": "m", "lug_height": "m"}
_FITTABLE = tuple(WHEEL_RANGES) + tuple(SOIL_RANGES) + tuple(MODEL_RANGES)
_INDEX = {name: i for i, name in enumerate(PARAMETERS)}


def default_bounds(name: str) -> tuple[float, float]:
    """Default (lower, upper) bounds of a fittable field: its valid model range (SI units).

    lam (0, 1], rebound [0, 1], phi (0, pi/2) rad, n (0, inf), kc (-inf, inf), sizes,
    moduli and densities (0, inf), c, k1, k2, lug_height [0, inf); a0 (0, 1), a1 (-1, 1),
    lug_effect [0, inf).
    """
    rng = WHEEL_RANGES.get(name) or SOIL_RANGES.get(name) or MODEL_RANGES.get(name)
    if rng is None:
        raise ValueError(f"unknown parameter {name!r}; fittable parameters are {_FITTABLE}")
    return float(rng[0]), float(rng[1])


# --------------------------------------------------------------------------- data


def _parse_cell(text: str, column: str, line: int) -> float:
    text = text.strip()
    if text == "" or text.lower() in ("nan", "na", "n/a", "none", "null"):
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"line {line}, column {column!r}: {text!r} is not a number") from None


def _read_csv(path) -> tuple[dict[str, np.ndarray], list[str]]:
    if not os.path.exists(path):
        raise FileNotFoundError(f"calibration data file {os.fspath(path)!r} does not exist")
    with open(path, newline="") as handle:
        lines = [(i + 1, row) for i, row in enumerate(csv.reader(handle))
                 if row and not row[0].lstrip().startswith("#") and any(c.strip() for c in row)]
    if not lines:
        raise ValueError(f"calibration data file {os.fspath(path)!r} is empty (no header, no rows)")
    (_, header), rows = lines[0], lines[1:]
    header = [h.strip() for h in header]
    if len(set(header)) != len(header):
        raise ValueError(f"{os.fspath(path)!r}: duplicate column names in header {header}")
    # Only the columns the fit uses are parsed; others (comments, run ids, ...) may hold text.
    known = {"slip", *DATA_QUANTITIES, *CONDITION_COLUMNS}
    columns: dict[str, list[float]] = {h: [] for h in header if h in known}
    for line, row in rows:
        if len(row) > len(header):
            raise ValueError(f"{os.fspath(path)!r} line {line}: {len(row)} cells but {len(header)} columns")
        row = list(row) + [""] * (len(header) - len(row))
        for name, cell in zip(header, row):
            if name in columns:
                columns[name].append(_parse_cell(cell, name, line))
    return {name: np.asarray(values, float) for name, values in columns.items()}, header


def load_data(data) -> dict[str, np.ndarray]:
    """Read calibration data from a CSV path or a mapping of 1-D arrays into float arrays.

    Checks: a `slip` column with a finite value in every row, at least one of
    `DATA_QUANTITIES`, equal column lengths, at least one observed value. Missing
    measurements (NaN, empty CSV cells) are kept as NaN. Columns other than the quantities,
    `slip` and `CONDITION_COLUMNS` are ignored. Rows without any measurement are dropped.
    """
    if isinstance(data, (str, os.PathLike)):
        columns, names = _read_csv(data)
        source = f"calibration data {os.fspath(data)!r}"
    elif isinstance(data, Mapping):
        columns = {}
        for name, values in data.items():
            arr = np.asarray(values, dtype=float)
            if arr.ndim != 1:
                raise ValueError(f"calibration data column {name!r} must be 1-D (got shape {arr.shape})")
            columns[str(name)] = arr
        source = "calibration data"
        names = sorted(columns)
    else:
        raise TypeError(f"data must be a CSV path or a mapping of 1-D arrays, not {type(data).__name__}")
    if "slip" not in columns:
        raise ValueError(f"{source} has no 'slip' column (columns: {names})")
    present = [q for q in DATA_QUANTITIES if q in columns]
    if not present:
        raise ValueError(f"{source} has none of the measured columns {tuple(DATA_QUANTITIES)} "
                         f"(columns: {names})")
    keep = ["slip", *present, *[c for c in CONDITION_COLUMNS if c in columns]]
    lengths = {name: columns[name].shape[0] for name in keep}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"{source}: columns have different lengths {lengths}")
    table = {name: columns[name] for name in keep}
    if lengths["slip"] == 0:
        raise ValueError(f"{source} is empty: it has no rows")
    if not np.all(np.isfinite(table["slip"])):
        bad = int(np.flatnonzero(~np.isfinite(table["slip"]))[0])
        raise ValueError(f"{source}: slip is missing or not finite in row {bad} (every row needs a slip)")
    observed = np.zeros(lengths["slip"], bool)
    for q in present:
        observed |= np.isfinite(table[q])
    if not np.any(observed):
        raise ValueError(f"{source} has no measured values: every {present} cell is missing")
    return {name: values[observed] for name, values in table.items()}


# --------------------------------------------------------------------------- transforms


def _sigmoid(u):
    return 0.5 * (1.0 + math.tanh(0.5 * u))


@dataclasses.dataclass(frozen=True)
class _Transform:
    """p = T(u) enforcing (lower, upper); see the module docstring."""

    lower: float
    upper: float
    scale: float
    origin: float

    def value(self, u: float) -> float:
        lo, hi = self.lower, self.upper
        if math.isfinite(lo) and math.isfinite(hi):
            return lo + (hi - lo) * _sigmoid(u)
        if math.isfinite(lo):
            return lo + math.exp(min(u, 700.0))
        if math.isfinite(hi):
            return hi - math.exp(min(u, 700.0))
        return self.origin + self.scale * u

    def slope(self, u: float) -> float:
        lo, hi = self.lower, self.upper
        if math.isfinite(lo) and math.isfinite(hi):
            s = _sigmoid(u)
            return (hi - lo) * s * (1.0 - s)
        if math.isfinite(lo):
            return math.exp(min(u, 700.0))
        if math.isfinite(hi):
            return -math.exp(min(u, 700.0))
        return self.scale

    def inverse(self, p: float) -> float:
        lo, hi = self.lower, self.upper
        if math.isfinite(lo) and math.isfinite(hi):
            s = (p - lo) / (hi - lo)
            return math.log(s / (1.0 - s))
        if math.isfinite(lo):
            return math.log(p - lo)
        if math.isfinite(hi):
            return math.log(hi - p)
        return (p - self.origin) / self.scale

    def interior(self, p: float) -> float:
        """p moved strictly inside the bounds (a start on a closed bound is nudged)."""
        lo, hi = self.lower, self.upper
        if math.isfinite(lo) and math.isfinite(hi):
            margin = 1e-3 * (hi - lo)
            return min(max(p, lo + margin), hi - margin)
        if math.isfinite(lo):
            return max(p, lo + 1e-3 * max(abs(lo), abs(p), 1e-3))
        if math.isfinite(hi):
            return min(p, hi - 1e-3 * max(abs(hi), abs(p), 1e-3))
        return p


# --------------------------------------------------------------------------- result


@dataclasses.dataclass(frozen=True)
class CalibrationResult:
    """Result of `calibrate`.

    Attributes:
        values: fitted parameter values {name: value} (SI units).
        stderr: standard errors {name: value} from s^2 (J^T J)^-1.
        initial: starting values {name: value}.
        mean_relative_error: {quantity: mean |model - data| / |data|} over observed rows (-).
        rms_error: {quantity: RMS of model - data} (units of the quantity).
        covariance: (k, k) parameter covariance, order `parameters`.
        correlation: (k, k) correlation matrix.
        parameters: fitted parameter names.
        bounds: {name: (lower, upper)} used.
        at_bound: {name: True if the value ended within 1e-6 (relative) of a bound}.
        scales: {quantity: s_q} residual scales used.
        residuals: {quantity: array (rows,)} (model - data) in the quantity's units, NaN where
            the quantity was not measured.
        predicted: {quantity: array (rows,)} the fitted model at every row.
        data: the parsed data (as `load_data` returns it).
        row_status: array (rows,) of model status flags at the solution (0 = valid).
        cost: final 0.5 sum r^2 (scaled). sigma: residual standard deviation s (scaled units).
        observations: m, number of observed values. dof: m - k.
        iterations: Levenberg–Marquardt iterations. converged: a convergence test was met.
        message: which test stopped the iteration. condition_number: of J^T J.
        history: cost after every iteration.
        wheel, soil, load: the fitted wheel and soil and the default load (N).
        model: the fitted `Model` (its coefficients a0, a1, lug_effect as fitted or given).
    """

    values: dict[str, float]
    stderr: dict[str, float]
    initial: dict[str, float]
    mean_relative_error: dict[str, float]
    rms_error: dict[str, float]
    covariance: np.ndarray
    correlation: np.ndarray
    parameters: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    at_bound: dict[str, bool]
    scales: dict[str, float]
    residuals: dict[str, np.ndarray]
    predicted: dict[str, np.ndarray]
    data: dict[str, np.ndarray]
    row_status: np.ndarray
    cost: float
    sigma: float
    observations: int
    dof: int
    iterations: int
    converged: bool
    message: str
    condition_number: float
    history: list[float]
    wheel: Wheel
    soil: Soil
    load: float
    model: Model

    def summary(self) -> str:
        """A readable table of the fit."""
        lines = [f"{'parameter':>12} {'initial':>14} {'fitted':>14} {'stderr':>12}"]
        for p in self.parameters:
            flag = "  (at bound)" if self.at_bound[p] else ""
            lines.append(f"{p:>12} {self.initial[p]:>14.6g} {self.values[p]:>14.6g} {self.stderr[p]:>12.3g}{flag}")
        lines.append(f"{'quantity':>12} {'mean rel err':>14} {'rms error':>14}")
        for q, e in self.mean_relative_error.items():
            lines.append(f"{q:>12} {100 * e:>13.2f}% {self.rms_error[q]:>14.4g} {DATA_QUANTITIES[q]}")
        lines.append(f"{self.observations} observations, {self.dof} dof, {self.iterations} iterations, "
                     f"{'converged' if self.converged else 'NOT converged'} ({self.message})")
        return "\n".join(lines)


# --------------------------------------------------------------------------- fit


def _check_params(params, bounds, data) -> tuple[tuple[str, ...], dict[str, tuple[float, float]]]:
    if isinstance(params, str):
        params = (params,)
    params = tuple(params)
    if not params:
        raise ValueError("params is empty: name at least one parameter to fit")
    unknown = [p for p in params if p not in _FITTABLE]
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown}; fittable parameters are the Wheel and Soil "
                         f"float fields and the Model coefficients {_FITTABLE}")
    if len(set(params)) != len(params):
        raise ValueError(f"params {params} contain duplicates")
    per_row = [p for p in params if p in data and p in CONDITION_COLUMNS]
    if per_row:
        raise ValueError(f"cannot fit {per_row}: the data gives them per row (column(s) {per_row})")
    bounds = {} if bounds is None else dict(bounds)
    unknown = sorted(set(bounds) - set(params))
    if unknown:
        raise ValueError(f"bounds given for {unknown}, which are not fitted (params = {params})")
    out = {}
    for p in params:
        lo, hi = default_bounds(p)
        if p in bounds:
            lo, hi = bounds[p]
            lo = -math.inf if lo is None else float(lo)
            hi = math.inf if hi is None else float(hi)
        if not lo < hi:
            raise ValueError(f"bounds for {p!r} = ({lo:g}, {hi:g}): the lower bound must be below the upper")
        out[p] = (lo, hi)
    return params, out


def _row_vectors(table, wheel: Wheel, soil: Soil, load: float, model: Model) -> np.ndarray:
    """(rows, P) packed parameter vectors of the data rows at the starting parameters."""
    base = np.asarray(pack_parameters(wheel, soil, load, 0.0, model), float)
    if base.ndim != 1:
        raise ValueError("calibrate takes scalar wheel and soil fields (per-row conditions go in the data)")
    rows = np.repeat(base[None, :], table["slip"].shape[0], axis=0)
    rows[:, _INDEX["slip"]] = table["slip"]
    for name in CONDITION_COLUMNS:
        if name in table:
            column = table[name]
            rows[:, _INDEX[name]] = np.where(np.isfinite(column), column, base[_INDEX[name]])
    return rows


def _failed_rows_message(status: np.ndarray, table, context: str) -> str:
    bad = np.flatnonzero(status)
    combined = int(np.bitwise_or.reduce(status[bad]))
    where = ", ".join(f"{int(k)} (slip {table['slip'][k]:g})" for k in bad[:5])
    more = "" if bad.size <= 5 else f" and {bad.size - 5} more"
    return (f"{context}: the model cannot represent data row(s) {where}{more}: "
            + "; ".join(st.describe(combined)))


def calibrate(data, wheel: Wheel, soil: Soil, load: float, params: Sequence[str] = ("lam", "rebound"),
              model: Model | None = None, bounds: Mapping[str, tuple] | None = None, *,
              initial: Mapping[str, float] | None = None, scales: Mapping[str, float] | None = None,
              max_iterations: int = 100, xtol: float = 1e-10, ftol: float = 1e-14, gtol: float = 1e-10,
              nodes: int = DEFAULT_NODES) -> CalibrationResult:
    """Fit wheel/soil parameters to soil-bin measurements by weighted Levenberg–Marquardt.

    Args:
        data: CSV path or mapping of 1-D arrays with columns slip (-) and any of sinkage (m),
            drawbar_pull (N), torque (N·m); optional per-row load (N), diameter (m),
            width (m), lug_height (m). Missing values: NaN / empty cells. See `load_data`.
        wheel, soil: the starting point and every field that is not fitted.
        load: the test load W (N) for rows without a `load` value.
        params: names of `Wheel`/`Soil` float fields or `Model` coefficients (a0, a1,
            lug_effect) to fit (default lam and rebound).
        model: the `Model` (default `Model()`); its coefficients are the starting values of
            fitted ones and the values of the others.
        bounds: {name: (lower, upper)} (None for an open side); default `default_bounds`.
        initial: optional starting values {name: value} overriding the wheel/soil fields.
        scales: {quantity: s_q} residual scales (units of the quantity); default the RMS of
            the measured values of each quantity.
        max_iterations, xtol, ftol, gtol: stopping tests (step, relative cost reduction,
            cosine between residual and Jacobian columns).
        nodes: quadrature nodes on the front arc (`quadrature.segment_nodes`).

    Returns:
        A `CalibrationResult` with `values`, `stderr`, `mean_relative_error`, covariance,
        residuals, predictions and iteration details.

    Raises:
        ValueError: unknown parameter names, missing columns, empty data, fewer observations
            than parameters, out-of-range inputs, or data rows the model cannot represent at
            the starting point.
    """
    model = as_model(model)
    table = load_data(data)
    params, bounds = _check_params(params, bounds, table)
    present = [q for q in DATA_QUANTITIES if q in table]
    observed, measured = _observations(table, present, len(params))
    scale_of = _residual_scales(present, observed, measured, scales)
    scale_vec = np.array([scale_of.get(q, 1.0) for q in QUANTITIES])
    start, transforms = _starting_point(params, bounds, wheel, soil, model, initial)

    wheel0, soil0, model0 = _with_values(wheel, soil, model, start)
    condition_wheel = wheel0.replace(**{c: table[c][np.isfinite(table[c])] for c in ("diameter", "width", "lug_height")
                                        if c in table and np.any(np.isfinite(table[c]))})
    loads = table["load"][np.isfinite(table["load"])] if "load" in table else np.asarray([])
    validate_inputs(condition_wheel, soil0, np.concatenate([[float(load)], loads]), table["slip"], model0)
    vectors = _row_vectors(table, wheel0, soil0, float(load), model0)
    index = np.array([_INDEX[p] for p in params])
    dtype = jnp.result_type(float)

    def evaluate(u: np.ndarray) -> _Evaluation:
        """Scaled residuals (m,), their Jacobian w.r.t. u (m, k) and w.r.t. p (m, k), status."""
        p = np.array([transforms[name].value(x) for name, x in zip(params, u)])
        v = vectors.copy()
        v[:, index] = p
        sens = sensitivity_rows(jnp.asarray(v, dtype), model, nodes)
        y = np.asarray(sens.value, float)
        jac = np.asarray(sens.derivative, float)[:, :, index]          # (rows, 3, k) dy/dp
        r = np.where(observed, (y - measured) / scale_vec, 0.0)[observed]
        jp = (jac / scale_vec[None, :, None])[observed]                 # (m, k)
        ju = jp * np.array([transforms[name].slope(x) for name, x in zip(params, u)])[None, :]
        return _Evaluation(u, r, ju, jp, y, np.asarray(sens.status), p, 0.5 * float(r @ r))

    first = evaluate(np.array([transforms[p].inverse(start[p]) for p in params]))
    if np.any(first.status):
        raise ValueError(_failed_rows_message(first.status, table, "calibrate (at the starting parameters)"))
    fit = _levenberg_marquardt(evaluate, first, max_iterations, xtol, ftol, gtol)
    point = fit.point
    m, k = point.r.shape[0], len(params)
    dof = m - k
    s2 = 2.0 * point.cost / dof
    cov, stderr_vec, correlation, condition, singular = _covariance(point.jp, s2)
    message = fit.message + ("; J^T J is singular: some parameters are not identifiable from these data"
                             if singular else "")
    values = {name: float(v) for name, v in zip(params, point.p)}
    fitted_wheel, fitted_soil, fitted_model = _with_values(wheel, soil, model, values)
    residuals, mre, rms = _fit_errors(present, observed, measured, point.y)

    return CalibrationResult(
        values=values,
        stderr={name: float(e) for name, e in zip(params, stderr_vec)},
        initial={name: float(start[name]) for name in params},
        mean_relative_error=mre,
        rms_error=rms,
        covariance=cov,
        correlation=correlation,
        parameters=params,
        bounds=bounds,
        at_bound=_at_bounds(params, bounds, values, start),
        scales=scale_of,
        residuals=residuals,
        predicted={q: point.y[:, QUANTITIES.index(q)] for q in QUANTITIES},
        data=table,
        row_status=point.status,
        cost=point.cost,
        sigma=math.sqrt(s2),
        observations=m,
        dof=dof,
        iterations=fit.iterations,
        converged=fit.converged,
        message=message,
        condition_number=condition,
        history=fit.history,
        wheel=fitted_wheel,
        soil=fitted_soil,
        load=float(load),
        model=fitted_model,
    )


def _with_values(wheel: Wheel, soil: Soil, model: Model, values: Mapping[str, float]) -> tuple[Wheel, Soil, Model]:
    """`wheel`, `soil` and `model` with the fitted parameters `values` ({name: value}) in the fields they own."""
    pick = lambda ranges: {name: value for name, value in values.items() if name in ranges}
    return wheel.replace(**pick(WHEEL_RANGES)), soil.replace(**pick(SOIL_RANGES)), model.replace(**pick(MODEL_RANGES))


def _observations(table, present, parameter_count: int) -> tuple[np.ndarray, np.ndarray]:
    """(observed, measured): (rows, len(QUANTITIES)) masks of the measured cells and their values
    (0 where missing), in the units of each quantity. Raises when the observed values cannot
    determine `parameter_count` parameters with a standard error."""
    rows = table["slip"].shape[0]
    observed = np.zeros((rows, len(QUANTITIES)), bool)
    measured = np.zeros((rows, len(QUANTITIES)))
    for q in present:
        k = QUANTITIES.index(q)
        observed[:, k] = np.isfinite(table[q])
        measured[:, k] = np.where(observed[:, k], table[q], 0.0)
    count = int(observed.sum())
    if count <= parameter_count:
        raise ValueError(f"{count} observed values cannot determine {parameter_count} parameters "
                         f"with a standard error: need more observations than parameters")
    return observed, measured


def _residual_scales(present, observed, measured, scales) -> dict[str, float]:
    """The residual scale s_q of each measured quantity (its unit): `scales[q]` if given, else the
    RMS of its measured values. Raises on a scale that is not finite and > 0, or on scales for
    quantities that are not `DATA_QUANTITIES`."""
    scale_of = {}
    for q in present:
        k = QUANTITIES.index(q)
        values = measured[observed[:, k], k]
        if scales is not None and q in scales:
            scale_of[q] = float(scales[q])
        else:
            scale_of[q] = float(np.sqrt(np.mean(values**2))) if values.size else 1.0
        if not (math.isfinite(scale_of[q]) and scale_of[q] > 0):
            raise ValueError(f"scale of {q!r} = {scale_of[q]:g} must be finite and > 0 "
                             "(all its measured values are 0? pass scales=...)")
    if scales is not None:
        unknown = sorted(set(scales) - set(DATA_QUANTITIES))
        if unknown:
            raise ValueError(f"scales given for {unknown}; quantities are {tuple(DATA_QUANTITIES)}")
    return scale_of


def _starting_point(params, bounds, wheel: Wheel, soil: Soil, model: Model, initial):
    """(start, transforms): each fitted parameter's starting value (its field's, or `initial`'s),
    moved just inside its bounds, and the `_Transform` of its bounded range. Raises on initial
    values of parameters that are not fitted and on starting values that are not finite or lie
    outside their bounds."""
    owner = lambda p: wheel if p in WHEEL_RANGES else soil if p in SOIL_RANGES else model
    start = {p: float(getattr(owner(p), p)) for p in params}
    if initial is not None:
        unknown = sorted(set(initial) - set(params))
        if unknown:
            raise ValueError(f"initial values given for {unknown}, which are not fitted (params = {params})")
        start.update({p: float(v) for p, v in initial.items()})
    transforms = {}
    for p in params:
        lo, hi = bounds[p]
        if not math.isfinite(start[p]):
            raise ValueError(f"starting value of {p!r} = {start[p]:g} is not finite")
        if not lo <= start[p] <= hi:
            raise ValueError(f"starting value {p} = {start[p]:g} is outside its bounds ({lo:g}, {hi:g})")
        transforms[p] = _Transform(lo, hi, scale=max(abs(start[p]), 1.0), origin=start[p])
        start[p] = transforms[p].interior(start[p])
    return start, transforms


class _Evaluation(NamedTuple):
    """One evaluation of the calibration residuals at the unconstrained parameters `u`: scaled
    residuals r (m,), their Jacobians with respect to u and to the parameters p (m, k), the
    predicted rows y (rows, len(QUANTITIES)), the row status, p and the cost r.r / 2."""

    u: np.ndarray
    r: np.ndarray
    ju: np.ndarray
    jp: np.ndarray
    y: np.ndarray
    status: np.ndarray
    p: np.ndarray
    cost: float


class _Fit(NamedTuple):
    """The end of `_levenberg_marquardt`: its last accepted evaluation, the cost after each
    iteration (the first: the start's), iterations, converged and the stopping test's message."""

    point: _Evaluation
    history: list
    iterations: int
    converged: bool
    message: str


def _levenberg_marquardt(evaluate, point: _Evaluation, max_iterations: int, xtol: float, ftol: float,
                         gtol: float) -> _Fit:
    """Minimise r.r / 2 over u from `point` by Levenberg–Marquardt with Marquardt's diagonal
    scaling and Nielsen's damping update (mu *= max(1/3, 1 - (2 rho - 1)^3) on a gain ratio rho > 0,
    else mu *= nu, nu *= 2). `evaluate(u)` returns an `_Evaluation`; a step into rows the model
    cannot represent has infinite cost. Stops on a zero residual, the gradient test (the largest
    cosine between r and a column of J below gtol), the step test (|h| <= xtol (|u| + xtol)), the
    cost test (actual and predicted reductions below ftol of the cost), a damping overflow, or
    `max_iterations`."""
    history = [point.cost]
    a = point.ju.T @ point.ju
    mu = 1e-3 * float(np.max(np.diag(a))) if np.any(np.diag(a) > 0) else 1e-3
    nu = 2.0
    converged, message, iterations = False, f"reached max_iterations = {max_iterations}", 0
    for iterations in range(1, max_iterations + 1):
        g = point.ju.T @ point.r
        a = point.ju.T @ point.ju
        column_norms = np.sqrt(np.diag(a))
        r_norm = math.sqrt(2.0 * point.cost)
        if point.cost == 0.0:
            converged, message = True, "zero residual"
            iterations -= 1
            break
        cosines = np.abs(g) / np.where(column_norms > 0, column_norms * r_norm, 1.0)
        if np.max(cosines) <= gtol:
            converged, message = True, f"gradient test (gtol = {gtol:g})"
            iterations -= 1
            break
        d = np.maximum(np.diag(a), 1e-12 * max(float(np.max(np.diag(a))), 1e-300))
        accepted = False
        while not accepted:
            try:
                h = np.linalg.solve(a + mu * np.diag(d), -g)
            except np.linalg.LinAlgError:
                mu *= nu
                nu *= 2.0
                continue
            trial = evaluate(point.u + h)
            cost_new = trial.cost if not np.any(trial.status) else math.inf
            predicted = 0.5 * float(h @ (mu * d * h - g))
            rho = (point.cost - cost_new) / predicted if predicted > 0 else -1.0
            small_step = float(np.linalg.norm(h)) <= xtol * (float(np.linalg.norm(point.u)) + xtol)
            if rho > 0:
                accepted = True
                reduction = point.cost - cost_new
                point = trial
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                if small_step:
                    converged, message = True, f"step test (xtol = {xtol:g})"
                elif reduction <= ftol * (point.cost + reduction) and predicted <= ftol * (point.cost + reduction):
                    converged, message = True, f"cost test (ftol = {ftol:g})"
            else:
                mu *= nu
                nu *= 2.0
                if small_step or not math.isfinite(mu) or mu > 1e300:
                    converged = small_step
                    message = (f"step test (xtol = {xtol:g})" if small_step
                               else "damping overflow: no decrease possible")
                    break
        history.append(point.cost)
        if converged or not accepted:
            break
    return _Fit(point, history, iterations, converged, message)


def _covariance(jp: np.ndarray, s2: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, bool]:
    """(covariance s^2 (J^T J)^-1 of the parameters, their standard errors (the square roots of its
    diagonal), their correlation matrix, the condition number of J^T J, singular): the
    pseudo-inverse where J^T J is singular (condition >= 1e14)."""
    a_p = jp.T @ jp
    eig = np.linalg.eigvalsh(a_p)
    condition = float(eig[-1] / eig[0]) if eig[0] > eig[-1] * 1e-300 else math.inf
    singular = not (math.isfinite(condition) and condition < 1e14)
    cov = s2 * (np.linalg.pinv(a_p) if singular else np.linalg.inv(a_p))
    stderr_vec = np.sqrt(np.maximum(np.diag(cov), 0.0))
    denom = np.outer(stderr_vec, stderr_vec)
    correlation = np.where(denom > 0, cov / np.where(denom > 0, denom, 1.0), np.eye(jp.shape[1]))
    return cov, stderr_vec, correlation, condition, singular


def _at_bounds(params, bounds, values, start) -> dict[str, bool]:
    """Whether each fitted value lies at a bound: within 1e-6 of its bounded range, or of the
    value's own size for one-sided bounds."""
    at_bound = {}
    for name in params:
        lo, hi = bounds[name]
        span = hi - lo if math.isfinite(hi - lo) else max(abs(values[name]), abs(start[name]), 1e-300)
        at_bound[name] = bool(min(abs(values[name] - lo), abs(hi - values[name])) <= 1e-6 * span)
    return at_bound


def _fit_errors(present, observed, measured, predicted) -> tuple[dict, dict, dict]:
    """(residuals, mean relative errors, RMS errors) of each measured quantity: model - data per row
    (NaN where not measured; the quantity's unit), mean |model - data| / |data| over its nonzero
    measurements, and the RMS of model - data (the quantity's unit)."""
    residuals, mre, rms = {}, {}, {}
    for q in present:
        kq = QUANTITIES.index(q)
        mask = observed[:, kq]
        diff = predicted[:, kq] - measured[:, kq]
        residuals[q] = np.where(mask, diff, np.nan)
        rel_mask = mask & (measured[:, kq] != 0)
        mre[q] = float(np.mean(np.abs(diff[rel_mask]) / np.abs(measured[rel_mask, kq]))) if rel_mask.any() else math.nan
        rms[q] = float(np.sqrt(np.mean(diff[mask] ** 2))) if mask.any() else math.nan
    return residuals, mre, rms
