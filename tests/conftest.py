"""Test configuration: float64 and strict dtype promotion for every test.

The library itself never enables x64; tests do, explicitly, here.
"""

import os
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

ROOT = Path(__file__).resolve().parents[1]
for extra in (ROOT / "experiments", ROOT / "tests"):
    if str(extra) not in sys.path:
        sys.path.insert(0, str(extra))

os.environ.setdefault("MPLBACKEND", "Agg")

# One persistent compilation cache for the test process and the scripts it starts
# (flexwheel_jax.cache): a kernel compiled once in the run is loaded, not compiled again,
# by every later process that needs it. Under .pytest_cache (ignored by git); a fresh clone
# starts empty. FLEXWHEEL_CACHE_DIR=off disables it.
os.environ.setdefault("FLEXWHEEL_CACHE_DIR", str(ROOT / ".pytest_cache" / "xla"))
from flexwheel_jax.cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()
