"""Scalar model wrappers shared by the transformation tests."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import flexwheel_jax as fw

WHEEL_FIELDS = ("diameter", "width", "lam", "k1", "k2", "lug_height", "rebound")
SOIL_FIELDS = ("n", "kc", "kphi", "c", "phi", "K", "density", "gravity")
MODEL_FIELDS = ("a0", "a1", "lug_effect")
OUTPUTS = ("drawbar_pull", "torque", "sinkage")

#: The model families the transformation tests run on, by test id.
MODELS = {
    "flexible-lyasko": fw.Model(),
    "flexible-equilibrium": fw.Model(sinkage="equilibrium"),
    "rigid-lyasko": fw.Model(contact="rigid"),
    "rigid-equilibrium": fw.Model(contact="rigid", sinkage="equilibrium"),
    "wong_reece": fw.Model(contact="wong_reece"),
    "wong_reece-lugs": fw.Model(contact="wong_reece", tread="lugs", bulldozing="source"),
}
#: The source's four (contact x sinkage) combinations.
SOURCE_MODELS = ("flexible-lyasko", "flexible-equilibrium", "rigid-lyasko", "rigid-equilibrium")


def reference_parameters(load=4000.0, slip=0.2):
    """Every differentiable input of `traction` as a flat dict of float64 scalars (model coefficients included)."""
    params = {f: jnp.asarray(float(getattr(fw.REFERENCE_WHEEL, f))) for f in WHEEL_FIELDS}
    params.update({f: jnp.asarray(float(getattr(fw.JLU_M1, f))) for f in SOIL_FIELDS})
    params.update({f: jnp.asarray(float(getattr(fw.Model(), f))) for f in MODEL_FIELDS})
    params.update(load=jnp.asarray(load), slip=jnp.asarray(slip))
    return params


def split(params, model: fw.Model = fw.Model()):
    """(wheel, soil, load, slip, model) of a parameter dict; `model` gives the static choices."""
    wheel = fw.Wheel(**{f: params[f] for f in WHEEL_FIELDS})
    soil = fw.Soil(**{f: params[f] for f in SOIL_FIELDS})
    model = model.replace(**{f: params[f] for f in MODEL_FIELDS if f in params})
    return wheel, soil, params["load"], params["slip"], model


@functools.lru_cache(maxsize=None)
def outputs_fn(model: fw.Model):
    """Jitted map params -> [drawbar_pull, torque, sinkage] under `model`'s static choices."""

    def fn(params):
        result = fw.traction_point(*split(params, model))
        return jnp.stack([getattr(result, name) for name in OUTPUTS])

    return jax.jit(fn)


#: Lanes of the batched kernel (`batched_outputs_fn`) of the box checks and of `jacobian_fn`.
BOX_LANES = 256


@functools.lru_cache(maxsize=None)
def jacobian_fn(model: fw.Model):
    """Reverse-mode Jacobian of `outputs_fn` at one parameter dict (of `reference_parameters`' fields).

    It is lane 0 of `batched_outputs_fn` on `BOX_LANES` copies of the point: the gradient tests then
    share the box checks' compiled kernel (one per model, through the compilation cache across
    processes) instead of compiling an unbatched Jacobian of their own. Plain `jax.grad` under `jit`
    without `vmap` has its own test (test_grad.py).
    """
    batched = batched_outputs_fn(model)

    def jacobian(params):
        # strong float64 lanes, as the box's (a weakly typed scalar would key another compilation)
        lanes = {k: np.broadcast_to(np.asarray(v, np.float64), (BOX_LANES,)) for k, v in params.items()}
        return {k: v[0] for k, v in batched(lanes)[1].items()}

    return jacobian


@functools.lru_cache(maxsize=None)
def batched_outputs_fn(model: fw.Model):
    """Jitted vmap of `outputs_fn`, of its Jacobian and of the status over a batch of parameter dicts."""
    fn = outputs_fn(model)

    def both(params):
        status = fw.traction_point(*split(params, model)).status
        return fn(params), jax.jacrev(fn)(params), status

    return jax.jit(jax.vmap(both))
