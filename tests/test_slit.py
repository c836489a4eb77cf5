"""The slit-crossing scenario (paper Sec. 5.5): contact timing of a crossing, the scenario file,
the planned crossing."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict
from test_clearance import straight_arm_slit

import sccm_jax as sj
from sccm_jax.errors import ConfigError
from sccm_jax.model import clearance as C
from sccm_jax.sim.rollout import initial_carry
from sccm_jax.studies import slit as S

_clearances = jax.jit(C.trajectory_clearances)
_metrics = jax.jit(S.crossing_metrics)


@pytest.mark.parametrize("case", ["tool", "link"])
def test_hand_built_trajectory_touches_at_the_right_time(small_arm, case):
    """The straight arm turns about the base y axis at -0.03 rad/s towards the lower plate.

    Tool case: mouth 12.5 mm beyond P_N, only the tool sphere (radius 17.5 mm, centre
    L + 17.5 mm out) is over the plate: it touches when (L + 0.0175) sin(phi) - 0.0175 = -0.0235.
    Link case: mouth 40 mm before P_N: the last link (radius 20 mm) touches first, when
    L sin(phi) - 0.020 = -0.0235.
    """
    arm = small_arm
    length = float(jnp.sum(arm.link_length))
    if case == "tool":
        slit = straight_arm_slit(arm, length + 0.0125)
        sin_c, body = (-0.0235 + 0.0175) / (length + 0.0175), "tool"
    else:
        slit = straight_arm_slit(arm, length - 0.04)
        sin_c, body = (-0.0235 + 0.020) / length, f"link {arm.n_joints} (segment 2)"
    t_contact = -math.asin(sin_c) / 0.03
    time = np.linspace(0.0, 1.0, 1001)
    theta = np.zeros((time.size, 2 * arm.n_joints))
    theta[:, 0] = -0.03 * time
    theta = jnp.asarray(theta)
    clear = np.asarray(_clearances(arm, slit, theta))
    assert clear[0].min() > 0
    rep = C.contact_report(time, clear, C.body_names(arm))
    first = rep["first_contact"]
    assert rep["contact"] and first is not None
    assert first["body"] == body and first["surface"] == "lower"
    assert t_contact <= first["time_s"] < t_contact + 1e-3
    # the jnp metrics of a simulated crossing flag the same instant and body
    crossing = S.Crossing(
        slit,
        jnp.asarray(time),
        jnp.zeros((time.size, arm.n_cables)),
        theta,
        S.tool_track(arm, slit, theta),
    )
    m = _metrics(arm, crossing, theta, initial_carry(theta[0], None), 0.0)
    assert bool(m.contact)
    assert float(m.first_contact_time) == pytest.approx(first["time_s"])
    assert C.body_names(arm)[int(m.first_contact_body)] == body
    assert float(m.amplitude) == pytest.approx(0.0, abs=1e-15)  # the plan is the trajectory


def _scenario_dict(**approach):
    d = {
        "name": "small_slit",
        "slit": {
            "gap_m": 0.047,
            "depth_m": 0.3,
            "plate_thickness_m": 0.005,
            "insertion_m": 0.03,
            "normal": [0.0, 0.0, 1.0],
        },
        "approach": {
            "start_segment_angles_deg": [[30.0, 0.0], [60.0, 0.0], [0.0, 0.0]],
            "direction": [1.0, 0.0, 0.0],
            "length_m": 0.05,
            "duration_s": 0.4,
            "settle_s": 0.1,
        },
        "simulation": {
            "integrator": "linear_implicit_euler",
            "time_step_s": 0.002,
            "output_every": 5,
        },
    }
    d["approach"].update(approach)
    return d


def test_scenario_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"slit\.gap_m.*> 0"):
        d = _scenario_dict()
        d["slit"]["gap_m"] = -1.0
        S.scenario_from_dict(d)
    with pytest.raises(ConfigError, match=r"approach\.speed.*unknown key"):
        S.scenario_from_dict(_scenario_dict(speed=1.0))
    with pytest.raises(ConfigError, match="not a multiple of the output step"):
        arm = sj.arm_from_dict(small_dict(3, 2))
        S.prepare_crossing(arm, S.scenario_from_dict(_scenario_dict(duration_s=0.413)))
    with pytest.raises(ConfigError, match=r"simulation\.jacobian_every.*divide or be a multiple"):
        d = _scenario_dict()
        d["simulation"]["jacobian_every"] = 3  # output_every is 5
        S.scenario_from_dict(d)
    with pytest.raises(ConfigError, match="has 3 segments, the arm has 2"):
        S.prepare_crossing(sj.arm_from_dict(small_dict()), S.scenario_from_dict(_scenario_dict()))
    with pytest.raises(ConfigError, match=r"simulation\.newton_max_iter.*>= 1"):
        d = _scenario_dict()
        d["simulation"]["newton_max_iter"] = 0
        S.scenario_from_dict(d)
    d = _scenario_dict()
    d["simulation"].update(newton_tol_rad=1e-11, newton_max_iter=60)
    assert S.scenario_from_dict(d).settings.newton_max_iter == 60


def test_shipped_scenario_loads_and_quick_overrides():
    full = S.load_scenario("configs/scenarios/slit_crossing.toml")
    quick = S.load_scenario("configs/scenarios/slit_crossing.toml", quick=True)
    assert full.gap == pytest.approx(0.047)
    assert quick.horizon < full.horizon and quick.settings.time_step >= full.settings.time_step
    for sc in (full, quick):  # the Jacobian refresh of docs/performance.md: 20 ms in both
        dt = sc.settings.time_step * sc.settings.jacobian_every
        assert dt == pytest.approx(0.02)


@pytest.fixture(scope="module")
def small_crossing():
    arm = sj.arm_from_dict(small_dict(3, 2), source="small3x2")
    sc = S.scenario_from_dict(_scenario_dict())
    return arm, sc, S.prepare_crossing(arm, sc)


def test_planned_crossing_is_aligned_and_clear(small_crossing):
    arm, sc, cr = small_crossing
    tool = np.asarray(cr.tool_plan)
    assert tool[0, 0] == pytest.approx(sc.insertion - sc.approach_length, abs=1e-3)
    assert tool[-1] == pytest.approx([sc.insertion, 0.5 * sc.gap], abs=1e-9)
    _, rot = sj.end_pose(arm, cr.theta_plan[-1])
    assert np.asarray(rot[:, 2]) == pytest.approx([1.0, 0.0, 0.0], abs=1e-6)
    clear = np.asarray(_clearances(arm, cr.slit, cr.theta_plan))
    assert clear.min() > 0


@pytest.mark.slow  # two generalized-alpha compiles and a stick_slip crossing: minutes
def test_regularized_crossing_converges_in_v_s_to_the_sticking_law():
    """v_s convergence of kappa = tanh(v / v_s) (issue 14; docs/dynamics.md, "Convergence in v_s
    of the regularized law"): on the paper arm's quick crossing, the regularized law at
    v_s = 1e-5 m/s (generalized-alpha, 5 ms: converged in h to 1 um) gives the smallest
    clearance and the largest deviation of the stick_slip law (sigma = 0, no regularization
    knob, 2 ms) to 0.1 mm, and the same first contact. (The default v_s = 1e-4 m/s is 1.3 mm
    away: not asserted here, documented. Session 6: 1e-5 m/s is where the regularized figures
    cross the sticking law's, not their limit: at 3e-6 m/s they are 0.1 mm past them, docs/
    dynamics.md "Sticking law: convergence in h (session 6)".)"""
    import dataclasses

    arm = sj.load_arm("configs/paper.toml")
    scenario = S.load_scenario("configs/scenarios/slit_crossing.toml", quick=True)
    crossing = S.prepare_crossing(arm, scenario)
    run = jax.jit(S.crossing_sample, static_argnames="settings")
    regularized = dataclasses.replace(
        scenario.settings, integrator="generalized_alpha", friction_law="regularized"
    )
    m_reg = run(arm.replace(sliding_velocity_scale=jnp.asarray(1e-5)), crossing, regularized)
    sticking = dataclasses.replace(
        scenario.settings,
        integrator="generalized_alpha",
        friction_law="stick_slip",
        time_step=2e-3,
        output_every=10,
        jacobian_every=50,
        presliding_length=0.0,
    )
    m_stick = run(arm, crossing, sticking)
    assert int(m_reg.failure) == 0 and int(m_stick.failure) == 0
    assert bool(m_reg.contact) and bool(m_stick.contact)
    assert float(m_reg.first_contact_time) == pytest.approx(float(m_stick.first_contact_time))
    assert abs(float(m_reg.min_clearance - m_stick.min_clearance)) < 1e-4
    assert abs(float(m_reg.max_deviation - m_stick.max_deviation)) < 1e-4


@pytest.mark.slow  # three stick_slip generalized-alpha crossings of the paper arm: ~4-5 minutes
@pytest.mark.parametrize(
    "hole_law, steps",
    [
        ("dahl", ((4e-3, 60), (2e-3, 30), (1e-3, 30))),
        # at 4 ms the elasto-plastic law's Newton stalls at 1.124 s (30 and 60 evaluations)
        ("elastoplastic", ((2e-3, 30), (1e-3, 30), (5e-4, 30))),
    ],
)
def test_sticking_crossing_converges_in_the_time_step(hole_law, steps):
    """h-convergence of the sticking law (issue 14; docs/dynamics.md, "Sticking law: convergence
    in h (session 6)" and "The sticking law in the paper-trajectory scenario (session 7)"): the
    paper arm's quick crossing under generalized-alpha (rho_inf 0.8, Jacobian every 20 ms) with
    friction_law = "stick_slip" at three steps (Dahl: 4, 2, 1 ms, 4 ms with newton_max_iter =
    60; elasto-plastic: 2, 1, 0.5 ms) gives the same first contact, the successive differences
    of the smallest clearance and the largest deviation shrink, and the last ones are below
    0.01 mm (measured: Dahl 1.0e-3 and 0.9e-3 mm, elasto-plastic 0.30e-3 and 0.33e-3 mm)."""
    import dataclasses

    arm = sj.load_arm("configs/paper.toml")
    scenario = S.load_scenario("configs/scenarios/slit_crossing.toml", quick=True)
    crossing = S.prepare_crossing(arm, scenario)
    run = jax.jit(S.crossing_sample, static_argnames="settings")
    figures = []
    for h, max_iter in steps:
        every = int(round(0.02 / h))
        s = dataclasses.replace(
            scenario.settings,
            integrator="generalized_alpha",
            friction_law="stick_slip",
            hole_law=hole_law,
            rho_inf=0.8,
            time_step=h,
            output_every=every,
            jacobian_every=every,
            newton_max_iter=max_iter,
        )
        m = run(arm, crossing, s)
        assert int(m.failure) == 0, h
        figures.append(
            (float(m.min_clearance), float(m.max_deviation), float(m.first_contact_time))
        )
    (c4, d4, t4), (c2, d2, t2), (c1, d1, t1) = figures
    assert t4 == t2 == t1
    assert abs(c2 - c1) < abs(c4 - c2) and abs(d2 - d1) < abs(d4 - d2)
    assert abs(c2 - c1) < 1e-5 and abs(d2 - d1) < 1e-5


def test_start_equilibrium_derivative_is_the_implicit_functions(small_crossing):
    """`start_equilibrium` carries ``d theta / dp = -A^-1 dr/dp`` (A held): equal to central
    differences of the equilibrium solve itself, in the pretension and in the motor take-up."""
    arm, _, cr = small_crossing
    theta, motor = cr.theta_plan[0], cr.motor[0] + 2e-4  # a bend, away from the plan's start

    def start(pretension, scale):
        a = arm.replace(cable_pretension=arm.cable_pretension * pretension)
        return S.start_equilibrium(a, theta, scale * motor)[0]

    jac = jax.jit(jax.jacrev(start, argnums=(0, 1)))(1.0, 1.0)
    solve, step = jax.jit(start), 1e-4
    for unit, analytic in zip(np.eye(2), jac, strict=True):
        central = (solve(*(1.0 + step * unit)) - solve(*(1.0 - step * unit))) / (2 * step)
        assert np.abs(np.asarray(central)).max() > 1e-3  # the start does move
        np.testing.assert_allclose(analytic, central, rtol=0, atol=1e-6 * np.abs(central).max())
