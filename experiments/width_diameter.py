"""Width and diameter study: the source's parameter study at 3750 N (its Fig. 12).

Sinkage z', compaction resistance R_c, bulldozing resistance R_b and drawbar pull DP of
the flexible wheel (lambda = 0.75, other fields the reference wheel's; --contact, --sinkage,
--bulldozing, --tread choose another `fw.Model`) on JLU-M-1 at a load of 3750 N, over a
width x diameter grid, at a stated design slip (default 0.2; the source does not say at
which slip its Fig. 12 was computed, nor its ranges: the defaults span the soil bin's test
wheels, D 0.8-1.2 m and B up to 0.55 m). One `flexwheel_jax.sweep` over
slip x width x diameter computes every figure and check.

The script then checks the source's stated trends against what this model gives, on every
step of the grid at the design slip (and, for context, at the --check-slips):
    sinkage falls with width and with diameter, and width matters more
        (compared by mean elasticities |d ln z/d ln B| vs |d ln z/d ln D|);
    compaction resistance falls with width and with diameter;
    bulldozing resistance rises with width and falls with diameter;
    drawbar pull rises with width and with diameter.
A trend "holds" when every valid grid step goes the stated way; otherwise the share of
steps that do is printed. Nothing is tuned to make a trend hold.

Writes into --out (default experiments/out/):
    width_diameter_curves.png  families of curves: each quantity vs width (one curve per
                               diameter) and vs diameter (one curve per width)
    width_diameter_maps.png    filled contour maps of the four quantities over (B, D)
    width_diameter_gradients.png  maps of d DP/d B and d DP/d D (N/m) from the same sweep
                               (`sweep(..., gradients=("width", "diameter"))`, exact derivatives)
    width_diameter.csv         every (slip, width, diameter) point: all Traction fields, SI units
    width_diameter_trends.txt  the trend report printed below

Examples:
    python experiments/width_diameter.py
    python experiments/width_diameter.py --slip 0.3 --sinkage equilibrium
    python experiments/width_diameter.py --quick --out /tmp/wd
"""

from __future__ import annotations

import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import flexwheel_jax as fw  # noqa: E402
from flexwheel_jax import plotting as fp  # noqa: E402
from flexwheel_jax import script_arguments as arg  # noqa: E402
from flexwheel_jax.sweep import sweep  # noqa: E402

QUANTITIES = ("sinkage", "compaction_resistance", "bulldozing_resistance", "drawbar_pull")
#: (quantity, axis, expected sign of the change as the axis grows) as stated by the source.
SOURCE_TRENDS = (
    ("sinkage", "width", -1),
    ("sinkage", "diameter", -1),
    ("compaction_resistance", "width", -1),
    ("compaction_resistance", "diameter", -1),
    ("bulldozing_resistance", "width", +1),
    ("bulldozing_resistance", "diameter", -1),
    ("drawbar_pull", "width", +1),
    ("drawbar_pull", "diameter", +1),
)
NAMES = {"sinkage": "sinkage", "compaction_resistance": "compaction resistance",
         "bulldozing_resistance": "bulldozing resistance", "drawbar_pull": "drawbar pull"}


def parse_args(argv=None):
    doc = __doc__.split("\n\n")
    parser = fp.script_parser(doc[0], epilog="\n\n".join(doc[1:]))
    parser.add_argument("--load", type=arg.quantity("load"), default=3750.0, help="wheel load W (N), default 3750")
    parser.add_argument("--slip", type=arg.quantity("slip"), default=0.2, help="design slip (-), default 0.2")
    parser.add_argument("--check-slips", type=arg.quantity("slip"), nargs="*", default=[0.1, 0.4, 0.6],
                        help="further slips at which the trends are also checked (default 0.1 0.4 0.6)")
    parser.add_argument("--width", type=arg.quantity("width"), nargs=2, default=[0.2, 0.55], metavar=("MIN", "MAX"),
                        help="width range B (m), default 0.2 0.55")
    parser.add_argument("--diameter", type=arg.quantity("diameter"), nargs=2, default=[0.8, 1.2], metavar=("MIN", "MAX"),
                        help="diameter range D (m), default 0.8 1.2")
    parser.add_argument("--points", type=arg.count(2), nargs=2, default=[36, 41], metavar=("NB", "ND"),
                        help="grid points in width and diameter (default 36 41; --quick: 6 5)")
    parser.add_argument("--lam", type=arg.quantity("lam"), default=0.75, help="equivalent-width coefficient (-), default 0.75")
    fp.add_model_options(parser)
    parser.add_argument("--gravity", type=arg.quantity("gravity"), default=9.81, help="gravity (m/s^2), default 9.81 (soil bin)")
    args = parser.parse_args(argv)
    arg.ordered(parser, "--width MIN", args.width[0], "MAX", args.width[1])
    arg.ordered(parser, "--diameter MIN", args.diameter[0], "MAX", args.diameter[1])
    if args.quick:
        args.points = [6, 5]
    return args


def _pairs(valid, axis: int):
    """Mask of grid steps (k, k+1) along `axis` whose two ends are both valid."""
    n = valid.shape[axis]
    return np.take(valid, np.arange(n - 1), axis=axis) & np.take(valid, np.arange(1, n), axis=axis)


def trend_share(values, valid, axis: int, sign: int) -> tuple[float, int]:
    """Share of valid grid steps along `axis` whose change has the given sign, and their count."""
    both = _pairs(valid, axis)
    count = int(both.sum())
    if count == 0:
        return float("nan"), 0
    return float(np.mean(np.sign(np.diff(values, axis=axis)[both]) == sign)), count


def mean_elasticity(values, valid, axis_values, axis: int) -> float:
    """Mean over valid grid steps of |d ln q / d ln x| (finite differences; q > 0)."""
    both = _pairs(valid & (values > 0), axis)
    if not both.any():
        return float("nan")
    log_q = np.log(np.where(valid & (values > 0), values, 1.0))
    shape = [1] * values.ndim
    shape[axis] = -1
    step = np.diff(log_q, axis=axis) / np.diff(np.log(axis_values)).reshape(shape)
    return float(np.mean(np.abs(step[both])))


def verdict(share: float, count: int) -> str:
    if count == 0:
        return "not checked (no valid grid steps)"
    if share == 1.0:
        return f"holds (all {count} grid steps)"
    if share == 0.0:
        return f"does NOT hold: the opposite on all {count} grid steps"
    return f"partly: {100 * share:.0f}% of {count} grid steps"


def trend_report(result, design_slip: float, args) -> str:
    slips = result.axes["slip"]
    widths, diameters = result.axes["width"], result.axes["diameter"]
    ax = {"width": result.axis("width") - 1, "diameter": result.axis("diameter") - 1}
    design = int(np.argmin(np.abs(slips - design_slip)))
    lines = [f"Source trends vs this model (model: {result.model.label}; W = {args.load:g} N, "
             f"B {widths[0]:g}-{widths[-1]:g} m, D {diameters[0]:g}-{diameters[-1]:g} m, "
             f"lambda = {args.lam:g}), at design slip i = {slips[design]:g}:"]
    valid = result.valid[design]
    for quantity, axis, sign in SOURCE_TRENDS:
        share, count = trend_share(getattr(result, quantity)[design], valid, ax[axis], sign)
        stated = "falls" if sign < 0 else "rises"
        lines.append(f"  {NAMES[quantity]} {stated} with {axis}: {verdict(share, count)}")
    for quantity, source_says in (("sinkage", "width matters more for sinkage"),
                                  ("compaction_resistance", "width matters (slightly) more for compaction resistance")):
        values = getattr(result, quantity)[design]
        e_width = mean_elasticity(values, valid, widths, ax["width"])
        e_diameter = mean_elasticity(values, valid, diameters, ax["diameter"])
        holds = "holds" if e_width > e_diameter else "does NOT hold"
        lines.append(f"  {source_says}: {holds} (mean |d ln q/d ln B| = {e_width:.3f}, "
                     f"|d ln q/d ln D| = {e_diameter:.3f})")
    flagged = int((~valid).sum())
    lines.append(f"  ({flagged} of {valid.size} grid points flagged by the model and excluded)")
    others = [k for k in range(len(slips)) if k != design]
    if others:
        header = "  share of grid steps with the source's sign at other slips: " + ", ".join(
            f"i = {slips[k]:g}" for k in others)
        lines.append(header)
        for quantity, axis, sign in SOURCE_TRENDS:
            shares = []
            for k in others:
                share, count = trend_share(getattr(result, quantity)[k], result.valid[k], ax[axis], sign)
                shares.append("  n/a" if count == 0 else f"{100 * share:4.0f}%")
            stated = "falls" if sign < 0 else "rises"
            lines.append(f"    {NAMES[quantity] + ' ' + stated + ' with ' + axis:44s} " + "  ".join(shares))
    return "\n".join(lines)


def write_figures(result, design_slip: float, args, out):
    slips = result.axes["slip"]
    design = int(np.argmin(np.abs(slips - design_slip)))
    widths, diameters = result.axes["width"], result.axes["diameter"]
    valid = result.valid[design]
    tag = (f"W = {args.load:g} N, i = {slips[design]:g}, λ = {args.lam:g}, {result.model.label}, "
           "JLU-M-1")

    pick = lambda values: sorted({int(round(k)) for k in np.linspace(0, len(values) - 1, min(5, len(values)))})
    fig, axes = fp.figure(len(QUANTITIES), 2, (12, 4 * len(QUANTITIES)))
    for row, quantity in enumerate(QUANTITIES):
        values = getattr(result, quantity)[design]  # indexed [width, diameter]
        by_width = {f"D = {diameters[j]:.2f} m": (values[:, j], valid[:, j]) for j in pick(diameters)}
        fp.plot_curves(axes[row, 0], "width", widths, by_width, quantity,
                       title=f"{fp.QUANTITIES[quantity].title} vs width", legend_title="diameter")
        by_diameter = {f"B = {widths[i]:.2f} m": (values[i, :], valid[i, :]) for i in pick(widths)}
        fp.plot_curves(axes[row, 1], "diameter", diameters, by_diameter, quantity,
                       title=f"{fp.QUANTITIES[quantity].title} vs diameter", legend_title="width")
    fig.suptitle(f"Influence of width and diameter: {tag}")
    curves = fp.save_figure(fig, out / "width_diameter_curves.png")

    fig, axes = fp.figure(2, 2, (12, 9.5))
    for ax, quantity in zip(axes.ravel(), QUANTITIES):
        fp.contour_map(ax, "width", widths, "diameter", diameters, quantity,
                       getattr(result, quantity)[design], valid, title=fp.QUANTITIES[quantity].title)
    fig.suptitle(f"Width x diameter maps: {tag}")
    maps = fp.save_figure(fig, out / "width_diameter_maps.png")

    fig, axes = fp.figure(1, 2, (12, 4.8))
    for ax, axis in zip(axes.ravel(), ("width", "diameter")):
        fp.contour_map(ax, "width", widths, "diameter", diameters, f"drawbar_pull_per_{axis}",
                       result.gradients["drawbar_pull"][axis][design], valid, cmap="coolwarm",
                       title=f"d DP / d {'B' if axis == 'width' else 'D'}: where more {axis} pays")
    fig.suptitle(f"Drawbar-pull gradients: {tag}")
    gradients = fp.save_figure(fig, out / "width_diameter_gradients.png")
    return curves, maps, gradients


def main(argv=None):
    args = parse_args(argv)
    start = time.perf_counter()
    wheel = fw.REFERENCE_WHEEL.replace(lam=args.lam)
    soil = fw.JLU_M1.replace(gravity=args.gravity)
    slips = np.array(sorted({round(s, 12) for s in [args.slip, *args.check_slips]}))
    result = sweep(wheel, soil, args.load, model=fp.model_from_args(args),
                   slip=slips,
                   width=np.linspace(*args.width, args.points[0]),
                   diameter=np.linspace(*args.diameter, args.points[1]), gradients=("width", "diameter"))
    out = fp.output_dir(args.out)
    columns = {fp.column_name(k): v for k, v in result.columns().items()}
    axes = [fp.column_name(k) for k in result.axis_names]
    csv_path = fp.write_csv(out / "width_diameter.csv", columns, valid=result.valid.ravel(), keep=axes)
    curves, maps, gradients = write_figures(result, args.slip, args, out)
    report = trend_report(result, args.slip, args)
    report_path = out / "width_diameter_trends.txt"
    report_path.write_text(report + "\n")
    print(report)
    for path in (csv_path, curves, maps, gradients, report_path):
        print(f"wrote {path}")
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
