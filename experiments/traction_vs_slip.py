"""Traction against slip: the source's soil-bin validation study (its Fig. 11).

Sinkage z', drawbar pull DP and driving torque T of the reference wheel (D = 1.0 m,
B = 0.3 m, lambda = 0.75; the size is this project's assumption, the source does not give
it) on JLU-M-1 at a load of 4000 N, for slips 0-0.8, with both sinkage models ("lyasko",
the source's Eq. 12, and "equilibrium", F_z = W) and for the flexible wheel and the
rigid-rim baseline of the same size (`fw.Model(contact=wheel, sinkage=model)`). Each of the
four cases is one `flexwheel_jax.sweep` over slip (the static balance is solved once per case).

Writes into --out (default experiments/out/):
    traction_vs_slip.png   three panels (sinkage, drawbar pull, torque vs slip), 4 curves each
    traction_vs_slip.csv   one row per (sinkage model, wheel, slip): every Traction field in
                           SI units; quantities left empty where the model flags the point

Examples:
    python experiments/traction_vs_slip.py
    python experiments/traction_vs_slip.py --quick --out /tmp/tvs
    python experiments/traction_vs_slip.py --load 3000 --gravity 1.62
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import flexwheel_jax as fw  # noqa: E402
from flexwheel_jax import plotting as fp  # noqa: E402
from flexwheel_jax import script_arguments as arg  # noqa: E402
from flexwheel_jax.sweep import TRACTION_FIELDS, sweep  # noqa: E402

MODELS = ("lyasko", "equilibrium")
WHEELS = ("flexible", "rigid")
PANELS = ("sinkage", "drawbar_pull", "torque")


def parse_args(argv=None):
    doc = __doc__.split("\n\n")
    parser = fp.script_parser(doc[0], epilog="\n\n".join(doc[1:]))
    parser.add_argument("--load", type=arg.quantity("load"), default=4000.0, help="wheel load W (N), default 4000")
    parser.add_argument("--diameter", type=arg.quantity("diameter"), default=1.0, help="wheel diameter D (m), default 1.0")
    parser.add_argument("--width", type=arg.quantity("width"), default=0.3, help="wheel width B (m), default 0.3")
    parser.add_argument("--lam", type=arg.quantity("lam"), default=0.75, help="equivalent-width coefficient (-), default 0.75")
    parser.add_argument("--gravity", type=arg.quantity("gravity"), default=9.81,
                        help="gravity (m/s^2): 9.81 soil bin (default), 1.62 Moon")
    parser.add_argument("--slip-max", type=arg.number(0.0, 1.0, low_closed=False, high_closed=False), default=0.8, help="largest slip (-), default 0.8")
    parser.add_argument("--points", type=arg.count(2), default=81, help="slip points (default 81; --quick: 9)")
    args = parser.parse_args(argv)
    if args.quick:
        args.points = 9
    return args


def run(args):
    soil = fw.JLU_M1.replace(gravity=args.gravity)
    wheel = fw.Wheel(diameter=args.diameter, width=args.width, lam=args.lam)
    slips = np.linspace(0.0, args.slip_max, args.points)
    cases = [(model, kind) for model in MODELS for kind in WHEELS]

    def one(case):
        model, kind = case
        return sweep(wheel, soil, args.load, slip=slips, model=fw.Model(contact=kind, sinkage=model))

    # The four cases are four compiled programs; XLA compiles outside the GIL, so threads
    # let them compile side by side on several cores (compilation dominates this script).
    with ThreadPoolExecutor(max_workers=min(len(cases), os.cpu_count() or 1)) as pool:
        results = dict(zip(cases, pool.map(one, cases)))
    return wheel, soil, slips, results


def write_outputs(args, wheel, slips, results):
    out = fp.output_dir(args.out)
    # CSV: one block of rows per case.
    columns = {"sinkage_model": [], "wheel": [], fp.column_name("slip"): []}
    columns.update({fp.column_name(f): [] for f in TRACTION_FIELDS})
    valid = []
    for (model, kind), result in results.items():
        columns["sinkage_model"] += [model] * len(slips)
        columns["wheel"] += [kind] * len(slips)
        columns[fp.column_name("slip")] += list(slips)
        for f in TRACTION_FIELDS:
            columns[fp.column_name(f)] += list(getattr(result, f))
        valid += list(result.valid)
    csv_path = fp.write_csv(out / "traction_vs_slip.csv", columns, valid=valid,
                            keep=("sinkage_model", "wheel", fp.column_name("slip")))

    fig, axes = fp.figure(1, 3, (15, 4.8))
    styles = {}
    for model in MODELS:
        for kind in WHEELS:
            styles[f"{kind}, {model}"] = dict(color="C0" if kind == "flexible" else "C3",
                                              linestyle="-" if model == "lyasko" else "--",
                                              marker="o" if args.points <= 21 else None)
    for ax, name in zip(axes[0], PANELS):
        curves = {f"{kind}, {model}": (getattr(results[model, kind], name), results[model, kind].valid)
                  for model in MODELS for kind in WHEELS}
        fp.plot_curves(ax, "slip", slips, curves, name, title=fp.QUANTITIES[name].title + " vs slip",
                       legend_title="wheel, sinkage model", styles=styles)
    fig.suptitle(f"Traction vs slip: D = {wheel.diameter:g} m, B = {wheel.width:g} m, λ = {wheel.lam:g}, "
                 f"W = {args.load:g} N, JLU-M-1 (g = {args.gravity:g} m/s²)")
    png_path = fp.save_figure(fig, out / "traction_vs_slip.png")
    return csv_path, png_path


def summary(slips, results) -> str:
    picks = sorted({int(np.argmin(np.abs(slips - s))) for s in (0.0, 0.2, 0.4, 0.6, slips[-1])})
    lines = [f"{'wheel':9s} {'model':12s} {'slip':>5s} {'sinkage mm':>11s} {'DP N':>9s} {'torque N·m':>11s} {'F_z/W':>6s}"]
    for (model, kind), r in results.items():
        for k in picks:
            if not r.valid[k]:
                lines.append(f"{kind:9s} {model:12s} {slips[k]:5.2f}  flagged: {'; '.join(fw.status.describe(r.status[k]))}")
                continue
            lines.append(f"{kind:9s} {model:12s} {slips[k]:5.2f} {1e3 * r.sinkage[k]:11.2f} {r.drawbar_pull[k]:9.1f} "
                         f"{r.torque[k]:11.1f} {r.vertical_force[k] / r.fixed['load']:6.3f}")
    return "\n".join(lines)


def main(argv=None):
    args = parse_args(argv)
    start = time.perf_counter()
    wheel, soil, slips, results = run(args)
    csv_path, png_path = write_outputs(args, wheel, slips, results)
    print(summary(slips, results))
    flagged = sum(int((~r.valid).sum()) for r in results.values())
    print(f"{flagged} of {sum(r.valid.size for r in results.values())} points flagged by the model")
    print(f"wrote {csv_path}")
    print(f"wrote {png_path}")
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
