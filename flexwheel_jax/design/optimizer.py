"""Constrained wheel design: augmented Lagrangian over an optax L-BFGS inner solver, multi-start.

Problem (scaled, see `evaluate`): minimise f(z) = -objective/S over z in [0, 1]^3 subject to
g_j(z) = c_j/L_j - 1 <= 0 (wheel mass, sinkage and torque at each design slip, deformation).

Bounds: smooth reparametrisation z = sin^2(v), v unconstrained. It maps R onto [0, 1], so
every iterate is inside the bounds, and a bound-active optimum is an ordinary smooth
minimum in v (f ~ f* + |df/dz| (v - v*)^2), which quasi-Newton steps reach quickly.
sin^2 also has a spurious stationary point on each bound (dz/dv = 0 there): a free
variable found on a bound while dPhi/dz points into the box is moved 1e-3 (scaled)
inside and the inner iteration restarts, so a variable that touched a bound while the
multipliers were still small can leave it again.

Limits: Powell–Hestenes–Rockafellar augmented Lagrangian. For multipliers mu >= 0 and a
penalty rho > 0 the inner problem is

    min_v  Phi(v) = f(z) + 1/(2 rho) sum_j [max(0, mu_j + rho g_j(z))^2 - mu_j^2],

solved by L-BFGS (`optax.scale_by_lbfgs` directions, Armijo backtracking with safeguarded
quadratic interpolation, memory reset when a pair has no positive curvature; exactly one model
evaluation per loop step, with the Jacobian of f and g from forward-mode differentiation
through `fw.traction_point`, i.e. implicitly through the sinkage solves). After each inner
solve mu_j <- max(0, mu_j + rho g_j); rho starts at 100 (`Options.penalty_initial`) and grows
tenfold when the largest violation did not shrink by 4. Inner solves are inexact at first (gradient tolerance 1e-4, tightened
tenfold per outer iteration down to `gradient_tolerance`). Invalid designs (model status != 0) get Phi = 1e3 + |z - 1/2|^2, so a
line search never accepts them and no NaN enters the iteration.

Stopping (KKT, in the scaled problem, stated tolerances `Options`):
    stationarity    || z - clip(z - grad_z L, 0, 1) ||_inf <= kkt_tolerance  (1e-6)
                    L = f + sum_j mu_j g_j; projected gradient, so bound reactions are allowed
    feasibility     max_j max(0, g_j) <= feasibility_tolerance               (1e-7, relative)
    complementarity max_j |mu_j g_j| <= kkt_tolerance,  mu_j >= 0 by construction.

Several starts (a Halton set over the box, the first at its centre) run at once under
`jax.vmap`; the best feasible end point is returned. A phase-1 solve (minimise
1/2 sum_j max(0, g_j)^2) runs first: if no start reaches a feasible design the problem is
infeasible, and the same solve over every subset of the limits names the limits that
cannot be met together and the least-violating design.

A robust problem (`Problem.uncertainty`) is the same augmented Lagrangian over the statistic
and the chance rows on fixed soil samples (`design.robust`); `optimize` then verifies the
optimum and the nominal optimum on fresh samples (`design.verification`, `Options.verify`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
import warnings
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from ..quadrature import DEFAULT_NODES
from .evaluate import (ModelConfig, functions_and_jacobian, placeholders, prepare, problem_rows, scaled_functions,
                       stored_kernel)
from .problem import (CHANCE_LOWER, LIMIT_UNITS, LIMITS, LOWER_LIMITS, OBJECTIVE_UNITS, Problem, display_unit,
                      is_lower_limit, limit_kind)
from .report import (DesignResult, bound_multipliers, display_objective, limit_multipliers, limit_quantity,
                     limit_words, mission_fields, multiplier_sentences, robust_fields)
from .uncertainty import draw_samples
from .verification import nominal_problem, prefetch_sample_outputs, sample_outputs, verify

__all__ = ["Options", "evaluate_designs", "evaluate_values", "optimize", "prefetch_optimizer", "prefetch_values", "start_points",
           "warm_up"]

_INVALID_MERIT = 1.0e3
_KICK_Z = 1e-3          # distance (scaled) a variable stuck on a bound is moved inside
_KICK_GRADIENT = 1e-9   # |dPhi/dz| above which a bound-stuck variable is moved
_MAX_KICKS = 6
_MAX_CONFLICT_SIZE = 3  # the infeasibility report searches sets of up to this many limits, then all of them
_LIMIT_STEP = 1e-5      # relative step of the central differences dg/dL behind the multipliers


@dataclasses.dataclass(frozen=True)
class Options:
    """Optimiser settings (tolerances refer to the scaled problem of the module docstring).

    Attributes:
        starts: number of starting points solved at once with `vmap`.
        kkt_tolerance: stationarity and complementarity tolerance (scaled objective units).
        feasibility_tolerance: largest relative limit excess accepted at convergence.
        report_feasibility_tolerance: relative excess up to which a design counts as feasible.
        max_outer: augmented-Lagrangian (multiplier) iterations.
        max_inner: L-BFGS iterations per inner solve.
        gradient_tolerance: inner stop on max |dPhi/dv|.
        penalty_initial, penalty_growth, penalty_max: rho schedule. The first inner solve
            misses an active limit by about mu*/rho: the multipliers of the scaled problem are
            the objective's elasticities to the limits, of order one (the default mission's
            0.5-0.8), so rho starts at 100 (under 1 % there; from 10 the mission problems took
            23-67 % more evaluations: docs/mission.md, "The initial penalty").
        memory_size: L-BFGS memory.
        active_tolerance: a limit is reported active when its relative slack is below this.
        nodes: quadrature nodes (front arc; `quadrature.segment_nodes`) passed to `traction_point`.
        seed: offset into the Halton sequence of start points.
        lanes: vmap width of the compiled kernel (max(starts, lanes) rounded up to a power of 2). Solves
            with the same width share one compiled kernel (a Pareto front's extremes and its lanes).
        verify: for a robust problem, verify the optimum and the nominal optimum on fresh samples
            after the solve (`design.verification`; it adds the nominal problem's solve).

    Every field is checked when the options are made (and by `replace`): a `ValueError` names the
    field, its value and the valid range (counts are integers >= 1, seed and lanes >= 0,
    tolerances > 0, gradient and activity tolerances >= 0, penalty_growth >= 1, penalty_max >=
    penalty_initial, nodes >= 2).
    """

    starts: int = 8
    kkt_tolerance: float = 1e-6
    feasibility_tolerance: float = 1e-7
    report_feasibility_tolerance: float = 1e-6
    max_outer: int = 40
    max_inner: int = 200
    gradient_tolerance: float = 1e-10
    inner_tolerance_initial: float = 1e-4
    penalty_initial: float = 100.0
    penalty_growth: float = 10.0
    penalty_max: float = 1e8
    memory_size: int = 10
    active_tolerance: float = 1e-5
    nodes: int = DEFAULT_NODES
    seed: int = 0
    lanes: int = 0
    verify: bool = True

    def __post_init__(self):
        for name, (kind, low, high, ends) in _OPTION_RANGES.items():
            _check_option(name, getattr(self, name), kind, low, high, ends)
        if self.penalty_max < self.penalty_initial:
            raise ValueError(f"Options.penalty_max = {self.penalty_max!r} is below Options.penalty_initial = "
                             f"{self.penalty_initial!r}: the penalty starts at penalty_initial and grows up to "
                             "penalty_max")

    def replace(self, **changes) -> "Options":
        return dataclasses.replace(self, **changes)


#: Valid values of each `Options` field: (kind, lower, upper, ends), the ends "[" / "(" and "]" / ")"
#: for an end included or not. A tolerance or a count of inf is not a setting; a penalty cap of inf is.
_OPTION_RANGES = {
    "starts": (int, 1, math.inf, "[)"), "kkt_tolerance": (float, 0.0, math.inf, "()"),
    "feasibility_tolerance": (float, 0.0, math.inf, "()"), "report_feasibility_tolerance": (float, 0.0, math.inf, "()"),
    "max_outer": (int, 1, math.inf, "[)"), "max_inner": (int, 1, math.inf, "[)"),
    "gradient_tolerance": (float, 0.0, math.inf, "[)"), "inner_tolerance_initial": (float, 0.0, math.inf, "()"),
    "penalty_initial": (float, 0.0, math.inf, "()"), "penalty_growth": (float, 1.0, math.inf, "[)"),
    "penalty_max": (float, 0.0, math.inf, "(]"), "memory_size": (int, 1, math.inf, "[)"),
    "active_tolerance": (float, 0.0, math.inf, "[)"), "nodes": (int, 2, math.inf, "[)"),
    "seed": (int, 0, math.inf, "[)"), "lanes": (int, 0, math.inf, "[)"), "verify": (bool, None, None, ""),
}


def _check_option(name: str, value, kind, low, high, ends: str) -> None:
    """Raise `ValueError` naming the `Options` field, its value and the valid range (or type)."""
    if kind is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"Options.{name} = {value!r} must be True or False")
        return
    number = (int, np.integer) if kind is int else (int, float, np.integer, np.floating)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, number):
        raise ValueError(f"Options.{name} = {value!r} must be {'an integer' if kind is int else 'a number'}")
    above = value >= low if ends[0] == "[" else value > low
    below = value <= high if ends[1] == "]" else value < high
    if not (above and below):
        raise ValueError(f"Options.{name} = {value!r} is outside {ends[0]}{low:g}, {high:g}{ends[1]}")


# ----------------------------------------------------------------------------- start points

def _halton(index: int, base: int) -> float:
    result, fraction = 0.0, 1.0
    while index > 0:
        fraction /= base
        result += fraction * (index % base)
        index //= base
    return result


def start_points(problem: Problem, count: int, seed: int = 0) -> np.ndarray:
    """Scaled start points z in [0.05, 0.95]^3: the box centre, then a Halton sequence (bases 2, 3, 5)."""
    points = [np.full(3, 0.5)]
    k = 1 + seed
    while len(points) < count:
        points.append(np.array([0.05 + 0.9 * _halton(k, b) for b in (2, 3, 5)]))
        k += 1
    z = np.array(points[:count])
    fixed = np.asarray(problem.lower) == np.asarray(problem.upper)
    z[:, fixed] = 0.0
    return z


# ----------------------------------------------------------------------------- compiled inner solve

_KERNELS: dict[Any, Callable] = {}


def _kernel(config: ModelConfig, memory_size: int, path_length: int, one_shot: bool = False) -> Callable:
    """The jitted, vmapped inner solve for one static configuration (cached); `one_shot`: compiled
    with `cache.one_shot_compiler_options()` (`one_shot_problem`)."""
    key = (config, memory_size, path_length, one_shot)
    if key in _KERNELS:
        return _KERNELS[key]

    def solve(v0, mu, rho, active, limit_values, objective_weight, max_iter, gradient_tolerance, data):
        # optax is imported where the kernel is traced: a warm run loads the traced kernel from the
        # store and never imports it (0.12-0.17 s of every warm process).
        import optax

        lbfgs = optax.scale_by_lbfgs(memory_size=memory_size)
        dtype = v0.dtype
        data = data.replace(limit_values=limit_values)     # per lane: the epsilon rows of a Pareto front
        free = (data.upper > data.lower).astype(dtype)
        span = data.upper - data.lower

        def design(v):
            return data.lower + span * jnp.sin(v) ** 2

        state = _initial_state(v0, active, lbfgs, path_length, data, config)

        def body(s):
            trial = s["v"] + s["step"] * s["direction"]
            phi_t, g_t, gz_t, F_t, J_t, q_t, valid_t = _merit(trial, mu, rho, objective_weight, free, data, config)
            first = jnp.isinf(s["phi"])
            slope = jnp.dot(s["grad"], s["direction"])
            armijo = phi_t <= s["phi"] + 1e-4 * s["step"] * slope
            accept = first | (valid_t & armijo)

            direction, memory, gmax = _lbfgs_direction(lbfgs, s, trial, g_t, free, first)
            shrunk = _backtracked_step(s["phi"], s["step"], phi_t, slope, valid_t)
            v_scale = 1.0 + jnp.max(jnp.abs(s["v"]))
            stalled = (~accept) & (shrunk * jnp.max(jnp.abs(s["direction"])) <= 1e-14 * v_scale)

            it = jnp.where(accept, s["it"] + 1, s["it"])
            path = jnp.where(accept, s["path"].at[jnp.clip(it, 0, path_length - 1)].set(design(trial)), s["path"])

            kick, kicked_v = _kick(trial, gz_t, free, accept, valid_t, s["kicks"], max_iter)

            # No measurable progress: the step and the merit change are at round-off level.
            no_progress = (~first & (jnp.abs(phi_t - s["phi"]) <= 1e-14 * (1.0 + jnp.abs(s["phi"])))
                           & (jnp.max(jnp.abs(trial - s["v"])) <= 1e-9 * v_scale))
            exhausted = s["evals"] + 1 >= 5 * max_iter + 20   # evaluation budget of one inner solve
            done = ((accept & ~kick & ((gmax <= gradient_tolerance) | (it >= max_iter) | no_progress))
                    | stalled | exhausted)
            pick = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), new, old)
            new_v = jnp.where(kick, kicked_v, jnp.where(accept, trial, s["v"]))
            return dict(
                v=new_v, phi=jnp.where(kick, jnp.inf, jnp.where(accept, phi_t, s["phi"])),
                grad=jnp.where(kick, 0.0, jnp.where(accept, g_t, s["grad"])),
                direction=jnp.where(kick, 0.0, jnp.where(accept, direction, s["direction"])),
                step=jnp.where(kick, 0.0, jnp.where(accept, jnp.ones((), dtype), shrunk)),
                lbfgs=pick(memory, s["lbfgs"]), kicks=s["kicks"] + kick.astype(jnp.int32),
                it=it, evals=s["evals"] + 1, done=done, F=pick(F_t, s["F"]), J=pick(J_t, s["J"]),
                q=pick(q_t, s["q"]), valid=jnp.where(accept, valid_t, s["valid"]), path=path,
                gmax=jnp.where(accept, gmax, s["gmax"]))

        final = jax.lax.while_loop(lambda s: ~s["done"], body, state)
        keys = ("v", "it", "evals", "F", "J", "q", "valid", "path", "phi", "gmax")
        return {k: final[k] for k in keys}

    kernel = stored_kernel(jax.vmap(solve, in_axes=(0, 0, 0, 0, 0, None, None, None, None)), "optimizer", config,
                           (memory_size, path_length), one_shot=one_shot)
    _KERNELS[key] = kernel
    return kernel


def _merit(v, mu, rho, objective_weight, free, data, config: ModelConfig):
    """The augmented-Lagrangian merit at the angles v (z = sin^2 v, scaled design): (phi, d phi/dv,
    d phi/dz, F, J, quantities, valid), phi = w F_0 + sum(max(0, mu + rho g)^2 - mu^2) / (2 rho) over the
    limit rows g = F[1:] (Powell-Hestenes-Rockafellar, multipliers mu, penalty rho; w = objective_weight),
    over the free variables. An invalid design gets a finite bowl about z = 0.5 instead (no NaN)."""
    z = jnp.sin(v) ** 2
    F, J, q = functions_and_jacobian(z, data, config)
    g = F[1:]
    t = jnp.maximum(0.0, mu + rho * g)
    phi = objective_weight * F[0] + 0.5 * jnp.sum(t * t - mu * mu) / rho
    dz_dv = jnp.sin(2.0 * v)
    grad_z = (objective_weight * J[0] + t @ J[1:]) * free
    valid = q["valid"] & jnp.isfinite(phi) & jnp.all(jnp.isfinite(grad_z))
    offset = z - 0.5
    phi = jnp.where(valid, phi, _INVALID_MERIT + jnp.sum(offset * offset * free))
    grad_z = jnp.where(valid, grad_z, 2.0 * offset * free)
    return phi, grad_z * dz_dv, grad_z, F, J, q, valid


def _initial_state(v0, active, lbfgs, path_length: int, data, config: ModelConfig) -> dict:
    """The optimiser loop's state before its first evaluation at v0 (a lane with active False is done)."""
    dtype = v0.dtype
    F0, J0, q0 = placeholders(data, config)
    return dict(
        v=v0, phi=jnp.asarray(jnp.inf, dtype), grad=jnp.zeros_like(v0), direction=jnp.zeros_like(v0),
        step=jnp.zeros((), dtype), lbfgs=_lbfgs_init(lbfgs, v0), it=jnp.asarray(-1, jnp.int32),
        kicks=jnp.zeros((), jnp.int32),
        evals=jnp.zeros((), jnp.int32), done=~active, F=F0, J=J0, q=q0,
        valid=jnp.asarray(False), path=jnp.zeros((path_length, 3), dtype),
        gmax=jnp.asarray(jnp.inf, dtype))


def _lbfgs_direction(lbfgs, s, trial, g_t, free, first):
    """(direction, L-BFGS memory, max |g|) at an accepted trial point v (of the optimiser loop's
    state `s`): the L-BFGS direction -H g over the free variables, from fresh memory where the
    pair (v - v_prev, g - g_prev) has no curvature or the direction is not a descent one, scaled
    so that no variable moves by more than 0.5 (v is an angle: z = sin^2 v)."""
    # optax's L-BFGS mixes int32 and int64 indices: allow standard promotion inside it.
    with jax.numpy_dtype_promotion("standard"):
        scaled, memory = lbfgs.update(g_t, s["lbfgs"], trial)
        scaled_fresh, memory_fresh = lbfgs.update(g_t, lbfgs.init(trial), trial)
    ds, dy = trial - s["v"], g_t - s["grad"]
    curvature = jnp.dot(ds, dy) > 1e-12 * jnp.linalg.norm(ds) * jnp.linalg.norm(dy)
    keep = (~first) & curvature & (jnp.dot(scaled, g_t) > 0)
    direction = -jnp.where(keep, scaled, scaled_fresh) * free
    memory = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), memory, memory_fresh)
    longest = jnp.max(jnp.abs(direction))
    direction = direction * jnp.minimum(1.0, 0.5 / jnp.where(longest > 0, longest, 1.0))
    return direction, memory, jnp.max(jnp.abs(g_t))


def _backtracked_step(phi, step, phi_t, slope, valid_t):
    """The next step length after a rejected trial: the minimiser of the quadratic through phi,
    the slope and phi_t (safeguarded to [0.1, 0.5] of the step), a quarter step at an invalid point."""
    curvature_term = 2.0 * (phi_t - phi - slope * step)
    quadratic = jnp.where(curvature_term > 0,
                          -slope * step ** 2 / jnp.where(curvature_term > 0, curvature_term, 1.0),
                          0.5 * step)
    return jnp.where(valid_t, jnp.clip(quadratic, 0.1 * step, 0.5 * step), 0.25 * step)


def _kick(trial, gradient_z, free, accept, valid, kicks, max_iter):
    """(kick, v after the kick) at an accepted (`accept`), valid trial point. sin^2 has a spurious
    stationary point on each bound (dz/dv = 0): a free variable that sits on a bound while dPhi/dz
    points into the box is moved inside (z = 1e-3 from the bound) and the iteration restarts there
    (at most `_MAX_KICKS` times per solve)."""
    z_t = jnp.sin(trial) ** 2
    stuck_low = (z_t < 1e-6) & (gradient_z < -_KICK_GRADIENT)
    stuck_high = (z_t > 1.0 - 1e-6) & (gradient_z > _KICK_GRADIENT)
    stuck = (stuck_low | stuck_high) & (free > 0)
    kick = accept & valid & jnp.any(stuck) & (kicks < _MAX_KICKS) & (max_iter > 0)
    kicked_v = jnp.where(stuck_low, jnp.arcsin(jnp.sqrt(_KICK_Z)),
                         jnp.where(stuck_high, jnp.arcsin(jnp.sqrt(1.0 - _KICK_Z)), trial))
    return kick, kicked_v


def _lbfgs_init(lbfgs, params):
    with jax.numpy_dtype_promotion("standard"):
        return lbfgs.init(params)


# ----------------------------------------------------------------------------- driver

@dataclasses.dataclass
class _Lanes:
    """Host-side state of every start (numpy arrays, one row per lane)."""

    v: np.ndarray
    F: np.ndarray
    J: np.ndarray
    q: dict
    valid: np.ndarray

    def take(self, out: dict, lanes: np.ndarray) -> None:
        """Copy the kernel's results for the given (active) lanes."""
        self.v[lanes] = out["v"][lanes]
        self.F[lanes] = out["F"][lanes]
        self.J[lanes] = out["J"][lanes]
        self.valid[lanes] = out["valid"][lanes]
        for k in self.q:
            self.q[k][lanes] = out["q"][k][lanes]


def one_shot_problem(problem: Problem) -> bool:
    """True for a single-point problem (no `[vehicle]`, no `[uncertainty]`): its optimiser kernel
    compiles as a one-shot kernel (`kernel_store.StoredJit(one_shot=True)`: LLVM -O0 under the
    scripts' fast compile options, the process's options otherwise). Its optimisation runs once
    per script, 0.04-0.13 s, against 4.6-5.5 s of compilation; alternating cold
    `size_wheel.py` runs 13.1-13.2 s -> 11.4-12.3 s, warm runs unchanged (docs/performance.md).
    A mission's or a robust problem's kernel runs longer (a Pareto front, the soil samples) and
    keeps the process's options. The values-only kernel (`_value_kernel`) of a single-point problem
    is one-shot as well: a script evaluates a grid with it once, 0.01-0.05 s (size_wheel.py's figure
    did: five alternating cold runs 10.9-11.2 s -> 10.1-10.8 s, warm unchanged; its figure now uses
    the optimiser's kernel, docs/performance.md)."""
    return problem.mission is None and problem.uncertainty is None


def _padded(count: int) -> int:
    size = 1
    while size < count:
        size *= 2
    return max(size, 2)


class _Runner:
    """Calls the compiled kernel with host arrays and keeps the evaluation count."""

    def __init__(self, problem: Problem, options: Options):
        self.problem = problem
        self.options = options
        self.data, self.config = prepare(problem, 1.0, options.nodes)
        self.dtype = self.data.lower.dtype
        self.kernel = _kernel(self.config, options.memory_size, options.max_inner + 1, one_shot_problem(problem))
        self.rows = problem_rows(problem)
        self.m = len(self.rows)
        self.lanes = _padded(max(options.starts, options.lanes))
        self.real = np.arange(self.lanes) < options.starts
        self.evaluations = 0
        self.sense = problem.sense
        self.limit_values = np.broadcast_to(np.asarray(self.data.limit_values),
                                            (self.lanes, len(problem.limit_names))).copy()

    def _arguments(self, v, mu, rho, active, objective_weight, max_iter, data=None, gradient_tolerance=None,
                   limit_values=None) -> tuple:
        """The kernel's arguments of `run`, as host (NumPy) arrays: the compiled kernel takes them
        as they are, and `jnp.asarray` would dispatch a device operation per argument (a warm
        size_wheel.py makes 221 calls, 0.3 s of conversions)."""
        arr = lambda a: np.asarray(a, self.dtype)
        tolerance = self.options.gradient_tolerance if gradient_tolerance is None else gradient_tolerance
        values = self.limit_values if limit_values is None else limit_values
        return (arr(v), arr(mu), arr(rho), np.asarray(active, bool), arr(values), arr(objective_weight),
                np.asarray(max_iter, np.int32), arr(tolerance), self.data if data is None else data)

    def run(self, v, mu, rho, active, objective_weight, max_iter, data=None, gradient_tolerance=None,
            limit_values=None):
        """One inner solve on every active lane (max_iter = 0: just evaluate at v)."""
        out = self.kernel(*self._arguments(v, mu, rho, active, objective_weight, max_iter, data,
                                           gradient_tolerance, limit_values))
        out = jax.device_get(out)
        self.evaluations += int(np.asarray(out["evals"]).sum())
        return out

    def prefetch(self) -> None:
        """Start loading (or compiling) the kernel in the background (`kernel_store.StoredJit.prefetch`)."""
        self.kernel.prefetch(*self._arguments(np.zeros((self.lanes, 3)), np.zeros((self.lanes, self.m)),
                                              np.ones(self.lanes), self.real, 1.0, 0))

    def evaluate(self, v, active=None, limit_values=None):
        """One evaluation at v (no iterations, zero multipliers) on the `active` lanes (default: the real ones)."""
        active = self.real if active is None else active
        return self.run(v, np.zeros((self.lanes, self.m)), np.ones(self.lanes), active, 1.0, 0,
                        limit_values=limit_values)

    def limit_slopes(self, v_lane, limit_values_lane) -> np.ndarray:
        """dg_j/dL_k(j) of every row with respect to its own limit, by central differences of the
        compiled functions (all limits stepped at once: each row depends on its own limit only)."""
        values = np.asarray(limit_values_lane, float)
        step = _LIMIT_STEP * np.maximum(np.abs(values), 1e-2)
        lanes = np.broadcast_to(np.asarray(v_lane), (self.lanes, 3)).copy()
        limits = np.broadcast_to(values, (self.lanes, values.size)).copy()
        limits[0] += step
        limits[1] -= step
        out = self.evaluate(lanes, np.ones(self.lanes, bool), limit_values=limits)
        F = np.asarray(out["F"])
        self.evaluations -= self.lanes         # bookkeeping, not part of the optimisation's cost
        mask = np.asarray(self.data.limit_mask)[self.rows] > 0
        raw = (F[0, 1:] - F[1, 1:]) / (2.0 * step[self.rows])
        return np.where(mask, raw, 0.0)

    def phase_one(self, v, mask=None):
        """Minimise 1/2 sum_j max(0, g_j)^2 from every start; returns the kernel output and the squared violation."""
        data = self.data if mask is None else self.data.replace(
            limit_mask=jnp.asarray(mask, self.dtype) * self.data.limit_mask)
        zeros = np.zeros((self.lanes, self.m))
        ones = np.ones(self.lanes)
        out = self.run(v, zeros, ones, self.real, 0.0, self.options.max_inner, data)
        g = np.asarray(out["F"])[:, 1:]
        measure = 0.5 * np.sum(np.maximum(g, 0.0) ** 2, axis=1)
        measure = np.where(np.asarray(out["valid"]) & self.real, measure, np.inf)
        return out, measure, np.max(np.maximum(g, 0.0), axis=1, initial=0.0)


def prefetch_optimizer(problem: Problem, options: Optional[Options] = None) -> None:
    """Start loading (or exporting and compiling) the optimiser's kernel for this problem's shape in
    a background thread (`kernel_store.StoredJit.prefetch`); `warm_up` and `optimize` then wait for
    it. Asked for before a script's other prefetches, it is traced first, alone (the prefetches
    trace in the order they were asked for). Nothing happens when the kernel store is off."""
    _Runner(problem, options or Options()).prefetch()


def warm_up(problem: Problem, options: Optional[Options] = None) -> float:
    """Compile the optimiser's kernel for this problem's shape (one evaluation per start); returns seconds.

    Later `optimize` calls on problems of the same shape (sinkage model, number of slips,
    mass-model kind, number of starts, number of soil samples) reuse the compiled kernel. For a
    robust problem (with `options.verify`) it also compiles the nominal problem's kernel and the
    verification's function.
    """
    options = options or Options()
    started = time.perf_counter()
    runner = _Runner(problem, options)
    robust = problem.uncertainty is not None and options.verify
    if robust:      # the nominal solve's and the verification's kernels load beside this one
        nominal = nominal_problem(problem)
        soils, loads = draw_samples(problem.uncertainty, problem.soil, problem.load, count=1)
        _Runner(nominal, options).prefetch()
        prefetch_sample_outputs(problem, soils, loads, options.nodes)
    z = np.full((runner.lanes, 3), 0.5)
    runner.evaluate(np.arcsin(np.sqrt(z)), np.ones(runner.lanes, bool))
    if robust:                                                # the nominal solve and the verification's kernel
        warm_up(nominal, options)
        sample_outputs(problem, problem_design(problem, z[0]), soils, loads, options.nodes)
    return time.perf_counter() - started


def evaluate_designs(problem: Problem, designs, options: Optional[Options] = None,
                     progress: bool = False, kernel: str = "optimizer") -> dict[str, np.ndarray]:
    """Evaluate many designs: objective, limited quantities and feasibility on a grid.

    Designs are clipped to the bounds; fixed variables take their fixed value.

    Args:
        problem: the design problem (soil, load, slips, limits, mass model).
        designs: array (..., 3) of (D m, B m, lam -).
        options: `starts` (the optimiser kernel's batch size) and `nodes` matter.
        progress: True for a tqdm bar over the batches on stderr (two plain lines when stderr
            is not a terminal), for grids that take long (a robust problem's designs each run
            at every soil sample).
        kernel: which compiled function evaluates them.
            - "optimizer" (default): the optimiser's kernel with zero iterations, in batches of
              its `lanes` designs (the padded number of starts): no extra compilation after
              `warm_up` or `optimize`, but each design costs a value and a 3-tangent Jacobian.
            - "values": the values-only kernel of `evaluate_values`, `value_chunk(problem)`
              designs per call (`VALUE_CHUNK`; fewer for a robust problem; a smaller grid is
              padded to one call): one more kernel to compile (or load: `prefetch_values`
              starts that in the background), then about a tenth of the time per design (the
              41 x 41 grid of the default problem: 0.015 s against 0.20 s), half for a robust
              problem (its 21 x 21 grid: 4.0 s against 8.7 s).
            The two give the same values; a design is invalid in both where its values are not
            finite, and with "optimizer" also where its Jacobian is not.

    Returns:
        numpy arrays of shape (...): objective, drawbar_pull, drawbar_pull_coefficient,
        tractive_efficiency, wheel_mass, deformation, sinkage (max over slips), torque
        (max over slips), valid, status, violation (largest relative limit excess, 0 if
        none), feasible (valid and violation <= 0), and per-slip arrays (..., n_slips).
    """
    options = options or Options()
    designs = np.asarray(designs, dtype=float)
    shape, flat = designs.shape[:-1], designs.reshape(-1, 3)
    if kernel == "values":
        value_kernel, data = _value_kernel(problem, options)
        z = np.asarray(scaled_design(problem, flat), data.lower.dtype)
        F, q = _in_chunks(value_kernel, z, data, value_chunk(problem), progress, whole_chunks=True)
    elif kernel == "optimizer":
        F, q = _optimizer_rows(problem, flat, options, progress)
    else:
        raise ValueError(f"evaluate_designs: kernel = {kernel!r} must be 'optimizer' or 'values'")
    return {k: a.reshape(shape + a.shape[1:]) for k, a in _grid_quantities(problem, F, q).items()}


def _optimizer_rows(problem: Problem, flat: np.ndarray, options: Options,
                    progress: bool) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(F, quantities) of the rows of `flat` (n, 3) through the optimiser's kernel, `lanes` at a time."""
    runner = _Runner(problem, options)
    v_all = np.arcsin(np.sqrt(scaled_design(problem, flat)))
    lanes, count = runner.lanes, flat.shape[0]
    every = np.ones(lanes, bool)
    F_parts, q_parts = [], []
    for start in _batches(range(0, count, lanes), count, progress):
        v = np.zeros((lanes, 3))
        chunk = v_all[start:start + lanes]
        v[: len(chunk)] = chunk
        out = runner.evaluate(v, every)
        F_parts.append(np.asarray(out["F"])[: len(chunk)])
        q_parts.append({k: np.asarray(a)[: len(chunk)] for k, a in out["q"].items()})
    F = np.concatenate(F_parts) if F_parts else np.zeros((0, 1 + runner.m))
    q = {k: np.concatenate([p[k] for p in q_parts]) for k in (q_parts[0] if q_parts else {})}
    return F, q


def _batches(batches: range, count: int, progress: bool):
    """The batches, under a progress bar when asked."""
    if not progress:
        return batches
    from ..sensitivity import progress_bar
    return progress_bar(batches, desc=f"evaluating {count} designs", unit=" batch", leave=False)


def _grid_quantities(problem: Problem, F: np.ndarray, q: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """`evaluate_designs`' quantities of n designs from their scaled rows F (n, 1 + m) and the
    model's quantities q."""
    valid = q["valid"] & np.isfinite(F).all(axis=1)
    violation = np.maximum(F[:, 1:].max(axis=1, initial=-np.inf), 0.0)
    if problem.mission is not None:
        return dict(q, valid=valid, violation=violation, feasible=valid & (violation <= 0.0))
    return dict(
        objective=q["objective"], drawbar_pull=q["drawbar_pull"],
        drawbar_pull_coefficient=q["drawbar_pull_coefficient"], tractive_efficiency=q["tractive_efficiency"],
        wheel_mass=q["wheel_mass"], deformation=q["deformation"], sinkage=q["sinkage_per_slip"].max(axis=-1),
        torque=q["torque_per_slip"].max(axis=-1), valid=valid, status=q["status"], violation=violation,
        feasible=valid & (violation <= 0.0), sinkage_per_slip=q["sinkage_per_slip"],
        torque_per_slip=q["torque_per_slip"], drawbar_pull_per_slip=q["drawbar_pull_per_slip"],
        **{k: a for k, a in q.items() if k.startswith(("sample_", "chance_"))})


_VALUE_KERNELS: dict[Any, Callable] = {}
#: Designs per call of a value kernel: larger batches run in chunks of this many rows (the
#: last one padded), so every batch larger than this reuses one compiled shape. A robust problem's
#: call holds fewer designs (`value_chunk`).
VALUE_CHUNK = 256


def value_chunk(problem: Problem) -> int:
    """Designs per call of the problem's value kernel: `VALUE_CHUNK`, or for a robust problem (each
    design evaluated at the nominal soil and every sample) the largest power of two with at most
    `VALUE_CHUNK` model evaluations per call in all, and at least one design. At 256 designs a call
    of the robust mission's kernel (512 samples) asked for 31 GB; the robust single-point problem's
    (2048 samples) peaked at 1.3 GB."""
    if problem.uncertainty is None:
        return VALUE_CHUNK
    per_design = problem.uncertainty.samples + 1
    return 1 << max(0, (VALUE_CHUNK // per_design).bit_length() - 1)


def _value_kernel(problem: Problem, options: Options) -> tuple[Callable, Any]:
    """(kernel, data): the values-only kernel of the problem's shape (built once per shape; one-shot
    for a single-point problem, `one_shot_problem`) and the problem's traced data.
    kernel(z (n, 3), data) -> (F (n, 1 + m), quantities)."""
    data, config = prepare(problem, 1.0, options.nodes)
    one_shot = one_shot_problem(problem)
    if (config, one_shot) not in _VALUE_KERNELS:
        def one(z, d):
            F, q = scaled_functions(z, d, config)
            finite = jnp.all(jnp.isfinite(F))
            return jnp.where(jnp.isfinite(F), F, 0.0), dict(q, valid=q["valid"] & finite)
        _VALUE_KERNELS[config, one_shot] = stored_kernel(jax.vmap(one, in_axes=(0, None)), "values", config,
                                                         one_shot=one_shot)
    return _VALUE_KERNELS[config, one_shot], data


def prefetch_values(problem: Problem, options: Optional[Options] = None) -> None:
    """Start loading (or compiling) the values-only kernel of `evaluate_values` and of
    `evaluate_designs(..., kernel="values")` in a background thread, for its one call shape of
    `value_chunk(problem)` designs (`kernel_store.StoredJit.prefetch`; nothing happens when the
    exported-kernel store is off, or for a Python mass model)."""
    kernel, data = _value_kernel(problem, options or Options())
    kernel.prefetch(np.zeros((value_chunk(problem), 3), data.lower.dtype), data)


def _in_chunks(kernel: Callable, z: np.ndarray, data, chunk: int, progress: bool = False,
               whole_chunks: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """kernel(z, data) over the rows of z: in one call up to `chunk` rows (`value_chunk`), else in
    chunks of that size (the last one padded with copies of the first row, whose results are
    dropped). `whole_chunks`: pad a smaller batch to one chunk too, so that every batch size uses
    the one compiled shape (the one `prefetch_values` loads)."""
    n = len(z)
    size = chunk if whole_chunks else (min(n, chunk) or 1)   # empty: one call on no rows
    padded = np.concatenate([z, np.repeat(z[:1], -n % size, axis=0)])
    chunks = [jax.device_get(kernel(padded[start:start + size], data))
              for start in _batches(range(0, max(len(padded), 1), size), n, progress)]
    F = np.concatenate([F for F, _ in chunks])[:n]
    q = {key: np.concatenate([q[key] for _, q in chunks])[:n] for key in chunks[0][1]}
    return F, q


def evaluate_values(problem: Problem, designs, options: Optional[Options] = None) -> dict[str, np.ndarray]:
    """Values only (no Jacobian) of many designs: objective, limit rows and quantities, in one
    jitted, vmapped function (compiled once per problem shape; no optimiser kernel involved).

    For derivative-free methods (the NSGA-II comparison of `experiments/pareto_vs_nsga2.py`):
    each design costs one model evaluation without the three forward-mode tangents.

    Args:
        problem: the design problem. designs: (n, 3) of (D m, B m, lam -), clipped to the bounds.
        options: only `nodes` matters.

    Returns:
        numpy arrays over the n designs: `objective` (SI), `constraints` (n, m) the rows g_j <= 0
        (-1 where a limit is not set), `valid`, `feasible` (valid and every g_j <= 0) and the
        quantities of `evaluate_designs`.
    """
    kernel, data = _value_kernel(problem, options or Options())
    z = scaled_design(problem, np.asarray(designs, float).reshape(-1, 3))
    F, q = _in_chunks(kernel, np.asarray(z, data.lower.dtype), data, value_chunk(problem))
    constraints = F[:, 1:]
    feasible = q["valid"] & np.all(constraints <= 0.0, axis=1)
    return dict(q, constraints=constraints, feasible=feasible)


def optimize(problem: Problem, options: Optional[Options] = None,
             progress: bool | Callable[[dict], None] = False) -> DesignResult:
    """Find the design that maximises the problem's objective within its bounds and limits.

    Args:
        problem: the `Problem` (see `load_problem`).
        options: `Options` (starts, tolerances); defaults when None.
        progress: True for a tqdm bar on stderr (two plain lines when stderr is not a terminal),
            or a callable receiving a dict per iteration: ``phase``, ``iteration``, ``objective``
            (the best feasible lane's, display units), ``violation`` (the smallest limit excess
            among the lanes), ``converged`` (lanes converged) and ``solve`` (which solve: "sizing",
            or in `pareto_front` the extreme or the interior points).

    Returns:
        A `DesignResult`: the best feasible design of all starts with its KKT residuals,
        active limits and multipliers, or (for an infeasible problem) the limits that cannot
        be met together and the least-violating design. Never raises for an infeasible or
        unrepresentable problem.
    """
    return _optimize_problem(problem, options, progress, "sizing")


def _optimize_problem(problem: Problem, options: Optional[Options], progress, label: str,
                      stacklevel: int = 3) -> DesignResult:
    """`optimize`, its progress bar labelled `label` (a Pareto front's extremes say which one they are).
    `stacklevel`: the float32 warning's, counted from here to the user's call (3: through `optimize`)."""
    options = options or Options()
    if jnp.result_type(float) != jnp.float64:
        warnings.warn("flexwheel_jax.design runs in float32 (jax_enable_x64 is off): the KKT and "
                      "feasibility tolerances are loosened to 1e-3 / 1e-4 (enable float64 for 1e-6 / 1e-7)",
                      stacklevel=stacklevel)
    options = working_options(options)
    started = time.perf_counter()
    runner = _Runner(problem, options)
    bar = _Progress(progress, label=label)
    try:
        result = _optimize(problem, options, runner, bar, started)
    finally:
        bar.close()
    if problem.uncertainty is not None and options.verify:
        _verify(problem, result, options)
    return result


def working_options(options: Options) -> Options:
    """The options a solve runs with: as given in float64; in float32 (`jax_enable_x64` off) the
    KKT, feasibility, gradient and activity tolerances loosened to what float32 can resolve."""
    if jnp.result_type(float) == jnp.float64:
        return options
    return options.replace(kkt_tolerance=max(options.kkt_tolerance, 1e-3),
                           feasibility_tolerance=max(options.feasibility_tolerance, 1e-4),
                           report_feasibility_tolerance=max(options.report_feasibility_tolerance, 1e-4),
                           gradient_tolerance=max(options.gradient_tolerance, 1e-5),
                           active_tolerance=max(options.active_tolerance, 1e-3))


def _verify(problem: Problem, result: DesignResult, options: Options) -> None:
    """Add the fresh-sample verification of the result and of the nominal optimum to `result.robust`."""
    if result.status == "no valid design":
        result.robust["verification"] = "skipped: no valid design"
        return
    nominal = optimize(nominal_problem(problem), options.replace(verify=False))
    checked = verify(problem, result.design, nominal.design, options.nodes)
    result.robust_samples = checked.pop("samples")
    result.robust.update(checked, nominal_design=dict(design=nominal.design.tolist(), status=nominal.status,
                                                      objective=nominal.objective, wall_time=nominal.wall_time,
                                                      active_limits=nominal.active_limits))


def _optimize(problem, options, runner, bar, started, z0=None, per_lane=False):
    """The multi-start solve; with `per_lane` every lane is its own problem (its own limit values,
    a Pareto front's epsilon) and a list of one result per real lane is returned."""
    lanes, m = runner.lanes, runner.m
    if z0 is None:
        z0 = np.zeros((lanes, 3))
        z0[: options.starts] = start_points(problem, options.starts, options.seed)
        z0[options.starts:] = z0[0]
    v = np.arcsin(np.sqrt(z0))

    # Objective scale S from the starts (one evaluation each).
    out = runner.evaluate(v)
    valid0 = np.asarray(out["valid"]) & runner.real
    if not valid0.any():
        return _build_invalid_result(problem, out, runner, options, time.perf_counter() - started)
    objective0 = -np.asarray(out["F"])[:, 0]          # sense x objective (S = 1 here)
    scale = float(np.max(np.abs(objective0[valid0])))
    scale = scale if scale > 0 else 1.0
    runner.data = runner.data.replace(objective_scale=jnp.asarray(scale, runner.dtype))
    shown = lambda value: display_objective(problem, runner.sense * value)[0]    # display units
    bar.update(dict(phase="start", iteration=0, objective=shown(float(np.max(objective0[valid0]))),
                    violation=float("nan"), converged=0))

    paths = [[problem_design(problem, z0[k])] for k in range(lanes)]

    # Phase 1: reach the feasible set from every start (or prove that no start can).
    if np.asarray(runner.data.limit_mask).any():
        out, measure, excess = runner.phase_one(v)
        for k in range(lanes):
            paths[k].extend(np.asarray(out["path"][k][1:int(out["it"][k]) + 1]))
        bar.update(dict(phase="phase 1", iteration=0, objective=float("nan"),
                        violation=float(np.min(excess[runner.real])), converged=0))
        if not per_lane and not np.any((excess <= options.feasibility_tolerance) & np.isfinite(measure)):
            if not np.isfinite(measure).any():
                return _build_invalid_result(problem, out, runner, options, time.perf_counter() - started)
            return _infeasible(problem, options, runner, out, measure, v, started)
        v = np.asarray(out["v"])

    state = _Lanes(v=v.copy(), F=np.zeros((lanes, 1 + m)), J=np.zeros((lanes, 1 + m, 3)),
                   q={k: np.array(a) for k, a in out["q"].items()}, valid=np.zeros(lanes, bool))
    mu = np.zeros((lanes, m))
    rho = np.full(lanes, options.penalty_initial)
    previous_excess = np.full(lanes, np.inf)
    active = runner.real.copy()
    inner_iterations = np.zeros(lanes, int)
    kkt = dict(stationarity=np.full(lanes, np.inf), feasibility=np.full(lanes, np.inf),
               complementarity=np.full(lanes, np.inf))
    converged = np.zeros(lanes, bool)
    outer = 0
    for outer in range(1, options.max_outer + 1):
        inner_tolerance = max(options.gradient_tolerance, options.inner_tolerance_initial * 0.1 ** (outer - 1))
        out = runner.run(state.v, mu, rho, active & runner.real, 1.0, options.max_inner,
                         gradient_tolerance=inner_tolerance)
        state.take(out, active)
        for k in np.flatnonzero(active):
            count = int(out["it"][k]) + 1
            paths[k].extend(np.asarray(out["path"][k][1:count]))
            inner_iterations[k] += max(count - 1, 0)
        mu, rho, kkt, converged, previous_excess = _outer_update(state, mu, rho, active, previous_excess, kkt,
                                                                 runner, options)
        excess = kkt["feasibility"]
        active = runner.real & ~converged
        objective = -state.F[:, 0] * scale
        feasible = state.valid & (excess <= options.report_feasibility_tolerance) & runner.real
        bar.update(dict(phase="augmented Lagrangian", iteration=outer,
                        objective=shown(float(np.max(objective[feasible]))) if feasible.any() else float("nan"),
                        violation=float(np.min(excess[runner.real])), converged=int(converged.sum())))
        if not active.any():
            break

    build = lambda lane: _build_result(
        problem, options, runner=runner, state=state, mu=mu, rho=rho, kkt=kkt, converged=converged, scale=scale,
        paths=paths, outer_iterations=outer, inner_iterations=inner_iterations, starts=z0,
        wall_time=time.perf_counter() - started, lane=lane)
    if per_lane:
        return [build(k) for k in np.flatnonzero(runner.real)]
    return build(None)


def _outer_update(state, mu, rho, active, previous_excess, kkt, runner, options):
    """The augmented Lagrangian's update after the inner solves of the `active` lanes: multipliers
    mu <- max(0, mu + rho g) (g = the limit rows F[1:]) and KKT residuals (`kkt_residuals`) of those
    lanes; converged: valid, stationarity and complementarity within `kkt_tolerance`, limits within
    `feasibility_tolerance`; the penalty rho grows by `penalty_growth` (up to `penalty_max`) where the
    limits' excess fell by less than 4x. Returns (mu, rho, kkt, converged, previous_excess)."""
    mu = np.where(active[:, None], np.maximum(0.0, mu + rho[:, None] * state.F[:, 1:]), mu)
    residuals = kkt_residuals(state.v, state.F, state.J, mu, runner.data)
    kkt = {name: np.where(active, residuals[name], value) for name, value in kkt.items()}
    excess = kkt["feasibility"]
    converged = (state.valid & (kkt["stationarity"] <= options.kkt_tolerance)
                 & (excess <= options.feasibility_tolerance)
                 & (kkt["complementarity"] <= options.kkt_tolerance) & runner.real)
    rho = _grown_penalty(rho, active, excess, previous_excess, options)
    return mu, rho, kkt, converged, np.where(active, excess, previous_excess)


def _grown_penalty(rho, active, excess, previous_excess, options: Options):
    """The penalty after an outer iteration: rho x `penalty_growth`, at most `penalty_max`, on the
    `active` lanes whose limits' excess fell by less than 4x since the previous iteration; the other
    lanes keep theirs (the usual augmented-Lagrangian schedule: Nocedal & Wright, Numerical
    Optimization, 2nd ed., section 17.4)."""
    slow = excess > 0.25 * previous_excess
    return np.where(active & slow, np.minimum(rho * options.penalty_growth, options.penalty_max), rho)


def _tractions_per_evaluation(problem: Problem) -> int:
    """Traction evaluations behind one design evaluation: one per slip; for a mission, per condition the
    slip scan, about 2 root steps (from the cubic start of `vehicle._inverse_cubic_guess`), the root and
    the slip-limit check, plus as many for gradeability; times (1 + samples) for a robust problem (the
    nominal soil and every sample)."""
    samples = 0 if problem.uncertainty is None else problem.uncertainty.samples
    if problem.mission is None:
        return len(problem.slips) * (1 + samples)
    from ..vehicle import SCAN_POINTS
    return (len(problem.mission.conditions) + 1) * (SCAN_POINTS + 4) * (1 + samples)


def problem_design(problem: Problem, z) -> np.ndarray:
    """Physical design x = lower + (upper - lower) z (m, m, -)."""
    lower, upper = np.asarray(problem.lower), np.asarray(problem.upper)
    return lower + (upper - lower) * np.asarray(z)


def scaled_design(problem: Problem, x) -> np.ndarray:
    """The inverse of `problem_design`: z in [0, 1]^3 of designs x (..., 3), clipped to the bounds;
    fixed variables get z = 0."""
    lower, upper = np.asarray(problem.lower), np.asarray(problem.upper)
    span = np.where(upper > lower, upper - lower, 1.0)
    return np.clip((np.asarray(x) - lower) / span, 0.0, 1.0) * (upper > lower)


def kkt_residuals(v, F, J, mu, data) -> dict[str, np.ndarray]:
    """Scaled KKT residuals per lane: projected stationarity of L = f + mu.g, feasibility, complementarity."""
    z = np.sin(v) ** 2
    free = np.asarray(data.upper) > np.asarray(data.lower)
    grad = J[:, 0, :] + np.einsum("lj,ljk->lk", mu, J[:, 1:, :])
    projected = np.abs(z - np.clip(z - grad, 0.0, 1.0)) * free
    g = F[:, 1:]
    excess = np.max(np.maximum(g, 0.0), axis=1, initial=0.0)
    complementarity = np.max(np.abs(mu * g), axis=1, initial=0.0)
    return dict(stationarity=projected.max(axis=1), feasibility=excess, complementarity=complementarity)


def _infeasible(problem, options, runner, out, measure, v, started):
    """Name the minimal sets of limits that cannot be met together; keep the least-violating design."""
    names = problem.limit_names
    enabled = [k for k, name in enumerate(names) if problem.limit_value(name) is not None]
    conflicts: list[tuple[tuple[int, ...], float]] = []
    # Every design evaluated with all limits on proves each subset of limits it meets feasible,
    # without a solve: the phase-1 end points, then the end points of every feasible subset solve.
    witnesses = [_limit_rows_of_valid_lanes(out, runner)]
    for size in range(1, min(len(enabled), _MAX_CONFLICT_SIZE + 1)):
        for subset in itertools.combinations(enabled, size):
            if any(set(bad) <= set(subset) for bad, _ in conflicts):
                continue  # a superset of a conflict is not minimal
            if _met_by_a_witness(subset, witnesses, runner.rows, options.feasibility_tolerance):
                continue
            mask = np.zeros(len(names))
            mask[list(subset)] = 1.0
            sub_out, sub_measure, sub_excess = runner.phase_one(v, mask)
            reachable = np.isfinite(sub_measure)
            if not np.any((sub_excess <= options.feasibility_tolerance) & reachable):
                conflicts.append((subset, float(np.min(sub_excess[reachable]))))
            else:
                witnesses.append(_limit_rows_of_valid_lanes(runner.evaluate(np.asarray(sub_out["v"])), runner))
    if not conflicts:  # every proper subset can be met: only all of them together cannot
        excess = np.max(np.maximum(np.asarray(out["F"])[:, 1:], 0.0), axis=1)
        conflicts.append((tuple(enabled), float(np.min(excess[np.isfinite(measure)]))))
    named = [dict(limits=[names[k] for k in subset], smallest_excess=excess) for subset, excess in conflicts]
    return _build_infeasible_result(problem, options, runner=runner, out=out, measure=measure, v0=v,
                                   conflicts=named, wall_time=time.perf_counter() - started)


def _limit_rows_of_valid_lanes(out: dict, runner: _Runner) -> np.ndarray:
    """Constraint rows g (lanes, m) of the valid real lanes of a kernel output evaluated with every limit on."""
    keep = np.asarray(out["valid"]) & runner.real
    return np.asarray(out["F"])[keep, 1:]


def _met_by_a_witness(subset, witnesses, rows, tolerance) -> bool:
    """True when some witness design meets every limit of `subset` (indices into limit_names; `rows`
    maps each constraint row to its limit) to `tolerance`: the subset is then feasible."""
    columns = np.isin(rows, subset)
    return any(bool(np.any(np.all(g[:, columns] <= tolerance, axis=1))) for g in witnesses)


class _Progress:
    """tqdm bar on `file` (progress=True; plain lines when `file` is not a terminal), a user callback, or nothing.

    `label`: the bar's name. `points`: the lanes are that many separate problems (a Pareto front's
    epsilon points), not starts of one: the bar then counts converged points out of them and shows
    no best objective (the lanes' objectives are not comparable)."""

    def __init__(self, progress, file=None, label: str = "sizing", points: Optional[int] = None):
        self.callback = progress if callable(progress) else None
        self.bar, self.points, self.label = None, points, label
        if progress is True:
            from ..sensitivity import progress_bar
            self.bar = progress_bar(desc=label, unit=" iteration", file=file, leave=False)

    def update(self, info: dict) -> None:
        if self.callback is not None:
            self.callback(dict(info, solve=self.label))
        if self.bar is not None:
            violation = "-" if not math.isfinite(info["violation"]) else f"{info['violation']:.1e}"
            if self.points is None:
                best = "-" if not math.isfinite(info["objective"]) else f"{info['objective']:.6g}"
                words = f"best feasible {best}, smallest violation {violation}, converged starts {info['converged']}"
            else:
                words = f"smallest violation {violation}, converged points {info['converged']} of {self.points}"
            self.bar.set_postfix_str(f"{info['phase']}: {words}")
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ----------------------------------------------------------------------------- results

def _quantities(q: dict, lane: int) -> dict:
    return {k: np.asarray(v)[lane] for k, v in q.items()}


def _limit_table(problem: Problem, F_lane, mu_lane, rows, scale, tolerance, slopes=None) -> tuple[dict, list, dict]:
    """Per named limit: its value, slack, activity and multiplier d objective*/d limit (SI units).

    `slopes` holds dg_j/dL_k of each row j with respect to its own limit (`_Runner.limit_slopes`);
    the multiplier is -sense S sum_j mu_j dg_j/dL_k (module docstring of `report`).
    """
    g = np.asarray(F_lane)[1:]
    multipliers = (limit_multipliers(mu_lane, rows, problem, scale, slopes)
                   if mu_lane is not None and slopes is not None else {})
    table, active = {}, []
    for k, name in enumerate(problem.limit_names):
        limit = problem.limit_value(name)
        if limit is None:
            continue
        excess = float(np.max(g[rows == k]))
        is_active = excess >= -tolerance
        if is_active:
            active.append(name)
        table[name] = dict(limit=limit, value=limit_quantity(problem, name, limit, excess),
                           slack=-excess, active=bool(is_active), unit=LIMIT_UNITS[limit_kind(name)],
                           multiplier=multipliers.get(name, math.nan), violated=bool(excess > 1e-6),
                           lower=is_lower_limit(name))
        if name.startswith("chance["):
            table[name]["probability"] = problem.chance_probability(name)
    return table, active, multipliers


def _common_fields(problem: Problem, x, q: dict) -> dict:
    if problem.mission is not None:
        return dict(mission_fields(problem, x, q), robust=robust_fields(problem, q))
    return dict(robust=robust_fields(problem, q),
        diameter=float(x[0]), width=float(x[1]), lam=float(x[2]), objective=float(q["objective"]),
        drawbar_pull=float(q["drawbar_pull"]), wheel_mass=float(q["wheel_mass"]),
        sinkage=float(np.max(q["sinkage_per_slip"])), deformation=float(q["deformation"]),
        torque=float(np.max(q["torque_per_slip"])),
        drawbar_pull_coefficient=float(q["drawbar_pull_coefficient"]),
        tractive_efficiency=float(q["tractive_efficiency"]),
        objective_name=problem.objective, objective_unit=OBJECTIVE_UNITS[problem.objective],
        per_slip=dict(slip=list(problem.slips), drawbar_pull=np.asarray(q["drawbar_pull_per_slip"]).tolist(),
                      sinkage=np.asarray(q["sinkage_per_slip"]).tolist(),
                      torque=np.asarray(q["torque_per_slip"]).tolist(),
                      bulldozing_resistance=np.asarray(q["bulldozing_resistance_per_slip"]).tolist(),
                      tractive_efficiency=np.asarray(q["efficiency_per_slip"]).tolist()),
        problem=problem)


def _best_lane(objective, feasible, converged, excess, usable) -> int:
    """The best feasible lane (sense x objective largest; among 1e-9 near-ties a converged one),
    else the least-violating usable lane."""
    if feasible.any():
        best_value = np.max(objective[feasible])
        near = feasible & (objective >= best_value - 1e-9 * abs(best_value))
        pool = near & converged if (near & converged).any() else near
        return int(np.flatnonzero(pool)[np.argmax(objective[pool])])
    return int(np.argmin(np.where(usable, excess, np.inf)))


def _build_result(problem, options, *, runner, state, mu, rho, kkt, converged, scale, paths,
                  outer_iterations, inner_iterations, starts, wall_time, lane=None) -> DesignResult:
    real = runner.real
    objective = -state.F[:, 0] * scale          # sense x objective
    excess = kkt["feasibility"]
    feasible = state.valid & (excess <= options.report_feasibility_tolerance) & real
    if lane is None:
        lane = _best_lane(objective, feasible, converged, excess, real & state.valid)
    else:                        # a lane with its own limit values (a Pareto front's epsilon)
        names = problem.limit_names
        problem = problem.replace(limits={n: float(runner.limit_values[lane][names.index(n)]) for n in problem.limits})
    z = np.sin(state.v[lane]) ** 2
    x = problem_design(problem, z)
    q = _quantities(state.q, lane)
    rows = runner.rows
    slopes = runner.limit_slopes(state.v[lane], runner.limit_values[lane])
    table, active, multipliers = _limit_table(problem, state.F[lane], mu[lane], rows, scale,
                                              options.active_tolerance, slopes)
    grad_z = state.J[lane, 0] + mu[lane] @ state.J[lane, 1:]
    bounds_active, bound_values = bound_multipliers(grad_z, z, problem, scale)
    is_feasible = bool(feasible[lane])
    is_converged = bool(converged[lane])
    if is_feasible and is_converged:
        status = "optimal"
        value, unit = display_objective(problem, float(q["objective"]))
        message = (f"optimum found: {problem.statistic_label} = {value:.6g} {unit}; "
                   f"active limits: {', '.join(active) or 'none'}")
    elif is_feasible:
        status = "feasible, not converged"
        message = (f"best feasible design after {outer_iterations} iterations; the KKT tolerance was not met "
                   f"(stationarity {kkt['stationarity'][lane]:.1e})")
    else:
        status = "infeasible"
        message = "no start ended feasible although phase 1 found a feasible design; the least-violating end point is shown"
    start_rows = []
    for k in np.flatnonzero(real):
        start_rows.append(dict(start=problem_design(problem, starts[k]).tolist(),
                               end=problem_design(problem, np.sin(state.v[k]) ** 2).tolist(),
                               objective=display_objective(problem, runner.sense * float(objective[k]))[0],
                               feasible=bool(feasible[k]),
                               converged=bool(converged[k]), violation=float(excess[k]),
                               valid=bool(state.valid[k])))
    return DesignResult(
        **_common_fields(problem, x, q), feasible=is_feasible, active_limits=active,
        multipliers=multipliers, iterations=int(outer_iterations), evaluations=int(runner.evaluations),
        status=status, message=message, limits=table, active_bounds=bounds_active,
        bound_multipliers=bound_values,
        multiplier_sentences=multiplier_sentences(problem, multipliers, active, bound_values),
        kkt=dict(stationarity=float(kkt["stationarity"][lane]), feasibility=float(excess[lane]),
                 complementarity=float(kkt["complementarity"][lane]), kkt_tolerance=options.kkt_tolerance,
                 feasibility_tolerance=options.feasibility_tolerance, penalty=float(rho[lane]),
                 row_multipliers=np.asarray(mu[lane]).tolist(), objective_scale=scale),
        converged=is_converged, inner_iterations=int(inner_iterations[lane]),
        traction_evaluations=int(runner.evaluations) * _tractions_per_evaluation(problem), starts=start_rows,
        path=np.asarray(paths[lane]), wall_time=wall_time)


def _build_infeasible_result(problem, options, *, runner, out, measure, v0, conflicts, wall_time) -> DesignResult:
    lane = int(np.argmin(measure))
    v = np.asarray(out["v"])[lane]
    x = problem_design(problem, np.sin(v) ** 2)
    q = _quantities(out["q"], lane)
    table, _, _ = _limit_table(problem, np.asarray(out["F"])[lane], None, runner.rows, 1.0,
                               options.active_tolerance)
    violated = [name for name, info in table.items() if info["violated"]]
    F_all = np.asarray(out["F"])
    start_rows = [dict(start=problem_design(problem, np.sin(v0[k]) ** 2).tolist(),
                       end=problem_design(problem, np.sin(np.asarray(out["v"])[k]) ** 2).tolist(),
                       objective=display_objective(problem, -runner.sense * float(F_all[k, 0])
                                                  * float(runner.data.objective_scale))[0],
                       feasible=False, converged=False,
                       violation=float(np.max(np.maximum(F_all[k, 1:], 0.0))), valid=bool(np.isfinite(measure[k])))
                  for k in np.flatnonzero(runner.real)]
    words = []
    for conflict in conflicts:
        names = conflict["limits"]
        text = " and ".join(limit_words(problem, n) for n in names)
        if len(names) == 1:
            text += _smallest_words(problem, names[0], conflict["smallest_excess"])
        words.append(text)
    message = ("infeasible: no design within the bounds meets the limits; cannot be met together: "
               + "; ".join(words) + ". The least-violating design is shown (violated: "
               + ", ".join(f"{n} {table[n]['value']:.4g} > {table[n]['limit']:g} {LIMIT_UNITS[n]}"
                           if n in LIMITS else limit_words(problem, n) for n in violated) + ").")
    return DesignResult(
        **_common_fields(problem, x, q), feasible=False, active_limits=[], multipliers={},
        iterations=0, evaluations=int(runner.evaluations), status="infeasible", message=message,
        limits=table, conflicts=conflicts, converged=False, starts=start_rows,
        traction_evaluations=int(runner.evaluations) * _tractions_per_evaluation(problem),
        path=np.asarray(out["path"][lane][: int(out["it"][lane]) + 1]), wall_time=wall_time,
        violated_limits=violated)


def _smallest_words(problem: Problem, name: str, excess: float) -> str:
    """" (the smallest sinkage within the bounds is 0.05 m)" for a single unreachable upper limit; for a
    chance limit the smallest quantile at its probability (design samples, smoothed); else ""."""
    kind = limit_kind(name)
    if name.startswith("chance[") and kind not in CHANCE_LOWER:
        value, probability = problem.chance[kind]
        unit, factor = display_unit(kind)
        return (f" (the smallest {1 - probability:g} quantile of {kind} within the bounds is "
                f"{value * (1.0 + excess) * factor:.4g} {unit} on the design samples, smoothed)")
    if name in LIMIT_UNITS and name not in LOWER_LIMITS:
        unit, factor = display_unit(name)
        return f" (the smallest {name} within the bounds is {problem.limits[name] * (1.0 + excess) * factor:.4g} {unit})"
    return ""


def _build_invalid_result(problem, out, runner, options, wall_time) -> DesignResult:
    from .. import status as st
    codes = np.asarray(out["q"]["status"])[runner.real]
    combined = int(np.bitwise_or.reduce(codes)) if codes.size else 0
    reasons = "; ".join(st.describe(combined)) or "non-finite model output"
    x = problem_design(problem, np.sin(np.asarray(out["v"])[0]) ** 2)
    q = _quantities(out["q"], 0)
    message = (f"no valid design: the model cannot represent the designs tried within the bounds "
               f"({reasons}). Check the load, the soil and the bounds.")
    fields = _common_fields(problem, x, q)
    for key in ("objective", "drawbar_pull", "wheel_mass", "sinkage", "deformation", "torque",
                "drawbar_pull_coefficient", "tractive_efficiency"):
        if key != "wheel_mass":
            fields[key] = math.nan
    return DesignResult(**fields, feasible=False, active_limits=[], multipliers={}, iterations=0,
                        evaluations=int(runner.evaluations), status="no valid design", message=message,
                        traction_evaluations=int(runner.evaluations) * _tractions_per_evaluation(problem),
                        path=np.asarray([x]), wall_time=wall_time)
