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
