"""Sticking capstan friction (Eq. 30, model.stick_slip): bounds, sticking, sliding, tangent."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict

import sccm_jax as sj
from sccm_jax.errors import InputError
from sccm_jax.model import friction
from sccm_jax.model import stick_slip as ss
from sccm_jax.model.kinematics import crossing_lengths
from sccm_jax.sim import rollout as dy
from sccm_jax.sim.planning import Waypoint, motor_at, plan_trajectory

forces = jax.jit(ss.stick_slip_forces, static_argnames="law")
update = jax.jit(ss.update, static_argnames="law")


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


@pytest.mark.parametrize("law", ss.HOLE_LAWS)
@pytest.mark.parametrize("move", [1e-9, 1e-2])
def test_consistent_tangent_matches_finite_differences(small_arm, rng, move, law):
    """d tau / d theta through the return mapping, sticking (1 nrad) and sliding (10 mrad)."""
    arm = small_arm
    theta, motor, state = bent_state(arm, rng)
    at = theta + move * jnp.asarray(rng.normal(size=theta.shape))
    v = jnp.zeros_like(theta)

    def tau(th):
        return ss.stick_slip_forces(arm, th, v, motor, state, law=law)[0]

    jac = jax.jit(jax.jacfwd(tau))(at)
    d = jnp.asarray(rng.normal(size=theta.shape))
    eps = 1e-10 if move < 1e-6 else 1e-8  # stay on one side of the kinks
    fd = (jax.jit(tau)(at + eps * d) - jax.jit(tau)(at - eps * d)) / (2 * eps)
    np.testing.assert_allclose(jac @ d, fd, rtol=1e-4, atol=1e-6 * float(jnp.abs(fd).max()))


def test_dahl_update_with_a_presliding_length_is_the_closed_form(one_joint_arm):
    """One hole per cable: after a slide w the state is ``q* + (q_n - q*) exp(-|w| / s)``,
    s = sigma + mu eta / lambda (sigma in series with the cable's own elasticity); sigma = 0
    is the cable-elastic law, and a larger sigma leaves the hole further from its bound."""
    arm = one_joint_arm
    theta0 = jnp.array([0.3, 0.0])
    motor = sj.cable_lengths(arm, theta0) - sj.cable_lengths(arm, 0 * theta0)
    state = ss.relaxed_state(arm, theta0, motor)
    moved = theta0 + jnp.array([2e-4, 0.0])
    p = ss.pieces(arm)
    crossing = np.asarray(crossing_lengths(arm, moved))
    t0 = ss.relaxed_state(arm, moved, motor).motor_tension
    slide = np.asarray(friction.hole_shortening(arm, crossing - state.crossing))
    slide = slide + np.asarray(
        ss._beyond_compliance(arm, p) * (t0 - state.motor_tension)[:, None, None]
    )
    lam = np.asarray(ss.presliding_stiffness(arm, state, p))
    bound = float(arm.hole_mu) * np.asarray(friction.hole_wrap_angles(arm, moved))
    hole = np.asarray(friction.hole_mask(arm))
    slide, lam, bound = slide[hole], lam[hole], bound[hole]
    target = np.where(slide >= 0, bound, -bound)
    uses = []
    for sigma in (0.0, 1e-5, 1e-4):
        q = np.asarray(update(arm, moved, motor, state, sigma, law="dahl").q)[hole]
        expect = target * (1 - np.exp(-np.abs(slide) / (sigma + bound / lam)))
        np.testing.assert_allclose(q, expect, rtol=1e-10, atol=1e-15)
        uses.append(np.abs(q).sum())
    assert uses[0] > uses[1] > uses[2] > 0


def test_elastoplastic_hole_law_is_elastic_inside_and_clipped_at_the_bound():
    """Elementwise: inside the band q = q_n + lambda w exactly (sigma = 0), the stiffness mu eta /
    s with a presliding length sigma (Dahl's initial slope); a slide and its reverse give q_n
    back to rounding (Dahl's law moves it by ~ -2 q a / s per cycle); past the bound the return
    mapping puts q on +-mu eta, and the slope there is 0 in w, 1 in mu eta (the tangent)."""
    q_n = jnp.array([0.0, 0.01, -0.015, 0.019])
    bound, lam = jnp.full(4, 0.02), jnp.array([2e5, 1e5, 3e5, 5e4])
    a = 1e-8  # slide [m]: lambda a = 0.5e-3 .. 3e-3, inside the band
    out = ss.hole_law(q_n, jnp.full(4, a), bound, lam, 0.0, "elastoplastic")
    np.testing.assert_allclose(out, q_n + lam * a, rtol=1e-14, atol=0)
    sigma = 1e-6
    stiff = ss.hole_law(q_n, jnp.full(4, a), bound, lam, sigma, "elastoplastic") - q_n
    np.testing.assert_allclose(stiff / a, bound / (sigma + bound / lam), rtol=1e-9)
    for law, moved in (("elastoplastic", False), ("dahl", True)):
        q = q_n
        for _ in range(10):
            q = ss.hole_law(q, jnp.full(4, a), bound, lam, 0.0, law)
            q = ss.hole_law(q, jnp.full(4, -a), bound, lam, 0.0, law)
        change = np.abs(np.asarray(q - q_n))
        if moved:  # Dahl: the loaded holes relax towards 0, by > 10 % of one excursion a cycle
            assert np.all(change[1:] > np.asarray(lam * a)[1:])
        else:
            assert change.max() < 1e-16
    far = jnp.array([1e-5, -1e-5, 1e-5, -1e-5])
    q, dq_dw = jax.jvp(
        lambda w: ss.hole_law(q_n, w, bound, lam, 0.0, "elastoplastic"), (far,), (jnp.ones(4),)
    )
    np.testing.assert_array_equal(q, jnp.sign(far) * bound)
    np.testing.assert_array_equal(dq_dw, 0.0)
    dq_db = jax.jvp(
        lambda b: ss.hole_law(q_n, far, b, lam, 0.0, "elastoplastic"), (bound,), (jnp.ones(4),)
    )[1]
    np.testing.assert_array_equal(dq_db, jnp.sign(far))
    np.testing.assert_allclose(  # finite differences of the update inside the band
        (
            ss.hole_law(q_n, jnp.full(4, a + 1e-12), bound, lam, 0.0, "elastoplastic")
            - ss.hole_law(q_n, jnp.full(4, a - 1e-12), bound, lam, 0.0, "elastoplastic")
        )
        / 2e-12,
        lam,
        rtol=1e-6,
    )


def test_breakaway_share_makes_the_elastoplastic_law_elastic_below_z_dahl_beyond():
    """Breakaway share z = 0.5: from q = 0, the slide reaches z mu eta elastically (slope
    lambda), then ``q = mu eta - (1 - z) mu eta exp(-u_rest / ((1 - z) mu eta / lambda))``
    (slope continuous at z mu eta); unloading from there is elastic (slope lambda); z = 1 is
    the pure return mapping."""
    z, bound, lam = 0.5, jnp.array(0.02), jnp.array(1e5)
    to_start = z * bound / lam  # slide [m] that reaches z mu eta
    for extra in (0.0, 0.3 * to_start, 3 * to_start):
        q = ss.hole_law(0.0, to_start + extra, bound, lam, 0.0, "elastoplastic", z)
        expect = bound - (1 - z) * bound * np.exp(-extra / ((1 - z) * bound / lam))
        np.testing.assert_allclose(q, expect, rtol=1e-12)

    def law(w, q_n=0.0):
        return ss.hole_law(q_n, w, bound, lam, 0.0, "elastoplastic", z)

    eps = 1e-6 * to_start
    for w in (to_start - eps, to_start + eps):  # C1 at the breakaway point
        np.testing.assert_allclose(jax.grad(law)(w), lam, rtol=1e-5)
    loaded = law(2 * to_start)
    assert z * bound < loaded < bound
    np.testing.assert_allclose(jax.grad(law)(-1e-9, loaded), lam, rtol=1e-12)  # unloading
    clipped = ss.hole_law(0.0, 2 * to_start, bound, lam, 0.0, "elastoplastic", 1.0)
    np.testing.assert_allclose(clipped, bound, rtol=0, atol=0)


def test_hinge_force_keeps_jumping_holes_on_their_elastic_line(small_arm, rng):
    """`stick_slip.hinge_forces` (the Newton device of the retry in `integrators.step`): with no
    hole kept it is the elasto-plastic force, and its classes are those of the return mapping
    (+-1 on a bound, 0 inside); a hole whose class changed sign is kept on its elastic line
    (the force changes where that line lies beyond the bound), and a kept hole that stays
    beyond the same bound is let go."""
    arm = small_arm
    theta, motor, state = bent_state(arm, rng)
    theta_dot = jnp.asarray(rng.normal(0.0, 0.1, theta.shape))
    moved = theta + jnp.asarray(rng.normal(0.0, 1e-3, theta.shape))
    hinge = jax.jit(ss.hinge_forces)
    none = jnp.zeros(state.q.shape, bool)
    zero = jnp.zeros(state.q.shape, jnp.int8)
    tau, classes, kept, hinge_state = hinge(arm, moved, theta_dot, motor, state, none, zero)
    expect, new = forces(arm, moved, theta_dot, motor, state, law="elastoplastic")
    np.testing.assert_allclose(tau, expect, rtol=1e-13, atol=1e-13)
    for got, want in zip(hinge_state, new, strict=True):  # no hole kept: the law's own state
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
    assert not bool(jnp.any(kept))
    bound = arm.hole_mu * friction.hole_wrap_angles(arm, moved)
    real = np.asarray(friction.hole_mask(arm) & (bound > 0))
    on = np.isclose(np.abs(np.asarray(new.q)), np.asarray(bound), rtol=1e-12) & real
    c = np.asarray(classes)
    assert on.sum() > 0
    np.testing.assert_array_equal(c[on], np.sign(np.asarray(new.q))[on])
    np.testing.assert_array_equal(c[~on], 0)
    tiny = theta + 1e-9  # every hole sticks: inside its band, class 0
    tau_t, classes_t, _, _ = hinge(arm, tiny, theta_dot, motor, state, none, zero)
    np.testing.assert_allclose(
        tau_t, forces(arm, tiny, theta_dot, motor, state, law="elastoplastic")[0], atol=1e-13
    )
    assert not bool(jnp.any(classes_t != 0))
    # the holes on a bound "jumped" from the other one: kept on their line, beyond the bound
    tau_j, _, kept_j, _ = hinge(arm, moved, theta_dot, motor, state, none, -classes)
    np.testing.assert_array_equal(np.asarray(kept_j), on)
    assert float(jnp.max(jnp.abs(tau_j - expect))) > 1e-6
    # the same with the flag unset (the plain retry): no hole kept, the law's own force
    off = (none, -classes, 0.0, None, False)
    tau_o, _, kept_o, _ = hinge(arm, moved, theta_dot, motor, state, *off)
    assert not bool(jnp.any(kept_o))
    np.testing.assert_allclose(tau_o, expect, rtol=1e-13, atol=1e-13)
    # kept, and beyond the same bound as before: let go
    _, _, kept_s, _ = hinge(arm, moved, theta_dot, motor, state, jnp.asarray(on), classes)
    assert not bool(jnp.any(kept_s))


def test_vibration_inside_the_band_ratchets_dahl_holes_not_elastoplastic_ones(small_arm, rng):
    """`update` on the arm: holes loaded inside their band (a 3 nrad move from the relaxed
    state), then 10 cycles of 1 prad about that pose. Elasto-plastic: every hole back to
    1e-3 of one excursion (measured 4e-5; second order: lambda follows the committed
    tensions); Dahl: the holes move by more than one excursion (first order, measured 9x)."""
    arm = small_arm
    theta, motor, start = bent_state(arm, rng, scale=0.05)
    d = jnp.asarray(rng.normal(size=theta.shape))
    bound = np.asarray(arm.hole_mu * friction.hole_wrap_angles(arm, theta))
    theta = theta + 3e-9 * d
    for law in ss.HOLE_LAWS:
        base = update(arm, theta, motor, start, law=law)
        use = np.abs(np.asarray(base.q)) / np.where(bound > 0, bound, np.inf)
        inside = np.asarray(friction.hole_mask(arm)) & (use > 0.1) & (use < 0.95)
        assert inside.sum() >= 4
        excursion = np.abs(np.asarray(update(arm, theta + 1e-12 * d, motor, base, law=law).q))
        excursion = np.abs(excursion - np.abs(np.asarray(base.q)))[inside].max()
        state = base
        for _ in range(10):
            state = update(arm, theta + 1e-12 * d, motor, state, law=law)
            state = update(arm, theta, motor, state, law=law)
        change = np.abs(np.asarray(state.q - base.q))[inside].max()
        if law == "elastoplastic":
            assert change < 1e-3 * excursion, (change, excursion)
        else:
            assert change > excursion, (change, excursion)


def test_hole_law_must_be_a_known_name_and_the_breakaway_a_share():
    with pytest.raises(InputError, match="hole_law"):
        dy.Settings("generalized_alpha", friction_law="stick_slip", hole_law="coulomb")
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(InputError, match="breakaway"):
            dy.Settings("generalized_alpha", friction_law="stick_slip", breakaway=bad)


@pytest.mark.parametrize("bad", [-1e-6, float("nan"), float("inf")])
def test_presliding_length_must_be_a_length(bad):
    with pytest.raises(InputError, match="presliding_length"):
        dy.Settings("generalized_alpha", presliding_length=bad)


@pytest.fixture(scope="module")
def arm2():
    return sj.arm_from_dict(small_dict(2, 2), source="small")


def hold(
    arm,
    seconds,
    bend_s=0.5,
    presliding_length=0.0,
    h=2e-3,
    newton_tol=1e-9,
    hole_law="dahl",
    breakaway=1.0,
):
    """Bend segment 0 by 12 deg in `bend_s` (the motors follow the plan), then the motors stop;
    simulated for `seconds` after the stop (stick_slip with the hole law `hole_law`,
    generalized-alpha, step h [s], samples every 10 ms, Jacobian refresh every 50 ms)."""
    bent = np.deg2rad([[12.0, 0.0], [0.0, 0.0]])
    wps = [Waypoint(0.0, np.zeros((2, 2))), Waypoint(bend_s, bent, leg="joint")]
    plan = plan_trajectory(arm, wps)
    s = dy.Settings(
        "generalized_alpha",
        h,
        round(1e-2 / h),
        round(5e-2 / h),
        friction_law="stick_slip",
        presliding_length=presliding_length,
        newton_tol=newton_tol,
        hole_law=hole_law,
        breakaway=breakaway,
    )
    return dy.simulate_plan(arm, plan, s, end_time=bend_s + seconds)


def drift_after(sim, t):
    k = np.searchsorted(sim.time, t)
    return np.abs(sim.theta[k:] - sim.theta[-1]).max()


@pytest.fixture(scope="module")
def held_and_free(arm2):
    return hold(arm2, 2.0), hold(arm2.replace(hole_mu=jnp.zeros(())), 2.0)


@pytest.mark.slow  # two generalized-alpha rollouts of 2.5 s (minutes on the loaded 2 cores)
def test_friction_holds_the_pose_after_the_motors_stop(held_and_free):
    """mu = 0.309, cable-elastic law (sigma = 0): from 1 s after the stop to the end (1 s) the
    joints drift by < 1e-6 rad (measured 7.6e-7 over 1.5-5.5 s of a longer run); mu = 0 (same
    law, same settings) still moves by more and ends at another pose."""
    held, free = held_and_free
    assert held.failure == "none" and free.failure == "none"
    assert drift_after(held, 1.5) < 1e-6
    assert drift_after(free, 1.5) > 10 * max(drift_after(held, 1.5), 1e-9)
    assert np.abs(held.theta[-1] - free.theta[-1]).max() > 1e-5


@pytest.mark.slow  # 10 s of holding, one rollout each (1-3 min on the loaded 2 cores)
@pytest.mark.parametrize(
    "h",
    [
        2e-3,
        1e-3,
        pytest.param(
            5e-4,
            marks=pytest.mark.xfail(
                reason="session 5: 1.46e-6 rad at h = 0.5 ms (a 1.1e-6 rad slip at 9.1-9.35 s)",
                strict=True,
            ),
        ),
    ],
)
def test_friction_holds_the_pose_for_10_s(arm2, h):
    """The issue's criterion: joint drift over 10 s after the stop transient (1 s) < 1e-6 rad,
    Newton to 1e-12 rad (at the default 1e-9 the unconverged corrections keep the arm
    vibrating: 1.35e-6 rad at 2 ms, 4.8e-6 rad at 1 ms). Measured 9.1e-7 (2 ms), 4.9e-7 (1 ms),
    1.46e-6 rad (0.5 ms): the drift is a creep of the hole states under the residual vibration
    (Dahl's law), its size not converged in h (docs/dynamics.md, session 5)."""
    held = hold(arm2, 11.0, h=h, newton_tol=1e-12)
    assert held.failure == "none"
    assert drift_after(held, 1.5) < 1e-6


@pytest.fixture(scope="module")
def elastoplastic_hold(arm2):
    """10 s holds of the elasto-plastic hole law at the default newton_tol, one per (h,
    breakaway) asked for, shared by the tests below."""
    runs = {}

    def get(h, breakaway=1.0):
        if (h, breakaway) not in runs:
            runs[h, breakaway] = hold(
                arm2, 11.0, h=h, hole_law="elastoplastic", breakaway=breakaway
            )
        return runs[h, breakaway]

    return get


@pytest.mark.slow  # 10 s of holding, one rollout each (0.5-1 min on the 2 cores)
@pytest.mark.parametrize(
    "h, breakaway",
    [
        (2e-3, 1.0),
        (1e-3, 1.0),
        (5e-4, 1.0),
    ],
)
def test_elastoplastic_law_holds_the_pose_for_10_s(elastoplastic_hold, h, breakaway):
    """The issue's criterion with the elasto-plastic hole law at the default newton_tol 1e-9:
    drift over 1.5-11.5 s < 1e-6 rad. Measured 6.1e-8 (1 ms), 7.2e-8 rad (0.5 ms) with the
    pure return mapping, 7.9e-8 rad (2 ms) with `integrators.step`'s retry of a failed step
    (without it Newton 2-cycles at 0.342 s); 6.1e-8, 7.3e-8 at 1e-12 (converged in the
    tolerance); Dahl's law: 1.36e-6, 5.2e-6, 3.2e-5 rad at 2, 1, 0.5 ms (docs/dynamics.md,
    session 6): what is left is the amplitude of the residual 46 Hz vibration, not a creep.
    At 2 ms a breakaway share 0.5 runs (3.6e-7 rad) but creeps above it (1.27e-6 rad at
    0.5 ms): not tested."""
    held = elastoplastic_hold(h, breakaway)
    assert held.failure == "none"
    assert drift_after(held, 1.5) < 1e-6


def check_bound_use(arm, held):
    """Share of the capstan bound in use on every cable, ln(motor / anchor) / (mu sum eta):
    1 on the pulling cable during the bend (to 1e-6), within [-1, 1] everywhere after the stop
    (0.6 s on), and the pulling cable off its bound at the end."""
    wrap = np.asarray(jax.jit(jax.vmap(lambda th: friction.hole_wrap_angles(arm, th)))(held.theta))
    bound = float(arm.hole_mu) * wrap.sum(axis=(2, 3))  # (T, W)
    use = np.log(held.motor_tension / held.anchor_tension) / np.where(bound > 0, bound, np.inf)
    mid = np.searchsorted(held.time, 0.25)
    pulled = int(np.argmax(-held.motor[mid]))  # the cable reeled in most
    assert abs(use[mid, pulled] - 1.0) < 1e-6
    assert np.all(np.abs(use[held.time > 0.6]) <= 1.0 + 1e-12)
    assert use[-1, pulled] < 1.0 - 1e-3, use[-1, pulled]


@pytest.mark.slow  # shares the 1 ms holding rollout
def test_elastoplastic_tension_ratio_on_the_bound_while_sliding_inside_while_holding(
    arm2, elastoplastic_hold
):
    """As `test_tension_ratio_on_the_bound_while_sliding_inside_while_holding` for the
    elasto-plastic law (1 ms): motor/anchor = e^(mu sum eta) on the pulling cable during the
    bend (to 1e-6 of the exponent), every cable within the bounds after the stop and the
    pulling one off its bound."""
    check_bound_use(arm2, elastoplastic_hold(1e-3))


@pytest.mark.slow  # three 10 s rollouts
def test_holding_drift_converges_in_the_newton_tolerance(arm2):
    """2 ms: the drift over 1.5-11.5 s moves by < 1e-8 rad from newton_tol 1e-11 to 1e-12
    (measured 9.118e-7, 9.133e-7 rad) and is larger at the default 1e-9 (1.35e-6 rad)."""
    drift = {
        tol: drift_after(hold(arm2, 11.0, newton_tol=tol), 1.5) for tol in (1e-9, 1e-11, 1e-12)
    }
    assert abs(drift[1e-11] - drift[1e-12]) < 1e-8
    assert drift[1e-9] > drift[1e-12] + 1e-7


@pytest.mark.slow  # two generalized-alpha compiles
@pytest.mark.parametrize("hole_law", ss.HOLE_LAWS)
def test_frictionless_stick_slip_relaxes_like_the_regularized_arm(arm2, hole_law):
    """mu = 0: the stick_slip law is the frictionless network (either hole law: every bound is
    0), so the rollout equals the one of the regularized law (kappa = tanh(v / v_s) multiplies
    mu = 0) under the same integrator."""
    arm = arm2.replace(hole_mu=jnp.zeros(()))
    bent = np.deg2rad([[12.0, 0.0], [0.0, 0.0]])
    plan = plan_trajectory(arm, [Waypoint(0.0, np.zeros((2, 2))), Waypoint(0.2, bent, leg="joint")])
    runs = [
        dy.simulate_plan(
            arm,
            plan,
            dy.Settings("generalized_alpha", 2e-3, 5, 25, friction_law=law, hole_law=hole_law),
            end_time=0.4,
        )
        for law in ("stick_slip", "regularized")
    ]
    np.testing.assert_allclose(runs[0].theta, runs[1].theta, rtol=0, atol=1e-9)


@pytest.mark.slow  # shares the holding rollouts
def test_tension_ratio_on_the_bound_while_sliding_inside_while_holding(arm2, held_and_free):
    """During the bend the pulling cable slides: motor/anchor = e^(mu sum eta) (every hole on
    its bound, to 1e-6 of the exponent); after the stop every cable's ratio stays within
    [e^(-mu sum eta), e^(mu sum eta)] and the pulling one comes off the bound."""
    check_bound_use(arm2, held_and_free[0])


@pytest.mark.slow  # reverse mode through the Newton loop: a long compile (12 min, load 20)
def test_gradient_of_a_short_stick_slip_rollout_matches_finite_differences(arm2):
    """d(tracking loss)/d(pretension, mu) through 20 ms of the stick_slip law while sliding
    (Newton to 1e-12). The loss is smooth here (central, forward and backward differences agree
    to 1e-5 from steps of 1e-2 to 1e-8 relative, docs/dynamics.md); the implicit derivative
    takes the exact residual Jacobian at each step's root (the stale iteration matrix gave
    -0.1943, -34.87 against -0.2116, -36.84). Every rollout of the differences must complete:
    at mu - 1e-5 the first step needs more than 30 evaluations at this tolerance, so the
    iteration budget is the paper-trajectory scenario's 60 (with 30 that rollout stopped at
    14 ms and the difference was -1.3e5)."""
    bent = np.deg2rad([[8.0, 5.0], [-6.0, 4.0]])
    plan = plan_trajectory(arm2, [Waypoint(0.0, bent), Waypoint(0.3, 1.5 * bent, leg="joint")])
    settings = dy.Settings(
        "generalized_alpha",
        2e-3,
        5,
        1,
        friction_law="stick_slip",
        newton_tol=1e-12,
        newton_max_iter=60,
    )
    n = 2
    times = settings.output_dt * jnp.arange(1, n + 1)
    target = jax.vmap(lambda t: motor_at(plan.time, plan.joint_angles, t))(times)

    def loss(params):
        pretension, mu = params
        arm = arm2.replace(cable_pretension=jnp.full(arm2.n_cables, pretension), hole_mu=mu)
        theta0 = plan.joint_angles[0] + 1e-3
        c, (theta, _) = dy.motor_rollout(arm, plan.time, plan.motor, theta0, None, n, settings)
        return jnp.sum((theta - target) ** 2) * 1e6, c.failure

    x = jnp.array([30.0, 0.309])
    grad = np.asarray(jax.jit(jax.grad(loss, has_aux=True))(x)[0])
    f = jax.jit(loss)

    def value(at):
        v, failure = f(at)
        assert int(failure) == 0, f"the rollout at {at} stopped: {dy.FAILURES[int(failure)]}"
        return float(v)

    fd = []
    for i, e in enumerate([1e-4, 1e-5]):
        d = np.zeros(2)
        d[i] = e
        fd.append((value(x + d) - value(x - d)) / (2 * e))
    assert np.all(np.abs(grad) > 1e-8)
    np.testing.assert_allclose(grad, fd, rtol=1e-4)
