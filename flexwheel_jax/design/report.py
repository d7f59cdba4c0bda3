"""Design results: the result dataclass, multipliers in user terms, JSON and a text table.

Multipliers. The optimiser solves the scaled problem min f = -objective/S s.t.
g_j = c_j/L_j - 1 <= 0 with multipliers mu_j. Relaxing a limit L_k by dL changes the best
objective by

    d objective* / d L_k = S sum_{rows j of limit k} mu_j / L_k      (objective units per limit unit)

which is what `multipliers` holds ("one more kg of wheel mass is worth X N of drawbar pull").
A bound reaction, d objective*/d bound, comes from the projected gradient of the Lagrangian:
for an active upper bound of variable x_i, S (-dL/dz_i) / (upper_i - lower_i) per unit of x_i.

In general (minimised objectives, lower limits, the smooth rows of a mission) the multiplier is

    d objective* / d L_k = -sense S sum_{rows j of limit k} mu_j dg_j/dL_k

with dg_j/dL_k by central differences of the compiled constraint functions (relative step
1e-5); for g = c/L - 1 that is the formula above (dg/dL = -c/L^2 = -1/L where active).
Mission objectives and limits are reported in Wh/km (energy) and degrees (gradeability).
A chance limit's row is a smoothed quantile against its limit (`design.robust`); its multiplier
is the value of relaxing the limit's value L at the same probability.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np

from .mission import wh_per_km
from .problem import (LIMIT_UNITS, LOWER_LIMITS, VARIABLE_UNITS,
                      VARIABLES, Problem, chance_name, chance_words, display_unit, exceedance_words, limit_kind)

__all__ = ["DesignResult", "limit_multipliers", "bound_multipliers", "multiplier_sentences", "display_objective",
           "limit_quantity", "limit_words", "mission_fields", "robust_fields", "robust_lines"]

# (step in the limit's unit, words for one step) used in the sentences.
_LIMIT_STEPS = {
    "wheel_mass": (1.0, "one more kg of wheel mass"),
    "sinkage": (1e-3, "one more mm of allowed sinkage"),
    "deformation": (1e-3, "one more mm of allowed deformation"),
    "torque": (1.0, "one more N·m of motor torque"),
    "gradeability": (math.radians(1.0), "one more degree of required gradeability"),
    "mission_energy": (3.6, "one more Wh/km of energy budget"),
    "slip_limit": (0.01, "0.01 more allowed operating slip"),
    "drawbar_pull_min": (1.0, "one more N of required drawbar pull"),
}
_VARIABLE_STEPS = {"diameter": (1e-3, "1 mm"), "width": (1e-3, "1 mm"), "lam": (0.01, "0.01")}
_OBJECTIVE_WORDS = {"drawbar_pull": "N of drawbar pull", "drawbar_pull_coefficient": "of drawbar pull coefficient",
                    "tractive_efficiency": "of tractive efficiency", "mission_energy": "Wh/km of mission energy",
                    "total_wheel_mass": "kg of total wheel mass", "gradeability": "deg of gradeability"}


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
        per_slip: slips with drawbar pull, sinkage, torque, bulldozing resistance and tractive
            efficiency at each (SI units).
        starts: per start: start design, end design, objective, feasible, converged.
        path: designs visited by the returned start (k, 3), for plots.
        conflicts: for an infeasible problem, the minimal sets of limits that cannot be met
            together (with the smallest relative excess reachable for each set).
        violated_limits: limits the (least-violating) design exceeds.
        wall_time: seconds, including compilation on a first call.
        total_wheel_mass: N x wheel mass (kg), mission problems only.
        mission_energy: share-weighted energy per distance (Wh/km), mission problems only.
        gradeability: steepest slope climbed at the gradeability slip (deg), mission problems only.
        conditions: per mission condition: name, slope_deg, load (N per wheel), required_pull
            (N per wheel), operating_slip, sinkage (m), torque (N m), energy (Wh/km), flags.
        (For a mission problem `objective` is in the display unit, Wh/km, kg or deg.)
        robust: for a robust problem (`Problem.uncertainty`): the statistics on the design samples
            (`design_samples`), and after `optimize`'s verification the fresh-sample statistics of the
            robust and the nominal optimum (`design.verification`: `robust`, `nominal`,
            `nominal_design`, timings).
        robust_samples: per-sample drawbar pull, sinkage and validity of both designs on the
            verification samples (numpy; not serialised), for figures.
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
    total_wheel_mass: float = math.nan
    mission_energy: float = math.nan
    gradeability: float = math.nan
    conditions: list = dataclasses.field(default_factory=list)
    robust: dict = dataclasses.field(default_factory=dict)
    robust_samples: Optional[dict] = dataclasses.field(default=None, repr=False)
    problem: Optional[Problem] = dataclasses.field(default=None, repr=False)

    @property
    def design(self) -> np.ndarray:
        """(D m, B m, lam -) as an array."""
        return np.array([self.diameter, self.width, self.lam])

    def to_dict(self) -> dict:
        """JSON-ready dictionary (floats, lists, strings; NaN becomes null)."""
        out = {}
        for field in dataclasses.fields(self):
            if field.name in ("problem", "robust_samples"):
                continue
            out[field.name] = _plain(getattr(self, field.name))
        if self.problem is not None:
            p = self.problem
            out["problem"] = dict(name=p.name, source=p.source, load=p.load, load_note=p.load_note,
                                  kind="single point" if p.mission is None else "mission",
                                  objective=p.objective, slips=list(p.slips), model=dict(p.model.choices(), **{
                                      f: float(getattr(p.model, f)) for f in ("a0", "a1", "lug_effect")}),
                                  bounds={k: list(v) for k, v in p.bounds.items()}, limits=dict(p.limits),
                                  gravity=float(p.soil.gravity))
            if p.uncertainty is not None:
                u = p.uncertainty
                out["problem"].update(
                    statistic=p.statistic, level=p.level,
                    chance={k: dict(value=v, probability=q) for k, (v, q) in p.chance.items()},
                    uncertainty=dict(samples=u.samples, seed=u.seed, distribution=u.distribution, cov=dict(u.cov),
                                     correlation={f"{a},{b}": r for (a, b), r in u.correlation.items()},
                                     verification_samples=u.verification_samples, confidence=u.confidence))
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
        if p is not None and p.mission is None:
            slips = ", ".join(f"{s:g}" for s in p.slips)
            lines.append(f"maximize {p.statistic_label} at slip {slips} (model {p.model.label}); "
                         f"W = {p.load:.6g} N per wheel" + (f" ({p.load_note})" if p.load_note else ""))
        elif p is not None:
            vehicle = p.mission.vehicle
            lines.append(f"{'maximize' if p.sense > 0 else 'minimize'} {p.objective} (model {p.model.label}); "
                         f"{float(vehicle.mass):g} kg rover on {vehicle.wheel_count} wheels")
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
        marked = p.statistic_label if p is not None else self.objective_name
        for name, value, unit in self._quantity_rows():
            mark = " *" if name == marked else ""
            limit, slack, mult = "", "", ""
            if name in self.limits:
                info = self.limits[name]
                kind = limit_kind(name)
                display, factor = display_unit(kind)
                objective_factor = display_objective(p, 1.0)[0] if p is not None else 1.0
                limit = f"{info['limit'] * factor:.5g}"
                slack = f"{100 * info['slack']:.2f}%" if abs(info["slack"]) >= 5e-5 else "0.00%"
                if info.get("violated"):
                    mult = "VIOLATED"
                elif info["active"]:
                    mult = f"active: {info['multiplier'] * objective_factor / factor:.4g} {obj_unit}/{display}"
            lines.append(f"{name + mark:<26}{value:>12.6g}  {unit:<5}{limit:>10}{slack:>9}  {mult}")
        lines.append("(* objective" + ("; limits without chance[] at the nominal soil, chance[q] rows: the "
                                       "smoothed quantile of q at the limit's probability, design samples)"
                                       if p is not None and p.uncertainty is not None else ")"))
        if self.conditions:
            lines.append("")
            lines.append(f"{'condition':<16}{'slope':>7}{'load':>9}{'pull':>9}{'slip':>8}{'sinkage':>9}"
                         f"{'torque':>9}{'energy':>9}  flags")
            lines.append(f"{'':<16}{'deg':>7}{'N':>9}{'N':>9}{'-':>8}{'m':>9}{'N·m':>9}{'Wh/km':>9}")
            for c in self.conditions:
                words = "; ".join(c["flag_words"]) if c["flags"] else ""
                lines.append(f"{c['name']:<16}{c['slope_deg']:>7.3g}{c['load']:>9.5g}{c['required_pull']:>9.4g}"
                             f"{c['operating_slip']:>8.4f}{c['sinkage']:>9.4f}{c['torque']:>9.5g}"
                             f"{c['energy']:>9.5g}  {words}")
        if self.multiplier_sentences:
            lines.append("")
            lines += [f"  {s}" for s in self.multiplier_sentences]
        if self.conflicts:
            lines.append("")
            for conflict in self.conflicts:
                lines.append("  cannot be met together: " + " and ".join(
                    limit_words(self.problem, name) for name in conflict["limits"]))
        if self.robust:
            lines.append("")
            lines += robust_lines(self.robust, p)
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

    def _quantity_rows(self) -> list[tuple[str, float, str]]:
        """(name, value, unit) of the quantity table: single-point or mission quantities."""
        p = self.problem
        rows = []
        if p is not None and p.uncertainty is not None:
            rows = [(p.statistic_label, self.objective, self.objective_unit)]
            for name, info in self.limits.items():
                if name.startswith("chance["):
                    unit, factor = display_unit(limit_kind(name))
                    rows.append((name, info["value"] * factor, unit))
        if p is None or p.mission is None:
            return rows + self._single_point_rows()
        rows += [("mission_energy", self.mission_energy, "Wh/km"), ("total_wheel_mass", self.total_wheel_mass, "kg"),
                ("gradeability", self.gradeability, "deg"), ("wheel_mass", self.wheel_mass, "kg"),
                ("sinkage", self.sinkage, "m"), ("deformation", self.deformation, "m"),
                ("torque", self.torque, "N·m")]
        rows += [(f"slip_limit[{c['name']}]", c["operating_slip"], "-") for c in self.conditions]
        return rows

    def _single_point_rows(self) -> list[tuple[str, float, str]]:
        return [("drawbar_pull", self.drawbar_pull, "N"),
                    ("drawbar_pull_coefficient", self.drawbar_pull_coefficient, "-"),
                    ("tractive_efficiency", self.tractive_efficiency, "-"),
                    ("wheel_mass", self.wheel_mass, "kg"), ("sinkage", self.sinkage, "m"),
                ("deformation", self.deformation, "m"), ("torque", self.torque, "N·m")]

    def __str__(self) -> str:
        return self.table()


def limit_words(problem: Optional[Problem], name: str) -> str:
    """A limit in words, "sinkage <= 0.045 m", "gradeability >= 20 deg", "slip_limit[wall] <= 0.5"."""
    if problem is None or problem.limit_value(name) is None:
        return name
    kind = limit_kind(name)
    if name.startswith("chance["):
        return chance_words(kind, *problem.chance[kind])
    unit, factor = display_unit(kind)
    if kind == "slip_limit":
        return f"operating slip in {name[len(kind) + 1:-1]} <= {problem.limit_value(name):g}"
    sign = ">=" if name in LOWER_LIMITS else "<="
    return f"{name} {sign} {problem.limit_value(name) * factor:g} {unit}"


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


def limit_multipliers(row_multipliers, rows, problem: Problem, scale: float, slopes) -> dict[str, float]:
    """d objective*/d L_k = -sense S sum_{rows j of k} mu_j dg_j/dL_k (SI units) for every set limit."""
    mu = np.asarray(row_multipliers, float)
    slopes = np.asarray(slopes, float)
    rows = np.asarray(rows)
    out = {}
    for k, name in enumerate(problem.limit_names):
        if problem.limit_value(name) is not None:
            out[name] = float(-problem.sense * scale * np.sum(mu[rows == k] * slopes[rows == k]))
    return out


def display_objective(problem: Problem, value: float) -> tuple[float, str]:
    """The objective in its display unit (Wh/km, deg; SI otherwise) and that unit."""
    unit, factor = display_unit(problem.objective)
    return value * factor, unit


def limit_quantity(problem: Problem, name: str, limit: float, excess: float) -> float:
    """The limited quantity from its row's excess g: L (1 + g) for the ratio rows g = c/L - 1; the limit
    itself for the smooth rows (gradeability, slip limits: g is not a ratio of the quantity there).
    Chance rows: the smoothed quantile, L (1 + g) (upper), L - g W for drawbar pull (W the nominal load),
    L (1 - g) for gradeability."""
    if name == chance_name("drawbar_pull_min"):
        return limit - excess * problem.load
    if name == chance_name("gradeability"):
        return limit * (1.0 - excess)
    if name in LOWER_LIMITS or name.startswith("slip_limit["):
        return limit
    return limit * (1.0 + excess)


def mission_fields(problem: Problem, x, q: dict) -> dict:
    """The DesignResult fields of a mission design (display units for energy and gradeability)."""
    mission = problem.mission
    conditions = []
    from .. import status as st
    for k, condition in enumerate(mission.conditions):
        flags = int(q["condition_status"][k])
        conditions.append(dict(
            name=condition.name, slope_deg=math.degrees(condition.slope), tow=condition.tow,
            share=mission.shares[k], load=float(q["condition_load"][k]),
            required_pull=float(q["required_pull"][k]), operating_slip=float(q["operating_slip"][k]),
            slip_limit=condition.slip_limit, sinkage=float(q["condition_sinkage"][k]),
            torque=float(q["condition_torque"][k]), deformation=float(q["condition_deformation"][k]),
            drawbar_pull=float(q["condition_drawbar_pull"][k]), energy=wh_per_km(q["condition_energy"][k]),
            flags=flags, flag_words=st.describe(flags)))
    value, unit = display_objective(problem, float(q["objective"]))
    return dict(
        diameter=float(x[0]), width=float(x[1]), lam=float(x[2]), objective=value,
        drawbar_pull=float(np.max(q["condition_drawbar_pull"])), wheel_mass=float(q["wheel_mass"]),
        sinkage=float(np.max(q["condition_sinkage"])), deformation=float(np.max(q["condition_deformation"])),
        torque=float(np.max(q["condition_torque"])), objective_name=problem.objective, objective_unit=unit,
        total_wheel_mass=float(q["total_wheel_mass"]), mission_energy=wh_per_km(q["mission_energy"]),
        gradeability=math.degrees(float(q["gradeability"])), conditions=conditions, problem=problem)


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
    """The multipliers in words, e.g. "one more kg of wheel mass is worth 41.2 N of drawbar pull"
    (maximised objectives) or "one more kg of wheel mass changes mission_energy by -12 Wh/km"."""
    words = _OBJECTIVE_WORDS[problem.objective]
    if problem.uncertainty is not None:
        words = f"{words.split(' of ')[0]} of {problem.statistic_label}".lstrip()
    factor, _ = display_objective(problem, 1.0)
    sentences = []
    for name in active:
        kind = limit_kind(name)
        step, phrase = _LIMIT_STEPS[kind]
        if kind == "slip_limit":
            phrase += f" in {name[len(kind) + 1:-1]}"
        if name.startswith("chance["):
            phrase += f" in {chance_words(kind, *problem.chance[kind])}"
        worth = multipliers[name] * step * factor
        if problem.sense > 0:
            extra = f" ({worth * problem.load:.4g} N of drawbar pull)" if problem.objective == "drawbar_pull_coefficient" else ""
            sentences.append(f"{phrase} is worth {worth:.4g} {words}{extra}")
        else:
            sentences.append(f"{phrase} changes {problem.objective} by {worth:+.4g} {words.split(' of ')[0]}")
    for key, value in bounds.items():
        name, side = key.rsplit("_", 1)
        step, phrase = _VARIABLE_STEPS[name]
        direction = "raising the upper" if side == "upper" else "lowering the lower"
        verb = "is worth" if problem.sense > 0 else "would save"
        sentences.append(f"{direction} bound of {name} by {phrase} {verb} {value * step * factor:.4g} {words}")
    return sentences


def robust_fields(problem: Problem, q: dict) -> dict:
    """`DesignResult.robust` of one design from its quantities: the statistics on the n design samples
    (smoothed, as the optimiser sees them) and each set chance limit's smoothed quantile and exact
    exceedance fraction there (invalid samples counted)."""
    if problem.uncertainty is None:
        return {}
    chance = {}
    for k, kind in enumerate(problem.chance_kinds):
        if kind in problem.chance:
            value, probability = problem.chance[kind]
            chance[chance_name(kind)] = dict(limit=value, probability=probability, unit=LIMIT_UNITS[kind],
                                             design_probability=problem.uncertainty.design_probability(probability),
                                             smoothed_quantile=float(q["chance_quantile"][k]),
                                             exceedance_fraction=float(q["chance_probability"][k]))
    return dict(statistic=problem.statistic, level=problem.level, label=problem.statistic_label,
                design_samples=dict(samples=problem.uncertainty.samples, seed=problem.uncertainty.seed,
                                    mean=float(q["sample_objective_mean"]),
                                    quantile=float(q["sample_objective_quantile"]),
                                    cvar=float(q["sample_objective_cvar"]),
                                    invalid_fraction=float(q["sample_invalid_fraction"]), chance=chance))


def _aligned(values, digits: int) -> list[str]:
    """Numbers printed with one count of decimals: `digits` significant digits at the largest
    magnitude among them, so that a table column's decimal points line up and an interval's
    bounds read like its estimate (None: an empty string)."""
    finite = [abs(v) for v in values if v is not None and math.isfinite(v) and v != 0]
    decimals = max(0, digits - 1 - math.floor(math.log10(max(finite)))) if finite else digits - 1
    return ["" if v is None else f"{v:.{decimals}f}" for v in values]


def _cell(interval: Optional[dict], digits: int = 5, factor: float = 1.0) -> str:
    """"estimate [lower, upper]" of an interval (SI), times `factor` (to display units), the three
    with one count of decimals (was "1417.7 [1416.3, 1419]")."""
    if interval is None:
        return ""
    e, lo, hi = _aligned([interval[k] * factor for k in ("estimate", "lower", "upper")], digits)
    return f"{e} [{lo}, {hi}]"


def _probability_cell(check: Optional[dict]) -> str:
    if check is None:
        return ""
    v = check["violation_probability"]
    text = f"{v['estimate']:.4f} [{v['lower']:.4f}, {v['upper']:.4f}]"
    return text + (f" {check['verdict']}" if check.get("verdict") else "")


def _tail_label(problem: Problem, name: str, tail: str) -> str:
    """The statistic of a quantity in its bad tail: "q0.9(sinkage)" (upper tail, level 0.1),
    "CVaR0.1(sinkage, upper tail)"; the quantile when the objective's statistic is the mean."""
    if problem.statistic == "cvar":
        return f"CVaR{problem.level:g}({name}, {tail} tail)"
    probability = problem.level if tail == "lower" else 1.0 - problem.level
    return f"q{probability:g}({name})"


def robust_rows(robust: dict, problem: Problem) -> list[tuple[str, str, str, str]]:
    """(quantity, unit, robust design, nominal design) rows of the verification comparison."""
    designs = [robust["robust"], robust["nominal"]]
    unit, factor = display_unit(problem.objective)
    rows = [(problem.statistic_label, unit) + tuple(_cell(d["objective"]["statistic"], factor=factor) for d in designs)]
    if problem.statistic != "mean":
        rows.append((f"E({problem.objective})", unit)
                    + tuple(_cell(d["objective"]["mean"], factor=factor) for d in designs))
    for name, info in designs[0]["quantities"].items():
        if name == problem.objective:
            continue
        unit, factor = display_unit(name)
        rows.append((f"E({name})", unit) + tuple(_cell(d["quantities"][name]["mean"], factor=factor) for d in designs))
        rows.append((_tail_label(problem, name, info["tail"]), unit)
                    + tuple(_cell(d["quantities"][name]["statistic"], factor=factor) for d in designs))
    for name, check in designs[0]["limits"].items():
        kind = limit_kind(name)
        if kind == "slip_limit":
            words = f"P(operating_slip[{name[len('slip_limit['):-1]}] > {check['limit']:g})"
        else:
            words = (chance_words(kind, check["limit"], check["probability"]) if check["probability"] is not None
                     else exceedance_words(kind, check["limit"]))
        rows.append((words, "-") + tuple(_probability_cell(d["limits"].get(name)) for d in designs))
    rows.append(("invalid samples", "-") + tuple(f"{d['invalid']} of {d['samples']}" for d in designs))
    return rows


def robust_lines(robust: dict, problem: Optional[Problem]) -> list[str]:
    """Lines of the robust section of `DesignResult.table`: design-sample statistics, then the
    fresh-sample verification of the robust and the nominal optimum (95 % intervals)."""
    if problem is None:
        return []
    u = problem.uncertainty
    d = robust["design_samples"]
    unit, factor = display_unit(problem.objective)
    lines = [f"soil uncertainty: {d['samples']} design samples (seed {d['seed']}): {robust['label']} = "
             f"{d[robust['statistic']] * factor:.6g} {unit} (smoothed), mean {d['mean'] * factor:.6g} {unit}; "
             f"invalid samples {100 * d['invalid_fraction']:.2f} %"]
    for name, c in d["chance"].items():
        backed_off = (f" (enforced at {c['design_probability']:.4g}, confidence {u.confidence:g})"
                      if u.confidence is not None else "")
        unit, factor = display_unit(limit_kind(name))
        lines.append(f"  {chance_words(limit_kind(name), c['limit'], c['probability'])}{backed_off}: smoothed "
                     f"quantile {c['smoothed_quantile'] * factor:.5g} {unit}, exceedance on the design samples "
                     f"{c['exceedance_fraction']:.4f}")
    if "robust" not in robust:
        if robust.get("verification"):
            lines.append(f"verification: {robust['verification']}")
        return lines
    nominal = robust["nominal_design"]
    lines.append(f"verified on {robust['verification_samples']} fresh samples (seed {robust['verification_seed']}), "
                 f"95 % intervals; nominal design: the optimum of the same problem without [uncertainty] "
                 f"(chance limits at the nominal soil), D = {nominal['design'][0]:.4g} m, B = "
                 f"{nominal['design'][1]:.4g} m, lam = {nominal['design'][2]:.4g} ({nominal['status']})")
    rows = [("quantity", "unit", "robust design", "nominal design")] + robust_rows(robust, problem)
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    for row in rows:
        lines.append("  " + "  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
    lines.append(f"  (distribution {u.distribution}; verification {robust['verification_seconds']:.2f} s, nominal "
                 f"optimum {nominal['wall_time']:.2f} s)")
    return lines
