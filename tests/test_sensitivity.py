"""Elasticities from one jacfwd against central finite differences of the float64 model.

The differences go through the public `fw.traction` with one field replaced at a time, so
they also check the packing of the parameter vector (names, order, units).
"""

import functools

import jax.numpy as jnp
import numpy as np
import pytest

import flexwheel_jax as fw
from flexwheel_jax import sensitivity as sens
from helpers import central_difference

WHEEL = fw.REFERENCE_WHEEL
SOIL = fw.JLU_M1
LOAD, SLIP = 4000.0, 0.2


@functools.lru_cache(maxsize=None)
def _traction(name, value, slip, model=fw.Model()):
    wheel, soil, load = WHEEL, SOIL, LOAD
    if name in sens.WHEEL_FIELDS:
        wheel = wheel.replace(**{name: value})
    elif name in sens.SOIL_FIELDS:
        soil = soil.replace(**{name: value})
    elif name in sens.MODEL_FIELDS:
        model = model.replace(**{name: value})
    elif name == "load":
        load = value
    else:
        assert name == "slip", name
        slip = value
    return fw.traction(wheel, soil, load, slip, model=model)


def evaluate(name, value, quantity, slip=SLIP):
    """One output of the eager float64 model with one parameter replaced (cached per point)."""
    return float(getattr(_traction(name, float(value), float(slip)), quantity))


@pytest.fixture(scope="module")
def reference():
    return sens.elasticities(WHEEL, SOIL, LOAD, SLIP)


def test_parameter_vector_covers_every_float_input(reference):
    assert sens.PARAMETERS == (
        "diameter", "width", "lam", "k1", "k2", "lug_height", "rebound",
        "n", "kc", "kphi", "c", "phi", "K", "density", "gravity", "a0", "a1", "lug_effect", "load", "slip")
    assert reference.elasticity.shape == (3, 20)
    assert reference.quantities == ("drawbar_pull", "sinkage", "torque")
    assert int(reference.status) == 0
    for j, name in enumerate(sens.PARAMETERS):
        expected = {"load": LOAD, "slip": SLIP}.get(name)
        if expected is None:
            owner = WHEEL if name in sens.WHEEL_FIELDS else SOIL if name in sens.SOIL_FIELDS else fw.Model()
            expected = getattr(owner, name)
        assert float(reference.parameter[j]) == pytest.approx(float(expected), rel=1e-15)
    tr = fw.traction(WHEEL, SOIL, LOAD, SLIP)
    for k, q in enumerate(reference.quantities):
        assert float(reference.value[k]) == pytest.approx(float(getattr(tr, q)), rel=1e-12)


def test_wong_reece_coefficients_have_elasticities():
    """The model coefficients are parameters like any other: under Wong–Reece with lugs they matter."""
    model = fw.Model(contact="wong_reece", tread="lugs")
    wheel = WHEEL.replace(lug_height=0.01)
    point = sens.elasticities(wheel, SOIL, LOAD, SLIP, model=model)
    for name in ("a0", "a1", "lug_effect"):
        x0 = float(getattr(model, name))
        fd = central_difference(lambda v: float(fw.traction(wheel, SOIL, LOAD, SLIP,
                                                             model=model.replace(**{name: v})).drawbar_pull),
                                x0, rel_step=1e-4)
        assert float(point.get("drawbar_pull", name, "derivative")) == pytest.approx(fd, rel=1e-6), name
        assert fd != 0.0


@pytest.mark.parametrize("name", sens.PARAMETERS)
def test_elasticities_match_finite_differences(reference, name):
    x0 = float(reference.parameter[sens.PARAMETERS.index(name)])
    for k, q in enumerate(reference.quantities):
        y0 = float(reference.value[k])
        fd = central_difference(lambda v: evaluate(name, v, q), x0, rel_step=1e-4)
        expected = fd * x0 / y0
        got = float(reference.get(q, name))
        # Dimensionless: relative 1e-6 with an absolute floor of 1e-8 (exact zeros, e.g. the
        # sinkage does not depend on the soil's density in the Lyasko model).
        assert abs(got - expected) <= 1e-6 * abs(expected) + 1e-8, (q, name, got, expected)
        assert float(reference.get(q, name, "derivative")) == pytest.approx(fd, rel=1e-6, abs=1e-8 * abs(y0 / x0))
        assert float(reference.get(q, name, "scaled_derivative")) == pytest.approx(got * y0, rel=1e-12, abs=1e-300)


def test_batched_over_slip_equals_pointwise():
    slips = np.array([0.05, 0.2, 0.45, 0.7])
    batch = sens.elasticities(WHEEL, SOIL, LOAD, jnp.asarray(slips))
    assert batch.elasticity.shape == (4, 3, 20)
    assert np.all(np.asarray(batch.status) == 0)
    for i, slip in enumerate(slips):
        point = sens.elasticities(WHEEL, SOIL, LOAD, float(slip))
        np.testing.assert_allclose(np.asarray(batch.elasticity[i]), np.asarray(point.elasticity),
                                   rtol=1e-12, atol=1e-14)
    # The slip elasticity of drawbar pull checked by differences away from the reference slip too.
    fd = central_difference(lambda v: evaluate("slip", v, "drawbar_pull", slip=v), 0.45, rel_step=1e-4)
    value = float(batch.value[2, 0])
    assert float(batch.get("drawbar_pull", "slip")[2]) == pytest.approx(fd * 0.45 / value, rel=1e-6)


def test_invalid_points_are_flagged_without_nan():
    batch = sens.elasticities(WHEEL, SOIL, LOAD, jnp.asarray([0.2, 1.5, -0.1]))
    status = np.asarray(batch.status)
    assert status[0] == 0 and status[1] & fw.status.INVALID_INPUT and status[2] & fw.status.INVALID_INPUT
    for field in (batch.value, batch.derivative, batch.elasticity, batch.scaled_derivative):
        assert np.all(np.isfinite(np.asarray(field)))
    np.testing.assert_array_equal(np.asarray(batch.valid), [True, False, False])


def test_get_rejects_unknown_names(reference):
    with pytest.raises(ValueError, match="quantity 'thrust'"):
        reference.get("thrust", "width")
    with pytest.raises(ValueError, match="parameter 'radius'"):
        reference.get("drawbar_pull", "radius")
    with pytest.raises(ValueError, match="kind"):
        reference.get("drawbar_pull", "width", "hessian")
    table = reference.table()
    assert set(table) == set(sens.QUANTITIES) and set(table["torque"]) == set(sens.PARAMETERS)
    with pytest.raises(ValueError, match="Model.sinkage"):
        sens.elasticities(WHEEL, SOIL, LOAD, SLIP, model=fw.Model(sinkage="bekker"))
