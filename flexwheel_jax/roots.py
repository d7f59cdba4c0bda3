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

__all__ = ["RootInfo", "increasing_root", "refined_root"]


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
    aux = jax.lax.stop_gradient(aux)
    return root, RootInfo(bracketed=aux[0] > 0.5, converged=aux[1] > 0.5, steps=aux[2].astype(jnp.int32))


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
    lower = jax.lax.stop_gradient(jnp.asarray(lower, dtype))
    upper = jax.lax.stop_gradient(jnp.asarray(upper, dtype))
    guess = jax.lax.stop_gradient(jnp.asarray(guess, dtype))
    eps = float(jnp.finfo(dtype).eps)

    def solve(f, x0):
        x, info = increasing_root(coarse_residual, lower, upper, x0, rtol=max(coarse_rtol, 32 * eps),
                                  atol=coarse_atol, check_upper=False)
        x = jax.lax.stop_gradient(x)
        fx, slope = jax.jvp(f, (x,), (jnp.ones_like(x),))
        step = fx / jnp.where(slope > 0, slope, 1.0)
        # A coarse iterate accepted near `upper` by its small step while the full residual's root
        # lies beyond `upper`: the full Newton step says so, and there is no root in the bracket.
        bracketed = info.bracketed & (x - step <= upper)
        x = jnp.where(bracketed, jnp.clip(x - step, lower, upper), upper)
        aux = jnp.stack([bracketed.astype(dtype), info.converged.astype(dtype), info.steps.astype(dtype)])
        return x, aux

    root, aux = jax.lax.custom_root(residual, guess, solve, _tangent_solve, has_aux=True)
    aux = jax.lax.stop_gradient(aux)
    return root, RootInfo(bracketed=aux[0] > 0.5, converged=aux[1] > 0.5, steps=aux[2].astype(jnp.int32))
