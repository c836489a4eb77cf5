"""sccm_jax.model.cables_tangent: the closed-form K and D of the regularized cable network are
those of forward-mode autodiff of `cables.cable_forces`."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.cables import cable_forces, cable_state, rest_lengths
from sccm_jax.model.cables_tangent import cable_force_jacobians


def test_closed_form_jacobians_are_those_of_autodiff(paper_arm, rng):
    """At bent, moving states of the paper arm with friction (mu = 0.309) and linkage damping,
    sliding speeds around v_s (kappa between its saturated and linear ranges) and motors that
    leave some driving cables slack or near it: K and D equal `jax.jacfwd` of the force to
    1e-12 of their largest entry; each of the terms (motor tension, wrap angle, sliding
    speed) is present."""
    arm = paper_arm.replace(linkage_damping=jnp.asarray(0.3))
    rest = rest_lengths(arm)
    jac = jax.jit(lambda t, v, m: cable_force_jacobians(arm, t, v, m, rest))

    def ref(t, v, m):
        k = -jax.jacfwd(cable_forces, argnums=1)(arm, t, v, m, None, rest)
        d = -jax.jacfwd(cable_forces, argnums=2)(arm, t, v, m, None, rest)
        return k, d

    ref = jax.jit(ref)
    n2, w = 2 * arm.n_joints, arm.n_cables
    scale_v = float(arm.sliding_velocity_scale)
    slack = []
    for _ in range(3):
        theta = jnp.asarray(rng.uniform(-0.15, 0.15, n2))
        # crossing rates of ~1e-2 m/rad x theta_dot: sliding speeds of a few v_s
        theta_dot = jnp.asarray(rng.uniform(-1.0, 1.0, n2) * 300 * scale_v)
        motor = jnp.asarray(rng.uniform(-3e-3, 3e-3, w))
        (k, d), (k_ref, d_ref) = jac(theta, theta_dot, motor), ref(theta, theta_dot, motor)
        for got, want in ((k, k_ref), (d, d_ref)):
            scale = float(np.abs(want).max())
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)
        state = cable_state(arm, theta, theta_dot, motor)
        kappa = np.abs(np.asarray(state.sliding))[np.asarray(state.wrap_angle) > 0]
        assert ((kappa > 0.05) & (kappa < 0.95)).any()  # the slope of tanh matters
        slack.append(np.asarray(state.driving_slack))
    assert np.asarray(slack).any() and not np.asarray(slack).all()
