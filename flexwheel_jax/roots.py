"""Scalar root finding with implicit differentiation, usable under `jit` and `vmap`.

`refined_root` solves a cheaper approximation of the residual first and finishes with one
Newton step of the full one (the Wong–Reece balance, the equilibrium sinkage).

The forward solve is a bracketed, safeguarded Newton iteration (Newton steps that leave
the bracket fall back to bisection; it stops when the Newton step falls to `rtol` of x). Derivatives never flow through the iterations:
`jax.lax.custom_root` applies the implicit function theorem at the solution,

    dx*/dp = -(dF/dx)^-1 dF/dp     at F(x*, p) = 0,

for both forward (`jvp`/`jacfwd`) and reverse (`grad`/`vjp`) mode.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

__all__ = ["RootInfo", "exact_derivatives", "increasing_root", "refined_root", "refined_root_values"]


class RootInfo(NamedTuple):
    """Diagnostics of a root solve (per lane).

    Attributes:
        bracketed: the residual changes sign on [lower, upper] (a root exists there).
        converged: the step fell below the tolerance within `max_steps`.
        steps: Newton/bisection steps taken.
    """

    bracketed: Bool[Array, ""]
    converged: Bool[Array, ""]
    steps: Int[Array, ""]


def _tangent_solve(g, y):
    """The implicit-function step dx = y / (dF/dx) of a scalar root (`custom_root`'s tangent solve).

    Invalid lanes (no root) may have a zero slope: their tangents are kept finite.
    """
    slope = g(jnp.ones_like(y))
    return y / jnp.where(jnp.abs(slope) > 0, slope, 1.0)


def increasing_root(
    residual: Callable[[Array], Array],
    lower: Float[Array, ""],
    upper: Float[Array, ""],
    guess: Float[Array, ""],
    *,
    rtol: float | None = None,
    atol: float | None = None,
    ftol: float | None = None,
    start_at_upper: bool = False,
    check_upper: bool = True,
    max_steps: int = 64,
) -> tuple[Float[Array, ""], RootInfo]:
    """Root x* in (lower, upper] of a residual that is negative at `lower` and positive at `upper`.

    Args:
        residual: scalar function F(x); it may close over traced parameters, which are
            the quantities differentiated through (implicitly).
        lower: bracket end where F < 0 (not evaluated; the caller guarantees the sign).
        upper: bracket end; if F(upper) < 0 there is no root and `info.bracketed` is False
            (the returned x is then `upper`, a finite placeholder).
        guess: starting point, clipped into the bracket.
        rtol: relative step tolerance; default 32 machine epsilons of the dtype.
        atol: absolute step tolerance (default 0): converged when the step is below
            max(rtol |x|, atol). For x = log(y) pass atol = rtol (a relative tolerance on y).
        ftol: residual tolerance (default 0): also converged when |F(x)| <= ftol, for a
            normalised residual whose rounding floor (a few epsilons) would otherwise keep
            the Newton step above `rtol` |x| (small x, moderate slope).
        start_at_upper: start the iteration at `upper` instead of `guess` (static). The
            first Newton evaluation then doubles as the bracket check, which saves one
            residual evaluation (and its compiled kernels) when upper is a good start.
        check_upper: evaluate F(upper) before iterating (static, default). With False the
            bracket is decided from the iterates instead (a root was found where some iterate
            had F >= 0 or the Newton step fell below the tolerance; without a root the
            bisection runs up to `upper` with F < 0): one residual evaluation less when the
            guess is good and a root usually exists.
        max_steps: iteration cap (static).

    Returns:
        The root (differentiable through `custom_root`) and a `RootInfo`.
    """
    dtype = jnp.result_type(guess)
    eps = jnp.finfo(dtype).eps
    tol = 32 * eps if rtol is None else rtol
    abs_tol = 0.0 if atol is None else atol
    f_tol = 0.0 if ftol is None else ftol
    lower = jax.lax.stop_gradient(jnp.asarray(lower, dtype))
    upper = jax.lax.stop_gradient(jnp.asarray(upper, dtype))
    guess = jax.lax.stop_gradient(jnp.asarray(guess, dtype))

    def solve(f, x0):
        width = upper - lower
        if start_at_upper:
            x0, bracketed = upper, jnp.ones(jnp.shape(upper), bool)      # decided at the first step
        elif check_upper:
            bracketed = f(upper) >= 0
            x0 = jnp.clip(x0, lower + 1e-6 * width, upper)
        else:
            bracketed = jnp.ones(jnp.shape(upper), bool)                 # decided from the iterates
            x0 = jnp.clip(x0, lower + 1e-6 * width, upper)

        def cond(state):
            x, lo, hi, steps, done, bracketed, found = state
            return (~done) & (steps < max_steps)

        def body(state):
            x, lo, hi, steps, done, bracketed, found = state
            fx, dfx = jax.jvp(f, (x,), (jnp.ones_like(x),))
            if start_at_upper:
                bracketed = jnp.where(steps == 0, fx >= 0, bracketed)
            lo = jnp.where(fx < 0, x, lo)
            hi = jnp.where(fx < 0, hi, x)
            step = fx / jnp.where(dfx > 0, dfx, 1.0)
            newton = x - step
            # A Newton step at the rounding level of x means x is the root: accept it (testing
            # it against the bracket instead would bisect away from a converged iterate).
            small = (dfx > 0) & ((jnp.abs(step) <= jnp.maximum(tol * jnp.abs(x), abs_tol)) | (jnp.abs(fx) <= f_tol))
            ok = (dfx > 0) & (newton >= lo) & (newton <= hi)
            x_new = jnp.where(ok | small, newton, 0.5 * (lo + hi))
            done = (fx == 0) | small | (hi - lo <= jnp.maximum(tol * jnp.abs(hi), abs_tol)) | ~bracketed
            x_new = jnp.where(fx == 0, x, x_new)
            found = found | (fx >= 0) | small
            return x_new, lo, hi, steps + 1, done, bracketed, found

        state = (x0, lower, upper, jnp.zeros((), jnp.int32), ~bracketed, bracketed, jnp.zeros_like(bracketed))
        x, _, _, steps, done, bracketed, found = jax.lax.while_loop(cond, body, state)
        if not (start_at_upper or check_upper):
            bracketed = found
        x = jnp.where(bracketed, x, upper)
        # Auxiliary outputs travel as floats: custom_root's JVP rule gives aux a float tangent.
        aux = jnp.stack([bracketed.astype(dtype), (done & bracketed).astype(dtype), steps.astype(dtype)])
        return x, aux

    root, aux = jax.lax.custom_root(residual, guess, solve, _tangent_solve, has_aux=True)
    return root, _info(jax.lax.stop_gradient(aux))


def refined_root(
    residual: Callable[[Array], Array],
    coarse_residual: Callable[[Array], Array],
    lower: Float[Array, ""],
    upper: Float[Array, ""],
    guess: Float[Array, ""],
    *,
    coarse_rtol: float = 0.0,
    coarse_atol: float = 0.0,
) -> tuple[Float[Array, ""], RootInfo]:
    """Root of `residual` from the root of a cheaper `coarse_residual` and one Newton step.

    `coarse_residual` approximates `residual` (the same equation on a coarser quadrature rule,
    say); its root is found by `increasing_root` (bracket decided from the iterates), which stops
    once the Newton step falls below max(coarse_rtol |x|, coarse_atol): with quadratic
    convergence the accepted iterate is then exact to about the square of that. One Newton
    step of `residual` from there removes the difference between the two roots (the coarse
    rule's error) to second order. The derivative is the implicit-function one of
    `residual`'s root (`jax.lax.custom_root`); the iterations are never differentiated.

    Args:
        residual, coarse_residual: increasing scalar functions, negative at `lower`.
        lower, upper, guess: bracket and start (as for `increasing_root`).
        coarse_rtol, coarse_atol: stopping step of the coarse iterations (relative, absolute).

    Returns:
        The root and a `RootInfo`: bracketed (the coarse solve found a root and the full
        residual's Newton step from it stays within `upper`), converged and steps (of the
        coarse iterations). Callers check the final residual where they need to (a coarse
        residual too far from the fine one leaves it above its rounding level).
    """
    dtype = jnp.result_type(guess)
    lower, upper, guess = (jax.lax.stop_gradient(jnp.asarray(a, dtype)) for a in (lower, upper, guess))

    def solve(f, x0):
        root, _, aux = _coarse_then_newton(lambda x: (f(x), ()), coarse_residual, lower, upper, x0,
                                           coarse_rtol, coarse_atol)
        return root, aux

    root, aux = jax.lax.custom_root(residual, guess, solve, _tangent_solve, has_aux=True)
    return root, _info(jax.lax.stop_gradient(aux))


def refined_root_values(
    residual_and_values: Callable[[Array], tuple[Array, object]],
    coarse_residual: Callable[[Array], Array],
    lower: Float[Array, ""],
    upper: Float[Array, ""],
    guess: Float[Array, ""],
    *,
    linearised: bool = True,
    coarse_rtol: float = 0.0,
    coarse_atol: float = 0.0,
) -> tuple[Float[Array, ""], object, RootInfo]:
    """`refined_root`'s root x* of F, and values(x*), from `residual_and_values(x) = (F(x), values(x))`
    (values: a pytree of float arrays).

    `linearised` (static, default): for a forward evaluation only (no derivatives). The Newton
    step's own `jvp` gives F, F' and values, values' at the last coarse iterate x_c; the values at
    x* = x_c - F/F' are then values(x_c) + values'(x_c) (x* - x_c), exact to second order in that
    step (~1e-6 relative after the coarse iterations: ~1e-12), so the full rule is evaluated once
    instead of twice (Newton step, then values at the root). Otherwise x* is `refined_root`'s,
    with its implicit derivative, and the values are evaluated there. Callers pair the two with
    `exact_derivatives` (the value of the first, the derivatives of the second: the equilibrium
    sinkage in `traction`, the Wong–Reece balance in `wong_reece`).
    """
    if not linearised:
        root, info = refined_root(lambda x: residual_and_values(x)[0], coarse_residual, lower, upper, guess,
                                  coarse_rtol=coarse_rtol, coarse_atol=coarse_atol)
        return root, residual_and_values(root)[1], info
    dtype = jnp.result_type(guess)
    lower, upper, guess = (jax.lax.stop_gradient(jnp.asarray(a, dtype)) for a in (lower, upper, guess))
    root, values, aux = _coarse_then_newton(residual_and_values, coarse_residual, lower, upper, guess,
                                            coarse_rtol, coarse_atol)
    return root, values, _info(aux)


def exact_derivatives(forward: Callable, exact: Callable, nondiff_argnums: tuple[int, ...] = ()) -> Callable:
    """A function whose value is `forward(*args)` and whose derivatives (`jvp`, `grad`, `linearize`)
    are those of `exact(*args)`, with the primal output then `exact`'s (a `jax.custom_jvp`).

    For a forward evaluation that is cheaper than a differentiable one and agrees with it to
    rounding level (`refined_root_values` against `refined_root` and an evaluation at the root).
    `nondiff_argnums`: positions of static (non-array) arguments, as for `jax.custom_jvp`.
    """
    fn = jax.custom_jvp(forward, nondiff_argnums=nondiff_argnums)

    def rule(*args):
        *static, primals, tangents = args

        def call(*arrays):
            arrays, values = list(arrays), iter(static)
            count = len(arrays) + len(static)
            return exact(*[next(values) if i in nondiff_argnums else arrays.pop(0) for i in range(count)])

        return jax.jvp(call, tuple(primals), tuple(tangents))

    fn.defjvp(rule)
    return fn


def _coarse_then_newton(residual_and_values, coarse_residual, lower, upper, x0, coarse_rtol, coarse_atol):
    """The forward solve of `refined_root`: the coarse root (`increasing_root`), then one Newton step of
    the full residual. Returns (root, values at the root linearised about the coarse root, aux floats
    [bracketed, converged, steps])."""
    dtype = jnp.result_type(x0)
    eps = float(jnp.finfo(dtype).eps)
    x, info = increasing_root(coarse_residual, lower, upper, x0, rtol=max(coarse_rtol, 32 * eps),
                              atol=coarse_atol, check_upper=False)
    x = jax.lax.stop_gradient(x)
    (fx, values), (slope, d_values) = jax.jvp(residual_and_values, (x,), (jnp.ones_like(x),))
    step = fx / jnp.where(slope > 0, slope, 1.0)
    # A coarse iterate accepted near `upper` by its small step while the full residual's root
    # lies beyond `upper`: the full Newton step says so, and there is no root in the bracket.
    bracketed = info.bracketed & (x - step <= upper)
    root = jnp.where(bracketed, jnp.clip(x - step, lower, upper), upper)
    values = jax.tree_util.tree_map(lambda v, dv: v + dv * (root - x), values, d_values)
    aux = jnp.stack([bracketed.astype(dtype), info.converged.astype(dtype), info.steps.astype(dtype)])
    return root, values, aux


def _info(aux) -> RootInfo:
    """The `RootInfo` of the aux floats [bracketed, converged, steps] (aux travels as floats:
    `custom_root`'s JVP rule gives it a float tangent)."""
    return RootInfo(bracketed=aux[0] > 0.5, converged=aux[1] > 0.5, steps=aux[2].astype(jnp.int32))
