"""Exported kernels on disk (`jax.export`): a warm run skips tracing and lowering.

The persistent compilation cache (`flexwheel_jax.cache`) keeps XLA's compiled kernels, but a
new process still traces and lowers every kernel before it can look the compiled one up:
2-10 s for the optimiser's kernels, 0.5-2 s per model family (docs/performance.md). A
`StoredJit` keeps, beside that cache, each argument signature's lowered kernel as a
serialized `jax.export.Exported`. A later process deserializes it (milliseconds), lowers
only a call to it, and finds the compiled kernel in the compilation cache.

Key of an entry: the kernel's name and static key, the argument tree (with its static
fields, e.g. a `Model`'s choices) and every leaf's shape, dtype and weak type, the jax,
jaxlib and optax versions, the x64 and dtype-promotion settings, and a hash of the library's source
files. Any change to the library therefore writes new entries; old ones are never read
again, and deleting the directory is always safe.

Beside each entry, the store keeps the kernel's compiled executable (`jax.experimental.
serialize_executable`) once this process has compiled it itself: a later process on the same
machine, with the same XLA flags and compiler options, loads it directly, skipping the entry's
deserialization, the lowering of its call and the compilation cache's lookup (the optimiser's
kernel: 0.73 s of lowering and 0.83 s of cache retrieval before, about 0.5-0.7 s now;
docs/performance.md, "Warm runs"). Its key adds the compiler options, ``XLA_FLAGS``, the devices
and the host's CPU (model and instruction-set flags: XLA compiles for the host's CPU). An
executable read from the compilation cache is not written (XLA's CPU executables loaded from a
serialization serialize without their kernels), and one that cannot be read or loaded is
ignored: the kernel is then loaded from its entry as before.

`StoredJit.prefetch(*args)` loads (or exports and compiles) the entry for the arguments' shapes
in a background thread, while the caller goes on: XLA releases the GIL while it deserializes
or compiles, so a process that knows its next kernels loads them on both cores (a warm
`flexwheel predict` loads its four model families' kernels side by side). Tracing and
lowering hold the GIL, so the prefetches trace one at a time, in the order they were asked
for, each while the earlier ones compile: the first kernel asked for is ready first instead
of sharing the interpreter with every other (a cold `size_wheel.py` traced its optimiser
kernel in 7.3 s beside two other traces, against 2.6 s alone; docs/performance.md).

A kernel made with ``one_shot=True`` (one that runs once or a few times on a small batch)
compiles with `cache.one_shot_compiler_options()`: LLVM -O0 when the process uses the fast
compile options, else the process's options. Every other kernel compiles with
`cache.long_run_compiler_options()`: LLVM -O1 in a process whose own level is -O0
(``FLEXWHEEL_XLA_OPTIONS=short-runs``, the test suite), else the process's options.

The store is on only after `enable(path)`, which `cache.enable_compilation_cache()` calls
(the scripts and the command line, never the library on import). Off, or under a trace
(inside `jit`/`vmap`/`grad`), a `StoredJit` is the plain `jax.jit` of its function; the
numbers are the same either way (the same StableHLO, compiled by the same XLA).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import itertools
import os
import pickle
import tempfile
import threading
import warnings
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Hashable

import jax
import jaxlib

__all__ = ["StoredJit", "enable", "disable", "directory", "flush"]

_DIRECTORY: Path | None = None
_SOURCE_HASH: str | None = None
_LOADER: ThreadPoolExecutor | None = None
_typeof = getattr(jax, "typeof", None) or jax.core.get_aval      # jax.typeof from jax 0.4.36 on


def enable(path: Path | str) -> Path | None:
    """Store exported kernels in `path` (created if needed); returns it, or None (with a warning)
    when the directory cannot be created."""
    global _DIRECTORY
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        warnings.warn(f"exported-kernel store disabled: cannot create {path} ({error})", stacklevel=2)
        _DIRECTORY = None
        return None
    _DIRECTORY = path
    return path


def disable() -> None:
    """Switch the store off (kernels are traced and lowered in every process again)."""
    global _DIRECTORY
    _DIRECTORY = None


def directory() -> Path | None:
    """The store's directory, or None when it is off."""
    return _DIRECTORY


def _source_hash() -> str:
    """sha256 of every source file of the package (path and bytes), computed once per process."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        package = Path(__file__).resolve().parent
        digest = hashlib.sha256()
        for file in sorted(package.rglob("*.py")):
            digest.update(file.relative_to(package).as_posix().encode())
            digest.update(file.read_bytes())
        _SOURCE_HASH = digest.hexdigest()
    return _SOURCE_HASH


def _signature(aval) -> str:
    """shape, dtype and weak type of one argument (what the exported kernel's input must match)."""
    return f"{aval.shape}:{aval.dtype}:{int(getattr(aval, 'weak_type', False))}"


class StoredJit:
    """`jax.jit(fn)` whose lowered kernels persist on disk between processes (module docstring).

    Args:
        fn: a function of pytree arguments returning a pytree of arrays. Every argument is traced
            (static values belong in the pytree structure or in `static_key`).
        name: a label for the entries' file names.
        static_key: anything hashable and `repr`-stable that `fn` closes over and that changes
            its computation (node counts, option values).
        store: False for a function whose computation the key cannot describe (it closes over
            user code, e.g. a Python mass model): it is then always the plain `jax.jit`, and
            `prefetch` does nothing.
        one_shot: True for a kernel that runs once or a few times on a small batch: it compiles
            with `cache.one_shot_compiler_options()` (LLVM -O0 under the fast compile options);
            False: with `cache.long_run_compiler_options()` (LLVM -O1 under the short-run options).
    """

    def __init__(self, fn: Callable, name: str, static_key: Hashable = (), store: bool = True,
                 one_shot: bool = False):
        self.fn = fn
        self.name = name
        self.static_key = static_key
        self.store = store
        self.one_shot = one_shot
        self._jitted: Callable | None = None
        self._nested: Callable | None = None
        self._calls: dict[tuple, tuple | Future] = {}     # signature -> (out_tree, compiled) or a prefetch

    @property
    def jitted(self) -> Callable:
        """The plain `jax.jit` of `fn` (with this kernel's compiler options; made at its first use,
        after the script has chosen its compile options)."""
        if self._jitted is None:
            self._jitted = jax.jit(self.fn, compiler_options=self._compiler_options())
        return self._jitted

    def _nested_jit(self) -> Callable:
        """`fn`'s `jax.jit` without compiler options, for a call under a trace (JAX accepts
        compiler options only on a top-level `jit`: the enclosing computation's apply); the
        plain `jitted` itself when this kernel has none."""
        if self._nested is None:
            self._nested = self.jitted if self._compiler_options() is None else jax.jit(self.fn)
        return self._nested

    def _compiler_options(self) -> dict | None:
        from .cache import long_run_compiler_options, one_shot_compiler_options

        return one_shot_compiler_options() if self.one_shot else long_run_compiler_options()

    def __call__(self, *args):
        stored = _stored_call(args) if self.store else None
        if stored is None:
            # Only a kernel with compiler options has a separate nested jit; the others skip the
            # argument traversal that finds out whether the call is traced.
            nested = self._nested_jit()
            return (nested if nested is not self.jitted and _traced(args) else self.jitted)(*args)
        leaves, signature = stored
        entry = self._calls.get(signature)
        if entry is None:
            entry = self._load_or_export(*signature)
        elif isinstance(entry, Future):         # prefetched: wait for it (its error, if any, raises here)
            entry = entry.result()
        self._calls[signature] = entry
        out_tree, call = entry
        if isinstance(call, _StoredExecutable) and not call.checked:
            try:                                # its first call, waited for: a broken file fails here
                return jax.tree_util.tree_unflatten(out_tree, call.first(*leaves))
            except jax.errors.JaxRuntimeError:
                call.discard()
                entry = self._calls[signature] = self._load_or_export(*signature, executables=False)
                out_tree, call = entry
        return jax.tree_util.tree_unflatten(out_tree, call(*leaves))

    def prefetch(self, *args) -> None:
        """Load (or export and compile) the kernel for `args`' signature in a background thread.

        Args:
            *args: arguments of the shapes, dtypes and tree structure of a later call (their
                values do not matter).

        The later call waits for the load instead of doing it. Nothing happens when the store
        is off, for an object made with `store=False`, under a trace, or for a signature this
        object has already loaded or prefetched.
        """
        stored = _stored_call(args) if self.store else None
        if stored is None or stored[1] in self._calls:
            return
        signature = stored[1]
        # The thread sees JAX's global settings, not this thread's `with` contexts: the entry's
        # key is made here, and the thread traces (when it exports) under this thread's settings.
        path = self._path(*signature)
        x64, promotion = jax.config.jax_enable_x64, jax.config.jax_numpy_dtype_promotion

        def load(turn):
            with _enable_x64(x64), jax.numpy_dtype_promotion(promotion):
                return self._load_or_export(*signature, path=path, turn=turn)

        self._calls[signature] = _TURNS.submit(_loader(), load)

    def stored(self, *args) -> bool:
        """Whether a call with `args`' signature would load its compiled executable from the store
        (written by an earlier process on this machine with this process's compile settings), so
        that it neither traces nor compiles. False when the store is off, for an object made with
        `store=False` or under a trace. A call or `prefetch` of a signature whose executable is not
        stored exports (traces and lowers) and compiles it, unless the compilation cache has it.

        Args:
            *args: arguments of the shapes, dtypes and tree structure of the call (their values do
                not matter).
        """
        stored = _stored_call(args) if self.store else None
        if stored is None:
            return False
        entry = self._calls.get(stored[1])
        if entry is not None and not isinstance(entry, Future):
            return True                         # loaded in this process already
        return _executable_path(self._path(*stored[1]), self._compiler_options()).is_file()

    def _key(self, in_tree, avals) -> str:
        """The entry's name on disk (module docstring: what it holds)."""
        parts = [self.name, repr(self.static_key), str(in_tree), ";".join(map(_signature, avals)),
                 jax.__version__, jaxlib.__version__, _optax_version(),
                 str(jax.config.jax_enable_x64), str(jax.config.jax_numpy_dtype_promotion),
                 jax.default_backend(), _source_hash()]
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]

    def _flat(self, in_tree, box: dict) -> Callable:
        def flat(*leaves):
            out = self.fn(*jax.tree_util.tree_unflatten(in_tree, list(leaves)))
            out_leaves, box["out_tree"] = jax.tree_util.tree_flatten(out)
            return out_leaves
        return flat

    def _path(self, in_tree, avals) -> Path:
        return _DIRECTORY / f"{self.name}-{self._key(in_tree, avals)}.exported"

    def _load_or_export(self, in_tree, avals, path: Path | None = None, turn: int | None = None,
                        executables: bool = True) -> tuple:
        """(out_tree, compiled call) of one signature: the stored executable, or the entry read from
        disk, or exported (traced and lowered) and written; then compiled. `turn`: a prefetch's ticket
        (`_Turns`): its read or export waits for the earlier prefetches' (a direct call's does not
        wait). `executables`: False to neither read nor write the executable (one failed to run)."""
        path = path or self._path(in_tree, avals)
        options = self._compiler_options()
        executable = _executable_path(path, options) if executables else None
        loaded = _read_executable(executable) if executables else None
        if loaded is not None:                  # no GIL-bound step left: later prefetches need not wait
            if turn is not None:
                _TURNS.skip(turn)
            return loaded
        with _TURNS.turn(turn):
            specs = [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=bool(getattr(a, "weak_type", False)))
                     for a in avals]
            entry = _read(path)
            if entry is None:
                box: dict = {}
                exported = jax.export.export(jax.jit(self._flat(in_tree, box)))(*specs)
                entry = (box["out_tree"], exported)
                _write(path, box["out_tree"], exported)
            out_tree, exported = entry
            lowered = jax.jit(_named_call(exported)).lower(*specs)
        # Compiled here (the compilation cache's executable, when it has it), not at the first call,
        # so that a prefetch does the whole load in its thread. XLA releases the GIL meanwhile.
        hits = _cache_hits()
        compiled = lowered.compile(options)
        if executables and _cache_hits() == hits:       # compiled, not read from the compilation cache
            _writer().submit(_write_executable, executable, out_tree, compiled)     # off the caller's path
        return out_tree, compiled


def _named_call(exported) -> Callable:
    """`exported.call` under a name of its own, the compiled program's (its module's) name: the name
    is part of JAX's compilation-cache key, so a cache filled before the store kept executables
    (when the program was "jit_call") compiles each kernel once more, in a process that can then
    write its executable (`_write_executable`; a cache hit cannot). The program is otherwise the same."""
    def stored_kernel(*args):
        return exported.call(*args)
    return stored_kernel


class _Turns:
    """First come, first served for the prefetches' GIL-bound steps (reading or exporting an entry,
    lowering its call): a prefetch takes a ticket when it is asked for (`ticket`) and its load
    runs that step when every earlier ticket's has run (`turn`). A direct call (ticket None) does
    not wait. A ticket whose load will never run is given up (`skip`). Loads are submitted in
    ticket order (`submit`) and the pool starts them in that order, so a load waits only for loads
    that have started (a load cancelled at exit has a later ticket than every running one)."""

    def __init__(self):
        self._condition = threading.Condition()
        self._tickets = itertools.count()
        self._serving = 0
        self._skipped: set[int] = set()
        self._submitting = threading.Lock()

    def ticket(self) -> int:
        with self._condition:
            return next(self._tickets)

    def submit(self, pool: ThreadPoolExecutor, load: Callable[[int], tuple]) -> Future:
        """`load(ticket)` on the pool, with the next ticket. Taking the ticket and submitting are one
        step, so that the pool starts the loads in ticket order (whichever thread asks for them)."""
        with self._submitting:
            ticket = self.ticket()
            try:
                return pool.submit(load, ticket)
            except BaseException:       # e.g. at interpreter exit: no load will take this turn
                self.skip(ticket)
                raise

    def skip(self, ticket: int) -> None:
        """Give up `ticket` (its load will never run): the later ones do not wait for it."""
        with self._condition:
            self._skipped.add(ticket)
            self._advance()

    def _advance(self) -> None:
        while self._serving in self._skipped:
            self._skipped.discard(self._serving)
            self._serving += 1
        self._condition.notify_all()

    @contextlib.contextmanager
    def turn(self, ticket: int | None):
        if ticket is None:
            yield
            return
        with self._condition:
            self._condition.wait_for(lambda: self._serving == ticket)
        try:
            yield
        finally:
            with self._condition:
                self._serving += 1
                self._advance()


_TURNS = _Turns()


def _any_tracer(leaves) -> bool:
    """True when some leaf is a tracer (the call is inside `jit`/`vmap`/`grad`)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in leaves)


def _traced(args: tuple) -> bool:
    """`_any_tracer` of the leaves of `args`."""
    return _any_tracer(jax.tree_util.tree_leaves(args))


def _stored_call(args: tuple):
    """(leaves, signature) of a call the store serves, signature = (tree, avals) (this process's
    key: no disk key, no file access); None when the store is off or the call is traced."""
    if _DIRECTORY is None:
        return None
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    if _any_tracer(leaves):
        return None
    return leaves, (in_tree, tuple(_typeof(leaf) for leaf in leaves))


@functools.cache
def _optax_version() -> str:
    """The installed optax's version, from its metadata: importing optax (0.06 s) only for the
    key would cost every process that runs no optimiser, e.g. `flexwheel predict`."""
    try:
        return importlib.metadata.version("optax")
    except importlib.metadata.PackageNotFoundError:
        return "none"


def _enable_x64(value: bool):
    """`jax.enable_x64(value)` (a context manager; `jax.experimental.enable_x64` before jax 0.7)."""
    context = getattr(jax, "enable_x64", None)
    if context is None:
        from jax.experimental import enable_x64 as context
    return context(value)


def _loader() -> ThreadPoolExecutor:
    """The background threads of `StoredJit.prefetch`: four, so that one traces (the prefetches
    trace one at a time, `_Turns`) while the others compile (XLA releases the GIL while it compiles
    or loads; the machines this targets have two or more cores), and a cold `size_wheel.py`'s last
    spread kernel traces while the optimiser's kernel still compiles instead of waiting for a free
    thread. A cold `size_wheel.py`, alternating: 19.9 and 20.2 s with three, 21.9 and 21.6 s with
    two; later (spread beside the figure), six pairs: median 10.43 s with three, 9.69 s with four
    (docs/performance.md)."""
    global _LOADER
    if _LOADER is None:
        _LOADER = ThreadPoolExecutor(max_workers=4, thread_name_prefix="kernel-store")
        # At exit, drop the prefetches not yet started (a process that stops early, or is
        # interrupted, waits only for the ones running). Registered after the executor's own
        # hook, so it runs before that hook joins the threads.
        register = getattr(threading, "_register_atexit", None)
        if register is not None:
            register(functools.partial(_LOADER.shutdown, wait=False, cancel_futures=True))
    return _LOADER


def _read(path: Path):
    """(out_tree, Exported) from an entry, or None when it is missing or unreadable."""
    try:
        payload = pickle.loads(path.read_bytes())
        return payload["out_tree"], jax.export.deserialize(bytearray(payload["exported"]))
    except Exception:           # missing, or a partial, foreign or stale entry: export (again) and write it
        return None


def _atomic_write(path: Path, payload: bytes) -> None:
    """Write `payload` to `path` through a temporary file in its directory and a rename, so that a
    reader never sees a partial file (concurrent processes may write the same key). Raises OSError."""
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    with os.fdopen(handle, "wb") as file:
        file.write(payload)
    os.replace(temporary, path)


def _write(path: Path, out_tree, exported) -> None:
    """Write an entry atomically (`_atomic_write`)."""
    try:
        _atomic_write(path, pickle.dumps(dict(out_tree=out_tree, exported=bytes(exported.serialize()))))
    except (OSError, ImportError) as error:      # ImportError: jax.export's serializer needs `flatbuffers`
        warnings.warn(f"exported-kernel store: cannot write {path} ({error})", stacklevel=3)


_HITS = threading.local()
_LISTENING = threading.Lock()
_LISTENER: list = []


def _cache_hits() -> int:
    """This thread's count of compilation-cache hits (JAX's monitoring event, counted from the
    first call on; compiling in this thread between two counts is a hit when they differ)."""
    with _LISTENING:
        if not _LISTENER:
            def count(event: str, **_):
                if event == "/jax/compilation_cache/cache_hits":
                    _HITS.count = getattr(_HITS, "count", 0) + 1
            jax.monitoring.register_event_listener(count)
            _LISTENER.append(count)
    return getattr(_HITS, "count", 0)


@functools.cache
def _host() -> str:
    """The host's CPU as XLA sees it: architecture, model name and instruction-set flags (Linux's
    /proc/cpuinfo; elsewhere the platform's processor string)."""
    import platform

    parts = [platform.machine(), platform.processor()]
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key = line.split(":", 1)[0].strip()
            if key in ("model name", "flags", "Features", "CPU part") and line not in parts:
                parts.append(line)
    except OSError:
        pass
    return "\n".join(parts)


def _executable_path(entry: Path, options: dict | None) -> Path:
    """Where the compiled executable of `entry` lives for this process's compile settings."""
    devices = jax.devices()
    parts = [entry.name, repr(sorted((options or {}).items())), os.environ.get("XLA_FLAGS", ""),
             f"{len(devices)}:{devices[0].device_kind}", _host()]
    key = hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]
    return entry.with_name(f"{entry.stem}-{key}.executable")


class _StoredExecutable:
    """A compiled kernel loaded from a stored executable (`_read_executable`). `StoredJit` waits for
    its first call's results (`first`): should the file be broken (an executable XLA loaded and
    serialized again has no code, and its calls fail when they run, not when it loads), that call
    raises, the file is deleted (`discard`) and the kernel is loaded from its entry instead."""

    def __init__(self, compiled, path: Path):
        self.compiled, self.path, self.checked = compiled, path, False

    def __call__(self, *leaves):
        return self.compiled(*leaves)

    def first(self, *leaves):
        out = jax.block_until_ready(self.compiled(*leaves))
        self.checked = True
        return out

    def discard(self) -> None:
        with contextlib.suppress(OSError):
            self.path.unlink()


_WRITER: ThreadPoolExecutor | None = None


def _writer() -> ThreadPoolExecutor:
    """The thread that serializes and writes executables (0.2 s for the optimiser's kernel, which a
    cold run would otherwise wait for before its first call); the interpreter's exit, and
    `cache.exit_process`, wait for its writes."""
    global _WRITER
    if _WRITER is None:
        _WRITER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kernel-store-writer")
    return _WRITER


def flush() -> None:
    """Wait until every executable this process has compiled is written to the store (they are
    written in a background thread; the process's exit waits for them as well)."""
    if _WRITER is not None:
        _WRITER.submit(lambda: None).result()


def _read_executable(path: Path):
    """(out_tree, `_StoredExecutable`) from a stored executable, or None when it is missing or
    cannot be loaded (partial, foreign or stale)."""
    try:
        payload = pickle.loads(path.read_bytes())
        from jax.experimental.serialize_executable import deserialize_and_load

        compiled = deserialize_and_load(payload["executable"], payload["in_tree"], payload["compiled_out_tree"],
                                        execution_devices=jax.devices()[:1])
        return payload["out_tree"], _StoredExecutable(compiled, path)
    except Exception:
        return None


def _write_executable(path: Path, out_tree, compiled) -> None:
    """Write a compiled kernel's executable atomically (`_atomic_write`); nothing (and no warning)
    when this backend cannot serialize it."""
    try:
        from jax.experimental.serialize_executable import serialize

        executable, in_tree, compiled_out_tree = serialize(compiled)
        payload = pickle.dumps(dict(out_tree=out_tree, executable=executable, in_tree=in_tree,
                                    compiled_out_tree=compiled_out_tree))
    except Exception:
        return
    try:
        _atomic_write(path, payload)
    except OSError as error:
        warnings.warn(f"exported-kernel store: cannot write {path} ({error})", stacklevel=3)
