"""Scalar model wrappers shared by the transformation tests."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

import flexwheel_jax as fw

WHEEL_FIELDS = ("diameter", "width", "lam", "k1", "k2", "lug_height", "rebound")
SOIL_FIELDS = ("n", "kc", "kphi", "c", "phi", "K", "density", "gravity")
OUTPUTS = ("drawbar_pull", "torque", "sinkage")


def reference_parameters(load=4000.0, slip=0.2):
    """Every differentiable input of `traction` as a flat dict of float64 scalars."""
    params = {f: jnp.asarray(float(getattr(fw.REFERENCE_WHEEL, f))) for f in WHEEL_FIELDS}
    params.update({f: jnp.asarray(float(getattr(fw.JLU_M1, f))) for f in SOIL_FIELDS})
    params.update(load=jnp.asarray(load), slip=jnp.asarray(slip))
    return params


def split(params, rigid=False):
    wheel = fw.Wheel(**{f: params[f] for f in WHEEL_FIELDS}, rigid=rigid)
    soil = fw.Soil(**{f: params[f] for f in SOIL_FIELDS})
    return wheel, soil, params["load"], params["slip"]


@functools.lru_cache(maxsize=None)
def outputs_fn(rigid: bool, sinkage_model: str):
    """Jitted map params -> [drawbar_pull, torque, sinkage]."""

    def fn(params):
        result = fw.traction_point(*split(params, rigid), sinkage_model=sinkage_model)
        return jnp.stack([getattr(result, name) for name in OUTPUTS])

    return jax.jit(fn)


@functools.lru_cache(maxsize=None)
def jacobian_fn(rigid: bool, sinkage_model: str):
    """Jitted reverse-mode Jacobian of `outputs_fn` (compiled once per process)."""
    return jax.jit(jax.jacrev(outputs_fn(rigid, sinkage_model)))


@functools.lru_cache(maxsize=None)
def batched_outputs_fn(rigid: bool, sinkage_model: str):
    """Jitted vmap of `outputs_fn` and of its Jacobian over a batch of parameter dicts."""
    fn = outputs_fn(rigid, sinkage_model)

    def both(params):
        status = fw.traction_point(*split(params, rigid), sinkage_model=sinkage_model).status
        return fn(params), jax.jacrev(fn)(params), status

    return jax.jit(jax.vmap(both))
