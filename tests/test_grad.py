"""Reverse-mode gradients (jax.grad / jacrev) against central finite differences of the float64 model.

Derivatives come from the implicit function theorem at the sinkage solution, so they
must agree with differences of the converged model for every wheel field, soil field,
load and slip, for both sinkage models and both wheel kinds.
"""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import central_difference
from model_fixtures import MODELS, OUTPUTS, jacobian_fn, outputs_fn, reference_parameters

RTOL = 1e-6


def output_scales(params):
    load = float(params["load"])
    radius = 0.5 * float(params["diameter"])
    return np.array([load, load * radius, radius])


def check_against_differences(jacobian, params, fn, names=None):
    scales = output_scales(params)
    names = names or list(params)
    for name in names:
        x0 = float(params[name])

        def along(value, name=name):
            return fn({**params, name: jnp.asarray(value)})

        for out_index, out_name in enumerate(OUTPUTS):
            fd = central_difference(lambda v: along(v)[out_index], x0, rel_step=1e-4,
                                    abs_step=1e-6 if name in ("slip", "lug_height", "rebound", "c", "a1") else 1e-9)
            ad = float(jacobian[name][out_index])
            # relative 1e-6, with an absolute floor at 1e-9 of the output's scale per unit relative change
            floor = 1e-9 * scales[out_index] / max(abs(x0), 1e-3)
            assert abs(ad - fd) <= RTOL * abs(fd) + floor, (name, out_name, ad, fd)


@pytest.mark.parametrize("name", list(MODELS))
def test_jacrev_matches_finite_differences_for_every_input(name):
    """Every wheel, soil and model input (a0, a1, lug_effect included), load and slip."""
    params = reference_parameters(load=4000.0, slip=0.3)
    if name.startswith("wong_reece"):
        params["lug_height"] = params["lug_height"] * 4.0        # a grouser the lug model sees
    fn = outputs_fn(MODELS[name])
    jacobian = jacobian_fn(MODELS[name])(params)
    check_against_differences(jacobian, params, fn)


def test_grad_of_drawbar_pull_with_respect_to_design_variables_under_jit():
    params = reference_parameters(load=2700.0, slip=0.2)
    fn = outputs_fn(MODELS["flexible-lyasko"])

    @jax.jit
    def drawbar(design):
        return fn({**params, **design})[0]

    design = {k: params[k] for k in ("diameter", "width", "lam")}
    grad = jax.grad(drawbar)(design)
    for name in design:
        fd = central_difference(lambda v: drawbar({**design, name: jnp.asarray(v)}), float(design[name]), 1e-4)
        assert float(grad[name]) == pytest.approx(fd, rel=RTOL)


def test_grad_under_vmap_matches_pointwise():
    params = reference_parameters()
    fn = outputs_fn(MODELS["flexible-equilibrium"])
    widths = jnp.linspace(0.15, 0.6, 5)

    def drawbar(width):
        return fn({**params, "width": width})[0]

    batched = jax.jit(jax.vmap(jax.grad(drawbar)))(widths)
    pointwise = np.array([float(jax.grad(drawbar)(w)) for w in widths])
    np.testing.assert_allclose(np.asarray(batched), pointwise, rtol=1e-12)
