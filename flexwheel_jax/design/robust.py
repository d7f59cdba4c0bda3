"""Robust design functions: the objective's statistic and the chance rows over soil samples.

A robust problem (`Problem.uncertainty`) draws n soil (and load) samples once, in `prepare`
(common random numbers: the same samples for every design and every iteration). For a design
x every single-point quantity is evaluated on every sample (`jax.vmap` of
`evaluate.design_quantities`, each sample at every design slip), giving per sample i

    o_i   the objective (drawbar pull, its coefficient or tractive efficiency, mean over slips)
    X_i   sinkage_i, torque_i (largest over the slips), deformation_i, DP_i (smallest over the slips)

Objective (maximised o; y = -o is the quantity whose upper tail is bad; `statistics`):

    mean       E[o]
    quantile   q_beta(o) = -q_h,beta(y)    Gaussian-kernel-smoothed quantile, lower tail
    cvar       CVaR_beta(o) = -CVaR_h,beta(y)   Rockafellar–Uryasev with its auxiliary
               variable t minimised exactly (a 1-D root) at every evaluation; by Danskin's
               theorem the gradient is the RU function's at fixed t* (`statistics.smoothed_cvar`)

A mission problem (`Problem.mission`) evaluates `mission.mission_quantities` on every sample
instead (a load cov scales the vehicle mass, m_i = m W_i / W), with the per-sample objective
o_i = mission energy, total wheel mass or gradeability, and

    X_i   sinkage_i, torque_i, deformation_i (largest over the conditions), mission_energy_i,
          gradeability_i (alpha_max at i_g)

Chance rows (`Problem.chance`, kinds `Problem.chance_kinds`; upper kinds, and the lower kinds
drawbar pull and gradeability mirrored):

    P(X > L) <= p   <=>  q_h,p(X) <= L:       g = q_h,p(X) / L - 1
    P(DP < L) <= p  <=>  q_h,p(-DP) <= -L:    g = (L - q_h,p^lower(DP)) / W     (W the nominal load)
    P(alpha_max < L) <= p:                    g = (L - q_h,p^lower(alpha_max)) / L

With `Uncertainty.confidence` = c each chance limit is enforced on the samples at the backed-off
p' = `Uncertainty.design_probability`(p) = p - Phi^-1(c) sqrt(p (1 - p) / n), so that the design-sample
fraction's noise (its standard deviation sqrt(p (1 - p) / n)) leaves the fresh-sample probability
below p with about confidence c.

The smoothed quantile is conservative where the density falls into the tail (its bias in
`statistics.smoothed_quantile`), so a design meeting g <= 0 usually has an empirical exceedance
fraction below p on the same samples. Samples the model cannot represent (status != 0: soil
above the axle, no equilibrium) count as violations: their X is moved beyond both the limit and
every valid sample (by 8 bandwidths, without derivative), their objective to the worst valid
value; the bandwidths come from the valid samples. A design is valid when its nominal point is
and at least `MIN_VALID_FRACTION` of its samples are.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..params import Soil
from .problem import CHANCE_LOWER, STATISTICS, Problem
from .statistics import silverman_bandwidth, smoothed_cvar, smoothed_quantile
from .uncertainty import draw_samples

__all__ = ["SampleData", "MIN_VALID_FRACTION", "sample_data", "sample_values", "mission_sample_values",
           "robust_functions"]

#: Fewer valid samples than this fraction make the design invalid (its statistics would be
#: made mostly of the placeholders of invalid samples).
MIN_VALID_FRACTION = 0.5
#: Distance (bandwidths) by which an invalid sample is moved beyond the limit and the valid samples.
_BEYOND = 8.0


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SampleData:
    """The traced samples and settings of a robust problem (shapes fix the compiled kernel).

    Attributes:
        soils: n soil samples (`Soil` with fields of shape (n,), gravity included).
        loads: n wheel loads (N).
        statistic_weights: one-hot over `STATISTICS` (mean, quantile, cvar).
        level: beta, the tail probability of the objective's quantile or CVaR (-).
        probabilities: p of each of `Problem.chance_kinds` (0.5 where not set; the row is masked).
    """

    soils: Soil
    loads: Float[Array, " n"]
    statistic_weights: Float[Array, "3"]
    level: Float[Array, ""]
    probabilities: Float[Array, " kinds"]


def sample_data(problem: Problem, arr) -> SampleData:
    """Draw the problem's design samples (`uncertainty.draw_samples`) and cast them (`arr`: to the working dtype)."""
    u = problem.uncertainty
    soils, loads = draw_samples(u, problem.soil, problem.load)
    probabilities = [u.design_probability(problem.chance[k][1]) if k in problem.chance else 0.5
                     for k in problem.chance_kinds]
    return SampleData(soils=jax.tree_util.tree_map(arr, soils), loads=arr(loads),
                      statistic_weights=arr([float(s == problem.statistic) for s in STATISTICS]),
                      level=arr(problem.level), probabilities=arr(probabilities))


def sample_values(per_sample: dict[str, Array]) -> dict[str, Array]:
    """The limited quantities of each sample from vmapped `design_quantities` (SI units, shape (n,)):
    sinkage and torque (largest over the slips), deformation, drawbar_pull_min (smallest over the slips)."""
    return dict(sinkage=jnp.max(per_sample["sinkage_per_slip"], axis=-1),
                torque=jnp.max(per_sample["torque_per_slip"], axis=-1),
                deformation=per_sample["deformation"],
                drawbar_pull_min=jnp.min(per_sample["drawbar_pull_per_slip"], axis=-1))


def mission_sample_values(per_sample: dict[str, Array]) -> dict[str, Array]:
    """The limited quantities of each sample from vmapped `mission_quantities` (SI units, shape (n,)):
    sinkage, torque and deformation (largest over the conditions), mission_energy, gradeability."""
    return dict(sinkage=jnp.max(per_sample["condition_sinkage"], axis=-1),
                torque=jnp.max(per_sample["condition_torque"], axis=-1),
                deformation=jnp.max(per_sample["condition_deformation"], axis=-1),
                mission_energy=per_sample["mission_energy"], gradeability=per_sample["gradeability"])


def _upper_tail(x: Float[Array, " n"], valid: Bool[Array, " n"], threshold) -> tuple[Array, Array]:
    """(y, h): x with invalid samples moved beyond `threshold` and every valid sample, and the bandwidth
    of the valid samples (double-where: invalid placeholders never reach a derivative)."""
    x_ok = jnp.where(valid, x, threshold)
    h = silverman_bandwidth(x_ok, valid)
    top = jnp.max(jnp.where(valid, x_ok, threshold))
    beyond = jax.lax.stop_gradient(jnp.maximum(threshold, top) + _BEYOND * h)
    return jnp.where(valid, x_ok, beyond), h


def _worst_filled(y: Float[Array, " n"], valid: Bool[Array, " n"]) -> tuple[Array, Array]:
    """(y, h): invalid samples take the largest valid y (no derivative); h of the valid samples."""
    y = jnp.where(valid, y, 0.0)
    worst = jax.lax.stop_gradient(jnp.max(jnp.where(valid, y, -jnp.inf)))
    y = jnp.where(valid, y, jnp.where(jnp.any(valid), worst, 0.0))
    return y, silverman_bandwidth(y, valid)


def robust_functions(values: dict[str, Array], valid, objective: Float[Array, " n"], samples: SampleData,
                     limits: Float[Array, " kinds"], kinds: tuple[str, ...], load: Float[Array, ""],
                     sense) -> tuple[Array, Array, dict]:
    """(statistic, chance rows g, quantities) of one design from its per-sample quantities.

    Args:
        values: the limited quantity of each chance kind per sample (`sample_values` or
            `mission_sample_values`, SI, shape (n,) each). valid: per-sample validity (n,).
        objective: the per-sample objective o_i (objective units).
        samples: the `SampleData`. limits: values of the chance limits (SI, `kinds` order).
        kinds: the chance kinds (`Problem.chance_kinds`, static).
        load: the nominal wheel load W (N), the scale of the drawbar-pull row. sense: +1 maximised.

    Returns:
        The objective statistic (objective units), one raw chance row per kind (masked by the caller),
        and `sample_*` / `chance_*` quantities for the report: the mean, smoothed quantile and
        smoothed CVaR of the objective, the invalid fraction, each chance kind's smoothed
        quantile q_h,p (SI) and its exact exceedance fraction on the samples (invalid counted).

    The five upper-tail quantiles (the objective's at beta, each chance kind's at its p) are one
    vmapped root solve; the CVaR reuses the objective's (its RU minimiser t*).
    """
    signs = jnp.array([-1.0 if kind in CHANCE_LOWER else 1.0 for kind in kinds], limits.dtype)
    tails = [_upper_tail(signs[k] * values[kind], valid, signs[k] * limits[k]) for k, kind in enumerate(kinds)]
    y, h = _worst_filled(-sense * objective, valid)
    ys = jnp.stack([y] + [t[0] for t in tails])
    bandwidths = jnp.stack([h] + [t[1] for t in tails])
    levels = jnp.concatenate([samples.level[None], samples.probabilities])
    q = jax.vmap(lambda v, p, b: smoothed_quantile(v, p, "upper", bandwidth=b))(ys, levels, bandwidths)
    mean = -sense * jnp.mean(y)
    quantile = -sense * q[0]
    cvar = -sense * smoothed_cvar(y, samples.level, "upper", bandwidth=h, quantile=q[0])
    statistic = jnp.dot(samples.statistic_weights, jnp.stack([mean, quantile, cvar]))
    lower_scale = jnp.stack([load if kind == "drawbar_pull_min" else limits[k] for k, kind in enumerate(kinds)])
    rows = jnp.where(signs > 0, (q[1:] - limits) / limits, (limits + q[1:]) / lower_scale)
    fractions = jnp.mean((ys[1:] > (signs * limits)[:, None]).astype(y.dtype), axis=1)
    fraction_valid = jnp.mean(valid.astype(y.dtype))
    return statistic, rows, dict(
        sample_objective_mean=mean, sample_objective_quantile=quantile, sample_objective_cvar=cvar,
        sample_invalid_fraction=1.0 - fraction_valid, samples_valid=fraction_valid >= MIN_VALID_FRACTION,
        chance_quantile=signs * q[1:], chance_probability=fractions)
