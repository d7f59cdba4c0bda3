"""Parameters: presets, pytree structure, and input validation messages."""

import math

import jax
import numpy as np
import pytest

import flexwheel_jax as fw


def test_jlu_m1_preset_matches_table_2():
    soil = fw.JLU_M1
    assert soil.n == 1.03
    assert soil.kc == pytest.approx(22.14e3)
    assert soil.kphi == pytest.approx(1438.5e3)
    assert soil.c == pytest.approx(320.0)
    assert soil.phi == pytest.approx(math.radians(34.6))
    assert soil.K == pytest.approx(0.0121)
    assert soil.unit_weight == pytest.approx(1870.0 * 9.81)
    assert soil.replace(gravity=1.62).unit_weight == pytest.approx(1870.0 * 1.62)


def test_wheel_is_a_pytree_of_floats():
    wheel = fw.Wheel(diameter=1.0, width=0.3)
    leaves, treedef = jax.tree_util.tree_flatten(wheel)
    assert len(leaves) == 7  # every float field is a leaf
    assert wheel.equivalent_width == pytest.approx(0.225)
    assert wheel.radius == pytest.approx(0.5)


@pytest.mark.parametrize(
    "change, field, value",
    [
        (dict(width=-0.1), "Wheel.width", "-0.1"),
        (dict(diameter=0.0), "Wheel.diameter", "0"),
        (dict(lam=1.5), "Wheel.lam", "1.5"),
        (dict(lam=0.0), "Wheel.lam", "0"),
        (dict(rebound=1.2), "Wheel.rebound", "1.2"),
        (dict(lug_height=-1e-3), "Wheel.lug_height", "-0.001"),
    ],
)
def test_bad_wheel_field_is_named_with_value_and_range(change, field, value):
    wheel = fw.REFERENCE_WHEEL.replace(**change)
    with pytest.raises(ValueError, match=rf"{field} = {value} .*valid range"):
        fw.traction(wheel, fw.JLU_M1, 4000.0, 0.2)


@pytest.mark.parametrize(
    "change, field",
    [
        (dict(n=0.0), "Soil.n"),
        (dict(kphi=-1.0), "Soil.kphi"),
        (dict(c=-5.0), "Soil.c"),
        (dict(phi=34.6), "Soil.phi"),
        (dict(K=0.0), "Soil.K"),
        (dict(density=-1.0), "Soil.density"),
        (dict(gravity=0.0), "Soil.gravity"),
    ],
)
def test_bad_soil_field_is_named(change, field):
    with pytest.raises(ValueError, match=rf"{field} = .*valid range"):
        fw.static_sinkage(fw.REFERENCE_WHEEL, fw.JLU_M1.replace(**change), 4000.0)


def test_phi_in_degrees_gets_a_hint():
    with pytest.raises(ValueError, match="radians"):
        fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1.replace(phi=34.6), 4000.0, 0.2)


@pytest.mark.parametrize("load", [0.0, -100.0, float("nan")])
def test_bad_load(load):
    with pytest.raises(ValueError, match=r"load = .* \(0, inf\) N"):
        fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, load, 0.2)


@pytest.mark.parametrize("slip", [1.0, -0.1, 1.5])
def test_bad_slip(slip):
    with pytest.raises(ValueError, match=r"slip = .* \[0, 1\)"):
        fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, slip)


def test_bad_value_inside_an_array_is_reported():
    with pytest.raises(ValueError, match=r"slip = 1.2"):
        fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, np.array([0.1, 1.2, 0.3]))


def test_unknown_sinkage_model():
    with pytest.raises(ValueError, match="Model.sinkage = 'reece' is not one of lyasko, equilibrium"):
        fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, 0.2, model=fw.Model(sinkage="reece"))
    with pytest.raises(TypeError, match="model must be a flexwheel_jax.Model"):
        fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, 0.2, model="wong_reece")


def test_negative_bekker_modulus_is_explained():
    soil = fw.JLU_M1.replace(kc=-1e6)
    with pytest.raises(ValueError, match="Bekker modulus"):
        fw.traction(fw.REFERENCE_WHEEL, soil, 4000.0, 0.2)
