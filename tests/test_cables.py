"""Cable network (Eq. 29-32): tensions, generalized forces, energy, virtual work, slack."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sccm_jax as sj
from sccm_jax.errors import InputError
from sccm_jax.model.arm import driving_cable_stiffness, linkage_stiffness
from sccm_jax.model.cables import rest_lengths
from sccm_jax.model.kinematics import crossing_lengths

cable_state = jax.jit(sj.cable_state)  # eager dispatch of the many small ops is slow
cable_forces = jax.jit(sj.cable_forces)


def _random_state(arm, rng, spread=0.05, motor_spread=2e-4):
    n2 = 2 * arm.n_joints
    theta = jnp.asarray(rng.normal(0.0, spread, n2))
    theta_dot = jnp.asarray(rng.normal(0.0, 0.5, n2))
    motor = jnp.asarray(rng.normal(0.0, motor_spread, arm.n_cables))
    return theta, theta_dot, motor


def test_pretension_at_rest(paper_arm):
    arm = paper_arm
    zero = jnp.zeros(2 * arm.n_joints)
    state = cable_state(arm, zero, None, jnp.zeros(arm.n_cables))
    crossed = arm.crossing_mask
    # l0 = l(0) - F0 / k rounds at ~1e-17 m on a 0.36 m cable: 1e-12 N at k ~ 1e5 N/m
    np.testing.assert_allclose(np.asarray(state.driving_tension)[crossed], 30.0, rtol=1e-13)
    assert np.all(np.asarray(state.driving_tension)[~crossed] == 0)
    np.testing.assert_allclose(state.linkage_tension, 40.0, rtol=1e-14)
    assert not state.driving_slack.any() and not state.linkage_slack.any()
    # three cables at 120 deg per segment at equal tension: no net torque anywhere
    tau = cable_forces(arm, zero, None, jnp.zeros(arm.n_cables))
    np.testing.assert_allclose(tau, 0.0, atol=1e-13)


def test_planner_take_up_keeps_pretension(paper_arm):
    arm = paper_arm
    seg = np.deg2rad([[-6.5, -7.8], [-13.5, -2.0], [15.0, 9.6], [15.0, 8.0], [-12.2, 0.7]])
    theta = sj.joint_angles(arm, jnp.asarray(seg))
    motor = sj.cable_lengths(arm, theta) - sj.cable_lengths(arm, jnp.zeros_like(theta))
    state = cable_state(arm, theta, None, motor)
    np.testing.assert_allclose(state.motor_tension, arm.cable_pretension, rtol=1e-12)
    k = driving_cable_stiffness(arm)
    np.testing.assert_allclose(k * state.elongation, arm.cable_pretension, rtol=1e-12)
    np.testing.assert_allclose(rest_lengths(arm), sj.cable_lengths(arm, 0 * theta) - 30.0 / k)


def test_frictionless_forces_are_minus_energy_gradient(paper_arm, rng):
    arm = paper_arm
    energy_grad = jax.jit(jax.grad(sj.cable_energy, argnums=1))

    frictionless = arm.replace(hole_mu=jnp.asarray(0.0))
    slack_seen = False
    for _ in range(4):
        theta, theta_dot, motor = _random_state(arm, rng, spread=0.02, motor_spread=3e-4)
        expected = -energy_grad(arm, theta, motor)
        scale = float(jnp.max(jnp.abs(expected)))
        # at rest kappa = 0: no friction even with mu > 0; moving with mu = 0 and no damping
        np.testing.assert_allclose(
            cable_forces(arm, theta, None, motor), expected, atol=1e-12 * scale
        )
        still = frictionless.replace(linkage_damping=jnp.asarray(0.0))
        np.testing.assert_allclose(
            cable_forces(still, theta, theta_dot, motor), expected, atol=1e-12 * scale
        )
        state = cable_state(arm, theta, None, motor)
        slack_seen |= bool(state.driving_slack.any()) and bool(state.linkage_slack.any())
    assert slack_seen  # the check covered slack and taut cables of both kinds


def test_virtual_work_with_friction_and_damping(paper_arm, rng):
    """theta_dot . tau = -sum T l_dot over every cable piece, l_dot by finite differences."""
    arm = paper_arm
    theta, theta_dot, motor = _random_state(arm, rng, spread=0.003)
    theta_dot = theta_dot * 1e-3  # sliding speeds around v_s: kappa in its smooth range
    state = cable_state(arm, theta, theta_dot, motor)
    tau = cable_forces(arm, theta, theta_dot, motor)
    h = 1e-2  # steps h * theta_dot ~ 5e-6 rad: truncation and rounding both below 1e-10
    l_dot = (
        crossing_lengths(arm, theta + h * theta_dot) - crossing_lengths(arm, theta - h * theta_dot)
    ) / (2 * h)
    power_driving = -jnp.sum(state.driving_tension * l_dot)
    pairs = arm.linkage_pairs
    td = np.asarray(theta_dot).reshape(-1, 2)
    radius = np.asarray(arm.linkage_radius)[pairs[:, 0]]
    stretch_rate = radius * (td[pairs[:, 0]] - td[pairs[:, 1]])
    t_link = np.asarray(state.linkage_tension)
    power_linkage = -np.sum(t_link[..., 0] * stretch_rate - t_link[..., 1] * stretch_rate)
    np.testing.assert_allclose(theta_dot @ tau, power_driving + power_linkage, rtol=1e-8)
    assert np.any(np.abs(np.asarray(state.sliding)) > 0.1)  # friction was active


def test_friction_only_dissipates(paper_arm, rng):
    """Capstan friction never adds power: theta_dot . tau <= -sum_y F_motor l_dot_y."""
    arm = paper_arm.replace(linkage_damping=jnp.asarray(0.0))
    none = jnp.zeros((arm.n_cables, arm.n_joints, 2))
    for _ in range(3):
        theta, theta_dot, motor = _random_state(arm, rng, spread=0.01)
        theta_dot = theta_dot * 1e-3
        with_friction = theta_dot @ cable_forces(arm, theta, theta_dot, motor)
        without = theta_dot @ cable_forces(arm, theta, theta_dot, motor, sliding=none)
        assert with_friction < without


def test_linkage_pair_torque_is_eq29_while_taut(small_arm):
    arm = small_arm
    n2 = 2 * arm.n_joints
    theta = jnp.zeros(n2).at[0].set(1e-3).at[3].set(-7e-4)  # t1_0 and t2_1
    theta_dot = jnp.zeros(n2).at[0].set(0.2).at[3].set(-0.1)
    # remove the driving cables' contribution: no tension in them
    no_drive = arm.replace(cable_pretension=jnp.zeros(arm.n_cables))
    motor = jnp.full(arm.n_cables, 0.05)  # paid out 5 cm: slack
    state = cable_state(no_drive, theta, theta_dot, motor)
    assert state.driving_slack.all() and not state.linkage_slack.any()
    tau = np.asarray(cable_forces(no_drive, theta, theta_dot, motor)).reshape(-1, 2)
    k_c, c_c = np.asarray(linkage_stiffness(arm)), float(arm.linkage_damping)
    t, td = np.asarray(theta).reshape(-1, 2), np.asarray(theta_dot).reshape(-1, 2)
    for j0, j1 in arm.linkage_pairs:
        pair = k_c[j0] * (t[j0] - t[j1]) + c_c * (td[j0] - td[j1])
        np.testing.assert_allclose(tau[j0], -pair, rtol=1e-12, atol=1e-30)
        np.testing.assert_allclose(tau[j1], pair, rtol=1e-12, atol=1e-30)


def test_linkage_cable_goes_slack_at_pretension_over_stiffness(small_arm):
    """A side goes slack at |t_j - t_(j+1)| = F_c l / (E A r): 5.0 mrad (t1), 3.1 mrad (t2)."""
    arm = small_arm
    r, ln = np.asarray(arm.linkage_radius)[0], np.asarray(arm.linkage_length)[0]
    ea = float(arm.linkage_modulus * arm.linkage_area)
    limit = float(arm.linkage_pretension) * ln / (ea * r)
    np.testing.assert_allclose(limit, [5.048e-3, 3.138e-3], rtol=1e-3)
    motor = jnp.zeros(arm.n_cables)
    for axis in (0, 1):
        for factor, slack in ((0.99, False), (1.01, True)):
            theta = jnp.zeros(2 * arm.n_joints).at[axis].set(factor * limit[axis])
            state = cable_state(arm, theta, None, motor)
            assert bool(state.linkage_slack[0, axis, 1]) is slack  # side - of the first pair
            assert not state.linkage_slack[0, axis, 0]
            assert not state.linkage_slack[0, 1 - axis].any()


def test_slack_driving_cable_gives_zero_force_and_finite_gradients(small_arm):
    arm = small_arm
    n2 = 2 * arm.n_joints
    theta = jnp.full(n2, 0.02)
    planned = sj.cable_lengths(arm, theta) - sj.cable_lengths(arm, 0 * theta)
    motor = planned.at[1].add(5e-3)  # cable 1 paid out 5 mm more than planned: far slack
    state = cable_state(arm, theta, theta, motor)
    assert state.driving_slack[1] and not state.driving_slack[0]
    assert float(jnp.max(state.driving_tension[1])) < 1e-100
    # removing cable 1 altogether (its tension is zero) leaves the force unchanged
    no_cable = arm.replace(cable_pretension=arm.cable_pretension.at[1].set(0.0))
    far = motor.at[1].add(1.0)
    np.testing.assert_allclose(
        cable_forces(arm, theta, theta, motor), cable_forces(no_cable, theta, theta, far)
    )
    jac = jax.jit(jax.jacfwd(sj.cable_forces, argnums=(1, 2, 3)))(arm, theta, theta, motor)
    assert all(np.all(np.isfinite(np.asarray(j))) for j in jac)
    assert np.all(np.asarray(jac[2])[:, 1] == 0)  # the slack cable's motor has no effect
    grad_sharp = jax.jit(
        jax.grad(
            lambda s: jnp.sum(cable_forces(arm.replace(slack_sharpness=s), theta, theta, motor))
        )
    )
    assert np.isfinite(float(grad_sharp(arm.slack_sharpness)))


def test_frictionless_forces_match_mujoco_tendon_springs(small_arm, rng):
    """MuJoCo C: spatial tendons through the exported holes with k_y and rest length l0 + l_m,
    linear linkage springs; equal to our forces while every cable is taut."""
    mujoco = pytest.importorskip("mujoco")
    from sccm_jax.model.mjcf import load_mujoco, pretensioned_rest_lengths, qpos_index

    arm = small_arm
    theta = jnp.asarray(rng.normal(0.0, 1e-3, 2 * arm.n_joints))
    motor = jnp.asarray(rng.normal(0.0, 2e-5, arm.n_cables))
    rest = pretensioned_rest_lengths(arm) + np.asarray(motor)
    model, data = load_mujoco(arm, tool=False, springs=True, tendon_rest=rest)
    # the MJCF text holds 12 digits of the rest length: use the value MuJoCo parsed
    motor = motor + (model.tendon_lengthspring[: arm.n_cables, 0] - rest)
    rest = model.tendon_lengthspring[: arm.n_cables, 0]
    idx = qpos_index(arm)
    data.qpos[idx] = np.asarray(theta)
    mujoco.mj_forward(model, data)
    state = cable_state(arm, theta, None, motor)
    assert not state.driving_slack.any() and not state.linkage_slack.any()
    np.testing.assert_allclose(data.ten_length[: arm.n_cables] - rest, state.elongation, atol=1e-15)
    ours = np.asarray(cable_forces(arm, theta, None, motor))
    # stiffnesses are written with 10 digits: 1e-10 of torques below 1 N m
    np.testing.assert_allclose(data.qfrc_passive[idx], ours, rtol=1e-9, atol=1e-10)


def test_jit_and_vmap_agree_with_single_calls(small_arm, rng):
    arm = small_arm
    states = [_random_state(arm, rng) for _ in range(3)]
    theta, theta_dot, motor = (jnp.stack(x) for x in zip(*states, strict=True))
    batched = jax.jit(jax.vmap(sj.cable_forces, in_axes=(None, 0, 0, 0)))(
        arm, theta, theta_dot, motor
    )
    for i, (th, thd, m) in enumerate(states):
        np.testing.assert_allclose(batched[i], cable_forces(arm, th, thd, m), rtol=1e-13)
    state = jax.jit(jax.vmap(sj.cable_state, in_axes=(None, 0, 0, 0)))(arm, theta, theta_dot, motor)
    assert state.driving_tension.shape == (3, arm.n_cables, arm.n_joints)
    assert state.linkage_tension.shape == (3, len(arm.linkage_pairs), 2, 2)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"theta": np.zeros(5)}, "theta"),
        ({"theta_dot": np.zeros(3)}, "theta_dot"),
        ({"motor": np.zeros(2)}, "motor"),
        ({"motor": np.full(6, np.nan)}, "motor"),
        ({"theta_dot": np.full(8, np.inf)}, "theta_dot"),
    ],
)
def test_bad_inputs_name_the_argument(small_arm, kwargs, field):
    arm = small_arm
    args = {"theta": np.zeros(2 * arm.n_joints), "theta_dot": None, "motor": np.zeros(6)}
    args.update(kwargs)
    with pytest.raises(InputError, match=field):  # eager call: values are checked too
        sj.cable_forces(arm, args["theta"], args["theta_dot"], args["motor"])


def test_linkage_torques_gathered_equal_the_scatter_add(paper_arm, rng):
    """`generalized_force` gathers each joint's pair torques (fixed indices, no scatter): +T
    on the first joint of a pair, -T on the second, as ``.at[].add`` does."""
    from sccm_jax.model.cables import generalized_force

    arm, pairs = paper_arm, paper_arm.linkage_pairs
    tension = jnp.asarray(rng.uniform(0.0, 50.0, (len(pairs), 2, 2)))
    radius = jnp.asarray(rng.uniform(1e-3, 2e-2, (len(pairs), 2)))
    zero = jnp.zeros((arm.n_cables, arm.n_joints))
    tau = generalized_force(arm, zero, zero[..., None], tension, radius).reshape(-1, 2)
    torque = -radius * (tension[..., 0] - tension[..., 1])
    expected = jnp.zeros((arm.n_joints, 2)).at[pairs[:, 0]].add(torque)
    expected = expected.at[pairs[:, 1]].add(-torque)
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-13)


def test_linkage_jacobians_are_those_of_autodiff(paper_arm, rng):
    """Closed-form K and D of the linkage cables (`cables.linkage_jacobians`) = `jax.jacfwd` of
    `cables.linkage_force`, at angles where some sides are slack, some taut and some inside the
    clamp's transition (spread 3 mrad against slack limits of 3-5 mrad)."""
    from sccm_jax.model.cables import linkage_force, linkage_jacobians

    arm = paper_arm.replace(linkage_damping=jnp.asarray(0.3))  # D nonzero and unlike K
    jac = jax.jit(lambda t, v: linkage_jacobians(arm, t, v))
    ref = jax.jit(
        lambda t, v: (
            -jax.jacfwd(linkage_force, argnums=1)(arm, t, v),
            -jax.jacfwd(linkage_force, argnums=2)(arm, t, v),
        )
    )
    slack = []
    for _ in range(4):
        theta, theta_dot, motor = _random_state(arm, rng, spread=3e-3)
        (k, d), (k_ref, d_ref) = jac(theta, theta_dot), ref(theta, theta_dot)
        for got, want in ((k, k_ref), (d, d_ref)):
            scale = np.abs(want).max()
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * scale)
        assert np.count_nonzero(np.asarray(k_ref)) > 4 * arm.n_joints  # the coupling is there
        slack.append(np.asarray(cable_state(arm, theta, theta_dot, motor).linkage_slack))
    slack = np.stack(slack)
    assert slack.any() and not slack.all()
