"""`Model`: which equations the library evaluates, and their traced coefficients.

    fw.Model()                                  # the source's flexible wheel, Lyasko sinkage (default)
    fw.Model(contact="rigid")                   # the source's equations with theta_c = 0 (rigid rim)
    fw.Model(contact="rigid", bulldozing="none", tread="none")
    fw.Model(contact="wong_reece")              # classical Wong–Reece rigid wheel, no extra terms
    fw.Model(contact="wong_reece", tread="lugs")   # ... with shearing at the grouser tips

A `Model` is a frozen pytree. Its choices (`contact`, `sinkage`, `bulldozing`, `tread`) are
static metadata: each combination compiles once. Its numbers (`a0`, `a1`, `lug_effect`) are
traced leaves: they can be batched, swept, fitted by `fw.calibrate` and differentiated, and
new values never recompile.

Choices (defaults depend on the contact family, as the table shows):

| field        | values                                  | flexible / rigid | wong_reece    |
|--------------|-----------------------------------------|------------------|---------------|
| `contact`    | "flexible", "rigid", "wong_reece"        |                  |               |
| `sinkage`    | "lyasko" (Eq. 12), "equilibrium" (F_z=W) | "lyasko"         | "equilibrium" (only) |
| `bulldozing` | "source" (Eq. 27), "none"                | "source"         | "none"        |
| `tread`      | "source" (Eq. 32), "lugs", "none"        | "source"         | "none"        |

"lugs" (Wong–Reece only) shears the soil at the grouser tips, radius r_s = r + lug_effect h
(docs/model.md, "Lugs"). This module is the one place that maps a choice to its functions
(`contact_family`); the drivers pass a `Model` through and never branch on it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, NamedTuple

import jax
from jaxtyping import ArrayLike

__all__ = ["Model", "CONTACTS", "SINKAGES", "BULLDOZING", "TREADS", "MODEL_RANGES", "MODEL_FIELDS",
           "ContactFamily", "contact_family", "as_model"]

CONTACTS = ("flexible", "rigid", "wong_reece")
SINKAGES = ("lyasko", "equilibrium")
BULLDOZING = ("source", "none")
TREADS = ("source", "lugs", "none")

# (lower, upper, lower_inclusive, upper_inclusive, unit), as `params.SOIL_RANGES`.
MODEL_RANGES: dict[str, tuple[float, float, bool, bool, str]] = {
    "a0": (0.0, 1.0, False, False, "-"),
    "a1": (-1.0, 1.0, False, False, "-"),
    "lug_effect": (0.0, math.inf, True, False, "-"),
}
#: The traced float fields of `Model`, in order.
MODEL_FIELDS: tuple[str, ...] = tuple(MODEL_RANGES)


def _static(default=None):
    return dataclasses.field(default=default, metadata=dict(static=True))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Model:
    """The model family and its options (static) with its fitted coefficients (traced).

    Attributes:
        contact: "flexible" (the source's three-segment flexible wheel AB | BC | CD, default),
            "rigid" (the source's equations with theta_c = 0, d = 0), or "wong_reece"
            (Wong & Reece 1967, the classical driven rigid wheel).
        sinkage: "lyasko" (z' = (1 + i)/(1 - 0.5 i) z_e, Eq. 12) or "equilibrium" (z' from
            F_z = W) for the source's contacts; Wong–Reece always balances vertically
            ("equilibrium", the default and only value for it).
        bulldozing: "source" (R_b of Eq. 27) or "none".
        tread: "source" (tread-strip thrust F_p of Eq. 32), "lugs" (Wong–Reece only: shear at
            the grouser tips, radius r + lug_effect * lug_height) or "none".
        a0, a1: Wong–Reece angle of maximum stress theta_m = (a0 + a1 i) theta_1 (-); Wong's
            fits are soil-dependent, 0.4 and 0.2 are the usual defaults. Need
            0 < a0 + a1 i < 1 (per lane; flagged otherwise).
        lug_effect: lambda_s in the shear radius r_s = r + lambda_s h of the "lugs" tread (-);
            1 shears at the grouser tips (Wong), 0 at the rim.
    """

    contact: str = _static("flexible")
    sinkage: str | None = _static(None)
    bulldozing: str | None = _static(None)
    tread: str | None = _static(None)
    a0: ArrayLike = 0.4
    a1: ArrayLike = 0.2
    lug_effect: ArrayLike = 1.0

    def __post_init__(self):
        if self.contact not in CONTACTS:
            raise ValueError(f"Model.contact = {self.contact!r} is not one of {', '.join(CONTACTS)}")
        classical = self.contact == "wong_reece"
        defaults = dict(sinkage="equilibrium" if classical else "lyasko",
                        bulldozing="none" if classical else "source",
                        tread="none" if classical else "source")
        for name, allowed in (("sinkage", SINKAGES), ("bulldozing", BULLDOZING), ("tread", TREADS)):
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, defaults[name])
            elif value not in allowed:
                raise ValueError(f"Model.{name} = {value!r} is not one of {', '.join(allowed)}")
        if classical and self.sinkage != "equilibrium":
            raise ValueError("Model(contact='wong_reece') balances the load vertically: its sinkage is "
                             f"'equilibrium', not {self.sinkage!r}")
        if self.tread == "lugs" and not classical:
            raise ValueError("Model.tread = 'lugs' (shear at the grouser tips) is defined for "
                             "contact='wong_reece' only; the source's contacts use tread='source' or 'none'")

    def replace(self, **changes) -> "Model":
        """A copy with some fields changed (choices validated again)."""
        return dataclasses.replace(self, **changes)

    @property
    def rigid(self) -> bool:
        """True for the rigid-wheel families (no deformation, no wheel stiffness needed)."""
        return self.contact != "flexible"

    @property
    def label(self) -> str:
        """A short readable name, e.g. "wong_reece + lugs" or "flexible, lyasko"."""
        parts = [self.contact if self.contact == "wong_reece" else f"{self.contact}, {self.sinkage}"]
        default = Model(contact=self.contact)
        for name in ("bulldozing", "tread"):
            value = getattr(self, name)
            if value != getattr(default, name):
                parts.append(f"{name} {value}" if value != "lugs" else "lugs")
        return " + ".join(parts) if self.contact == "wong_reece" else ", ".join(parts)

    def choices(self) -> dict[str, str]:
        """The static choices as a dict (for reports and JSON)."""
        return dict(contact=self.contact, sinkage=self.sinkage, bulldozing=self.bulldozing, tread=self.tread)


def as_model(model: Model | None) -> Model:
    """`model`, or the default `Model()` for None; a clear error for anything else."""
    if model is None:
        return Model()
    if not isinstance(model, Model):
        raise TypeError(f"model must be a flexwheel_jax.Model, not {type(model).__name__} "
                        "(e.g. fw.Model(contact='wong_reece'))")
    return model


class ContactFamily(NamedTuple):
    """The two functions of a contact family (see `contact_family`).

    Attributes:
        static: (wheel, soil, load, model, nodes) -> `StaticState`, once per geometry.
        dynamic: (static, wheel, soil, load, slip, model, nodes, start=None) -> `traction.ContactForces`;
            `start` (m): a neighbouring point's dynamic sinkage, where an iterative vertical
            balance starts (`traction.neighbour_start`), or None.
    """

    static: Callable[..., Any]
    dynamic: Callable[..., Any]


def contact_family(model: Model) -> ContactFamily:
    """The static-balance and contact-force functions of `model.contact` (the one dispatch)."""
    # Imported here: the families import this module (for `Model`).
    if model.contact == "wong_reece":
        from .wong_reece import wong_reece_contact, wong_reece_static

        return ContactFamily(wong_reece_static, wong_reece_contact)
    from .static import flexible_balance, rigid_balance
    from .traction import source_contact

    return ContactFamily(flexible_balance if model.contact == "flexible" else rigid_balance, source_contact)
