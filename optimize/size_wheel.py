"""Size a flexible wheel for a design problem file: the best wheel within the bounds and limits.

    python optimize/size_wheel.py [PROBLEM.toml] [--json OUT.json] [--plot OUT.png] [--starts N] [--pareto]

Without PROBLEM it runs optimize/problems/pressurized_rover.toml (a 6-wheel, 10,000 kg
pressurized rover on the Moon). Prints the problem, a progress bar, the result table, the
optimum's drawbar pull, sinkage and torque under every model family (the model-form spread)
and the timings (compilation separately), and writes the result as JSON and a figure: the
objective over the diameter-width plane at the optimum's lambda, with the limit contours,
the infeasible region, the optimum and the optimiser's path. Outputs default to
optimize/out/<problem>.json and .png. Exit status: 0 for a feasible result, 1 when the
problem is infeasible or has no valid design (or a Pareto front was asked for and none could be
traced: the reason is printed) or when XLA ran out of memory (the sizes to lower are printed:
starts, [uncertainty] samples, Pareto points), 2 for a bad problem file, 141 when the reader
closed the output early (``| head``).

A mission problem ([vehicle] and [[conditions]], e.g. optimize/problems/pressurized_rover_mission.toml)
prints the operating point of every condition. With a [pareto] section, or --pareto, it also
traces the front of two mission objectives (epsilon-constraint, all points in one vmapped solve)
and writes it as <problem>_pareto.json, .csv and .png.

A robust problem ([uncertainty], e.g. optimize/problems/pressurized_rover_robust.toml) optimises
the objective's statistic under chance limits on fixed soil samples, then verifies the optimum
and the nominal optimum on fresh samples (printed in the table and the JSON's "robust"); the
figure gains <plot>_robust.png, the distributions of drawbar pull and sinkage of both designs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Optional

HERE = Path(__file__).resolve().parent
DEFAULT_PROBLEM = HERE / "problems" / "pressurized_rover.toml"
OUT = HERE / "out"


def parse_args(argv=None):
    from flexwheel_jax.script_arguments import count

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Problem file schema: see README, section 'Problem file schema'.")
    parser.add_argument("problem", nargs="?", default=str(DEFAULT_PROBLEM),
                        help=f"problem TOML file (default: {DEFAULT_PROBLEM.relative_to(HERE.parent)})")
    parser.add_argument("--json", metavar="OUT.json", help="result JSON (default optimize/out/<problem>.json)")
    parser.add_argument("--plot", metavar="OUT.png", help="figure (default optimize/out/<problem>.png)")
    parser.add_argument("--no-plot", action="store_true", help="skip the figure")
    parser.add_argument("--starts", type=count(1), default=8, metavar="N", help="starting points solved at once (default 8)")
    parser.add_argument("--grid", type=count(2), metavar="N",
                        help="figure grid points per axis (default 41; 21 for a robust problem, 11 for a robust "
                             "mission: each grid design is a mission at every soil sample)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--pareto", action="store_true",
                        help="mission problems: trace the Pareto front ([pareto] of the file, else "
                             "total_wheel_mass against mission_energy, 16 points)")
    parser.add_argument("--points", type=count(3, 256), metavar="N",
                        help="mission problems: trace the Pareto front with N points, extremes included "
                             "(3-256; overrides [pareto])")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        problem = _start(args)
        points = _front_points(args, problem)
        json_path, plot_path = _outputs(args, problem)
    except UsageError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    try:
        return _run(args, problem, points, json_path, plot_path)
    except Exception as err:
        words = _out_of_memory_words(err, problem, args, points)
        if words is None:
            raise
        print(f"error: {words}", file=sys.stderr)
        return 1


def _out_of_memory_words(err: Exception, problem, args, points: Optional[int]) -> Optional[str]:
    """What to say when XLA ran out of memory (`RESOURCE_EXHAUSTED`), naming the sizes that set a
    kernel call's memory and how to lower them; None for any other error."""
    import jax

    if not isinstance(err, jax.errors.JaxRuntimeError) or "RESOURCE_EXHAUSTED" not in str(err):
        return None
    detail = str(err).strip().splitlines()[0]
    lanes = f"{args.starts} designs at once (--starts {args.starts}"
    lanes += f"; the Pareto front's {points - 2} interior points, --points {points})" if points else ")"
    soils, lower = "", "--starts" + (" or --points" if points else "")
    if problem.uncertainty is not None:
        samples = problem.uncertainty.samples
        soils = f", each at {samples + 1} soils (the nominal one and [uncertainty] samples = {samples})"
        lower = f"[uncertainty] samples or {lower}"
    return (f"out of memory ({detail}). The optimiser evaluates {lanes}{soils}, with their "
            f"Jacobians: lower {lower}.")


def _run(args, problem, points: Optional[int], json_path: Path, plot_path: Optional[Path]) -> int:
    """The sizing after the arguments and the problem are read: optimum, table, JSON, front,
    figure, model-form spread; returns the exit status."""
    import flexwheel_jax.design as fwd

    # One kernel width for the optimum and the front's lanes: one compilation serves both.
    options = fwd.Options(starts=args.starts, lanes=(points - 2) if points else 0)
    print(problem.describe())
    print()

    spread_loads = _prefetch(problem, options, figure=plot_path is not None)
    compile_seconds = fwd.warm_up(problem, options)
    print(f"compiled the optimiser in {compile_seconds:.1f} s", flush=True)
    started = time.perf_counter()
    result = fwd.optimize(problem, options, progress=not args.quiet)
    solve_seconds = time.perf_counter() - started
    print(result.table())
    print()
    result.to_json(json_path)
    # The spread's kernels may still be compiling: it runs in the background while the figure is drawn.
    spread = _spread_in_background(problem, result, spread_loads) if problem.mission is None else None
    front_seconds = None
    if points:
        print(f"wrote {json_path}")
        front_seconds = _front(problem, options, points, json_path, plot_path, args.quiet, result)

    plot_seconds, written = 0.0, []
    if plot_path is not None:
        started = time.perf_counter()
        written = _figures(problem, result, plot_path, args.grid, options, progress=not args.quiet)
        plot_seconds = time.perf_counter() - started
    if spread is not None:
        rows = spread.result()
        print("The optimum under every model family (model-form spread; docs/validation.md):")
        print(fwd.spread_table(rows))
        print()
        _add_to_json(json_path, model_spread=rows)
    if not points:
        print(f"wrote {json_path}")
    for path in written:
        print(f"wrote {path}")
    front_words = "" if front_seconds is None else f", Pareto front {front_seconds:.1f} s"
    figure_words = ("no figure" if plot_path is None
                    else f"figure {plot_seconds:.1f} s ({args.grid}x{args.grid} evaluations)")
    print(f"timings: compile {compile_seconds:.1f} s, optimise {solve_seconds:.2f} s (after compilation)"
          f"{front_words}, {figure_words}")
    return 0 if result.feasible and (front_seconds is not None or not points) else 1


#: Result statuses whose design is valid under the problem's model at every slip: the spread's
#: first row reads the optimum's own evaluation (`fwd.model_spread(..., evaluated=...)`).
_EVALUATED = ("optimal", "feasible, not converged")


class UsageError(ValueError):
    """A bad argument, problem file or FLEXWHEEL_XLA_OPTIONS value: one error line, exit status 2."""


def _start(args):
    """Set up JAX as the scripts run it (compile options before the first computation, float64, the
    persistent compilation cache) and read the problem; completes `args.grid`. Raises `UsageError`."""
    from flexwheel_jax.cache import enable_compilation_cache, use_fast_compile_options

    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        use_fast_compile_options()      # cheaper XLA compilation, before the first computation (=default: off)
    except ValueError as err:           # an unknown FLEXWHEEL_XLA_OPTIONS
        raise UsageError(str(err)) from None
    import jax

    jax.config.update("jax_enable_x64", True)
    enable_compilation_cache()          # warm runs load the compiled kernels ($FLEXWHEEL_CACHE_DIR, =off)
    import flexwheel_jax.design as fwd

    try:
        problem = fwd.load_problem(args.problem)
    except fwd.ProblemError as err:
        raise UsageError(str(err)) from None
    if args.grid is None:
        args.grid = default_grid(problem)
    return problem


#: Figure formats every matplotlib writes; another suffix is checked against matplotlib's own list
#: (importing it takes about 0.5 s, which a run with one of these does not pay before its work).
_COMMON_FORMATS = frozenset({"png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff"})


def _outputs(args, problem) -> tuple[Path, Optional[Path]]:
    """The result JSON's path and the figure's (None with --no-plot), checked before any work: their
    directories are created and writable (`script_arguments.check_writable`), and the figure's
    suffix is a format matplotlib writes. Raises `UsageError` naming the option and the path."""
    from flexwheel_jax.script_arguments import check_writable

    json_path = Path(args.json) if args.json else OUT / f"{problem.name}.json"
    plot_path = None if args.no_plot else (Path(args.plot) if args.plot else OUT / f"{problem.name}.png")
    for option, path in (("--json", json_path), ("--plot", plot_path)):
        try:
            if path is not None:
                check_writable(path)
        except ValueError as err:
            raise UsageError(f"{option}: {err}") from None
    suffix = plot_path.suffix[1:].lower() if plot_path is not None else ""
    if suffix and suffix not in _COMMON_FORMATS:
        from matplotlib.backend_bases import FigureCanvasBase

        formats = FigureCanvasBase.get_supported_filetypes()
        if suffix not in formats:
            raise UsageError(f"--plot {plot_path}: matplotlib cannot write '.{suffix}' figures; "
                             f"use one of {', '.join('.' + f for f in sorted(formats))}")
    return json_path, plot_path


def _front_points(args, problem) -> int:
    """Points of the Pareto front to trace: 0 for none. A mission problem traces one with a [pareto]
    section, --pareto or --points; its size is --points, else the section's, else 16. Raises
    `UsageError` for a front the problem cannot have (--pareto or --points without a mission, or
    with [uncertainty]); --points itself is checked by `parse_args` (3-256)."""
    option = "--points" if args.points is not None else "--pareto"
    wanted = args.pareto or args.points is not None
    if wanted and problem.mission is None:
        raise UsageError(f"{option} needs a mission problem ([vehicle] and [[conditions]])")
    if wanted and problem.uncertainty is not None:
        raise UsageError(f"{option}: robust Pareto fronts are not supported; drop [uncertainty] to trace the "
                         "nominal front")
    if problem.mission is None or not (wanted or problem.pareto is not None):
        return 0
    return args.points if args.points is not None else (problem.pareto[1] if problem.pareto else 16)


def _prefetch(problem, options, figure: bool):
    """Start the kernels' loads in background threads, traced one at a time in this order and
    compiled side by side: the optimiser's first, so that it is ready first
    (kernel_store.StoredJit.prefetch), then the model-form spread's, then the figure's. The
    spread's kernels, when the store does not hold them yet (a cold run), compile in a process of
    their own instead, beside this one's trace of the optimiser's kernel
    (`fwd.start_model_spread_process`), and a thread loads each as soon as it is stored; returns
    that thread's `Future` (its result: the process's exit status), or None."""
    import flexwheel_jax.design as fwd

    spread_process = fwd.start_model_spread_process(problem, evaluated=True) if problem.mission is None else None
    fwd.prefetch_optimizer(problem, options)
    spread_loads = None
    if spread_process is not None:          # its kernels load here as soon as it has stored each
        spread_loads = _in_background(fwd.wait_for_model_spread_process, spread_process, problem, evaluated=True)
    elif problem.mission is None:
        fwd.prefetch_model_spread(problem, evaluated=True)
    if figure:                              # queued after the spread's kernels: the figure comes last
        _import_in_background("matplotlib.pyplot")
        if _grid_kernel(problem) == "values":
            fwd.prefetch_values(problem, options)
    return spread_loads


def _figures(problem, result, plot_path: Path, grid: int, options, progress: bool) -> list[Path]:
    """Draw and write the objective map, and for a robust problem the distributions' figure;
    returns the paths written (printed by the caller, after the spread's table)."""
    draw(problem, result, plot_path, grid=grid, options=options, progress=progress)
    written = [plot_path]
    if result.robust_samples is not None:
        from flexwheel_jax.plotting import robust_figure

        figure = plot_path.with_name(plot_path.stem + "_robust.png")
        robust_figure(result, figure)
        written.append(figure)
    return written


def _spread_in_background(problem, result, spread_loads=None):
    """`fwd.model_spread` of the optimum started in a thread (a `concurrent.futures.Future` of its
    rows): in a cold run its kernels are still compiling when the optimum is found, and the figure,
    drawn meanwhile, needs only the optimiser's kernel. The problem's own row reads the optimum's
    evaluation (`_EVALUATED`). With the spread's kernels compiling in a process of their own
    (`_prefetch`), the thread first waits for `spread_loads`, the thread loading them."""
    import flexwheel_jax.design as fwd

    evaluated = result.per_slip if result.status in _EVALUATED else None

    def model_spread():
        if spread_loads is not None:
            spread_loads.result()
        return fwd.model_spread(problem, result.design, evaluated=evaluated)

    return _in_background(model_spread)


def _front(problem, options, points, json_path: Path, plot_path, quiet: bool, optimum) -> float | None:
    """Trace, print and write the Pareto front; returns its wall time (s), or None (with the reason
    printed) when there is none: an infeasible problem, or a front that cannot be traced. The
    `optimum` just found is the front's end for the problem's own objective (not solved again)."""
    import flexwheel_jax.design as fwd

    if not optimum.feasible:
        print("no Pareto front: no design meets the limits (above), so no point of a front can\n")
        return None
    objectives = problem.pareto[0] if problem.pareto else ("total_wheel_mass", "mission_energy")
    reused = optimum if problem.objective in objectives else None
    started = time.perf_counter()
    try:
        front = fwd.pareto_front(problem, options, points=points, objectives=objectives, progress=not quiet,
                                 optimum=reused)
    except fwd.ProblemError as err:
        print(f"no Pareto front: {err}\n")
        return None
    seconds = time.perf_counter() - started
    print(front.table())
    stem = json_path.with_name(json_path.stem + "_pareto")
    front.to_json(stem.with_suffix(".json"))
    front.to_csv(stem.with_suffix(".csv"))
    _add_to_json(json_path, pareto=front.to_dict())
    print(f"wrote {stem.with_suffix('.json')}, {stem.with_suffix('.csv')}")
    if plot_path is not None:
        from flexwheel_jax.plotting import pareto_figure

        figure = plot_path.with_name(plot_path.stem + "_pareto.png")
        pareto_figure(front, figure)
        print(f"wrote {figure}")
    print()
    return seconds


def _in_background(fn, *args, **kwargs):
    """`fn(*args, **kwargs)` in a thread of its own; returns its `concurrent.futures.Future`."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=getattr(fn, "__name__", "background"))
    future = pool.submit(fn, *args, **kwargs)
    pool.shutdown(wait=False)           # its one thread ends with the task
    return future


def _import_in_background(module: str) -> None:
    """Import `module` in a daemon thread. matplotlib.pyplot takes about 0.5 s to import; while
    the kernels load, XLA releases the GIL, so the import overlaps the load instead of following
    it. A later `import` of the module waits for this one (Python's per-module import lock)."""
    import importlib
    import threading

    threading.Thread(target=importlib.import_module, args=(module,), name=f"import {module}",
                     daemon=True).start()


def _add_to_json(path: Path, **entries) -> None:
    """Add top-level entries to a written result JSON."""
    import json

    payload = json.loads(path.read_text())
    payload.update(entries)
    path.write_text(json.dumps(payload, indent=2, allow_nan=False) + "\n")


def default_grid(problem) -> int:
    """Figure grid points per axis: 41; 21 for a robust problem (every grid design at every soil
    sample); 11 for a robust mission (each of those a mission: 0.48 s per design on 2 cores for
    the default one's 513 soils, so about 1 min for 11 x 11 against 3.5 min for 21 x 21)."""
    if problem.uncertainty is None:
        return 41
    return 11 if problem.mission is not None else 21


def draw(problem, result, path: Path, grid: int = 41, options=None, progress: bool = False) -> None:
    """Objective over two design variables (diameter-width when both are free) at the optimum's third.
    `progress`: a bar over the grid's evaluations (plain lines when stderr is not a terminal)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    import flexwheel_jax.design as fwd

    names = fwd.VARIABLES
    free = [i for i, n in enumerate(names) if problem.bounds[n][0] < problem.bounds[n][1]]
    plane = [0, 1] if {0, 1} <= set(free) else (free + [i for i in range(3) if i not in free])[:2]
    i, j = plane
    best = result.design
    axis_i = np.linspace(*problem.bounds[names[i]], grid) if i in free else np.array([best[i]])
    axis_j = np.linspace(*problem.bounds[names[j]], grid) if j in free else np.array([best[j]])
    A, Bm = np.meshgrid(axis_i, axis_j, indexing="ij")
    designs = np.broadcast_to(best, A.shape + (3,)).copy()
    designs[..., i], designs[..., j] = A, Bm
    ev = fwd.evaluate_designs(problem, designs, options, progress=progress, kernel=_grid_kernel(problem))

    units = {"diameter": "m", "width": "m", "lam": "-"}
    fig, ax = plt.subplots(figsize=(7.5, 5.8), constrained_layout=True)
    unit, factor = fwd.display_unit(problem.objective)
    objective = np.where(ev["valid"], ev["objective"] * factor, np.nan)
    label = f"{problem.statistic_label} ({unit})"
    if len(axis_i) > 1 and len(axis_j) > 1:
        filled = ax.contourf(A, Bm, objective, levels=24, cmap="viridis")
        fig.colorbar(filled, ax=ax, label=label)
        infeasible = np.where(ev["valid"] & ~ev["feasible"], 1.0, np.nan)
        if np.isfinite(infeasible).any():
            with plt.rc_context({"hatch.color": (0.0, 0.0, 0.0, 0.3), "hatch.linewidth": 0.6}):
                ax.contourf(A, Bm, np.nan_to_num(infeasible, nan=0.0), levels=[0.5, 1.5], colors="none",
                            hatches=["//"])
        colors = dict(wheel_mass="tab:red", sinkage="tab:orange", deformation="tab:pink", torque="white",
                      gradeability="tab:cyan", mission_energy="yellow", drawbar_pull_min="tab:purple")
        for name in list(problem.limits) + [f"chance[{k}]" for k in problem.chance]:
            values, limit, unit = _limit_grid(problem, ev, name)
            values = np.where(ev["valid"], values, np.nan)
            if np.nanmin(values) < limit < np.nanmax(values):
                lines = ax.contour(A, Bm, values, levels=[limit], colors=colors[fwd.limit_kind(name)], linewidths=1.8,
                                   linestyles="dashed" if name.startswith("chance[") else "solid")
                ax.clabel(lines, fmt={limit: _contour_label(problem, name, limit, unit)}, fontsize=8)
        if (~ev["valid"]).any():
            ax.contourf(A, Bm, (~ev["valid"]).astype(float), levels=[0.5, 1.5], colors="lightgrey")
        ax.set_ylabel(f"{names[j]} ({units[names[j]]})")
    else:
        x = axis_i if len(axis_i) > 1 else axis_j
        ax.plot(x, objective.ravel(), color="tab:blue")
        ax.set_ylabel(label)
    path_points = np.asarray(result.path) if result.path is not None else np.empty((0, 3))
    if path_points.ndim == 2 and len(path_points) and len(axis_j) > 1:
        ax.plot(path_points[:, i], path_points[:, j], "-", color="black", lw=1.0, marker=".", ms=3,
                label="optimiser path (returned start)")
        ax.plot(path_points[0, i], path_points[0, j], "o", mfc="none", mec="black", label="start")
    for start in result.starts:
        if len(axis_j) > 1:
            ax.plot(start["end"][i], start["end"][j], "x", color="white", ms=5)
    if len(axis_j) > 1:
        ax.plot(best[i], best[j], "*", color="gold", mec="black", ms=16,
                label=("optimum" if result.feasible else "least-violating design"))
        ax.legend(loc="upper left", fontsize=8, framealpha=0.85)
    k = [n for n in range(3) if n not in plane][0]
    ax.set_xlabel(f"{names[i]} ({units[names[i]]})")
    ax.set_title(f"{problem.name}: {problem.statistic_label} at {names[k]} = {best[k]:.4g}; "
                 f"hatched: limits violated", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _grid_kernel(problem) -> str:
    """The kernel that evaluates the figure's grid (`fwd.evaluate_designs`). A mission's: the
    values-only one, whose load overlaps the optimiser's (the default mission's figure 1.0 s
    against 1.5 s, its warm run 11.6-12.0 s against 12.2-12.9 s, its cold one 53 s against 48 s).
    A robust problem's too, a design or a few per call (`value_chunk`): it compiles while the
    robust optimum is sought, and a value costs half a value and Jacobian (the robust main job's
    21 x 21 grid 9.0-10.3 s -> 4.8-4.9 s; its warm runs 23.7 and 27.0 s -> 19.2 and 19.7 s, its
    cold one 42.0 -> 38.8 s). A nominal single-point problem's: the optimiser's, already compiled,
    so a cold run compiles one kernel fewer (three alternating runs: cold 10.27, 10.44, 10.47 ->
    9.61, 9.77, 10.48 s; warm 2.39-2.56 -> 2.52-2.58 s, the 41 x 41 grid 0.3 s slower)."""
    return "optimizer" if problem.mission is None and problem.uncertainty is None else "values"


def _contour_label(problem, name: str, limit: float, unit: str) -> str:
    if name.startswith("chance["):
        import flexwheel_jax.design as fwd

        return fwd.chance_words(fwd.limit_kind(name), *problem.chance[fwd.limit_kind(name)])
    return f"{name} = {limit:g} {unit}"


def _limit_grid(problem, ev, name):
    """(values, limit, unit) of a limited quantity on an `evaluate_designs` grid, in display units;
    a chance limit's values are the smoothed quantile of its quantity at its probability."""
    import numpy as np

    import flexwheel_jax.design as fwd

    if name.startswith("chance["):
        kind = fwd.limit_kind(name)
        unit, factor = fwd.display_unit(kind)
        values = ev["chance_quantile"][..., problem.chance_kinds.index(kind)]
        return values * factor, problem.chance[kind][0] * factor, unit
    unit, factor = fwd.display_unit(name)
    if problem.mission is not None and name in ("sinkage", "torque", "deformation"):
        values = np.max(ev[f"condition_{name}"], axis=-1)
    else:
        values = ev[name]
    return values * factor, problem.limits[name] * factor, unit


if __name__ == "__main__":
    from flexwheel_jax.cache import run_entry_point

    run_entry_point(main)       # ends without the interpreter's teardown (0.3-0.45 s of a warm run)
