"""Model-form spread of a design: the same wheel under every model family.

The optimum of a sizing problem is found under the problem's `Model`. How much of it is the
model's form rather than the wheel? `model_spread` evaluates the design (D, B, lam) at the
problem's load, soil and design slips under each family of `SPREAD_MODELS` and reports its
drawbar pull, sinkage and torque, so a designer sees the spread before trusting one number
(docs/validation.md).
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import time
from pathlib import Path
from typing import Mapping, Optional, Sequence

import jax
import numpy as np

from .. import kernel_store
from ..cache import enable_compilation_cache, fast_compile_options_applied, use_fast_compile_options
from ..model import Model
from ..traction import prefetch_traction, traction, traction_stored
from .problem import Problem

__all__ = ["SPREAD_MODELS", "model_spread", "model_spread_stored", "prefetch_model_spread", "spread_table",
           "start_model_spread_process", "wait_for_model_spread_process"]

#: The families a design is re-evaluated under, by label.
SPREAD_MODELS: dict[str, Model] = {
    "source flexible, lyasko": Model(),
    "source flexible, equilibrium": Model(sinkage="equilibrium"),
    "source rigid": Model(contact="rigid"),
    "source rigid, no R_b/F_p": Model(contact="rigid", bulldozing="none", tread="none"),
    "wong_reece": Model(contact="wong_reece"),
}


def model_spread(problem: Problem, design, models: dict[str, Model] | None = None,
                 evaluated: Mapping[str, Sequence[float]] | None = None) -> list[dict]:
    """Drawbar pull (N), sinkage (m), torque (N·m) of `design` = (D m, B m, lam) under each model.

    Values are means over the problem's design slips (sinkage and torque: the largest, as the
    limits read them); `valid` is False where a model cannot represent some slip (its values
    are then None). The problem's own model comes first, labelled "(problem)"; a family equal
    to it is not evaluated twice.

    Args:
        problem, design: the problem and the design (D m, B m, lam).
        models: the families by label (default `SPREAD_MODELS`).
        evaluated: the problem's own model already evaluated at `design` at every design slip,
            each point valid: `drawbar_pull`, `sinkage`, `torque` and `bulldozing_resistance` per
            slip (SI), e.g. the optimum's `DesignResult.per_slip`. Its row then comes from these
            instead of another evaluation (and another compiled kernel in a fresh process).
    """
    diameter, width, lam = (float(v) for v in design)
    wheel = problem.wheel.replace(diameter=diameter, width=width, lam=lam)
    slips = np.asarray(problem.slips, float)
    out = []
    for k, (label, model) in enumerate(_rows(problem, models)):
        if k == 0 and evaluated is not None:
            per_slip, valid = {name: np.asarray(evaluated[name], float) for name in _PER_SLIP}, True
        else:
            tr = traction(wheel, problem.soil, problem.load, slips, model=model, check=False)
            per_slip = {name: np.asarray(getattr(tr, name)) for name in _PER_SLIP}
            valid = bool(np.all(np.asarray(tr.status) == 0))
        pick = lambda name, reduce: float(reduce(per_slip[name])) if valid else None
        out.append(dict(model=label, choices=model.choices(), valid=valid,
                        drawbar_pull=pick("drawbar_pull", np.mean), sinkage=pick("sinkage", np.max),
                        torque=pick("torque", np.max), bulldozing_resistance=pick("bulldozing_resistance", np.mean)))
    return out


#: The per-slip quantities a spread row reads (`Traction` fields, `DesignResult.per_slip` keys).
_PER_SLIP = ("drawbar_pull", "sinkage", "torque", "bulldozing_resistance")


def prefetch_model_spread(problem: Problem, models: dict[str, Model] | None = None,
                          evaluated: bool = False) -> None:
    """Start loading the compiled kernels `model_spread(problem, ...)` will run, in the background
    (`prefetch_traction`), so that they load while the optimiser's kernel does; with `evaluated`,
    not the problem's own model's (its row will come from `model_spread(..., evaluated=...)`).
    Nothing happens when the kernel store is off."""
    for model in _kernel_models(problem, models, evaluated):
        prefetch_traction(*_kernel_arguments(problem), model=model)


def model_spread_stored(problem: Problem, models: dict[str, Model] | None = None,
                        evaluated: bool = False) -> bool:
    """Whether every kernel `model_spread(problem, ...)` will run (with `evaluated`: all but the
    problem's own model's) would load from the kernel store (`fw.traction_stored`) rather than
    trace and compile. False when the store is off."""
    return all(traction_stored(*_kernel_arguments(problem), model=model)
               for model in _kernel_models(problem, models, evaluated))


def _kernel_models(problem: Problem, models: dict[str, Model] | None, evaluated: bool) -> list[Model]:
    """The models whose traction kernels `model_spread` runs: every row's, or with `evaluated` all
    but the problem's own (its row then comes from the optimum's evaluation)."""
    return [model for _, model in _rows(problem, models)[1 if evaluated else 0:]]


def _kernel_arguments(problem: Problem) -> tuple:
    """(wheel, soil, load, slips) of the spread's `fw.traction` calls, as far as their kernels go: a
    design changes the wheel's values, not its shapes."""
    return problem.wheel, problem.soil, problem.load, np.asarray(problem.slips, float)


def start_model_spread_process(problem: Problem, models: dict[str, Model] | None = None,
                               evaluated: bool = False) -> Optional[subprocess.Popen]:
    """Start another Python process that compiles the model-form spread's kernels into the kernel
    store (one `fw.traction` call per model), with this process's compile settings (float64, dtype
    promotion, compile options, cache directory), and return it; None when the kernel store is
    off or already holds them (`model_spread_stored`), on a machine with one core (where the two
    processes would take turns on it) and when no process can be started.

    A cold `optimize/size_wheel.py` runs it beside its optimiser kernel's trace and compilation:
    tracing holds a process's GIL, so the spread's four traction kernels (about 6 s of CPU, 3 s
    of it tracing and lowering) would otherwise take turns with the optimiser's in one
    interpreter. `wait_for_model_spread_process` waits for it while loading the kernels it has
    stored. A process that fails leaves the store as it was: the kernels are then compiled in
    this process. Its output is discarded.
    """
    directory = kernel_store.directory()
    if directory is None or _cores() < 2 or model_spread_stored(problem, models, evaluated):
        return None
    # What the kernels depend on, not the problem (whose mass model may be a function that does not pickle).
    try:
        payload = pickle.dumps(dict(arguments=_kernel_arguments(problem),
                                    models=_kernel_models(problem, models, evaluated),
                                    x64=bool(jax.config.jax_enable_x64),
                                    promotion=str(jax.config.jax_numpy_dtype_promotion),
                                    fast=fast_compile_options_applied()))
    except Exception:                   # a wheel, soil or model that does not pickle: compile here
        return None
    package_parent = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, FLEXWHEEL_CACHE_DIR=str(directory.parent),
               PYTHONPATH=os.pathsep.join(filter(None, [package_parent, os.environ.get("PYTHONPATH")])))
    try:
        child = subprocess.Popen([sys.executable, "-c", "from flexwheel_jax.design.spread import "
                                  "_compile_from_stdin; _compile_from_stdin()"], stdin=subprocess.PIPE,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    except OSError:                     # no interpreter to start (an embedded Python): compile here
        return None
    try:
        child.stdin.write(payload)
        child.stdin.close()
    except OSError:                     # the process has already ended
        pass
    return child


def wait_for_model_spread_process(process: subprocess.Popen, problem: Problem,
                                  models: dict[str, Model] | None = None, evaluated: bool = False,
                                  poll_seconds: float = 0.05) -> int:
    """Wait for a `start_model_spread_process` process to end, loading each kernel it has stored
    meanwhile in the background (`prefetch_traction`, as soon as `fw.traction_stored` sees it) and
    the rest when it ends (exported and compiled here if the process failed); returns the
    process's exit status. Then `model_spread` runs on loaded kernels.

    Args:
        process: the process; problem, models, evaluated: as given to `start_model_spread_process`.
        poll_seconds: how often the store is looked at (s).
    """
    arguments = _kernel_arguments(problem)
    waiting = _kernel_models(problem, models, evaluated)
    while waiting and process.poll() is None:
        stored = [model for model in waiting if traction_stored(*arguments, model=model)]
        for model in stored:
            prefetch_traction(*arguments, model=model)
        waiting = [model for model in waiting if model not in stored]
        time.sleep(poll_seconds)
    status = process.wait()
    for model in waiting:
        prefetch_traction(*arguments, model=model)
    return status


def _cores() -> int:
    """The cores this process may run on."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity is not None else (os.cpu_count() or 1)


def _compile_from_stdin() -> None:
    """The process of `start_model_spread_process`: its settings from stdin (a pickle), JAX set up
    as in the process that started it, then the spread's `fw.traction` calls (their values are not
    kept: the kernels are compiled and stored) and the executables' writes."""
    settings = pickle.load(sys.stdin.buffer)
    if settings["fast"]:
        use_fast_compile_options()      # before the first computation, as the starting process did
    jax.config.update("jax_enable_x64", settings["x64"])
    jax.config.update("jax_numpy_dtype_promotion", settings["promotion"])
    enable_compilation_cache()
    for model in settings["models"]:
        traction(*settings["arguments"], model=model, check=False)
    kernel_store.flush()


def _rows(problem: Problem, models: dict[str, Model] | None) -> list[tuple[str, Model]]:
    """(label, model) of the spread: the problem's own model first, then every other family."""
    models = dict(SPREAD_MODELS if models is None else models)
    rows = [("(problem) " + problem.model.label, problem.model)]
    return rows + [(label, model) for label, model in models.items() if model != problem.model]


def spread_table(rows: list[dict]) -> str:
    """The spread as a text table (DP N, sinkage mm, torque N·m, R_b N)."""
    heads = ["model", "DP [N]", "sinkage [mm]", "torque [N·m]", "R_b [N]"]
    cells = [[r["model"]] + ([f"{r['drawbar_pull']:.1f}", f"{1e3 * r['sinkage']:.1f}", f"{r['torque']:.0f}",
                              f"{r['bulldozing_resistance']:.0f}"] if r["valid"] else ["not representable", "", "", ""])
             for r in rows]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    line = lambda c: "  ".join(x.ljust(widths[0]) if i == 0 else x.rjust(widths[i]) for i, x in enumerate(c))
    return "\n".join([line(heads)] + [line(c) for c in cells])
