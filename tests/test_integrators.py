"""Generalized-alpha (sccm_jax.sim.integrators): coefficients, order, energy, dissipation, failure
reporting, gradients through a friction rollout, holding with sticking friction."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import PAPER, ROOT, small_dict

import sccm_jax as sj
from sccm_jax.model import cables, chain
from sccm_jax.model.modal import generalized_eigh
from sccm_jax.model.statics import equilibrium
from sccm_jax.sim import integrators as ig
from sccm_jax.sim import rollout as dy
from sccm_jax.sim.planning import Waypoint, motor_at, plan_trajectory


@pytest.fixture(scope="module")
def arm2():
    return sj.arm_from_dict(small_dict(2, 2), source="small")


def frictionless(arm):
    return arm.replace(hole_mu=jnp.zeros(()), linkage_damping=jnp.zeros(()))


def test_coefficients():
    np.testing.assert_allclose(ig.coefficients(1.0), (0.5, 0.5, 0.5, 0.25))
    np.testing.assert_allclose(ig.coefficients(0.0), (-1.0, 0.0, 1.5, 1.0))
    am, af, g, b = ig.coefficients(0.6)
    assert g == pytest.approx(0.5 + af - am) and b == pytest.approx(0.25 * (g + 0.5) ** 2)


_equilibrium = jax.jit(lambda arm, motor, theta0: equilibrium(arm, motor, theta0=theta0))


def released(arm, rng, kick_deg, noise):
    """Motors holding a bend; released at rest from a perturbed posture (theta0, motor)."""
    seg = np.deg2rad(rng.uniform(-8.0, 8.0, (arm.n_segments, 2)))
    bent = sj.joint_angles(arm, jnp.asarray(seg))
    motor = sj.cable_lengths(arm, bent) - sj.cable_lengths(arm, jnp.zeros_like(bent))
    eq = _equilibrium(arm, motor, bent).raise_if_failed().theta
    kick = np.deg2rad(rng.uniform(-kick_deg, kick_deg, (arm.n_segments, 2)))
    theta0 = eq + sj.joint_angles(arm, jnp.asarray(kick)) + rng.uniform(-noise, noise, eq.shape)
    return theta0, motor, float(cables.cable_energy(arm, eq, motor))


def rollout(arm, theta0, motor, settings, n):
    force_fn = dy.cable_force_model(arm, jnp.array([0.0, 1.0]), jnp.stack([motor, motor]), settings)
    start = jax.jit(lambda th: dy.start_carry(arm, force_fn, th, None, settings))  # eager: ~10x
    carry = start(jnp.asarray(theta0))
    carry, (theta, theta_dot) = jax.jit(lambda c: dy.advance(arm, force_fn, c, n, settings))(carry)
    return carry, np.asarray(theta), np.asarray(theta_dot)


@jax.jit
def energies(arm, theta, theta_dot, motor):
    kinetic = jax.vmap(lambda q, v: chain.kinetic_energy(arm, q, v, tool=True))(theta, theta_dot)
    elastic = jax.vmap(lambda q: cables.cable_energy(arm, q, motor))(theta)
    return kinetic + elastic


@jax.jit
def slack_share(arm, theta):
    link = jax.vmap(lambda q: cables.cable_state(arm, q, None, jnp.zeros(arm.n_cables)))(theta)
    return jnp.mean(link.linkage_tension < 1.0)


def energy_drift(arm, rng, seconds, h, rho=1.0, kick_deg=3.0):
    """Frictionless, undamped, released from a `kick_deg` segment bend (3 deg: linkage cables
    go slack): max |E - E0| over the vibration energy above the static equilibrium, the final
    change, and the samples."""
    arm = frictionless(arm)
    theta0, motor, e_min = released(arm, rng, kick_deg, 0.0)
    settings = dy.Settings("generalized_alpha", h, int(round(0.01 / h)), rho_inf=rho)
    carry, theta, theta_dot = rollout(arm, theta0, motor, settings, int(round(seconds / 0.01)))
    assert int(carry.failure) == 0
    energy = np.asarray(energies(arm, theta, theta_dot, motor))
    e0 = float(cables.cable_energy(arm, jnp.asarray(theta0), motor))
    vibration = e0 - e_min
    assert vibration > 1e-4
    return np.abs(energy - e0).max() / vibration, (energy[-1] - e0) / vibration, theta


# generalized-alpha compile + 1 s; test_numerical_dissipation_grows_as_rho_inf_falls covers
# rho_inf = 1 in the default run
@pytest.mark.slow
def test_energy_is_conserved_without_slack(arm2, rng):
    """rho_inf = 1 (trapezoidal rule), 1 s at 1 ms, 0.3 deg release (every cable taut):
    within 0.05 % of the vibration energy (measured 0.02 %)."""
    drift, _, theta = energy_drift(arm2, rng, 1.0, 1e-3, kick_deg=0.3)
    assert float(slack_share(frictionless(arm2), jnp.asarray(theta))) == 0.0
    assert drift < 5e-4


# The issue 14 energy target (rho_inf = 1 arm, 3 deg kick, linkage cables going slack: drift
# <= 0.5 % over 20 s) is met by integrator "energy_midpoint" (tests/test_energy_midpoint.py), not
# by generalized-alpha rho_inf = 1: the record of that method is the strict xfail below.
@pytest.mark.slow  # generalized-alpha compile + 1000 steps
@pytest.mark.xfail(
    strict=True,
    reason="generalized-alpha rho_inf = 1 misses the issue 14 energy target: the trapezoidal rule "
    "is not energy-consistent for the nonlinear cable/chain forces; 0.81 % in 1 s at 1 ms, 28 % in "
    "20 s at 0.25 ms (docs/dynamics.md); energy_midpoint meets it",
)
def test_generalized_alpha_conserves_energy_through_slack_linkage_cables(arm2, rng):
    """rho_inf = 1, 1 s at 1 ms, linkage cables going slack and taut again: within 0.5 % of the
    vibration energy. Measured 0.81 %."""
    drift, _, theta = energy_drift(arm2, rng, 1.0, 1e-3)
    assert float(slack_share(frictionless(arm2), jnp.asarray(theta))) > 0.01  # slack occurs
    assert drift < 5e-3


@pytest.mark.slow  # three 1 s rollouts, 55 s of the default run (session 7: suite over 15 min);
# rho_inf = 1 stays in the default run (test_energy_is_conserved_without_slack), the dissipation
# against rho_inf is also measured by `benchmarks/integrators.py dissipation`
def test_numerical_dissipation_grows_as_rho_inf_falls(arm2, rng):
    """Same taut release, 1 s at 2 ms: the energy lost to the integrator increases from
    rho_inf = 1 (none, to 0.05 %) to 0.5 and 0 (the high-frequency content is damped)."""
    losses = []
    for rho in (1.0, 0.5, 0.0):
        _, final, _ = energy_drift(arm2, np.random.default_rng(1), 1.0, 2e-3, rho, kick_deg=0.3)
        losses.append(-final)
    assert abs(losses[0]) < 5e-4
    assert losses[0] < losses[1] < losses[2]


def low_mode_release(arm, rng, amplitude_deg):
    """Released at rest from the bent equilibrium displaced along its two lowest modes only
    (largest joint offset `amplitude_deg`): at small amplitude (0.1-0.3 deg, cables taut) every
    excited mode is resolved by the steps below (omega h <= 0.2 at 4 ms), which a segment kick
    is not (it excites the 670 Hz mode). At 1 deg the linkage cables go slack and 12 % of the
    energy moves to the 263-272 rad/s modes: not resolved (docs/dynamics.md)."""
    theta0, motor, _ = released(arm, rng, 0.0, 0.0)
    force = lambda th: cables.cable_forces(arm, th, jnp.zeros_like(th), motor)  # noqa: E731
    stiffness = -jax.jacfwd(force)(theta0)
    mass = chain.mass_matrix(arm, theta0, tool=True)
    omega2, shapes = generalized_eigh(0.5 * (stiffness + stiffness.T), mass)
    shape = np.asarray(shapes[:, 0] + shapes[:, 1])
    offset = np.deg2rad(amplitude_deg) * shape / np.abs(shape).max()
    return theta0 + offset, motor, float(np.sqrt(omega2[1]))


def observed_orders(arm, theta0, motor, steps, rho, seconds):
    """log2 of the ratio of successive differences max |theta(h) - theta(h/2)| (0.02 s grid)."""
    runs = []
    for h in steps:
        s = dy.Settings("generalized_alpha", h, int(round(0.02 / h)), rho_inf=rho, newton_tol=1e-12)
        carry, theta, _ = rollout(arm, theta0, motor, s, int(round(seconds / 0.02)))
        assert int(carry.failure) == 0
        runs.append(theta)
    diffs = np.array([np.abs(a - b).max() for a, b in zip(runs, runs[1:], strict=False)])
    return diffs, np.log2(diffs[:-1] / diffs[1:])


@pytest.mark.slow  # 4 compiles (~8 min on the loaded 2-core CPU)
def test_second_order_convergence(arm2):
    """Frictionless arm released along its two lowest modes, rho_inf = 0.8, 0.2 s at h = 4, 2,
    1, 0.5 ms: successive differences fall ~4x per halving. Measured orders 2.34 and 1.65
    (mean 2.0; the nonlinearity puts a little energy into the unresolved cable modes, which
    blurs the second ratio): each above 1.5 and the mean within 2 +- 0.3 tells order 2 from 1.
    The former version released a segment kick, whose stiff modes (omega_max = 4200 rad/s,
    omega h = 2 - 17) no tested step resolves: its differences did not fall at all."""
    theta0, motor, omega = low_mode_release(frictionless(arm2), np.random.default_rng(3), 0.3)
    assert omega * 4e-3 < 0.25
    diffs, orders = observed_orders(
        frictionless(arm2), theta0, motor, (4e-3, 2e-3, 1e-3, 5e-4), 0.8, 0.2
    )
    assert diffs[0] > 1e-7
    assert np.all(orders > 1.5) and abs(orders.mean() - 2.0) < 0.3, (diffs, orders)


def test_newton_failure_is_reported_with_its_time(arm2, rng):
    theta0, motor, _ = released(arm2, rng, 0.3, 0.0)
    s = dy.Settings("generalized_alpha", 2e-3, 5, newton_max_iter=1, newton_tol=1e-15)
    carry, _, _ = rollout(arm2, theta0, motor, s, 4)
    assert dy.FAILURES[int(carry.failure)] == "Newton did not converge"
    assert np.isfinite(float(carry.failure_time))


def test_predictor_continues_the_alternating_accelerations_and_commit_shifts_them(arm2):
    """The Newton start ``q_dd_n + rho_inf (q_dd_(n-1) - q_dd_n)`` (rho_inf = 1: the step
    before's); a committed step moves its start's end acceleration into
    previous_acceleration, a failed one holds both."""
    q, before = jnp.array([1.0, -2.0]), jnp.array([-1.0, 4.0])
    carry = ig.AlphaCarry(*(jnp.zeros(()),) * 5, q, q, jnp.zeros(()), 0, before, None)
    for rho in (1.0, 0.8, 0.0):
        s = dy.Settings("generalized_alpha", 2e-3, 5, rho_inf=rho)
        np.testing.assert_allclose(ig.predictor(carry, s), q + rho * (before - q), rtol=1e-15)
    s = dy.Settings("generalized_alpha", 2e-3, 5)
    new = jnp.array([3.0, 5.0])
    ok = (jnp.full(2, 0.01), jnp.zeros(2), new, new, jnp.zeros(()), 3, jnp.asarray(True), 0.0, None)
    moved = ig.commit(carry, 0.0, ok, s)
    np.testing.assert_array_equal(moved.acceleration, new)
    np.testing.assert_array_equal(moved.previous_acceleration, q)
    bad = ok[:6] + (jnp.asarray(False),) + ok[7:]  # Newton did not converge: held
    held = ig.commit(carry, 0.0, bad, s)
    np.testing.assert_array_equal(held.acceleration, q)
    np.testing.assert_array_equal(held.previous_acceleration, before)


@pytest.mark.slow  # two compiles of a sticking-law rollout: ~70 s of the default run
def test_the_rollout_does_not_move_with_the_newton_start(arm2, monkeypatch):
    """50 steps of a bend under the sticking law, Newton started at the predictor and at
    q_dd_n: every step is the root to newton_tol (1e-10 rad) either way, so the angles agree
    to 1e-8 rad (measured: ~2e-9 over 200 steps)."""
    bent = np.deg2rad([[10.0, 6.0], [-8.0, 5.0]])
    plan = plan_trajectory(arm2, [Waypoint(0.0, 0 * bent), Waypoint(0.2, bent, leg="joint")])
    s = dy.Settings("generalized_alpha", 2e-3, 5, friction_law="stick_slip", newton_tol=1e-10)
    model = ig.cable_force_model(arm2, plan.time, plan.motor, "stick_slip")

    def angles():
        carry = ig.initial_carry(arm2, model, plan.joint_angles[0], None, s)
        final, (theta, _, _) = jax.jit(lambda c: ig.advance(arm2, model, c, 10, s))(carry)
        assert int(final.failure) == 0
        return np.asarray(theta)

    default = angles()
    monkeypatch.setattr(ig, "predictor", lambda carry, settings: carry.acceleration)
    last = angles()
    assert np.abs(default - plan.joint_angles[0]).max() > 1e-2  # it moved
    np.testing.assert_allclose(default, last, rtol=0, atol=1e-8)


@pytest.mark.slow  # the paper arm, two compiles and 0.6 s of the trajectory each: ~1 minute
def test_the_predictor_saves_newton_evaluations_on_the_paper_trajectory(monkeypatch):
    """The paper trajectory (sticking law, 2 ms): the end accelerations alternate from step
    to step, so Newton started at the predictor needs fewer evaluations and refactorings than
    from q_dd_n (measured over 20 s: 4.43 against 5.21 and 1.26 against 1.64 per step), and
    the rollouts agree to 1e-7 rad."""
    from sccm_jax.config.scenario import load_scenario
    from sccm_jax.sim import asynchronous as asy

    scenario = load_scenario(ROOT / "sccm_jax" / "configs" / "scenarios" / "paper_trajectory.toml")
    arm = scenario.arm_for(sj.load_arm(PAPER))
    plan = dy.plan_scenario(arm, scenario)
    s = dataclasses.replace(scenario.settings, newton_max_iter=60)
    model = dy.cable_force_model(arm, plan.time, plan.motor, s)

    def run():
        carry = ig.initial_carry(arm, model, plan.joint_angles[0], None, s)
        final, (theta, _, _), counts = jax.jit(lambda c: asy.advance_counted(arm, model, c, 60, s))(
            carry
        )
        assert int(final.failure) == 0
        return np.asarray(theta), int(counts.ticks), int(counts.rounds)

    theta, ticks, rounds = run()
    monkeypatch.setattr(ig, "predictor", lambda carry, settings: carry.acceleration)
    theta_last, ticks_last, rounds_last = run()
    np.testing.assert_allclose(theta, theta_last, rtol=0, atol=1e-7)
    assert ticks < 0.95 * ticks_last and rounds < rounds_last, (
        ticks,
        ticks_last,
        rounds,
        rounds_last,
    )


@pytest.mark.slow  # reverse mode through 40 steps: 616 s at load 18 (session 5)
def test_gradients_through_a_stick_slip_rollout_match_finite_differences(arm2):
    """d(tracking loss)/d(pretension, mu, motor knot) through 40 ms of the stick-slip law."""
    bent = np.deg2rad([[8.0, 5.0], [-6.0, 4.0]])
    plan = plan_trajectory(arm2, [Waypoint(0.0, bent), Waypoint(0.3, 1.5 * bent, leg="joint")])
    settings = dy.Settings(
        "generalized_alpha", 1e-3, 5, friction_law="stick_slip", newton_tol=1e-12
    )
    n = 8
    bump = jnp.zeros_like(plan.motor).at[2:5, 1].set(1.0)
    times = settings.output_dt * jnp.arange(1, n + 1)
    target = jax.vmap(lambda t: motor_at(plan.time, plan.joint_angles, t))(times)

    def loss(params):
        pretension, mu, shift = params
        arm = arm2.replace(cable_pretension=jnp.full(arm2.n_cables, pretension), hole_mu=mu)
        _, (theta, _) = dy.motor_rollout(
            arm,
            plan.time,
            plan.motor + shift * bump,
            plan.joint_angles[0] + 1e-3,
            None,
            n,
            settings,
        )
        return jnp.sum((theta - target) ** 2) * 1e6

    x = jnp.array([30.0, 0.309, 2e-4])
    grad = np.asarray(jax.jit(jax.grad(loss))(x))
    f = jax.jit(loss)
    fd = []
    for i, e in enumerate([1e-4, 1e-5, 1e-7]):
        d = np.zeros(3)
        d[i] = e
        fd.append((float(f(x + d)) - float(f(x - d))) / (2 * e))
    assert np.all(np.abs(grad) > 1e-6)
    np.testing.assert_allclose(grad, fd, rtol=1e-3)


def hold_run(arm, seconds):
    bent = np.deg2rad([[12.0, 0.0], [0.0, 0.0]])
    plan = plan_trajectory(arm, [Waypoint(0.0, np.zeros((2, 2))), Waypoint(1.0, bent, leg="joint")])
    s = dy.Settings("generalized_alpha", 2e-3, 5, jacobian_every=5, friction_law="stick_slip")
    sim = dy.simulate_plan(arm, plan, s, end_time=1.0 + seconds)
    return sim


@pytest.mark.slow  # long stick-slip rollouts (docs/dynamics.md, speed of the cable-elastic law)
@pytest.mark.parametrize("seconds", [10.0, 4.0])
def test_sticking_friction_holds_the_pose(arm2, seconds):
    """Bend one segment in 1 s with mu = 0.309, then the motors stop. After the stop
    transient (1 s), the pose drifts by < 1e-6 rad for the rest of the run; with mu = 0 the arm
    keeps moving (its vibration decays only through the linkage damping) and ends elsewhere."""
    held = hold_run(arm2, seconds)
    free = hold_run(arm2.replace(hole_mu=jnp.zeros(())), seconds)
    k = np.searchsorted(held.time, 2.0)
    drift = np.abs(held.theta[k:] - held.theta[-1]).max()
    assert drift < 1e-6
    assert np.abs(free.theta[k:] - free.theta[-1]).max() > 1e-5
    assert np.abs(held.theta[-1] - free.theta[-1]).max() > 1e-5  # friction holds it elsewhere


@pytest.mark.slow  # 1.5 s of the paper arm's sticking-law rollout, twice: ~2 minutes
def test_hinge_retry_completes_the_steps_plain_newton_cycles_on(monkeypatch):
    """The paper trajectory with a 27 N pretension (shipped scenario: sticking law,
    elasto-plastic holes, 2 ms): Newton 2-cycles at 1.320 s (holes of nearly straight joints
    jump between their bounds) under the plain retry of a failed step; the retry on the hinge
    force (`stick_slip.hinge_forces`) completes it (docs/dynamics.md, session 7)."""
    import dataclasses

    from sccm_jax.config.scenario import load_scenario

    arm = sj.load_arm("configs/paper.toml")
    scenario = load_scenario("configs/scenarios/paper_trajectory.toml")
    arm = scenario.arm_for(arm)
    plan = dy.plan_scenario(arm, scenario)  # planned for 30 N, run at 27 N
    arm = arm.replace(cable_pretension=jnp.full(arm.n_cables, 27.0))
    s = dataclasses.replace(scenario.settings, output_every=10, jacobian_every=10)
    n = int(round(1.5 / s.output_dt))
    kept = ig.cable_force_model

    def run():
        carry, _ = jax.jit(
            lambda a: dy.motor_rollout(a, plan.time, plan.motor, plan.joint_angles[0], None, n, s)
        )(arm)
        return int(carry.failure), float(carry.failure_time)

    assert run() == (0, float("inf"))
    # the same rollout without the hinge and without the split-step guess (its last solve then
    # starts from the predictor again): the plain retry alone. (With the split-step guess this
    # step can complete or not by the rounding of the chain's products: it did not in session
    # 10, it does since session 11.)
    monkeypatch.setattr(ig, "cable_force_model", lambda *a, **k: kept(*a, **k)._replace(hinge=None))
    monkeypatch.setattr(ig, "_split_guess", lambda *a: (ig.predictor(a[2], a[4]), jnp.asarray(0)))
    failure, when = run()
    assert dy.FAILURES[failure] == "Newton did not converge"
    assert when == pytest.approx(1.32, abs=0.01)


def test_evaluated_returns_the_known_value_with_the_function_derivatives():
    """`integrators._evaluated` (the step's state without an evaluation after the loop): the
    value passed in, not fn's (a stand-in value shows which one comes back), and fn's
    derivatives in forward and reverse mode, including those of what fn closes over."""
    scale = jnp.asarray(3.0)

    def outer(x, s):
        fn = lambda y: (jnp.sin(s * y), s * y**2)  # noqa: E731  closes over s
        value = jax.tree.map(lambda a: a + 1.0, jax.lax.stop_gradient(fn(x)))
        got = ig._evaluated(fn, value, x)
        return got[0].sum() + got[1].sum()

    x = jnp.asarray([0.2, -0.7])
    plain = float(jnp.sum(jnp.sin(scale * x) + scale * x**2))
    assert float(outer(x, scale)) == pytest.approx(plain + 4.0, abs=1e-14)  # the value passed
    want_x = scale * jnp.cos(scale * x) + 2 * scale * x
    want_s = jnp.sum(x * jnp.cos(scale * x) + x**2)
    grad_x, grad_s = jax.grad(outer, argnums=(0, 1))(x, scale)
    np.testing.assert_allclose(grad_x, want_x, rtol=1e-14)
    np.testing.assert_allclose(grad_s, want_s, rtol=1e-14)
    _, tangent = jax.jvp(outer, (x, scale), (jnp.ones(2), jnp.asarray(0.5)))
    np.testing.assert_allclose(tangent, jnp.sum(want_x) + 0.5 * want_s, rtol=1e-14)


@pytest.mark.slow  # three compiled steps of the 2 x 2 arm: ~2 minutes
def test_split_guess_is_two_half_steps_and_lands_on_the_full_step(arm2):
    """`integrators._split_guess` (the last try of a failed step): its end acceleration gives
    the angles of two `step`s of h / 2 (to rounding), and those lie within the two schemes'
    difference of the full step's own root, in the middle of a bend: under 1 % of the step's
    angle change (measured: 7.9e-6 rad; the sticking law is of first order in h,
    docs/dynamics.md)."""
    bent = np.deg2rad([[10.0, 6.0], [-8.0, 5.0]])
    plan = plan_trajectory(arm2, [Waypoint(0.0, 0 * bent), Waypoint(0.2, bent, leg="joint")])
    s = dy.Settings("generalized_alpha", 2e-3, 5, friction_law="stick_slip", newton_tol=1e-11)
    half = dataclasses.replace(s, time_step=1e-3, output_every=1)
    model = ig.cable_force_model(arm2, plan.time, plan.motor, "stick_slip")
    coef = ig.coefficients(s.rho_inf)

    @jax.jit
    def run():
        carry = ig.initial_carry(arm2, model, plan.joint_angles[0], None, s)
        carry, _ = ig.advance(arm2, model, carry, 8, s)  # 80 ms into the bend
        t = carry.step * s.time_step
        root = ig.step(arm2, model, carry, t, s, carry.lu, True)[2]
        guess, _ = ig._split_guess(arm2, model, carry, t, s, carry.lu)
        halves = carry
        for k in range(2):
            tk = t + k * half.time_step
            result = ig.step(arm2, model, halves, tk, half, halves.lu, True)
            halves = ig.commit(halves, tk, result, half)
        end = [ig._kinematics(carry, q, s.time_step, coef)[0] for q in (root, guess)]
        return end, halves.theta, halves.failure, carry.theta

    (full, guessed), halves, failure, start = run()
    assert int(failure) == 0
    np.testing.assert_allclose(guessed, halves, rtol=0, atol=1e-12)
    gap = float(jnp.max(jnp.abs(guessed - full)))
    assert 0 < gap < 1e-2 * float(jnp.max(jnp.abs(full - start))), gap


@pytest.mark.slow  # the paper arm, 1.32 s of the trajectory: ~2 minutes
def test_the_split_guess_completes_a_step_every_solve_from_the_predictor_fails():
    """The paper trajectory at pretension 27.01 N (sticking law, 2 ms, 60 evaluations a solve)
    stopped at 1.320 s after the plain and the hinge retry (docs/dynamics.md, session 9): that
    step now takes more than three solves' budget and converges, from the guess of two half
    steps."""
    from sccm_jax.config.scenario import load_scenario

    scenario = load_scenario(ROOT / "sccm_jax" / "configs" / "scenarios" / "paper_trajectory.toml")
    arm = scenario.arm_for(sj.load_arm(PAPER))
    arm = arm.replace(cable_pretension=jnp.full(arm.n_cables, 27.01))
    plan = dy.plan_scenario(arm, scenario)
    s = dataclasses.replace(scenario.settings, output_every=1, newton_max_iter=60)
    model = dy.cable_force_model(arm, plan.time, plan.motor, s)

    @jax.jit
    def run():
        carry = ig.initial_carry(arm, model, plan.joint_angles[0], None, s)
        carry, _ = ig.advance(arm, model, carry, 659, s)
        out = ig.step(arm, model, carry, carry.step * s.time_step, s, carry.lu, False)
        return carry.failure, out[5], out[6]

    failure, evaluations, converged = run()
    assert int(failure) == 0 and bool(converged)
    assert int(evaluations) > 3 * s.newton_max_iter


def test_stateless_model_of_a_cable_force_keeps_its_closed_form_jacobians(arm2):
    """`stateless` of a `linear_implicit.CableForce` (what `rollout.advance` gives
    generalized-alpha for the regularized law) takes the force's own K and D; a plain
    function gets none (forward mode in `iteration_matrix`)."""
    from sccm_jax.sim.linear_implicit import cable_force_fn

    motor = jnp.zeros((2, arm2.n_cables))
    cable = cable_force_fn(arm2, jnp.array([0.0, 1.0]), motor)
    theta, theta_dot = jnp.full(2 * arm2.n_joints, 0.02), jnp.full(2 * arm2.n_joints, 1e-3)
    model = ig.stateless(cable)
    got = model.jacobians(theta, theta_dot, 0.5, model.initial(theta, 0.0))
    for a, b in zip(got, cable.jacobians(theta, theta_dot, 0.5), strict=True):
        np.testing.assert_array_equal(a, b)
    assert ig.stateless(lambda th, td, t: -th).jacobians is None
