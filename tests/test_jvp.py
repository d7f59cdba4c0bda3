"""Forward mode (jvp / jacfwd) agrees with reverse mode, also under jit and vmap."""

import jax
import jax.numpy as jnp
import numpy as np

from model_fixtures import MODELS, jacobian_fn, outputs_fn, reference_parameters


def test_jacfwd_equals_jacrev_flexible_lyasko():
    params = reference_parameters(load=3000.0, slip=0.25)
    fn = outputs_fn(MODELS["flexible-lyasko"])
    forward = jax.jit(jax.jacfwd(fn))(params)
    reverse = jacobian_fn(MODELS["flexible-lyasko"])(params)
    for name in params:
        np.testing.assert_allclose(np.asarray(forward[name]), np.asarray(reverse[name]), rtol=1e-10,
                                   atol=1e-12 * np.max(np.abs(np.asarray(reverse[name]))), err_msg=name)


def test_jvp_under_vmap_equilibrium():
    params = reference_parameters()
    fn = outputs_fn(MODELS["flexible-equilibrium"])
    slips = jnp.linspace(0.05, 0.9, 4)

    def directional(slip):
        point = {**params, "slip": slip}
        tangent = {k: jnp.zeros_like(v) for k, v in point.items()}
        tangent["diameter"] = jnp.asarray(1.0)
        return jax.jvp(fn, (point,), (tangent,))

    primal, batched = jax.jit(jax.vmap(directional))(slips)
    reverse = jacobian_fn(MODELS["flexible-equilibrium"])
    for index, slip in enumerate(slips):
        expected = reverse({**params, "slip": slip})["diameter"]
        np.testing.assert_allclose(np.asarray(batched[index]), np.asarray(expected), rtol=1e-10)
        # A forward call takes the outputs from the last Newton step's jvp, linearised to the root;
        # under jvp they are evaluated at the root (`traction._equilibrium_contact`): the same numbers.
        forward = fn({**params, "slip": slip})
        np.testing.assert_allclose(np.asarray(primal[index]), np.asarray(forward), rtol=1e-12, atol=0)
