"""Pareto fronts of two mission objectives by the epsilon-constraint method.

For objectives A (optimised) and B (constrained), both of `MISSION_OBJECTIVES`:

    1. the extremes: x_A = argopt A and x_B = argopt B (multi-start `optimize`, every limit
       of the problem in force); B ranges over [B(x_B), B(x_A)], the attainable range;
    2. for eps_k evenly spaced strictly inside that range, the problem

           optimise A(x)   subject to the problem's limits and   B(x) <= eps_k  (B minimised)
                                                                  B(x) >= eps_k  (B maximised)

       B's limit is mission_energy <= eps, wheel_mass <= eps / N (B = total_wheel_mass) or
       gradeability >= eps; the user's own limit on B, if tighter, stays in force;
    3. all eps_k are solved together: one `vmap` lane each (the lane's limit vector carries its
       eps), warm-started on the segment from x_B to x_A; unless every lane is then optimal and
       A monotone along the front, once more from each neighbour's solution (each lane keeps
       its best feasible end point);
    4. the non-dominated set of the feasible points (extremes included) is the front.

At each point the multiplier of the eps-row is the trade-off slope dA*/deps (display units of A
per display unit of B): what one more unit of B is worth in A along the front, a number a
genetic algorithm does not give. `hypervolume_2d` measures a front against a reference point.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path
from typing import Callable, Optional, Union

import numpy as np

from .mission import OBJECTIVE_SENSE
from .optimizer import (Options, _optimize, _optimize_problem, _Progress, _Runner, problem_design, scaled_design,
                        start_points, working_options)
from .problem import Problem, ProblemError, display_unit
from .report import DesignResult, _aligned, _plain

__all__ = ["ParetoFront", "pareto_front", "hypervolume_2d", "non_dominated"]


def _display(name: str, value: float) -> float:
    return value * display_unit(name)[1]


def _unit(name: str) -> str:
    return display_unit(name)[0]


def _epsilon_limit(problem: Problem, name: str) -> tuple[str, float]:
    """The limit that carries B <= eps (or >= eps) and the factor from eps (SI) to that limit."""
    if name == "total_wheel_mass":
        return "wheel_mass", 1.0 / problem.mission.vehicle.wheel_count
    return name, 1.0


def non_dominated(values: np.ndarray) -> np.ndarray:
    """Mask of the non-dominated rows of `values` (n, 2), both columns minimised."""
    values = np.asarray(values, float)
    keep = np.ones(len(values), bool)
    for k, row in enumerate(values):
        others = np.delete(values, k, axis=0)
        dominated = np.any(np.all(others <= row, axis=1) & np.any(others < row, axis=1))
        keep[k] = not dominated
    return keep


def hypervolume_2d(values, reference) -> float:
    """Area dominated by the points `values` (n, 2) and bounded by `reference` (both minimised)."""
    values = np.asarray(values, float).reshape(-1, 2)
    reference = np.asarray(reference, float)
    inside = values[np.all(values < reference, axis=1)]
    if not len(inside):
        return 0.0
    inside = inside[non_dominated(inside)]
    inside = inside[np.argsort(inside[:, 0])]
    area, previous = 0.0, reference[1]
    for a, b in inside:
        area += (reference[0] - a) * (previous - b)
        previous = b
    return float(area)


@dataclasses.dataclass
class ParetoFront:
    """A two-objective front (display units: Wh/km, kg, deg).

    Attributes:
        objectives: (A, B) names; A is optimised, B constrained.
        senses: +1 maximised, -1 minimised, per objective.
        points: the non-dominated points sorted by B: dicts with A, B, diameter, width, lam,
            trade_off (dA*/dB, display units), active_limits, epsilon (None at the extremes),
            converged.
        results: the `DesignResult` of every point (same order).
        evaluations: design evaluations (value + Jacobian) of all solves, extremes included.
        wall_time: seconds (compilation included on a first call).
        problem: the mission problem.
    """

    objectives: tuple[str, str]
    senses: tuple[float, float]
    points: list
    results: list
    evaluations: int
    wall_time: float
    problem: Problem

    @property
    def units(self) -> tuple[str, str]:
        """Display units of (A, B): Wh/km, kg or deg."""
        return _unit(self.objectives[0]), _unit(self.objectives[1])

    def values(self) -> np.ndarray:
        """(n, 2) array of (A, B) in display units."""
        return np.array([[p[self.objectives[0]], p[self.objectives[1]]] for p in self.points])

    def minimisation_values(self) -> np.ndarray:
        """(n, 2) with maximised objectives negated (both minimised), for hypervolumes."""
        return self.values() * -np.asarray(self.senses)

    def to_dict(self) -> dict:
        a, b = self.objectives
        return _plain(dict(objectives=list(self.objectives), units=list(self.units),
                           senses=list(self.senses), points=self.points, evaluations=self.evaluations,
                           wall_time=self.wall_time, problem=self.problem.name))

    def to_json(self, path: Union[str, Path]) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")

    def to_csv(self, path: Union[str, Path]) -> None:
        """One row per front point: A, B, the design, the trade-off slope, the active limits."""
        a, b = self.objectives
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow([f"{a} ({_unit(a)})", f"{b} ({_unit(b)})", "diameter (m)", "width (m)", "lam (-)",
                             f"trade_off d{a}/d{b} ({_unit(a)}/{_unit(b)})", "active_limits"])
            for p in self.points:
                writer.writerow([f"{p[a]:.8g}", f"{p[b]:.8g}", f"{p['diameter']:.8g}", f"{p['width']:.8g}",
                                 f"{p['lam']:.8g}", "" if p["trade_off"] is None else f"{p['trade_off']:.6g}",
                                 " ".join(p["active_limits"])])

    def table(self) -> str:
        """The front as a text table: A, B, the design, the trade-off slope dA*/dB, the active limits,
        a row of units under the names, and a note on the slope (none at the extremes)."""
        a, b = self.objectives
        ua, ub = self.units
        slope_unit = f"{ua} per {ub}"
        heads = [a, b, "diameter", "width", "lam", "trade-off"]
        units = [ua, ub, "m", "m", "-", slope_unit]
        a_cells, b_cells, slopes = (_aligned([p[k] for p in self.points], digits)
                                    for k, digits in ((a, 6), (b, 6), ("trade_off", 4)))
        cells = [[ac, bc, f"{p['diameter']:.4f}", f"{p['width']:.4f}", f"{p['lam']:.3f}", slope]
                 for p, ac, bc, slope in zip(self.points, a_cells, b_cells, slopes)]
        widths = [max(len(h), len(u) + 2, *(len(c[i]) for c in cells)) for i, (h, u) in enumerate(zip(heads, units))]
        line = lambda row, last: "  ".join(x.rjust(w) for x, w in zip(row, widths)) + ("  " + last if last else "")
        lines = [f"Pareto front: {a} ({ua}) against {b} ({ub}), {len(self.points)} non-dominated points, "
                 f"{self.evaluations} design evaluations, {self.wall_time:.1f} s",
                 line(heads, "active limits"), line([f"[{u}]" for u in units], "")]
        lines += [line(c, ", ".join(p["active_limits"])) for c, p in zip(cells, self.points)]
        lines.append(f"trade-off: d {a} / d {b} along the front, the multiplier of the epsilon row "
                     f"(none at the extremes)")
        return "\n".join(lines)


def _point(result: DesignResult, objectives, epsilon, epsilon_limit, factor) -> dict:
    a, b = objectives
    trade = None
    if epsilon is not None and epsilon_limit in result.multipliers:
        # dA*/d eps (SI) = multiplier of the limit (A's SI units per limit unit) x d limit / d eps.
        slope_si = result.multipliers[epsilon_limit] * factor
        trade = _display(a, slope_si) / _display(b, 1.0)
    return dict(**{a: getattr(result, a), b: getattr(result, b)}, diameter=result.diameter, width=result.width, lam=result.lam,
                trade_off=trade, active_limits=list(result.active_limits), active_bounds=list(result.active_bounds),
                epsilon=epsilon,
                converged=bool(result.converged), feasible=bool(result.feasible))


def _lanes_solve(problem, options, epsilons, z_starts, limit_name, factor, user, bar):
    """Solve the epsilon problems (one lane each) from the given starts; returns the lane results.

    `user` is the problem's own value of the epsilon's limit (None if it has none): the tighter stays."""
    count = len(epsilons)
    lane_options = options.replace(starts=count)
    runner = _Runner(problem, lane_options)
    index = problem.limit_names.index(limit_name)
    values = np.asarray(epsilons) * factor
    if user is not None:
        values = np.minimum(values, user) if limit_name != "gradeability" else np.maximum(values, user)
    runner.limit_values[:count, index] = values
    runner.limit_values[count:, index] = values[-1]
    z0 = np.zeros((runner.lanes, 3))
    z0[:count] = z_starts
    z0[count:] = z_starts[-1]
    results = _optimize(problem, lane_options, runner, bar, time.perf_counter(), z0=z0, per_lane=True)
    return results, runner.evaluations


def _regular(chain, a: str, b: str) -> bool:
    """Every point optimal and A strictly monotone against B along the chain (no lane left behind)."""
    if not all(r.feasible and r.converged for r in chain):
        return False
    steps = np.diff([getattr(r, a) for r in chain])
    return bool(np.all(steps > 0) or np.all(steps < 0))


def _better(candidate: DesignResult, incumbent: Optional[DesignResult], sense: float) -> bool:
    if incumbent is None or not incumbent.feasible:
        return candidate.feasible or incumbent is None
    return candidate.feasible and sense * candidate.objective > sense * incumbent.objective + 1e-12 * abs(incumbent.objective)


def _reused_extreme(optimum: DesignResult, problem: Problem, options: Options, objectives) -> str:
    """The objective whose extreme `optimum` is; raises `ValueError` naming what differs when it is
    not `optimize(problem with that objective, options)`'s result (another problem, limits, starts,
    seed or tolerances), so that a reused optimum is the extreme the front would have solved for."""
    name = getattr(optimum, "objective_name", None)
    if name not in objectives:
        raise ValueError(f"pareto_front(optimum=...): the optimum's objective {name!r} is neither of the "
                         f"front's objectives {list(objectives)}")
    if optimum.problem.replace(pareto=None) != problem.replace(objective=name, pareto=None):
        raise ValueError(f"pareto_front(optimum=...): the optimum is of another problem than the front's "
                         f"({problem.source or problem.name} with objective {name}: bounds, limits, vehicle, "
                         "conditions or model differ)")
    working = working_options(options)
    starts = problem_design(problem, start_points(problem, working.starts, working.seed))
    if len(optimum.starts) != len(starts) or not np.allclose([row["start"] for row in optimum.starts], starts,
                                                             rtol=1e-12, atol=0.0):
        raise ValueError(f"pareto_front(optimum=...): the optimum was solved from other starts than "
                         f"Options(starts={working.starts}, seed={working.seed}) gives")
    tolerances = {"kkt_tolerance": working.kkt_tolerance, "feasibility_tolerance": working.feasibility_tolerance}
    for key, value in tolerances.items():
        if optimum.kkt.get(key) != value:
            raise ValueError(f"pareto_front(optimum=...): the optimum was solved with {key} = "
                             f"{optimum.kkt.get(key)!r}, the front's options have {value!r}")
    return name


def _extremes(problem: Problem, options: Options, objectives, progress, optimum: Optional[DesignResult]):
    """({objective: its single-objective optimum}, evaluations): `optimum` (checked by
    `_reused_extreme`) for its objective, a multi-start `optimize` for the other(s)."""
    reused = _reused_extreme(optimum, problem, options, objectives) if optimum is not None else None
    extremes, evaluations = {}, 0
    for name in objectives:
        if name == reused:
            result = optimum
        else:
            label = f"front end: {'most' if OBJECTIVE_SENSE[name] > 0 else 'least'} {name}"
            # the float32 warning points at pareto_front's caller (through _extremes and pareto_front)
            result = _optimize_problem(problem.replace(objective=name), options, progress, label, stacklevel=4)
        evaluations += result.evaluations
        if not result.feasible:
            raise ProblemError(f"{problem.source or problem.name}: no feasible design for the front's extreme "
                               f"({name}): {result.message}")
        extremes[name] = result
    return extremes, evaluations


def pareto_front(problem: Problem, options: Optional[Options] = None, points: Optional[int] = None,
                 objectives: Optional[tuple[str, str]] = None,
                 progress: bool | Callable[[dict], None] = False,
                 optimum: Optional[DesignResult] = None) -> ParetoFront:
    """The front of two mission objectives (module docstring).

    Args:
        problem: a mission `Problem`; its `pareto` setting gives the defaults of the next two.
        options: `Options` of the extreme solves (starts, tolerances); the epsilon lanes use the same tolerances.
        points: number of front points, extremes included (>= 3).
        objectives: (A, B), two different names of `MISSION_OBJECTIVES`.
        progress: as in `optimize`: a bar per solve, labelled "front end: least <A>" (or "most"),
            the same for B, and "front: <n> interior points"; or a callback, whose dicts carry
            that label as ``solve``.
        optimum: `optimize(problem, options)`'s result when the problem's objective is A or B (a
            script that has just sized the wheel): that extreme is not solved again. Its
            evaluations still count in the front's; the wall time is this call's.

    Returns:
        A `ParetoFront`. Raises `ProblemError` when the problem is not a mission or when an
        extreme solve finds no feasible design (its report is in the message), and `ValueError`
        when `optimum` is not that extreme (another objective, problem, starts or tolerances).
    """
    if problem.mission is None:
        raise ProblemError(f"{problem.source or problem.name}: a Pareto front needs a mission problem ([vehicle])")
    if problem.uncertainty is not None:
        raise ProblemError(f"{problem.source or problem.name}: robust Pareto fronts are not supported; trace the "
                           "front of the problem without [uncertainty] (problem.replace(uncertainty=None, "
                           "statistic='mean', chance={}))")
    (default_objectives, default_points) = problem.pareto or (("total_wheel_mass", "mission_energy"), 16)
    objectives = tuple(objectives or default_objectives)
    points = default_points if points is None else points
    problem = problem.replace(pareto=(objectives, points))      # checks both (ProblemError)
    options = options or Options()
    options = options.replace(lanes=max(options.starts, points - 2, options.lanes))
    started = time.perf_counter()
    a, b = objectives
    extremes, evaluations = _extremes(problem, options, objectives, progress, optimum)
    at_a, at_b = extremes[a], extremes[b]          # at_a optimises A, at_b optimises B
    b_best, b_worst = getattr(at_b, b), getattr(at_a, b)
    to_si = 1.0 / display_unit(b)[1]
    epsilons = np.linspace(b_best, b_worst, points)[1:-1] * to_si      # SI
    limit_name, factor = _epsilon_limit(problem, b)
    user_limit = problem.limits.get(limit_name)
    eps_problem = problem.replace(objective=a, limits=dict(problem.limits, **{
        limit_name: problem.limits.get(limit_name, float(epsilons[0] * factor))}))
    fractions = np.linspace(0.0, 1.0, points)[1:-1, None]
    starts = (1 - fractions) * scaled_design(problem, at_b.design) + fractions * scaled_design(problem, at_a.design)
    interior = points - 2
    bar = _Progress(progress, label=f"front: {interior} interior point{'' if interior == 1 else 's'}", points=interior)
    try:
        lanes, count = _lanes_solve(eps_problem, options, epsilons, starts, limit_name, factor, user_limit, bar)
        evaluations += count
        sense_a = OBJECTIVE_SENSE[a]
        for shift in (1, -1):                       # warm starts from each neighbour's solution
            chain = [at_b] + list(lanes) + [at_a]
            if _regular(chain, a, b):
                break                               # every lane optimal and the front monotone: done
            neighbours = [chain[k + 1 - shift] for k in range(len(lanes))]
            starts = np.array([scaled_design(problem, r.design) for r in neighbours])
            again, count = _lanes_solve(eps_problem, options, epsilons, starts, limit_name, factor, user_limit, bar)
            evaluations += count
            lanes = [r2 if _better(r2, r1, sense_a) else r1 for r1, r2 in zip(lanes, again)]
    finally:
        bar.close()
    rows = [_point(at_b, objectives, None, limit_name, factor)]
    rows += [_point(r, objectives, float(e) / to_si, limit_name, factor) for r, e in zip(lanes, epsilons)]
    rows.append(_point(at_a, objectives, None, limit_name, factor))
    results = [at_b] + list(lanes) + [at_a]
    feasible = [k for k, row in enumerate(rows) if row["feasible"]]
    senses = (OBJECTIVE_SENSE[a], OBJECTIVE_SENSE[b])
    values = np.array([[rows[k][a], rows[k][b]] for k in feasible]) * -np.asarray(senses)
    keep = [feasible[k] for k in np.flatnonzero(non_dominated(values))] if feasible else []
    keep.sort(key=lambda k: rows[k][b])
    return ParetoFront(objectives=objectives, senses=senses, points=[rows[k] for k in keep],
                       results=[results[k] for k in keep], evaluations=int(evaluations),
                       wall_time=time.perf_counter() - started, problem=problem)
