"""Verification of a robust design on fresh soil samples, against the nominal optimum.

The optimiser sees the n design samples only (common random numbers, `design.robust`), so
the statistic and the chance rows it meets are estimates on those samples. Here every
statistic and probability is estimated again on `Uncertainty.verification_samples` fresh
draws (`uncertainty.verification_samples`: another seed), for the robust optimum and for the
nominal optimum (`nominal_problem`: the same problem without uncertainty, its chance limits
imposed at the nominal soil), with 95 % confidence intervals (`statistics`):

    mean                   normal approximation, mean -+ z s / sqrt(N)
    quantile q_beta        distribution-free, from order statistics
    CVaR_beta              asymptotic normal (Manistre & Hancock)
    P(limit violated)      Wilson score interval of the violation count

The verification uses the exact (unsmoothed) estimators. A sample the model cannot represent
counts as a violation of every limit and takes the worst valid value of each quantity (the
same rule as the optimisation); their count is reported. A chance limit P <= p

    holds       the upper end of its interval is <= p
    not shown   the estimate is <= p but the interval reaches above p (more samples would decide)
    violated    the estimate is > p

A mission problem is verified the same way on its mission quantities (`MISSION_QUANTITIES`:
mission energy, gradeability, and sinkage, torque, deformation as the largest over the
conditions); its plain limits are checked on the uncertain soil too, each condition's slip
limit as P(i*_c > L_c) (the smooth row DP(L_c; W_c) < F_c of `design.mission`).

The per-sample outputs come from one jitted function vmapped over chunks of `CHUNK` samples
(the last chunk padded), the same `evaluate.design_quantities` (or `mission_design_quantities`)
the optimiser differentiates.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ..quadrature import DEFAULT_NODES
from .evaluate import ModelConfig, mission_sample_quantities, prepare, sample_quantities, stored_kernel
from .problem import CHANCE_LOWER, LIMIT_UNITS, Problem, chance_name
from .robust import mission_sample_values, sample_values
from .statistics import cvar_interval, mean_interval, probability_interval, quantile_interval
from .uncertainty import VERIFICATION_SEED_OFFSET, verification_samples

__all__ = ["CHUNK", "MISSION_CHUNK", "QUANTITIES", "MISSION_QUANTITIES", "nominal_problem", "sample_outputs",
           "prefetch_sample_outputs", "design_statistics", "verify"]

#: Samples per call of the compiled verification function (single-point problems).
CHUNK = 8192
#: The same for a mission: its vehicle roots are vmapped while loops, which run in cache for a few
#: hundred lanes and 6x slower per sample at 8192 (2-core machine: 370 us/sample at 128, 420 at
#: 512, 2360 at 8192).
MISSION_CHUNK = 256
#: Per-sample quantities reported, with the tail that is bad for each (lower for drawbar pull).
QUANTITIES = {"drawbar_pull": "lower", "sinkage": "upper", "torque": "upper", "deformation": "upper"}
#: The same for a mission (sinkage, torque, deformation: the largest over the conditions).
MISSION_QUANTITIES = {"mission_energy": "upper", "gradeability": "lower", "sinkage": "upper", "torque": "upper",
                      "deformation": "upper"}
#: Per-sample outputs kept for figures (single-point, mission).
_FIGURE_KEYS = {False: ("drawbar_pull", "sinkage", "valid", "objective"),
                True: ("mission_energy", "deformation", "sinkage", "gradeability", "valid", "objective")}
_KERNELS: dict[Any, Callable] = {}


def nominal_problem(problem: Problem) -> Problem:
    """The same problem without uncertainty: mean statistic, and each chance limit as a plain limit
    at the nominal soil (unless a plain one is set); a drawbar-pull chance limit has no nominal row."""
    limits = dict(problem.limits)
    for kind, (value, _) in problem.chance.items():
        if kind in problem.limit_kinds:
            limits.setdefault(kind, value)
    return problem.replace(uncertainty=None, statistic="mean", chance={}, limits=limits,
                           name=f"{problem.name}_nominal")


def _single_point_outputs(x, data, config, soils, loads):
    q = sample_quantities(x, data, config, soils, loads)
    return dict(sample_values(q), objective=q["objective"], drawbar_pull=q["drawbar_pull"]), q


def _mission_outputs(x, data, config, soils, loads):
    """Per-sample mission outputs (the vehicle mass scaled by W_i / W); slip_excess (n, conditions) is
    each condition's slip-limit row (> 0: the operating slip exceeds the limit)."""
    q = mission_sample_quantities(x, data, config, soils, loads)
    count = data.mission.slopes.shape[0]
    slip_rows = q["rows"][:, -count:]          # `mission_rows` order: the slip-limit rows come last
    return dict(mission_sample_values(q), objective=q["objective"], slip_excess=slip_rows), q


def _kernel(config: ModelConfig, mission: bool) -> Callable:
    key = (config, mission)
    if key not in _KERNELS:
        per_sample = _mission_outputs if mission else _single_point_outputs

        def outputs(x, data, soils, loads):
            values, q = per_sample(x, data, config, soils, loads)
            finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(v).reshape(v.shape[0], -1), axis=1)
                                        for v in values.values()]), 0)
            return dict(values, valid=q["valid"] & finite, status=q["status"])
        _KERNELS[key] = stored_kernel(outputs, "verification", config, (mission,))
    return _KERNELS[key]


def sample_outputs(problem: Problem, design, soils, loads, nodes: int = DEFAULT_NODES,
                   chunk: Optional[int] = None) -> dict[str, np.ndarray]:
    """Per-sample outputs of one design (D m, B m, lam -) on the given soil samples (numpy, shape (N,)):
    objective, drawbar_pull (mean over the slips), sinkage, torque (largest over the slips), deformation,
    drawbar_pull_min (smallest over the slips), valid, status; for a mission objective, mission_energy,
    gradeability, sinkage, torque, deformation (largest over the conditions), slip_excess (N, conditions)."""
    kernel, data, chunk = _verification_kernel(problem, nodes, chunk)
    x = jnp.asarray(np.asarray(design, float), data.lower.dtype)
    soils, loads = jax.tree_util.tree_map(np.asarray, (soils, loads))
    count = int(loads.shape[0])
    parts = []
    for start in range(0, count, chunk):
        index = np.minimum(np.arange(start, start + chunk), count - 1)      # the last chunk padded
        out = jax.device_get(kernel(x, data, *_samples(data, soils, loads, index)))
        parts.append({k: np.asarray(v)[: min(chunk, count - start)] for k, v in out.items()})
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def prefetch_sample_outputs(problem: Problem, soils, loads, nodes: int = DEFAULT_NODES,
                            chunk: Optional[int] = None) -> None:
    """Start loading the compiled kernel of `sample_outputs(problem, design, soils, loads, ...)` in the
    background (`kernel_store.StoredJit.prefetch`; samples of the same structure and dtype will do)."""
    kernel, data, chunk = _verification_kernel(problem, nodes, chunk)
    soils, loads = jax.tree_util.tree_map(np.asarray, (soils, loads))
    kernel.prefetch(jnp.zeros(3, data.lower.dtype), data, *_samples(data, soils, loads, np.zeros(chunk, int)))


def _verification_kernel(problem: Problem, nodes: int, chunk: Optional[int]) -> tuple[Callable, Any, int]:
    """(kernel, data, samples per call) of `sample_outputs`."""
    data, config = prepare(problem.replace(uncertainty=None, statistic="mean", chance={}), nodes=nodes)
    kernel = _kernel(config, problem.mission is not None)
    return kernel, data, chunk or (CHUNK if problem.mission is None else MISSION_CHUNK)


def _samples(data, soils, loads, index: np.ndarray) -> tuple:
    """The samples at `index` as the kernel takes them (arrays of the problem's float dtype)."""
    take = lambda a: jnp.asarray(a[index], data.lower.dtype)
    return jax.tree_util.tree_map(take, soils), take(loads)


def _filled(values: np.ndarray, valid: np.ndarray, tail: str) -> np.ndarray:
    """Invalid samples take the worst valid value (the smallest for a lower tail, the largest for an upper)."""
    if not valid.any():
        return np.zeros_like(values)
    worst = np.min(values[valid]) if tail == "lower" else np.max(values[valid])
    return np.where(valid, values, worst)


def _interval(interval) -> dict:
    return dict(estimate=float(interval.estimate), lower=float(interval.lower), upper=float(interval.upper))


def _statistic(problem: Problem, values: np.ndarray, tail: str, statistic: Optional[str] = None) -> dict:
    statistic = statistic or problem.statistic
    if statistic == "quantile":
        return _interval(quantile_interval(values, problem.level, tail=tail))
    if statistic == "cvar":
        return _interval(cvar_interval(values, problem.level, tail=tail))
    return _interval(mean_interval(values))


def _verdict(interval: dict, probability: float) -> str:
    if interval["upper"] <= probability:
        return "holds"
    return "not shown" if interval["estimate"] <= probability else "violated"


def limit_checks(problem: Problem, outputs: dict[str, np.ndarray]) -> dict[str, dict]:
    """P(violation) of every soil-dependent limit (plain ones on the uncertain soil, chance ones against p)."""
    valid = outputs["valid"]
    n = valid.size
    checks = {}

    def check(name, hit, limit, unit, probability=None):
        count = int(np.count_nonzero(hit | ~valid))
        interval = _interval(probability_interval(count, n))
        checks[name] = dict(limit=float(limit), unit=unit, probability=probability, violations=count,
                            violation_probability=interval,
                            verdict=None if probability is None else _verdict(interval, probability))

    for kind in problem.chance_kinds:
        entries = []
        if kind in problem.limits:
            entries.append((kind, problem.limits[kind], None))
        if kind in problem.chance:
            entries.append((chance_name(kind),) + tuple(problem.chance[kind]))
        for name, limit, probability in entries:
            hit = outputs[kind] < limit if kind in CHANCE_LOWER else outputs[kind] > limit
            check(name, hit, limit, LIMIT_UNITS[kind], probability)
    if problem.mission is not None:
        for k, (name, condition) in enumerate(zip(problem.mission.limit_names, problem.mission.conditions)):
            check(name, outputs["slip_excess"][:, k] > 0.0, condition.slip_limit, LIMIT_UNITS["slip_limit"])
    return checks


def design_statistics(problem: Problem, outputs: dict[str, np.ndarray]) -> dict:
    """Mean, the problem's statistic (exact estimators) with 95 % intervals, and the limit checks of one design."""
    valid = outputs["valid"]
    tail = "lower" if problem.sense > 0 else "upper"
    objective = _filled(outputs["objective"], valid, tail)
    quantities = {}
    for name, side in (QUANTITIES if problem.mission is None else MISSION_QUANTITIES).items():
        values = _filled(outputs[name], valid, side)
        quantities[name] = dict(mean=_statistic(problem, values, side, "mean"),
                                statistic=_statistic(problem, values, side, "quantile" if problem.statistic == "mean"
                                                     else problem.statistic), tail=side)
    return dict(samples=int(valid.size), invalid=int(np.count_nonzero(~valid)),
                objective=dict(mean=_statistic(problem, objective, tail, "mean"),
                               statistic=_statistic(problem, objective, tail)),
                quantities=quantities, limits=limit_checks(problem, outputs))


def verify(problem: Problem, robust_design, nominal_design, nodes: int = DEFAULT_NODES) -> dict:
    """Fresh-sample statistics of the robust and the nominal design (module docstring).

    Returns a JSON-ready dict: `robust` and `nominal` (`design_statistics` each), the samples'
    count and seed, the seconds the evaluation took, and (`samples`, not for JSON) the per-sample
    drawbar pull (a mission: energy and gradeability), sinkage and validity of both designs for figures.
    """
    u = problem.uncertainty
    soils, loads = verification_samples(u, problem.soil, problem.load)
    started = time.perf_counter()
    outputs = {label: sample_outputs(problem, design, soils, loads, nodes)
               for label, design in (("robust", robust_design), ("nominal", nominal_design))}
    seconds = time.perf_counter() - started
    return dict(verification_samples=u.verification_samples, verification_seed=u.seed + VERIFICATION_SEED_OFFSET,
                verification_seconds=seconds,
                robust=design_statistics(problem, outputs["robust"]),
                nominal=design_statistics(problem, outputs["nominal"]),
                samples={label: {k: out[k] for k in _FIGURE_KEYS[problem.mission is not None]}
                         for label, out in outputs.items()})
