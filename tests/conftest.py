"""Test configuration: float64 and strict dtype promotion for every test.

The library itself never enables x64; tests do, explicitly, here.
"""

import os
import sys
from pathlib import Path

# Compilation is most of the suite's time, and most kernels run once or a few times per test: the
# suite compiles with `cache.SHORT_RUN_FLAGS` (XLA's older loop emitters, LLVM -O0), and the stored
# kernels that run long (the mission and robust optimiser kernels, the values and verification
# kernels) with LLVM -O1, as size_wheel.py and the CLI compile all but their one-shot kernels
# (`cache.long_run_compiler_options`). Set here, before JAX's backend starts, so each worker and
# every script a test starts (they inherit the environment) use the same options; they are part of
# the compilation cache's key, so a script finds the kernels the tests compiled. Same IEEE
# arithmetic; FLEXWHEEL_XLA_OPTIONS=fast runs the suite with the scripts' options, =default with
# XLA's defaults. Measured: docs/performance.md, "The suite's short-run options".
from flexwheel_jax.cache import OPTIONS_VARIABLE, use_fast_compile_options

os.environ.setdefault(OPTIONS_VARIABLE, "short-runs")
use_fast_compile_options()

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

ROOT = Path(__file__).resolve().parents[1]
for extra in (ROOT / "experiments", ROOT / "tests"):
    if str(extra) not in sys.path:
        sys.path.insert(0, str(extra))

os.environ.setdefault("MPLBACKEND", "Agg")
# The scripts the tests start run with the same dtype promotion: it is part of the key of the
# persistent compilation cache, so with it they load the kernels the tests compiled (a script
# test of a mission paid 57 s of compilation without it, 17 s with it), and the scripts are
# held to strict promotion as well.
os.environ.setdefault("JAX_NUMPY_DTYPE_PROMOTION", "strict")

# One persistent compilation cache for the test process and the scripts it starts
# (flexwheel_jax.cache): a kernel compiled once in the run is loaded, not compiled again,
# by every later process that needs it. Under .pytest_cache (ignored by git); a fresh clone
# starts empty. FLEXWHEEL_CACHE_DIR=off disables it.
os.environ.setdefault("FLEXWHEEL_CACHE_DIR", str(ROOT / ".pytest_cache" / "xla"))
from flexwheel_jax import kernel_store  # noqa: E402
from flexwheel_jax.cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()
# The store of exported kernels (`flexwheel_jax.kernel_store`) is on in-process as it is in the
# scripts and the CLI: a kernel it runs is the call of the exported module, whose XLA program differs
# from the plain jit's, so only with the store on in both do the scripts the tests start find the
# tests' compiled kernels in the cache (a robust size_wheel.py run after the in-process solve: 58 s
# with the store off in-process, every kernel compiled again). FLEXWHEEL_TEST_STORE=off runs the
# in-process tests on plain jitted kernels.
if os.environ.get("FLEXWHEEL_TEST_STORE", "on") == "off":
    kernel_store.disable()


# The longest files first (seconds of their tests in one suite run on the 2-core machine, rounded;
# /tmp timing plugin, this session, with cache.FAST_COMPILE_FLAGS): with `--dist loadfile` each file runs whole
# on one worker, so starting the long ones first keeps both workers busy to the end instead of leaving
# one long file for last. pyproject's `--no-loadscope-reorder` makes xdist keep this order (by default
# it sorts files by their number of tests). Order only; nothing is skipped.
_LONGEST_FIRST = {
    "test_robust_mission.py": 192, "test_properties.py": 122, "test_mission.py": 107, "test_robust.py": 77,
    "test_sweep.py": 68, "test_vehicle.py": 55, "test_grad.py": 55, "test_design.py": 51,
    "test_benchmark.py": 49, "test_robust_statistics.py": 30, "test_pareto_vs_nsga2.py": 29,
    "test_cli_and_walls.py": 29, "test_cache.py": 23, "test_experiment_scripts.py": 21,
    "test_validation.py": 19, "test_study_scripts.py": 17, "test_sensitivity.py": 15, "test_reference.py": 12,
    "test_jvp.py": 12,
}
# test_mission.py starts beside test_robust_mission.py: it compiles the 8-lane mission kernel that the
# robust file's nominal optimum needs about 100 s later and then loads from the shared cache. After
# test_properties.py, both workers compiled that kernel at the same time (a timed run: 53 s on one
# worker while the other's chance-constrained optimum waited on its own copy).
_STARTS_WITH = ("test_robust_mission.py", "test_mission.py")


def _start_order(name: str) -> tuple:
    first = _STARTS_WITH.index(name) if name in _STARTS_WITH else len(_STARTS_WITH)
    return first, -_LONGEST_FIRST.get(name, 0)


def pytest_collection_modifyitems(session, config, items):
    items.sort(key=lambda item: _start_order(item.path.name))


@pytest.fixture
def store(tmp_path):
    """A fresh, empty store of exported kernels for one test; the run's own store is put back afterwards."""
    previous = kernel_store.directory()
    kernel_store.enable(tmp_path / "exported")
    yield tmp_path / "exported"
    if previous is None:
        kernel_store.disable()
    else:
        kernel_store.enable(previous)
