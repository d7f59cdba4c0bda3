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


def record_stored_kernels(monkeypatch) -> tuple[list, list]:
    """(prefetched, called): lists that gain (kernel name, signature) for every
    `kernel_store.StoredJit.prefetch` and call from here on (the kernels still run)."""
    from flexwheel_jax import kernel_store

    prefetched, called = [], []
    prefetch, call = kernel_store.StoredJit.prefetch, kernel_store.StoredJit.__call__

    def recording_prefetch(self, *args):
        prefetched.append((self.name, kernel_store._stored_call(args)[1]))
        return prefetch(self, *args)

    def recording_call(self, *args):
        called.append((self.name, kernel_store._stored_call(args)[1]))
        return call(self, *args)

    monkeypatch.setattr(kernel_store.StoredJit, "prefetch", recording_prefetch)
    monkeypatch.setattr(kernel_store.StoredJit, "__call__", recording_call)
    return prefetched, called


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


def robust_mission_text(samples: int = 64, verification_samples: int = 2048) -> str:
    """optimize/problems/pressurized_rover_mission_robust.toml with the lyasko sinkage (as
    `fast_mission_text`), fewer design samples and fewer verification samples, and the chance limits
    enforced at their own probability (no confidence back-off): one small robust
    mission kernel for tests/test_robust_mission.py."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "optimize" / "problems" / "pressurized_rover_mission_robust.toml"
    text = path.read_text()
    for old, new in (('sinkage = "equilibrium"', 'sinkage = "lyasko"'),
                     ("samples = 512 ", f"samples = {samples} "),
                     ("verification_samples = 20000", f"verification_samples = {verification_samples}"),
                     # no back-off: on 64 samples it would enforce p = 0.005 instead of 0.05
                     ("confidence = 0.95 ", "# confidence = 0.95 ")):
        assert old in text, old
        text = text.replace(old, new)
    return text


def kernel_values(runner, z, data=None):
    """(F, J, out) of scaled designs z (k, 3) through an optimiser kernel (`design.optimizer._Runner`,
    zero iterations: one value and Jacobian J = dF/dz per design), in batches of its lanes (the
    padding lanes, at z = 0.5, are dropped); `out` is the first batch's raw output."""
    import numpy as np

    parts = []
    for start in range(0, len(z), runner.lanes):
        lanes = np.full((runner.lanes, 3), 0.5)
        chunk = z[start:start + runner.lanes]
        lanes[: len(chunk)] = chunk
        out = runner.run(np.arcsin(np.sqrt(lanes)), np.zeros((runner.lanes, runner.m)), np.ones(runner.lanes),
                         np.ones(runner.lanes, bool), 1.0, 0, data=data)
        parts.append((np.asarray(out["F"])[: len(chunk)], np.asarray(out["J"])[: len(chunk)], out))
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]), parts[0][2]


def central_differences(runner, z, data, step: float = 1e-6):
    """dF/dz (rows of F, 3) by central differences of `kernel_values` at z (in the interior)."""
    import numpy as np

    points = [z] + [z + sign * step * np.eye(3)[i] for i in range(3) for sign in (1.0, -1.0)]
    F, _, _ = kernel_values(runner, np.array(points), data)
    return np.stack([(F[1 + 2 * i] - F[2 + 2 * i]) / (2 * step) for i in range(3)], axis=1)


def cached_runs(read_problem, options):
    """(problem, solved, runner): zero-argument functions, each computed once per test module, of the
    problem `read_problem()` returns, its optimum under `options` and its optimiser kernel (`_Runner`)."""
    from functools import lru_cache

    import flexwheel_jax.design as fwd
    from flexwheel_jax.design.optimizer import _Runner

    problem = lru_cache(maxsize=None)(read_problem)
    solved = lru_cache(maxsize=None)(lambda: fwd.optimize(problem(), options))
    runner = lru_cache(maxsize=None)(lambda: _Runner(problem(), options))
    return problem, solved, runner


def assert_statistic_gradients(runner, statistic: str, z, labels, rtol: float, atol_fraction: float):
    """The optimiser kernel's Jacobian (the objective's statistic set to `statistic`, one of
    `fwd.STATISTICS`) against central differences of its values at the scaled design z, for the rows
    `labels` ("objective" or limit names; atol = atol_fraction x the row's largest |derivative|);
    the design is valid and the whole Jacobian finite."""
    import dataclasses

    import numpy as np

    import flexwheel_jax.design as fwd

    weights = np.asarray([float(s == statistic) for s in fwd.STATISTICS])
    data = runner.data.replace(samples=dataclasses.replace(runner.data.samples, statistic_weights=weights))
    _, J, out = kernel_values(runner, z[None], data)
    assert bool(out["valid"][0])
    fd = central_differences(runner, z, data)
    names = runner.problem.limit_names
    for label in labels:
        row = 0 if label == "objective" else 1 + list(runner.rows).index(names.index(label))
        np.testing.assert_allclose(J[0, row], fd[row], rtol=rtol, atol=atol_fraction * np.abs(fd[row]).max(),
                                   err_msg=label)
    assert np.all(np.isfinite(J))
