"""The persistent XLA compilation cache of the scripts and the command line.

A second run of a script then loads its compiled kernels from disk instead of compiling them
again. The library never turns this on by itself (importing `flexwheel_jax` changes no JAX
setting); `flexwheel predict`, `optimize/size_wheel.py` and the `experiments/` scripts call
`enable_compilation_cache()` before their first computation.

Where: ``$FLEXWHEEL_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/flexwheel_jax/xla`` (default
``~/.cache/flexwheel_jax/xla``). ``FLEXWHEEL_CACHE_DIR=off`` (or ``0``, ``none``, ``false``, or
empty) disables it. The cache holds compiled XLA executables keyed by the computation, the
JAX version and the machine: it never changes results, and deleting the directory is always
safe (the next run compiles again).

Its subdirectory ``exported/`` holds the lowered kernels of `flexwheel_jax.kernel_store` and the
executables this machine compiled from them, so a warm run skips tracing, lowering and the
cache lookup as well as compilation.

`use_fast_compile_options()` (called by `optimize/size_wheel.py`, `flexwheel predict` and the
test suite, never on import) asks XLA for cheaper compilation: its older loop emitters and LLVM
at -O1 instead of -O2 (`FAST_COMPILE_FLAGS`). Same IEEE arithmetic (neither enables
fast-math); a cold `size_wheel.py` run takes about 27 % less time. With them on, the kernels a
process runs once or a few times (`kernel_store.StoredJit(..., one_shot=True)`: the padded
traction tables of `fw.traction`, the model-form spread, `flexwheel predict`, and a single-point
problem's optimiser kernel, `design.optimizer.one_shot_problem`) compile with LLVM at -O0
(`ONE_SHOT_COMPILER_OPTIONS`, `one_shot_compiler_options`): half the compilation for a call
that runs 1.2-3x longer (docs/performance.md, "Compile options").
``FLEXWHEEL_XLA_OPTIONS=default`` keeps XLA's defaults. ``FLEXWHEEL_XLA_OPTIONS=short-runs``
(the test suite's, `SHORT_RUN_FLAGS`) is for a process whose kernels nearly all run once: LLVM at
-O0 for every kernel except the stored ones that run long (`kernel_store.StoredJit` without
``one_shot``: the mission and robust optimiser kernels, the values and verification kernels),
which keep -O1 (`long_run_compiler_options`). The library's sweeps, and the benchmark's
throughput figures, use XLA's defaults unless a program calls it.

`run_entry_point(main)` and `exit_process(status)` end the process of a script or of the command
line without the interpreter's teardown (0.3-0.45 s of a warm `size_wheel.py`), after the exit
hooks a normal exit runs; a reader that closes the output early ends it quietly (status 141).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, NoReturn

__all__ = ["CLOSED_OUTPUT_STATUS", "ENVIRONMENT_VARIABLE", "EXPORTED_SUBDIRECTORY", "FAST_COMPILE_FLAGS",
           "LONG_RUN_COMPILER_OPTIONS", "ONE_SHOT_COMPILER_OPTIONS", "OPTIONS_VARIABLE", "SHORT_RUN_FLAGS",
           "cache_directory", "compile_mode", "enable_compilation_cache", "exit_process", "fast_compile_options_applied",
           "long_run_compiler_options", "merged_xla_flags", "one_shot_compiler_options", "run_entry_point",
           "use_fast_compile_options"]

#: The environment variable that moves (a path) or disables (off/0/none/false/empty) the cache.
ENVIRONMENT_VARIABLE = "FLEXWHEEL_CACHE_DIR"
_OFF = {"", "0", "off", "none", "false", "no"}
#: Subdirectory of the cache with the exported (lowered) kernels of `flexwheel_jax.kernel_store`.
EXPORTED_SUBDIRECTORY = "exported"
#: XLA flags of `use_fast_compile_options`: the loop emitters XLA used before its fusion emitters,
#: and LLVM at -O1. Kernels compile 1.15–2.1x faster and the optimiser's kernels run as fast
#: (docs/performance.md, "Compile options").
FAST_COMPILE_FLAGS = ("--xla_cpu_use_fusion_emitters=false", "--xla_backend_optimization_level=1")
#: XLA options of the one-shot kernels (`one_shot_compiler_options`) under the fast compile
#: options: LLVM at -O0. The same IEEE arithmetic; results may differ from -O1 in the last bits.
ONE_SHOT_COMPILER_OPTIONS = {"xla_backend_optimization_level": 0}
#: XLA flags of ``FLEXWHEEL_XLA_OPTIONS=short-runs`` (the test suite): the same loop emitters, LLVM
#: at -O0 for every kernel but the stored ones that run long (`LONG_RUN_COMPILER_OPTIONS`).
SHORT_RUN_FLAGS = ("--xla_cpu_use_fusion_emitters=false", "--xla_backend_optimization_level=0")
#: XLA options of the kernels that run long (`kernel_store.StoredJit` without ``one_shot``) under
#: `SHORT_RUN_FLAGS`: LLVM at -O1, as under the fast options (at -O0 the robust optimisations of the
#: tests ran 2-3x longer).
LONG_RUN_COMPILER_OPTIONS = {"xla_backend_optimization_level": 1}
_LEVEL_FLAG = "--xla_backend_optimization_level"
#: The flags `use_fast_compile_options` put in effect for this process (None: XLA's own or the user's).
_APPLIED_FLAGS: tuple[str, ...] | None = None
#: The environment variable that chooses the compile options: ``fast`` (the default,
#: `FAST_COMPILE_FLAGS`), ``short-runs`` (`SHORT_RUN_FLAGS`) or ``default`` (XLA's defaults).
OPTIONS_VARIABLE = "FLEXWHEEL_XLA_OPTIONS"
_MODES = {"fast": FAST_COMPILE_FLAGS, "short-runs": SHORT_RUN_FLAGS, "default": None}
#: The oldest jaxlib these flags were checked with. XLA aborts the process on a flag it does not
#: know, so older jaxlibs keep XLA's defaults.
FAST_COMPILE_SINCE_JAXLIB = (0, 10, 0)


def _jaxlib_version() -> tuple:
    from jax._src import lib          # jax's own parsed jaxlib version, as its version checks use

    return tuple(lib.version)


def cache_directory() -> Path | None:
    """The cache directory the scripts use, or None when `FLEXWHEEL_CACHE_DIR` disables it."""
    value = os.environ.get(ENVIRONMENT_VARIABLE)
    if value is not None:
        return None if value.strip().lower() in _OFF else Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "flexwheel_jax" / "xla"


def enable_compilation_cache(min_compile_seconds: float = 0.0) -> Path | None:
    """Switch JAX's persistent compilation cache on in `cache_directory()` (None: left off), and
    the store of exported kernels in its ``exported/`` subdirectory (`kernel_store.enable`).

    Kernels that compiled in under `min_compile_seconds` (s) are not stored. The default stores
    every kernel: reading even the small ones (an eager operation's 20–40 ms compilation) is
    faster than compiling them, by 0.3 s for a warm `flexwheel predict` (3.15–3.29 s → 2.85–3.02 s)
    and 0.8 s for a warm `optimize/size_wheel.py` (4.9–5.5 s → 4.3–4.5 s) against a 0.5 s
    threshold. A directory that cannot be created leaves the cache off with a warning; it never
    stops the script.
    """
    import warnings

    import jax

    path = cache_directory()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        warnings.warn(f"compilation cache disabled: cannot create {path} ({error}); "
                      f"set {ENVIRONMENT_VARIABLE} to a writable directory or to 'off'", stacklevel=2)
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    from . import kernel_store

    kernel_store.enable(path / EXPORTED_SUBDIRECTORY)
    return path


def merged_xla_flags(given: str, extra=FAST_COMPILE_FLAGS) -> str:
    """`given` (an ``XLA_FLAGS`` value) with each flag of `extra` appended unless `given` sets that
    flag already (the user's value wins)."""
    flags = given.split()
    named = {_flag_name(flag) for flag in flags}
    return " ".join(flags + [flag for flag in extra if _flag_name(flag) not in named])


def _flag_name(flag: str) -> str:
    """``--name`` of an XLA flag ``--name=value``."""
    return flag.split("=")[0]


def compile_mode() -> str:
    """``FLEXWHEEL_XLA_OPTIONS`` (`OPTIONS_VARIABLE`), checked: ``fast`` when it is not set."""
    mode = os.environ.get(OPTIONS_VARIABLE, "fast").strip().lower() or "fast"
    if mode not in _MODES:
        raise ValueError(f"{OPTIONS_VARIABLE}={os.environ[OPTIONS_VARIABLE]!r}: expected one of "
                         f"{', '.join(_MODES)} (XLA's compile options of the scripts and the tests)")
    return mode


def use_fast_compile_options() -> bool:
    """Add `FAST_COMPILE_FLAGS` (``FLEXWHEEL_XLA_OPTIONS=short-runs``: `SHORT_RUN_FLAGS`) to
    ``XLA_FLAGS`` (`merged_xla_flags`) for this process and the processes it starts, unless
    ``FLEXWHEEL_XLA_OPTIONS=default`` or jaxlib is older than `FAST_COMPILE_SINCE_JAXLIB` (XLA
    would abort on a flag it does not know). Returns True when they are set. Any other value of
    the variable is a ValueError (`compile_mode`).

    XLA reads its flags when JAX's backend starts (the first computation): called after that, with
    the flags not yet given, it changes nothing and warns. The flags are part of the compilation
    cache's key. A flag the user already gave in ``XLA_FLAGS`` keeps the user's value.
    """
    import warnings

    from jax._src import xla_bridge

    flags = _MODES[compile_mode()]
    if flags is None or _jaxlib_version() < FAST_COMPILE_SINCE_JAXLIB:
        return False
    given = os.environ.get("XLA_FLAGS", "")
    merged = merged_xla_flags(given, flags)
    global _APPLIED_FLAGS
    if merged == " ".join(given.split()):
        _APPLIED_FLAGS = flags          # already given (by the user, or by a parent process)
        return True
    if xla_bridge.backends_are_initialized():
        warnings.warn("use_fast_compile_options: JAX's backend has already started, XLA's compile "
                      "options stay as they are; call it before the first computation", stacklevel=2)
        return False
    os.environ["XLA_FLAGS"] = merged
    _APPLIED_FLAGS = flags
    return True


def fast_compile_options_applied() -> bool:
    """Whether this process asked for cheaper compilation (`use_fast_compile_options` returned
    True), so that a process it starts for its kernels asks too."""
    return _APPLIED_FLAGS is not None


def _options_if_level(flags: tuple[str, ...], options: dict) -> dict | None:
    """`options` when this process applied `flags` and ``XLA_FLAGS`` still sets LLVM's level to
    theirs (the user's own level wins), else None (the process's options)."""
    if _APPLIED_FLAGS != flags:
        return None
    levels = [flag for flag in os.environ.get("XLA_FLAGS", "").split() if _flag_name(flag) == _LEVEL_FLAG]
    ours = [flag for flag in flags if _flag_name(flag) == _LEVEL_FLAG]
    return dict(options) if levels[-1:] == ours else None


def one_shot_compiler_options() -> dict | None:
    """XLA's options for a kernel that runs once or a few times on a small batch: `ONE_SHOT_COMPILER_OPTIONS`
    (LLVM -O0) when this process uses the fast compile options (`use_fast_compile_options` returned
    True) and ``XLA_FLAGS`` sets LLVM's level to theirs; None (the process's options) otherwise: in
    a program that never asked for the fast options, when the user chose another level, and under
    `SHORT_RUN_FLAGS` (whose process level is -O0 already).

    Measured on the model-form spread's five traction kernels (64 lanes, one process each; ad-hoc
    script): compilation 7.8 s at -O1, 3.8 s at -O0; a call 0.5-1.5 ms at -O1, 1.1-2.6 ms at -O0.
    """
    return _options_if_level(FAST_COMPILE_FLAGS, ONE_SHOT_COMPILER_OPTIONS)


def long_run_compiler_options() -> dict | None:
    """XLA's options for a stored kernel that runs long (`kernel_store.StoredJit` without
    ``one_shot``): `LONG_RUN_COMPILER_OPTIONS` (LLVM -O1) when this process uses `SHORT_RUN_FLAGS`
    and ``XLA_FLAGS`` still sets their level; None (the process's options) otherwise."""
    return _options_if_level(SHORT_RUN_FLAGS, LONG_RUN_COMPILER_OPTIONS)


def exit_process(status: int | None) -> NoReturn:
    """End the process of a script or of the command line with exit status `status` (None: 0),
    without the interpreter's teardown.

    What a normal exit does before that teardown still happens, in the same order: the threads'
    exit hooks and the wait for the non-daemon threads (`threading._shutdown`: the kernel store
    drops its queued loads and waits for the running ones, so that the cache entries they write
    are whole), then the `atexit` functions (JAX's clean-up among them), then the standard
    streams are flushed. What is skipped is the finalisation that follows: freeing every module
    and object, the XLA executables among them. That took 0.3-0.45 s of a warm `size_wheel.py`
    (about 3.2 s in all) and 0.2-0.35 s of a warm `flexwheel predict` (docs/performance.md).

    A file the program left open and unflushed would lose its buffer, so only the entry points
    call this (`optimize/size_wheel.py` and `flexwheel`), after their last write; never the
    library, and never a `main()` that tests call in-process. Where this Python lacks the private
    hooks it uses (`threading._shutdown`, `atexit._run_exitfuncs`), it is `sys.exit(status)`.
    """
    import atexit
    import sys
    import threading

    shutdown, run_exit_functions = getattr(threading, "_shutdown", None), getattr(atexit, "_run_exitfuncs", None)
    if shutdown is None or run_exit_functions is None or threading.current_thread() is not threading.main_thread():
        sys.exit(status)
    shutdown()
    run_exit_functions()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):     # closed, replaced or gone (a closed pipe)
            pass
    os._exit(0 if status is None else int(status))


#: Exit status of an entry point whose reader closed its output early (as a shell reports SIGPIPE).
CLOSED_OUTPUT_STATUS = 141


def run_entry_point(main: Callable[[], int | None]) -> NoReturn:
    """Run the `main()` of a script or of the command line and end the process with its status
    through `exit_process`. A reader that closes the output early (``size_wheel.py | head``)
    ends the program quietly with `CLOSED_OUTPUT_STATUS` instead of a ``BrokenPipeError``
    traceback; standard output then points to the null device, so that the final flush does not
    fail again."""
    import sys

    try:
        status = main()
    except BrokenPipeError:
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (AttributeError, OSError, ValueError):
            pass
        status = CLOSED_OUTPUT_STATUS
    exit_process(status)
