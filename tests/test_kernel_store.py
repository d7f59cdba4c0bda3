"""The store of exported kernels (`flexwheel_jax.kernel_store`): warm processes skip tracing."""

from __future__ import annotations

import dataclasses
import sys
import threading
from concurrent.futures import Future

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
    assert traced and len(list(store.glob("*.exported"))) == 1
    reference = jax.jit(_counting([]))(Pair(jnp.asarray(3.0)), x)
    np.testing.assert_array_equal(out["value"], reference["value"])
    # A new StoredJit of the same name stands for the next process: it reads the entry, never traces.
    again = []
    second = kernel_store.StoredJit(_counting(again), "pair")
    out2 = second(Pair(jnp.asarray(3.0)), x)
    assert again == []
    np.testing.assert_array_equal(out2["value"], out["value"])
    assert float(out2["total"]) == pytest.approx(2.5)


def _fresh(calls: list):
    """`_counting` with a constant new to this run in its output (`total` = sum(x) + salt): an XLA
    program that neither the run's compilation cache nor an earlier run's holds, so compiling it
    is never a cache hit. Returns (fn, salt)."""
    salt = float(np.random.default_rng().integers(1, 10**9)) / 10**9

    def fn(pair, x):
        calls.append(1)
        return {"value": pair.scale * x ** pair.power, "total": jnp.sum(x) + salt}
    return fn, salt


def test_a_new_process_loads_the_compiled_executable_without_the_entry(store, monkeypatch):
    """A kernel this process compiled is written as an executable beside its entry; the next process
    (a new StoredJit) loads it directly: no trace, no read of the entry, the same numbers."""
    x = jnp.linspace(0.0, 1.0, 7)
    fn, salt = _fresh([])
    out = kernel_store.StoredJit(fn, "pair")(Pair(jnp.asarray(3.0)), x)
    kernel_store.flush()
    (executable,) = store.glob("*.executable")
    assert executable.name.startswith(next(store.glob("*.exported")).stem)
    monkeypatch.setattr(kernel_store, "_read", lambda path: pytest.fail("the entry was read"))
    traced = []
    again = kernel_store.StoredJit(_fresh(traced)[0], "pair")(Pair(jnp.asarray(3.0)), x)
    assert traced == []
    np.testing.assert_array_equal(again["value"], out["value"])
    assert float(again["total"]) == pytest.approx(3.5 + salt, rel=1e-15)


def test_stored_says_whether_a_call_would_load_a_stored_executable(store):
    """`StoredJit.stored(*args)`: True once an executable of the arguments' signature is on disk (for
    any values, and for a new StoredJit of the same name: the next process), False before, for
    another signature, with the store off, for store=False and under a trace."""
    x = jnp.linspace(0.0, 1.0, 6)
    fn, _ = _fresh([])
    first = kernel_store.StoredJit(fn, "pair")
    assert not first.stored(Pair(jnp.asarray(2.0)), x)
    first(Pair(jnp.asarray(2.0)), x)
    kernel_store.flush()
    assert first.stored(Pair(jnp.asarray(5.0)), x)
    assert kernel_store.StoredJit(_fresh([])[0], "pair").stored(Pair(jnp.asarray(2.0)), x)
    assert not first.stored(Pair(jnp.asarray(2.0)), x[:3])
    assert not first.stored(Pair(jnp.asarray(2.0), power=3), x)
    assert not kernel_store.StoredJit(fn, "pair", store=False).stored(Pair(jnp.asarray(2.0)), x)
    seen = []
    jax.jit(lambda s: seen.append(first.stored(Pair(s), x)) or s)(jnp.asarray(1.0))
    assert seen == [False]
    kernel_store.disable()
    assert not first.stored(Pair(jnp.asarray(2.0)), x)


def test_an_executable_that_cannot_be_loaded_falls_back_to_the_entry(store):
    fn, _ = _fresh([])
    kernel_store.StoredJit(fn, "pair")(Pair(jnp.asarray(3.0)), jnp.ones(4))
    kernel_store.flush()
    (executable,) = store.glob("*.executable")
    executable.write_bytes(b"not an executable")
    traced = []
    out = kernel_store.StoredJit(_counting(traced), "pair")(Pair(jnp.asarray(2.0)), jnp.ones(4))
    assert traced == []                                   # loaded from the entry, not traced
    np.testing.assert_allclose(out["value"], 2.0)


def test_an_executable_that_fails_to_run_is_deleted_and_the_entry_used(store, monkeypatch):
    """A stored executable that loads but whose code is missing fails when it runs ("NOT_FOUND:
    Function ... not found", an executable serialized after XLA had loaded it): the first call's
    failure deletes the file, and the kernel comes from its entry, with the right numbers."""
    from jax.experimental import serialize_executable

    fn, _ = _fresh([])
    kernel_store.StoredJit(fn, "pair")(Pair(jnp.asarray(3.0)), jnp.ones(4))
    kernel_store.flush()
    (executable,) = store.glob("*.executable")

    def broken(*args, **kwargs):
        def run(*leaves):
            raise jax.errors.JaxRuntimeError("NOT_FOUND: Function iota.137_kernel not found (type id: 1)")
        return run

    monkeypatch.setattr(serialize_executable, "deserialize_and_load", broken)
    traced = []
    stored = kernel_store.StoredJit(_counting(traced), "pair")
    out = stored(Pair(jnp.asarray(2.0)), jnp.ones(4))
    np.testing.assert_allclose(out["value"], 2.0)
    assert traced == [] and not executable.exists()          # the entry's kernel; the file is gone
    np.testing.assert_allclose(stored(Pair(jnp.asarray(5.0)), jnp.ones(4))["value"], 5.0)


def test_a_kernel_read_from_the_compilation_cache_writes_no_executable(store):
    """XLA's CPU executables loaded from a serialization serialize without their kernels: a kernel
    whose compilation was a compilation-cache hit is not written. The first process compiles (and
    the run's cache keeps the compiled kernel); without its executable, the next one's compilation
    is a cache hit, and nothing is written."""
    if not jax.config.jax_compilation_cache_dir:
        pytest.skip("the compilation cache is off (FLEXWHEEL_CACHE_DIR=off): no compilation is a hit")
    fn, _ = _fresh([])
    kernel_store.StoredJit(fn, "pair")(Pair(jnp.asarray(3.0)), jnp.ones(2))
    kernel_store.flush()
    (executable,) = store.glob("*.executable")
    executable.unlink()
    hits = kernel_store._cache_hits()
    out = kernel_store.StoredJit(fn, "pair")(Pair(jnp.asarray(3.0)), jnp.ones(2))
    np.testing.assert_allclose(out["value"], 3.0)
    kernel_store.flush()
    assert kernel_store._cache_hits() == hits + 1
    assert len(list(store.glob("*.exported"))) == 1 and list(store.glob("*.executable")) == []


def test_cache_hits_count_this_threads_events_only():
    before = kernel_store._cache_hits()
    jax.monitoring.record_event("/jax/compilation_cache/cache_hits")
    jax.monitoring.record_event("/jax/compilation_cache/compile_requests_use_cache")   # not a hit
    assert kernel_store._cache_hits() == before + 1
    other = threading.Thread(target=jax.monitoring.record_event, args=("/jax/compilation_cache/cache_hits",))
    other.start()
    other.join()
    assert kernel_store._cache_hits() == before + 1


def test_the_executables_key_follows_the_compile_settings(tmp_path, monkeypatch):
    entry = tmp_path / "pair-0123.exported"
    at = lambda options: kernel_store._executable_path(entry, options)
    assert at({"xla_backend_optimization_level": 0}) != at({"xla_backend_optimization_level": 1})
    assert at(None) == at({}) and at(None).name.startswith("pair-0123-") and at(None).suffix == ".executable"
    before = at(None)
    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=2")
    assert at(None) != before


def test_shapes_static_fields_and_static_keys_make_their_own_entries(store):
    fn = _counting([])
    stored = kernel_store.StoredJit(fn, "pair")
    stored(Pair(jnp.asarray(3.0)), jnp.ones(5))
    stored(Pair(jnp.asarray(3.0)), jnp.ones(6))                   # another shape
    cubed = stored(Pair(jnp.asarray(3.0), power=3), jnp.full(5, 2.0))   # another static field
    kernel_store.StoredJit(fn, "pair", static_key=7)(Pair(jnp.asarray(3.0)), jnp.ones(5))
    assert len(list(store.glob("*.exported"))) == 4
    np.testing.assert_allclose(cubed["value"], 24.0)


@pytest.mark.parametrize("one_shot", [False, True])
def test_under_a_trace_it_is_the_plain_jit_and_differentiates(store, monkeypatch, one_shot):
    """Under a trace the kernel is a nested `jax.jit`, without its compiler options (JAX takes them only
    on a top-level `jit`)."""
    from flexwheel_jax import cache

    for name, level in (("one_shot_compiler_options", 0), ("long_run_compiler_options", 1)):
        monkeypatch.setattr(cache, name, lambda level=level: {"xla_backend_optimization_level": level})
    stored = kernel_store.StoredJit(lambda pair, x: {"value": pair.scale * x ** pair.power}, "pair",
                                    one_shot=one_shot)
    grad = jax.grad(lambda s: stored(Pair(s), jnp.asarray(2.0))["value"])(jnp.asarray(3.0))
    assert float(grad) == pytest.approx(4.0)
    assert float(jax.jit(lambda s: stored(Pair(s), jnp.asarray(2.0))["value"])(3.0)) == pytest.approx(12.0)
    assert list(store.iterdir()) == []


def test_an_unreadable_entry_is_exported_again(store):
    stored = kernel_store.StoredJit(_counting([]), "pair")
    stored(Pair(jnp.asarray(3.0)), jnp.ones(3))
    kernel_store.flush()        # the executable is written in the background: wait for it before removing it
    (entry,) = store.glob("*.exported")
    for executable in store.glob("*.executable"):       # as on a machine that has not compiled it
        executable.unlink()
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


def test_a_prefetched_kernel_loads_in_the_background_and_the_call_uses_it(store):
    x = jnp.linspace(0.0, 1.0, 4)
    kernel_store.StoredJit(_counting([]), "pair")(Pair(jnp.asarray(3.0)), x)       # the entry on disk
    traced, threads = [], []

    def fn(pair, x):
        threads.append(threading.current_thread().name)
        return _counting(traced)(pair, x)

    stored = kernel_store.StoredJit(fn, "pair")
    stored.prefetch(Pair(jnp.asarray(-1.0)), jnp.zeros(4))        # values do not matter, shapes do
    (pending,) = stored._calls.values()
    assert isinstance(pending, Future)
    out_tree, compiled = pending.result(timeout=120)
    assert traced == [] and threads == []                          # read from disk, not traced
    out = stored(Pair(jnp.asarray(3.0)), x)
    assert not isinstance(next(iter(stored._calls.values())), Future)
    np.testing.assert_array_equal(out["value"], 3.0 * x ** 2)


def test_a_kernel_made_with_store_false_is_the_plain_jit(store):
    """store=False (a closure over user code the key cannot describe): no entry is written or
    read, and `prefetch` does nothing, with the store on."""
    stored = kernel_store.StoredJit(_counting([]), "pair", store=False)
    stored.prefetch(Pair(jnp.asarray(3.0)), jnp.ones(4))
    assert stored._calls == {}
    out = stored(Pair(jnp.asarray(3.0)), jnp.ones(4))
    np.testing.assert_array_equal(out["value"], 3.0)
    assert list(store.iterdir()) == [] and stored._calls == {}


def test_a_prefetch_exports_a_missing_entry_off_the_main_thread(store):
    threads = []

    def fn(pair, x):
        threads.append(threading.current_thread().name)
        return {"value": pair.scale * x ** pair.power}

    stored = kernel_store.StoredJit(fn, "pair")
    stored.prefetch(Pair(jnp.asarray(2.0)), jnp.ones(3))
    stored.prefetch(Pair(jnp.asarray(5.0)), jnp.ones(3))         # the same signature: nothing more
    out = stored(Pair(jnp.asarray(2.0)), 3.0 * jnp.ones(3))
    np.testing.assert_allclose(out["value"], 18.0)
    assert len(threads) == 1 and threads[0].startswith("kernel-store")
    assert len(list(store.glob("*.exported"))) == 1


def test_a_failed_prefetch_raises_at_the_call(store):
    def fn(pair, x):
        raise RuntimeError("broken kernel")

    stored = kernel_store.StoredJit(fn, "broken")
    stored.prefetch(Pair(jnp.asarray(2.0)), jnp.ones(3))
    with pytest.raises(RuntimeError, match="broken kernel"):
        stored(Pair(jnp.asarray(2.0)), jnp.ones(3))


def test_off_or_under_a_trace_a_prefetch_does_nothing(store):
    stored = kernel_store.StoredJit(_counting([]), "pair")
    jax.jit(lambda s: stored.prefetch(Pair(s), jnp.ones(2)) or s)(jnp.asarray(1.0))
    assert stored._calls == {}
    kernel_store.disable()
    stored.prefetch(Pair(jnp.asarray(2.0)), jnp.ones(2))
    assert stored._calls == {}


def test_prefetched_traction_equals_the_plain_call(store, monkeypatch):
    """`fw.prefetch_traction` loads the kernel a later `fw.traction` of the same shapes runs."""
    module = sys.modules["flexwheel_jax.traction"]
    monkeypatch.setattr(module, "_TRACTION_MAPS", {})
    wheel = fw.Wheel(diameter=1.0, width=0.3, lam=0.75)
    slips = np.array([0.1, 0.3, 0.5])
    fw.prefetch_traction(wheel.replace(width=0.4), fw.JLU_M1, 2500.0, np.zeros(3), model=fw.Model(contact="rigid"))
    (kernel,) = module._TRACTION_MAPS.values()
    (pending,) = kernel._calls.values()
    assert isinstance(pending, Future)
    stored = fw.traction(wheel, fw.JLU_M1, 3000.0, slips, model=fw.Model(contact="rigid"))
    assert len(kernel._calls) == 1                                 # the call used the prefetched entry
    monkeypatch.setattr(module, "_TRACTION_MAPS", {})
    kernel_store.disable()
    plain = fw.traction(wheel, fw.JLU_M1, 3000.0, slips, model=fw.Model(contact="rigid"))
    for name in ("drawbar_pull", "torque", "sinkage", "status"):
        np.testing.assert_array_equal(getattr(stored, name), getattr(plain, name))


def test_a_prefetch_keeps_the_callers_precision_context(store):
    """The background thread sees JAX's global settings; a prefetch made inside `jax.enable_x64(False)`
    still traces in float32 and writes the entry the same call would read without a prefetch."""
    assert jax.config.jax_enable_x64                              # the suite runs in float64
    seen = []

    def fn(pair, x):
        seen.append(bool(jax.config.jax_enable_x64))
        return {"value": pair.scale * x ** pair.power}

    with jax.enable_x64(False):
        stored = kernel_store.StoredJit(fn, "pair")
        args = (Pair(jnp.asarray(2.0)), jnp.arange(3.0))
        stored.prefetch(*args)
        out = stored(*args)
        assert out["value"].dtype == jnp.float32 and seen == [False]
        again = []
        kernel_store.StoredJit(lambda p, x: again.append(1) or fn(p, x), "pair")(*args)
        assert again == []                                         # read from the prefetch's entry
    np.testing.assert_allclose(out["value"], [0.0, 2.0, 8.0])


def test_prefetches_take_their_turns_in_the_order_they_were_asked_for():
    """`_Turns`: loads run their tracing step in ticket order, whatever order their threads start
    in; a direct call (no ticket) does not wait for them."""
    import contextlib

    turns = kernel_store._Turns()
    first, *later = [turns.ticket() for _ in range(4)]
    order = []

    def load(ticket):
        with turns.turn(ticket):
            order.append(ticket)

    with contextlib.ExitStack() as holding:
        holding.enter_context(turns.turn(first))                    # the first load is tracing
        threads = [threading.Thread(target=load, args=(t,)) for t in reversed(later)]
        for thread in threads:
            thread.start()
        with turns.turn(None):
            order.append("direct")
        assert order == ["direct"]                                  # the later tickets wait for the first
    for thread in threads:
        thread.join(timeout=60)
    assert order == ["direct"] + later


def test_a_one_shot_kernel_compiles_with_the_one_shot_options(store, monkeypatch):
    """`one_shot=True` hands `cache.one_shot_compiler_options()` to XLA (the stored and the plain path);
    other kernels `cache.long_run_compiler_options()`. The padded small batches of `fw.traction` are one-shot."""
    from jax._src import stages

    from flexwheel_jax import cache

    o0, o1 = {"xla_backend_optimization_level": 0}, {"xla_backend_optimization_level": 1}
    monkeypatch.setattr(cache, "one_shot_compiler_options", lambda: dict(o0))
    monkeypatch.setattr(cache, "long_run_compiler_options", lambda: dict(o1))
    seen = []
    compile_ = stages.Lowered.compile
    monkeypatch.setattr(stages.Lowered, "compile",
                        lambda self, compiler_options=None, **kw: seen.append(compiler_options)
                        or compile_(self, compiler_options, **kw))
    x = jnp.linspace(0.0, 1.0, 3)
    one_shot = kernel_store.StoredJit(_counting([]), "pair", one_shot=True)(Pair(jnp.asarray(2.0)), x)
    kernel_store.StoredJit(_counting([]), "pair", static_key="other")(Pair(jnp.asarray(2.0)), x)
    assert seen == [o0, o1]
    np.testing.assert_allclose(one_shot["value"], 2.0 * x ** 2, rtol=1e-15)
    assert kernel_store.StoredJit(_counting([]), "pair", one_shot=True, store=False)._compiler_options() == o0
    assert kernel_store.StoredJit(_counting([]), "pair", store=False)._compiler_options() == o1
    module = sys.modules["flexwheel_jax.traction"]
    assert module._traction_map(fw.DEFAULT_NODES, small=True).one_shot
    assert not module._traction_map(fw.DEFAULT_NODES).one_shot


def test_a_turn_that_will_never_be_taken_does_not_block_the_later_ones():
    """A ticket given up (its submission failed, e.g. at exit) is skipped: the next load does not wait for it."""
    turns = kernel_store._Turns()

    class ClosedPool:
        def submit(self, fn, *args):
            raise RuntimeError("cannot schedule new futures after shutdown")

    with pytest.raises(RuntimeError, match="after shutdown"):
        turns.submit(ClosedPool(), lambda ticket: None)
    entered = threading.Event()

    def load():
        with turns.turn(turns.ticket()):          # ticket 1: ticket 0 was given up
            entered.set()

    thread = threading.Thread(target=load)
    thread.start()
    thread.join(timeout=60)
    assert entered.is_set()


def test_a_single_point_problems_optimiser_kernel_is_one_shot_and_the_others_are_not():
    """`optimizer.one_shot_problem`: LLVM -O0 (under the fast options) for the kernel a single-point
    problem runs once per script; a mission's or a robust problem's kernel keeps the process's options."""
    from pathlib import Path

    import flexwheel_jax.design as fwd
    from flexwheel_jax.design import optimizer

    problems = Path(__file__).resolve().parents[1] / "optimize" / "problems"
    one_shot = {path.name: optimizer._Runner(fwd.load_problem(path), fwd.Options()).kernel.one_shot
                for path in sorted(problems.glob("*.toml"))}
    assert one_shot == {"pressurized_rover.toml": True, "pressurized_rover_mission.toml": False,
                        "pressurized_rover_mission_robust.toml": False, "pressurized_rover_robust.toml": False}
