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

import argparse
import csv
import json
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import flexwheel_jax as fw  # noqa: E402
from flexwheel_jax import sensitivity as sens  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "out"


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--samples", type=int, default=100_000, help="number of Monte Carlo draws")
    p.add_argument("--cov", type=float, default=0.1, help="coefficient of variation of every perturbed field (-)")
    p.add_argument("--fields", nargs="+", default=list(sens.UNCERTAIN_SOIL_FIELDS),
                   help="fields to perturb (Soil or Wheel float fields)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed")
    p.add_argument("--diameter", type=float, default=1.0, help="wheel diameter D (m)")
    p.add_argument("--width", type=float, default=0.3, help="wheel width B (m)")
    p.add_argument("--lam", type=float, default=0.75, help="equivalent-width coefficient lambda (-)")
    p.add_argument("--load", type=float, default=4000.0, help="vertical wheel load W (N)")
    p.add_argument("--slip", type=float, default=0.2, help="design slip ratio i (-)")
    p.add_argument("--gravity", type=float, default=9.81, help="gravity of the soil environment (m/s^2)")
    p.add_argument("--sinkage-model", choices=fw.SINKAGE_MODELS, default="lyasko")
    p.add_argument("--chunk-size", type=int, default=sens.OUTPUT_BATCH, help="draws per vmapped call")
    p.add_argument("--bins", type=int, default=120, help="histogram bins")
    p.add_argument("--save-samples", action="store_true", help="also write every draw to a CSV")
    p.add_argument("--quick", action="store_true", help="2,000 draws (smoke test)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory (default experiments/out/)")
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
    fig, ax = plt.subplots(figsize=(9, 5.5))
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
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    wheel = fw.Wheel(diameter=args.diameter, width=args.width, lam=args.lam)
    soil = fw.JLU_M1.replace(gravity=args.gravity)
    fw.validate_inputs(wheel, soil, args.load, args.slip)

    started = time.perf_counter()
    summary = sens.monte_carlo(wheel, soil, args.load, args.slip, cov=args.cov, samples=args.samples,
                               seed=args.seed, fields=args.fields, sinkage_model=args.sinkage_model,
                               chunk_size=args.chunk_size, progress=True)
    elapsed = time.perf_counter() - started

    dp_valid = summary.outputs["drawbar_pull"][summary.valid]
    correlations = {f: rank_correlation(summary.draws[f][summary.valid], dp_valid) for f in summary.fields}
    design = (f"D = {args.diameter:g} m, B = {args.width:g} m, lambda = {args.lam:g}, W = {args.load:g} N, "
              f"slip {args.slip:g}")
    print(f"Monte Carlo: {summary.samples:,} draws of {', '.join(summary.fields)} "
          f"(cov {100 * args.cov:g} %), JLU-M-1, {design}, {args.sinkage_model} sinkage")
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
    path = args.out / "uncertainty_summary.json"
    record = summary.to_dict()
    record.update(design=dict(diameter=args.diameter, width=args.width, lam=args.lam, load=args.load,
                              slip=args.slip, gravity=args.gravity, sinkage_model=args.sinkage_model),
                  rank_correlation_with_drawbar_pull=correlations,
                  units=dict(drawbar_pull="N", sinkage="m", torque="N·m"),
                  seconds=elapsed)
    path.write_text(json.dumps(record, indent=2))
    written.append(path)

    path = args.out / "uncertainty_quantiles.csv"
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        probs = sorted(summary.drawbar_pull.quantiles)
        writer.writerow(["quantity", "unit", "nominal", "mean", "std", "min", "max",
                         *[f"q{100 * p:g}" for p in probs], "valid_count", "invalid_count"])
        for q in sens.QUANTITIES:
            s = getattr(summary, q)
            writer.writerow([q, sens.QUANTITY_UNITS[q], summary.nominal[q], s.mean, s.std, s.minimum, s.maximum,
                             *[s.quantiles[p] for p in probs], summary.valid_count, summary.invalid_count])
        writer.writerow(["P(drawbar_pull<0)", "-", "", summary.probability_negative_drawbar_pull,
                         summary.probability_negative_stderr, "", "", *[""] * len(probs),
                         summary.valid_count, summary.invalid_count])
    written.append(path)

    path = args.out / "uncertainty_histogram.png"
    plot_histogram(path, summary, args.bins,
                   f"Drawbar pull under soil uncertainty (cov {100 * args.cov:g} %, {summary.samples:,} draws)\n"
                   f"{design}")
    written.append(path)

    if args.save_samples:
        path = args.out / "uncertainty_samples.csv"
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow([*summary.fields, *sens.QUANTITIES, "status"])
            columns = [summary.draws[f] for f in summary.fields] + [summary.outputs[q] for q in sens.QUANTITIES]
            for i in range(summary.samples):
                writer.writerow([*(repr(float(c[i])) for c in columns), int(summary.status[i])])
        written.append(path)

    for path in written:
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
