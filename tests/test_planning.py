"""Trajectory planning (Sec. 5.4, Fig. 12): minimum-jerk timing, damped least-squares IK, motors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict

import sccm_jax as sj
from sccm_jax.config.scenario import load_scenario
from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.sim import planning as pl
from sccm_jax.sim.rollout import plan_scenario
from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG


@pytest.fixture(scope="module")
def arm3():
    """3 segments x 3 joints: enough redundancy (6 DOF for a 3D point) and fast to compile."""
    return sj.arm_from_dict(small_dict(3, 3), source="arm3")


def test_minimum_jerk_profile():
    u = jnp.linspace(0.0, 1.0, 101)
    s = pl.minimum_jerk(u)
    d1 = jax.vmap(jax.grad(pl.minimum_jerk))(u)
    d2 = jax.vmap(jax.grad(jax.grad(pl.minimum_jerk)))(u)
    assert s[0] == 0 and s[-1] == 1
    np.testing.assert_allclose([d1[0], d1[-1], d2[0], d2[-1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-14)  # point symmetric about u = 1/2
    assert np.all(np.diff(np.asarray(s)) > 0)
    np.testing.assert_allclose(d1.max(), 15 / 8, rtol=1e-12)  # peak speed 1.875 at u = 1/2
    assert pl.minimum_jerk(-0.5) == 0 and pl.minimum_jerk(1.5) == 1


def test_joint_leg_interpolates_segment_angles(arm3):
    q1 = np.deg2rad([[5.0, -3.0], [8.0, 2.0], [-4.0, 6.0]])
    plan = pl.plan_trajectory(
        arm3, [pl.Waypoint(0.0, np.zeros((3, 2))), pl.Waypoint(1.0, q1, leg="joint")]
    )
    s = pl.minimum_jerk(np.asarray(plan.time))
    np.testing.assert_allclose(plan.segment_angles, s[:, None, None] * q1, atol=1e-15)
    theta = jax.vmap(lambda q: sj.joint_angles(arm3, q))(plan.segment_angles)
    np.testing.assert_allclose(plan.joint_angles, theta, atol=0)
    # cable lengths (Eq. 1-6) and the motor take-up of Eq. 32: l_m = l(theta) - l(0)
    lengths = jax.vmap(lambda t: sj.cable_lengths(arm3, t))(theta)
    np.testing.assert_allclose(plan.cable_lengths, lengths, atol=1e-15)
    np.testing.assert_allclose(plan.motor, lengths - lengths[0], atol=1e-15)
    np.testing.assert_allclose(plan.end_target, plan.end_position, atol=0)


def test_cartesian_leg_follows_the_straight_line_and_lands_on_the_waypoint(arm3):
    qa = np.deg2rad([[6.0, 0.0], [-8.0, 0.0], [10.0, 0.0]])
    qb = np.deg2rad([[6.0, -5.0], [-8.0, 3.0], [10.0, 7.0]])
    plan = pl.plan_trajectory(
        arm3, [pl.Waypoint(0.0, qa), pl.Waypoint(1.0, qb, leg="cartesian")], tolerance=1e-5
    )
    pa, pb = (np.asarray(sj.end_pose(arm3, sj.joint_angles(arm3, q))[0]) for q in (qa, qb))
    s = np.asarray(pl.minimum_jerk(np.asarray(plan.time)))
    line = pa + s[:, None] * (pb - pa)
    np.testing.assert_allclose(plan.end_target, line, atol=1e-15)
    # tracked to 10 um: the posture prior (damping 1 mm/rad) costs ~ lambda^2 of tracking
    np.testing.assert_allclose(plan.end_position, line, atol=1e-5)
    assert float(plan.ik_residual.max()) < 1e-5
    np.testing.assert_allclose(plan.segment_angles[-1], qb, atol=1e-9)
    # the IK did work: midway the posture is not the joint-space interpolation
    mid = len(s) // 2
    assert np.abs(np.asarray(plan.segment_angles[mid]) - (qa + s[mid] * (qb - qa))).max() > 1e-5


def test_position_waypoint_is_reached_by_damped_least_squares(arm3):
    qa = np.deg2rad([[6.0, 2.0], [-8.0, 0.0], [10.0, -3.0]])
    pa = np.asarray(sj.end_pose(arm3, sj.joint_angles(arm3, qa))[0])
    target = pa + np.array([0.03, -0.02, -0.01])
    plan = pl.plan_trajectory(arm3, [pl.Waypoint(0.0, qa), pl.Waypoint(1.0, end_position=target)])
    np.testing.assert_allclose(plan.end_position[-1], target, atol=1e-4)
    assert float(plan.ik_residual.max()) <= 1e-4


def test_unreachable_targets_are_reported(arm3):
    qa = np.zeros((3, 2))
    reach = float(jnp.sum(arm3.link_length))
    far = [pl.Waypoint(0.0, qa), pl.Waypoint(1.0, end_position=np.array([0.0, 0.0, reach + 0.01]))]
    with pytest.raises(InputError, match=r"waypoints\[1\].end_position.*beyond the arm's reach"):
        pl.plan_trajectory(arm3, far)
    # reachable only with joints past their limit: PhysicalFailure with the leg and the time
    bent = [pl.Waypoint(0.0, qa), pl.Waypoint(1.0, end_position=np.array([0.4, 0.0, 0.4]))]
    with pytest.raises(PhysicalFailure, match=r"leg 1 .*t = \d+\.\d+ s.*joint limit"):
        pl.plan_trajectory(arm3, bent, joint_limit=np.deg2rad(10.0))
    # a path the IK cannot follow within the iterations: residual above the tolerance
    with pytest.raises(PhysicalFailure, match=r"cannot follow leg 1 .*IK residual"):
        pl.plan_trajectory(arm3, bent, iterations=1, tolerance=1e-9)


@pytest.mark.parametrize(
    "waypoints, match",
    [
        ([pl.Waypoint(0.0, np.zeros((3, 2)))], "at least two"),
        ([pl.Waypoint(0.5, np.zeros((3, 2))), pl.Waypoint(1.0, np.zeros((3, 2)))], "t = 0"),
        ([pl.Waypoint(0.0, np.zeros((3, 2))), pl.Waypoint(0.0, np.zeros((3, 2)))], "not after"),
        ([pl.Waypoint(0.0, np.zeros((2, 2))), pl.Waypoint(1.0, np.zeros((3, 2)))], r"\(3, 2\)"),
        (
            [pl.Waypoint(0.0, end_position=np.ones(3) * 0.1), pl.Waypoint(1.0, np.zeros((3, 2)))],
            "start",
        ),
        (
            [
                pl.Waypoint(0.0, np.zeros((3, 2))),
                pl.Waypoint(1.0, end_position=np.ones(3) * 0.1, leg="joint"),
            ],
            "joint-space leg",
        ),
        ([pl.Waypoint(0.0, np.zeros((3, 2))), pl.Waypoint(1.0, np.zeros((3, 2)), leg="x")], "leg"),
        ([pl.Waypoint(0.0, np.zeros((3, 2))), pl.Waypoint(1.0, np.full((3, 2), np.nan))], "finite"),
    ],
)
def test_malformed_waypoints_raise_input_error(arm3, waypoints, match):
    with pytest.raises(InputError, match=match):
        pl.plan_trajectory(arm3, waypoints)


def test_sample_dt_must_divide_the_duration(arm3):
    wps = [pl.Waypoint(0.0, np.zeros((3, 2))), pl.Waypoint(1.0, np.zeros((3, 2)))]
    with pytest.raises(InputError, match="sample_dt"):
        pl.plan_trajectory(arm3, wps, sample_dt=0.3)


def test_motor_at_interpolates_linearly_and_is_differentiable():
    t = jnp.linspace(0.0, 1.0, 11)
    knots = jnp.stack([jnp.sin(t), t**2], axis=1)
    np.testing.assert_allclose(pl.motor_at(t, knots, 0.3), knots[3], atol=1e-15)
    np.testing.assert_allclose(pl.motor_at(t, knots, 0.35), 0.5 * (knots[3] + knots[4]), atol=1e-15)
    np.testing.assert_allclose(pl.motor_at(t, knots, 5.0), knots[-1])  # held after the end
    grad = jax.grad(lambda k: pl.motor_at(t, k, 0.37)[1])(knots)
    np.testing.assert_allclose(grad[3, 1], 0.3, atol=1e-12)
    np.testing.assert_allclose(grad[4, 1], 0.7, atol=1e-12)
    assert float(jnp.abs(grad).sum()) == pytest.approx(1.0)


def test_paper_scenario_plan(paper_arm):
    """The assumed paper trajectory: reachable, ends on Eq. 33, keeps the pretension plan."""
    scenario = load_scenario("configs/scenarios/paper_trajectory.toml")
    plan = plan_scenario(paper_arm, scenario)
    assert plan.time.shape == (2001,) and float(plan.time[-1]) == pytest.approx(20.0)
    np.testing.assert_allclose(
        plan.segment_angles[-1], np.deg2rad(CONFIGURATION_EQ33_DEG), atol=1e-9
    )
    np.testing.assert_allclose(plan.segment_angles[1000][:, 1], 0.0, atol=1e-12)  # swing phase
    assert float(plan.ik_residual.max()) <= scenario.ik_tolerance
    # Fig. 12: within a segment the three cables never all change length the same way
    dl = np.asarray(plan.motor).reshape(-1, 5, 3)
    moving = np.abs(dl).max(axis=2) > 1e-6
    same_sign = np.all(np.sign(dl) == np.sign(dl[..., :1]), axis=2)
    assert not np.any(same_sign & moving)
