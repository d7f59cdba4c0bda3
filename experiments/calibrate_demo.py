"""Calibration demo: recover known parameters from synthetic soil-bin data with `fw.calibrate`.

1. Synthetic soil-bin test: reference wheel (D 1.0 m, B 0.3 m), JLU-M-1, load 4000 N, slips
   evenly from 0.05 to 0.8, the model with the "true" parameters (default lam 0.68,
   rebound 0.42), plus independent normal noise of --noise times each quantity's RMS
   (default 3 %), and a fraction of cells blanked (missing measurements).
2. The data go to a CSV, `fw.calibrate` reads it back and fits the parameters from the
   project's defaults (lam 0.75, rebound 0.3).
3. A table shows true value, fitted value, standard error and |z| = |fitted - true| / stderr:
   recovery "within the reported uncertainty" means |z| < 3 for every parameter.

Writes into --out (default experiments/out/):
  calibration_synthetic_data.csv   the synthetic measurements (empty cells = missing)
  calibration_fit.json             fitted values, standard errors, |z|, correlation, errors
  calibration_fit.png              data against the fitted, true and starting models

Example:  python experiments/calibrate_demo.py --noise 0.05 --rows 24
          python experiments/calibrate_demo.py --params lam rebound phi --true phi=0.58
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import flexwheel_jax as fw  # noqa: E402
from flexwheel_jax import plotting as fp  # noqa: E402
from flexwheel_jax import script_arguments as arg  # noqa: E402
from flexwheel_jax import sensitivity as sens  # noqa: E402
from flexwheel_jax.calibrate import DATA_QUANTITIES, calibrate  # noqa: E402

LABELS = {"sinkage": ("sinkage z'", "mm", 1000.0), "drawbar_pull": ("drawbar pull DP", "N", 1.0),
          "torque": ("torque T", "N·m", 1.0)}


def parse_args(argv=None):
    p = fp.script_parser(__doc__.split("\n\n")[0], epilog=__doc__,
                         out_help="output directory (default experiments/out/)",
                         quick_help="8 slips (smoke test)")
    p.add_argument("--params", nargs="+", default=["lam", "rebound"], help="Wheel/Soil fields to fit")
    p.add_argument("--true", nargs="*", default=[], metavar="NAME=VALUE",
                   help="true values (SI) of fitted parameters; defaults lam=0.68 rebound=0.42, others +10 %%")
    p.add_argument("--load", type=arg.quantity("load"), default=4000.0, help="test load W (N)")
    p.add_argument("--rows", type=arg.count(2), default=16, help="number of test slips")
    p.add_argument("--slip-min", type=arg.quantity("slip"), default=0.05, help="smallest test slip (-)")
    p.add_argument("--slip-max", type=arg.quantity("slip"), default=0.8, help="largest test slip (-)")
    p.add_argument("--noise", type=arg.number(0.0), default=0.03, help="noise std as a fraction of each quantity's RMS")
    p.add_argument("--missing", type=arg.number(0.0, 1.0, high_closed=False), default=0.1, help="fraction of measurement cells left empty")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    fp.add_model_options(p)
    args = p.parse_args(argv)
    arg.ordered(p, "--slip-min", args.slip_min, "--slip-max", args.slip_max)
    if args.quick:
        args.rows = min(args.rows, 8)
    return args


def true_values(args, wheel, soil) -> dict[str, float]:
    values = {}
    for name in args.params:
        start = float(getattr(wheel, name) if hasattr(wheel, name) else getattr(soil, name))
        values[name] = {"lam": 0.68, "rebound": 0.42}.get(name, 1.1 * start)
    for item in args.true:
        name, _, text = item.partition("=")
        if name not in args.params:
            raise SystemExit(f"--true {item!r}: {name!r} is not among --params {args.params}")
        values[name] = float(text)
    return values


def split(values: dict, wheel, soil):
    wheel_changes = {k: v for k, v in values.items() if k in sens.WHEEL_FIELDS}
    soil_changes = {k: v for k, v in values.items() if k in sens.SOIL_FIELDS}
    return wheel.replace(**wheel_changes), soil.replace(**soil_changes)


def model_curves(wheel, soil, load, slips, model) -> dict[str, np.ndarray]:
    y, status = sens.outputs_rows(sens.pack_parameters(wheel, soil, load, slips, model), model)
    fw.status.raise_for_status(status, "calibrate_demo model curve")
    return {q: y[:, k] for k, q in enumerate(sens.QUANTITIES)}


def synthetic_data(args, wheel, soil, model) -> dict[str, np.ndarray]:
    slips = np.linspace(args.slip_min, args.slip_max, args.rows)
    clean = model_curves(wheel, soil, args.load, slips, model)
    rng = np.random.default_rng(args.seed)
    data = {"slip": slips}
    for q in DATA_QUANTITIES:
        scale = math.sqrt(float(np.mean(clean[q] ** 2)))
        noisy = clean[q] + args.noise * scale * rng.standard_normal(slips.shape)
        noisy[rng.random(slips.shape) < args.missing] = np.nan
        data[q] = noisy
    return data


def write_data_csv(path: Path, data: dict[str, np.ndarray], load: float) -> Path:
    """Soil-bin measurements as `fw.calibrate` reads them: slip, quantities (NaN -> empty cell), load."""
    columns = {"slip": data["slip"]}
    columns.update({q: [None if math.isnan(v) else v for v in data[q]] for q in DATA_QUANTITIES})
    columns["load"] = np.full(data["slip"].shape[0], float(load))
    return fp.write_csv(path, columns, significant_digits=None)


def plot_fit(path: Path, result, truth_curves, start_curves, fine_slips, title: str) -> None:
    fitted = model_curves(result.wheel, result.soil, result.load, fine_slips, result.model)
    fig, axes = fp.plt.subplots(1, 3, figsize=(16, 5))
    for q, ax in zip(DATA_QUANTITIES, axes):
        label, unit, factor = LABELS[q]
        ax.plot(result.data["slip"], result.data[q] * factor, "ko", ms=5, label="synthetic data")
        ax.plot(fine_slips, fitted[q] * factor, "tab:blue", lw=2, label="fitted model")
        ax.plot(fine_slips, truth_curves[q] * factor, "tab:green", ls="--", lw=1.5, label="true model")
        ax.plot(fine_slips, start_curves[q] * factor, "tab:gray", ls=":", lw=1.5, label="starting model")
        ax.set_xlabel("slip ratio i (-)")
        ax.set_ylabel(f"{label} ({unit})")
        ax.set_title(f"{label}: mean relative error {100 * result.mean_relative_error[q]:.1f} %")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fp.save_figure(fig, path)


def main(argv=None) -> int:
    args = parse_args(argv)
    model = fp.model_from_args(args)
    out = fp.output_dir(args.out)
    start_wheel, soil = fw.REFERENCE_WHEEL, fw.JLU_M1
    unknown = [p for p in args.params if p not in sens.WHEEL_FIELDS + sens.SOIL_FIELDS]
    if unknown:
        raise SystemExit(f"--params {unknown}: not Wheel/Soil float fields {sens.WHEEL_FIELDS + sens.SOIL_FIELDS}")
    truth = true_values(args, start_wheel, soil)
    true_wheel, true_soil = split(truth, start_wheel, soil)

    data = synthetic_data(args, true_wheel, true_soil, model)
    data_path = write_data_csv(out / "calibration_synthetic_data.csv", data, args.load)

    started = time.perf_counter()
    result = calibrate(data_path, start_wheel, soil, args.load, params=tuple(args.params),
                       model=model)
    elapsed = time.perf_counter() - started

    print(f"Synthetic soil-bin data: {args.rows} slips {args.slip_min:g}-{args.slip_max:g}, W = {args.load:g} N, "
          f"noise {100 * args.noise:g} % of each quantity's RMS, {100 * args.missing:g} % cells missing "
          f"-> {result.observations} observations")
    print(f"Fit ({model.label}): {result.iterations} Levenberg-Marquardt iterations, "
          f"{'converged' if result.converged else 'NOT converged'} ({result.message}), {elapsed:.1f} s")
    print(f"  {'parameter':>10} {'true':>12} {'start':>12} {'fitted':>12} {'stderr':>11} {'|z|':>6}")
    z = {}
    for name in result.parameters:
        err = result.stderr[name]
        z[name] = abs(result.values[name] - truth[name]) / err if err > 0 else math.inf
        print(f"  {name:>10} {truth[name]:>12.6g} {result.initial[name]:>12.6g} {result.values[name]:>12.6g} "
              f"{err:>11.3g} {z[name]:>6.2f}")
    recovered = all(v < 3.0 for v in z.values())
    print(f"  known values recovered within 3 standard errors: {'yes' if recovered else 'NO'}")
    if len(result.parameters) > 1:
        print("  correlation of the estimates:\n" + "\n".join(
            "    " + " ".join(f"{c:+.3f}" for c in row) for row in result.correlation))
    print("  mean relative error: " + ", ".join(
        f"{q} {100 * e:.2f} %" for q, e in result.mean_relative_error.items())
        + "   (the source's own model: sinkage 13.9 %, drawbar pull 11.5 %, torque 14.8 %)")

    fine = np.linspace(args.slip_min, args.slip_max, 60)
    truth_curves = model_curves(true_wheel, true_soil, args.load, fine, model)
    start_curves = model_curves(start_wheel, soil, args.load, fine, model)
    fig_path = out / "calibration_fit.png"
    fitted_text = ", ".join(f"{n} = {result.values[n]:.4g} ± {result.stderr[n]:.2g} (true {truth[n]:.4g})"
                            for n in result.parameters)
    plot_fit(fig_path, result, truth_curves, start_curves, fine,
             f"Calibration to synthetic soil-bin data (W = {args.load:g} N): {fitted_text}")

    json_path = out / "calibration_fit.json"
    json_path.write_text(json.dumps(dict(
        parameters=list(result.parameters), true=truth, initial=result.initial, fitted=result.values,
        stderr=result.stderr, abs_z=z, recovered_within_3_stderr=recovered,
        correlation=result.correlation.tolist(), mean_relative_error=result.mean_relative_error,
        rms_error=result.rms_error, observations=result.observations, iterations=result.iterations,
        converged=result.converged, message=result.message, noise=args.noise, seed=args.seed,
        model=dict(label=model.label, **model.choices()), load=args.load, seconds=elapsed,
    ), indent=2))
    for path in (data_path, json_path, fig_path):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
