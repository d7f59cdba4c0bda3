"""Wheel design problems: variables with bounds, objective, limits, load case; TOML loader.

A `Problem` says: on this soil, under this per-wheel load, choose diameter D (m), width
B (m) and equivalent-width coefficient lam (-) inside their bounds (any of them may be
fixed) to maximise an objective at one design slip or averaged over several slips, while
wheel mass (kg), dynamic sinkage (m), deformation (m) and driving torque (N m) stay at
or below their limits.

Objectives (per wheel, at slip i; averaged over the slips when several are given):
    drawbar_pull               DP (N)
    drawbar_pull_coefficient   DP / W (-)
    tractive_efficiency        DP (1 - i) r / T (-),  r = D/2, T the driving torque

Robust problems (`Problem.uncertainty`, an [uncertainty] section; `design.uncertainty`): the
objective becomes a statistic over soil samples (`statistic` = "mean", "quantile" or "cvar"
at tail probability `level`, the lower tail of the maximised objective) and `chance` holds
chance limits {name: (value, probability)}: P(sinkage > value) <= probability (likewise
torque and deformation) and P(drawbar pull < value) <= probability (`drawbar_pull_min`).
A robust mission (with [vehicle]) takes the statistic of mission energy, total wheel mass or
gradeability (the upper tail of a minimised objective) and chance limits on sinkage, torque,
deformation (each the largest over the conditions), mission_energy (P(E > value)) and
gradeability (P(alpha_max < value)); `MISSION_CHANCE_LIMITS`. Plain `limits` keep their
meaning, a limit at the nominal soil. See docs/robust.md.

`load_problem(path)` reads the TOML schema of issue 3; every error is a `ProblemError`
(a `ValueError`) that names the file, the section and the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any, Mapping, Optional, Union

from ..model import BULLDOZING, CONTACTS, MODEL_RANGES, SINKAGES, TREADS, Model
from ..params import JLU_M1, REFERENCE_WHEEL, SOIL_RANGES, WHEEL_RANGES, Soil, Wheel
from .mass import DEFAULT_MASS_MODEL, MassFunction, MassModel
from .mission import MISSION_LIMITS, MISSION_OBJECTIVES, OBJECTIVE_SENSE, Mission
from .schema import ProblemError, _range_number, _Reader
from .uncertainty import Uncertainty, read_uncertainty

__all__ = [
    "OBJECTIVES",
    "OBJECTIVE_UNITS",
    "LIMITS",
    "LIMIT_UNITS",
    "VARIABLES",
    "VARIABLE_UNITS",
    "SOIL_PRESETS",
    "STATISTICS",
    "CHANCE_LIMITS",
    "MISSION_CHANCE_LIMITS",
    "chance_kinds",
    "chance_name",
    "display_unit",
    "limit_kind",
    "is_lower_limit",
    "Problem",
    "ProblemError",
    "load_problem",
    "problem_from_dict",
]

OBJECTIVES = ("drawbar_pull", "drawbar_pull_coefficient", "tractive_efficiency")
OBJECTIVE_UNITS = {"drawbar_pull": "N", "drawbar_pull_coefficient": "-", "tractive_efficiency": "-",
                   "mission_energy": "J/m", "total_wheel_mass": "kg", "gradeability": "rad"}
LIMITS = ("wheel_mass", "sinkage", "deformation", "torque")
LIMIT_UNITS = {"wheel_mass": "kg", "sinkage": "m", "deformation": "m", "torque": "N·m",
               "gradeability": "rad", "mission_energy": "J/m", "slip_limit": "-", "drawbar_pull_min": "N"}
#: Units of objectives and limits in TOML files and printed tables, and the factor from SI.
DISPLAY_UNITS = {"gradeability": ("deg", 180.0 / math.pi), "mission_energy": ("Wh/km", 1.0 / 3.6)}
#: Lower limits (value >= limit); every other limit is an upper limit.
LOWER_LIMITS = ("gradeability",)
#: Statistics of the objective over the soil samples of a robust problem.
STATISTICS = ("mean", "quantile", "cvar")
#: Quantities of a single-point problem that take a chance limit P(X > value) <= probability
#: (drawbar_pull_min: P(DP < value)).
CHANCE_LIMITS = ("sinkage", "torque", "deformation", "drawbar_pull_min")
#: Quantities of a mission problem that take a chance limit: sinkage, torque and deformation (the
#: largest over the conditions), mission_energy (P(E > value)) and gradeability (P(alpha_max < value)).
MISSION_CHANCE_LIMITS = ("sinkage", "torque", "deformation", "gradeability", "mission_energy")
#: Chance limits on the lower tail (P(X < value) <= probability).
CHANCE_LOWER = ("drawbar_pull_min", "gradeability")
#: Largest value of a limit in TOML units: the gradeability search covers slopes up to 45 deg.
_LIMIT_HIGH = {"gradeability": 45.0}
VARIABLES = ("diameter", "width", "lam")
VARIABLE_UNITS = {"diameter": "m", "width": "m", "lam": "-"}
SOIL_PRESETS = {"JLU-M-1": JLU_M1}

_SOIL_KEYS = ("n", "kc", "kphi", "c", "phi_deg", "K", "density")
_WHEEL_KEYS = ("k1", "k2", "lug_height", "rebound", "rigid")
_MASS_KEYS = ("hub", "carcass_areal_density", "rim_linear_density")
_MODEL_CHOICES = {"contact": CONTACTS, "sinkage": SINKAGES, "bulldozing": BULLDOZING, "tread": TREADS}
_MODEL_KEYS = tuple(_MODEL_CHOICES) + tuple(MODEL_RANGES)
_SECTIONS = ("soil", "wheel", "load", "objective", "variables", "limits", "mass_model", "model", "vehicle",
             "conditions", "pareto", "uncertainty")


def display_unit(name: str) -> tuple[str, float]:
    """(unit, factor from SI) of an objective or limit kind in TOML files and printed tables:
    `DISPLAY_UNITS` (deg, Wh/km), else its SI unit (`LIMIT_UNITS`, `OBJECTIVE_UNITS`) and 1."""
    if name in DISPLAY_UNITS:
        return DISPLAY_UNITS[name]
    return (LIMIT_UNITS if name in LIMIT_UNITS else OBJECTIVE_UNITS)[name], 1.0


def chance_kinds(mission: bool) -> tuple[str, ...]:
    """The quantities that take a chance limit: `MISSION_CHANCE_LIMITS` in a mission, else `CHANCE_LIMITS`."""
    return MISSION_CHANCE_LIMITS if mission else CHANCE_LIMITS


def chance_name(kind: str) -> str:
    """The limit name of a chance limit, e.g. "chance[sinkage]" (an entry of `Problem.limit_names`)."""
    return f"chance[{kind}]"


def limit_kind(name: str) -> str:
    """The quantity a named limit acts on: "slip_limit[wall]" -> "slip_limit", "chance[sinkage]" -> "sinkage"."""
    if name.startswith("chance["):
        return name[len("chance["):-1]
    return name.split("[")[0]


def is_lower_limit(name: str) -> bool:
    """True for a lower limit (value >= limit): gradeability and the drawbar-pull chance limit."""
    return name in LOWER_LIMITS or limit_kind(name) in CHANCE_LOWER


@dataclasses.dataclass(frozen=True)
class Problem:
    """A wheel sizing problem (SI units).

    Attributes:
        soil: the soil, with the gravity of its environment (`fw.Soil`).
        wheel: fixed wheel properties (k1, k2, lug_height, rebound); its diameter,
            width and lam are placeholders, replaced by the design variables.
        load: vertical load per wheel W (N).
        bounds: {"diameter": (lo, hi) m, "width": (lo, hi) m, "lam": (lo, hi) -}; lo == hi fixes it.
        objective: one of `OBJECTIVES` (maximised).
        slips: design slip(s) i (-); the objective is averaged over them and the sinkage
            and torque limits hold at each of them.
        model: the `fw.Model` (contact family, sinkage, bulldozing, tread, a0, a1, lug_effect).
        limits: {name: upper limit} for any subset of `LIMITS` (units in `LIMIT_UNITS`).
        mass_model: a `MassModel` or any traceable function (diameter, width, lam) -> kg.
        name: short label used in reports.
        source: the file the problem came from (for messages), if any.
        load_note: how the load was obtained, e.g. "10000 kg x 1.62 m/s^2 / 6 wheels".
        mission: a `Mission` (vehicle and conditions; `design.mission`) or None. With a mission
            the loads come from the vehicle (`load` is then its level-ground load m g / N, for
            reference), `objective` is one of `MISSION_OBJECTIVES`, `slips` is unused, and
            the limits may include gradeability (rad, a lower limit) and mission_energy (J/m).
        pareto: for a mission, the two objectives of a Pareto front (`design.pareto`) and its
            number of points, or None.
        uncertainty: an `Uncertainty` (soil and load samples; `design.uncertainty`) or None. With it
            the objective is `statistic` over the samples and `chance` may hold chance limits. In a
            mission a load cov scales the vehicle's mass (W_i / W = m_i / m: payload uncertainty).
        statistic: "mean", "quantile" or "cvar" of the objective over the samples (`STATISTICS`).
        level: tail probability beta in (0, 1) of "quantile" and "cvar": the lower tail of the
            maximised objective (q_beta, the value exceeded with probability 1 - beta).
        chance: {name: (value, probability)} for names in `chance_kinds` (`CHANCE_LIMITS`, or
            `MISSION_CHANCE_LIMITS` for a mission): P(X > value) <= probability (value SI, > 0); for
            drawbar_pull_min P(DP < value) <= probability (value N, any sign), for gradeability
            P(alpha_max < value) <= probability (value rad in (0, 45 deg]); probability in (0, 1).
            Their limit names are `chance_name(name)`.
    """

    soil: Soil
    load: float
    bounds: Mapping[str, tuple[float, float]]
    objective: str = "drawbar_pull"
    slips: tuple[float, ...] = (0.2,)
    model: Model = Model()
    limits: Mapping[str, float] = dataclasses.field(default_factory=dict)
    wheel: Wheel = REFERENCE_WHEEL
    mass_model: Union[MassModel, MassFunction] = DEFAULT_MASS_MODEL
    name: str = "problem"
    source: str | None = None
    load_note: str = ""
    mission: Optional[Mission] = None
    pareto: Optional[tuple[tuple[str, str], int]] = None
    uncertainty: Optional[Uncertainty] = None
    statistic: str = "mean"
    level: float = 0.1
    chance: Mapping[str, tuple[float, float]] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        where = self.source or "Problem"
        allowed = MISSION_OBJECTIVES if self.mission is not None else OBJECTIVES
        if self.objective not in allowed:
            kind = "a mission problem" if self.mission is not None else "a single-point problem (no [vehicle])"
            raise ProblemError(f"{where}: objective = {self.objective!r} is not one of {', '.join(allowed)} "
                               f"for {kind}")
        if self.mission is not None and not isinstance(self.mission, Mission):
            raise ProblemError(f"{where}: mission must be a flexwheel_jax.design.Mission")
        if not isinstance(self.model, Model):
            raise ProblemError(f"{where}: model must be a flexwheel_jax.Model, not {type(self.model).__name__}")
        if not (isinstance(self.load, (int, float)) and math.isfinite(self.load) and self.load > 0):
            raise ProblemError(f"{where}: load = {self.load!r} must be a positive number of N")
        slips = tuple(float(s) for s in self.slips)
        if not slips or not all(0.0 <= s < 1.0 for s in slips):
            raise ProblemError(f"{where}: slips = {list(self.slips)} must be a non-empty list of slips in [0, 1)")
        object.__setattr__(self, "slips", slips)
        bounds = {}
        for name in VARIABLES:
            if name not in self.bounds:
                raise ProblemError(f"{where}: bounds has no {name!r}; give (lower, upper) or (value, value)")
            lo, hi = (float(v) for v in self.bounds[name])
            _check_variable(where, name, lo, hi)
            bounds[name] = (lo, hi)
        extra = set(self.bounds) - set(VARIABLES)
        if extra:
            raise ProblemError(f"{where}: unknown design variable(s) {sorted(extra)}; allowed: {', '.join(VARIABLES)}")
        object.__setattr__(self, "bounds", bounds)
        limits = {}
        names = self.limit_kinds
        for name, value in self.limits.items():
            if name not in names:
                raise ProblemError(f"{where}: unknown limit {name!r}; allowed: {', '.join(names)}")
            value = float(value)
            if not (math.isfinite(value) and value > 0):
                raise ProblemError(f"{where}: limit {name} = {value:g} must be a positive number ({LIMIT_UNITS[name]})")
            limits[name] = value
        object.__setattr__(self, "limits", {k: limits[k] for k in names if k in limits})
        if self.pareto is not None:
            _check_pareto(where, self)
        if not callable(self.mass_model):
            raise ProblemError(f"{where}: mass_model must be a MassModel or a function (diameter, width, lam) -> kg")
        _check_robust(where, self)

    @property
    def sense(self) -> float:
        """+1 when the objective is maximised, -1 when it is minimised."""
        return OBJECTIVE_SENSE[self.objective]

    @property
    def limit_kinds(self) -> tuple[str, ...]:
        """The limits this kind of problem accepts in `limits`."""
        return LIMITS + (MISSION_LIMITS if self.mission is not None else ())

    @property
    def chance_kinds(self) -> tuple[str, ...]:
        """The quantities this kind of problem accepts in `chance` (`chance_kinds`)."""
        return chance_kinds(self.mission is not None)

    @property
    def limit_names(self) -> tuple[str, ...]:
        """Every named limit, in the order of the optimiser's limit vector: `limit_kinds`, then
        (for a mission) `slip_limit[<condition>]` for each condition (always enforced), then (with
        uncertainty) `chance[<quantity>]` for each of `chance_kinds`."""
        names = self.limit_kinds + (self.mission.limit_names if self.mission is not None else ())
        return names + (tuple(chance_name(k) for k in self.chance_kinds) if self.uncertainty is not None else ())

    def limit_value(self, name: str) -> float:
        """The value of a named limit (SI), or None when the problem does not set it."""
        if name.startswith("slip_limit["):
            return self.mission.conditions[self.mission.limit_names.index(name)].slip_limit
        if name.startswith("chance["):
            return self.chance[limit_kind(name)][0] if limit_kind(name) in self.chance else None
        return self.limits.get(name)

    def chance_probability(self, name: str) -> Optional[float]:
        """The probability of a chance limit (by kind, "sinkage", or limit name), or None."""
        entry = self.chance.get(limit_kind(name))
        return None if entry is None else entry[1]

    @property
    def statistic_label(self) -> str:
        """The objective as a statistic, e.g. "q0.1(drawbar_pull)", "CVaR0.1(drawbar_pull)",
        "E(drawbar_pull)"; the objective's name for a problem without uncertainty."""
        if self.uncertainty is None:
            return self.objective
        probability = self.level if self.sense > 0 else 1.0 - self.level    # the bad tail's quantile
        prefix = {"mean": "E", "quantile": f"q{probability:g}", "cvar": f"CVaR{self.level:g}"}[self.statistic]
        return f"{prefix}({self.objective})"

    @property
    def free(self) -> tuple[str, ...]:
        """Names of the design variables that are not fixed."""
        return tuple(n for n in VARIABLES if self.bounds[n][0] < self.bounds[n][1])

    @property
    def lower(self) -> tuple[float, float, float]:
        """Lower bounds (D m, B m, lam -)."""
        return tuple(self.bounds[n][0] for n in VARIABLES)

    @property
    def upper(self) -> tuple[float, float, float]:
        """Upper bounds (D m, B m, lam -)."""
        return tuple(self.bounds[n][1] for n in VARIABLES)

    def replace(self, **changes) -> "Problem":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def describe(self) -> str:
        """One line per element of the problem, in words."""
        slips = ", ".join(f"{s:g}" for s in self.slips)
        lines = [f"problem  {self.name}" + (f"  ({self.source})" if self.source else ""),
                 f"load     W = {self.load:.6g} N per wheel" + (f"  ({self.load_note})" if self.load_note else ""),
                 f"soil     gravity {float(self.soil.gravity):g} m/s^2; model {self.model.label}"]
        if self.mission is None:
            lines.append(f"maximize {self.statistic_label} at slip{'s' if len(self.slips) > 1 else ''} {slips}"
                         + ("  (averaged)" if len(self.slips) > 1 else ""))
        else:
            lines += _describe_mission(self)
        for name in VARIABLES:
            lo, hi = self.bounds[name]
            unit = VARIABLE_UNITS[name]
            lines.append(f"variable {name:9s} " + (f"fixed at {lo:g} {unit}" if lo == hi else f"in [{lo:g}, {hi:g}] {unit}"))
        for name, value in self.limits.items():
            unit, factor = display_unit(name)
            sign = ">=" if name in LOWER_LIMITS else "<="
            where = "  (at the nominal soil)" if self.uncertainty is not None and name != "wheel_mass" else ""
            lines.append(f"limit    {name:11s} {sign} {value * factor:.6g} {unit}{where}")
        if self.uncertainty is not None:
            lines += _describe_robust(self)
        if not self.limits and not self.chance:
            lines.append("limits   none")
        return "\n".join(lines)


def exceedance_words(kind: str, value: float) -> str:
    """The event of violating a chance limit of one kind (value SI; shown in `DISPLAY_UNITS`):
    "P(sinkage > 0.045 m)", "P(drawbar_pull < 0 N)", "P(gradeability < 25 deg)"."""
    quantity = "drawbar_pull" if kind == "drawbar_pull_min" else kind
    sign = "<" if kind in CHANCE_LOWER else ">"
    unit, factor = display_unit(kind)
    return f"P({quantity} {sign} {value * factor:.6g} {unit})"


def chance_words(kind: str, value: float, probability: float) -> str:
    """A chance limit in words: "P(sinkage > 0.045 m) <= 0.05", "P(drawbar_pull < 0 N) <= 0.05"."""
    return f"{exceedance_words(kind, value)} <= {probability:g}"


def _describe_robust(problem: "Problem") -> list[str]:
    u = problem.uncertainty
    covs = ", ".join(f"{k} {v:g}" for k, v in u.cov.items()) or "none"
    lines = [f"soil     uncertain ({u.distribution}; cov {covs}"
             + (", correlations " + ", ".join(f"{a},{b} {r:g}" for (a, b), r in u.correlation.items())
                if u.correlation else "") + ")",
             f"samples  {u.samples} for the design (seed {u.seed}), {u.verification_samples} fresh ones to verify it",
             f"statistic {problem.statistic_label}"
             + ("" if problem.statistic == "mean"
                else f" ({'lower' if problem.sense > 0 else 'upper'} tail, level {problem.level:g})")]
    for kind, (value, probability) in problem.chance.items():
        lines.append(f"chance   {chance_words(kind, value, probability)}")
    return lines


def _check_robust(where: str, problem: "Problem") -> None:
    """Validate (and normalise) uncertainty, statistic, level and chance limits."""
    if problem.statistic not in STATISTICS:
        raise ProblemError(f"{where}: statistic = {problem.statistic!r} is not one of {', '.join(STATISTICS)}")
    level = problem.level
    if isinstance(level, bool) or not isinstance(level, (int, float)) or not 0.0 < float(level) < 1.0:
        raise ProblemError(f"{where}: level = {level!r} must be a tail probability in (0, 1)")
    object.__setattr__(problem, "level", float(level))
    if problem.uncertainty is None:
        if problem.statistic != "mean":
            raise ProblemError(f"{where}: statistic = {problem.statistic!r} needs soil uncertainty "
                               "(an [uncertainty] section, Problem.uncertainty)")
        if problem.chance:
            raise ProblemError(f"{where}: chance limits {sorted(problem.chance)} need soil uncertainty "
                               "(an [uncertainty] section, Problem.uncertainty)")
        return
    if not isinstance(problem.uncertainty, Uncertainty):
        raise ProblemError(f"{where}: uncertainty must be a flexwheel_jax.design.uncertainty.Uncertainty")
    if problem.pareto is not None:
        raise ProblemError(f"{where}: [pareto] with [uncertainty]: robust Pareto fronts are not supported; "
                           "drop [pareto] (or trace the nominal front without [uncertainty])")
    kinds = problem.chance_kinds
    chance = {}
    for name, entry in problem.chance.items():
        if name not in kinds:
            kind = "a mission" if problem.mission is not None else "a single-point problem"
            raise ProblemError(f"{where}: unknown chance limit {name!r} for {kind}; allowed: {', '.join(kinds)}")
        value, probability = (float(v) for v in entry)
        if not math.isfinite(value) or (name != "drawbar_pull_min" and value <= 0):
            raise ProblemError(f"{where}: chance limit {name} value = {value:g} must be a "
                               f"{'finite' if name == 'drawbar_pull_min' else 'positive'} number ({LIMIT_UNITS[name]})")
        if name in _LIMIT_HIGH and value > _LIMIT_HIGH[name] / display_unit(name)[1]:
            raise ProblemError(f"{where}: chance limit {name} value = {value:g} rad is above {_LIMIT_HIGH[name]:g} "
                               "deg, the steepest slope the gradeability search covers")
        if not 0.0 < probability < 1.0:
            raise ProblemError(f"{where}: chance limit {name} probability = {probability:g} is outside (0, 1)")
        u = problem.uncertainty
        if u.confidence is not None and u.design_probability(probability) <= 0:
            raise ProblemError(f"{where}: chance limit {name} probability = {probability:g} with confidence "
                               f"{u.confidence:g} on {u.samples} samples leaves nothing to enforce (p - z sqrt(p (1 - p)"
                               " / n) <= 0): raise [uncertainty] samples or lower confidence")
        chance[name] = (value, probability)
    object.__setattr__(problem, "chance", {k: chance[k] for k in kinds if k in chance})


def _describe_mission(problem: "Problem") -> list[str]:
    mission = problem.mission
    vehicle = mission.vehicle
    verb = "maximize" if problem.sense > 0 else "minimize"
    unit, factor = display_unit(problem.objective)
    lines = [f"vehicle  {float(vehicle.mass):g} kg on {vehicle.wheel_count} wheels, drive efficiency "
             f"{float(vehicle.drive_efficiency):g}, gradeability at slip {mission.gradeability_slip:g}",
             f"{verb} {problem.objective} ({unit})"]
    for condition, share in zip(mission.conditions, mission.shares):
        lines.append(f"condition {condition.name}: slope {math.degrees(condition.slope):g} deg, tow "
                     f"{condition.tow:g} N, share {share:.3g}, operating slip <= {condition.slip_limit:g}")
    if problem.pareto is not None:
        (first, second), points = problem.pareto
        lines.append(f"pareto   {first} against {second}, {points} points")
    return lines


def _check_pareto(where: str, problem: "Problem") -> None:
    if problem.mission is None:
        raise ProblemError(f"{where}: [pareto] needs a mission problem ([vehicle] and [[conditions]])")
    (first, second), points = problem.pareto
    for name in (first, second):
        if name not in MISSION_OBJECTIVES:
            raise ProblemError(f"{where}: [pareto] objectives: {name!r} is not one of {', '.join(MISSION_OBJECTIVES)}")
    if first == second:
        raise ProblemError(f"{where}: [pareto] objectives: give two different objectives, got {first!r} twice")
    if not (isinstance(points, int) and 3 <= points <= 256):
        raise ProblemError(f"{where}: [pareto] points = {points!r} must be an integer in [3, 256]")


def _check_variable(where: str, name: str, lo: float, hi: float) -> None:
    unit = VARIABLE_UNITS[name]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ProblemError(f"{where}: [variables] {name} bounds must be finite numbers ({unit})")
    if lo > hi:
        raise ProblemError(f"{where}: [variables] {name} = [{lo:g}, {hi:g}]: the lower bound exceeds the upper")
    if lo <= 0:
        raise ProblemError(f"{where}: [variables] {name} lower bound {lo:g} must be > 0 ({unit})")
    if name == "lam" and hi > 1.0:
        raise ProblemError(f"{where}: [variables] lam upper bound {hi:g} must be <= 1 (lam is in (0, 1])")


# ----------------------------------------------------------------------------- TOML

def load_problem(path: Union[str, Path]) -> Problem:
    """Read a design problem from a TOML file (schema: module docstring and README).

    Raises:
        ProblemError: the file is missing, is not TOML, or a key is unknown, missing,
            of the wrong type or out of range; the message names the file and the key.
    """
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            data = tomllib.load(handle)
    except FileNotFoundError:
        raise ProblemError(f"{path}: no such problem file") from None
    except tomllib.TOMLDecodeError as err:
        raise ProblemError(f"{path}: not valid TOML: {err}") from None
    return problem_from_dict(data, source=str(path), name=path.stem)


def problem_from_dict(data: Mapping[str, Any], source: str = "<problem>", name: str = "problem") -> Problem:
    """Build a `Problem` from the parsed TOML mapping (see `load_problem`)."""
    reader = _Reader(source)
    top = dict(data)
    uncertainty = read_uncertainty(top["uncertainty"], source) if "uncertainty" in data else None
    name = top.pop("name", name)
    top.pop("description", None)
    reader.unknown("", top, _SECTIONS, what="section")
    for section in _SECTIONS:
        if section != "conditions" and section in top and not isinstance(top[section], Mapping):
            raise ProblemError(f"{source}: [{section}] must be a table (a [{section}] section)")

    soil = _read_soil(reader, dict(top.get("soil", {})))
    wheel_table = dict(top.get("wheel", {}))
    objective_table = dict(top.get("objective", {}))
    model = _read_model(reader, dict(top.get("model", {})), wheel_table, objective_table)
    wheel = _read_wheel(reader, wheel_table, model)
    mission = None
    if "vehicle" in top:
        if "load" in top:
            raise ProblemError(f"{source}: give either [load] (a single-point problem) or [vehicle] and "
                               "[[conditions]] (a mission), not both")
        mission = read_mission(reader, top)
        load = mission.level_load(float(soil.gravity))
        load_note = f"level ground: {float(mission.vehicle.mass):g} kg x {float(soil.gravity):g} m/s^2 / " \
                    f"{mission.vehicle.wheel_count} wheels; each condition sets its own"
        statistic = _read_statistic(reader, objective_table, uncertainty is not None)
        objective, slips = _read_mission_objective(reader, objective_table), (0.2,)
    else:
        for section in ("conditions", "pareto"):
            if section in top:
                raise ProblemError(f"{source}: [{section}] needs a mission: add a [vehicle] section")
        load, load_note = _read_load(reader, top, soil)
        statistic = _read_statistic(reader, objective_table, uncertainty is not None)
        objective, slips = _read_objective(reader, objective_table)
    bounds = _read_variables(reader, top)
    limits, chance = _read_limits(reader, dict(top.get("limits", {})), mission is not None, uncertainty is not None)
    mass = _read_mass(reader, dict(top.get("mass_model", {})))
    pareto = _read_pareto(reader, top["pareto"]) if "pareto" in top else None
    return Problem(soil=soil, wheel=wheel, load=load, bounds=bounds, objective=objective, slips=slips,
                   model=model, limits=limits, mass_model=mass, name=str(name), source=source,
                   load_note=load_note, mission=mission, pareto=pareto, uncertainty=uncertainty, chance=chance,
                   **statistic)


def _preset_key(name: str) -> str:
    return "".join(ch for ch in name.lower() if ch.isalnum())


def _read_soil(reader: _Reader, table: dict) -> Soil:
    if "phi" in table:
        reader.fail("soil", "phi", "give the friction angle in degrees as phi_deg")
    reader.unknown("soil", table, ("preset", "gravity") + _SOIL_KEYS)
    preset = table.pop("preset", None)
    presets = {_preset_key(k): v for k, v in SOIL_PRESETS.items()}
    if preset is not None:
        if not isinstance(preset, str) or _preset_key(preset) not in presets:
            reader.fail("soil", "preset", f"{preset!r} is not a known soil; known: {', '.join(SOIL_PRESETS)}")
        base = presets[_preset_key(preset)]
    else:
        missing = [k for k in _SOIL_KEYS if k not in table]
        if missing:
            reader.fail("soil", missing[0], "missing; give preset = \"JLU-M-1\" or all of "
                        + ", ".join(_SOIL_KEYS))
        base = JLU_M1
    values = {}
    for key, value in table.items():
        if key == "phi_deg":
            values["phi"] = math.radians(reader.number("soil", key, value, low=0.0, low_inclusive=False,
                                                       high=90.0, high_inclusive=False, unit="deg"))
        else:
            field = key
            values[field] = _range_number(reader, "soil", key, value, SOIL_RANGES[field])
    return base.replace(**values)


def _read_model(reader: _Reader, table: dict, wheel_table: dict, objective_table: dict) -> Model:
    """[model]: contact, sinkage, bulldozing, tread (strings), a0, a1, lug_effect (numbers).

    Shorthands kept from before [model] existed: [wheel] rigid = true is contact = "rigid",
    [objective] sinkage_model is sinkage; giving a shorthand and its [model] key is an error.
    """
    reader.unknown("model", table, _MODEL_KEYS)
    if "rigid" in wheel_table:
        rigid = wheel_table.pop("rigid")
        if not isinstance(rigid, bool):
            reader.fail("wheel", "rigid", f"expected true or false, got {rigid!r}")
        if "contact" in table:
            reader.fail("wheel", "rigid", "give either [wheel] rigid or [model] contact, not both")
        table["contact"] = "rigid" if rigid else "flexible"
    if "sinkage_model" in objective_table:
        if "sinkage" in table:
            reader.fail("objective", "sinkage_model", "give either [objective] sinkage_model or [model] sinkage, not both")
        table["sinkage"] = objective_table.pop("sinkage_model")
        if table["sinkage"] not in SINKAGES:
            reader.fail("objective", "sinkage_model", f"{table['sinkage']!r} is not one of {', '.join(SINKAGES)}")
    values = {}
    for key, allowed in _MODEL_CHOICES.items():
        if key in table:
            if table[key] not in allowed:
                reader.fail("model", key, f"{table[key]!r} is not one of {', '.join(allowed)}")
            values[key] = table[key]
    for key, rng in MODEL_RANGES.items():
        if key in table:
            values[key] = _range_number(reader, "model", key, table[key], rng)
    try:
        return Model(**values)
    except ValueError as error:
        raise ProblemError(f"{reader.source}: [model]: {error}") from None


def _read_wheel(reader: _Reader, table: dict, model: Model) -> Wheel:
    for key in ("diameter", "width", "lam"):
        if key in table:
            reader.fail("wheel", key, "is a design variable: set it in [variables] (a number fixes it)")
    reader.unknown("wheel", table, _WHEEL_KEYS)
    values = {key: _range_number(reader, "wheel", key, value, WHEEL_RANGES[key]) for key, value in table.items()}
    wheel = REFERENCE_WHEEL.replace(**values)
    if not model.rigid and float(wheel.k1) <= 0 and float(wheel.k2) <= 0:
        reader.fail("wheel", "k1", "k1 and k2 are both 0: a flexible wheel needs a stiffness > 0")
    return wheel


def _read_load(reader: _Reader, top: dict, soil: Soil) -> tuple[float, str]:
    if "load" not in top:
        raise ProblemError(f"{reader.source}: [load] is missing; give wheel_load (N), "
                           "or rover_mass (kg) and wheel_count")
    table = dict(top["load"])
    reader.unknown("load", table, ("wheel_load", "rover_mass", "wheel_count"))
    if "wheel_load" in table:
        for key in ("rover_mass", "wheel_count"):
            if key in table:
                reader.fail("load", key, "give either wheel_load or rover_mass and wheel_count, not both")
        load = reader.number("load", "wheel_load", table["wheel_load"], low=0.0, low_inclusive=False, unit="N")
        return load, ""
    for key in ("rover_mass", "wheel_count"):
        if key not in table:
            reader.fail("load", key, "missing; give wheel_load (N), or rover_mass (kg) and wheel_count")
    mass = reader.number("load", "rover_mass", table["rover_mass"], low=0.0, low_inclusive=False, unit="kg")
    count = table["wheel_count"]
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        reader.fail("load", "wheel_count", f"expected a positive integer, got {count!r}")
    gravity = float(soil.gravity)
    load = mass * gravity / count
    return load, f"{mass:g} kg x {gravity:g} m/s^2 / {count} wheels"


def _read_statistic(reader: _Reader, table: dict, uncertain: bool) -> dict:
    """[objective] statistic ("mean" | "quantile" | "cvar") and level (a tail probability), popped."""
    statistic = table.pop("statistic", "mean")
    level = table.pop("level", 0.1)
    if statistic not in STATISTICS:
        reader.fail("objective", "statistic", f"{statistic!r} is not one of {', '.join(STATISTICS)}")
    if statistic != "mean" and not uncertain:
        reader.fail("objective", "statistic", f"{statistic!r} needs an [uncertainty] section (soil samples)")
    level = reader.number("objective", "level", level, low=0.0, low_inclusive=False, high=1.0,
                          high_inclusive=False, unit="-")
    return dict(statistic=statistic, level=level)


def _read_objective(reader: _Reader, table: dict) -> tuple[str, tuple[float, ...]]:
    reader.unknown("objective", table, ("maximize", "slip", "slips", "sinkage_model"))
    objective = table.get("maximize", "drawbar_pull")
    if objective not in OBJECTIVES:
        reader.fail("objective", "maximize", f"{objective!r} is not one of {', '.join(OBJECTIVES)}")
    if "slip" in table and "slips" in table:
        reader.fail("objective", "slips", "give either slip or slips, not both")
    if "slips" in table:
        raw = table["slips"]
        if not isinstance(raw, list) or not raw:
            reader.fail("objective", "slips", f"expected a non-empty list of slips, got {raw!r}")
        slips = tuple(reader.number("objective", "slips", s, low=0.0, high=1.0, high_inclusive=False, unit="-")
                      for s in raw)
    else:
        slips = (reader.number("objective", "slip", table.get("slip", 0.2), low=0.0, high=1.0,
                               high_inclusive=False, unit="-"),)
    return objective, slips


def _read_variables(reader: _Reader, top: dict) -> dict[str, tuple[float, float]]:
    if "variables" not in top:
        raise ProblemError(f"{reader.source}: [variables] is missing; give diameter, width and lam "
                           "as [lower, upper] or a number to fix it")
    table = dict(top["variables"])
    reader.unknown("variables", table, VARIABLES)
    bounds = {}
    for name in VARIABLES:
        if name not in table:
            reader.fail("variables", name, "missing; give [lower, upper] or a number to fix it")
        value = table[name]
        unit = VARIABLE_UNITS[name]
        if isinstance(value, list):
            if len(value) != 2:
                reader.fail("variables", name, f"expected [lower, upper], got a list of {len(value)}")
            lo, hi = (reader.number("variables", name, v, unit=unit) for v in value)
        else:
            lo = hi = reader.number("variables", name, value, unit=unit)
        try:
            _check_variable(reader.source, name, lo, hi)
        except ProblemError as err:
            raise ProblemError(str(err)) from None
        bounds[name] = (lo, hi)
    return bounds


def _read_limits(reader: _Reader, table: dict, mission: bool = False,
                 uncertain: bool = False) -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """[limits]: (plain limits, chance limits). Plain numbers are SI values, except gradeability (deg)
    and mission_energy (Wh/km), converted here; an inline table { value, probability } is a chance
    limit (needs [uncertainty]; sinkage, torque, deformation and drawbar_pull_min, or in a mission
    sinkage, torque, deformation, gradeability and mission_energy)."""
    allowed = LIMITS + (MISSION_LIMITS if mission else ()) + (("drawbar_pull_min",) if not mission else ())
    for key in MISSION_LIMITS:
        if key in table and not mission:
            reader.fail("limits", key, "is a mission limit: it needs [vehicle] and [[conditions]]")
    if mission and "drawbar_pull_min" in table:
        reader.fail("limits", "drawbar_pull_min", "is a single-point limit: in a mission each condition's drawbar "
                    "pull is the pull it requires; limit its operating slip (slip_limit) or the gradeability instead")
    reader.unknown("limits", table, allowed)
    limits, chance = {}, {}
    for key, value in table.items():
        unit, factor = display_unit(key)
        if isinstance(value, Mapping) or key == "drawbar_pull_min":
            chance[key] = _read_chance(reader, key, value, uncertain, mission)
            continue
        limits[key] = reader.number("limits", key, value, low=0.0, low_inclusive=False, high=_LIMIT_HIGH.get(key),
                                    unit=unit) / factor
    return limits, chance


def _read_chance(reader: _Reader, key: str, value, uncertain: bool, mission: bool = False) -> tuple[float, float]:
    """One chance limit { value = L, probability = p } of [limits] (L in TOML units, returned SI; p in (0, 1))."""
    form = "{ value = ..., probability = ... }"
    if not isinstance(value, Mapping):
        reader.fail("limits", key, f"expected a chance limit {form} (P(drawbar pull < value) <= probability), "
                    f"got {value!r}")
    kinds = chance_kinds(mission)
    if key not in kinds:
        reason = (f"{key} does not depend on the soil" if key == "wheel_mass"
                  else f"{key} is not a chance limit of {'a mission' if mission else 'a single-point problem'}")
        reader.fail("limits", key, f"takes a plain number: {reason} (chance limits: {', '.join(kinds)})")
    if not uncertain:
        reader.fail("limits", key, f"a chance limit {form} needs an [uncertainty] section; give a number for "
                    "a limit at the nominal soil")
    for field in value:
        if field not in ("value", "probability"):
            reader.fail("limits", f"{key}.{field}", "unknown key of a chance limit; allowed: value, probability")
    for field in ("value", "probability"):
        if field not in value:
            reader.fail("limits", f"{key}.{field}", f"missing; a chance limit is {form}")
    unit, factor = display_unit(key)
    if key == "drawbar_pull_min":
        limit = reader.number("limits", f"{key}.value", value["value"], unit=unit)
    else:
        limit = reader.number("limits", f"{key}.value", value["value"], low=0.0, low_inclusive=False,
                              high=_LIMIT_HIGH.get(key), unit=unit) / factor
    probability = reader.number("limits", f"{key}.probability", value["probability"], low=0.0,
                                low_inclusive=False, high=1.0, high_inclusive=False, unit="-")
    return limit, probability


def read_mission(reader: _Reader, top: dict) -> Mission:
    """[vehicle] and [[conditions]] (degrees for slopes, converted here) as a `Mission`."""
    from ..vehicle import Vehicle
    from .mission import MissionCondition

    table = top["vehicle"]
    if not isinstance(table, Mapping):
        raise ProblemError(f"{reader.source}: [vehicle] must be a table (a [vehicle] section)")
    reader.unknown("vehicle", table, ("mass", "wheel_count", "drive_efficiency", "gradeability_slip"))
    if "mass" not in table:
        reader.fail("vehicle", "mass", "missing; give the rover's mass in kg")
    mass = reader.number("vehicle", "mass", table["mass"], low=0.0, low_inclusive=False, unit="kg")
    count = table.get("wheel_count", 6)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        reader.fail("vehicle", "wheel_count", f"expected a positive integer, got {count!r}")
    efficiency = reader.number("vehicle", "drive_efficiency", table.get("drive_efficiency", 1.0), low=0.0,
                               low_inclusive=False, high=1.0, unit="-")
    slip = reader.number("vehicle", "gradeability_slip", table.get("gradeability_slip", 0.4), low=0.0,
                         low_inclusive=False, high=1.0, high_inclusive=False, unit="-")
    rows = top.get("conditions")
    if not isinstance(rows, list) or not rows or not all(isinstance(r, Mapping) for r in rows):
        raise ProblemError(f"{reader.source}: [[conditions]] is missing: a mission needs one or more "
                           "[[conditions]] tables (name, slope_deg, tow, share, slip_limit)")
    conditions = []
    for k, row in enumerate(rows):
        section = f"conditions {k + 1}"
        reader.unknown(section, row, ("name", "slope_deg", "tow", "share", "slip_limit"))
        name = row.get("name", f"condition_{k + 1}")
        if not isinstance(name, str) or not name:
            reader.fail(section, "name", f"expected a non-empty string, got {name!r}")
        if name in [c.name for c in conditions]:
            reader.fail(section, "name", f"{name!r} is used by an earlier condition; names must be unique")
        slope = reader.number(section, "slope_deg", row.get("slope_deg", 0.0), low=0.0, high=45.0, unit="deg")
        tow = reader.number(section, "tow", row.get("tow", 0.0), low=0.0, unit="N")
        share = None if "share" not in row else reader.number(section, "share", row["share"], low=0.0, unit="-")
        limit = reader.number(section, "slip_limit", row.get("slip_limit", 0.95), low=0.0, low_inclusive=False,
                              high=0.95, unit="-")
        conditions.append(MissionCondition(name=name, slope=math.radians(slope), tow=tow, share=share,
                                           slip_limit=limit))
    shares = [c.share for c in conditions]
    if any(s is not None for s in shares) and any(s is None for s in shares):
        missing = shares.index(None)
        reader.fail(f"conditions {missing + 1}", "share", "missing: give a share for every condition or for none")
    if all(s is not None for s in shares) and sum(shares) <= 0:
        reader.fail("conditions 1", "share", "the shares sum to 0; at least one must be positive")
    vehicle = Vehicle(mass=mass, wheel_count=count, drive_efficiency=efficiency)
    return Mission(vehicle=vehicle, conditions=tuple(conditions), gradeability_slip=slip)


def _read_mission_objective(reader: _Reader, table: dict) -> str:
    reader.unknown("objective", table, ("minimize", "maximize"))
    if ("minimize" in table) == ("maximize" in table):
        reader.fail("objective", "minimize", "give one of minimize = \"mission_energy\" | \"total_wheel_mass\" "
                    "or maximize = \"gradeability\"")
    key = "minimize" if "minimize" in table else "maximize"
    value = table[key]
    allowed = [n for n in MISSION_OBJECTIVES if (OBJECTIVE_SENSE[n] > 0) == (key == "maximize")]
    if value not in allowed:
        reader.fail("objective", key, f"{value!r} is not one of {', '.join(allowed)}")
    return value


def _read_pareto(reader: _Reader, table) -> tuple[tuple[str, str], int]:
    if not isinstance(table, Mapping):
        raise ProblemError(f"{reader.source}: [pareto] must be a table")
    reader.unknown("pareto", table, ("objectives", "points"))
    names = table.get("objectives")
    if not (isinstance(names, list) and len(names) == 2 and all(n in MISSION_OBJECTIVES for n in names)
            and names[0] != names[1]):
        reader.fail("pareto", "objectives", f"expected two different names of {', '.join(MISSION_OBJECTIVES)}, "
                    f"got {names!r}")
    points = table.get("points", 16)
    if isinstance(points, bool) or not isinstance(points, int) or not 3 <= points <= 256:
        reader.fail("pareto", "points", f"expected an integer in [3, 256], got {points!r}")
    return (names[0], names[1]), points


def _read_mass(reader: _Reader, table: dict) -> MassModel:
    reader.unknown("mass_model", table, _MASS_KEYS)
    units = {"hub": "kg", "carcass_areal_density": "kg/m^2", "rim_linear_density": "kg/m"}
    values = {key: reader.number("mass_model", key, value, low=0.0, unit=units[key]) for key, value in table.items()}
    return DEFAULT_MASS_MODEL.replace(**values)
