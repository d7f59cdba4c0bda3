"""Robust wheel design under soil uncertainty (issue 11): the main job on an uncertain soil, against its nominal optimum.

    python experiments/robust_design.py [--problem FILE] [--out DIR] [--figure PNG] [--quick]

Runs optimize/problems/pressurized_rover_robust.toml: the pressurized rover's wheel with a 10 %
coefficient of variation on every soil parameter (lognormal), maximising the 10 % quantile of
drawbar pull over 2048 fixed soil samples under the chance limit P(sinkage > 45 mm) <= 5 %
(backed off to 4.2 % on the design samples, confidence 0.95) and a 40 kg mass budget. It
compiles first, then times (after compilation):

  robust optimum      the augmented Lagrangian on the 2048 samples, 8 starts
  nominal optimum     the same problem on the nominal soil (the chance limit as a plain 45 mm limit)
  verification        both designs on 100,000 fresh samples (another seed), 95 % intervals

and, for the record, the main job's 30 kg budget with the same chance limit (infeasible: the
report names the limits that cannot be met together). Prints the comparison table and writes

  OUT/robust_design.md     the table (markdown), designs, timings, the 30 kg infeasibility report
  OUT/robust_design.json   the robust result (`DesignResult.to_json`, with the verification)
  docs/figures/robust_design.png   drawbar pull and sinkage distributions of both designs
                           (OUT/robust_design.png with --quick or a non-default --out)

--quick: 256 design samples, 4096 verification samples, 2 starts, no 30 kg run (a smoke test).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import flexwheel_jax.design as fwd  # noqa: E402
from flexwheel_jax import plotting as fp  # noqa: E402
from flexwheel_jax import script_arguments as arg  # noqa: E402
from flexwheel_jax.design.report import robust_rows  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "optimize" / "problems" / "pressurized_rover_robust.toml"
DEFAULT_OUT = ROOT / "experiments" / "out"
DEFAULT_FIGURE = ROOT / "docs" / "figures" / "robust_design.png"


def parse_args(argv=None):
    parser = fp.script_parser(__doc__.split("\n\n")[0], epilog=__doc__,
                              quick_help="256 design samples, 4096 verification samples, 2 starts")
    parser.add_argument("--problem", type=Path, default=PROBLEM, help="robust problem file (default: %(default)s)")
    parser.add_argument("--figure", type=Path, help="distributions figure (default docs/figures/robust_design.png)")
    parser.add_argument("--starts", type=arg.count(1), default=8, help="starting points (default 8)")
    args = parser.parse_args(argv)
    if args.quick:
        args.starts = min(args.starts, 2)
    if args.figure is None:
        default = not args.quick and Path(args.out).resolve() == DEFAULT_OUT.resolve()
        args.figure = DEFAULT_FIGURE if default else Path(args.out) / "robust_design.png"
    return args


def markdown_table(result) -> str:
    """The robust-vs-nominal comparison (`report.robust_rows`) as a markdown table."""
    rows = robust_rows(result.robust, result.problem)
    lines = ["| quantity | unit | robust design | nominal design |", "|---|---|---|---|"]
    lines += [f"| {' | '.join(cell.replace('|', '/') for cell in row)} |" for row in rows]
    return "\n".join(lines)


def design_line(label: str, design, status: str, objective: str) -> str:
    return (f"- {label}: D = {design[0]:.4g} m, B = {design[1]:.4g} m, lam = {design[2]:.4g} ({status}; "
            f"{objective})")


def main(argv=None) -> int:
    args = parse_args(argv)
    problem = fwd.load_problem(args.problem)
    if args.quick:
        problem = problem.replace(uncertainty=problem.uncertainty.replace(samples=256, verification_samples=4096))
    options = fwd.Options(starts=args.starts)
    print(problem.describe(), "\n", flush=True)
    compile_seconds = fwd.warm_up(problem, options)
    print(f"compiled the robust and the nominal optimiser and the verification in {compile_seconds:.1f} s", flush=True)
    result = fwd.optimize(problem, options)
    print(result.table(), "\n")
    robust, nominal = result.robust, result.robust["nominal_design"]
    timings = dict(compile=compile_seconds, robust_optimum=result.wall_time, nominal_optimum=nominal["wall_time"],
                   verification=robust["verification_seconds"])
    infeasible = None
    if not args.quick:
        budget = problem.replace(limits=dict(problem.limits, wheel_mass=30.0))
        infeasible = fwd.optimize(budget, options.replace(verify=False))
        print(f"with the main job's 30 kg budget: {infeasible.message}\n")

    u = problem.uncertainty
    label = problem.statistic_label
    text = [f"# Robust design: {problem.name}", "",
            f"Soil: every parameter lognormal, cov {', '.join(f'{k} {v:g}' for k, v in u.cov.items())}; "
            f"{u.samples} design samples (seed {u.seed}), verification on {u.verification_samples} fresh samples "
            f"(seed {robust['verification_seed']}), 95 % intervals. Objective {label}; "
            + "; ".join(fwd.chance_words(k, *v) for k, v in problem.chance.items())
            + (f" (confidence {u.confidence:g})" if u.confidence else "") + ".", "",
            design_line("robust optimum", result.design, result.status, f"{label} = {result.objective:.6g} N on the "
                        "design samples"),
            design_line("nominal optimum", nominal["design"], nominal["status"],
                        f"drawbar pull {nominal['objective']:.6g} N on the nominal soil; active: "
                        f"{', '.join(nominal['active_limits']) or 'none'}"), "",
            markdown_table(result), "",
            f"Timings (2 cores, after compilation): robust optimum {timings['robust_optimum']:.1f} s "
            f"({args.starts} starts, {u.samples} samples), nominal optimum {timings['nominal_optimum']:.2f} s, "
            f"verification of both designs on {u.verification_samples} samples {timings['verification']:.2f} s; "
            f"compilation {compile_seconds:.1f} s.", ""]
    if infeasible is not None:
        text += [f"With the main job's 30 kg budget: {infeasible.message}", ""]
    out = fp.output_dir(args.out)
    (out / "robust_design.md").write_text("\n".join(text))
    result.to_json(out / "robust_design.json")
    payload = json.loads((out / "robust_design.json").read_text())
    payload["timings"] = timings
    if infeasible is not None:
        payload["budget_30kg"] = dict(status=infeasible.status, message=infeasible.message,
                                      conflicts=infeasible.conflicts)
    (out / "robust_design.json").write_text(json.dumps(payload, indent=2, allow_nan=False) + "\n")
    fp.robust_figure(result, args.figure)
    print(markdown_table(result), "\n")
    print(f"timings: compile {compile_seconds:.1f} s, robust optimum {timings['robust_optimum']:.1f} s, nominal "
          f"optimum {timings['nominal_optimum']:.2f} s, verification {timings['verification']:.2f} s")
    for path in (out / "robust_design.md", out / "robust_design.json", Path(args.figure)):
        print(f"wrote {path}")
    return 0 if result.feasible else 1


if __name__ == "__main__":
    raise SystemExit(main())
