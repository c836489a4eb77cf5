"""Dynamics rollout (Eq. 28-32): MuJoCo C references, energy, convergence, divergence, gradients."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import small_dict

import sccm_jax as sj
from sccm_jax.config.scenario import load_scenario, scenario_from_dict
from sccm_jax.errors import ConfigError, InputError, PhysicalFailure
from sccm_jax.model import cables, chain, mjcf
from sccm_jax.model.statics import equilibrium
from sccm_jax.sim import rollout as dy
from sccm_jax.sim.planning import Waypoint, motor_at, plan_trajectory

SMALL_SCENARIO = "configs/scenarios/small_trajectory.toml"


@pytest.fixture(scope="module")
def arm2():
    return sj.arm_from_dict(small_dict(2, 2), source="small")


def frictionless(arm):
    return arm.replace(hole_mu=jnp.zeros(()), linkage_damping=jnp.zeros(()))


def holding(arm, motor):
    """Plan knots of motors holding `motor` (W,) for ever."""
    return jnp.array([0.0, 1.0]), jnp.stack([motor, motor])


def rollout(arm, theta0, settings, n, motor=None, force_fn=None):
    """Stored samples (theta, theta_dot) of a rollout from rest-or-not at theta0."""
    if force_fn is None:
        motor = jnp.zeros(arm.n_cables) if motor is None else motor
        force_fn = dy.cable_force_fn(arm, *holding(arm, motor))
    carry = dy.initial_carry(jnp.asarray(theta0), None)
    carry, (theta, theta_dot) = jax.jit(lambda c: dy.advance(arm, force_fn, c, n, settings))(carry)
    assert int(carry.failure) == 0
    return np.asarray(theta), np.asarray(theta_dot)


def mujoco_rollout(arm, theta0, h, steps, every, integrator, springs, tau=None):
    rest = mjcf.pretensioned_rest_lengths(arm) if springs else None
    model, data = mjcf.load_mujoco(arm, tool=True, springs=springs, tendon_rest=rest, timestep=h)
    model.opt.integrator = integrator
    data.qpos[:] = mjcf.theta_to_qpos(arm, theta0)
    out = []
    for k in range(steps):
        if tau is not None:
            data.qfrc_applied[:] = mjcf.theta_to_qpos(arm, tau(k * h))
        mujoco.mj_step(model, data)
        if (k + 1) % every == 0:
            out.append(mjcf.qpos_to_theta(arm, data.qpos.copy()))
    return np.array(out)


# ------------------------------------------------------------------------------------------
# Against MuJoCo C
# ------------------------------------------------------------------------------------------


def test_rigid_chain_matches_mujoco_under_the_same_generalized_forces(arm2, rng):
    """Rigid-body part, with gravity switched on: same prescribed joint torques, same scheme
    (MuJoCo's Euler is the semi-implicit Euler), same step: the trajectories agree to round-off."""
    arm = arm2.replace(gravity=jnp.array([1.0, -2.0, -9.81]))
    n2 = 2 * arm.n_joints
    theta0 = rng.uniform(-0.1, 0.1, n2)
    amp, freq = rng.uniform(-0.05, 0.05, n2), rng.uniform(2.0, 20.0, n2)
    h, every, samples = 1e-4, 10, 100
    ref = mujoco_rollout(
        arm,
        theta0,
        h,
        samples * every,
        every,
        mujoco.mjtIntegrator.mjINT_EULER,
        False,
        tau=lambda t: amp * np.sin(2 * np.pi * freq * t),
    )

    def torque(theta, theta_dot, t):
        return jnp.asarray(amp) * jnp.sin(2 * jnp.pi * jnp.asarray(freq) * t)

    settings = dy.Settings(
        "semi_implicit_euler",
        h,
        output_every=every,
        angle_limit=3.0,  # no cables: it falls
    )
    theta, _ = rollout(arm, theta0, settings, samples, force_fn=torque)
    assert np.abs(ref - theta0).max() > 0.1  # it moved
    np.testing.assert_allclose(theta, ref, rtol=0, atol=1e-12)


def test_frictionless_cable_network_matches_mujoco_tendon_springs(arm2, rng):
    """Driving cables as spatial-tendon springs at the pretensioned rest length, linkage cables
    as fixed-tendon springs; a perturbation small enough that no cable goes slack (MuJoCo's
    springs would push). Same scheme and step: agreement to round-off (the stiff springs turn
    the last bits of the tendon lengths into ~1e-11 rad)."""
    arm = frictionless(arm2)
    theta0 = rng.uniform(-1e-3, 1e-3, 2 * arm.n_joints)
    h, every, samples = 1e-4, 10, 100
    ref = mujoco_rollout(
        arm, theta0, h, samples * every, every, mujoco.mjtIntegrator.mjINT_EULER, True
    )
    settings = dy.Settings(integrator="semi_implicit_euler", time_step=h, output_every=every)
    theta, _ = rollout(arm, theta0, settings, samples)
    motion = np.abs(ref - theta0).max()
    assert motion > 1e-3
    np.testing.assert_allclose(theta, ref, rtol=0, atol=1e-7 * motion)  # stiff springs: ~1e-11
    state = cables.cable_state(arm, jnp.asarray(theta[-1]), None, jnp.zeros(arm.n_cables))
    assert not bool(jnp.any(state.driving_slack)) and not bool(jnp.any(state.linkage_slack))


# ------------------------------------------------------------------------------------------
# Energy
# ------------------------------------------------------------------------------------------


_equilibrium = jax.jit(lambda arm, motor, theta0: equilibrium(arm, motor, theta0=theta0))


def released_arm(arm, rng, scale_deg=10.0, kick_deg=0.3):
    """Motors holding a random bent configuration; the arm released at rest from a perturbed
    posture. Returns (theta0, motor, E_min): E_min is the elastic energy at the (frictionless)
    static equilibrium, the least energy the arm can reach."""
    s = arm.n_segments
    seg = np.deg2rad(rng.uniform(-scale_deg, scale_deg, (s, 2)))
    bent = sj.joint_angles(arm, jnp.asarray(seg))
    motor = sj.cable_lengths(arm, bent) - sj.cable_lengths(arm, jnp.zeros_like(bent))
    eq = _equilibrium(arm, motor, bent).raise_if_failed().theta
    kick = sj.joint_angles(arm, jnp.asarray(np.deg2rad(rng.uniform(-kick_deg, kick_deg, (s, 2)))))
    theta0 = eq + kick + rng.uniform(-1e-4, 1e-4, eq.shape)
    return theta0, motor, float(cables.cable_energy(arm, eq, motor))


@jax.jit
def energies(arm, theta, theta_dot, motor):
    """Kinetic (tool on) + cable elastic energy of every sample [J]."""
    kinetic = jax.vmap(lambda q, v: chain.kinetic_energy(arm, q, v, tool=True))(theta, theta_dot)
    elastic = jax.vmap(lambda q: cables.cable_energy(arm, q, motor))(theta)
    return kinetic + elastic


def conserved_energy_check(arm, rng, seconds, settings):
    arm = frictionless(arm)
    theta0, motor, e_min = released_arm(arm, rng)
    n = int(round(seconds / settings.output_dt))
    theta, theta_dot = rollout(arm, theta0, settings, n, motor=motor)
    energy = np.asarray(energies(arm, theta, theta_dot, motor))
    e0 = float(cables.cable_energy(arm, jnp.asarray(theta0), motor))
    vibration = e0 - e_min
    assert vibration > 1e-4  # a real vibration, not a resting arm
    return np.abs(energy - e0).max() / e0, np.abs(energy - e0).max() / vibration


def test_frictionless_energy_is_conserved_on_the_reference_arm(paper_arm, rng):
    """Frictionless, undamped, motors holding, 700 g tool, 2 s of the linearly implicit midpoint
    rule at 2 ms (the implicit Euler damps the vibration numerically, by design).

    Total energy (kinetic + cable elastic, pretension included) within 0.5%; the stricter
    measure, relative to the vibration energy above the static equilibrium, within 0.5% too
    (measured 0.23%; it grows to 0.72% over 20 s at 2 ms and 0.38% at 1 ms, see the slow test).
    """
    settings = dy.Settings("linear_implicit_midpoint", jacobian_every=5)
    total, vibration = conserved_energy_check(paper_arm, rng, 2.0, settings)
    assert total < 5e-3 and vibration < 5e-3


@pytest.mark.slow
def test_frictionless_energy_is_conserved_over_20_s(paper_arm, rng):
    settings = dy.Settings("linear_implicit_midpoint", 1e-3, output_every=10, jacobian_every=5)
    total, vibration = conserved_energy_check(paper_arm, rng, 20.0, settings)
    assert total < 5e-3 and vibration < 5e-3


@pytest.mark.parametrize(
    "dissipation, integrator, step",
    [
        ("friction", "linear_implicit_euler", 5e-4),
        ("friction", "semi_implicit_euler", 5e-5),
        ("damping", "linear_implicit_midpoint", 5e-4),
        ("damping", "linear_implicit_euler", 5e-4),
    ],
)
def test_energy_never_increases_with_friction_or_damping(arm2, rng, dissipation, integrator, step):
    """Motors holding: capstan friction (undamped linkage) or linkage damping (no friction) only
    take energy out. (The midpoint rule is not monotone under the stiff smoothed friction:
    it is A- but not L-stable; docs/dynamics.md.)"""
    if dissipation == "friction":
        arm = arm2.replace(linkage_damping=jnp.zeros(()))
    else:
        arm = arm2.replace(hole_mu=jnp.zeros(()))
    theta0, motor, _ = released_arm(arm, rng, scale_deg=6.0)
    settings = dy.Settings(integrator, step, output_every=int(round(1e-3 / step)))
    theta, theta_dot = rollout(arm, theta0, settings, 300, motor=motor)
    energy = np.asarray(energies(arm, theta, theta_dot, motor))
    e0 = float(cables.cable_energy(arm, jnp.asarray(theta0), motor))
    energy = np.concatenate([[e0], energy])
    drop = energy[0] - energy[-1]
    assert drop > 1e-5  # it dissipated
    assert np.diff(energy).max() <= 1e-6 * drop


# ------------------------------------------------------------------------------------------
# Simulation of a scenario: convergence, divergence, outputs
# ------------------------------------------------------------------------------------------


# 4 rollout compiles; the order of convergence is measured in benchmarks/integrators.py and the
# slow order test
@pytest.mark.slow
def test_halving_the_step_converges(arm2):
    """Small scenario (friction, damping, tool), the implicit Euler (the scenario's): the joint
    trajectories at 1 ms and 0.5 ms differ by less than 5e-4 rad (0.6% of the 0.09 rad motion;
    measured 3.5e-4), and by less than 0.7 times the 2 ms - 1 ms difference (measured 6.8e-4:
    first order)."""
    scenario = load_scenario(SMALL_SCENARIO)
    plan = dy.plan_scenario(arm2, scenario)
    runs = {}
    for h in (2e-3, 1e-3, 5e-4):
        settings = dy.Settings("linear_implicit_euler", h, output_every=int(round(0.01 / h)))
        runs[h] = dy.simulate_plan(arm2, plan, settings).theta
    coarse = np.abs(runs[2e-3] - runs[1e-3]).max()
    fine = np.abs(runs[1e-3] - runs[5e-4]).max()
    motion = np.abs(runs[5e-4]).max()
    assert fine < 5e-4 and fine < 0.006 * motion
    assert fine < 0.7 * coarse


def test_divergence_is_reported_with_its_time(arm2):
    scenario = load_scenario(SMALL_SCENARIO)
    plan = dy.plan_scenario(arm2, scenario)
    unstable = dy.Settings(integrator="semi_implicit_euler", time_step=5e-3, output_every=2)
    with pytest.raises(PhysicalFailure, match=r"diverged at t = \d+\.\d+ s"):
        dy.simulate_plan(arm2, plan, unstable)
    sim = dy.simulate_plan(arm2, plan, unstable, raise_on_failure=False)
    assert sim.failure != "none" and np.isfinite(sim.failure_time)
    assert np.all(np.isfinite(sim.theta)) and sim.time[-1] < sim.failure_time


def test_simulate_small_scenario_outputs(arm2):
    lines = []
    plan, sim = sj.simulate(arm2, SMALL_SCENARIO, progress=lines.append)
    t = len(sim.time)
    assert sim.time[-1] == pytest.approx(0.6) and len(lines) == 1
    assert sim.theta.shape == sim.theta_plan.shape == (t, 2 * arm2.n_joints)
    assert sim.motor_tension.shape == (t, arm2.n_cables)
    assert sim.linkage_tension.shape == (t, len(arm2.linkage_pairs), 2, 2)
    assert sim.failure == "none"
    # it follows the plan (within 10% of the motion) and keeps the cables taut
    motion = np.abs(sim.theta_plan).max()
    assert np.abs(sim.theta - sim.theta_plan).max() < 0.1 * motion
    assert sim.motor_tension.min() > 0 and sim.linkage_tension.min() > 0
    np.testing.assert_allclose(
        sim.motor[:, 0], np.interp(sim.time, plan.time, plan.motor[:, 0]), atol=1e-12
    )


@pytest.mark.slow
def test_mjx_backend_gives_the_same_rollout(rng):
    """The MJX chain backend (short chain: MJX compile time grows with depth) gives the same
    trajectory as the recursive one."""
    arm = sj.arm_from_dict(small_dict(1, 2), source="tiny")
    theta0 = jnp.asarray(rng.uniform(-1e-3, 1e-3, 2 * arm.n_joints))
    runs = {}
    for backend in ("recursive", "mjx"):
        settings = dy.Settings("linear_implicit_euler", 1e-3, 5, backend=backend)
        force_fn = dy.cable_force_fn(arm, *holding(arm, jnp.zeros(arm.n_cables)))
        carry = dy.initial_carry(theta0, None)
        _, (theta, _) = jax.jit(lambda c, s=settings, f=force_fn: dy.advance(arm, f, c, 20, s))(
            carry
        )
        runs[backend] = np.asarray(theta)
    assert np.abs(runs["recursive"] - theta0[None]).max() > 1e-4
    np.testing.assert_allclose(runs["mjx"], runs["recursive"], atol=1e-10)


# ------------------------------------------------------------------------------------------
# Gradients through the rollout
# ------------------------------------------------------------------------------------------


def test_gradients_match_finite_differences(arm2):
    """d(tracking loss)/d(pretension, friction, motor profile) through 40 ms of rollout
    (checkpointed steps) against central differences, with the L-stable implicit Euler: under
    the midpoint rule the stiff smoothed friction chatters and the loss is rough at every
    finite-difference scale (its exact gradient is then of no use; docs/dynamics.md)."""
    bent = np.deg2rad([[8.0, 5.0], [-6.0, 4.0]])  # joints stay clear of 0, where the wrap
    waypoints = [Waypoint(0.0, bent), Waypoint(0.3, 1.5 * bent, leg="joint")]  # angle has a kink
    plan = plan_trajectory(arm2, waypoints)
    settings = dy.Settings("linear_implicit_euler", time_step=1e-3, output_every=5)
    n = 8
    bump = jnp.zeros_like(plan.motor).at[2:5, 1].set(1.0)  # a motor-profile direction [m]

    def loss(params):
        pretension, mu, motor_shift = params
        arm = arm2.replace(cable_pretension=jnp.full(arm2.n_cables, pretension), hole_mu=mu)
        motor = plan.motor + motor_shift * bump
        _, (theta, _) = dy.motor_rollout(
            arm, plan.time, motor, plan.joint_angles[0] + 1e-3, None, n, settings
        )
        return jnp.sum((theta - target) ** 2) * 1e6

    times = settings.output_dt * jnp.arange(1, n + 1)
    target = jax.vmap(lambda t: motor_at(plan.time, plan.joint_angles, t))(times)

    x = jnp.array([30.0, 0.309, 2e-4])
    grad = np.asarray(jax.jit(jax.grad(loss))(x))
    f = jax.jit(loss)
    steps = np.array([1e-4, 1e-5, 1e-7])  # [N, 1, m]
    fd = []
    for i, e in enumerate(steps):
        d = np.zeros(3)
        d[i] = e
        fd.append((float(f(x + d)) - float(f(x - d))) / (2 * e))
    assert np.all(np.abs(grad) > 1e-6)
    np.testing.assert_allclose(grad, fd, rtol=1e-4)


def test_window_inverse_gives_the_rollout_of_an_lu_per_step(arm2, monkeypatch):
    """Steps that share a Jacobian window solve their matrix from the inverse of the window's
    first one (`linear_implicit.window_matrices`, `linalg.refined_solve`): the rollout is
    that of an LU of every step's matrix (the reference: the window without its inverse). The
    derivative: the slow test below."""
    from sccm_jax.sim import linear_implicit

    bent = np.deg2rad([[8.0, 5.0], [-6.0, 4.0]])
    plan = plan_trajectory(arm2, [Waypoint(0.0, bent), Waypoint(0.2, 1.5 * bent, leg="joint")])

    def run(settings):
        start = plan.joint_angles[0] + 1e-3
        rollout = lambda: dy.motor_rollout(arm2, plan.time, plan.motor, start, None, 20, settings)  # noqa: E731
        return np.asarray(jax.jit(rollout)()[1][0])

    settings = dy.Settings("linear_implicit_euler", 1e-3, output_every=5, jacobian_every=10)
    theta = run(settings)
    monkeypatch.setattr(
        linear_implicit,
        "window_matrices",
        lambda arm, f, th, td, t, s: linear_implicit.force_jacobians(f, th, td, t),
    )
    theta_lu = run(settings)
    assert np.max(np.abs(theta - plan.joint_angles[0])) > 1e-3  # the arm moves
    np.testing.assert_allclose(theta, theta_lu, rtol=0, atol=1e-13)


@pytest.mark.slow
def test_window_inverse_gives_the_gradient_of_an_lu_per_step(arm2, monkeypatch):
    """The reverse-mode derivative in the pretension of a rollout whose windows solve from
    their first matrix's inverse equals that of an LU of every step's matrix (the rollout
    of the test above; the solve's own derivatives: tests/test_linalg.py)."""
    from sccm_jax.sim import linear_implicit

    bent = np.deg2rad([[8.0, 5.0], [-6.0, 4.0]])
    plan = plan_trajectory(arm2, [Waypoint(0.0, bent), Waypoint(0.2, 1.5 * bent, leg="joint")])
    settings = dy.Settings("linear_implicit_euler", 1e-3, output_every=5, jacobian_every=10)

    def loss(pretension):
        arm = arm2.replace(cable_pretension=jnp.full(arm2.n_cables, pretension))
        start = plan.joint_angles[0] + 1e-3
        _, (theta, _) = dy.motor_rollout(arm, plan.time, plan.motor, start, None, 20, settings)
        return jnp.sum(jnp.sin(50.0 * theta))

    grad = jax.jit(jax.grad(loss))(30.0)
    monkeypatch.setattr(
        linear_implicit,
        "window_matrices",
        lambda arm, f, th, td, t, s: linear_implicit.force_jacobians(f, th, td, t),
    )
    grad_lu = jax.jit(jax.grad(loss))(30.0)
    assert abs(float(grad_lu)) > 1e-3
    np.testing.assert_allclose(grad, grad_lu, rtol=1e-9)


@pytest.mark.slow
def test_active_rollout_holds_after_and_keeps_the_derivative(arm2):
    """`advance(active=k)` runs the first k loop iterations exactly as the full rollout, then
    holds the state; a quantity of those first samples has the same reverse-mode gradient (the
    Monte-Carlo sensitivities skip the rest of the rollout this way). Both loop shapes: a
    Jacobian per sample (jacobian_every 2 = output_every, with the gradient) and per 2 samples
    (4, the rollout only)."""
    bent = np.deg2rad([[8.0, 5.0], [-6.0, 4.0]])
    theta0 = sj.joint_angles(arm2, jnp.asarray(bent))
    plan_time, motor = holding(arm2, jnp.full(arm2.n_cables, 1e-4))

    def run(pretension, settings, active=None):
        arm = arm2.replace(cable_pretension=jnp.full(arm2.n_cables, pretension))
        _, (theta, _) = dy.motor_rollout(
            arm, plan_time, motor, theta0, None, 4, settings, active=active
        )
        return theta

    def settings(every):
        return dy.Settings("linear_implicit_euler", 1e-3, output_every=2, jacobian_every=every)

    @jax.jit
    def both(p):
        s2, s4 = settings(2), settings(4)
        loss = lambda q, a: jnp.sum(run(q, s2, a)[1] ** 2)  # noqa: E731
        grads = jax.grad(loss)(p, None), jax.grad(loss)(p, jnp.asarray(2))
        rollouts = [(run(p, s), run(p, s, jnp.asarray(2 // k))) for s, k in ((s2, 1), (s4, 2))]
        return rollouts, grads

    rollouts, (grad_full, grad_gated) = both(30.0)
    for full, gated in rollouts:  # samples 0, 1 simulated, 2 and 3 held
        np.testing.assert_allclose(gated[:2], full[:2], rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(gated[2:], np.broadcast_to(gated[1], gated[2:].shape))
        assert np.abs(full[3] - full[1]).max() > 1e-7  # the full rollout did move on
    assert abs(float(grad_full)) > 0
    np.testing.assert_allclose(grad_gated, grad_full, rtol=1e-10)


# ------------------------------------------------------------------------------------------
# Inputs
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "change, key",
    [
        ({"simulation": {"integrator": "rk4"}}, "simulation.integrator"),
        ({"simulation": {"time_step_s": 0.003}}, "simulation.output_dt_s"),
        ({"simulation": {"jacobian_every": 3}}, "simulation.jacobian_every"),
        ({"simulation": {"wobble": 1}}, "simulation.wobble"),
        ({"simulation": {"gravity_m_s2": [0, 0]}}, "simulation.gravity_m_s2"),
        ({"simulation": {"friction_law": "stick_slip"}}, "simulation.friction_law"),
        ({"simulation": {"rho_inf": 2.0}}, "simulation.rho_inf"),
        ({"simulation": {"newton_tol_rad": 0.0}}, "simulation.newton_tol_rad"),
        ({"simulation": {"newton_max_iter": 2.5}}, "simulation.newton_max_iter"),
        ({"simulation": {"hole_law": "coulomb"}}, "simulation.hole_law"),
        ({"plan": {"sample_dt_s": -1}}, "plan.sample_dt_s"),
    ],
)
def test_scenario_errors_name_the_key(change, key):
    import tomllib

    from sccm_jax.config.fields import resolve_path

    data = tomllib.loads(resolve_path(SMALL_SCENARIO).read_text())
    for table, values in change.items():
        data[table].update(values)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        scenario_from_dict(data, "test")


def test_scenario_sets_the_newton_iteration():
    import tomllib

    from sccm_jax.config.fields import resolve_path

    data = tomllib.loads(resolve_path(SMALL_SCENARIO).read_text())
    data["simulation"].update(newton_tol_rad=1e-11, newton_max_iter=60, hole_law="dahl")
    settings = scenario_from_dict(data, "test").settings
    assert (settings.newton_tol, settings.newton_max_iter) == (1e-11, 60)
    assert settings.hole_law == "dahl"
    for key in ("newton_tol_rad", "newton_max_iter", "hole_law"):
        del data["simulation"][key]
    default = scenario_from_dict(data, "test").settings
    assert (default.newton_tol, default.newton_max_iter, default.hole_law) == (
        1e-9,
        30,
        "elastoplastic",
    )


def test_settings_validation():
    with pytest.raises(InputError, match="integrator"):
        dy.Settings(integrator="leapfrog")
    with pytest.raises(InputError, match="time_step"):
        dy.Settings(time_step=0.0)
    with pytest.raises(InputError, match="jacobian_every"):
        dy.Settings(output_every=5, jacobian_every=2)
    with pytest.raises(InputError, match="friction_law"):
        dy.Settings("linear_implicit_euler", friction_law="stick_slip")
    with pytest.raises(InputError, match="rho_inf"):
        dy.Settings(rho_inf=1.5)
    # the friction-law default does not depend on the integrator
    for integrator in dy.INTEGRATORS:
        assert dy.Settings(integrator).friction_law == dy.DEFAULT_FRICTION_LAW == "regularized"
    assert dy.Settings("generalized_alpha", friction_law="stick_slip").friction_law == "stick_slip"


def test_sccm_simulate_writes_series_summary_and_figures(arm2, tmp_path, capsys):
    import json

    import tomli_w

    from sccm_jax.app.cli import main

    config = tmp_path / "small.toml"
    config.write_text(tomli_w.dumps(small_dict(2, 2)))
    out = tmp_path / "out"
    args = ["simulate", "--config", str(config), "--scenario", SMALL_SCENARIO, "--out", str(out)]
    assert main(args) == 0
    assert "0.60 s simulated" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["scenario"] == SMALL_SCENARIO
    assert summary["results"]["failure"] == "none"
    data = np.load(out / "trajectory.npz")
    inputs = json.loads(str(data["inputs_json"]))
    assert inputs["scenario"]["settings"]["integrator"] == "linear_implicit_euler"
    assert "[[plan.waypoints]]" in inputs["scenario_toml"]
    assert data["theta"].shape == data["theta_plan"].shape and data["plan_motor"].shape[1] == 6
    for name in (
        "fig12_cable_length_change",
        "fig13_15_joint_angles",
        "fig16_18_driving_tension",
        "fig19_21_linkage_tension",
    ):
        assert (out / f"{name}.png").stat().st_size > 1000
    from PIL import Image

    with Image.open(out / "animation.gif") as gif:  # the rollout, 0.6 s
        assert gif.n_frames >= 5 and gif.size == (400, 300)
    assert any(str(f).endswith("animation.gif") for f in summary["results"]["files"])
    bad = ["simulate", "--config", str(config), "--scenario", str(tmp_path / "none.toml")]
    assert main(bad) == 2 and "file not found" in capsys.readouterr().err


@pytest.mark.slow  # two 20 s sticking-law rollouts of the paper arm: ~3 minutes
def test_paper_trajectory_figures_converge_in_the_time_step():
    """The shipped paper-trajectory scenario (sticking law, docs/dynamics.md "The sticking law
    in the paper-trajectory scenario (session 7)"): the report's figures at the quick step
    (5 ms) and at 1 ms agree within half the precision they are printed at (0.01 mm, 0.1 N,
    0.001 deg); measured 3.1 um, 0.0014 N and 2.2e-5 deg."""
    import dataclasses

    from sccm_jax.studies.trajectory import summary_numbers

    arm = sj.load_arm("configs/paper.toml")
    scenario = load_scenario("configs/scenarios/paper_trajectory.toml")
    arm = scenario.arm_for(arm)
    plan = dy.plan_scenario(arm, scenario)
    assert scenario.settings.friction_law == "stick_slip"
    figures = []
    for h in (5e-3, 1e-3):
        every = int(round(0.02 / h))
        s = dataclasses.replace(
            scenario.settings, time_step=h, output_every=every, jacobian_every=every
        )
        sim = dy.simulate_plan(arm, plan, s, end_time=20.0)
        figures.append(summary_numbers(arm, plan, sim))
    coarse, fine = figures
    for key, half in (
        ("end_deviation_max_mm", 0.005),
        ("end_deviation_final_mm", 0.005),
        ("driving_tension_max_n", 0.05),
        ("linkage_tension_max_n", 0.05),
        ("joint_deviation_max_deg", 0.0005),
    ):
        assert abs(coarse[key] - fine[key]) < half, (key, coarse[key], fine[key])
    assert coarse["joint_deviation_max_time_s"] == fine["joint_deviation_max_time_s"]
