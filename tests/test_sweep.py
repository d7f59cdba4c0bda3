"""Tests of `flexwheel_jax.sweep`: shape and axis order, agreement with pointwise `traction`,
chunking, flagging of invalid points, eager validation, and sharding over 4 CPU devices.

Most tests reuse one grid (slip 4 x width 3 x diameter 3) so the compiled sweep is shared.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import flexwheel_jax as fw
from flexwheel_jax import status as st
from flexwheel_jax.sweep import AXIS_NAMES, TRACTION_FIELDS, Sweep, _prepare, sweep

LOAD = 4000.0
GRID = dict(slip=np.linspace(0.0, 0.7, 4), width=np.array([0.2, 0.3, 0.45]), diameter=np.array([0.8, 1.0, 1.3]))
FORCES = {"thrust", "tread_thrust", "compaction_resistance", "bulldozing_resistance", "drawbar_pull",
          "vertical_force"}


def assert_traction_close(result, reference, load, mask=None):
    """Every field: forces within 1e-11 of the load, torque within 1e-11 load*m, others relative 1e-11."""
    for name in TRACTION_FIELDS:
        got, want = np.asarray(getattr(result, name)), np.asarray(getattr(reference, name))
        if mask is not None:
            got, want = got[mask], want[mask]
        if name == "status":
            np.testing.assert_array_equal(got, want)
        elif name in FORCES or name == "torque":
            np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11 * load, err_msg=name)
        else:
            np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-14, err_msg=name)


def pointwise(load, check=True, **grid):
    """fw.traction on the broadcast (slip, width, diameter) grid."""
    slip, width, diameter = np.meshgrid(grid["slip"], grid["width"], grid["diameter"], indexing="ij")
    wheel = fw.REFERENCE_WHEEL.replace(width=width, diameter=diameter)
    return fw.traction(wheel, fw.JLU_M1, load, slip, check=check)


@pytest.fixture(scope="module")
def grid_result() -> Sweep:
    return sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, LOAD, **GRID)


def test_shape_axes_and_fields(grid_result):
    assert grid_result.axis_names == ("slip", "width", "diameter")
    assert grid_result.shape == (4, 3, 3)
    for name, values in GRID.items():
        np.testing.assert_array_equal(grid_result.axes[name], values)
    for name in TRACTION_FIELDS:
        assert getattr(grid_result, name).shape == (4, 3, 3)
        assert getattr(grid_result, name) is getattr(grid_result.traction, name)
        assert getattr(grid_result, name).flags["C_CONTIGUOUS"]          # arranged on the devices
    assert grid_result.drawbar_pull.dtype == np.float64
    assert grid_result.fixed["load"] == LOAD and grid_result.fixed["lam"] == 0.75
    assert grid_result.valid.all()
    assert all(np.isfinite(getattr(grid_result, f)).all() for f in TRACTION_FIELDS)


def test_matches_pointwise_traction(grid_result):
    assert_traction_close(grid_result, pointwise(LOAD, **GRID), LOAD)


@pytest.fixture(scope="module")
def reordered_chunked() -> Sweep:
    # Another keyword order, in chunks of 5 (36 points: padding and several chunks in both
    # stages); one compiled sweep serves the order test and the chunking test.
    return sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, LOAD, chunk_size=5,
                 diameter=GRID["diameter"], slip=GRID["slip"], width=GRID["width"])


def test_axis_order_follows_keywords(grid_result, reordered_chunked):
    assert reordered_chunked.axis_names == ("diameter", "slip", "width")
    assert reordered_chunked.shape == (3, 4, 3)
    assert reordered_chunked.axis("slip") == 1
    assert reordered_chunked.torque.flags["C_CONTIGUOUS"]
    for name in ("diameter", "slip", "width"):
        np.testing.assert_array_equal(reordered_chunked.axes[name], GRID[name])
    np.testing.assert_allclose(reordered_chunked.sinkage, np.transpose(grid_result.sinkage, (2, 0, 1)),
                               rtol=1e-13)


def test_chunking_gives_the_same_result(grid_result, reordered_chunked):
    axes = dict(diameter=GRID["diameter"], slip=GRID["slip"], width=GRID["width"])
    plan = _prepare(fw.REFERENCE_WHEEL, fw.JLU_M1, LOAD, axes, fw.Model(), fw.DEFAULT_NODES, 5,
                                 True).plan
    assert plan.chunk == 5 and plan.per_device == 40          # 8 chunks, 4 padding points
    assert plan.static_chunk <= 5 < plan.geometries_per_device
    for name in TRACTION_FIELDS:
        np.testing.assert_allclose(getattr(reordered_chunked, name),
                                   np.transpose(getattr(grid_result, name), (2, 0, 1)),
                                   rtol=1e-13, atol=1e-13, err_msg=name)


def test_soil_and_load_axes_equilibrium_model():
    loads, phis = np.array([3000.0, 4500.0]), np.radians([30.0, 36.0])
    model = fw.Model(sinkage="equilibrium")
    result = sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, load=loads, phi=phis, slip=0.3, model=model)
    assert result.axis_names == ("load", "phi") and result.shape == (2, 2)
    assert result.fixed["slip"] == pytest.approx(0.3)
    load, phi = np.meshgrid(loads, phis, indexing="ij")
    reference = fw.traction(fw.REFERENCE_WHEEL, fw.JLU_M1.replace(phi=phi), load, 0.3, model=model)
    assert_traction_close(result, reference, loads.max())
    np.testing.assert_allclose(result.vertical_force, load, rtol=1e-9)  # the model's defining balance
    columns = result.columns()
    assert list(columns)[:2] == ["load", "phi"] and all(len(v) == 4 for v in columns.values())
    np.testing.assert_array_equal(columns["load"], load.ravel())


@pytest.mark.parametrize("contact", ["flexible", "wong_reece"])
def test_equilibrium_along_a_slip_axis_starts_from_the_neighbouring_slips(contact):
    """A model with a per-point vertical balance and a slip axis: each device takes whole geometries
    and solves their slips in order, each from its neighbours' sinkages (`sweep._along_slips`). The
    numbers and flags are pointwise `fw.traction`'s (closed-form starts), also for unsorted slips,
    invalid points inside a row (Wong–Reece at 0.6 and 0.9 on the small wheel), a wholly invalid row
    and a padded batch of rows."""
    model = fw.Model(contact=contact, sinkage="equilibrium")
    slips = np.array([0.3, 0.05, 0.1, 0.9, 0.2, 0.0, 0.6])
    grid = dict(width=np.array([0.15, 0.4, 0.3]), slip=slips, diameter=np.array([0.35, 0.9, 1.2]))
    load = 9000.0
    plan = _prepare(fw.REFERENCE_WHEEL, fw.JLU_M1, load, grid, model, fw.DEFAULT_NODES, 2, True).plan
    rows = plan.per_device // len(slips)        # whole geometries per device, in batches of 2
    assert plan.slip_scan and plan.chunk == 2 and plan.per_device == rows * len(slips) and rows % 2 == 0
    assert rows * jax.device_count() > 9        # 9 geometries: padding rows on every device count
    result = sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, load, model=model, chunk_size=2, **grid)
    width, slip, diameter = np.meshgrid(grid["width"], slips, grid["diameter"], indexing="ij")
    reference = fw.traction(fw.REFERENCE_WHEEL.replace(width=width, diameter=diameter), fw.JLU_M1, load, slip,
                            model=model, check=False)
    np.testing.assert_array_equal(result.status, reference.status)
    assert not result.valid[0, :, 0].any() and result.valid[:, :, 1:].all()
    if contact == "wong_reece":
        np.testing.assert_array_equal(result.valid[1, :, 0], slips < 0.5)
    assert_traction_close(result, reference, load, mask=result.valid)
    np.testing.assert_allclose(result.vertical_force[result.valid], load, rtol=1e-9)


def test_invalid_points_are_flagged_not_raised(grid_result):
    # Same axis names and lengths as GRID (the compiled sweep is reused), extreme values:
    # a heavy load on tiny wheels (no equilibrium), high slip (soil above the axle), and
    # with check=False an out-of-range width.
    bad = dict(slip=np.array([0.0, 0.3, 0.6, 0.95]), width=np.array([-0.1, 0.05, 0.45]),
               diameter=np.array([0.1, 0.4, 1.3]))
    result = sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, 20000.0, check=False, **bad)
    assert all(np.isfinite(getattr(result, f)).all() for f in TRACTION_FIELDS)
    assert result.valid.any() and not result.valid.all()
    assert np.all(result.status[:, 0, :] & st.INVALID_INPUT)
    assert not np.any(result.status[:, 1:, :] & st.INVALID_INPUT)
    flags = np.bitwise_or.reduce(result.status.ravel())
    assert flags & (st.NO_STATIC_EQUILIBRIUM | st.SOIL_ABOVE_AXLE_STATIC | st.SOIL_ABOVE_AXLE)
    reference = pointwise(20000.0, check=False, **bad)
    np.testing.assert_array_equal(result.status & st.INVALID_INPUT, reference.status & st.INVALID_INPUT)
    inputs_ok = (reference.status & st.INVALID_INPUT) == 0
    np.testing.assert_array_equal(result.status[inputs_ok], reference.status[inputs_ok])
    assert_traction_close(result, reference, 20000.0, mask=result.valid)
    with pytest.raises(ValueError, match="Wheel.width = -0.1"):
        sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, 20000.0, **bad)


@pytest.mark.parametrize("kwargs, message", [
    (dict(slip=[0.1], widht=[0.3]), "'widht' is not a sweepable name"),
    (dict(slip=[0.1], rigid=[0.0]), "choices are static"),
    (dict(slip=[0.1], contact=["rigid"]), "choices are static"),
    (dict(width=[0.3]), "slip is required"),
    (dict(slip=[[0.1, 0.2]]), "must be 1-D"),
    (dict(slip=[]), "is empty"),
    (dict(slip=[0.1, 1.0]), "slip = 1 is outside the valid range"),
    (dict(slip=[0.1], phi=[34.6]), "Soil.phi is in radians"),
    (dict(slip=[0.1], lam=[0.5, 1.2]), "Wheel.lam = 1.2"),
    (dict(slip=[0.1], diameter=[1.0, np.nan]), "Wheel.diameter = nan"),
    (dict(slip=[0.1], kc=[-1e6, 0.0]), "Bekker modulus"),
    (dict(slip=[0.1], load=[4000.0]), "both positionally and as a keyword"),
    (dict(slip=[0.1], a0=[0.2, 1.0]), "Model.a0 = 1 is outside the valid range"),
    (dict(slip=[0.1], chunk_size=0), "chunk_size = 0 must be >= 1"),
])
def test_bad_calls_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("[", r"\[")):
        sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, LOAD, **kwargs)


def test_axis_names_cover_every_field():
    assert fw.sweep is sweep and fw.Sweep is Sweep  # the public names
    wheel_fields = {f.name for f in dataclasses.fields(fw.Wheel)}
    soil_fields = {f.name for f in dataclasses.fields(fw.Soil)}
    assert set(AXIS_NAMES) == wheel_fields | soil_fields | {"a0", "a1", "lug_effect", "load", "slip"}
    with pytest.raises(ValueError, match="positional load must be a scalar"):
        sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, np.array([1.0, 2.0]), slip=[0.1])


SHARDED = textwrap.dedent("""
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import flexwheel_jax as fw
    import importlib
    sw = importlib.import_module("flexwheel_jax.sweep")  # the module (fw.sweep is the function)
    grid = dict(slip=np.linspace(0.0, 0.7, 4), width=np.array([0.2, 0.3, 0.45]),
                diameter=np.array([0.8, 1.0, 1.3]))
    prepared = sw._prepare(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, grid, fw.Model(), fw.DEFAULT_NODES, None, True)
    flat = sw._run(prepared).drawbar_pull
    result = sw.sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, 4000.0, **grid)
    np.savez(sys.argv[1], **{name: getattr(result, name) for name in sw.TRACTION_FIELDS})
    shards = sorted(flat.addressable_shards, key=lambda s: s.index[0].start)
    print(json.dumps(dict(
        device_count=jax.device_count(),
        result_devices=result.device_count,
        spec_is_points=flat.sharding.spec == jax.sharding.PartitionSpec("points"),
        shard_devices=[s.device.id for s in shards],
        shard_sizes=[int(s.data.shape[0]) for s in shards],
        per_device=prepared.plan.per_device,
        flat=np.asarray(flat).tolist(),
    )))
""")


@pytest.fixture(scope="module", autouse=True)
def sharded_run(tmp_path_factory):
    """Start the 4-device subprocess when this module starts, so it runs alongside the other tests."""
    env = dict(os.environ)      # the suite's compile options stay; only a device-count flag goes
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if not f.startswith("--xla_force_host_platform_device_count"))
    env.update(JAX_NUM_CPU_DEVICES="4", JAX_PLATFORMS="cpu")
    out = tmp_path_factory.mktemp("sharded") / "sharded.npz"
    proc = subprocess.Popen([sys.executable, "-c", SHARDED, str(out)], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    yield proc, out
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


def test_sharded_over_four_cpu_devices(grid_result, sharded_run):
    proc, out = sharded_run
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr[-3000:]
    info = json.loads(stdout.strip().splitlines()[-1])
    assert info["device_count"] == 4 and info["result_devices"] == 4
    assert info["spec_is_points"]                                 # NamedSharding(mesh, P("points"))
    assert sorted(info["shard_devices"]) == [0, 1, 2, 3]          # one block per device
    assert info["shard_sizes"] == [info["per_device"]] * 4 and info["per_device"] == 9  # 36 points / 4
    sharded = np.load(out)
    for name in TRACTION_FIELDS:
        np.testing.assert_allclose(sharded[name], getattr(grid_result, name), rtol=1e-12, atol=1e-12, err_msg=name)
    # The device blocks, in order, are the single-device flat layout (geometry..., slip).
    internal = np.moveaxis(grid_result.drawbar_pull, 0, -1).ravel()
    np.testing.assert_allclose(np.asarray(info["flat"])[: internal.size], internal, rtol=1e-12, atol=1e-12)
    assert jax.device_count() == 1  # the comparison above was against this single-device process


def test_single_device_hint_names_the_fix():
    from flexwheel_jax.sweep import SINGLE_DEVICE_WARNING_POINTS, single_device_hint

    big = SINGLE_DEVICE_WARNING_POINTS
    hint = single_device_hint(big, 1, "cpu", 2)
    assert "JAX_NUM_CPU_DEVICES=2" in hint and f"{big:,} points" in hint
    assert single_device_hint(big, 2, "cpu", 2) is None          # already one device per core
    assert single_device_hint(big, 1, "cpu", 1) is None          # nothing to gain
    assert single_device_hint(big, 1, "gpu", 8) is None          # not about CPU cores
    assert single_device_hint(big - 1, 1, "cpu", 8) is None      # small sweeps stay quiet


def test_large_single_device_sweep_warns_once(monkeypatch, grid_result):
    import importlib

    sweep_module = importlib.import_module("flexwheel_jax.sweep")
    if len(jax.devices()) > 1:
        pytest.skip("runs with several devices")
    monkeypatch.setattr(sweep_module, "SINGLE_DEVICE_WARNING_POINTS", 1)
    monkeypatch.setattr(sweep_module, "_warned_single_device", False)
    monkeypatch.setattr(sweep_module.os, "cpu_count", lambda: 4)
    with pytest.warns(fw.SingleDeviceWarning, match="JAX_NUM_CPU_DEVICES=4"):
        again = sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, LOAD, **GRID)          # same plan: no recompilation
    np.testing.assert_array_equal(again.drawbar_pull, grid_result.drawbar_pull)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", fw.SingleDeviceWarning)             # the second call is quiet
        sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, LOAD, **GRID)


@pytest.mark.parametrize("name", ["flexible-lyasko", "wong_reece-lugs"])
def test_gradient_sweep_matches_the_pointwise_jacobian(name):
    """result.gradients[q][p] on the grid equals d q / d p of `traction_point` (reverse mode, point by
    point), for swept inputs, fixed inputs (phi, load) and the slip; invalid points flagged as usual."""
    from model_fixtures import MODELS, OUTPUTS, jacobian_fn, reference_parameters

    model = MODELS[name]
    grid = dict(slip=np.array([0.05, 0.35]), width=np.array([0.25, 0.4]), diameter=np.array([0.9, 1.2]))
    names = ("diameter", "width", "lam", "slip", "phi", "load", "a0")
    params = reference_parameters(load=3000.0)
    if name.startswith("wong_reece"):
        params["lug_height"] = params["lug_height"] * 4.0
    wheel = fw.REFERENCE_WHEEL.replace(lug_height=float(params["lug_height"]))
    result = sweep(wheel, fw.JLU_M1, 3000.0, model=model, gradients=names, **grid)
    assert set(result.gradients) == set(TRACTION_FIELDS) - {"status"}
    assert all(result.gradients["torque"][n].shape == result.shape for n in names)
    assert all(result.gradients["drawbar_pull"][n].flags["C_CONTIGUOUS"] for n in names)
    jacobian = jacobian_fn(model)
    for index in [(0, 0, 0), (1, 1, 1), (0, 1, 0)]:
        point = {**params, **{axis: jax.numpy.asarray(values[i])
                              for (axis, values), i in zip(grid.items(), index)}}
        expected = jacobian(point)
        assert int(result.status[index]) == 0
        for k, quantity in enumerate(OUTPUTS):
            for n in names:
                want = float(expected[n][k])
                got = float(result.gradients[quantity][n][index])
                assert got == pytest.approx(want, rel=1e-9, abs=1e-12 * max(abs(want), 1.0)), (quantity, n)


def test_gradient_sweep_rejects_unknown_names():
    with pytest.raises(ValueError, match="'radius': not an input"):
        sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, LOAD, gradients=("radius",), **GRID)
    with pytest.raises(ValueError, match="name an input twice"):
        sweep(fw.REFERENCE_WHEEL, fw.JLU_M1, LOAD, gradients=("width", "width"), **GRID)
