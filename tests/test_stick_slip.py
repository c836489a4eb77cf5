"""Sticking capstan friction (Eq. 30, model.stick_slip): bounds, sticking, sliding, tangent."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict

import sccm_jax as sj
from sccm_jax.model import friction
from sccm_jax.model import stick_slip as ss

forces = jax.jit(ss.stick_slip_forces)
update = jax.jit(ss.update)


@pytest.fixture(scope="module")
def one_joint_arm():
    return sj.arm_from_dict(small_dict(segments=1, joints=1), source="one-joint")


def bent_state(arm, rng, scale=0.1):
    theta = jnp.asarray(rng.normal(0.0, scale, 2 * arm.n_joints))
    motor = jnp.asarray(rng.normal(0.0, 2e-5, arm.n_cables))
    return theta, motor, ss.relaxed_state(arm, theta, motor)


def test_frictionless_law_is_the_one_spring_cable(small_arm, rng):
    arm = small_arm.replace(hole_mu=jnp.zeros(()))
    theta, motor, state = bent_state(arm, rng)
    theta_dot = jnp.asarray(rng.normal(0.0, 0.1, theta.shape))
    moved = theta + 1e-3
    tau, new = forces(arm, moved, theta_dot, motor, state)
    np.testing.assert_allclose(tau, sj.cable_forces(arm, moved, theta_dot, motor), atol=1e-12)
    assert float(jnp.max(jnp.abs(new.q))) == 0.0


def test_small_motion_sticks_large_motion_slides_at_the_capstan_bound(one_joint_arm):
    """One joint: bending towards cable 0 pulls it in. A 1 nrad move stays inside the bounds
    (the cable sticks: the tension ratio moves off 1 but not to the bound); 10 mrad reaches the
    bound: motor/anchor = e^(+mu eta) exactly, and the cable on the other side (paid out) sits
    at e^(-mu eta)."""
    arm = one_joint_arm
    theta0 = jnp.array([0.3, 0.0])
    motor = sj.cable_lengths(arm, theta0) - sj.cable_lengths(arm, 0 * theta0)
    state = ss.relaxed_state(arm, theta0, motor)
    eta = np.asarray(friction.hole_wrap_angles(arm, theta0))[:, 0, 0]
    mu = float(arm.hole_mu)
    small = update(arm, theta0 + jnp.array([1e-9, 0.0]), motor, state)
    use = np.abs(np.asarray(small.q[:, 0, 0])) / (mu * eta)
    assert np.all(use < 0.5) and np.any(use > 1e-4)  # sticking, elastically loaded
    big_theta = theta0 + jnp.array([1e-2, 0.0])
    big = update(arm, big_theta, motor, state)
    cab = jax.jit(ss.stick_slip_state)(arm, big_theta, None, motor, big)
    ratio = np.asarray(cab.motor_tension / cab.anchor_tension)
    eta_big = np.asarray(friction.hole_wrap_angles(arm, big_theta))[:, 0, 0]
    pulled = np.asarray(sj.cable_lengths(arm, big_theta) < sj.cable_lengths(arm, theta0))
    assert pulled.any() and (~pulled).any()
    np.testing.assert_allclose(ratio[pulled], np.exp(mu * eta_big[pulled]), rtol=1e-12)
    np.testing.assert_allclose(ratio[~pulled], np.exp(-mu * eta_big[~pulled]), rtol=1e-12)


def test_return_mapping_is_rate_independent(small_arm, rng):
    """Sliding on a monotone path: most holes reach their bound, and one update to the end
    equals 50 small ones to 1e-3 of the largest bound (measured 4e-6: the presliding
    stiffness is taken from the tensions at the start of each update); reversing by less than
    the presliding range brings the holes off their bounds."""
    arm = small_arm
    theta, motor, state = bent_state(arm, rng)
    direction = jnp.asarray(rng.normal(size=theta.shape))
    end = theta + 5e-3 * direction
    one = update(arm, end, motor, state)
    many = state
    for k in range(1, 51):
        many = update(arm, theta + 5e-3 * direction * k / 50, motor, many)
    bound = np.asarray(arm.hole_mu * friction.hole_wrap_angles(arm, end))
    holes = np.asarray(friction.hole_mask(arm)) & (bound > 1e-3)
    at_bound = np.abs(np.abs(np.asarray(one.q)) - bound) < 1e-12
    assert at_bound[holes].mean() > 0.8
    np.testing.assert_allclose(many.q, one.q, atol=1e-3 * bound.max())
    back = update(arm, end - 1e-10 * direction, motor, one)
    inside = np.abs(np.asarray(back.q)) < bound - 1e-9
    assert inside[holes].mean() > 0.5


@pytest.mark.parametrize("move", [1e-9, 1e-2])
def test_consistent_tangent_matches_finite_differences(small_arm, rng, move):
    """d tau / d theta through the return mapping, sticking (1 nrad) and sliding (10 mrad)."""
    arm = small_arm
    theta, motor, state = bent_state(arm, rng)
    at = theta + move * jnp.asarray(rng.normal(size=theta.shape))
    v = jnp.zeros_like(theta)

    def tau(th):
        return ss.stick_slip_forces(arm, th, v, motor, state)[0]

    jac = jax.jit(jax.jacfwd(tau))(at)
    d = jnp.asarray(rng.normal(size=theta.shape))
    eps = 1e-10 if move < 1e-6 else 1e-8  # stay on one side of the kinks
    fd = (jax.jit(tau)(at + eps * d) - jax.jit(tau)(at - eps * d)) / (2 * eps)
    np.testing.assert_allclose(jac @ d, fd, rtol=1e-4, atol=1e-6 * float(jnp.abs(fd).max()))
