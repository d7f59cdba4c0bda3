"""Design results: the result dataclass, multipliers in user terms, JSON and a text table.

Multipliers. The optimiser solves the scaled problem min f = -objective/S s.t.
g_j = c_j/L_j - 1 <= 0 with multipliers mu_j. Relaxing a limit L_k by dL changes the best
objective by

    d objective* / d L_k = S sum_{rows j of limit k} mu_j / L_k      (objective units per limit unit)

which is what `multipliers` holds ("one more kg of wheel mass is worth X N of drawbar pull").
A bound reaction, d objective*/d bound, comes from the projected gradient of the Lagrangian:
for an active upper bound of variable x_i, S (-dL/dz_i) / (upper_i - lower_i) per unit of x_i.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from .problem import LIMIT_UNITS, LIMITS, VARIABLE_UNITS, VARIABLES, Problem

__all__ = ["DesignResult", "limit_multipliers", "bound_multipliers", "multiplier_sentences"]

# (step in the limit's unit, words for one step) used in the sentences.
_LIMIT_STEPS = {
    "wheel_mass": (1.0, "one more kg of wheel mass"),
    "sinkage": (1e-3, "one more mm of allowed sinkage"),
    "deformation": (1e-3, "one more mm of allowed deformation"),
    "torque": (1.0, "one more N·m of motor torque"),
}
_VARIABLE_STEPS = {"diameter": (1e-3, "1 mm"), "width": (1e-3, "1 mm"), "lam": (0.01, "0.01")}
_OBJECTIVE_WORDS = {"drawbar_pull": "N of drawbar pull", "drawbar_pull_coefficient": "of drawbar pull coefficient",
                    "tractive_efficiency": "of tractive efficiency"}


@dataclasses.dataclass
class DesignResult:
    """Outcome of `optimize` (SI units; the fields listed first are the JSON's required ones).

    Attributes:
        diameter, width, lam: the design (m, m, -): the optimum, or the least-violating design
            of an infeasible problem.
        objective: the objective's value there (units in `objective_unit`).
        drawbar_pull: mean drawbar pull over the design slips (N).
        wheel_mass: wheel mass (kg). sinkage: largest dynamic sinkage over the slips (m).
        deformation: wheel deformation (m). torque: largest driving torque over the slips (N m).
        feasible: every limit met to `report_feasibility_tolerance` (relative).
        active_limits: limits whose relative slack is below `active_tolerance`.
        multipliers: d objective*/d limit for every limit of the problem (objective units per
            limit unit; 0 for inactive limits).
        iterations: augmented-Lagrangian (multiplier) iterations.
        evaluations: design evaluations (traction at every design slip, value and Jacobian),
            summed over all starts and phases.
        status: "optimal", "feasible, not converged", "infeasible" or "no valid design".
        message: a sentence summing up the outcome.
        objective_name, objective_unit: what was maximised.
        limits: per limit: limit, value, relative slack (1 - value/limit), active, multiplier.
        active_bounds, bound_multipliers: bounds the design sits on and d objective*/d bound
            (per unit of the variable, positive when moving the bound outwards would help).
        multiplier_sentences: the multipliers in words.
        kkt: stationarity, feasibility, complementarity residuals and their tolerances.
        converged: the KKT tolerances were met.
        inner_iterations: L-BFGS iterations of the returned start.
        traction_evaluations: evaluations x number of design slips.
        per_slip: slips with drawbar pull, sinkage and torque at each.
        starts: per start: start design, end design, objective, feasible, converged.
        path: designs visited by the returned start (k, 3), for plots.
        conflicts: for an infeasible problem, the minimal sets of limits that cannot be met
            together (with the smallest relative excess reachable for each set).
        violated_limits: limits the (least-violating) design exceeds.
        wall_time: seconds, including compilation on a first call.
        problem: the `Problem` (not serialised; its summary is).
    """

    diameter: float
    width: float
    lam: float
    objective: float
    drawbar_pull: float
    wheel_mass: float
    sinkage: float
    deformation: float
    torque: float
    feasible: bool
    active_limits: list
    multipliers: dict
    iterations: int
    evaluations: int
    status: str = ""
    message: str = ""
    objective_name: str = "drawbar_pull"
    objective_unit: str = "N"
    drawbar_pull_coefficient: float = math.nan
    tractive_efficiency: float = math.nan
    limits: dict = dataclasses.field(default_factory=dict)
    active_bounds: list = dataclasses.field(default_factory=list)
    bound_multipliers: dict = dataclasses.field(default_factory=dict)
    multiplier_sentences: list = dataclasses.field(default_factory=list)
    kkt: dict = dataclasses.field(default_factory=dict)
    converged: bool = False
    inner_iterations: int = 0
    traction_evaluations: int = 0
    per_slip: dict = dataclasses.field(default_factory=dict)
    starts: list = dataclasses.field(default_factory=list)
    path: Any = None
    conflicts: list = dataclasses.field(default_factory=list)
    violated_limits: list = dataclasses.field(default_factory=list)
    wall_time: float = math.nan
    problem: Optional[Problem] = dataclasses.field(default=None, repr=False)

    @property
    def design(self) -> np.ndarray:
        """(D m, B m, lam -) as an array."""
        return np.array([self.diameter, self.width, self.lam])

    def to_dict(self) -> dict:
        """JSON-ready dictionary (floats, lists, strings; NaN becomes null)."""
        out = {}
        for field in dataclasses.fields(self):
            if field.name == "problem":
                continue
            out[field.name] = _plain(getattr(self, field.name))
        if self.problem is not None:
            p = self.problem
            out["problem"] = dict(name=p.name, source=p.source, load=p.load, load_note=p.load_note,
                                  objective=p.objective, slips=list(p.slips), model=dict(p.model.choices(), **{
                                      f: float(getattr(p.model, f)) for f in ("a0", "a1", "lug_effect")}),
                                  bounds={k: list(v) for k, v in p.bounds.items()}, limits=dict(p.limits),
                                  gravity=float(p.soil.gravity))
        return out

    def to_json(self, path: Union[str, Path, None] = None, indent: int = 2) -> str:
        """The result as JSON text; also written to `path` when given."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False)
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(text + "\n")
        return text

    def table(self) -> str:
        """A readable summary: design, quantities against limits, multipliers, KKT residuals, cost."""
        p = self.problem
        lines = []
        title = f"wheel sizing: {p.name if p else ''}   status: {self.status}"
        lines += [title, "=" * len(title)]
        if p is not None:
            slips = ", ".join(f"{s:g}" for s in p.slips)
            lines.append(f"maximize {p.objective} at slip {slips} (model {p.model.label}); "
                         f"W = {p.load:.6g} N per wheel" + (f" ({p.load_note})" if p.load_note else ""))
        lines.append(self.message)
        lines.append("")
        lines.append(f"{'variable':<12}{'value':>12}  {'unit':<5}{'bounds':<18}note")
        for name in VARIABLES:
            value = getattr(self, name)
            bounds, note = "", ""
            if p is not None:
                lo, hi = p.bounds[name]
                bounds = "fixed" if lo == hi else f"[{lo:g}, {hi:g}]"
                if lo < hi:
                    if math.isclose(value, lo, rel_tol=0, abs_tol=1e-6 * (hi - lo)):
                        note = "at lower bound"
                    elif math.isclose(value, hi, rel_tol=0, abs_tol=1e-6 * (hi - lo)):
                        note = "at upper bound"
            lines.append(f"{name:<12}{value:>12.6g}  {VARIABLE_UNITS[name]:<5}{bounds:<18}{note}")
        lines.append("")
        lines.append(f"{'quantity':<26}{'value':>12}  {'unit':<5}{'limit':>10}{'slack':>9}  multiplier")
        obj_unit = self.objective_unit
        rows = [("drawbar_pull", self.drawbar_pull, "N"),
                ("drawbar_pull_coefficient", self.drawbar_pull_coefficient, "-"),
                ("tractive_efficiency", self.tractive_efficiency, "-"),
                ("wheel_mass", self.wheel_mass, "kg"), ("sinkage", self.sinkage, "m"),
                ("deformation", self.deformation, "m"), ("torque", self.torque, "N·m")]
        for name, value, unit in rows:
            mark = " *" if name == self.objective_name else ""
            limit, slack, mult = "", "", ""
            if name in self.limits:
                info = self.limits[name]
                limit = f"{info['limit']:.5g}"
                slack = f"{100 * info['slack']:.2f}%" if abs(info["slack"]) >= 5e-5 else "0.00%"
                if info.get("violated"):
                    mult = "VIOLATED"
                elif info["active"]:
                    mult = f"active: {info['multiplier']:.4g} {obj_unit}/{LIMIT_UNITS[name]}"
            lines.append(f"{name + mark:<26}{value:>12.6g}  {unit:<5}{limit:>10}{slack:>9}  {mult}")
        lines.append("(* objective)")
        if self.multiplier_sentences:
            lines.append("")
            lines += [f"  {s}" for s in self.multiplier_sentences]
        if self.conflicts:
            lines.append("")
            for conflict in self.conflicts:
                lines.append("  cannot be met together: " + " and ".join(
                    _limit_words(name, self.problem) for name in conflict["limits"]))
        if "stationarity" in self.kkt:
            k = self.kkt
            lines.append("")
            lines.append(f"KKT (scaled): stationarity {k['stationarity']:.1e} (tol {k['kkt_tolerance']:.0e}), "
                         f"feasibility {k['feasibility']:.1e} (tol {k['feasibility_tolerance']:.0e}), "
                         f"complementarity {k['complementarity']:.1e}")
        lines.append(f"cost: {self.iterations} augmented-Lagrangian iterations, {self.inner_iterations} L-BFGS "
                     f"steps (returned start), {self.evaluations} design evaluations (value + Jacobian, "
                     f"{len(self.starts)} starts), {self.wall_time:.2f} s")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.table()


def _limit_words(name: str, problem: Optional[Problem]) -> str:
    if problem is None or name not in problem.limits:
        return name
    return f"{name} <= {problem.limits[name]:g} {LIMIT_UNITS[name]}"


def _plain(value):
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def limit_multipliers(row_multipliers, rows, problem: Problem, scale: float) -> dict[str, float]:
    """d objective*/d L_k = S sum_{rows of k} mu_j / L_k for every limit of the problem."""
    mu = np.asarray(row_multipliers, float)
    out = {}
    for k, name in enumerate(LIMITS):
        if name in problem.limits:
            out[name] = float(scale * mu[np.asarray(rows) == k].sum() / problem.limits[name])
    return out


def bound_multipliers(grad_z, z, problem: Problem, scale: float, tolerance: float = 1e-6):
    """Active bounds and d objective*/d bound (objective units per unit of the variable, outward positive)."""
    active, values = [], {}
    for i, name in enumerate(VARIABLES):
        lo, hi = problem.bounds[name]
        if lo == hi:
            continue
        span = hi - lo
        if z[i] >= 1.0 - tolerance:
            active.append(f"{name} upper")
            values[f"{name}_upper"] = float(max(-grad_z[i], 0.0) * scale / span)
        elif z[i] <= tolerance:
            active.append(f"{name} lower")
            values[f"{name}_lower"] = float(max(grad_z[i], 0.0) * scale / span)
    return active, values


def multiplier_sentences(problem: Problem, multipliers: dict, active: list, bounds: dict) -> list[str]:
    """The multipliers in words, e.g. "one more kg of wheel mass is worth 41.2 N of drawbar pull"."""
    words = _OBJECTIVE_WORDS[problem.objective]
    sentences = []
    for name in active:
        step, phrase = _LIMIT_STEPS[name]
        worth = multipliers[name] * step
        extra = ""
        if problem.objective == "drawbar_pull_coefficient":
            extra = f" ({worth * problem.load:.4g} N of drawbar pull)"
        sentences.append(f"{phrase} is worth {worth:.4g} {words}{extra}")
    for key, value in bounds.items():
        name, side = key.rsplit("_", 1)
        step, phrase = _VARIABLE_STEPS[name]
        direction = "raising the upper" if side == "upper" else "lowering the lower"
        sentences.append(f"{direction} bound of {name} by {phrase} is worth "
                         f"{value * step:.4g} {words}")
    return sentences
