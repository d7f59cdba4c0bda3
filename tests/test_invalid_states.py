"""States the model cannot represent: errors in words eagerly, per-lane flags under jit/vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexwheel_jax as fw

SOFT = fw.JLU_M1.replace(kc=1e3, kphi=1e5)
SMALL = fw.Wheel(diameter=0.4, width=0.1, lam=0.3)


def test_overload_on_soft_soil_says_soil_above_axle():
    with pytest.raises(ValueError, match="above the axle"):
        fw.static_sinkage(SMALL, SOFT, 20000.0)


def test_dynamic_sinkage_above_axle_is_explained():
    # Valid statically, but the Lyasko slip sinkage at i = 0.95 reaches the axle.
    fw.static_sinkage(SMALL, SOFT, 100.0)
    with pytest.raises(ValueError, match="dynamic sinkage puts the soil above the axle"):
        fw.traction(SMALL, SOFT, 100.0, 0.95)


def test_no_equilibrium_for_equilibrium_model_is_explained():
    with pytest.raises(ValueError, match="axle|equilibrium"):
        fw.traction(SMALL, SOFT, 20000.0, 0.5, model=fw.Model(sinkage="equilibrium"))


def test_wheel_that_cannot_carry_the_load_even_flattened():
    weak = SMALL.replace(k1=10.0, k2=10.0)
    state = fw.static_sinkage(weak, fw.JLU_M1.replace(kphi=1e9), 20000.0, check=False)
    assert int(state.status) & (fw.status.NO_STATIC_EQUILIBRIUM | fw.status.SOIL_ABOVE_AXLE_STATIC)
    with pytest.raises(ValueError, match="equilibrium"):
        fw.static_sinkage(weak, fw.JLU_M1.replace(kphi=1e9), 20000.0)


def test_flags_per_lane_under_jit_and_vmap_without_nan():
    loads = jnp.array([50.0, 100.0, 20000.0, -5.0, 1000.0])

    @jax.jit
    def run(load):
        return jax.vmap(lambda w: fw.traction_point(SMALL, SOFT, w, 0.2))(load)

    result = run(loads)
    status = np.asarray(result.status)
    assert status[0] == 0 and status[1] == 0
    assert status[2] & fw.status.SOIL_ABOVE_AXLE_STATIC
    assert status[3] & fw.status.INVALID_INPUT
    for leaf in jax.tree_util.tree_leaves(result):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # Valid lanes are unaffected by their invalid neighbours.
    alone = fw.traction(SMALL, SOFT, 50.0, 0.2)
    assert float(result.drawbar_pull[0]) == pytest.approx(float(alone.drawbar_pull), rel=1e-13)

    def masked_total(load):
        out = jax.vmap(lambda w: fw.traction_point(SMALL, SOFT, w, 0.2))(load)
        return jnp.sum(jnp.where(out.valid, out.drawbar_pull, 0.0))

    grad = jax.grad(masked_total)(loads)
    assert np.all(np.isfinite(np.asarray(grad)))
    assert np.all(np.asarray(grad)[status != 0] == 0.0)


def test_describe_lists_every_flag():
    text = fw.status.describe(fw.status.SOIL_ABOVE_AXLE | fw.status.INVALID_INPUT)
    assert len(text) == 2 and any("axle" in t for t in text)
