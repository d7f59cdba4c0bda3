"""The persistent compilation cache of the scripts and the CLI (`flexwheel_jax.cache`)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax

from flexwheel_jax import cache, kernel_store

ROOT = Path(__file__).resolve().parents[1]


def test_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(cache.ENVIRONMENT_VARIABLE, str(tmp_path / "xla"))
    assert cache.cache_directory() == tmp_path / "xla"
    for off in ("off", "0", "", "None", "false"):
        monkeypatch.setenv(cache.ENVIRONMENT_VARIABLE, off)
        assert cache.cache_directory() is None
        assert cache.enable_compilation_cache() is None
    monkeypatch.delenv(cache.ENVIRONMENT_VARIABLE)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "home-cache"))
    assert cache.cache_directory() == tmp_path / "home-cache" / "flexwheel_jax" / "xla"


def test_importing_the_library_sets_no_cache():
    code = "import jax, flexwheel_jax; print(repr(jax.config.jax_compilation_cache_dir))"
    env = {k: v for k, v in os.environ.items() if k != cache.ENVIRONMENT_VARIABLE}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True,
                         timeout=300)
    assert out.stdout.strip() in ("None", "''")


def test_the_cli_fills_the_cache_and_reads_it(tmp_path):
    env = dict(os.environ, **{cache.ENVIRONMENT_VARIABLE: str(tmp_path / "xla"), "JAX_PLATFORMS": "cpu"})
    command = [sys.executable, "-m", "flexwheel_jax.cli", "predict", "--model", "wong_reece", "--slip", "0.2"]
    first = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert first.returncode == 0, first.stderr
    entries = sorted(p.name for p in (tmp_path / "xla").iterdir())
    assert entries, "the first run stored no compiled kernel"
    # The kernel it compiled is stored as an executable too (written in a background thread, which
    # the process's exit waits for); the second run loads it.
    assert list((tmp_path / "xla" / cache.EXPORTED_SUBDIRECTORY).glob("traction-*.executable"))
    second = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert second.returncode == 0 and second.stdout == first.stdout
    off = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=300,
                         env=dict(env, **{cache.ENVIRONMENT_VARIABLE: "off"}))
    assert off.returncode == 0 and off.stdout == first.stdout


def test_conftest_uses_a_run_cache():
    expected = cache.cache_directory()
    if expected is None:
        assert jax.config.jax_compilation_cache_dir in (None, "")       # disabled for this run
    else:
        assert jax.config.jax_compilation_cache_dir == str(expected)


def test_small_kernels_are_stored_too(tmp_path):
    """The default stores every compiled kernel, an eager operation's included (reading it is
    faster than compiling it again); a threshold leaves the small ones out."""
    code = ("import sys, jax.numpy as jnp; from flexwheel_jax.cache import enable_compilation_cache; "
            "enable_compilation_cache(*map(float, sys.argv[1:])); jnp.sin(jnp.arange(7.0)).block_until_ready()")
    for name, threshold in (("default", []), ("threshold", ["60"])):
        env = dict(os.environ, **{cache.ENVIRONMENT_VARIABLE: str(tmp_path / name)})
        subprocess.run([sys.executable, "-c", code, *threshold], env=env, check=True, timeout=300)
        stored = [p for p in (tmp_path / name).iterdir() if p.is_file()]
        assert (len(stored) > 0) == (name == "default"), (name, stored)


# ----------------------------------------------------------------------------- compile options

def test_merged_xla_flags_keep_the_users_values():
    fast = " ".join(cache.FAST_COMPILE_FLAGS)
    assert cache.merged_xla_flags("") == fast
    assert cache.merged_xla_flags("--xla_force_host_platform_device_count=2") == \
        "--xla_force_host_platform_device_count=2 " + fast
    mine = "--xla_backend_optimization_level=3"
    assert cache.merged_xla_flags(mine) == mine + " --xla_cpu_use_fusion_emitters=false"
    assert cache.merged_xla_flags(cache.merged_xla_flags(mine)) == cache.merged_xla_flags(mine)


def test_fast_compile_options_after_the_backend_started_warn(monkeypatch):
    import pytest
    monkeypatch.setattr(cache, "_APPLIED_FLAGS", cache._APPLIED_FLAGS)   # restored afterwards

    jax.numpy.zeros(1).block_until_ready()                         # the backend has started
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
    monkeypatch.delenv(cache.OPTIONS_VARIABLE, raising=False)
    with pytest.warns(UserWarning, match="backend has already started"):
        assert cache.use_fast_compile_options() is False
    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=1"     # unchanged
    monkeypatch.setenv("XLA_FLAGS", " ".join(cache.FAST_COMPILE_FLAGS))
    assert cache.use_fast_compile_options() is True                # already given: nothing to do, no warning
    monkeypatch.setenv(cache.OPTIONS_VARIABLE, "default")
    monkeypatch.setenv("XLA_FLAGS", "")
    assert cache.use_fast_compile_options() is False and os.environ["XLA_FLAGS"] == ""


def test_fast_compile_options_leave_older_jaxlibs_alone(monkeypatch):
    """XLA aborts on a flag it does not know: below FAST_COMPILE_SINCE_JAXLIB nothing is added."""
    monkeypatch.setattr(cache, "_APPLIED_FLAGS", cache._APPLIED_FLAGS)   # restored afterwards
    monkeypatch.delenv(cache.OPTIONS_VARIABLE, raising=False)
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setattr(cache, "_jaxlib_version", lambda: (0, 4, 30))
    assert cache.use_fast_compile_options() is False and os.environ["XLA_FLAGS"] == ""


def test_scripts_and_the_cli_set_the_options_and_the_library_does_not():
    """A fresh process: importing the library leaves XLA_FLAGS alone; the CLI's predict sets the flags
    before its first computation (the flags then in effect are read from the environment it leaves)."""
    # The run's compile mode stays (short-runs, or what the run chose), so that the predict kernel is
    # the CLI tests' one in the run's cache; without the variable the flags are FAST_COMPILE_FLAGS.
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(JAX_PLATFORMS="cpu")
    expected = cache._MODES[cache.compile_mode()]
    code = ("import os, sys, flexwheel_jax, flexwheel_jax.design; print(repr(os.environ.get('XLA_FLAGS')));"
            "from flexwheel_jax import cli; code = cli.main(['predict', '--slip', '0.2']);"
            "print(repr(os.environ.get('XLA_FLAGS'))); sys.exit(code)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "None"
    assert lines[-1] == repr(" ".join(expected) if expected else None)
    assert "backend has already started" not in out.stderr


def test_one_shot_kernels_compile_at_llvm_o0_only_under_the_fast_options(monkeypatch):
    """`one_shot_compiler_options`: LLVM -O0 when the process asked for the fast options and XLA_FLAGS
    carries their level; None in a program that never asked, or when the user chose another level."""
    o0 = {"xla_backend_optimization_level": 0}
    fast = " ".join(cache.FAST_COMPILE_FLAGS)
    monkeypatch.delenv(cache.OPTIONS_VARIABLE, raising=False)
    monkeypatch.setenv("XLA_FLAGS", fast)
    monkeypatch.setattr(cache, "_APPLIED_FLAGS", None)
    assert cache.one_shot_compiler_options() is None
    assert cache.use_fast_compile_options() is True                # already in XLA_FLAGS: recorded as on
    assert cache.one_shot_compiler_options() == o0
    assert cache.long_run_compiler_options() is None               # the process's -O1
    monkeypatch.setenv("XLA_FLAGS", cache.merged_xla_flags("--xla_backend_optimization_level=3"))
    assert cache.one_shot_compiler_options() is None               # the user's level stays
    monkeypatch.setenv("XLA_FLAGS", "")
    assert cache.one_shot_compiler_options() is None               # no level given: XLA's default


def test_short_runs_compile_at_llvm_o0_except_the_long_kernels(monkeypatch):
    """FLEXWHEEL_XLA_OPTIONS=short-runs (the suite's): SHORT_RUN_FLAGS in XLA_FLAGS, the kernels that run
    long at LLVM -O1, the one-shot ones at the process's -O0; a user's own level stays; a bad value is an
    error that names the variable and the valid values."""
    import pytest

    o1 = {"xla_backend_optimization_level": 1}
    monkeypatch.setenv(cache.OPTIONS_VARIABLE, "short-runs")
    monkeypatch.setenv("XLA_FLAGS", " ".join(cache.SHORT_RUN_FLAGS))
    monkeypatch.setattr(cache, "_APPLIED_FLAGS", None)
    assert cache.long_run_compiler_options() is None               # not asked for yet
    assert cache.use_fast_compile_options() is True
    assert cache.long_run_compiler_options() == o1
    assert cache.one_shot_compiler_options() is None               # the process's -O0
    monkeypatch.setenv("XLA_FLAGS", cache.merged_xla_flags("--xla_backend_optimization_level=2",
                                                           cache.SHORT_RUN_FLAGS))
    assert cache.long_run_compiler_options() is None               # the user's level stays
    monkeypatch.setenv(cache.OPTIONS_VARIABLE, "quick")
    with pytest.raises(ValueError, match="FLEXWHEEL_XLA_OPTIONS='quick': expected one of fast, short-runs, default"):
        cache.use_fast_compile_options()


def test_the_suite_runs_under_the_short_run_options():
    """conftest.py: this process (and every script a test starts) uses SHORT_RUN_FLAGS, unless the run chose
    other options."""
    import pytest

    if os.environ.get(cache.OPTIONS_VARIABLE) != "short-runs":
        pytest.skip(f"this run chose {cache.OPTIONS_VARIABLE}={os.environ.get(cache.OPTIONS_VARIABLE)}")
    flags = os.environ["XLA_FLAGS"].split()
    assert all(flag in flags for flag in cache.SHORT_RUN_FLAGS)
    assert cache.long_run_compiler_options() == {"xla_backend_optimization_level": 1}


def test_exit_process_runs_the_exit_hooks_flushes_and_keeps_the_status(tmp_path):
    """`exit_process`: the non-daemon threads finish first, then the atexit functions run, then the
    buffered output is flushed and the process ends with the status. A kernel-store load that has
    started when it is called finishes and writes its entry whole."""
    code = f"""
import atexit, sys, threading, time
import jax, jax.numpy as jnp
from flexwheel_jax import cache, kernel_store
kernel_store.enable({str(tmp_path)!r})
started = threading.Event()
def slow(x):
    started.set()
    time.sleep(0.5)
    return jnp.sin(x) + 1.0
kernel = kernel_store.StoredJit(slow, "exit-test")
kernel.prefetch(jnp.zeros(3))
started.wait(60)
atexit.register(lambda: print("atexit ran"))
threading.Thread(target=lambda: (time.sleep(0.3), print("thread done"))).start()
sys.stdout.write("buffered, no newline")
cache.exit_process(3)
print("not reached")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300,
                         env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert out.returncode == 3, out.stderr
    assert out.stdout.index("thread done") < out.stdout.index("atexit ran")
    assert out.stdout.startswith("buffered, no newline") and "not reached" not in out.stdout
    entries = list(tmp_path.glob("exit-test-*.exported"))
    assert len(entries) == 1 and kernel_store._read(entries[0]) is not None


def test_exit_process_off_the_main_thread_is_sys_exit():
    import threading

    raised = []

    def worker():
        try:
            cache.exit_process(4)
        except SystemExit as stop:
            raised.append(stop.code)

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join()
    assert raised == [4]


def test_an_entry_point_whose_reader_closed_the_output_ends_quietly():
    """`run_entry_point`: a write to a pipe nobody reads ends the process with CLOSED_OUTPUT_STATUS and
    no BrokenPipeError traceback; the status of a main() that returns is kept."""
    code = """
import os, sys
from flexwheel_jax.cache import run_entry_point
read, write = os.pipe()
os.close(read)
os.dup2(write, sys.stdout.fileno())
def main():
    print("a table nobody reads", flush=True)
    return 0
run_entry_point(main)
"""
    closed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert closed.returncode == cache.CLOSED_OUTPUT_STATUS and closed.stderr == ""
    kept = subprocess.run([sys.executable, "-c", "from flexwheel_jax.cache import run_entry_point; "
                           "run_entry_point(lambda: print('table') or 5)"], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert kept.returncode == 5 and kept.stdout == "table\n"


def test_an_unknown_compile_mode_is_a_clear_error_of_the_entry_points(monkeypatch, capsys):
    """`flexwheel predict` and size_wheel.py name the variable, its value and the valid values, exit 2,
    and print no traceback (before any computation)."""
    from helpers import load_script

    from flexwheel_jax import cli

    monkeypatch.setenv(cache.OPTIONS_VARIABLE, "quick")
    size_wheel = load_script(ROOT / "optimize" / "size_wheel.py", "size_wheel_script")
    for run in (lambda: cli.main(["predict"]), lambda: size_wheel.main(["--quiet"])):
        assert run() == 2
        err = capsys.readouterr().err
        assert "FLEXWHEEL_XLA_OPTIONS='quick': expected one of fast, short-runs, default" in err
        assert "Traceback" not in err
