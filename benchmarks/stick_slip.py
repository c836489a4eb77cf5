"""Issue 14, sticking friction under generalized-alpha: holding drift and gradient checks (printed).

    python benchmarks/stick_slip.py hold [h_ms] [newton_tol] [rho_inf] [seconds] [every_step]
        [hole_law] [breakaway] [count]
    python benchmarks/stick_slip.py bend [h_ms] [newton_tol] [hole_law] [breakaway]
    python benchmarks/stick_slip.py gradient [law]

hold: the set-up of `tests/test_stick_slip.py::hold` (2 x 2 arm, segment 0 bent by 12 deg in
0.5 s, then the motors stop; mu = 0.309, stick_slip, cable-elastic law, hole law "dahl" or
"elastoplastic" with its breakaway share), Jacobian refresh every 50 ms, samples every 10 ms;
count = 1 (default): Newton evaluations and Jacobian refreshes per step counted by host
callbacks (their cost is in the wall time; 0: none). Prints the drift ``max |theta(t) -
theta(end)|`` over t >= 1.5 s, its history, the rms joint rate per window (residual
vibration) and how far the hole states q_h move and how close they come to their bounds
mu eta_h, and the peaks of the joint-rate power spectrum (samples every step with
every_step = 1, else every 10 ms: aliased above 50 Hz).

bend: the first 1 s of the same set-up (the 0.5 s bend and the stop): the failure and its time,
Newton evaluations and refreshes per step (host callbacks), theta_1 and theta_2 at 1 s.

gradient: the rollout of `tests/test_stick_slip.py::test_gradient_of_a_short_stick_slip_rollout_
matches_finite_differences` (2 x 2 arm, 20 ms, Newton to 1e-12): the loss's forward-mode
derivative in (pretension, mu) against central / forward / backward differences of relative
steps 1e-2 .. 1e-8; then, step by step over 10 steps, d(q_dd')/d(mu) of one step by central
differences against ``-X^-1 dr/dmu`` for X = the exact residual Jacobian at the root (what
`integrators.step` uses), the iteration matrix Newton ended with, the iteration matrix
(force Jacobians only) refreshed at the root, and the one at the predictor.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.model import friction, linalg
from sccm_jax.model.chain import bias_forces, mass_matrix
from sccm_jax.sim import integrators as gi
from sccm_jax.sim import rollout as dy
from sccm_jax.sim.planning import Waypoint, motor_at, plan_trajectory

jax.config.update("jax_enable_x64", True)


def small_arm():
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from conftest import small_dict

    return sj.arm_from_dict(small_dict(2, 2), source="small")


def counted(model: gi.ForceModel, counts: list[int]) -> gi.ForceModel:
    """`model` with host callbacks counting its force (counts[0]) and Jacobian (counts[1]) calls."""

    def tick(i):
        def bump():
            counts[i] += 1

        jax.debug.callback(bump)

    def force(*args):
        tick(0)
        return model.force(*args)

    def jacobians(*args):
        tick(1)
        return model.jacobians(*args)

    return model._replace(force=force, jacobians=jacobians)


def bent_arm(h_ms, newton_tol, law, breakaway, rho_inf="0.8", every=None):
    """The holding set-up (`tests/test_stick_slip.py::hold`): the 2 x 2 arm, the plan that bends
    segment 0 by 12 deg in 0.5 s and stops, generalized-alpha stick_slip settings at h [ms]
    (samples every `every` steps, default 10 ms; Jacobian refresh every 50 ms)."""
    arm = small_arm()
    h = float(h_ms) * 1e-3
    bent = np.deg2rad([[12.0, 0.0], [0.0, 0.0]])
    plan = plan_trajectory(arm, [Waypoint(0.0, np.zeros((2, 2))), Waypoint(0.5, bent, leg="joint")])
    s = dy.Settings(
        "generalized_alpha",
        h,
        every or round(10e-3 / h),
        round(50e-3 / h),
        friction_law="stick_slip",
        newton_tol=float(newton_tol),
        rho_inf=float(rho_inf),
        hole_law=law,
        breakaway=float(breakaway),
    )
    return arm, plan, s


def rollout_fn(plan, s, n, counts=None):
    """jit (arm, theta0) -> `integrators.advance` over n samples of the settings' force model
    (`counted` into `counts` unless None)."""
    pt, motor = jnp.asarray(plan.time), jnp.asarray(plan.motor)

    @jax.jit
    def rollout(arm, theta0):
        model = dy.cable_force_model(arm, pt, motor, s)
        model = model if counts is None else counted(model, counts)
        return gi.advance(arm, model, gi.initial_carry(arm, model, theta0, None, s), n, s)

    return rollout


def hold(
    h_ms="2",
    newton_tol="1e-9",
    rho_inf="0.8",
    seconds="11",
    every_step="0",
    law="dahl",
    breakaway="1",
    count="1",
):
    bend_s = 0.5
    every = 1 if every_step == "1" else None
    arm, plan, s = bent_arm(h_ms, newton_tol, law, breakaway, rho_inf, every)
    n = int(np.ceil((bend_s + float(seconds)) / s.output_dt - 1e-9))
    counts = [0, 0]
    rollout = rollout_fn(plan, s, n, counts if count == "1" else None)
    every = s.output_every
    t0 = time.perf_counter()
    carry, (th, td, state) = rollout(arm, jnp.asarray(plan.joint_angles[0]))
    th, td, q = np.asarray(th), np.asarray(td), np.asarray(state.q)
    wall = time.perf_counter() - t0
    t0 = time.perf_counter()  # the same rollout again: run time without the compile
    jax.block_until_ready(rollout(arm, jnp.asarray(plan.joint_angles[0])))
    run = time.perf_counter() - t0
    counts[:] = [c // 2 for c in counts]
    steps = n * every
    bound = np.asarray(
        jax.jit(jax.vmap(lambda x: arm.hole_mu * friction.hole_wrap_angles(arm, x)))(th)
    )
    t = np.arange(1, n + 1) * s.output_dt
    failure = dy.FAILURES[int(carry.failure)]
    print(f"{law} (breakaway {breakaway}), h = {h_ms} ms, newton_tol = {newton_tol}, ", end="")
    print(f"rho_inf = {rho_inf}: ", end="")
    print(failure, end="")
    if failure != "none":
        print(f" at t = {float(carry.failure_time):.3f} s")
        return
    k = np.searchsorted(t, 1.5)
    dev = np.abs(th - th[-1]).max(axis=1)
    use = np.abs(q) / np.where(bound > 0, bound, np.inf)
    print(f", drift over 1.5 s - end {dev[k:].max():.3e} rad (compile + run {wall:.1f} s, ", end="")
    print(f"run alone {run:.1f} s)")
    if count == "1":  # every step evaluates the force once more at its root (`integrators.step`)
        print(
            f"  per step: {counts[0] / steps - 1:.2f} Newton evaluations, "
            f"{counts[1] / steps:.3f} Jacobian refreshes ({steps} steps)"
        )
    print("  window [s] | max|theta - theta(end)| | rms theta_dot | max |q_h change|")
    for a, b in [(1.5, 2.5), (2.5, 4), (4, 6), (6, 8), (8, 10), (10, t[-1] + 1)]:
        w = (t >= a) & (t < b)
        rms = np.sqrt((td[w] ** 2).mean())
        print(
            f"  {a:g}-{min(b, t[-1]):g} | {dev[w].max():.2e} | {rms:.2e} | "
            f"{np.abs(q[w] - q[w][0]).max():.2e}"
        )
    print(f"  largest |q_h| / (mu eta_h) after 1.5 s: {use[k:].max():.3f} (1: sliding)")
    for a, b in [(1.5, 3.5), (t[-1] - 2, t[-1])]:  # rate spectrum (every_step = 1: every step)
        x = td[(t >= a) & (t < b)]
        power = (np.abs(np.fft.rfft(x - x.mean(0), axis=0)) ** 2).sum(1)
        freq = np.fft.rfftfreq(x.shape[0], s.output_dt)
        top = np.argsort(power)[-4:][::-1]
        peaks = ", ".join(f"{freq[j]:.1f} Hz {power[j] / power.sum():.2f}" for j in top)
        print(
            f"  rate power {a:g}-{b:g} s: {peaks}; above 50 Hz "
            f"{power[freq > 50].sum() / power.sum():.2f}"
        )


def bend(h_ms="2", newton_tol="1e-9", law="dahl", breakaway="1"):
    arm, plan, s = bent_arm(h_ms, newton_tol, law, breakaway)
    n, counts = 100, [0, 0]
    rollout = rollout_fn(plan, s, n, counts)
    carry, (th, _, _) = rollout(arm, jnp.asarray(plan.joint_angles[0]))
    th = np.asarray(th)
    steps = n * s.output_every
    print(
        f"{law} (breakaway {breakaway}), h = {h_ms} ms, newton_tol = {newton_tol}: "
        f"{dy.FAILURES[int(carry.failure)]} at {float(carry.failure_time):.3f} s; per step "
        f"{counts[0] / steps - 1:.2f} Newton evaluations, {counts[1] / steps:.3f} refreshes; "
        f"theta_1, theta_2 (1 s) = {th[-1][0]:.7f}, {th[-1][1]:.4e} rad"
    )


def gradient(law="stick_slip"):
    arm2 = small_arm()
    bent = np.deg2rad([[8.0, 5.0], [-6.0, 4.0]])
    plan = plan_trajectory(arm2, [Waypoint(0.0, bent), Waypoint(0.3, 1.5 * bent, leg="joint")])
    s = dy.Settings("generalized_alpha", 2e-3, 5, 1, friction_law=law, newton_tol=1e-12)
    n = 2
    times = s.output_dt * jnp.arange(1, n + 1)
    target = jax.vmap(lambda t: motor_at(plan.time, plan.joint_angles, t))(times)
    theta0 = jnp.asarray(plan.joint_angles[0] + 1e-3)

    def loss(params):
        pretension, mu = params
        arm = arm2.replace(cable_pretension=jnp.full(arm2.n_cables, pretension), hole_mu=mu)
        _, (theta, _) = dy.motor_rollout(arm, plan.time, plan.motor, theta0, None, n, s)
        return jnp.sum((theta - target) ** 2) * 1e6

    x = jnp.array([30.0, 0.309])
    f = jax.jit(loss)
    jvp = jax.jit(lambda x, d: jax.jvp(loss, (x,), (d,))[1])
    f0 = float(f(x))
    for i, name in enumerate(["pretension", "mu"]):
        print(f"{name}: forward mode {float(jvp(x, jnp.zeros(2).at[i].set(1.0))):.6f}")
        for rel in [1e-2, 1e-4, 1e-6, 1e-8]:
            e = rel * float(x[i])
            d = np.zeros(2)
            d[i] = e
            fp, fm = float(f(x + d)), float(f(x - d))
            print(
                f"  step {e:.1e}: central {(fp - fm) / (2 * e):.6f}, forward {(fp - f0) / e:.6f}"
                f", backward {(f0 - fm) / e:.6f}"
            )
    step_check(arm2, plan, s, theta0, law)


def step_check(arm2, plan, s, theta0, law, steps=10, eps=1e-7):
    h, coef = s.time_step, gi.coefficients(s.rho_inf)

    def setup(mu):
        arm = arm2.replace(hole_mu=mu)
        return arm, gi.cable_force_model(arm, jnp.asarray(plan.time), jnp.asarray(plan.motor), law)

    def residual(mu, carry, qdd, t):
        arm, model = setup(mu)
        theta, v, _ = gi._kinematics(carry, qdd, h, coef)
        force = model.force(theta, v, t + h, carry.friction)[0]
        m = mass_matrix(arm, theta, tool=s.tool)
        return m @ qdd + bias_forces(arm, theta, v, tool=s.tool) - force

    one = jax.jit(lambda mu, c, t: gi.step(*setup(mu), c, t, s, c.lu, True))
    start = jax.jit(lambda mu: gi.initial_carry(*setup(mu), theta0, None, s))

    @jax.jit
    def derivatives(mu, carry, t, root, lu_loop):
        arm, model = setup(mu)
        dr = jax.jacfwd(residual, 0)(mu, carry, root, t)
        exact = jax.jacfwd(residual, 2)(mu, carry, root, t)
        at_root = gi.iteration_matrix(arm, model, carry, t, s, root)
        predictor = gi.iteration_matrix(arm, model, carry, t, s)
        return [-jnp.linalg.solve(exact, dr)] + [
            -linalg.lu_solve(lu, dr) for lu in (lu_loop, at_root, predictor)
        ]

    mu0 = jnp.asarray(0.309)
    carry = start(mu0)
    print(
        "step | Newton evaluations | relative error of d(q_dd')/d(mu) against central "
        "differences: exact Jacobian, Newton's last matrix, matrix at the root, at the predictor"
    )
    for k in range(steps):
        t = jnp.asarray(k * h)
        out = one(mu0, carry, t)
        fd = (one(mu0 + eps, carry, t)[2] - one(mu0 - eps, carry, t)[2]) / (2 * eps)
        errs = [
            float(jnp.abs(d - fd).max() / jnp.abs(fd).max())
            for d in derivatives(mu0, carry, t, out[2], out[8])
        ]
        print(f"{k} | {int(out[5])} | " + " | ".join(f"{e:.1e}" for e in errs), flush=True)
        carry = carry._replace(
            theta=out[0],
            theta_dot=out[1],
            acceleration=out[2],
            auxiliary=out[3],
            friction=out[4],
            step=carry.step + 1,
            lu=out[8],
        )


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "hold"
    {"hold": hold, "bend": bend, "gradient": gradient}[what](*sys.argv[2:])
