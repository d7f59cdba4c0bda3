"""Measured single-wheel tests against every model family: predictions, errors, cross-validated fits.

    tests = fw.read_single_wheel_tests("single_wheel_tests.csv")   # `measurements` schema
    report = fw.validate(tests)                                    # every model of `VALIDATION_MODELS`
    print(report.table())
    cv = fw.cross_validate(tests)                                  # calibrated, predicted on held-out rows

Each row of the file is one operating point of a rigid wheel (radius R, width b, grousers of
height h) at a load W and slip i on a soil with its Bekker–Janosi parameters. A row is
predicted as `fw.traction(Wheel(diameter=2R, width=b, lam=1, lug_height=h, rebound=0), soil,
W, i, model=...)`: lam = 1 (the measured wheel is a plain rim, b = B), rho = 0 (the source's
rigid mode), the grouser height as `lug_height` (Eq. 32 for the source's tread, the tip
radius of the "lugs" model).

Figures of merit, per dataset and model (and over all rows):

    |DP error| / W        median and mean of |DP_pred - DP_meas| / W over the rows with a measured DP
    bias / W              mean of (DP_pred - DP_meas) / W
    source's metric       mean of |y_pred - y_meas| / |y_meas| for y = sinkage, DP, torque (the
                          source reports 13.9 %, 11.5 %, 14.8 % for its own tests), skipping missing
                          and zero measurements
    invalid               rows the model cannot represent (status != 0), excluded from the means

Numbers from `validate` are predictions: no parameter is fitted to the measurements.
`cross_validate` fits (`fw.calibrate`) chosen parameters per soil on half of each wheel's
slips (every other slip in order) and predicts the other half, then swaps the halves, so
every row gets a prediction from a fit that did not see it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import jax.numpy as jnp
import numpy as np

from .model import Model
from .params import SOIL_RANGES, Soil, Wheel
from .measurements import SingleWheelTests, read_single_wheel_tests

__all__ = ["VALIDATION_MODELS", "CALIBRATION_PARAMETERS", "CALIBRATION_BOUNDS", "folds", "measured", "QUANTITIES", "ValidationReport", "validate",
           "cross_validate", "predict_rows", "wheel_and_soil", "metrics"]

#: The model families compared by default, by label.
VALIDATION_MODELS: dict[str, Model] = {
    "source rigid": Model(contact="rigid"),
    "source rigid, no R_b/F_p": Model(contact="rigid", bulldozing="none", tread="none"),
    "source rigid equilibrium, no R_b/F_p": Model(contact="rigid", sinkage="equilibrium", bulldozing="none",
                                                  tread="none"),
    "wong_reece": Model(contact="wong_reece"),
    "wong_reece + lugs": Model(contact="wong_reece", tread="lugs"),
}
#: Parameters `cross_validate` fits per soil, by contact family (SI units).
#: k_phi and K are the soil's least certain numbers (bevameter and shear-box fits of other
#: tests); a0, a1 are Wong's soil-dependent fits. docs/validation.md lists the sets tried.
CALIBRATION_PARAMETERS: dict[str, tuple[str, ...]] = {
    "wong_reece": ("K", "kphi", "a0", "a1"),
    "rigid": ("K", "kphi"),
    "flexible": ("K", "kphi"),
}
#: Bounds of fitted parameters other than their valid ranges: theta_m = (a0 + a1 i) theta_1 must stay
#: inside the contact at every slip a fit may be asked to predict (a0 + a1 < 1), around 0.4 and 0.2.
CALIBRATION_BOUNDS: dict[str, tuple[float, float]] = {"a0": (0.0, 0.6), "a1": (0.0, 0.4)}
#: Rows per compiled batch of `predict_rows` (batches are padded to a multiple: few compilations).
BATCH = 64
#: Measured quantities (Traction field names), in report order.
QUANTITIES = ("sinkage", "drawbar_pull", "torque")


def wheel_and_soil(tests: SingleWheelTests) -> tuple[Wheel, Soil]:
    """Batched `Wheel` and `Soil` of every row (module docstring: lam = 1, rebound = 0, lug_height = h)."""
    wheel = Wheel(diameter=2.0 * tests.wheel_radius, width=tests.wheel_width, lam=np.ones(len(tests)),
                  lug_height=tests.grouser_height, rebound=np.zeros(len(tests)))
    soil = Soil(n=tests.n, kc=tests.kc, kphi=tests.kphi, c=tests.c, phi=tests.phi, K=tests.K,
                density=tests.density, gravity=tests.gravity)
    return wheel, soil


def measured(tests: SingleWheelTests) -> dict[str, np.ndarray]:
    """The measurements to compare with, NaN where missing. A torque of 0 at slip 0 is taken as
    not measured (shared data README: "as digitised and is not a measurement to fit")."""
    torque = np.where((tests.torque == 0.0) & (tests.slip == 0.0), np.nan, tests.torque)
    return dict(sinkage=np.asarray(tests.sinkage), drawbar_pull=np.asarray(tests.drawbar_pull), torque=torque)


def predict_rows(tests: SingleWheelTests, model: Model, slip=None) -> dict[str, np.ndarray]:
    """The model at every row (or at `slip`, an array broadcast against the rows): sinkage (m),
    drawbar_pull (N), torque (N·m), the resistances (N) and status, as NumPy arrays."""
    from .traction import traction

    slip = tests.slip if slip is None else np.asarray(slip, float)
    index, slip = np.broadcast_arrays(np.arange(len(tests)), slip)
    shape, count = index.shape, index.size
    padded = -(-count // BATCH) * BATCH
    index = np.concatenate([index.ravel(), np.zeros(padded - count, int)])
    slip = np.concatenate([slip.ravel(), np.full(padded - count, float(slip.ravel()[0]))])
    rows = tests.select(index)
    wheel, soil = wheel_and_soil(rows)
    result = traction(wheel, soil, jnp.asarray(rows.load), jnp.asarray(slip), model=model, check=False)
    names = QUANTITIES + ("bulldozing_resistance", "tread_thrust", "compaction_resistance", "status")
    return {name: np.asarray(getattr(result, name))[:count].reshape(shape) for name in names}


def metrics(predicted: Mapping[str, np.ndarray], observed: Mapping[str, np.ndarray], load: np.ndarray,
            status: np.ndarray) -> dict[str, float]:
    """Figures of merit of one model on some rows (module docstring); fractions, not per cent."""
    valid = np.asarray(status) == 0
    out = {"rows": int(len(load)), "invalid": int(np.count_nonzero(~valid))}
    dp_rows = valid & np.isfinite(observed["drawbar_pull"])
    error = (predicted["drawbar_pull"] - observed["drawbar_pull"]) / load
    out["median_dp_error"] = float(np.median(np.abs(error[dp_rows]))) if dp_rows.any() else math.nan
    out["mean_dp_error"] = float(np.mean(np.abs(error[dp_rows]))) if dp_rows.any() else math.nan
    out["dp_bias"] = float(np.mean(error[dp_rows])) if dp_rows.any() else math.nan
    for q in QUANTITIES:
        rows = valid & np.isfinite(observed[q]) & (observed[q] != 0)
        relative = np.abs(predicted[q] - observed[q])[rows] / np.abs(observed[q][rows])
        out[f"relative_{q}"] = float(np.mean(relative)) if rows.any() else math.nan
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class ValidationReport:
    """Predictions of every model at every measured row, and their figures of merit.

    Attributes:
        tests: the measured rows (`measurements.SingleWheelTests`).
        models: label -> `Model`, in report order.
        predictions: label -> {quantity: array (rows,)} (sinkage m, drawbar_pull N, torque N·m,
            resistances N, status).
        summary: list of dicts, one per (dataset or "all", model): the `metrics` keys plus
            `dataset`, `model` and `kind` ("prediction" or "calibrated (cross-validated)").
        kind: "prediction" (no fit) or "calibrated (cross-validated)".
        fits: for cross-validated reports, label -> list of per-fold fit summaries.
    """

    tests: SingleWheelTests
    models: dict[str, Model]
    predictions: dict[str, dict[str, np.ndarray]]
    summary: list[dict]
    kind: str = "prediction"
    fits: dict[str, list[dict]] = dataclasses.field(default_factory=dict)

    def metric(self, model: str, name: str = "median_dp_error", dataset: str = "all") -> float:
        """One figure of merit, e.g. ``report.metric("wong_reece", "median_dp_error")``."""
        for row in self.summary:
            if row["model"] == model and row["dataset"] == dataset:
                return row[name]
        raise KeyError(f"no summary row for model {model!r}, dataset {dataset!r}")

    def best(self, name: str = "median_dp_error") -> str:
        """The model label with the smallest `name` over all rows."""
        rows = [r for r in self.summary if r["dataset"] == "all" and math.isfinite(r[name])]
        return min(rows, key=lambda r: r[name])["model"]

    def table(self, markdown: bool = False) -> str:
        """The summary as a text (or Markdown) table, errors in per cent."""
        heads = ["dataset", "model", "median |dDP|/W", "mean |dDP|/W", "bias/W", "sinkage", "DP", "torque",
                 "invalid"]
        body = [[r["dataset"], r["model"], *(_percent(r[k]) for k in ("median_dp_error", "mean_dp_error", "dp_bias",
                                                                        "relative_sinkage", "relative_drawbar_pull",
                                                                        "relative_torque")),
                 f"{r['invalid']}/{r['rows']}"] for r in self.summary]
        return _format_table(heads, body, markdown)

    def rows(self) -> dict[str, list]:
        """Flat columns, one row per (measured row, model): case, model, measured and predicted values."""
        observed = measured(self.tests)
        out: dict[str, list] = {k: [] for k in ("dataset", "case", "model", "kind", "slip", "load", "status")}
        for q in QUANTITIES:
            out[f"{q}_measured"], out[f"{q}_predicted"] = [], []
        for label, pred in self.predictions.items():
            for i in range(len(self.tests)):
                valid = int(pred["status"][i]) == 0
                out["dataset"].append(self.tests.dataset[i])
                out["case"].append(self.tests.case[i])
                out["model"].append(label)
                out["kind"].append(self.kind)
                out["slip"].append(float(self.tests.slip[i]))
                out["load"].append(float(self.tests.load[i]))
                out["status"].append(int(pred["status"][i]))
                for q in QUANTITIES:
                    value = float(observed[q][i])
                    out[f"{q}_measured"].append(value if math.isfinite(value) else None)
                    out[f"{q}_predicted"].append(float(pred[q][i]) if valid else None)
        return out


def _percent(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100.0 * x:.1f} %"


def _format_table(heads: Sequence[str], body: Sequence[Sequence[str]], markdown: bool) -> str:
    if markdown:
        cell = lambda text: text.replace("|", "\\|")
        lines = ["| " + " | ".join(map(cell, heads)) + " |", "|" + "|".join("---" for _ in heads) + "|"]
        return "\n".join(lines + ["| " + " | ".join(map(cell, row)) + " |" for row in body])
    widths = [max(len(h), *(len(row[i]) for row in body)) for i, h in enumerate(heads)]
    fmt = lambda row: "  ".join(c.ljust(widths[i]) if i < 2 else c.rjust(widths[i]) for i, c in enumerate(row))
    return "\n".join([fmt(heads), fmt(["-" * w for w in widths])] + [fmt(row) for row in body])


def _summaries(tests: SingleWheelTests, predictions: Mapping[str, Mapping[str, np.ndarray]], kind: str) -> list[dict]:
    observed = measured(tests)
    groups = [(name, np.asarray([d == name for d in tests.dataset])) for name in tests.datasets()]
    groups.append(("all", np.ones(len(tests), bool)))
    summary = []
    for dataset, mask in groups:
        for label, pred in predictions.items():
            row = metrics({q: pred[q][mask] for q in QUANTITIES}, {q: observed[q][mask] for q in QUANTITIES},
                          np.asarray(tests.load)[mask], pred["status"][mask])
            summary.append(dict(dataset=dataset, model=label, kind=kind, **row))
    return summary


def _as_tests(tests) -> SingleWheelTests:
    return tests if isinstance(tests, SingleWheelTests) else read_single_wheel_tests(tests)


def _as_models(models) -> dict[str, Model]:
    if models is None:
        return dict(VALIDATION_MODELS)
    if isinstance(models, Model):
        return {models.label: models}
    if isinstance(models, Mapping):
        return dict(models)
    return {m.label: m for m in models}


def validate(tests, models: Mapping[str, Model] | Sequence[Model] | Model | None = None) -> ValidationReport:
    """Predict every measured row with every model (no fitting) and summarise the errors.

    Args:
        tests: a `SingleWheelTests` or the path of a CSV in its schema (`measurements`).
        models: label -> `Model`, a list of models (labelled by `Model.label`), one model,
            or None for `VALIDATION_MODELS`.

    Returns:
        A `ValidationReport` of kind "prediction".
    """
    tests = _as_tests(tests)
    models = _as_models(models)
    predictions = {label: predict_rows(tests, model) for label, model in models.items()}
    return ValidationReport(tests=tests, models=models, predictions=predictions,
                            summary=_summaries(tests, predictions, "prediction"))


def _soil_groups(tests: SingleWheelTests) -> list[np.ndarray]:
    """Row indices per soil (rows sharing dataset and every soil parameter)."""
    keys = [(tests.dataset[i], *(float(getattr(tests, f)[i]) for f in SOIL_RANGES)) for i in range(len(tests))]
    order = list(dict.fromkeys(keys))
    return [np.asarray([i for i, k in enumerate(keys) if k == key]) for key in order]


def folds(tests: SingleWheelTests) -> np.ndarray:
    """Fold (0 or 1) of every row: each wheel's slips in increasing order alternate 0, 1, 0, ..."""
    fold = np.zeros(len(tests), int)
    for _, rows in tests.wheels():
        ordered = rows[np.argsort(tests.slip[rows], kind="stable")]
        fold[ordered] = np.arange(len(ordered)) % 2
    return fold


def _fit_soil(tests: SingleWheelTests, train: np.ndarray, model: Model, params: Sequence[str]):
    """`fw.calibrate` of `params` on the rows `train` (one soil); returns the fitted (soil, model) and a summary."""
    from .calibrate import calibrate

    wheel, soil = wheel_and_soil(tests)
    first = int(train[0])
    row = lambda x: float(np.asarray(x)[first] if np.ndim(x) else x)
    pick = lambda tree: type(tree)(**{f.name: row(getattr(tree, f.name)) for f in dataclasses.fields(tree)})
    observed = measured(tests)
    data = {"slip": tests.slip[train], "load": tests.load[train], "diameter": 2.0 * tests.wheel_radius[train],
            "width": tests.wheel_width[train], "lug_height": tests.grouser_height[train],
            **{q: observed[q][train] for q in QUANTITIES}}
    bounds = {name: CALIBRATION_BOUNDS[name] for name in params if name in CALIBRATION_BOUNDS}
    result = calibrate(data, pick(wheel), pick(soil), float(tests.load[first]), params=params, model=model,
                       bounds=bounds)
    summary = dict(values=dict(result.values), stderr=dict(result.stderr), converged=result.converged,
                   iterations=result.iterations, rows=[tests.case[i] for i in train])
    return result.soil, result.model, summary


def cross_validate(tests, models: Mapping[str, Model] | Sequence[Model] | Model | None = None,
                   parameters: Mapping[str, Sequence[str]] | None = None) -> ValidationReport:
    """Two-fold cross-validated calibration: fit per soil on half of each wheel's slips, predict the other half.

    For every model and soil, `fw.calibrate` fits the model's parameters (default
    `CALIBRATION_PARAMETERS` by contact family; `parameters` maps a model label to its own
    tuple; a0 and a1 within `CALIBRATION_BOUNDS`) to the rows of fold 0 (every other slip of each wheel, `folds`) and predicts the
    rows of fold 1, then the other way round. Every row's prediction therefore comes from a
    fit that did not see it. A fold whose fit fails (the model cannot represent a training
    row at the start, too few observations) leaves its rows invalid (status INVALID_INPUT)
    and is recorded in `fits`.

    Returns:
        A `ValidationReport` of kind "calibrated (cross-validated)", with the fitted values
        per fold in `fits`.
    """
    from . import status as st

    tests = _as_tests(tests)
    models = _as_models(models)
    fold = folds(tests)
    predictions, fits = {}, {}
    for label, model in models.items():
        params = tuple((parameters or {}).get(label, CALIBRATION_PARAMETERS[model.contact]))
        pred = {q: np.full(len(tests), np.nan) for q in QUANTITIES + ("bulldozing_resistance", "tread_thrust",
                                                                      "compaction_resistance")}
        pred["status"] = np.full(len(tests), st.INVALID_INPUT, np.int64)
        fits[label] = []
        for rows in _soil_groups(tests):
            for held_out in (1, 0):
                train, test = rows[fold[rows] != held_out], rows[fold[rows] == held_out]
                try:
                    soil, fitted, summary = _fit_soil(tests, train, model, params)
                except ValueError as error:
                    fits[label].append(dict(error=str(error), rows=[tests.case[i] for i in train]))
                    continue
                fits[label].append(summary)
                subset = tests.select(test)
                fitted_tests = dataclasses.replace(subset, **{f: np.full(len(subset), float(getattr(soil, f)))
                                                              for f in params if f in SOIL_RANGES})
                out = predict_rows(fitted_tests, fitted)
                for name, values in out.items():
                    pred[name][test] = values
        predictions[label] = pred
    kind = "calibrated (cross-validated)"
    return ValidationReport(tests=tests, models=models, predictions=predictions,
                            summary=_summaries(tests, predictions, kind), kind=kind, fits=fits)

