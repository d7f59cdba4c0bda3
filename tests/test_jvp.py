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


def test_node_angle_jvp_matches_differentiating_the_primal():
    """`contact._node_angles`' hand-written JVP (through the edge angle) against JAX's own
    derivative of the same primal code, first and second order, on arcs up to 90 degrees."""
    from flexwheel_jax.contact import ArcPoints, _node_angles
    from flexwheel_jax.quadrature import FRONT_GRADING, arc_rule

    rule = arc_rule(jnp.asarray(1.1), 24, FRONT_GRADING, jnp.float64)
    rng = np.random.default_rng(3)
    edge, length = (jnp.asarray(x) for x in (rng.uniform(0.05, 1.5, 16), rng.uniform(0.0, 1.5, 16)))
    length = jnp.minimum(length, edge)
    d_edge, d_length = (jnp.asarray(x) for x in rng.normal(size=(2, 16)))

    def angles(fn, theta, arc):   # the edge's cos and sin are those of one angle, as in the model
        c, s = jnp.cos(theta)[:, None], jnp.sin(theta)[:, None]
        return fn(c, s, arc[:, None], rule.s, rule.inv_s)

    def directional(fn):
        return lambda theta, arc: jax.jvp(lambda a, b: angles(fn, a, b), (theta, arc), (d_edge, d_length))[1]

    custom, plain = directional(_node_angles), directional(_node_angles.fun)
    for field, got, expected in zip(ArcPoints._fields, custom(edge, length), plain(edge, length)):
        np.testing.assert_allclose(np.asarray(got), np.asarray(expected), rtol=1e-12, atol=1e-13, err_msg=field)
    second = [jax.jvp(fn, (edge, length), (d_length, d_edge))[1] for fn in (custom, plain)]
    for field, got, expected in zip(ArcPoints._fields, *second):
        np.testing.assert_allclose(np.asarray(got), np.asarray(expected), rtol=1e-10, atol=1e-12, err_msg=field)
