"""Friction-aware feedforward (`compensation`) and its gradient refinement (`refinement`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict
from test_slit import _scenario_dict

import sccm_jax as sj
from sccm_jax import compensation as C
from sccm_jax import refinement as R
from sccm_jax import statics
from sccm_jax.cables import cable_state
from sccm_jax.errors import InputError
from sccm_jax.studies import slit as S


@pytest.fixture(scope="module")
def small_crossing():
    arm = sj.arm_from_dict(small_dict(3, 2), source="small3x2")
    sc = S.scenario_from_dict(_scenario_dict())
    return arm, sc, S.prepare_crossing(arm, sc)


_feedforward = jax.jit(C.feedforward_motor, static_argnames=("iterations",))


def test_plan_sliding_flips_with_the_direction_of_motion(small_crossing):
    arm, _, cr = small_crossing
    kappa = np.asarray(C.plan_sliding(arm, cr.time, cr.theta_plan))
    back = np.asarray(C.plan_sliding(arm, cr.time, cr.theta_plan[::-1]))
    assert np.abs(kappa).max() > 0.99  # the cables slide: friction acts
    assert back[::-1] == pytest.approx(-kappa, abs=1e-9)  # round-off / v_s at rest
    with pytest.raises(InputError, match="theta_plan"):
        C.plan_sliding(arm, cr.time, cr.theta_plan[:, :3])


def test_feedforward_gives_the_planned_equilibrium(small_crossing):
    """The take-up holds the planned tool pose in statics with the plan's kappa imposed.

    At the reported equilibrium the force residual, evaluated afresh, is <= 1e-9 N m, the tool
    centre within 1e-9 m and the end axis within 1e-9 of the plan, and the mean motor-end tension
    of every segment's own cables is the requested 30 N; the open-loop take-up leaves more than
    1e-2 N m unbalanced at the planned posture under the same kappa.
    """
    arm, _, cr = small_crossing
    kappa = C.plan_sliding(arm, cr.time, cr.theta_plan)
    idx = np.array([0, 12, 20, 28, 40, 50])  # rest, accelerating, fastest, braking, held
    theta_plan, kappa = cr.theta_plan[idx], kappa[idx]
    ff = _feedforward(arm, theta_plan, kappa, 30.0, iterations=3)
    assert bool(jnp.all(ff.converged))
    # the equilibrium it reports: residual evaluated afresh, pose against the plan
    residual = jax.vmap(lambda th, m, k: statics.static_residual(arm, th, m, sliding=k))(
        ff.theta, ff.motor, kappa
    )
    assert float(jnp.max(jnp.abs(residual))) <= 1e-9
    assert float(jnp.max(jnp.abs(ff.theta - theta_plan))) < 0.05  # the plan's branch
    pose = jax.vmap(lambda th: C.tool_pose(arm, th))
    err = np.asarray(pose(ff.theta) - pose(theta_plan))
    assert np.linalg.norm(err[:, :3], axis=1).max() < 1e-9
    assert np.linalg.norm(err[:, 3:], axis=1).max() < 1e-9
    assert np.asarray(ff.pose_error).max() < 1e-9
    tension = jax.vmap(lambda th, m, k: cable_state(arm, th, None, m, k).motor_tension)(
        ff.theta, ff.motor, kappa
    )
    owner = np.asarray(arm.cable_segment)
    for s in range(arm.n_segments):
        assert np.asarray(tension)[:, owner == s].mean(axis=1) == pytest.approx(30.0, abs=1e-6)
    # the open-loop take-up is far from balancing the planned posture under this friction
    open_loop = jax.vmap(lambda th, m, k: statics.static_residual(arm, th, m, sliding=k))(
        theta_plan, cr.motor[idx], kappa
    )
    assert float(jnp.max(jnp.abs(open_loop))) > 1e-2


def test_spline_basis_is_a_partition_of_unity_without_the_start():
    t = np.linspace(0.0, 2.0, 101)
    basis = R.spline_basis(t, 8)
    assert basis.shape == (101, 7)
    assert np.all(basis >= 0) and np.abs(basis[0]).max() == 0.0
    assert np.all(basis.sum(axis=1) <= 1.0 + 1e-12)
    after_first_span = t >= 2.0 / 5  # knot spacing (t_end - t_0) / (8 - 3)
    assert basis[after_first_span].sum(axis=1) == pytest.approx(1.0, abs=1e-12)
    assert basis[-1, -1] == pytest.approx(1.0)
    with pytest.raises(InputError, match="n_knots"):
        R.spline_basis(t, 3)


def test_refinement_gradient_matches_finite_differences(small_crossing):
    """d J / d c by reverse mode through the whole rollout (barrier included) against central
    differences along a random direction, at two step sizes."""
    arm, sc, cr = small_crossing
    basis = jnp.asarray(R.spline_basis(cr.time, 6))
    n = basis.shape[1] * arm.n_cables
    c0 = jnp.asarray(np.random.default_rng(3).normal(0.0, 2e-6, n))
    u = np.random.default_rng(4).normal(size=n)
    u = jnp.asarray(u / np.linalg.norm(u))

    def objective(c):
        return R.crossing_objective(arm, cr, sc.settings, cr.motor, basis, c, 1.0, 0.006)

    value, grad = jax.jit(jax.value_and_grad(objective))(c0)
    assert np.isfinite(float(value))  # contact-free: the barrier is finite
    f = jax.jit(objective)
    analytic = float(grad @ u)
    fds = [float(f(c0 + eps * u) - f(c0 - eps * u)) / (2 * eps) for eps in (1e-7, 3e-8)]
    assert abs(analytic) > 1.0  # a non-trivial slope [mm^2 / m]
    for fd in fds:
        assert fd == pytest.approx(analytic, rel=1e-4)
