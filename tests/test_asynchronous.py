"""sim.asynchronous: the same rollouts as integrators.advance, without lockstep."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict

import sccm_jax as sj
from sccm_jax.errors import InputError
from sccm_jax.sim import asynchronous as asy
from sccm_jax.sim import integrators as ig
from sccm_jax.sim import rollout as dy
from sccm_jax.sim.planning import Waypoint, plan_trajectory

SCALES = (0.5, 1.0, 1.6, 2.2, 1.0)  # bend amplitudes of the batch
HELD = jnp.array([False, False, False, False, True])  # failed in an earlier call


@pytest.fixture(scope="module")
def arm2():
    return sj.arm_from_dict(small_dict(2, 2), source="small")


def settings(output_every=5, **kw):
    base = dict(friction_law="stick_slip", angle_limit=0.12, newton_tol=1e-10, newton_max_iter=12)
    return dy.Settings("generalized_alpha", 2e-3, output_every, **(base | kw))


def plans(arm):
    """(plan time, motor knots, start angles) of each rollout: a bend of SCALES times a fixed
    one in 0.2 s, stacked."""
    out = []
    for scale in SCALES:
        bent = scale * np.deg2rad([[10.0, 6.0], [-8.0, 5.0]])
        plan = plan_trajectory(arm, [Waypoint(0.0, 0 * bent), Waypoint(0.2, bent, leg="joint")])
        out.append((plan.time, plan.motor, plan.joint_angles[0]))
    return jax.tree.map(lambda *x: jnp.stack(x), *out)


def batch(arm, plan, held, s, n_samples, driver):
    """One rollout of the batch (sticking law) from rest at the plan's start; `held`: it failed
    in an earlier call (code 3) and stays held."""
    time, motor, theta0 = plan
    model = ig.cable_force_model(arm, time, motor, "stick_slip")
    carry = ig.initial_carry(arm, model, theta0, None, s)
    carry = carry._replace(failure=jnp.where(held, 3, 0))
    return driver(arm, model, carry, n_samples, s)


def run(arm, s, n_samples, driver):
    def one(plan, h):
        return batch(arm, plan, h, s, n_samples, driver)

    fn = jax.vmap(one, axis_name="rollouts")
    return jax.jit(fn)(plans(arm), HELD)


def asynchronous(wait=0.5):
    def driver(arm, model, carry, n, s):
        return asy.advance(arm, model, carry, n, s, axis_name="rollouts", wait=wait)

    return driver


def assert_same(a, b, atol=1e-9):
    (ca, sa), (cb, sb) = a, b
    np.testing.assert_array_equal(ca.failure, cb.failure)
    np.testing.assert_allclose(ca.failure_time, cb.failure_time, atol=1e-12)
    np.testing.assert_array_equal(ca.step, cb.step)
    for x, y in zip(sa[:2], sb[:2], strict=True):
        np.testing.assert_allclose(x, y, rtol=0, atol=atol)
    np.testing.assert_allclose(ca.theta, cb.theta, rtol=0, atol=atol)


def test_rollouts_match_lockstep_advance_with_their_failures(arm2):
    """Four bends of growing amplitude, two passing the angle limit at different steps, one
    failing Newton (12 evaluations a solve: after every retry, the split-step guess of
    `integrators._split_guess` included), and one rollout held from an earlier call: every
    rollout, its samples, failure code and time as `integrators.advance` gives them under
    vmap (the same iterates: to the float rounding of the batched products)."""
    s = settings()
    lockstep = run(arm2, s, 16, ig.advance)
    codes = np.asarray(lockstep[0].failure)
    assert set(codes) == {0, 2, 3, 4} and codes[-1] == 3  # the test covers each case
    t_fail = np.asarray(lockstep[0].failure_time)
    assert len(set(t_fail[codes == 2])) == 2
    out = run(arm2, s, 16, asynchronous())
    assert_same(out, lockstep)
    theta = np.asarray(out[1][0])
    np.testing.assert_array_equal(theta[4], np.broadcast_to(theta[4, 0], theta[4].shape))


@pytest.mark.slow  # two compiles of the batch (~1 min of the default run, session 13)
def test_rollouts_do_not_depend_on_wait(arm2):
    """The same batch refactored once half (the default) or all of the live rollouts wait:
    the same rollouts, to the float rounding of the batched products."""
    s = settings()
    half = run(arm2, s, 16, asynchronous())[1][0]
    np.testing.assert_allclose(half, run(arm2, s, 16, asynchronous(1.0))[1][0], atol=1e-12)


def test_wait_outside_its_range_is_refused(arm2):
    with pytest.raises(ValueError, match="wait: must lie in"):
        run(arm2, settings(), 2, asynchronous(0.0))


def test_differentiating_it_is_refused(arm2):
    """Forward and reverse mode both raise, naming the function and the alternative."""
    s = settings()
    plan = jax.tree.map(lambda x: x[1], plans(arm2))
    no = jnp.asarray(False)

    def final_angle(pretension):
        arm = arm2.replace(cable_pretension=jnp.full(arm2.n_cables, pretension))
        return batch(arm, plan, no, s, 1, asy.advance)[0].theta[0]

    for transform in (jax.grad, jax.jacfwd):  # under jit: refused while tracing
        with pytest.raises(InputError, match="asynchronous.advance: has no derivatives"):
            jax.jit(transform(final_angle))(30.0)


def test_single_rollout_is_integrators_advance_and_counts_its_evaluations(arm2):
    """`advance_counted` of one rollout, no vmap axis: its samples (one per step) and final
    state are those of `integrators.advance` taken step by step, and a tick is one Newton
    evaluation of it, so the ticks are the evaluations that `integrators.step` spends on the
    same steps; every step refactors at least once (jacobian_every 1: at the predictor)."""
    s = settings(output_every=1)
    plan = jax.tree.map(lambda x: x[2], plans(arm2))
    time, motor, theta0 = plan
    model = ig.cable_force_model(arm2, time, motor, "stick_slip")
    carry = ig.initial_carry(arm2, model, theta0, None, s)
    n = 6
    final, samples, counts = jax.jit(lambda c: asy.advance_counted(arm2, model, c, n, s))(carry)
    one = jax.jit(lambda c: ig.advance(arm2, model, c, 1, s, t0=0.0))
    spent, c, steps = 0, carry, []
    for _ in range(n):
        c, sample = one(c)
        spent += int(c.newton)
        steps.append(sample)
    assert int(final.failure) == 0 and int(c.failure) == 0
    assert int(final.step) == int(c.step) == n
    np.testing.assert_allclose(final.failure_time, c.failure_time, atol=1e-12)
    for name, k in (("theta", 0), ("theta_dot", 1)):  # one sample per step
        by_step = np.concatenate([np.asarray(sample[k]) for sample in steps])
        np.testing.assert_allclose(samples[k], by_step, rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(final.theta, c.theta, rtol=0, atol=1e-12)
    assert int(counts.ticks) == spent > n
    assert n <= int(counts.rounds) < int(counts.ticks) and int(counts.splits) == 0


@pytest.mark.slow  # a cost knob's study: two compiles (27-52 s of the default run, session 13)
def test_the_refactoring_threshold_moves_the_cost_not_the_answer(arm2, monkeypatch):
    """`integrators._STALE` (refactor where a correction shrinks by less than 1 / _STALE) is a
    cost knob: at 0.5 the sticking-law bend takes fewer refactorings than at 0.25 (the
    package's) and ends at the same angles to the Newton tolerance band (1e-10 rad a step
    here, 100 steps). (At 0.7 the same bend fails Newton at 0.13 s, even after the split-step
    guess: a stale matrix held that long can stop converging.)"""
    s = settings(newton_max_iter=60)
    time, motor, theta0 = jax.tree.map(lambda x: x[1], plans(arm2))
    model = ig.cable_force_model(arm2, time, motor, "stick_slip")
    carry = ig.initial_carry(arm2, model, theta0, None, s)
    out = {}
    for stale in (0.25, 0.5):
        monkeypatch.setattr(ig, "_STALE", stale)
        fn = jax.jit(lambda c: asy.advance_counted(arm2, model, c, 20, s))  # traced anew
        final, _, counts = fn(carry)
        assert int(final.failure) == 0
        out[stale] = (np.asarray(final.theta), int(counts.rounds))
    assert out[0.5][1] < out[0.25][1]
    np.testing.assert_allclose(out[0.5][0], out[0.25][0], rtol=0, atol=1e-8)
