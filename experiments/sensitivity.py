"""Elasticities (p/y) dy/dp of drawbar pull, sinkage and torque at a design point and across slip.

Every wheel field, soil field, model coefficient (a0, a1, lug_effect), the load and the slip;
all derivatives from one `jax.jacfwd`
(`flexwheel_jax.sensitivity.elasticities`). Writes into --out (default experiments/out/):

  sensitivity_reference.csv   one row per parameter: value, unit, dy/dp and (p/y) dy/dp for each output
  sensitivity_vs_slip.csv     elasticities of every output to every parameter, one row per slip
  sensitivity_vs_slip.png     the largest elasticities against slip
  sensitivity_tornado.png     change of each output for a -/+ X % change of each parameter
                              (the full model, bars) and the linear estimate from the elasticity (markers)

Example:  python experiments/sensitivity.py            (reference wheel D 1.0 m, B 0.3 m, lam 0.75,
                                                        JLU-M-1, 4000 N, slip 0.2)
          python experiments/sensitivity.py --quick --out /tmp/sens
"""

from __future__ import annotations

import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import flexwheel_jax as fw  # noqa: E402
from flexwheel_jax import plotting as fp  # noqa: E402
from flexwheel_jax import script_arguments as arg  # noqa: E402
from flexwheel_jax import sensitivity as sens  # noqa: E402

LABELS = {"drawbar_pull": "drawbar pull DP", "sinkage": "sinkage z'", "torque": "torque T"}


def parse_args(argv=None):
    p = fp.script_parser(__doc__.split("\n\n")[0], epilog=__doc__,
                         out_help="output directory (default experiments/out/)",
                         quick_help="small slip grid (smoke test)")
    fp.add_design_point(p)
    p.add_argument("--slip-min", type=arg.quantity("slip"), default=0.05, help="smallest slip of the slip curves (-)")
    p.add_argument("--slip-max", type=arg.quantity("slip"), default=0.8, help="largest slip of the slip curves (-)")
    p.add_argument("--slip-points", type=arg.count(2), default=64, help="number of slips in the slip curves")
    p.add_argument("--perturbation", type=arg.number(0.0, 1.0, low_closed=False, high_closed=False), default=0.1,
                   help="relative parameter change of the tornado chart (0.1 = -/+ 10 %%)")
    p.add_argument("--top", type=arg.count(1), default=8, help="parameters shown per panel of the slip plot")
    args = p.parse_args(argv)
    arg.ordered(p, "--slip-min", args.slip_min, "--slip-max", args.slip_max)
    if args.quick:
        args.slip_points = min(args.slip_points, 8)
    return args


def reference_table(point: sens.Sensitivity) -> dict[str, list]:
    """Columns of the design-point table: one row per parameter (value, unit, dy/dp, elasticity)."""
    columns = {"parameter": list(point.parameters),
               "unit": [sens.PARAMETER_UNITS[name] for name in point.parameters],
               "value": np.asarray(point.parameter, float)}
    for k, q in enumerate(point.quantities):
        columns[f"d_{q}_d_p"] = np.asarray(point.derivative[k], float)
        columns[f"elasticity_{q}"] = np.asarray(point.elasticity[k], float)
    return columns


def slip_table(slips, curve: sens.Sensitivity) -> dict[str, np.ndarray]:
    """Columns of the slip table: slip, status, every output, then every output's elasticities."""
    columns = {"slip": np.asarray(slips, float), "status": np.asarray(curve.status, int)}
    for k, q in enumerate(curve.quantities):
        columns[q] = np.asarray(curve.value[:, k], float)
    for k, q in enumerate(curve.quantities):
        for j, name in enumerate(curve.parameters):
            columns[f"elasticity_{q}_{name}"] = np.asarray(curve.elasticity[:, k, j], float)
    return columns


def tornado_changes(wheel, soil, load, slip, model, perturbation):
    """Full-model change of every output for p -> p (1 -/+ perturbation), each parameter alone."""
    nominal = np.asarray(sens.pack_parameters(wheel, soil, load, slip, model))
    count = len(sens.PARAMETERS)
    vectors = np.repeat(nominal[None, :], 1 + 2 * count, axis=0)
    for j in range(count):
        vectors[1 + 2 * j, j] *= 1.0 - perturbation
        vectors[2 + 2 * j, j] *= 1.0 + perturbation
    values, status = sens.outputs_rows(vectors, model)
    low = values[1::2] - values[0]
    high = values[2::2] - values[0]
    ok = (status[1::2] == 0) & (status[2::2] == 0)
    return values[0], low, high, ok  # (3,), (p, 3), (p, 3), (p,)


def plot_tornado(path, point, low, high, ok, perturbation, title):
    fig, axes = fp.plt.subplots(1, 3, figsize=(16, 6.5))
    for k, (q, ax) in enumerate(zip(point.quantities, axes)):
        unit = sens.QUANTITY_UNITS[q]
        scale = 1000.0 if q == "sinkage" else 1.0
        shown_unit = "mm" if q == "sinkage" else unit
        linear = np.asarray(point.scaled_derivative[k]) * perturbation
        span = np.abs(high[:, k] - low[:, k])
        order = [j for j in np.argsort(span) if ok[j]]
        names = [point.parameters[j] for j in order]
        y = np.arange(len(order))
        ax.barh(y, low[order, k] * scale, color="tab:blue", alpha=0.75,
                label=f"-{100 * perturbation:g} % (model)")
        ax.barh(y, high[order, k] * scale, color="tab:red", alpha=0.75,
                label=f"+{100 * perturbation:g} % (model)")
        ax.plot(-linear[order] * scale, y, "k|", markersize=12, label="linear: -/+ (p dy/dp) x")
        ax.plot(linear[order] * scale, y, "k|", markersize=12)
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_yticks(y, names)
        ax.set_xlabel(f"change of {LABELS[q]} ({shown_unit})")
        ax.set_title(f"{LABELS[q]} = {float(point.value[k]) * scale:.4g} {shown_unit}")
        ax.grid(axis="x", alpha=0.3)
        ax.legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    fp.save_figure(fig, path)


def plot_vs_slip(path, slips, curve: sens.Sensitivity, reference: sens.Sensitivity, top, load, title):
    fig, axes = fp.plt.subplots(1, 3, figsize=(16, 5.2), sharex=True)
    valid = np.asarray(curve.valid)
    for k, (q, ax) in enumerate(zip(curve.quantities, axes)):
        elasticity = np.array(curve.elasticity[:, k, :])
        elasticity[~valid] = np.nan
        if q == "drawbar_pull":  # elasticities blow up where DP crosses zero: hide |DP| < 1 % of W
            near_zero = np.abs(np.asarray(curve.value[:, k])) < 0.01 * load
            elasticity[near_zero] = np.nan
        ranking = np.argsort(-np.abs(np.asarray(reference.elasticity[k])))
        for rank, j in enumerate(ranking[:top]):  # line styles keep coinciding curves visible
            ax.plot(slips, elasticity[:, j], ls=("-", "--", ":", "-.")[rank % 4], lw=1.6,
                    label=curve.parameters[j])
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("slip ratio i (-)")
        ax.set_ylabel(f"elasticity of {LABELS[q]} (p/y) dy/dp (-)")
        ax.set_title(f"{LABELS[q]}: top {top} parameters")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
    fig.suptitle(title)
    fp.save_figure(fig, path)


def main(argv=None) -> int:
    args = parse_args(argv)
    wheel, soil, model = fp.design_point(args)
    out = fp.output_dir(args.out)
    started = time.perf_counter()

    point = sens.elasticities(wheel, soil, args.load, args.slip, model=model)
    if not bool(point.valid):
        fw.status.raise_for_status(point.status, "sensitivity at the design point")
    slips = np.linspace(args.slip_min, args.slip_max, args.slip_points)
    curve = sens.elasticities(wheel, soil, args.load, slips, model=model)
    _, low, high, ok = tornado_changes(wheel, soil, args.load, args.slip, model, args.perturbation)
    elapsed = time.perf_counter() - started

    design = (f"D = {args.diameter:g} m, B = {args.width:g} m, lambda = {args.lam:g}, JLU-M-1 "
              f"(g = {args.gravity:g} m/s^2), W = {args.load:g} N")
    print(f"Elasticities (p/y) dy/dp at {design}, slip {args.slip:g}, {model.label}")
    print(f"  DP = {float(point.value[0]):.2f} N, sinkage = {1000 * float(point.value[1]):.3f} mm, "
          f"torque = {float(point.value[2]):.2f} N·m")
    print(f"  {'parameter':>11} {'value':>12} {'unit':>10} {'E(DP)':>9} {'E(sinkage)':>11} {'E(torque)':>10}")
    for j in np.argsort(-np.abs(np.asarray(point.elasticity[0]))):
        name = point.parameters[j]
        e = np.asarray(point.elasticity[:, j])
        print(f"  {name:>11} {float(point.parameter[j]):>12.5g} {sens.PARAMETER_UNITS[name]:>10} "
              f"{e[0]:>9.4f} {e[1]:>11.4f} {e[2]:>10.4f}")
    print(f"  (computed in {elapsed:.1f} s including compilation)")

    written = [
        fp.write_csv(out / "sensitivity_reference.csv", reference_table(point), significant_digits=None),
        fp.write_csv(out / "sensitivity_vs_slip.csv", slip_table(slips, curve), significant_digits=None),
    ]

    path = out / "sensitivity_vs_slip.png"
    plot_vs_slip(path, slips, curve, point, args.top, args.load,
                 f"Elasticities across slip: {design}, {model.label}")
    written.append(path)

    path = out / "sensitivity_tornado.png"
    plot_tornado(path, point, low, high, ok, args.perturbation,
                 f"Tornado: each parameter -/+ {100 * args.perturbation:g} % at {design}, slip {args.slip:g}")
    written.append(path)
    skipped = [point.parameters[j] for j in np.flatnonzero(~ok)]
    if skipped:
        print(f"  tornado: skipped {skipped} (a -/+ {100 * args.perturbation:g} % change leaves the valid domain)")

    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
