"""Compare the library's epsilon-constraint Pareto front with pymoo's NSGA-II on the same problem.

    python experiments/pareto_vs_nsga2.py [--generations 300] [--seeds 1] [--points 16] [--out DIR] [--quick]

Needs pymoo (pip install -e '.[bench]'). Problem: optimize/problems/pressurized_rover_mission.toml,
objectives (total_wheel_mass kg, mission_energy Wh/km), both minimised, same bounds and limits.

- ours: `flexwheel_jax.design.pareto_front` (--points points, 8 starts per extreme). One "model
  evaluation" = values and the forward-mode Jacobian (3 tangents) at one design.
- NSGA-II: pymoo `NSGA2(pop_size=100)` for --generations generations per seed, a vectorised
  `Problem` whose `_evaluate` calls `fwd.evaluate_values` once per generation. One "model
  evaluation" = values only at one design (no Jacobian). Invalid designs get G = +1e3, F = 1e6.

Measured: the hypervolume of each non-dominated set against one reference point shared by both
methods (the nadir of the union of both non-dominated sets + 10 % of each objective's range, and
a wider one at + 50 %), NSGA-II's hypervolume per generation (its feasible population's
non-dominated set), the first generation at which it reaches 99.9 % of its final value (the
"converged" generation count), model evaluations, wall time after compilation (both kernels are
compiled, or loaded from the persistent cache, before timing; compile times reported apart) and
the number of non-dominated points. The issue's target: hypervolume ratio ours/NSGA-II >= 0.999
with <= 1/10 of NSGA-II's evaluations and wall time (NSGA-II at its converged generation count).

Writes OUT/pareto_vs_nsga2.csv (both fronts), OUT/pareto_vs_nsga2.md (the table) and the figure
docs/figures/pareto_vs_nsga2.png (OUT/pareto_vs_nsga2.png with --quick or a non-default --out).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "optimize" / "problems" / "pressurized_rover_mission.toml"
DEFAULT_OUT = ROOT / "experiments" / "out"
DEFAULT_FIGURE = ROOT / "docs" / "figures" / "pareto_vs_nsga2.png"
POP_SIZE = 100
STARTS = 8
CONVERGED = 0.999          # fraction of the final hypervolume that defines "converged"
TARGET_RATIO, TARGET_COST = 0.999, 0.1
INVALID_F, INVALID_G = 1e6, 1e3


def parse_args(argv=None):
    from flexwheel_jax import script_arguments as arg

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--generations", type=arg.count(1), default=300, help="NSGA-II generations per seed (default 300)")
    parser.add_argument("--seeds", type=arg.count(1), default=1, help="NSGA-II seeds 0..N-1 (default 1)")
    parser.add_argument("--points", type=arg.count(3, 256), default=16, help="points of our front, extremes included (default 16)")
    parser.add_argument("--out", type=arg.output_directory, default=DEFAULT_OUT, help="output directory of the CSV and markdown")
    parser.add_argument("--figure", help="figure path (default: docs/figures/pareto_vs_nsga2.png; "
                                         "OUT/pareto_vs_nsga2.png with --quick or a non-default --out)")
    parser.add_argument("--quick", action="store_true", help="smoke test: 5 points, 10 generations")
    parser.add_argument("--problem", default=str(PROBLEM), help=f"mission problem file (default {PROBLEM.name})")
    args = parser.parse_args(argv)
    if args.quick:
        args.points, args.generations = 5, 10
    if args.figure is None:
        default = not args.quick and Path(args.out).resolve() == DEFAULT_OUT.resolve()
        args.figure = str(DEFAULT_FIGURE if default else Path(args.out) / "pareto_vs_nsga2.png")
    return args


def require_pymoo():
    try:
        import pymoo  # noqa: F401
    except ImportError:
        raise SystemExit("pymoo is not installed: pip install -e '.[bench]'") from None


def evaluate_padded(fwd, problem, X):
    """`fwd.evaluate_values` of the rows of X, padded to a multiple of the population size so that the
    jitted kernel compiled once (at that batch size) serves every call whatever len(X) is (pymoo
    drops duplicate offspring); returns the values of the real rows only."""
    X = np.asarray(X, float).reshape(-1, 3)
    n = len(X)
    v = fwd.evaluate_values(problem, np.concatenate([X, np.repeat(X[:1], -n % POP_SIZE, axis=0)]))
    return {k: a[:n] for k, a in v.items()}


def nsga2_problem(fwd, problem):
    """The mission problem as a vectorised pymoo Problem: one `evaluate_values` call per batch,
    F = (total_wheel_mass kg, mission_energy Wh/km), G = the scaled limit rows g_j <= 0."""
    from pymoo.core.problem import Problem

    to_display = fwd.DISPLAY_UNITS["mission_energy"][1]                  # J/m -> Wh/km (1/3.6)
    lower, upper = np.asarray(problem.lower, float), np.asarray(problem.upper, float)
    m = evaluate_padded(fwd, problem, 0.5 * (lower + upper))["constraints"].shape[1]     # compiles

    class MissionProblem(Problem):
        def __init__(self):
            super().__init__(n_var=3, n_obj=2, n_ieq_constr=m, xl=lower, xu=upper)

        def _evaluate(self, X, out, *args, **kwargs):
            v = evaluate_padded(fwd, problem, X)
            F = np.stack([v["total_wheel_mass"], v["mission_energy"] * to_display], axis=1)
            valid = v["valid"] & np.all(np.isfinite(F), axis=1)
            out["F"] = np.where(valid[:, None], F, INVALID_F)
            out["G"] = np.where(valid[:, None], v["constraints"], INVALID_G)

    return MissionProblem()


def run_nsga2(pymoo_problem, generations, seed):
    """One NSGA-II run; per generation: evaluations, seconds since the start, feasible F and X."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.callback import Callback
    from pymoo.optimize import minimize

    class History(Callback):
        def __init__(self):
            super().__init__()
            self.rows = []

        def notify(self, algorithm):
            pop = algorithm.pop
            feasible = pop.get("CV")[:, 0] <= 0.0
            self.rows.append(dict(evaluations=algorithm.evaluator.n_eval, time=time.perf_counter() - started,
                                  F=pop.get("F")[feasible].copy(), X=pop.get("X")[feasible].copy()))

    history = History()
    started = time.perf_counter()
    minimize(pymoo_problem, NSGA2(pop_size=POP_SIZE), ("n_gen", generations), seed=seed,
             callback=history, verbose=False)
    return history.rows


def front_of(F, X=None):
    """Non-dominated rows of F (both minimised), sorted by mass; with X if given."""
    from flexwheel_jax.design import non_dominated

    F = np.asarray(F, float).reshape(-1, 2)
    keep = np.flatnonzero(non_dominated(F)) if len(F) else np.zeros(0, int)
    order = keep[np.argsort(F[keep, 0])]
    return F[order], None if X is None else np.asarray(X)[order]


def reference_points(ours, finals):
    """Nadir of the union of the non-dominated sets + 10 % and + 50 % of each objective's range."""
    union = np.concatenate([ours] + finals)
    nadir, ideal = union.max(axis=0), union.min(axis=0)
    span = np.where(nadir > ideal, nadir - ideal, 1.0)
    return nadir + 0.1 * span, nadir + 0.5 * span


def summarise_run(fwd, rows, references):
    """Hypervolume per generation, the converged generation and NSGA-II's numbers there and at the end.

    Converged: the first generation whose hypervolume (ref +10 %) reaches 99.9 % of the final one.
    The curve is not monotone (crowding truncation of the elitist population makes it jitter by
    ~0.1 %), so `settled` (the generation from which it stays >= 99.9 %) is reported beside it."""
    hv = np.array([[fwd.hypervolume_2d(front_of(r["F"])[0], ref) if len(r["F"]) else 0.0 for r in rows]
                   for ref in references])                             # (2, generations)
    tight = hv[0]
    k = int(np.argmax(tight >= CONVERGED * tight[-1]))
    below = np.flatnonzero(tight < CONVERGED * tight[-1])
    at = lambda j: dict(generation=j + 1, evaluations=rows[j]["evaluations"], wall_time=rows[j]["time"],
                        hv=hv[0, j], hv_wide=hv[1, j], points=len(front_of(rows[j]["F"])[0]))
    return dict(hv=hv, evaluations=np.array([r["evaluations"] for r in rows]), converged=at(k),
                final=at(len(rows) - 1), settled=int(below[-1] + 2) if len(below) else 1)


def ours_summary(front, references, wall_time, compile_time):
    import flexwheel_jax.design as fwd

    values = front.minimisation_values()
    return dict(hv=fwd.hypervolume_2d(values, references[0]), hv_wide=fwd.hypervolume_2d(values, references[1]),
                evaluations=front.evaluations, wall_time=wall_time, compile_time=compile_time, points=len(values))


def stat(values, fmt):
    values = np.asarray(values, float)
    if len(values) == 1:
        return format(values[0], fmt)
    return f"{format(values.mean(), fmt)} ± {format(values.std(ddof=1), fmt)}"


def table(ours, runs, nsga_compile, references, generations):
    """The comparison as markdown (NSGA-II: mean ± standard deviation over the seeds)."""
    lines = ["| method | generations | hypervolume (ref +10 %) | ours / this | hypervolume (ref +50 %) | ours / this | "
             "model evaluations | wall time (s) | compile time (s) | non-dominated points |",
             "|---|---|---|---|---|---|---|---|---|---|",
             f"| epsilon-constraint front (this library) | - | {ours['hv']:.6g} | 1 | {ours['hv_wide']:.6g} | 1 | "
             f"{ours['evaluations']} ¹ | {ours['wall_time']:.2f} | {ours['compile_time']:.1f} | {ours['points']} |"]
    for key, label in (("converged", f"NSGA-II, converged ({100 * CONVERGED:g} % of final hypervolume)"),
                       ("final", f"NSGA-II, end ({generations} generations)")):
        get = lambda name: [run[key][name] for run in runs]
        lines.append(
            f"| {label} | {stat(get('generation'), '.0f')} | {stat(get('hv'), '.6g')} | "
            f"{stat(ours['hv'] / np.array(get('hv')), '.5f')} | {stat(get('hv_wide'), '.6g')} | "
            f"{stat(ours['hv_wide'] / np.array(get('hv_wide')), '.5f')} | {stat(get('evaluations'), '.0f')} ² | "
            f"{stat(get('wall_time'), '.2f')} | {nsga_compile:.1f} | {stat(get('points'), '.0f')} |")
    (a0, b0), (a1, b1) = references
    lines += ["", f"Reference points (total_wheel_mass kg, mission_energy Wh/km): +10 % ({a0:.6g}, {b0:.6g}), "
                  f"+50 % ({a1:.6g}, {b1:.6g}): the nadir of the union of both non-dominated sets plus 10 % "
                  "(50 %) of each objective's range. Hypervolume unit: kg Wh/km.",
              f"NSGA-II over {len(runs)} seed(s) (mean ± standard deviation), pop_size {POP_SIZE}; converged = the "
              f"first generation whose hypervolume (ref +10 %) reaches {100 * CONVERGED:g} % of its final value "
              f"(it stays there from generation {stat([run['settled'] for run in runs], '.0f')} on: the curve jitters).",
              "¹ design evaluations: values and the forward-mode Jacobian (3 tangents) at one design.",
              "² value-only evaluations (no Jacobian), 100 per generation.",
              "Wall times exclude compilation (kernels compiled, or loaded from the persistent cache, first)."]
    return "\n".join(lines)


def verdict(ours, runs):
    """The issue's target against NSGA-II at its converged generation count (seed means)."""
    mean = lambda name: float(np.mean([run["converged"][name] for run in runs]))
    ratio = ours["hv"] / mean("hv")
    ratio_wide = ours["hv_wide"] / mean("hv_wide")
    evals = ours["evaluations"] / mean("evaluations")
    wall = ours["wall_time"] / mean("wall_time")
    mark = lambda ok: "MET" if ok else "MISSED"
    return "\n".join([
        f"Target (issue): hypervolume ratio >= {TARGET_RATIO} with <= 1/{1 / TARGET_COST:g} of NSGA-II's evaluations "
        "and wall time (NSGA-II at its converged generation count, seed mean):",
        f"  hypervolume ratio ours/NSGA-II: {ratio:.5f} (ref +10 %), {ratio_wide:.5f} (ref +50 %) -> "
        f"{mark(ratio >= TARGET_RATIO)}",
        f"  evaluations ours/NSGA-II: {ours['evaluations']} / {mean('evaluations'):.0f} = {evals:.3f} -> "
        f"{mark(evals <= TARGET_COST)}",
        f"  wall time ours/NSGA-II: {ours['wall_time']:.2f} s / {mean('wall_time'):.2f} s = {wall:.3f} -> "
        f"{mark(wall <= TARGET_COST)}"])


def diagnostics(fwd, problem, front, finals, references):
    """Where NSGA-II's final sets beat or extend beyond our front; our points under NSGA-II's evaluator."""
    ours = front.minimisation_values()
    designs = np.array([[p["diameter"], p["width"], p["lam"]] for p in front.points])
    g = evaluate_padded(fwd, problem, designs)["constraints"].max(axis=1)
    lines = [f"our front under the value kernel (NSGA-II's feasibility test, g <= 0): largest g {g.max():.2e}, "
             f"{int(np.sum(g > 0))} of {len(g)} points with g > 0"]
    by_energy = ours[np.argsort(ours[:, 1])]
    for seed, final in enumerate(finals):
        beats = [k for k, p in enumerate(ours) if np.any(np.all(final <= p, axis=1) & np.any(final < p, axis=1))]
        union = front_of(np.concatenate([ours, final]))[0]
        gain = fwd.hypervolume_2d(union, references[0]) / fwd.hypervolume_2d(ours, references[0]) - 1.0
        below = final[:, 0] - np.interp(final[:, 1], by_energy[:, 1], by_energy[:, 0])
        k = int(np.argmin(below))
        thinned = final[np.round(np.linspace(0, len(final) - 1, len(ours))).astype(int)]
        thin_ratio = fwd.hypervolume_2d(ours, references[0]) / fwd.hypervolume_2d(thinned, references[0])
        lines.append(f"seed {seed}: {len(beats)} of our {len(ours)} points dominated by NSGA-II; NSGA-II mass "
                     f"range [{final[:, 0].min():.4g}, {final[:, 0].max():.4g}] kg, energy range "
                     f"[{final[:, 1].min():.5g}, {final[:, 1].max():.5g}] Wh/km (ours [{ours[:, 0].min():.4g}, "
                     f"{ours[:, 0].max():.4g}] kg, [{ours[:, 1].min():.5g}, {ours[:, 1].max():.5g}] Wh/km); the union "
                     f"adds {100 * gain:.3f} % hypervolume to ours; largest NSGA-II point below our piecewise-linear "
                     f"front: {-below[k]:.3g} kg at {final[k, 1]:.5g} Wh/km; ours / NSGA-II thinned to {len(ours)} "
                     f"points: {thin_ratio:.5f} (ref +10 %)")
    return "\n".join(lines)


def write_csv(path, front, finals):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["method", "seed", "total_wheel_mass (kg)", "mission_energy (Wh/km)", "diameter (m)",
                         "width (m)", "lam (-)", "trade_off dmass/denergy (kg per Wh/km)"])
        for p in front.points:
            writer.writerow(["epsilon-constraint", "", f"{p['total_wheel_mass']:.8g}", f"{p['mission_energy']:.8g}",
                             f"{p['diameter']:.8g}", f"{p['width']:.8g}", f"{p['lam']:.8g}",
                             "" if p["trade_off"] is None else f"{p['trade_off']:.6g}"])
        for seed, (F, X) in enumerate(finals):
            for f, x in zip(F, X):
                writer.writerow(["NSGA-II", seed, *(f"{v:.8g}" for v in (*f, *x)), ""])


def figure(path, ours, ours_row, runs, histories, references):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(13, 5), constrained_layout=True)
    population = histories[0][runs[0]["converged"]["generation"] - 1]["F"]
    left.plot(population[:, 1], population[:, 0], ".", color="0.7", ms=4,
              label=f"NSGA-II population at generation {runs[0]['converged']['generation']} (seed 0, feasible)")
    for seed, rows in enumerate(histories):
        final = front_of(rows[-1]["F"])[0]
        label = f"NSGA-II final non-dominated set ({len(histories)} seed(s))" if seed == 0 else None
        left.plot(final[:, 1], final[:, 0], "x", color="tab:orange", ms=6, alpha=0.8, label=label)
    left.plot(ours[:, 1], ours[:, 0], "o-", color="tab:blue", ms=5, label="epsilon-constraint front (this library)")
    for ref, name in zip(references, ("+10 %", "+50 %")):
        left.plot(ref[1], ref[0], "s", color="black", mfc="none" if name == "+50 %" else "black", ms=6,
                  label=f"hypervolume reference ({name} of range)")
    left.set_xlabel("mission_energy (Wh/km)")
    left.set_ylabel("total_wheel_mass (kg)")
    left.set_title("fronts (both minimised)", fontsize=10)
    left.legend(fontsize=8)
    for seed, run in enumerate(runs):
        right.plot(run["evaluations"], run["hv"][0], "-", color="tab:orange", lw=1.2,
                   label="NSGA-II (ref +10 %)" if seed == 0 else None)
        c = run["converged"]
        right.plot(c["evaluations"], c["hv"], "v", color="tab:red", ms=7,
                   label=f"NSGA-II converged ({100 * CONVERGED:g} %)" if seed == 0 else None)
    right.axhline(ours_row["hv"], color="tab:blue", ls="--", label="ours (ref +10 %)")
    right.plot(ours_row["evaluations"], ours_row["hv"], "o", color="tab:blue", ms=7, label="ours: its evaluations")
    right.set_xscale("log")
    right.set_xlabel("model evaluations (ours: value + Jacobian; NSGA-II: value only)")
    right.set_ylabel("hypervolume (kg Wh/km)")
    best = max(ours_row["hv"], max(run["hv"][0].max() for run in runs))
    right.set_ylim(0.9 * best, 1.01 * best)
    right.set_title("hypervolume against model evaluations", fontsize=10)
    right.legend(fontsize=8)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def run_ours(fwd, problem, points):
    """Compile (warm-up), then time `pareto_front`; returns the front, its wall time and the compile time."""
    options = fwd.Options(starts=STARTS)
    compile_time = fwd.warm_up(problem, options.replace(lanes=max(STARTS, points - 2)))
    started = time.perf_counter()
    front = fwd.pareto_front(problem, options, points=points)
    return front, time.perf_counter() - started, compile_time


def run_theirs(fwd, problem, generations, seeds):
    """Compile `evaluate_values` at the batch size, then run NSGA-II per seed; returns histories and compile time."""
    started = time.perf_counter()
    pymoo_problem = nsga2_problem(fwd, problem)
    compile_time = time.perf_counter() - started
    histories = []
    for seed in range(seeds):
        print(f"NSGA-II seed {seed}: {generations} generations ...", flush=True)
        histories.append(run_nsga2(pymoo_problem, generations, seed))
    return histories, compile_time


def main(argv=None) -> int:
    args = parse_args(argv)
    require_pymoo()
    import jax

    jax.config.update("jax_enable_x64", True)
    from flexwheel_jax.cache import enable_compilation_cache

    enable_compilation_cache()
    import flexwheel_jax.design as fwd

    problem = fwd.load_problem(args.problem)
    print(f"{problem.name}: epsilon-constraint front, {args.points} points (compiling first) ...", flush=True)
    front, ours_wall, ours_compile = run_ours(fwd, problem, args.points)
    histories, nsga_compile = run_theirs(fwd, problem, args.generations, args.seeds)
    ours = front.minimisation_values()
    finals = [front_of(rows[-1]["F"], rows[-1]["X"]) for rows in histories]
    references = reference_points(ours, [F for F, _ in finals])
    ours_row = ours_summary(front, references, ours_wall, ours_compile)
    runs = [summarise_run(fwd, rows, references) for rows in histories]
    text = "\n\n".join([table(ours_row, runs, nsga_compile, references, args.generations), verdict(ours_row, runs)])
    print(front.table())
    print()
    print(text)
    print()
    print(diagnostics(fwd, problem, front, [F for F, _ in finals], references))
    (a0, b0) = references[0]
    print(f"hypervolume (reference {a0:.6g} kg, {b0:.6g} Wh/km): ours {ours_row['hv']:.6e}, NSGA-II "
          + ", ".join(f"{run['final']['hv']:.6e}" for run in runs))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "pareto_vs_nsga2.csv", front, finals)
    (out / "pareto_vs_nsga2.md").write_text(text + "\n")
    figure(args.figure, ours, ours_row, runs, histories, references)
    for path in (out / "pareto_vs_nsga2.csv", out / "pareto_vs_nsga2.md", Path(args.figure)):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
