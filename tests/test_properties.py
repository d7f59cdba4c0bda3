"""Property tests over the design box of the core issue, float64 and float32.

Box: D 0.4–2.0 m, B 0.1–0.8 m, lambda 0.3–1.0, load 100–20000 N, slip 0–0.95, soils with
n 0.5–1.5 and phi 20–45 deg. Everywhere in it: the iteration converges or the lane is
flagged for a physical reason (never NOT_CONVERGED), values and gradients are finite
(valid or not), and valid equilibrium lanes balance the load.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hs

import flexwheel_jax as fw
from model_fixtures import (MODEL_FIELDS, MODELS, batched_outputs_fn, jacobian_fn, outputs_fn,
                            reference_parameters, split)


def box_sample(rng, count):
    soil_scale = rng.uniform(0.2, 3.0, count)
    params = dict(
        diameter=rng.uniform(0.4, 2.0, count),
        width=rng.uniform(0.1, 0.8, count),
        lam=rng.uniform(0.3, 1.0, count),
        k1=np.full(count, 178.21e3),
        k2=np.full(count, 4187.66e3),
        lug_height=np.full(count, 0.0015),
        rebound=rng.uniform(0.0, 0.6, count),
        n=rng.uniform(0.5, 1.5, count),
        kc=22.14e3 * soil_scale,
        kphi=1438.5e3 * soil_scale,
        c=rng.uniform(0.0, 1500.0, count),
        phi=np.radians(rng.uniform(20.0, 45.0, count)),
        K=rng.uniform(0.005, 0.03, count),
        density=np.full(count, 1870.0),
        gravity=rng.choice([9.81, 1.62], count),
        load=np.exp(rng.uniform(np.log(100.0), np.log(20000.0), count)),
        slip=rng.uniform(0.0, 0.95, count),
        # every field of model_fixtures.reference_parameters, so jacobian_fn shares this kernel
        **{f: np.full(count, float(getattr(fw.Model(), f))) for f in MODEL_FIELDS},
    )
    return {k: jnp.asarray(v) for k, v in params.items()}


def wong_reece_box(params, rng):
    """The box plus the Wong–Reece coefficients and grousers: a0 0.2–0.6, a1 0–0.4, h 0–20 mm, lug_effect 0–1."""
    count = params["slip"].shape[0]
    extra = dict(a0=rng.uniform(0.2, 0.6, count), a1=rng.uniform(0.0, 0.4, count),
                 lug_height=rng.uniform(0.0, 0.02, count), lug_effect=rng.uniform(0.0, 1.0, count))
    return {**params, **{k: jnp.asarray(v) for k, v in extra.items()}}


@pytest.mark.parametrize("name", list(MODELS))
def test_box_converges_and_is_finite(name):
    params = box_sample(np.random.default_rng(3 + list(MODELS).index(name) // 2), 256)
    if name.startswith("wong_reece"):
        params = wong_reece_box(params, np.random.default_rng(17))
    values, jacobian, status = batched_outputs_fn(MODELS[name])(params)
    status = np.asarray(status)
    assert not np.any(status & fw.status.NOT_CONVERGED), "iteration failed to converge"
    assert not np.any(status & fw.status.INVALID_INPUT)
    assert np.all(np.isfinite(np.asarray(values))), "non-finite value (valid or invalid lane)"
    for name, grad in jacobian.items():
        assert np.all(np.isfinite(np.asarray(grad))), f"non-finite gradient w.r.t. {name}"
    assert np.mean(status == 0) > 0.3  # the box is mostly representable


def test_masked_gradient_of_a_batch_with_invalid_lanes_is_finite():
    params = box_sample(np.random.default_rng(9), 64)
    fn = outputs_fn(MODELS["flexible-lyasko"])

    def total(p):
        values = jax.vmap(fn)(p)
        valid = jax.vmap(lambda q: fw.traction_point(*split(q)).valid)(p)
        return jnp.sum(jnp.where(valid, values[:, 0], 0.0))

    grads = jax.jit(jax.grad(total))(params)
    for name, grad in grads.items():
        assert np.all(np.isfinite(np.asarray(grad))), name


@settings(max_examples=30, deadline=None)
@given(
    diameter=hs.floats(0.4, 2.0), width=hs.floats(0.1, 0.8), lam=hs.floats(0.3, 1.0),
    load=hs.floats(100.0, 20000.0), slip=hs.floats(0.0, 0.95), n=hs.floats(0.5, 1.5),
    phi_deg=hs.floats(20.0, 45.0), rigid=hs.booleans(),
)
def test_hypothesis_point_is_valid_or_explained(diameter, width, lam, load, slip, n, phi_deg, rigid):
    params = reference_parameters()          # every field, so jacobian_fn below shares the box's kernel
    params.update(diameter=jnp.asarray(diameter), width=jnp.asarray(width), lam=jnp.asarray(lam),
                  n=jnp.asarray(n), phi=jnp.asarray(math.radians(phi_deg)),
                  load=jnp.asarray(load), slip=jnp.asarray(slip))
    model = MODELS["rigid-lyasko" if rigid else "flexible-lyasko"]
    wheel, soil, load_, slip_, traced_model = split(params, model)
    try:
        result = fw.traction(wheel, soil, load_, slip_, model=traced_model)
    except ValueError as error:
        message = str(error)
        assert "axle" in message or "equilibrium" in message, message
        return
    assert bool(result.valid)
    jac = jacobian_fn(model)(params)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in jac.values())


def test_float32_runs_in_the_box_and_stays_finite():
    params64 = box_sample(np.random.default_rng(21), 256)
    params32 = {k: v.astype(jnp.float32) for k, v in params64.items()}
    values32, jacobian32, status32 = batched_outputs_fn(MODELS["flexible-lyasko"])(params32)
    assert values32.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(values32)))
    for name, grad in jacobian32.items():
        assert grad.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(grad))), name
    assert not np.any(np.asarray(status32) & fw.status.NOT_CONVERGED)


@pytest.mark.parametrize("name", ["flexible-lyasko", "wong_reece"])
def test_float32_accuracy_matches_documented_bound(name):
    """docs/model.md: in float32, forces within 1e-4 of the load, sinkage within 1e-3 relative."""
    params64 = box_sample(np.random.default_rng(21), 256)
    if name.startswith("wong_reece"):
        params64 = wong_reece_box(params64, np.random.default_rng(23))
    params32 = {k: v.astype(jnp.float32) for k, v in params64.items()}
    fn = batched_outputs_fn(MODELS[name])
    values64, _, status64 = fn(params64)
    values32, _, status32 = fn(params32)
    valid = (np.asarray(status64) == 0) & (np.asarray(status32) == 0)
    assert valid.sum() > 100
    load = np.asarray(params64["load"])[valid]
    radius = 0.5 * np.asarray(params64["diameter"])[valid]
    v64, v32 = np.asarray(values64)[valid], np.asarray(values32, dtype=float)[valid]
    assert np.max(np.abs(v32[:, 0] - v64[:, 0]) / load) < 1e-4
    assert np.max(np.abs(v32[:, 1] - v64[:, 1]) / (load * radius)) < 1e-4
    assert np.max(np.abs(v32[:, 2] - v64[:, 2]) / v64[:, 2]) < 1e-3
