"""Capstan friction at the holes (Eq. 30): wrap angles, sliding, tension ratios, gradients."""

import copy

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict

import sccm_jax as sj
from sccm_jax.errors import InputError
from sccm_jax.model import friction
from sccm_jax.model.kinematics import crossing_gradients, crossing_lengths

cable_state = jax.jit(sj.cable_state)  # eager dispatch of the many small ops is slow
cable_forces = jax.jit(sj.cable_forces)


@pytest.fixture(scope="module")
def one_joint_arm():
    """One segment of one joint: every cable passes exactly one hole before its anchor."""
    return sj.arm_from_dict(small_dict(segments=1, joints=1), source="one-joint")


def _with_mu(arm, mu):
    return arm.replace(hole_mu=jnp.asarray(mu))


def test_one_hole_ratio_is_exp_mu_eta(one_joint_arm):
    arm = one_joint_arm
    phi = 0.3  # t1 of the only joint; cable 0 has its hole on local +x (b = 0)
    theta = jnp.array([phi, 0.0])
    r, d = float(arm.hole_radius[0, 0]), float(arm.disc_offset[0])
    # closed form: distal hole Ry(phi) [r, 0, d], proximal hole [r, 0, -d]; motor run along +z
    piece = np.array(
        [r * np.cos(phi) + d * np.sin(phi) - r, 0.0, -r * np.sin(phi) + d * np.cos(phi) + d]
    )
    eta = np.arctan2(abs(piece[0]), piece[2])
    wrap = friction.hole_wrap_angles(arm, theta)
    np.testing.assert_allclose(wrap[0, 0, 0], eta, rtol=1e-13)
    assert float(wrap[0, 0, 1]) == 0.0  # the anchor: no piece beyond it
    motor = sj.cable_lengths(arm, theta) - sj.cable_lengths(arm, 0 * theta)  # keeps pretension
    for mu in (0.309, 0.0):
        armm = _with_mu(arm, mu)
        pull = cable_state(armm, theta, None, motor, sliding=1.0)
        back = cable_state(armm, theta, None, motor, sliding=-1.0)
        ratio_pull = pull.motor_tension[0] / pull.anchor_tension[0]
        ratio_back = back.motor_tension[0] / back.anchor_tension[0]
        np.testing.assert_allclose(ratio_pull, np.exp(mu * eta), rtol=1e-13)
        np.testing.assert_allclose(ratio_back, np.exp(-mu * eta), rtol=1e-13)
        if mu == 0.0:
            np.testing.assert_allclose(pull.anchor_tension, pull.motor_tension, rtol=1e-15)


def _hole_world_positions(arm, theta):
    """(W, N, 2, 3) proximal and distal holes in the world frame, from the link frames."""
    pos, rot = sj.link_frames(arm, theta)
    pos, rot = np.asarray(pos), np.asarray(rot)
    prev = np.concatenate([np.eye(3)[None], rot[:-1]], axis=0)
    r, b, d = np.asarray(arm.hole_radius), np.asarray(arm.hole_angle), np.asarray(arm.disc_offset)
    local = np.stack([r * np.cos(b), r * np.sin(b), np.zeros_like(r)], axis=-1)
    prox = pos[None, :-1] + np.einsum("nij,wnj->wni", prev, local - [0, 0, 1] * d[None, :, None])
    dist = pos[None, :-1] + np.einsum("nij,wnj->wni", rot, local + [0, 0, 1] * d[None, :, None])
    return np.stack([prox, dist], axis=2)


def _angle(u, v):
    c = np.dot(u, v) / np.linalg.norm(u) / np.linalg.norm(v)
    return np.arccos(np.clip(c, -1.0, 1.0))


def test_wrap_angles_match_world_geometry(rng):
    # four segments of two joints: includes the 21 -> 16 mm hole-radius change after segment 2
    arm = sj.arm_from_dict(small_dict(segments=4, joints=2), source="four-segment")
    assert np.ptp(np.asarray(arm.hole_radius)) > 0
    theta = jnp.asarray(rng.normal(0.0, 0.15, 2 * arm.n_joints))
    holes = _hole_world_positions(arm, theta)
    wrap = np.asarray(friction.hole_wrap_angles(arm, theta))
    for y in range(arm.n_cables):
        last = int(arm.cable_last_joint[y])
        path = [holes[y, 0, 0] - np.array([0.0, 0.0, 1.0])]  # motor run along +z into the base
        for j in range(last + 1):
            path += [holes[y, j, 0], holes[y, j, 1]]
        path = np.array(path)
        turns = [
            _angle(path[i] - path[i - 1], path[i + 1] - path[i]) for i in range(1, len(path) - 1)
        ]
        np.testing.assert_allclose(wrap[y, : last + 1].reshape(-1)[:-1], turns, atol=1e-12)
        assert np.all(wrap[y, last + 1 :] == 0) and wrap[y, last, 1] == 0


def test_sliding_velocity_is_rate_of_shortening_beyond_hole(small_arm, rng):
    arm = small_arm
    theta = jnp.asarray(rng.normal(0.0, 0.1, 2 * arm.n_joints))
    theta_dot = jnp.asarray(rng.normal(0.0, 1.0, 2 * arm.n_joints))
    v = friction.hole_sliding_velocity(arm, crossing_gradients(arm, theta), theta_dot)
    h = 1e-6
    lp = np.asarray(crossing_lengths(arm, theta + h * theta_dot))
    lm = np.asarray(crossing_lengths(arm, theta - h * theta_dot))
    rate = (lp - lm) / (2 * h)
    for y in range(arm.n_cables):
        last = int(arm.cable_last_joint[y])
        for j in range(last + 1):
            np.testing.assert_allclose(v[y, j, 0], -rate[y, j:].sum(), rtol=1e-7, atol=1e-12)
            expected_dist = -rate[y, j + 1 :].sum() if j < last else 0.0
            np.testing.assert_allclose(v[y, j, 1], expected_dist, rtol=1e-7, atol=1e-12)


def test_pulling_the_motor_in_makes_motor_end_tighter(small_arm):
    """Bending towards cable 0 shortens it everywhere: it slides towards its motor, so the
    tension falls from the motor to the anchor (kappa > 0), and the opposite cables rise."""
    arm = small_arm
    seg = np.array([[0.0, 0.0]] * arm.n_segments)
    seg[0] = [0.0, 0.3]
    theta = sj.joint_angles(arm, jnp.asarray(seg))
    l_rate = np.asarray(sj.cable_jacobian(arm, theta) @ theta)  # bending further along theta
    motor = sj.cable_lengths(arm, theta) - sj.cable_lengths(arm, 0 * theta)
    state = cable_state(arm, theta, theta, motor)
    shortening = l_rate < -1e-6
    lengthening = l_rate > 1e-6
    assert shortening.any() and lengthening.any()
    ratio = np.asarray(state.anchor_tension / state.motor_tension)
    assert np.all(ratio[shortening] < 1) and np.all(ratio[lengthening] > 1)


def test_friction_gradients_match_finite_differences(small_arm, rng):
    arm = small_arm
    n2 = 2 * arm.n_joints
    theta = jnp.asarray(rng.normal(0.0, 0.1, n2))
    theta_dot = jnp.asarray(rng.normal(0.0, 2e-3, n2))
    motor = jnp.asarray(rng.normal(0.0, 2e-5, arm.n_cables))
    kappa = np.abs(np.asarray(cable_state(arm, theta, theta_dot, motor).sliding))
    assert np.any((kappa > 0.2) & (kappa < 0.8))  # tanh(v / v_s) is exercised, not saturated
    weights = jnp.asarray(rng.normal(size=n2))

    def work(th, thd, mu):
        return weights @ cable_forces(arm.replace(hole_mu=mu), th, thd, motor)

    grads = jax.jit(jax.grad(work, argnums=(0, 1, 2)))(theta, theta_dot, arm.hole_mu)
    assert all(np.all(np.isfinite(np.asarray(g))) for g in grads)
    for i, (x, g) in enumerate(zip((theta, theta_dot, arm.hole_mu), grads, strict=True)):
        direction = jnp.asarray(rng.normal(size=np.shape(x)))
        scale = 1e-6 if i == 0 else (1e-9 if i == 1 else 1e-6)
        args = [theta, theta_dot, arm.hole_mu]
        args_p, args_m = copy.copy(args), copy.copy(args)
        args_p[i], args_m[i] = x + scale * direction, x - scale * direction
        fd = (work(*args_p) - work(*args_m)) / (2 * scale)
        np.testing.assert_allclose(jnp.sum(g * direction), fd, rtol=2e-6)


def test_sliding_argument_shapes(small_arm):
    arm = small_arm
    theta, motor = jnp.full(2 * arm.n_joints, 0.05), jnp.zeros(arm.n_cables)
    per_cable = jnp.where(jnp.arange(arm.n_cables) % 2 == 0, 1.0, -1.0)
    full = jnp.broadcast_to(per_cable[:, None, None], (arm.n_cables, arm.n_joints, 2))
    a = cable_forces(arm, theta, None, motor, sliding=per_cable)
    b = cable_forces(arm, theta, None, motor, sliding=full)
    np.testing.assert_array_equal(a, b)
    with pytest.raises(InputError, match="sliding"):
        cable_forces(arm, theta, None, motor, sliding=jnp.ones(arm.n_cables + 1))
