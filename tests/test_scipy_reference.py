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


# --------------------------------------------------------------------------- Wong-Reece wheel
DING = dict(diameter=2 * 0.15735, width=0.165, lam=1.0, lug_height=0.0)        # shared-data wheels
DING_SOIL = dict(n=1.10, kc=15600.0, kphi=2407400.0, c=250.0, phi=math.radians(31.9),
                 K=0.011, density=1605.0, gravity=9.81)
KLS1 = dict(diameter=0.17, width=0.08, lam=1.0, lug_height=0.0)
KLS1_SOIL = dict(n=1.2594, kc=-44055.4, kphi=3581810.6, c=1716.0, phi=math.radians(40.6),
                 K=0.018, density=1600.0, gravity=9.81)
WR_FORCES = FORCES
WR_CASES = [  # (id, wheel, soil, load, slip, keyword arguments of wong_reece)
    ("ding-smooth-0", DING, DING_SOIL, 80.0, 0.0, {}),
    ("ding-smooth-0.3", DING, DING_SOIL, 80.0, 0.3, {}),
    ("ding-smooth-0.9", DING, DING_SOIL, 80.0, 0.9, {}),
    ("ding-lugs-0", dict(DING, lug_height=0.01), DING_SOIL, 80.0, 0.0, dict(lug_effect=1.0)),
    ("ding-lugs-0.3-bt", dict(DING, lug_height=0.01), DING_SOIL, 80.0, 0.3,
     dict(lug_effect=1.0, bulldozing=True, tread=True)),
    ("ding-lugs-0.9-b", dict(DING, lug_height=0.01), DING_SOIL, 80.0, 0.9,
     dict(lug_effect=1.0, bulldozing=True)),
    ("ding-n0.6-0.3-t", dict(DING, lug_height=0.005), dict(DING_SOIL, n=0.6), 80.0, 0.3,
     dict(tread=True)),
    ("ding-n1.4-0.9-a", DING, dict(DING_SOIL, n=1.4), 80.0, 0.9, dict(a0=0.3, a1=0.3)),
    ("kls1-smooth-0.3", KLS1, KLS1_SOIL, 58.86, 0.3, {}),
    ("kls1-lugs-0-bt", dict(KLS1, lug_height=0.01), KLS1_SOIL, 58.86, 0.0,
     dict(lug_effect=1.0, bulldozing=True, tread=True)),
    ("kls1-lugs-0.9", dict(KLS1, lug_height=0.01), KLS1_SOIL, 58.86, 0.9, dict(lug_effect=1.0)),
    ("ref-jlu-0.3-bt", dict(WHEEL, lam=1.0), SOIL, LOAD, 0.3, dict(bulldozing=True, tread=True)),
    ("ref-jlu-0.6-lam", WHEEL, dict(SOIL, gravity=1.62), 2500.0, 0.6, dict(lug_effect=0.5)),
]
WR_IDS = [case[0] for case in WR_CASES]


@pytest.mark.parametrize("case", WR_CASES, ids=WR_IDS)
def test_wong_reece_vertical_balance(case):
    _, wheel, soil, load, slip, kw = case
    a0, a1 = kw.get("a0", 0.4), kw.get("a1", 0.2)
    wr = scipy_model.wong_reece(wheel, soil, load, slip, **kw)
    assert wr["vertical_force"] == pytest.approx(load, rel=1e-12)
    r, th1 = wheel["diameter"] / 2, wr["entry_angle"]
    assert 0.0 < th1 < math.pi / 2
    assert wr["sinkage"] == pytest.approx(r * (1 - math.cos(th1)), rel=1e-14)
    assert wr["max_stress_angle"] == pytest.approx((a0 + a1 * slip) * th1, rel=1e-14)
    assert wr["exit_angle"] == wr["flat_angle"] == wr["deformation"] == 0.0
    assert wr["drawbar_pull"] == pytest.approx(wr["thrust"] + wr["tread_thrust"] - wr["compaction_resistance"]
                                               - wr["bulldozing_resistance"], rel=1e-14, abs=1e-12)
    assert (wr["bulldozing_resistance"] > 0) == kw.get("bulldozing", False)
    assert (wr["tread_thrust"] > 0) == (kw.get("tread", False) and wheel["lug_height"] > 0)


@pytest.mark.parametrize("case", WR_CASES, ids=WR_IDS)
def test_wong_reece_quadpack_and_gauss_rules_agree(case):
    _, wheel, soil, load, slip, kw = case
    a = scipy_model.wong_reece(wheel, soil, load, slip, method="quad", **kw)
    b = scipy_model.wong_reece(wheel, soil, load, slip, method="gauss", **kw)
    for name in WR_FORCES:
        assert abs(a[name] - b[name]) <= 1e-10 * load, name
    assert abs(a["torque"] - b["torque"]) <= 1e-10 * load * wheel["diameter"] / 2
    for name in ("sinkage", "entry_angle", "max_stress_angle"):
        assert a[name] == pytest.approx(b[name], rel=1e-10), name


def _wong_reece_n1_closed_forms(th1, thm):
    """n = 1, th2 = 0: int_0^th1 sigma/(k r) sin dt and  ... cos dt in closed form (rho != 1)."""
    rho, c1 = (th1 - thm) / thm, math.cos(th1)
    front_sin = 0.5 * (math.sin(th1) ** 2 - math.sin(thm) ** 2) + c1 * (c1 - math.cos(thm))
    rear_sin = 0.5 * ((c1 - math.cos(2 * thm)) / (1 - rho) + (c1 - 1.0) / (1 + rho)) - c1 * (1 - math.cos(thm))
    front_cos = (0.5 * (th1 - thm) + 0.25 * (math.sin(2 * th1) - math.sin(2 * thm))
                 - c1 * (math.sin(th1) - math.sin(thm)))
    rear_cos = 0.5 * (math.sin(th1) / (1 + rho) + (math.sin(2 * thm) - math.sin(th1)) / (1 - rho)) \
        - c1 * math.sin(thm)
    return front_sin + rear_sin, front_cos + rear_cos


@pytest.mark.parametrize("slip", [0.0, 0.3])
def test_wong_reece_sigma_integrals_match_closed_form_at_n_1(slip):
    """c = 0, n = 1: R_c and (for tan(phi) -> 0) the sigma-only balance b r int sigma cos = W
    against closed forms; independent of the factored endpoint weights."""
    soil = dict(DING_SOIL, n=1.0, c=0.0)
    wheel, load, r = DING, 80.0, DING["diameter"] / 2
    k = soil["kc"] / wheel["width"] + soil["kphi"]
    wr = scipy_model.wong_reece(wheel, soil, load, slip)
    i_sin, _ = _wong_reece_n1_closed_forms(wr["entry_angle"], wr["max_stress_angle"])
    assert wr["compaction_resistance"] == pytest.approx(wheel["width"] * k * r * r * i_sin, rel=1e-12)
    wr = scipy_model.wong_reece(wheel, dict(soil, phi=1e-13), load, slip)   # tau ~ 1e-13 sigma
    _, i_cos = _wong_reece_n1_closed_forms(wr["entry_angle"], wr["max_stress_angle"])
    assert wheel["width"] * k * r * r * i_cos == pytest.approx(load, rel=1e-11)
    assert wr["thrust"] == pytest.approx(0.0, abs=1e-10 * load)


def test_wong_reece_physics():
    slips = [0.0, 0.1, 0.2, 0.3]
    dp = [scipy_model.wong_reece(DING, DING_SOIL, 80.0, s)["drawbar_pull"] for s in slips]
    assert all(b > a for a, b in zip(dp, dp[1:])), dp           # DP rises with slip up to 0.3
    for s in (0.0, 0.3, 0.9):
        wr = scipy_model.wong_reece(DING, DING_SOIL, 80.0, s)
        assert wr["torque"] > 0.0 and wr["thrust"] > 0.0 and wr["compaction_resistance"] > 0.0
    lugged = dict(DING, lug_height=0.01)
    for s in (0.1, 0.3):
        smooth = scipy_model.wong_reece(lugged, DING_SOIL, 80.0, s, lug_effect=0.0)
        tips = scipy_model.wong_reece(lugged, DING_SOIL, 80.0, s, lug_effect=1.0)
        assert tips["thrust"] > smooth["thrust"] and tips["torque"] > smooth["torque"]
        assert smooth == scipy_model.wong_reece(DING, DING_SOIL, 80.0, s)   # lug_effect 0: r_s = r
    heavy = scipy_model.wong_reece(DING, DING_SOIL, 160.0, 0.3)
    assert heavy["sinkage"] > scipy_model.wong_reece(DING, DING_SOIL, 80.0, 0.3)["sinkage"]


def test_wong_reece_invalid_inputs_raise():
    with pytest.raises(ValueError, match="a0 \\+ a1\\*slip"):
        scipy_model.wong_reece(DING, DING_SOIL, 80.0, 0.5, a0=0.9, a1=0.2)      # = 1.0
    with pytest.raises(ValueError, match="a0 \\+ a1\\*slip"):
        scipy_model.wong_reece(DING, DING_SOIL, 80.0, 0.9, a0=0.5, a1=0.6)
    with pytest.raises(ValueError, match="a0 \\+ a1\\*slip"):
        scipy_model.wong_reece(DING, DING_SOIL, 80.0, 0.0, a0=0.0)
    with pytest.raises(ValueError, match="soil above the axle"):
        scipy_model.wong_reece(KLS1, KLS1_SOIL, 5000.0, 0.3)
    with pytest.raises(ValueError, match="slip"):
        scipy_model.wong_reece(DING, DING_SOIL, 80.0, 1.0)
    with pytest.raises(ValueError, match="lam"):
        scipy_model.wong_reece(dict(DING, lam=0.0), DING_SOIL, 80.0, 0.3)
    with pytest.raises(ValueError, match="k = kc/b"):
        scipy_model.wong_reece(DING, dict(DING_SOIL, kc=-1e6), 80.0, 0.3)
    with pytest.raises(ValueError, match="method"):
        scipy_model.wong_reece(DING, DING_SOIL, 80.0, 0.3, method="simpson")
