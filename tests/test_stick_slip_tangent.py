"""Closed-form force Jacobians of the sticking law (model.stick_slip_tangent) and the rollout
that uses them (the generalized-alpha iteration matrix)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict

import sccm_jax as sj
from sccm_jax.model import friction
from sccm_jax.model import stick_slip as ss
from sccm_jax.model.stick_slip_tangent import stick_slip_jacobians
from sccm_jax.sim import integrators
from sccm_jax.sim import rollout as dy
from sccm_jax.sim.planning import Waypoint, plan_trajectory

jacobians = jax.jit(stick_slip_jacobians, static_argnames="law")
forces = jax.jit(ss.stick_slip_forces)
update = jax.jit(ss.update, static_argnames="law")
relaxed = jax.jit(ss.relaxed_state)
bounds = jax.jit(lambda arm, th: arm.hole_mu * friction.hole_wrap_angles(arm, th))


@jax.jit
def forward_mode(arm, theta, theta_dot, motor, state, sigma):
    """(K, D) by `jax.jacfwd` of the force (the former iteration matrix)."""

    def tau(th, td):
        return ss.stick_slip_forces(arm, th, td, motor, state, sigma)[0]

    return -jax.jacfwd(tau, 0)(theta, theta_dot), -jax.jacfwd(tau, 1)(theta, theta_dot)


@pytest.fixture(scope="module")
def arm():
    return sj.arm_from_dict(small_dict(), source="small")  # one Arm: one compile per function


@functools.partial(jax.jit, static_argnames="law")
def directional(arm, theta, theta_dot, motor, state, d, law="dahl", breakaway=1.0):
    """(K d, D d) by one forward-mode pass of the force along d (angles, then rates)."""

    def tau(th, td):
        return ss.stick_slip_forces(arm, th, td, motor, state, 0.0, None, law, breakaway)[0]

    return -jax.jvp(lambda th: tau(th, theta_dot), (theta,), (d,))[1], -jax.jvp(
        lambda td: tau(theta, td), (theta_dot,), (d,)
    )[1]


@pytest.mark.parametrize(
    "law, breakaway, at_slide",
    [("dahl", 1.0, False), ("elastoplastic", 1.0, True), ("elastoplastic", 0.5, False)],
)
def test_closed_form_jacobians_along_a_direction(arm, rng, law, breakaway, at_slide):
    """K d and D d of `stick_slip_jacobians` against one forward-mode pass of the force, holes
    sticking and sliding (1 nrad after a 1 mrad slide; the full matrices in the slow test), for
    both hole laws (elasto-plastic: sticking holes lambda, sliding ones the capstan coupling).
    The 1 nrad is taken from the start of the slide, or (`at_slide`) from its end: the pure
    clip puts every hole on its opposite bound after reversing the 1 mrad."""
    n2 = 2 * arm.n_joints
    theta0 = jnp.asarray(rng.normal(0.0, 0.05, n2))
    motor = jnp.asarray(rng.normal(0.0, 2e-5, arm.n_cables))
    kw = dict(law=law, breakaway=breakaway)
    slid = theta0 + 1e-3 * jnp.asarray(rng.normal(size=n2))
    state = update(arm, slid, motor, relaxed(arm, theta0, motor), **kw)
    theta = (slid if at_slide else theta0) + 1e-9 * jnp.asarray(rng.normal(size=n2))
    theta_dot = jnp.asarray(rng.normal(0.0, 0.1, n2))
    bound = np.asarray(bounds(arm, theta))
    on = np.isclose(
        np.abs(np.asarray(update(arm, theta, motor, state, **kw).q)), bound, rtol=1e-12, atol=0
    )
    holes = np.asarray(friction.hole_mask(arm)) & (bound > 0)
    assert 0.2 < on[holes].mean() < 0.99  # both kinds of hole
    k, d = jacobians(arm, theta, theta_dot, motor, state, 0.0, None, **kw)
    for _ in range(2):
        u = jnp.asarray(rng.normal(size=n2))
        ku, du = directional(arm, theta, theta_dot, motor, state, u, **kw)
        np.testing.assert_allclose(k @ u, ku, rtol=0, atol=1e-11 * float(jnp.abs(ku).max()))
        np.testing.assert_allclose(d @ u, du, rtol=0, atol=1e-13)


@pytest.mark.slow  # jacfwd compiles (~20 s on the loaded CPU)
def test_closed_form_jacobians_equal_forward_mode(arm, rng):
    """K and D of `stick_slip_jacobians` against `jax.jacfwd` of the force to rounding:
    every hole sticking (0.1 nrad from the frictionless state), mixed (1 nrad on from a 1 mrad
    slide: the elasto-plastic holes of the slide on their bound go on sliding or stick),
    sliding (1 mrad back), and with a presliding length sigma = 1e-5 m."""
    n2 = 2 * arm.n_joints
    mask = np.asarray(friction.hole_mask(arm))
    theta0 = jnp.asarray(rng.normal(0.0, 0.05, n2))
    motor = jnp.asarray(rng.normal(0.0, 2e-5, arm.n_cables))
    start = relaxed(arm, theta0, motor)
    theta1 = theta0 + 1e-3 * jnp.asarray(rng.normal(size=n2))
    slid = update(arm, theta1, motor, start)
    cases = [  # (state, its angles, move, sigma, share of the holes on their bound: range)
        (start, theta0, 1e-10, 0.0, (0.0, 0.0)),
        (slid, theta1, 1e-9, 0.0, (0.2, 0.99)),  # from the slid pose: some go on sliding
        (slid, theta0, 1e-3, 0.0, (0.9, 1.0)),
        (slid, theta0, 1e-6, 1e-5, (0.0, 0.5)),
    ]
    for state, at, move, sigma, (low, high) in cases:
        theta = at + move * jnp.asarray(rng.normal(size=n2))
        theta_dot = jnp.asarray(rng.normal(0.0, 0.1, n2))
        new = update(arm, theta, motor, state, sigma)
        bound = np.asarray(bounds(arm, theta))
        on = np.isclose(np.abs(np.asarray(new.q)), bound, rtol=1e-12, atol=0)
        share = on[mask & (bound > 0)].mean()
        assert low <= share <= high, (move, sigma, share)
        k_ad, d_ad = forward_mode(arm, theta, theta_dot, motor, state, sigma)
        k, d = jacobians(arm, theta, theta_dot, motor, state, sigma)
        scale = float(jnp.abs(k_ad).max())
        np.testing.assert_allclose(k, k_ad, rtol=0, atol=1e-11 * scale, err_msg=str(move))
        np.testing.assert_allclose(d, d_ad, rtol=0, atol=1e-13)


@pytest.mark.slow  # jacfwd compiles
def test_straight_arm_jacobians_equal_forward_mode(arm):
    """theta = 0: every wrap angle is 0 (no friction bound), the kink of the wrap angle."""
    zero = jnp.zeros(2 * arm.n_joints)
    motor = jnp.full(arm.n_cables, -1e-5)
    state = relaxed(arm, zero, motor)
    k_ad, _ = forward_mode(arm, zero, zero, motor, state, 0.0)
    k, _ = jacobians(arm, zero, zero, motor, state, 0.0)
    np.testing.assert_allclose(k, k_ad, rtol=0, atol=1e-11 * float(jnp.abs(k_ad).max()))


def test_shared_geometry_force_is_the_cable_network_force(arm, rng):
    """`stick_slip_forces` (geometry computed once) equals `cables.cable_forces` with the
    sliding kappa = q / (mu eta) of the updated state."""
    n2 = 2 * arm.n_joints
    theta = jnp.asarray(rng.normal(0.0, 0.05, n2))
    theta_dot = jnp.asarray(rng.normal(0.0, 0.1, n2))
    motor = jnp.asarray(rng.normal(0.0, 2e-5, arm.n_cables))
    state = relaxed(arm, theta - 1e-6, motor)
    tau, new = forces(arm, theta, theta_dot, motor, state)
    kappa = jax.jit(ss.kappa_of)(arm, theta, new.q)
    expect = jax.jit(sj.cable_forces)(arm, theta, theta_dot, motor, kappa)
    np.testing.assert_allclose(tau, expect, rtol=1e-13, atol=1e-13 * float(jnp.abs(expect).max()))


def _rollout(arm, plan, settings, n, autodiff):
    def f(arm, motor, theta0):
        model = integrators.cable_force_model(arm, plan.time, motor, "stick_slip")
        if autodiff:
            model = model._replace(jacobians=None)
        carry = integrators.initial_carry(arm, model, theta0, None, settings)
        return integrators.advance(arm, model, carry, n, settings)

    carry, (theta, _, _) = jax.jit(f)(arm, plan.motor, plan.joint_angles[0])
    return int(carry.failure), np.asarray(theta)


def _assert_closed_form_rollout_matches(arm, plan, n_samples):
    """The closed-form-matrix rollout against the forward-mode one, within the band that the
    forward-mode rollout itself moves when the Newton tolerance is tightened (and < 1e-9 rad)."""
    s = dy.Settings("generalized_alpha", 2e-3, 5, 25, friction_law="stick_slip")
    tight = dy.Settings(
        "generalized_alpha",
        2e-3,
        5,
        25,
        friction_law="stick_slip",
        newton_tol=1e-11,
        newton_max_iter=60,
    )
    fail_new, new = _rollout(arm, plan, s, n_samples, autodiff=False)
    fail_old, old = _rollout(arm, plan, s, n_samples, autodiff=True)
    fail_ref, ref = _rollout(arm, plan, tight, n_samples, autodiff=True)
    assert fail_new == fail_old == fail_ref == 0
    diff, band = np.abs(new - old).max(), np.abs(old - ref).max()
    assert diff <= max(band, 1e-12) and diff < 1e-9, (diff, band)


@pytest.mark.slow  # four generalized-alpha compiles (minutes on the loaded 2 cores)
def test_rollout_with_closed_form_matrix_equals_the_forward_mode_one():
    """2 x 2 arm, 12 deg bend in 0.5 s then the motors stop (stick/slip switches, holding),
    1 s: the closed-form iteration matrix gives the rollout of the jacfwd one to the Newton
    tolerance: their difference is no larger than the jacfwd rollout moves when the
    tolerance is tightened 100 times (and below 1e-9 rad)."""
    arm = sj.arm_from_dict(small_dict(2, 2), source="small")
    bent = np.deg2rad([[12.0, 0.0], [0.0, 0.0]])
    wps = [Waypoint(0.0, np.zeros((2, 2))), Waypoint(0.5, bent, leg="joint")]
    plan = plan_trajectory(arm, wps)
    _assert_closed_form_rollout_matches(arm, plan, 100)


@pytest.mark.slow  # three paper-arm generalized-alpha compiles (minutes)
def test_paper_arm_rollout_with_closed_form_matrix_equals_the_forward_mode_one():
    """Paper arm, paper trajectory, first 0.2 s (100 steps): as the 2 x 2 test."""
    from sccm_jax.config.scenario import load_scenario

    arm = sj.load_arm("configs/paper.toml")
    scenario = load_scenario("configs/scenarios/paper_trajectory.toml")
    arm = scenario.arm_for(arm)
    plan = dy.plan_scenario(arm, scenario)
    _assert_closed_form_rollout_matches(arm, plan, 20)
