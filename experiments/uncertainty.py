"""Monte Carlo propagation of soil-parameter uncertainty to drawbar pull, sinkage and torque.

Each of the soil's n, kc, kphi, c, phi, K and density is drawn independently as
p = p0 (1 + cov Z), Z ~ N(0, 1) (default cov 10 %), around JLU-M-1, and all draws go through
the model at the design point (`flexwheel_jax.sensitivity.monte_carlo`: one jitted, vmapped
function in fixed chunks). Draws the model flags invalid (e.g. phi >= 90 deg, n <= 0) are
excluded from the statistics and counted, never clipped. Writes into --out (default
experiments/out/):

  uncertainty_summary.json     mean, std, 5/50/95 % quantiles of DP, sinkage, torque; P(DP < 0);
                               invalid count; rank correlation of DP with every perturbed field
  uncertainty_quantiles.csv    the same statistics as a table
  uncertainty_histogram.png    DP histogram with quantiles, nominal value and DP = 0
  uncertainty_samples.csv      every draw and its outputs (only with --save-samples)

Example:  python experiments/uncertainty.py                    (100,000 draws, cov 10 %)
          python experiments/uncertainty.py --cov 0.2 --slip 0.1 --samples 20000
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from flexwheel_jax import plotting as fp  # noqa: E402
from flexwheel_jax import script_arguments as arg  # noqa: E402
from flexwheel_jax import sensitivity as sens  # noqa: E402


def parse_args(argv=None):
    p = fp.script_parser(__doc__.split("\n\n")[0], epilog=__doc__,
                         out_help="output directory (default experiments/out/)",
                         quick_help="2,000 draws (smoke test)")
    p.add_argument("--samples", type=arg.count(1), default=100_000, help="number of Monte Carlo draws")
    p.add_argument("--cov", type=arg.number(0.0), default=0.1, help="coefficient of variation of every perturbed field (-)")
    p.add_argument("--fields", nargs="+", default=list(sens.UNCERTAIN_SOIL_FIELDS), choices=sens.PERTURBABLE_FIELDS,
                   metavar="FIELD", help="fields to perturb (Soil, Wheel or Model float fields: "
                                         f"{', '.join(sens.PERTURBABLE_FIELDS)})")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed")
    fp.add_design_point(p, slip_help="design slip ratio i (-)")
    p.add_argument("--chunk-size", type=arg.count(1), default=sens.OUTPUT_BATCH, help="draws per vmapped call")
    p.add_argument("--bins", type=arg.count(1), default=120, help="histogram bins")
    p.add_argument("--save-samples", action="store_true", help="also write every draw to a CSV")
    args = p.parse_args(argv)
    if args.quick:
        args.samples = min(args.samples, 2000)
        args.bins = min(args.bins, 40)
    return args


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation (ties are improbable for continuous draws)."""
    rx = np.argsort(np.argsort(x)).astype(float)
    ry = np.argsort(np.argsort(y)).astype(float)
    return float(np.corrcoef(rx, ry)[0, 1])


def plot_histogram(path: Path, summary: sens.MonteCarloSummary, bins: int, title: str) -> None:
    dp = summary.outputs["drawbar_pull"][summary.valid]
    # The lower tail is long (a stiff exponent n sinks the wheel deep): the axis starts at the
    # 0.2 % quantile and the draws below it are counted in the legend.
    lower = float(np.quantile(dp, 0.002))
    below = int(np.count_nonzero(dp < lower))
    fig, ax = fp.plt.subplots(figsize=(9, 5.5))
    ax.hist(dp, bins=bins, range=(lower, float(dp.max())), density=True, color="tab:blue", alpha=0.7,
            label=f"{summary.valid_count:,} valid draws ({below} below {lower:.0f} N not shown)")
    q = summary.drawbar_pull.quantiles
    for prob, style in zip(sorted(q), ("--", "-", "-.")):
        ax.axvline(q[prob], color="k", ls=style, lw=1.2, label=f"{100 * prob:g} % quantile = {q[prob]:.0f} N")
    ax.axvline(summary.nominal["drawbar_pull"], color="tab:green", lw=1.5,
               label=f"nominal soil: {summary.nominal['drawbar_pull']:.0f} N")
    ax.axvline(0.0, color="tab:red", lw=1.5,
               label=f"DP = 0; P(DP < 0) = {100 * summary.probability_negative_drawbar_pull:.2f} %")
    ax.set_xlabel("drawbar pull DP (N)")
    ax.set_ylabel("probability density (1/N)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fp.save_figure(fig, path)


def quantile_table(summary: sens.MonteCarloSummary) -> dict[str, list]:
    """Columns of the statistics table: one row per quantity, then a row for P(DP < 0).

    The P(DP < 0) row carries the probability in `mean` and its standard error in `std`;
    its other statistics are None (empty cells).
    """
    probs = sorted(summary.drawbar_pull.quantiles)
    stats = [getattr(summary, q) for q in sens.QUANTITIES]
    rows = len(stats) + 1
    return {
        "quantity": [*sens.QUANTITIES, "P(drawbar_pull<0)"],
        "unit": [*(sens.QUANTITY_UNITS[q] for q in sens.QUANTITIES), "-"],
        "nominal": [*(summary.nominal[q] for q in sens.QUANTITIES), None],
        "mean": [*(s.mean for s in stats), summary.probability_negative_drawbar_pull],
        "std": [*(s.std for s in stats), summary.probability_negative_stderr],
        "min": [*(s.minimum for s in stats), None],
        "max": [*(s.maximum for s in stats), None],
        **{f"q{100 * p:g}": [*(s.quantiles[p] for s in stats), None] for p in probs},
        "valid_count": [summary.valid_count] * rows,
        "invalid_count": [summary.invalid_count] * rows,
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    wheel, soil, model = fp.design_point(args)
    out = fp.output_dir(args.out)

    started = time.perf_counter()
    summary = sens.monte_carlo(wheel, soil, args.load, args.slip, cov=args.cov, samples=args.samples,
                               seed=args.seed, fields=args.fields, model=model,
                               chunk_size=args.chunk_size, progress=True)
    elapsed = time.perf_counter() - started

    dp_valid = summary.outputs["drawbar_pull"][summary.valid]
    correlations = {f: rank_correlation(summary.draws[f][summary.valid], dp_valid) for f in summary.fields}
    design = (f"D = {args.diameter:g} m, B = {args.width:g} m, lambda = {args.lam:g}, W = {args.load:g} N, "
              f"slip {args.slip:g}")
    print(f"Monte Carlo: {summary.samples:,} draws of {', '.join(summary.fields)} "
          f"(cov {100 * args.cov:g} %), JLU-M-1, {design}, {model.label}")
    print(f"  {summary.samples / elapsed:,.0f} draws/s ({elapsed:.1f} s including compilation)")
    print(f"  invalid draws: {summary.invalid_count} ({100 * summary.invalid_fraction:.3f} %)"
          + "".join(f"\n    {n}: {text}" for text, n in summary.status_counts.items()))
    print(f"  {'quantity':>13} {'nominal':>11} {'mean':>11} {'std':>10} {'5 %':>11} {'50 %':>11} {'95 %':>11}")
    for q in sens.QUANTITIES:
        s = getattr(summary, q)
        qs = [s.quantiles[p] for p in sorted(s.quantiles)]
        print(f"  {q:>13} {summary.nominal[q]:>11.5g} {s.mean:>11.5g} {s.std:>10.4g} "
              + " ".join(f"{v:>11.5g}" for v in qs) + f"  {sens.QUANTITY_UNITS[q]}")
    print(f"  P(DP < 0) = {summary.probability_negative_drawbar_pull:.4f} "
          f"+/- {summary.probability_negative_stderr:.4f} (binomial standard error)")
    print("  rank correlation of DP with: "
          + ", ".join(f"{f} {c:+.2f}" for f, c in sorted(correlations.items(), key=lambda kv: -abs(kv[1]))))

    written = []
    path = out / "uncertainty_summary.json"
    record = summary.to_dict()
    record.update(design=dict(diameter=args.diameter, width=args.width, lam=args.lam, load=args.load,
                              slip=args.slip, gravity=args.gravity, model=model.choices()),
                  rank_correlation_with_drawbar_pull=correlations,
                  units=dict(drawbar_pull="N", sinkage="m", torque="N·m"),
                  seconds=elapsed)
    path.write_text(json.dumps(record, indent=2))
    written.append(path)

    written.append(fp.write_csv(out / "uncertainty_quantiles.csv", quantile_table(summary),
                                significant_digits=None))

    path = out / "uncertainty_histogram.png"
    plot_histogram(path, summary, args.bins,
                   f"Drawbar pull under soil uncertainty (cov {100 * args.cov:g} %, {summary.samples:,} draws)\n"
                   f"{design}")
    written.append(path)

    if args.save_samples:
        samples = {**{f: summary.draws[f] for f in summary.fields},
                   **{q: summary.outputs[q] for q in sens.QUANTITIES}, "status": summary.status}
        written.append(fp.write_csv(out / "uncertainty_samples.csv", samples, significant_digits=None))

    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
