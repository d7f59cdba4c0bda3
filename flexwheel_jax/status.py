"""Per-lane status flags: what the model could not represent, in words.

A result's `status` is a bitwise OR of the flags below (0 = valid). Eager calls turn a
non-zero status into a `ValueError` carrying these sentences; under `jit`/`vmap` the
flags are returned and the lane's numbers are finite placeholders to be masked out.
"""

from __future__ import annotations

import numpy as np

__all__ = ["OK", "INVALID_INPUT", "NO_STATIC_EQUILIBRIUM", "SOIL_ABOVE_AXLE_STATIC",
           "SOIL_ABOVE_AXLE", "NO_DYNAMIC_EQUILIBRIUM", "NOT_CONVERGED", "STALLED", "NO_DRIVE_NEEDED",
           "LEVEL_GROUND_FAILS", "GRADE_LIMIT", "describe", "raise_for_status"]

OK = 0
INVALID_INPUT = 1
NO_STATIC_EQUILIBRIUM = 2
SOIL_ABOVE_AXLE_STATIC = 4
SOIL_ABOVE_AXLE = 8
NO_DYNAMIC_EQUILIBRIUM = 16
NOT_CONVERGED = 32
# Vehicle mechanics (`flexwheel_jax.vehicle`):
STALLED = 64
NO_DRIVE_NEEDED = 128
LEVEL_GROUND_FAILS = 256
GRADE_LIMIT = 512

MESSAGES = {
    INVALID_INPUT: "an input is outside its valid range (eager calls name it)",
    NO_STATIC_EQUILIBRIUM: (
        "no static equilibrium: the load exceeds what the wheel carries even when flattened "
        "to its axle (W1(r) < W); the wheel is too small or too soft for this load"
    ),
    SOIL_ABOVE_AXLE_STATIC: (
        "no static equilibrium with the soil below the axle: the soil would rise above the axle "
        "(static sinkage + deformation > radius); the load is too high for this soil and wheel"
    ),
    SOIL_ABOVE_AXLE: (
        "the dynamic sinkage puts the soil above the axle (deformation + sinkage > radius) "
        "at this slip; the model cannot represent it"
    ),
    NO_DYNAMIC_EQUILIBRIUM: (
        "no vertical equilibrium at this slip: even with the soil at the axle the soil "
        "cannot carry the load (equilibrium sinkage model)"
    ),
    NOT_CONVERGED: "the sinkage iteration did not converge within its step limit",
    STALLED: ("stalled: the wheels cannot deliver the pull this condition needs at any slip up to "
              "slip_max (drawbar pull < required pull)"),
    NO_DRIVE_NEEDED: ("no drive needed: the drawbar pull at zero slip already meets the required pull, "
                      "so the operating slip is 0"),
    LEVEL_GROUND_FAILS: "not even level ground is climbed at the gradeability slip (drawbar pull <= 0)",
    GRADE_LIMIT: "45 deg or more is climbed at the gradeability slip (the search's upper limit is reported)",
}


def describe(status: int) -> list[str]:
    """The sentences for every flag set in one integer status."""
    status = int(status)
    return [text for flag, text in MESSAGES.items() if status & flag]


def raise_for_status(status, context: str) -> None:
    """Raise `ValueError` if any lane of `status` is non-zero, with the reasons in words."""
    arr = np.asarray(status)
    if not np.any(arr):
        return
    combined = int(np.bitwise_or.reduce(arr.ravel()))
    count = int(np.count_nonzero(arr))
    where = "" if arr.ndim == 0 else f" ({count} of {arr.size} points)"
    reasons = "; ".join(describe(combined))
    raise ValueError(f"{context}{where}: {reasons}")
