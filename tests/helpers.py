"""Shared test helpers: central finite differences and relative comparisons."""

from __future__ import annotations

import numpy as np


def central_difference(fn, x: float, rel_step: float = 1e-6, abs_step: float = 1e-9) -> float:
    """Fourth-order central difference of a scalar function fn at x.

    step h = max(|x| rel_step, abs_step); error O(h^4) plus round-off eps |f| / h.
    """
    h = max(abs(x) * rel_step, abs_step)
    f = lambda v: float(fn(v))
    return (-f(x + 2 * h) + 8 * f(x + h) - 8 * f(x - h) + f(x - 2 * h)) / (12 * h)


def relative_error(value, reference, scale=None) -> float:
    """|value - reference| / scale, with scale = |reference| unless given (e.g. the load)."""
    value, reference = np.asarray(value, float), np.asarray(reference, float)
    scale = np.abs(reference) if scale is None else np.asarray(scale, float)
    return float(np.max(np.abs(value - reference) / np.maximum(scale, 1e-300)))


def load_script(path, module_name: str):
    """Import a script (e.g. experiments/*.py) as a module without running its __main__ block."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def fast_mission_text() -> str:
    """The default mission problem with the lyasko sinkage instead of the equilibrium one.

    Same shapes (2 conditions, same limits), so one compiled kernel serves every mission test
    and the script tests load it from the run's compilation cache; the lyasko kernel compiles
    in about a third of the equilibrium one's time. The default file itself is read in
    tests/test_mission.py::test_default_mission_problem_reads.
    """
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "optimize" / "problems" / "pressurized_rover_mission.toml").read_text()
    assert 'sinkage = "equilibrium"' in text
    return text.replace('sinkage = "equilibrium"', 'sinkage = "lyasko"')


def problem_file_error(tmp_path, case: str, text: str) -> tuple[str, str]:
    """(path, message) of the `ProblemError` that loading `text` as a problem file raises."""
    import pytest

    import flexwheel_jax.design as fwd

    path = tmp_path / f"{case.replace(' ', '_')}.toml"
    path.write_text(text)
    with pytest.raises(fwd.ProblemError) as err:
        fwd.load_problem(path)
    return str(path), str(err.value)
