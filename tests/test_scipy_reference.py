"""Checks of the slow SciPy reference model itself (experiments/scipy_model.py)."""
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import scipy_model  # noqa: E402

pytestmark = pytest.mark.filterwarnings("error")   # no IntegrationWarning may slip through

WHEEL, SOIL, LOAD = scipy_model.REFERENCE_WHEEL, scipy_model.JLU_M1, 4000.0
RIGID = dict(WHEEL, rigid=True)
FORCES = ["thrust", "tread_thrust", "compaction_resistance", "bulldozing_resistance",
          "drawbar_pull", "vertical_force"]


def test_terzaghi_factors_at_33_degrees():
    f = scipy_model.terzaghi_factors(math.radians(33.0))
    expected = dict(N_q=32.23, N_c=48.09, N_gamma=33.27, K_c=33.37, K_gamma=72.77)
    for name, value in expected.items():
        assert f[name] == pytest.approx(value, abs=0.006), name


@pytest.mark.parametrize("wheel", [WHEEL, RIGID], ids=["flexible", "rigid"])
@pytest.mark.parametrize("load", [300.0, 4000.0, 12000.0])
def test_static_balance_residual(wheel, load):
    st = scipy_model.static_sinkage(wheel, SOIL, load)
    assert 2 * st["arc_force"] + st["flat_force"] == pytest.approx(load, rel=1e-12)
    r = wheel["diameter"] / 2
    assert math.cos(st["entry_angle"]) == pytest.approx((r - st["deformation"] - st["sinkage"]) / r, rel=1e-13)
    k = SOIL["kc"] / (wheel["lam"] * wheel["width"]) + SOIL["kphi"]
    assert st["ground_pressure"] == pytest.approx(k * st["sinkage"] ** SOIL["n"], rel=1e-12)
    if not wheel["rigid"]:
        d = st["deformation"]
        assert st["flat_force"] == pytest.approx(wheel["k1"] * d + wheel["k2"] * d * d, rel=1e-14)
        Bs = wheel["lam"] * wheel["width"]
        assert st["ground_pressure"] == pytest.approx(st["flat_force"] / (st["flat_length"] * Bs), rel=1e-13)


CASES = [  # (wheel overrides, soil overrides, load, slip, sinkage model)
    ({}, {}, 4000.0, 0.2, "lyasko"),
    ({}, {}, 4000.0, 0.0, "equilibrium"),
    ({"rigid": True}, {}, 4000.0, 0.6, "lyasko"),
    ({"rigid": True}, {"gravity": 1.62}, 2500.0, 0.3, "equilibrium"),
    ({"diameter": 0.5, "width": 0.15, "lam": 0.4}, {"n": 0.55, "phi": math.radians(22)}, 800.0, 0.9, "lyasko"),
    ({"diameter": 1.8, "width": 0.7, "lam": 1.0}, {"n": 1.45, "phi": math.radians(44)}, 15000.0, 0.05, "equilibrium"),
]


@pytest.mark.parametrize("case", CASES)
def test_quadpack_and_gauss_rules_agree(case):
    """Adaptive QAWS/QAGS against fixed Gauss-Jacobi/Legendre rules: two independent integrators."""
    w, s, load, slip, model = case
    wheel, soil = dict(WHEEL, **w), dict(SOIL, **s)
    a = scipy_model.traction(wheel, soil, load, slip, model, method="quad")
    b = scipy_model.traction(wheel, soil, load, slip, model, method="gauss")
    for name in FORCES:
        assert abs(a[name] - b[name]) <= 1e-10 * load, name
    assert abs(a["torque"] - b["torque"]) <= 1e-10 * load * wheel["diameter"] / 2
    for name in ("sinkage", "entry_angle", "exit_angle", "deformation"):
        assert a[name] == pytest.approx(b[name], rel=1e-10, abs=1e-300), name


@pytest.mark.parametrize("wheel", [WHEEL, RIGID], ids=["flexible", "rigid"])
@pytest.mark.parametrize("slip", [0.0, 0.2, 0.5, 0.8])
def test_lyasko_sinkage_ratio(wheel, slip):
    st = scipy_model.static_sinkage(wheel, SOIL, LOAD)
    tr = scipy_model.traction(wheel, SOIL, LOAD, slip, "lyasko")
    assert tr["sinkage"] / st["sinkage"] == pytest.approx((1 + slip) / (1 - 0.5 * slip), rel=1e-14)
    assert tr["deformation"] == st["deformation"] and tr["flat_angle"] == st["flat_angle"]


@pytest.mark.parametrize("wheel", [WHEEL, RIGID], ids=["flexible", "rigid"])
@pytest.mark.parametrize("slip", [0.0, 0.4, 0.8])
def test_equilibrium_model_balances_the_load(wheel, slip):
    tr = scipy_model.traction(wheel, SOIL, LOAD, slip, "equilibrium")
    assert tr["vertical_force"] == pytest.approx(LOAD, rel=1e-11)


def test_rigid_wheel_has_no_deformation():
    st = scipy_model.static_sinkage(RIGID, SOIL, LOAD)
    assert st["deformation"] == 0.0 and st["flat_angle"] == 0.0 and st["flat_length"] == 0.0
    assert st["flat_force"] == 0.0 and 2 * st["arc_force"] == pytest.approx(LOAD, rel=1e-12)
    tr = scipy_model.traction(RIGID, SOIL, LOAD, 0.3)
    assert tr["deformation"] == 0.0 and tr["flat_angle"] == 0.0
    flex = scipy_model.static_sinkage(WHEEL, SOIL, LOAD)
    assert flex["deformation"] > 0.0 and flex["sinkage"] < st["sinkage"]   # flexibility reduces sinkage


def test_unrepresentable_states_raise():
    with pytest.raises(ValueError, match="no static equilibrium"):
        scipy_model.static_sinkage(dict(WHEEL, diameter=0.4, width=0.1), SOIL, 20000.0)
    with pytest.raises(ValueError, match="no static equilibrium"):
        scipy_model.static_sinkage(dict(RIGID, diameter=0.4, width=0.1), SOIL, 20000.0)
    with pytest.raises(ValueError, match="above the axle"):
        scipy_model.traction(dict(WHEEL, diameter=0.4, width=0.1), SOIL, 2000.0, 0.9, "lyasko")
    with pytest.raises(ValueError, match="slip"):
        scipy_model.traction(WHEEL, SOIL, LOAD, 1.0)
    with pytest.raises(ValueError, match="sinkage_model"):
        scipy_model.traction(WHEEL, SOIL, LOAD, 0.2, "reece")
