"""Soil and wheel parameters: frozen pytrees with named SI fields, presets and range checks.

Every float field is a pytree leaf, so it can be traced, batched with `jax.vmap` and
differentiated. Which equations use them (flexible or rigid wheel, Wong–Reece, ...) is the
`flexwheel_jax.Model`'s choice, not a field of the wheel.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike

from .quadrature import node_sum

__all__ = [
    "Soil",
    "Wheel",
    "JLU_M1",
    "REFERENCE_WHEEL",
    "SOIL_RANGES",
    "WHEEL_RANGES",
    "validate_inputs",
    "inputs_in_range",
    "slip_in_range",
    "canonicalize",
    "is_concrete",
]


def _replace(self, **changes):
    return dataclasses.replace(self, **changes)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Soil:
    """Bekker–Janosi soil (source Table 2) plus the gravity of its environment.

    Attributes:
        n: Bekker sinkage exponent (-).
        kc: Bekker cohesive modulus k_c (N/m^(n+1)).
        kphi: Bekker frictional modulus k_phi (N/m^(n+2)).
        c: cohesion (Pa).
        phi: internal friction angle (rad).
        K: Janosi shear deformation modulus (m).
        density: bulk density (kg/m^3).
        gravity: gravitational acceleration (m/s^2): 9.81 in a soil bin, 1.62 on the Moon.
    """

    n: ArrayLike
    kc: ArrayLike
    kphi: ArrayLike
    c: ArrayLike
    phi: ArrayLike
    K: ArrayLike
    density: ArrayLike
    gravity: ArrayLike = 9.81

    replace = _replace

    @property
    def unit_weight(self):
        """Unit weight gamma = density * gravity (N/m^3)."""
        return self.density * self.gravity


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Wheel:
    """A wheel: the flexible metal wheel's fields, of which the rigid models use a subset.

    Attributes:
        diameter: outer diameter D (m); radius r = D/2.
        width: nominal width B (m), used by bulldozing and tread thrust.
        lam: equivalent-width coefficient lambda (-), B* = lam * B (Eq. 6).
        k1: linear coefficient of the hard-ground load–deformation fit W1 = k1 d + k2 d^2 (N/m), Eq. 1.
        k2: quadratic coefficient of that fit (N/m^2).
        lug_height: tread-strip (lug, grouser) height h_b (m): Eq. 32 for the source's tread,
            the grouser height of the Wong–Reece "lugs" tread.
        rebound: rear rebound ratio rho (-): rear sinkage = rho * front sinkage (source's contacts).

    Rigid models (`Model(contact="rigid")`, `"wong_reece"`) ignore k1, k2 (and Wong–Reece
    ignores rebound); the family is chosen by `flexwheel_jax.Model`.
    """

    diameter: ArrayLike
    width: ArrayLike
    lam: ArrayLike = 0.75
    k1: ArrayLike = 178.21e3
    k2: ArrayLike = 4187.66e3
    lug_height: ArrayLike = 0.0015
    rebound: ArrayLike = 0.3

    replace = _replace

    @property
    def radius(self):
        """Radius r = D/2 (m)."""
        return 0.5 * self.diameter

    @property
    def equivalent_width(self):
        """Equivalent width B* = lam * B (m), Eq. 6."""
        return self.lam * self.width


#: Lunar soil simulant JLU-M-1 (source Table 2), soil-bin gravity 9.81 m/s^2.
JLU_M1 = Soil(
    n=1.03,
    kc=22.14e3,
    kphi=1438.5e3,
    c=0.32e3,
    phi=math.radians(34.6),
    K=1.21e-2,
    density=1.87e3,
    gravity=9.81,
)

#: Reference wheel. The source does not give its test wheel's size: D = 1.0 m and
#: B = 0.3 m are this project's assumption (inside the soil bin's 0.8–1.2 m, < 0.55 m).
REFERENCE_WHEEL = Wheel(diameter=1.0, width=0.3)

# (lower, upper, lower_inclusive, upper_inclusive, unit)
_Range = tuple[float, float, bool, bool, str]
SOIL_RANGES: dict[str, _Range] = {
    "n": (0.0, math.inf, False, False, "-"),
    "kc": (-math.inf, math.inf, False, False, "N/m^(n+1)"),
    "kphi": (0.0, math.inf, False, False, "N/m^(n+2)"),
    "c": (0.0, math.inf, True, False, "Pa"),
    "phi": (0.0, 0.5 * math.pi, False, False, "rad"),
    "K": (0.0, math.inf, False, False, "m"),
    "density": (0.0, math.inf, False, False, "kg/m^3"),
    "gravity": (0.0, math.inf, False, False, "m/s^2"),
}
WHEEL_RANGES: dict[str, _Range] = {
    "diameter": (0.0, math.inf, False, False, "m"),
    "width": (0.0, math.inf, False, False, "m"),
    "lam": (0.0, 1.0, False, True, "-"),
    "k1": (0.0, math.inf, True, False, "N/m"),
    "k2": (0.0, math.inf, True, False, "N/m^2"),
    "lug_height": (0.0, math.inf, True, False, "m"),
    "rebound": (0.0, 1.0, True, True, "-"),
}
OPERATING_RANGES: dict[str, _Range] = {
    "load": (0.0, math.inf, False, False, "N"),
    "slip": (0.0, 1.0, True, False, "-"),
}


def _interval(rng: _Range) -> str:
    lo, hi, lo_in, hi_in, unit = rng
    left = "[" if lo_in else "("
    right = "]" if hi_in else ")"
    fmt = lambda v: ("-inf" if v < 0 else "inf") if math.isinf(v) else f"{v:g}"
    return f"{left}{fmt(lo)}, {fmt(hi)}{right} {unit}"


def _in_range(x, rng: _Range):
    lo, hi, lo_in, hi_in, _ = rng
    above = (x >= lo) if lo_in else (x > lo)
    below = (x <= hi) if hi_in else (x < hi)
    return above & below


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_field(owner: str, name: str, value: Any, rng: _Range) -> None:
    arr = np.asarray(value, dtype=float)
    ok = np.isfinite(arr) & _in_range(arr, rng)
    if not np.all(ok):
        bad = arr[~ok].ravel()[0] if arr.ndim else float(arr)
        extra = ""
        if name == "phi":
            extra = f" (= {math.degrees(bad):g} deg; Soil.phi is in radians)"
        raise ValueError(
            f"{owner}{name} = {bad:g}{extra} is outside the valid range {_interval(rng)}"
        )


def validate_inputs(wheel: Wheel, soil: Soil, load=None, slip=None, model=None) -> None:
    """Raise `ValueError` naming the field, its value and its valid range.

    `model` (a `flexwheel_jax.Model`, default `Model()`) adds its coefficients' ranges and
    decides whether the wheel needs a stiffness (flexible contact only). Only concrete
    (non-traced) values are checked; traced values are checked per lane by
    `inputs_in_range`, which feeds the results' validity flag.
    """
    from .model import MODEL_RANGES, as_model

    model = as_model(model)
    for name, rng in WHEEL_RANGES.items():
        value = getattr(wheel, name)
        if _is_concrete(value):
            _check_field("Wheel.", name, value, rng)
    for name, rng in SOIL_RANGES.items():
        value = getattr(soil, name)
        if _is_concrete(value):
            _check_field("Soil.", name, value, rng)
    for name, value in (("load", load), ("slip", slip)):
        if value is not None and _is_concrete(value):
            _check_field("", name, value, OPERATING_RANGES[name])
    # The Bekker modulus k = kc/B* + kphi must be positive (kc may be negative).
    leaves = (soil.kc, soil.kphi, wheel.lam, wheel.width)
    if all(_is_concrete(v) for v in leaves):
        k = np.asarray(soil.kc, float) / (np.asarray(wheel.lam, float) * np.asarray(wheel.width, float))
        k = k + np.asarray(soil.kphi, float)
        if not np.all(k > 0):
            bad = np.ravel(k[~(k > 0)] if np.ndim(k) else k)[0]
            raise ValueError(
                f"Bekker modulus kc/B* + kphi = {bad:g} N/m^(n+2) must be > 0 "
                "(Soil.kc is too negative for this equivalent width)"
            )
    if _is_concrete(wheel.k1) and _is_concrete(wheel.k2) and not model.rigid:
        if not np.all((np.asarray(wheel.k1) > 0) | (np.asarray(wheel.k2) > 0)):
            raise ValueError("Wheel.k1 and Wheel.k2 are both 0: a flexible wheel needs a stiffness > 0")
    for name, rng in MODEL_RANGES.items():
        value = getattr(model, name)
        if _is_concrete(value):
            _check_field("Model.", name, value, rng)
    if model.contact == "wong_reece" and slip is not None and is_concrete(model.a0, model.a1, slip):
        ratio = np.asarray(model.a0, float) + np.asarray(model.a1, float) * np.asarray(slip, float)
        if not np.all((ratio > 0) & (ratio < 1)):
            bad = np.ravel(ratio[~((ratio > 0) & (ratio < 1))] if np.ndim(ratio) else ratio)[0]
            raise ValueError(f"Model.a0 + Model.a1 * slip = {bad:g} is outside (0, 1): the Wong–Reece angle "
                             "of maximum stress theta_m = (a0 + a1 i) theta_1 must lie inside the contact")


def inputs_in_range(wheel: Wheel, soil: Soil, load, slip=None, model=None):
    """Per-lane boolean: every field inside its valid range (traceable).

    The per-field checks are combined by one sum (a `dot`, `_all_of`), not by a chain of `&`: XLA
    copies an elementwise chain into every fusion that reads a value it guards (`canonicalize`
    guards every field), and in the optimiser's kernels those copies were most of the program
    (docs/performance.md, "Validity checks").
    """
    from .model import MODEL_RANGES, as_model

    model = as_model(model)
    checks = [jnp.isfinite(v) & _in_range(v, rng) for v, rng in
              [(getattr(wheel, name), rng) for name, rng in WHEEL_RANGES.items()]
              + [(getattr(soil, name), rng) for name, rng in SOIL_RANGES.items()]
              + [(load, OPERATING_RANGES["load"])]
              + [(getattr(model, name), rng) for name, rng in MODEL_RANGES.items()]]
    checks.append(soil.kc / (wheel.lam * wheel.width) + soil.kphi > 0)
    if not model.rigid:
        checks.append((wheel.k1 > 0) | (wheel.k2 > 0))
    if slip is not None:
        checks.append(slip_in_range(slip, model))
    return _all_of(checks)


def _all_of(checks):
    """The lanes where every boolean of `checks` (broadcast together) holds: the count of failed
    checks as a product with a vector of ones (`quadrature.node_sum`), a `dot`, which XLA computes
    once; the `reduce` of `jnp.all` it rewrites into the chain of `and`s again."""
    failed = jnp.stack([~c for c in jnp.broadcast_arrays(*checks)], axis=-1).astype(jnp.result_type(float))
    return node_sum(failed) == 0


def slip_in_range(slip, model=None):
    """Per-lane boolean: the slip is in [0, 1) and, for Wong–Reece, 0 < a0 + a1 slip < 1 (traceable)."""
    from .model import as_model

    model = as_model(model)
    ok = jnp.isfinite(slip) & _in_range(slip, OPERATING_RANGES["slip"])
    if model.contact == "wong_reece":
        ratio = model.a0 + model.a1 * slip
        ok = ok & (ratio > 0) & (ratio < 1)
    return ok


def _common_float_dtype(leaves):
    # Python scalars, and weakly typed arrays (Python scalars passed through `jax.jit`), take the
    # dtype of the typed leaves, as in JAX's own promotion.
    floats = [jnp.result_type(leaf) for leaf in leaves
              if hasattr(leaf, "dtype") and not getattr(leaf, "weak_type", False)
              and jnp.issubdtype(jnp.result_type(leaf), jnp.floating)]
    if not floats:
        return jnp.result_type(float)
    dtype = floats[0]
    for other in floats[1:]:
        dtype = jnp.promote_types(dtype, other)
    return dtype


def canonicalize(wheel: Wheel, soil: Soil, load, slip=None, model=None):
    """Cast every field to one floating dtype and replace out-of-range lanes by safe values.

    Returns (wheel, soil, load, slip, model, in_range). Lanes whose inputs are out of range
    are computed at the reference wheel/soil/model so that they stay finite (no NaN can leak
    into valid lanes or gradients); `in_range` marks them for the status flag.
    """
    from .model import MODEL_FIELDS, Model, as_model

    model = as_model(model)
    leaves = jax.tree_util.tree_leaves((wheel, soil, load, slip, model))
    dtype = _common_float_dtype(leaves)
    cast = lambda tree: jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), tree)
    wheel, soil, load, model = cast(wheel), cast(soil), cast(load), cast(model)
    slip = None if slip is None else cast(slip)
    ok = inputs_in_range(wheel, soil, load, slip, model)
    pick = lambda x, ref: jnp.where(ok, x, jnp.asarray(ref, dtype))
    wheel = Wheel(**{f: pick(getattr(wheel, f), getattr(REFERENCE_WHEEL, f)) for f in WHEEL_RANGES})
    soil = Soil(**{f: pick(getattr(soil, f), getattr(JLU_M1, f)) for f in SOIL_RANGES})
    reference_model = Model()
    model = model.replace(**{f: pick(getattr(model, f), getattr(reference_model, f)) for f in MODEL_FIELDS})
    load = pick(load, 4000.0)
    slip = None if slip is None else pick(slip, 0.2)
    return wheel, soil, load, slip, model, ok


def as_input(value):
    """A load or slip given as a Python list or tuple of numbers, as a NumPy array (a list would
    otherwise be a pytree of separate scalars); anything else unchanged."""
    return np.asarray(value, dtype=float) if isinstance(value, (list, tuple)) else value


def is_concrete(*trees) -> bool:
    """True when no leaf of the given pytrees is a JAX tracer (an eager call)."""
    return all(_is_concrete(leaf) for leaf in jax.tree_util.tree_leaves(trees))
