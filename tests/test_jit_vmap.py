"""jit and vmap: same numbers as eager calls, no recompilation for new values, pytrees batch."""

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexwheel_jax as fw
from model_fixtures import MODELS, outputs_fn, reference_parameters, split


def test_jit_equals_eager():
    params = reference_parameters()
    wheel, soil, load, slip, model = split(params)
    eager = fw.traction(wheel, soil, load, slip, model=model)
    jitted = outputs_fn(MODELS["flexible-lyasko"])(params)
    np.testing.assert_allclose(np.asarray(jitted),
                               [eager.drawbar_pull, eager.torque, eager.sinkage], rtol=1e-14)


def test_new_values_do_not_recompile():
    @jax.jit
    def drawbar(wheel, load, slip):
        return fw.traction_point(wheel, fw.JLU_M1, load, slip).drawbar_pull

    drawbar(fw.Wheel(diameter=1.0, width=0.3), 4000.0, 0.2)
    before = drawbar._cache_size()
    for d, b, load, slip in [(0.8, 0.25, 3000.0, 0.1), (1.2, 0.5, 2700.0, 0.6)]:
        drawbar(fw.Wheel(diameter=d, width=b), load, slip)
    assert drawbar._cache_size() == before


def test_vmap_over_a_batched_wheel_pytree():
    widths = jnp.linspace(0.2, 0.5, 4)
    wheels = fw.Wheel(diameter=jnp.full(4, 1.0), width=widths)
    axes = fw.Wheel(diameter=0, width=0, lam=None, k1=None, k2=None, lug_height=None, rebound=None)
    batched = jax.vmap(lambda w: fw.traction_point(w, fw.JLU_M1, 4000.0, 0.2), in_axes=(axes,))(wheels)
    for index, width in enumerate(widths):
        point = fw.traction(fw.Wheel(diameter=1.0, width=float(width)), fw.JLU_M1, 4000.0, 0.2)
        assert float(batched.drawbar_pull[index]) == pytest.approx(float(point.drawbar_pull), rel=1e-13)


def test_vmap_over_soil_fields_and_slip():
    soils = fw.JLU_M1.replace(n=jnp.array([0.8, 1.03, 1.3]))
    slips = jnp.array([0.1, 0.2, 0.4])
    batched = fw.traction(fw.REFERENCE_WHEEL, soils, 4000.0, slips)
    assert batched.drawbar_pull.shape == (3,)
    for index in range(3):
        point = fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1.replace(n=float(soils.n[index])), 4000.0,
                            float(slips[index]))
        assert float(batched.torque[index]) == pytest.approx(float(point.torque), rel=1e-13)


def test_array_inputs_broadcast():
    result = fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, jnp.array([[3000.0], [4000.0]]), jnp.array([0.1, 0.2, 0.3]))
    assert result.drawbar_pull.shape == (2, 3)
    assert result.status.shape == (2, 3)


def test_lists_and_tuples_of_loads_and_slips_are_arrays():
    # A Python list used to be taken as a pytree of separate scalars (a TypeError in the input check).
    wheel = fw.REFERENCE_WHEEL
    as_list = fw.traction(wheel, fw.JLU_M1, (3000.0, 4000), [0.1, 0.3])
    as_array = fw.traction(wheel, fw.JLU_M1, np.array([3000.0, 4000.0]), np.array([0.1, 0.3]))
    np.testing.assert_array_equal(as_list.drawbar_pull, as_array.drawbar_pull)
    assert as_list.drawbar_pull.shape == (2,)
    np.testing.assert_array_equal(fw.static_sinkage(wheel, fw.JLU_M1, [3000.0, 4000.0]).sinkage,
                                  fw.static_sinkage(wheel, fw.JLU_M1, np.array([3000.0, 4000.0])).sinkage)


def test_results_are_pytrees():
    result = fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, 0.2)
    leaves = jax.tree_util.tree_leaves(result)
    assert len(leaves) == 13
    static = fw.static_sinkage(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0)
    assert jax.tree_util.tree_leaves(static)


def test_small_eager_calls_of_any_shape_share_one_padded_kernel(monkeypatch, store):
    """Eager `fw.traction` calls of up to SMALL_BATCH points, whatever their shapes and whichever
    inputs are arrays, run on one 64-lane kernel (traced once: the store is empty) and give
    traction_point's numbers; a larger call is not padded."""
    module = sys.modules["flexwheel_jax.traction"]
    monkeypatch.setattr(module, "_TRACTION_MAPS", {})
    traced = []
    point = module.traction_point
    monkeypatch.setattr(module, "traction_point", lambda *args: traced.append(1) or point(*args))
    wheel = fw.Wheel(diameter=1.0, width=0.3)
    calls = [(3000.0, 0.2), (3000.0, np.linspace(0.05, 0.6, 53)),
             (np.array([[2000.0], [3000.0]]), np.linspace(0.1, 0.5, 3))]
    for load, slip in calls:
        result = fw.traction(wheel, fw.JLU_M1, load, slip)
        shape = np.broadcast_shapes(np.shape(load), np.shape(slip))
        assert result.drawbar_pull.shape == shape and result.torque.dtype == jnp.float64
        for index in np.ndindex(shape):
            expected = point(wheel, fw.JLU_M1, float(np.broadcast_to(load, shape)[index]),
                             float(np.broadcast_to(slip, shape)[index]))
            assert float(result.drawbar_pull[index]) == pytest.approx(float(expected.drawbar_pull), rel=1e-13)
            assert int(result.status[index]) == int(expected.status)
    assert len(traced) == 1
    large = (wheel, fw.JLU_M1, 3000.0, np.linspace(0.05, 0.6, module.SMALL_BATCH + 1), fw.Model())
    assert module._small_batch_map(None, large) is None


def test_the_smallest_padded_batch_is_sequential_and_larger_ones_are_vectorised(monkeypatch, store):
    """Calls of at most SEQUENTIAL_BATCH points run the `lax.map` kernel, larger small calls the vmapped
    one; both give traction_point's numbers (equilibrium sinkage: nested roots on both paths)."""
    module = sys.modules["flexwheel_jax.traction"]
    monkeypatch.setattr(module, "_TRACTION_MAPS", {})
    wheel, model = fw.Wheel(diameter=1.1, width=0.3), fw.Model(sinkage="equilibrium")
    pointwise = jax.jit(jax.vmap(lambda s: fw.traction_point(wheel, fw.JLU_M1, 2500.0, s, model)))
    for count, sequential in ((module.SEQUENTIAL_BATCH, True), (module.SEQUENTIAL_BATCH + 1, False)):
        slips = np.linspace(0.02, 0.7, count)
        result = fw.traction(wheel, fw.JLU_M1, 2500.0, slips, model=model)
        expected = pointwise(slips)
        for name in ("drawbar_pull", "torque", "sinkage"):
            np.testing.assert_allclose(getattr(result, name), getattr(expected, name), rtol=1e-13, atol=0)
        np.testing.assert_array_equal(result.status, expected.status)
        assert [key[2] for key in module._TRACTION_MAPS] == [sequential]
        monkeypatch.setattr(module, "_TRACTION_MAPS", {})
