"""Compare the design optimiser with SciPy's SLSQP on the same model and problems.

    python experiments/slsqp_comparison.py [PROBLEM.toml ...] [--starts N] [--sinkage M] [--out DIR]

Both methods solve the same scaled problem (see `flexwheel_jax.design.evaluate`):
minimise f(z) = -objective/S over z in [0, 1]^k (the free variables) subject to
g_j(z) = c_j/L_j - 1 <= 0, from the same start points.

- flexwheel_jax.design.optimize: augmented Lagrangian over optax L-BFGS, gradients by
  forward-mode differentiation through the implicit sinkage solve, all starts at once
  under vmap. One "evaluation" = objective, limits and their Jacobian at one design.
- scipy.optimize.minimize(method="SLSQP"), gradients by 2-point finite differences
  (SciPy's default), one start after the other, each evaluation a scalar jitted call of the
  same design functions (value only; repeated points are served from a cache).

Prints a table (optimum, objective, model evaluations, wall time after compilation) and
writes experiments/out/slsqp_comparison.json and .md.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PROBLEMS = [ROOT / "optimize" / "problems" / "pressurized_rover.toml",
                    ROOT / "tests" / "data" / "no_active_limit.toml",
                    ROOT / "tests" / "data" / "torque_limited.toml"]


def parse_args(argv=None):
    from flexwheel_jax import script_arguments as arg

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("problems", nargs="*", default=[str(p) for p in DEFAULT_PROBLEMS],
                        help="problem TOML files (default: the pressurized rover and two test problems)")
    parser.add_argument("--starts", type=arg.count(1), default=8, help="start points for both methods (default 8)")
    parser.add_argument("--ftol", type=arg.number(0.0, low_closed=False), default=1e-10, help="SLSQP ftol (default 1e-10)")
    parser.add_argument("--maxiter", type=arg.count(1), default=200, help="SLSQP iterations per start (default 200)")
    parser.add_argument("--sinkage", "--sinkage-model", choices=("lyasko", "equilibrium"),
                        help="override every problem's sinkage model (its Model's sinkage)")
    parser.add_argument("--out", type=arg.output_directory, default=ROOT / "experiments" / "out",
                        help="output directory")
    return parser.parse_args(argv)


class CountedModel:
    """The scaled design functions as a scalar jitted call, with an evaluation counter and a cache."""

    def __init__(self, problem, scale):
        import jax
        import jax.numpy as jnp

        from flexwheel_jax.design.evaluate import prepare, scaled_functions

        self.data, config = prepare(problem, objective_scale=scale)
        self.free = np.flatnonzero(np.asarray(problem.lower) < np.asarray(problem.upper))
        self.fn = jax.jit(lambda z, data: scaled_functions(z, data, config)[0])
        self.dtype = self.data.lower.dtype
        self.jnp = jnp
        self.evaluations = 0
        self.cache = {}
        self.enabled = _row_mask(problem)

    def __call__(self, y):
        key = np.asarray(y, float).tobytes()
        if key not in self.cache:
            z = np.zeros(3)
            z[self.free] = y
            F = np.asarray(self.fn(self.jnp.asarray(z, self.dtype), self.data))
            self.evaluations += 1
            if len(self.cache) > 64:
                self.cache.clear()
            self.cache[key] = F
        return self.cache[key]


def _row_mask(problem):
    from flexwheel_jax.design.evaluate import limit_rows
    from flexwheel_jax.design.problem import LIMITS

    rows = limit_rows(len(problem.slips))
    return np.array([LIMITS[k] in problem.limits for k in rows])


def run_slsqp(problem, scale, starts, ftol, maxiter):
    from scipy.optimize import minimize

    model = CountedModel(problem, scale)
    free = model.free
    enabled = model.enabled
    model(np.full(len(free), 0.5))  # compile
    model.evaluations = 0
    model.cache.clear()
    constraints = []
    if enabled.any():
        constraints.append(dict(type="ineq", fun=lambda y: -model(y)[1:][enabled]))
    candidates = []
    started = time.perf_counter()
    for z0 in starts:
        res = minimize(lambda y: model(y)[0], z0[free], method="SLSQP", bounds=[(0.0, 1.0)] * len(free),
                       constraints=constraints, options=dict(ftol=ftol, maxiter=maxiter))
        F = model(res.x)
        excess = float(np.max(np.maximum(F[1:][enabled], 0.0), initial=0.0))
        candidates.append(dict(y=res.x, f=float(F[0]), excess=excess, success=bool(res.success)))
    feasible = [c for c in candidates if c["excess"] <= 1e-6]
    best = min(feasible, key=lambda c: c["f"]) if feasible else min(candidates, key=lambda c: c["excess"])
    wall = time.perf_counter() - started
    z = np.zeros(3)
    z[free] = best["y"]
    x = np.asarray(problem.lower) + (np.asarray(problem.upper) - np.asarray(problem.lower)) * z
    return dict(design=x.tolist(), objective=-best["f"] * scale, feasible=best["excess"] <= 1e-6,
                violation=best["excess"], evaluations=model.evaluations,
                traction_calls=model.evaluations * len(problem.slips), wall_time=wall)


def main(argv=None) -> int:
    args = parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    import flexwheel_jax.design as fwd

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    options = fwd.Options(starts=args.starts)
    rows = []
    for path in args.problems:
        problem = fwd.load_problem(path)
        if args.sinkage:
            try:
                model = problem.model.replace(sinkage=args.sinkage)
            except ValueError as error:
                raise SystemExit(f"{path}: --sinkage {args.sinkage}: {error}") from None
            problem = problem.replace(model=model, name=f"{problem.name} ({args.sinkage})")
        print(f"{problem.name}: compiling ...", flush=True)
        fwd.warm_up(problem, options)
        started = time.perf_counter()
        result = fwd.optimize(problem, options)
        ours_wall = time.perf_counter() - started
        scale = result.kkt.get("objective_scale", abs(result.objective) or 1.0)
        starts = fwd.start_points(problem, args.starts, options.seed)
        theirs = run_slsqp(problem, scale, starts, args.ftol, args.maxiter)
        ours = dict(design=result.design.tolist(), objective=result.objective, feasible=result.feasible,
                    violation=result.kkt.get("feasibility", float("nan")), evaluations=result.evaluations,
                    traction_calls=result.traction_evaluations, wall_time=ours_wall)
        span = np.asarray(problem.upper) - np.asarray(problem.lower)
        span = np.where(span > 0, span, 1.0)
        rows.append(dict(problem=problem.name, objective_name=problem.objective,
                         unit=fwd.OBJECTIVE_UNITS[problem.objective], starts=args.starts,
                         methods={"augmented Lagrangian + L-BFGS (AD gradients, vmap)": ours,
                                  "SLSQP (finite-difference gradients)": theirs},
                         relative_objective_difference=abs(ours["objective"] - theirs["objective"])
                         / abs(ours["objective"]),
                         largest_scaled_design_difference=float(np.max(np.abs(
                             (np.asarray(ours["design"]) - np.asarray(theirs["design"])) / span)))))
    text = table(rows)
    print(text)
    stem = "slsqp_comparison" + (f"_{args.sinkage}" if args.sinkage else "")
    (out / f"{stem}.md").write_text(text + "\n")
    (out / f"{stem}.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"wrote {out / (stem + '.md')} and {out / (stem + '.json')}")
    return 0


def table(rows) -> str:
    lines = ["| problem | method | D (m) | B (m) | lam | objective | feasible | model evaluations | "
             "traction calls | wall time (s) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        for method, r in row["methods"].items():
            d = r["design"]
            lines.append(f"| {row['problem']} | {method} | {d[0]:.5f} | {d[1]:.5f} | {d[2]:.5f} | "
                         f"{r['objective']:.6g} {row['unit']} | {'yes' if r['feasible'] else 'no'} | "
                         f"{r['evaluations']} | {r['traction_calls']} | {r['wall_time']:.2f} |")
    lines.append("")
    for row in rows:
        lines.append(f"{row['problem']} ({row['objective_name']}, {row['starts']} starts): objectives differ by "
                     f"{100 * row['relative_objective_difference']:.2e} %, designs by "
                     f"{row['largest_scaled_design_difference']:.1e} of the bound range")
    lines.append("")
    lines.append("model evaluations: AD = value + forward-mode Jacobian at one design; "
                 "SLSQP = value at one design (finite-difference points included). "
                 "Wall times exclude compilation.")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
