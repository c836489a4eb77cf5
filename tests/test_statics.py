"""Statics: equilibrium (damped Newton), the inverse tension distribution, the hysteresis cycle."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sccm_jax as sj
from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.model import statics
from sccm_jax.studies import hysteresis
from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG

_equilibrium = jax.jit(statics.equilibrium)


def equilibrium(arm, motor, wrench=None, theta0=None, max_iter=60):
    """Two compiled signatures per arm (with and without a wrench): the start is an array."""
    theta0 = jnp.zeros(2 * arm.n_joints) if theta0 is None else theta0
    return _equilibrium(arm, motor, wrench, theta0, max_iter=max_iter)


holding_tensions = jax.jit(statics.holding_tensions)


@pytest.fixture(scope="module")
def held_paper():
    """The paper arm held at the Eq. 33 configuration with 30 N common-mode tension."""
    arm = sj.load_arm("configs/paper.toml")
    theta = sj.joint_angles(arm, jnp.deg2rad(jnp.asarray(CONFIGURATION_EQ33_DEG)))
    return arm, theta, holding_tensions(arm, theta, 30.0)


def _end_twist(arm, theta, theta_ref):
    """End displacement [dP; rotation vector] of theta relative to theta_ref (small motion)."""
    p, r = sj.end_pose(arm, theta)
    p0, r0 = sj.end_pose(arm, theta_ref)
    dr = np.asarray(r @ r0.T)
    rot = 0.5 * np.array([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0], dr[1, 0] - dr[0, 1]])
    return np.concatenate([np.asarray(p - p0), rot])


def test_holding_tensions_hold_eq33_exactly(held_paper):
    arm, theta, held = held_paper
    assert held.bounds_met.all()
    np.testing.assert_allclose(held.common_mode, 30.0, rtol=1e-12)
    owner = np.asarray(arm.cable_segment)
    for s in range(arm.n_segments):
        np.testing.assert_allclose(np.mean(held.tension[owner == s]), 30.0, rtol=1e-12)
    assert np.ptp(np.asarray(held.tension)) > 1.0  # a bent arm needs unequal tensions
    # synchronous rotation: segment balance implies joint balance (equal joints, equal torques)
    assert float(jnp.max(jnp.abs(held.joint_residual))) < 1e-12
    state = sj.cable_state(arm, theta, None, held.motor)
    np.testing.assert_allclose(state.motor_tension, held.tension, rtol=1e-12)
    # forward statics from the straight arm lands on the held configuration
    eq = equilibrium(arm, held.motor)
    assert bool(eq.converged)
    np.testing.assert_allclose(eq.theta, theta, atol=1e-10)


def test_end_deflection_matches_cartesian_stiffness(held_paper):
    """delta x = K_e^-1 delta F (Eq. 26) for a small end wrench, to first order in the wrench."""
    from sccm_jax.model.stiffness import cartesian_stiffness, joint_stiffness

    arm, theta, held = held_paper
    k_e = np.asarray(jax.jit(cartesian_stiffness)(arm, theta, held.tension))
    assert np.all(np.isfinite(k_e))  # (NaN under jit if K_theta were not positive definite)
    # the autodiff stiffness of our statics is the paper's K_theta = sum F H + G^T K G + K_c
    k_theta = np.asarray(jax.jit(joint_stiffness)(arm, theta, held.tension))
    tangent = jax.jit(statics.tangent_stiffness)(arm, theta, held.motor)
    np.testing.assert_allclose(tangent, k_theta, atol=1e-12 * np.abs(k_theta).max())
    wrench = np.array([0.05, -0.03, 0.02, 1e-3, 2e-3, -1e-3])
    errors = []
    for scale in (1.0, 0.1):
        eq = equilibrium(arm, held.motor, jnp.asarray(scale * wrench), theta)
        assert bool(eq.converged)
        predicted = np.linalg.solve(k_e, scale * wrench)
        errors.append(np.abs(_end_twist(arm, eq.theta, theta) - predicted).max())
        errors[-1] /= np.abs(predicted).max()
    assert errors[1] < 1e-4  # relative, at the smaller wrench
    assert 5 < errors[0] / errors[1] < 20  # the difference is second order in the wrench


def test_equilibrium_balances_an_end_wrench(held_paper):
    arm, theta, held = held_paper
    wrench = jnp.array([0.5, 0.0, -0.2, 0.0, 0.02, 0.0])
    eq = equilibrium(arm, held.motor, wrench, theta)
    assert bool(eq.converged) and int(eq.iterations) > 1
    tau = sj.cable_forces(arm, eq.theta, None, held.motor)
    balance = tau + sj.end_jacobian(arm, eq.theta).T @ wrench
    assert float(jnp.max(jnp.abs(balance))) < 1e-9
    assert float(jnp.max(jnp.abs(eq.theta - theta))) > 1e-4  # it did deflect


def test_nonconvergence_is_reported(held_paper):
    arm, theta, held = held_paper
    wrench = jnp.array([20.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    eq = equilibrium(arm, held.motor, wrench, theta, max_iter=1)
    assert not bool(eq.converged)
    with pytest.raises(PhysicalFailure, match="no static equilibrium"):
        eq.raise_if_failed("test load")


def test_bad_inputs_name_the_argument(small_arm):
    arm = small_arm
    with pytest.raises(InputError, match="external_wrench"):
        statics.equilibrium(arm, jnp.zeros(arm.n_cables), jnp.zeros(5))
    with pytest.raises(InputError, match="motor"):
        statics.equilibrium(arm, jnp.full(arm.n_cables, jnp.nan))
    with pytest.raises(InputError, match="t_min"):
        statics.holding_tensions(arm, jnp.zeros(2 * arm.n_joints), 30.0, t_min=40.0, t_max=30.0)


def test_tension_bounds(small_arm):
    arm = small_arm
    seg = jnp.deg2rad(jnp.array([[20.0, -10.0], [-15.0, 5.0]]))
    theta = sj.joint_angles(arm, seg)
    free = holding_tensions(arm, theta, 30.0, sliding=0.0)  # sliding given: one compile
    spread = float(jnp.max(free.tension) - jnp.min(free.tension))
    assert free.bounds_met.all() and spread > 2.0
    # a low common mode is raised until the slackest cable reaches t_min
    low = holding_tensions(arm, theta, 2.0, t_min=10.0, sliding=0.0)
    assert low.bounds_met.all() and float(jnp.min(low.common_mode)) > 2.0
    np.testing.assert_allclose(jnp.min(low.tension), 10.0, rtol=1e-9)
    assert float(jnp.max(jnp.abs(low.segment_residual))) < 1e-12
    # a band narrower than the needed spread cannot be met, and says so
    narrow = holding_tensions(arm, theta, 30.0, t_min=29.0, t_max=29.0 + 0.5 * spread, sliding=0.0)
    assert not narrow.bounds_met.all()


def test_holding_with_friction_balances_segments(small_arm):
    arm = small_arm
    theta = sj.joint_angles(arm, jnp.deg2rad(jnp.array([[20.0, -10.0], [-15.0, 5.0]])))
    held = holding_tensions(arm, theta, 30.0, sliding=1.0)
    assert held.bounds_met.all()
    assert float(jnp.max(jnp.abs(held.segment_residual))) < 1e-12
    state = sj.cable_state(arm, theta, None, held.motor, sliding=1.0)
    np.testing.assert_allclose(state.motor_tension, held.tension, rtol=1e-12)
    assert np.all(np.asarray(state.anchor_tension) < np.asarray(state.motor_tension))
    # joints of a segment now see different tensions: a joint-level imbalance remains
    assert float(jnp.max(jnp.abs(held.joint_residual))) > 1e-4


def test_hysteresis_loop_with_and_without_friction(paper_arm):
    """One segment bent 30 deg and back: friction dissipates (loops), mu = 0 retraces itself."""
    arm = hysteresis.leading_segments(paper_arm, 1)
    steps = 6
    out = {}
    for mu in (0.0, 0.309):
        run = hysteresis.bend_cycle(arm.replace(hole_mu=jnp.asarray(mu)), 0, np.deg2rad(30), steps)
        assert run["converged"].all()
        out[mu] = hysteresis.cycle_summary(run, steps)
    assert out[0.309]["dissipated_work_mj"] > 10.0
    assert abs(out[0.0]["dissipated_work_mj"]) < 1e-9
    assert out[0.309]["bend_loop_area_mm_deg"] > 0.1
    assert abs(out[0.0]["bend_loop_area_mm_deg"]) < 1e-9
    assert out[0.309]["tension_loop_area_n2"] > 1.0 and out[0.0]["tension_loop_area_n2"] < 1e-9
    assert out[0.309]["tension_ratio_at_top"] > 1.1
    np.testing.assert_allclose(out[0.0]["tension_ratio_at_top"], 1.0, rtol=1e-14)


@pytest.mark.slow
def test_equilibrium_vmaps_over_motor_commands(small_arm):
    arm = small_arm
    motors = jnp.stack([jnp.zeros(arm.n_cables), jnp.zeros(arm.n_cables).at[0].set(-2e-4)])
    batched = jax.jit(jax.vmap(lambda m: statics.equilibrium(arm, m)))(motors)
    assert batched.converged.all()
    single = equilibrium(arm, motors[1])
    np.testing.assert_allclose(batched.theta[1], single.theta, atol=1e-12)
    assert float(jnp.max(jnp.abs(batched.theta[1]))) > 1e-3
