"""The persistent compilation cache of the scripts and the CLI (`flexwheel_jax.cache`)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax

from flexwheel_jax import cache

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
