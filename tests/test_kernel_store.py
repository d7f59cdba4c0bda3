"""The store of exported kernels (`flexwheel_jax.kernel_store`): warm processes skip tracing."""

from __future__ import annotations

import dataclasses
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexwheel_jax as fw
from flexwheel_jax import kernel_store


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Pair:
    scale: jax.Array
    power: int = dataclasses.field(default=2, metadata=dict(static=True))


def _counting(calls: list):
    def fn(pair, x):
        calls.append(1)                     # runs only while the function is traced
        return {"value": pair.scale * x ** pair.power, "total": jnp.sum(x)}
    return fn


def test_a_new_process_loads_the_kernel_without_tracing(store):
    x = jnp.linspace(0.0, 1.0, 5)
    traced = []
    first = kernel_store.StoredJit(_counting(traced), "pair")
    out = first(Pair(jnp.asarray(3.0)), x)
    assert traced and len(list(store.iterdir())) == 1
    reference = jax.jit(_counting([]))(Pair(jnp.asarray(3.0)), x)
    np.testing.assert_array_equal(out["value"], reference["value"])
    # A new StoredJit of the same name stands for the next process: it reads the entry, never traces.
    again = []
    second = kernel_store.StoredJit(_counting(again), "pair")
    out2 = second(Pair(jnp.asarray(3.0)), x)
    assert again == []
    np.testing.assert_array_equal(out2["value"], out["value"])
    assert float(out2["total"]) == pytest.approx(2.5)


def test_shapes_static_fields_and_static_keys_make_their_own_entries(store):
    fn = _counting([])
    stored = kernel_store.StoredJit(fn, "pair")
    stored(Pair(jnp.asarray(3.0)), jnp.ones(5))
    stored(Pair(jnp.asarray(3.0)), jnp.ones(6))                   # another shape
    cubed = stored(Pair(jnp.asarray(3.0), power=3), jnp.full(5, 2.0))   # another static field
    kernel_store.StoredJit(fn, "pair", static_key=7)(Pair(jnp.asarray(3.0)), jnp.ones(5))
    assert len(list(store.iterdir())) == 4
    np.testing.assert_allclose(cubed["value"], 24.0)


def test_under_a_trace_it_is_the_plain_jit_and_differentiates(store):
    stored = kernel_store.StoredJit(lambda pair, x: {"value": pair.scale * x ** pair.power}, "pair")
    grad = jax.grad(lambda s: stored(Pair(s), jnp.asarray(2.0))["value"])(jnp.asarray(3.0))
    assert float(grad) == pytest.approx(4.0)
    assert list(store.iterdir()) == []


def test_an_unreadable_entry_is_exported_again(store):
    stored = kernel_store.StoredJit(_counting([]), "pair")
    stored(Pair(jnp.asarray(3.0)), jnp.ones(3))
    (entry,) = store.iterdir()
    entry.write_bytes(b"not an exported kernel")
    traced = []
    out = kernel_store.StoredJit(_counting(traced), "pair")(Pair(jnp.asarray(3.0)), jnp.ones(3))
    assert traced and entry.stat().st_size > 100
    np.testing.assert_allclose(out["value"], 3.0)


def test_off_it_writes_nothing(tmp_path):
    previous = kernel_store.directory()
    kernel_store.disable()
    try:
        out = kernel_store.StoredJit(_counting([]), "pair")(Pair(jnp.asarray(2.0)), jnp.ones(2))
    finally:
        if previous is not None:
            kernel_store.enable(previous)
    np.testing.assert_allclose(out["value"], 2.0)
    assert not (tmp_path / "exported").exists()


def test_traction_through_the_store_equals_the_plain_kernel(store, monkeypatch):
    """`fw.traction` (eager) goes through the store: the same numbers, bit for bit, as without it."""
    module = sys.modules["flexwheel_jax.traction"]
    # fresh traction kernels: this process's own may already hold the padded shape in memory
    monkeypatch.setattr(module, "_TRACTION_MAPS", {})
    wheel = fw.Wheel(diameter=1.0, width=0.3, lam=0.75)
    slips = jnp.linspace(0.05, 0.6, 4)
    model = fw.Model(contact="wong_reece")
    stored = fw.traction(wheel, fw.JLU_M1, 3000.0, slips, model=model)
    assert any(p.name.startswith("traction-") for p in store.iterdir())
    kernel_store.disable()
    monkeypatch.setattr(module, "_TRACTION_MAPS", {})
    plain = fw.traction(wheel, fw.JLU_M1, 3000.0, slips, model=model)
    pointwise = jax.jit(jax.vmap(lambda s: fw.traction_point(wheel, fw.JLU_M1, 3000.0, s, model)))(slips)
    for name in ("drawbar_pull", "torque", "sinkage", "status"):
        np.testing.assert_array_equal(getattr(stored, name), getattr(plain, name))
        # the padded batch of a small call changes nothing but the rounding of the vectorised code
        np.testing.assert_allclose(getattr(stored, name), getattr(pointwise, name), rtol=1e-13, atol=0)
