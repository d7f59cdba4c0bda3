"""float64 model against the slow adaptive-quadrature reference (experiments/scipy_model.py).

Every result within 1e-8: forces relative to the load, torque relative to load * radius,
lengths and angles relative to themselves. The spread covers the design box of the core
issue (D 0.4–2.0 m, B 0.1–0.8 m, lambda 0.3–1.0, load 100–20000 N, slip 0–0.95, soils with
n 0.5–1.5 and phi 20–45 deg); points the reference rejects must be flagged by the model.
"""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import flexwheel_jax as fw
import scipy_model

TOLERANCE = 1e-8
FORCES = ("thrust", "tread_thrust", "compaction_resistance", "bulldozing_resistance",
          "drawbar_pull", "vertical_force")
SELF_RELATIVE = ("sinkage", "entry_angle", "exit_angle", "flat_angle", "deformation")


def random_cases(count, seed):
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(count):
        wheel = dict(diameter=rng.uniform(0.4, 2.0), width=rng.uniform(0.1, 0.8), lam=rng.uniform(0.3, 1.0),
                     k1=178.21e3 * rng.uniform(0.5, 2.0), k2=4187.66e3 * rng.uniform(0.5, 2.0),
                     lug_height=rng.uniform(0.0, 0.01), rebound=rng.uniform(0.0, 0.6))
        soil = dict(n=rng.uniform(0.5, 1.5), kc=22.14e3 * rng.uniform(0.2, 3.0),
                    kphi=1438.5e3 * rng.uniform(0.3, 3.0), c=rng.uniform(0.0, 2000.0),
                    phi=math.radians(rng.uniform(20.0, 45.0)), K=rng.uniform(0.005, 0.04),
                    density=rng.uniform(1400.0, 2000.0), gravity=float(rng.choice([9.81, 1.62])))
        load = float(np.exp(rng.uniform(np.log(100.0), np.log(20000.0))))
        slip = rng.uniform(0.0, 0.95)
        cases.append((wheel, soil, load, slip))
    return cases


def batched(cases):
    wheel = fw.Wheel(**{k: jnp.asarray([c[0][k] for c in cases]) for k in cases[0][0] if k != "rigid"})
    soil = fw.Soil(**{k: jnp.asarray([c[1][k] for c in cases]) for k in cases[0][1]})
    load = jnp.asarray([c[2] for c in cases])
    slip = jnp.asarray([c[3] for c in cases])
    return wheel, soil, load, slip


def errors(model_value, reference, load, radius):
    out = {}
    for name in FORCES:
        out[name] = abs(model_value[name] - reference[name]) / load
    out["torque"] = abs(model_value["torque"] - reference["torque"]) / (load * radius)
    for name in SELF_RELATIVE:
        scale = max(abs(reference[name]), 1e-300)
        out[name] = abs(model_value[name] - reference[name]) / scale if reference[name] != 0 else abs(model_value[name])
    return out


@pytest.mark.parametrize("rigid", [False, True], ids=["flexible", "rigid"])
@pytest.mark.parametrize("sinkage_model", ["lyasko", "equilibrium"])
def test_traction_matches_adaptive_reference(sinkage_model, rigid):
    cases = random_cases(48, seed=11 + 2 * rigid)
    # Mix in points near the reference design so that plenty of valid points remain.
    cases += [(dict(scipy_model.REFERENCE_WHEEL, diameter=d, width=b),
               dict(scipy_model.JLU_M1, gravity=g), load, slip)
              for d, b, g, load, slip in [(0.8, 0.2, 1.62, 2700.0, 0.2), (1.2, 0.55, 1.62, 2700.0, 0.6),
                                          (1.0, 0.3, 9.81, 4000.0, 0.0), (2.0, 0.8, 9.81, 20000.0, 0.95),
                                          (0.4, 0.1, 9.81, 100.0, 0.5)]]
    for case in cases:
        case[0]["rigid"] = rigid
    model = fw.Model(contact="rigid" if rigid else "flexible", sinkage=sinkage_model)
    result = fw.traction(*batched(cases), model=model, check=False)
    assert_matches_reference(result, cases, lambda case: scipy_model.traction(*case[:4], sinkage_model=sinkage_model))


def assert_matches_reference(result, cases, reference_of):
    """Every case within TOLERANCE of `reference_of(case)`; a case the reference rejects (ValueError) is flagged."""
    valid = 0
    for index, case in enumerate(cases):
        wheel, load = case[0], case[2]
        try:
            reference = reference_of(case)
        except ValueError:
            assert int(result.status[index]) != 0, f"case {index}: reference rejects it, model calls it valid"
            continue
        assert int(result.status[index]) == 0, (index, fw.status.describe(int(result.status[index])))
        valid += 1
        values = {name: float(getattr(result, name)[index]) for name in FORCES + SELF_RELATIVE + ("torque",)}
        for name, err in errors(values, reference, load, 0.5 * wheel["diameter"]).items():
            assert err < TOLERANCE, (index, name, values[name], reference[name], err)
    assert valid >= 20, f"only {valid} valid cases"


@pytest.mark.parametrize("rigid", [False, True], ids=["flexible", "rigid"])
def test_static_state_matches_reference(rigid):
    cases = random_cases(30, seed=5 + rigid)
    result = fw.static_sinkage(*batched(cases)[:3], model=fw.Model(contact="rigid" if rigid else "flexible"),
                               check=False)
    valid = 0
    for index, (wheel, soil, load, _) in enumerate(cases):
        wheel["rigid"] = rigid
        try:
            reference = scipy_model.static_sinkage(wheel, soil, load)
        except ValueError:
            assert int(result.status[index]) != 0
            continue
        assert int(result.status[index]) == 0
        valid += 1
        for name in ("arc_force", "flat_force"):
            assert abs(float(getattr(result, name)[index]) - reference[name]) / load < TOLERANCE, name
        for name in ("deformation", "sinkage", "entry_angle", "flat_angle", "flat_length", "ground_pressure"):
            ref = reference[name]
            value = float(getattr(result, name)[index])
            err = abs(value - ref) / abs(ref) if ref != 0 else abs(value)
            assert err < TOLERANCE, (index, name, value, ref)
    assert valid >= 10


def wong_reece_cases(count, seed):
    """The design box with grousers (h 0–20 mm) and Wong–Reece coefficients (a0 0.2–0.6, a1 0–0.4)."""
    rng = np.random.default_rng(seed)
    cases = []
    for wheel, soil, load, slip in random_cases(count, seed):
        model = dict(a0=rng.uniform(0.2, 0.6), a1=rng.uniform(0.0, 0.4), lug_effect=rng.uniform(0.0, 1.0))
        wheel["lug_height"] = rng.uniform(0.0, 0.02)
        cases.append((wheel, soil, load, slip, model))
    return cases


@pytest.mark.parametrize("lugs", [False, True], ids=["smooth", "lugs"])
def test_wong_reece_matches_adaptive_reference(lugs):
    cases = wong_reece_cases(48, seed=31 + lugs)
    model = fw.Model(contact="wong_reece", tread="lugs" if lugs else "none",
                     bulldozing="source" if lugs else "none")
    wheel, soil, load, slip = batched([c[:4] for c in cases])
    coefficients = {k: jnp.asarray([c[4][k] for c in cases]) for k in ("a0", "a1", "lug_effect")}
    result = fw.traction(wheel, soil, load, slip, model=model.replace(**coefficients), check=False)

    def reference_of(case):
        w, s, w_load, w_slip, m = case
        return scipy_model.wong_reece(w, s, w_load, w_slip, a0=m["a0"], a1=m["a1"], bulldozing=lugs, tread=False,
                                      lug_effect=m["lug_effect"] if lugs else 0.0)

    assert_matches_reference(result, cases, reference_of)


def test_reference_wheel_values():
    """The reference wheel at 4000 N, slip 0.2 (values cross-checked with the SciPy reference)."""
    ref = scipy_model.traction(scipy_model.REFERENCE_WHEEL, scipy_model.JLU_M1, 4000.0, 0.2)
    tr = fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, 0.2)
    assert float(tr.drawbar_pull) == pytest.approx(ref["drawbar_pull"], abs=4000.0 * TOLERANCE)
    assert float(tr.torque) == pytest.approx(ref["torque"], abs=2000.0 * TOLERANCE)
