"""flexwheel_jax.design: size a wheel (diameter, width, lam) for a load under limits.

    import flexwheel_jax.design as fwd
    problem = fwd.load_problem("optimize/problems/pressurized_rover.toml")
    result = fwd.optimize(problem, fwd.Options(starts=8), progress=True)
    print(result.table()); result.to_json("out.json")

Modules: `problem` (problem dataclass, TOML schema), `mass` (wheel mass model),
`evaluate` (objective and limits from `fw.traction_point`, batched grids), `optimizer`
(augmented Lagrangian over optax L-BFGS, multi-start), `report` (result, JSON, table),
`spread` (the optimum under every model family), `mission` (rover missions: vehicle,
conditions, operating slips, energy, gradeability), `pareto` (epsilon-constraint fronts),
`uncertainty` (soil samples), `statistics` (risk measures, intervals), `robust` (statistics and
chance rows over the samples), `verification` (fresh-sample check against the nominal optimum).
Float64 is recommended: enable it with ``jax.config.update("jax_enable_x64", True)``.
"""

from .mass import DEFAULT_MASS_MODEL, MassModel, wheel_mass
from .optimizer import (Options, evaluate_designs, evaluate_values, optimize, prefetch_optimizer, prefetch_values,
                        start_points, warm_up)
from .mission import MISSION_LIMITS, MISSION_OBJECTIVES, Mission, MissionCondition
from .pareto import ParetoFront, hypervolume_2d, non_dominated, pareto_front
from .problem import (CHANCE_LIMITS, DISPLAY_UNITS, MISSION_CHANCE_LIMITS, LIMIT_UNITS, LIMITS, OBJECTIVE_UNITS, OBJECTIVES, STATISTICS,
                      VARIABLES, Problem, ProblemError, chance_name, chance_words, display_unit, limit_kind, load_problem,
                      problem_from_dict)
from .uncertainty import Uncertainty, draw_samples, read_uncertainty, verification_samples
from .verification import nominal_problem, sample_outputs, verify
from .report import DesignResult
from .spread import (SPREAD_MODELS, model_spread, model_spread_stored, prefetch_model_spread, spread_table,
                     start_model_spread_process, wait_for_model_spread_process)

__all__ = [
    "CHANCE_LIMITS",
    "MISSION_CHANCE_LIMITS",
    "STATISTICS",
    "Uncertainty",
    "chance_name",
    "chance_words",
    "draw_samples",
    "limit_kind",
    "nominal_problem",
    "read_uncertainty",
    "sample_outputs",
    "verification_samples",
    "verify",
    "DISPLAY_UNITS",
    "display_unit",
    "MISSION_LIMITS",
    "MISSION_OBJECTIVES",
    "Mission",
    "MissionCondition",
    "ParetoFront",
    "hypervolume_2d",
    "non_dominated",
    "pareto_front",
    "DEFAULT_MASS_MODEL",
    "DesignResult",
    "LIMITS",
    "LIMIT_UNITS",
    "MassModel",
    "OBJECTIVES",
    "OBJECTIVE_UNITS",
    "Options",
    "Problem",
    "SPREAD_MODELS",
    "ProblemError",
    "VARIABLES",
    "evaluate_designs",
    "evaluate_values",
    "load_problem",
    "model_spread",
    "model_spread_stored",
    "prefetch_model_spread",
    "prefetch_optimizer",
    "prefetch_values",
    "optimize",
    "problem_from_dict",
    "spread_table",
    "start_model_spread_process",
    "start_points",
    "wait_for_model_spread_process",
    "warm_up",
    "wheel_mass",
]
