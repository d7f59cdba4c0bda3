"""Validation against measured single-wheel tests: every model family, predicted and cross-validated.

Reads a CSV in the schema of ../shared/data/single_wheel_tests.csv (`flexwheel_jax.measurements`;
bring your own file with --data), predicts every row with every model family of
`flexwheel_jax.validation.VALIDATION_MODELS` (the source's rigid wheel with and without its
bulldozing and tread terms, Wong–Reece with and without the grouser-tip lug model), and
calibrates the Wong–Reece families per soil on half of each wheel's slips to predict the
other half (two-fold cross-validation, `fw.cross_validate`).

Prints the tables and writes into --out (default experiments/out/):
    validation.csv          one row per (measured row, model, kind): measured and predicted values
    validation.md           the summary tables (prediction; calibrated, cross-validated)
    validation_curves.png   DP, sinkage and torque vs slip, one column per wheel, measured points
    validation_scatter.png  predicted against measured DP, sinkage and torque
The flexible (source) family is predicted only where the file's wheels are flexible; the
shared data are rigid wheels, so it does not appear.

Examples:
    python experiments/validation.py
    python experiments/validation.py --data my_soil_bin.csv --out /tmp/val
    python experiments/validation.py --quick         # no cross-validation, coarse curves
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import flexwheel_jax as fw  # noqa: E402
from flexwheel_jax import plotting as fp  # noqa: E402
from flexwheel_jax import script_arguments as arg  # noqa: E402
from flexwheel_jax import validation as fv  # noqa: E402

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "single_wheel_tests.csv"
#: Families calibrated in the cross-validation (the others are reported as predictions only).
CALIBRATED = ("source rigid equilibrium, no R_b/F_p", "wong_reece", "wong_reece + lugs")
PANELS = ("drawbar_pull", "sinkage", "torque")


def parse_args(argv=None):
    doc = __doc__.split("\n\n")
    parser = fp.script_parser(doc[0], epilog="\n\n".join(doc[1:]),
                              quick_help="skip the cross-validated calibration; 11 slips per curve")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help=f"measured tests CSV [{DEFAULT_DATA}]")
    parser.add_argument("--points", type=arg.count(2), default=31, help="slips per model curve (default 31)")
    args = parser.parse_args(argv)
    if args.quick:
        args.points = 11
    return args


#: What the report's error columns are (under the printed tables and in validation.md).
COLUMNS = ("Errors in per cent; |dDP|/W is |DP_predicted - DP_measured| / load; the sinkage, DP and torque "
           "columns are the source's metric, mean |predicted - measured| / |measured|; invalid: rows the "
           "model cannot represent (left out of the errors), of the rows measured.")


def write_outputs(out: Path, reports: list) -> None:
    columns: dict[str, list] = {}
    for report in reports:
        for name, values in report.rows().items():
            columns.setdefault(name, []).extend(values)
    fp.write_csv(out / "validation.csv", columns)
    text = ["# Validation against measured single-wheel tests", "",
            f"Data: `{reports[0].tests.path}` ({len(reports[0].tests)} rows). {COLUMNS}", ""]
    for report in reports:
        text += [f"## {report.kind}", "", report.table(markdown=True), ""]
    (out / "validation.md").write_text("\n".join(text))


def draw_curves(out: Path, tests, report, points: int) -> None:
    wheels = tests.wheels()
    fig, axes = fp.figure(len(PANELS), len(wheels), (4.2 * len(wheels), 9.0))
    axes = np.atleast_2d(axes)
    observed = fv.measured(tests)
    for column, (label, rows) in enumerate(wheels):
        first = tests.select(rows[:1])
        slip_max = max(0.6, float(tests.slip[rows].max()))
        slips = np.linspace(0.0, slip_max, points)
        curves = {name: fv.predict_rows(first, model, slip=slips[None, :])
                  for name, model in report.models.items()}
        for row, quantity in enumerate(PANELS):
            ax = axes[row, column]
            for name, values in curves.items():
                valid = values["status"][0] == 0
                ax.plot(slips, fp.masked(fp.display(quantity, values[quantity][0]), valid), label=name)
            ax.plot(tests.slip[rows], fp.display(quantity, observed[quantity][rows]), "ko", label="measured")
            ax.set_xlabel(fp.label("slip"))
            ax.set_ylabel(fp.label(quantity))
            if row == 0:
                ax.set_title(label, fontsize=9)
            if quantity == "drawbar_pull":
                limit = 1.5 * float(np.nanmax(np.abs(observed[quantity][rows]))) + 5.0
                ax.set_ylim(-limit, limit)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Predictions (no fitting) against measured single-wheel tests")
    fp.save_figure(fig, out / "validation_curves.png")


def draw_scatter(out: Path, tests, reports) -> None:
    observed = fv.measured(tests)
    colors = {name: f"C{i}" for i, name in enumerate(reports[0].models)}     # one colour per model, every row
    fig, axes = fp.figure(len(reports), len(PANELS), (13.0, 4.2 * len(reports)))
    axes = np.atleast_2d(axes)
    for row, report in enumerate(reports):
        for column, quantity in enumerate(PANELS):
            ax = axes[row, column]
            measured = fp.display(quantity, observed[quantity])
            for name, values in report.predictions.items():
                valid = (values["status"] == 0) & np.isfinite(measured)
                ax.plot(measured[valid], fp.display(quantity, values[quantity])[valid], "o", ms=4, label=name,
                        color=colors.get(name))
            finite = measured[np.isfinite(measured)]
            span = [float(finite.min()), float(finite.max())]
            ax.plot(span, span, "k--", lw=0.8)
            ax.set_xlabel(f"measured {fp.label(quantity)}")
            ax.set_ylabel(f"predicted {fp.label(quantity)}")
            ax.set_title(report.kind, fontsize=9)
            if quantity == "drawbar_pull":
                ax.set_ylim(2 * span[0] - 5, 2 * span[1] + 5)
        axes[row, 0].legend(fontsize=7)
    fp.save_figure(fig, out / "validation_scatter.png")


def main(argv=None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    try:
        tests = fw.read_single_wheel_tests(args.data)
    except (ValueError, FileNotFoundError) as error:
        print(f"validation: error: {error}", file=sys.stderr)
        return 2
    out = fp.output_dir(args.out)
    prediction = fw.validate(tests)
    print(f"{len(tests)} measured rows from {args.data}\n")
    print("Predictions (no parameter fitted to the measurements):")
    print(prediction.table())
    print(COLUMNS)
    reports = [prediction]
    if not args.quick:
        models = {name: prediction.models[name] for name in CALIBRATED}
        calibrated = fw.cross_validate(tests, models)
        fitted = "; ".join(f"{contact}: {', '.join(names)}" for contact, names in fv.CALIBRATION_PARAMETERS.items()
                           if any(m.contact == contact for m in models.values()))
        print(f"\nCalibrated per soil ({fitted}) on half of each wheel's slips, predicted on the other half "
              "(two-fold cross-validation):")
        print(calibrated.table())
        reports.append(calibrated)
    best = prediction.best()
    print(f"\nbest prediction: {best}, median |DP error| = {100 * prediction.metric(best):.1f} % of the load")
    if len(reports) > 1:
        best_cv = reports[1].best()
        print(f"best calibrated (cross-validated): {best_cv}, median |DP error| = "
              f"{100 * reports[1].metric(best_cv):.1f} % of the load")
    write_outputs(out, reports)
    draw_curves(out, tests, prediction, args.points)
    draw_scatter(out, tests, reports)
    print(f"\nwrote {out}/validation.csv, validation.md, validation_curves.png, validation_scatter.png "
          f"({time.perf_counter() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
