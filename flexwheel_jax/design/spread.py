"""Model-form spread of a design: the same wheel under every model family.

The optimum of a sizing problem is found under the problem's `Model`. How much of it is the
model's form rather than the wheel? `model_spread` evaluates the design (D, B, lam) at the
problem's load, soil and design slips under each family of `SPREAD_MODELS` and reports its
drawbar pull, sinkage and torque, so a designer sees the spread before trusting one number
(docs/validation.md).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..model import Model
from ..traction import prefetch_traction, traction
from .problem import Problem

__all__ = ["SPREAD_MODELS", "model_spread", "prefetch_model_spread", "spread_table"]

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
    slips = np.asarray(problem.slips, float)
    for _, model in _rows(problem, models)[1 if evaluated else 0:]:
        prefetch_traction(problem.wheel, problem.soil, problem.load, slips, model=model)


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
