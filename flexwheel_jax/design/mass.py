"""Wheel mass model: the default thin-shell estimate, replaceable by any traceable function.

Default (issue 3, item 3):

    m = m_hub + rho_A * pi * D * lam * B + rho_L * pi * D        (kg)

    m_hub = 5.0 kg            hub, motor flange and spokes
    rho_A = 23.6 kg/m^2       carcass areal density: two 1.5 mm spring-steel layers
                              (carcass and tread strips), 2 * 1.5e-3 m * 7870 kg/m^3
    rho_L = 3.0 kg/m          rim linear density (per metre of circumference)

The carcass area is the circumference pi D times the equivalent width lam B (the band of
carcass that carries load); the rim is a ring of length pi D.

A user model is any function ``mass(diameter, width, lam) -> kg`` written with `jax.numpy`
(it is traced and differentiated), for example::

    def my_mass(diameter, width, lam):
        return 8.0 + 30.0 * jnp.pi * diameter * width

    problem = problem.replace(mass_model=my_mass)
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Union

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

__all__ = ["MassModel", "DEFAULT_MASS_MODEL", "MassFunction", "wheel_mass"]

#: A wheel mass function: (diameter (m), width (m), lam (-)) -> mass (kg), traceable.
MassFunction = Callable[[ArrayLike, ArrayLike, ArrayLike], Array]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MassModel:
    """Default wheel mass model m = hub + carcass_areal_density pi D lam B + rim_linear_density pi D.

    Attributes:
        hub: hub mass (kg).
        carcass_areal_density: areal density of the carcass and tread strips (kg/m^2).
        rim_linear_density: rim mass per metre of circumference (kg/m).

    The fields are pytree leaves, so the model can be traced and differentiated.
    """

    hub: ArrayLike = 5.0
    carcass_areal_density: ArrayLike = 23.6
    rim_linear_density: ArrayLike = 3.0

    def __call__(self, diameter: ArrayLike, width: ArrayLike, lam: ArrayLike) -> Array:
        """Wheel mass (kg) of a wheel of diameter D (m), width B (m), equivalent-width coefficient lam."""
        circumference = jnp.pi * diameter
        return (self.hub + self.carcass_areal_density * circumference * lam * width
                + self.rim_linear_density * circumference)

    def replace(self, **changes) -> "MassModel":
        return dataclasses.replace(self, **changes)


#: The default model (5.0 kg, 23.6 kg/m^2, 3.0 kg/m).
DEFAULT_MASS_MODEL = MassModel()


def wheel_mass(diameter: ArrayLike, width: ArrayLike, lam: ArrayLike,
               model: Union[MassModel, MassFunction] = DEFAULT_MASS_MODEL) -> Array:
    """Wheel mass (kg) from a mass model (default `DEFAULT_MASS_MODEL`)."""
    return jnp.asarray(model(diameter, width, lam))
