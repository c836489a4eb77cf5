"""Friction-aware feedforward (`compensation`) and its gradient refinement (`refinement`)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict
from test_slit import _scenario_dict

import sccm_jax as sj
from sccm_jax.app.runner import run_command
from sccm_jax.config.fields import read_toml
from sccm_jax.errors import ConfigError, InputError
from sccm_jax.model import statics
from sccm_jax.model.cables import cable_state
from sccm_jax.sim import compensation as C
from sccm_jax.studies import refinement as R
from sccm_jax.studies import slit as S


@pytest.fixture(scope="module")
def small_crossing():
    arm = sj.arm_from_dict(small_dict(3, 2), source="small3x2")
    sc = S.scenario_from_dict(_scenario_dict())
    return arm, sc, S.prepare_crossing(arm, sc)


def test_plan_sliding_flips_with_the_direction_of_motion(small_crossing):
    arm, _, cr = small_crossing
    kappa = np.asarray(C.plan_sliding(arm, cr.time, cr.theta_plan))
    back = np.asarray(C.plan_sliding(arm, cr.time, cr.theta_plan[::-1]))
    assert np.abs(kappa).max() > 0.99  # the cables slide: friction acts
    assert back[::-1] == pytest.approx(-kappa, abs=1e-9)  # round-off / v_s at rest
    with pytest.raises(InputError, match="theta_plan"):
        C.plan_sliding(arm, cr.time, cr.theta_plan[:, :3])


def test_feedforward_gives_the_planned_equilibrium(small_crossing):
    """The take-up holds the planned tool pose with the plan's kappa imposed and the planned
    motion's d'Alembert load (the balance of Eq. 28 along the plan; statics where it rests).

    At the reported equilibria the force residual, evaluated afresh, is <= 1e-9 N m, the tool
    centre within 1e-9 m and the end axis within 1e-9 of the plan at every sample, and the mean
    motor-end tension of every segment's own cables is the requested 30 N; the open-loop
    take-up leaves more than 1e-2 N m unbalanced at the planned posture. In pure statics (zero
    load) the same holds: residual <= 1e-9 N m, tool centre within 1e-9 m of the plan.
    """
    arm, sc, cr = small_crossing
    options = C.CompensationOptions()  # common-mode tension: the mean pretension, 30 N
    assert float(jnp.mean(arm.cable_pretension)) == pytest.approx(30.0)
    ff = C.crossing_feedforward(arm, cr.time, cr.theta_plan, options, sc.settings.tool)
    kappa = C.plan_sliding(arm, cr.time, cr.theta_plan)
    load = C.inertial_load(arm, cr.time, cr.theta_plan, sc.settings.tool)
    assert bool(jnp.all(ff.converged)) and float(jnp.max(jnp.abs(load))) > 0
    balance = jax.vmap(
        lambda th, m, k, tau: statics.static_residual(arm, th, m, sliding=k, joint_load=tau)
    )
    assert float(jnp.max(jnp.abs(balance(ff.theta, ff.motor, kappa, load)))) <= 1e-9
    assert float(jnp.max(jnp.abs(ff.theta - cr.theta_plan))) < 0.05  # the plan's branch
    pose = jax.vmap(lambda th: C.tool_pose(arm, th))
    err = np.asarray(pose(ff.theta) - pose(cr.theta_plan))
    assert np.linalg.norm(err[:, :3], axis=1).max() < 1e-9
    assert np.linalg.norm(err[:, 3:], axis=1).max() < 1e-9
    tension = jax.vmap(lambda th, m, k: cable_state(arm, th, None, m, k).motor_tension)(
        ff.theta, ff.motor, kappa
    )
    owner = np.asarray(arm.cable_segment)
    for s in range(arm.n_segments):
        assert np.asarray(tension)[:, owner == s].mean(axis=1) == pytest.approx(30.0, abs=1e-6)
    open_loop = balance(cr.theta_plan, cr.motor, kappa, load)
    assert float(jnp.max(jnp.abs(open_loop))) > 1e-2
    # pure statics (no d'Alembert load; the same compiled solve with a zero load): the take-up
    # holds the planned pose with the cable torques alone, residual <= 1e-9 N m
    zero = jnp.zeros_like(cr.theta_plan)
    static = C._feedforward_jit(arm, cr.theta_plan, kappa, None, zero, iterations=3)
    assert bool(jnp.all(static.converged))
    assert float(jnp.max(jnp.abs(balance(static.theta, static.motor, kappa, zero)))) <= 1e-9
    err = np.asarray(pose(static.theta) - pose(cr.theta_plan))
    assert np.linalg.norm(err[:, :3], axis=1).max() < 1e-9
    assert float(jnp.max(jnp.abs(static.motor - ff.motor))) > 0  # the load mattered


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


# reverse mode through the whole crossing rollout plus 4 rollouts (minutes on 2 cores)
@pytest.mark.slow
def test_refinement_gradient_matches_finite_differences():
    """d J / d c by reverse mode through the whole rollout (barrier included) against central
    differences along a random direction, at two step sizes.

    As in tests/test_montecarlo.py the friction smoothing v_s is raised to 1e-3 m/s: with the
    config's 1e-4 at h = 2 ms the rollout is sensitive to the last bit of its arithmetic, which
    finite differences cannot resolve (the derivative itself is the same code either way).
    """
    d = small_dict(3, 2)
    d["friction"]["sliding_velocity_scale_m_s"] = 1e-3
    arm = sj.arm_from_dict(d, source="small3x2")
    sc = S.scenario_from_dict(_scenario_dict())
    cr = S.prepare_crossing(arm, sc)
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


def test_compensation_table_is_read_and_checked():
    d = _scenario_dict()
    d["compensation"] = {"n_knots": 8, "refine_steps": 5, "bound_m": 1e-4}
    d["quick"] = {"refine_steps": 2}
    assert S.scenario_from_dict(d).compensation.n_knots == 8
    assert S.scenario_from_dict(d).compensation.refine_steps == 5
    assert S.scenario_from_dict(d, quick=True).compensation.refine_steps == 2
    assert S.scenario_from_dict(d).compensation.bound == pytest.approx(1e-4)
    d["compensation"] = {"n_knots": 2}
    with pytest.raises(ConfigError, match=r"compensation\.n_knots.*>= 4"):
        S.scenario_from_dict(d)
    d["compensation"] = {"knots": 8}
    with pytest.raises(ConfigError, match=r"compensation\.knots.*unknown key"):
        S.scenario_from_dict(d)
    shipped = S.load_scenario("configs/scenarios/slit_crossing.toml", quick=True)
    assert shipped.compensation.refine_steps >= 1  # the quick crossing is refined


def test_run_scenario_reports_the_compensated_plan(small_crossing, tmp_path):
    """`sccm slit --plan compensated` on the small crossing (feedforward alone, to stay fast):
    results["compensated"] has the metrics of the open-loop entry, and the figure both runs."""
    arm, sc, _ = small_crossing
    sc = dataclasses.replace(sc, compensation=dataclasses.replace(sc.compensation, refine_steps=0))
    res = run_command(S.SlitRun(arm, sc, plan="compensated"), tmp_path).numbers
    summary = json.loads((tmp_path / "summary.json").read_text())
    comp = summary["results"]["compensated"]
    assert summary["inputs"]["plan"] == "compensated"
    for key in ("max_deviation_m", "amplitude_m"):
        assert np.isfinite(comp[key]) and np.isfinite(comp["feedforward_only"][key])
    assert isinstance(comp["contact"]["contact"], bool)
    assert np.isfinite(comp["contact"]["smallest_clearance_m"])
    assert comp["method"]["feedforward_static_pose_error_max_m"] < 1e-9
    assert comp["max_deviation_m"] == res["compensated"]["max_deviation_m"]
    # the fast variant of issue 15's target: on this small arm too the feedforward keeps the
    # tool within the tolerance of the path with no contact, and closer than the open loop
    tol = 0.5 * (sc.gap - float(arm.tool_height))
    assert comp["failure"] == "none" and comp["entered"]
    assert comp["max_deviation_m"] < min(tol, res["max_deviation_m"])
    assert not comp["contact"]["contact"]
    assert (tmp_path / "crossing.png").stat().st_size > 0
    with np.load(tmp_path / "series.npz") as series:
        assert series["tool_compensated"].shape == series["tool"].shape
    with pytest.raises(InputError, match="plan"):
        run_command(S.SlitRun(arm, sc, plan="closed_loop"), tmp_path)


def test_montecarlo_study_plan_key(small_crossing):
    from sccm_jax.studies import montecarlo as MC

    arm = small_crossing[0]
    data, _ = read_toml("configs/studies/slit_mc_compensated.toml")
    assert MC.study_from_dict(data, arm).plan == "compensated"
    assert MC.study_from_dict(data | {"plan": "refined"}, arm).plan == "refined"
    data.pop("plan")
    assert MC.study_from_dict(data, arm).plan == "open_loop"  # the default
    with pytest.raises(ConfigError, match=r"plan.*open_loop"):
        MC.study_from_dict(data | {"plan": "feedback"}, arm)


def _plan_file_case(tmp_path):
    """The small Monte-Carlo case of tests/test_montecarlo.py and a plans.npz whose "refined"
    take-up is the open-loop plan's (feedforward: 0.2 mm more on every cable)."""
    from test_montecarlo import _arm_dict, _study_dict

    from sccm_jax.studies import montecarlo as MC

    arm = sj.arm_from_dict(_arm_dict(), source="small3x2")
    sc = S.scenario_from_dict(_scenario_dict())
    sizes = dict(samples=2, chunk=2, batch=2, sensitivity_samples=0)
    open_study = MC.study_from_dict(_study_dict(**sizes), arm)
    open_setup = MC.prepare(open_study, arm, sc)
    motor = np.asarray(open_setup.crossing.motor)
    time = np.asarray(open_setup.crossing.time)
    plans = tmp_path / "plans.npz"
    np.savez(plans, time=time, motor_refined=motor, motor_feedforward=motor + 2e-4)
    changes = dict(plan="refined", plan_file=str(plans), compare_plans=True)
    study = MC.study_from_dict(_study_dict(**sizes, **changes), arm)
    return arm, sc, open_study, open_setup, study, plans


def test_montecarlo_plan_file_is_read_and_checked(tmp_path):
    """plan_file: the setup's crossing follows the file's motor_<plan> and keeps the others for
    compare_plans; a file made on another time grid, or without the plan, is a ConfigError
    naming plan_file."""
    from sccm_jax.studies import montecarlo as MC

    arm, sc, _, open_setup, study, plans = _plan_file_case(tmp_path)
    setup = MC.prepare(study, arm, sc)
    motor, time = np.asarray(open_setup.crossing.motor), np.asarray(open_setup.crossing.time)
    assert setup.plan_method == {"plan_file": str(plans)}
    assert np.array_equal(np.asarray(setup.crossing.motor), motor)
    assert set(setup.plans) == {"refined", "feedforward"}
    assert np.array_equal(setup.plans["feedforward"], motor + 2e-4)
    np.savez(plans, time=time[:-1], motor_refined=motor[:-1])
    with pytest.raises(ConfigError, match="plan_file.*time grid"):
        MC.prepare(study, arm, sc)
    np.savez(plans, time=time, motor_feedforward=motor)
    with pytest.raises(ConfigError, match="plan_file.*motor_refined"):
        MC.prepare(study, arm, sc)


@pytest.mark.slow
def test_montecarlo_replays_a_plan_file_and_compares_the_stages(tmp_path):
    """The samples follow the file's "refined" take-up (the open-loop plan's, so every metric
    equals the open-loop run's, bit for bit), and compare_plans runs the same samples under the
    file's feedforward into summary["plans"], the printed lines and plans.npz (~3 min on the
    loaded 2-core CPU: two sample programs compile)."""
    from sccm_jax.studies import montecarlo as MC

    arm, sc, open_study, open_setup, study, _ = _plan_file_case(tmp_path)
    run = MC.MonteCarloRun(study, arm, setup=MC.prepare(study, arm, sc))
    raw = run.run()
    summary = run.summarize(raw, 0.0)
    reference = MC.run_samples(open_study, open_setup, 2, 2)
    for key, value in reference.items():
        assert np.array_equal(np.asarray(raw["samples"][key]), np.asarray(value)), key
    assert set(summary["plans"]) == {"refined", "feedforward"}
    moved = raw["compared"]["feedforward"]["max_deviation"]
    assert not np.array_equal(moved, reference["max_deviation"])  # another take-up, run
    assert summary["plans"]["refined"]["p_contact"] == summary["p_contact"]
    assert any("feedforward plan: P(contact)" in line for line in run.lines(summary))
    (tmp_path / "out").mkdir()
    assert "plans.npz" in run.figures(raw, tmp_path / "out")


@pytest.mark.slow
def test_compensated_quick_crossing_stays_within_tolerance(paper_arm):
    """Issue 15's target on the paper arm (mu = 0.309), quick crossing: the compensated plan
    (the scenario's [compensation] options) keeps the tool within the 6 mm tolerance of the
    path after entry, with no contact; the open-loop plan does not."""
    sc = S.load_scenario("configs/scenarios/slit_crossing.toml", quick=True)
    cr = S.prepare_crossing(paper_arm, sc)
    open_loop = S.crossing_numbers(S.simulate_crossing(paper_arm, sc, cr))
    comp = S.crossing_numbers(S.compensated_simulations(paper_arm, sc, cr)["compensated"])
    tol = 0.5 * (sc.gap - float(paper_arm.tool_height))
    assert open_loop["max_deviation_m"] > tol and open_loop["contact"]["contact"]
    assert comp["failure"] == "none" and comp["entered"]
    assert comp["max_deviation_m"] < tol
    assert not comp["contact"]["contact"]


def test_finer_keeps_the_output_grid_and_the_jacobian_window():
    from sccm_jax.studies.refinement_convergence import finer

    settings = S.load_scenario("configs/scenarios/slit_crossing.toml", quick=True).settings
    fine = finer(settings, 4)
    assert fine.time_step == pytest.approx(settings.time_step / 4)
    assert fine.output_dt == pytest.approx(settings.output_dt)
    assert fine.jacobian_every * fine.time_step == pytest.approx(
        settings.jacobian_every * settings.time_step
    )
    assert fine.friction_law == settings.friction_law and fine.integrator == settings.integrator


# precision at which docs/studies.md states the quick crossing's figures (largest deviation after
# entry, smallest clearance) against h: refined plan 0.1 mm, feedforward 0.3 mm (measured moves
# from h = 5 ms to 2.5 ms: 0.07 mm and 0.21 mm)
FIGURE_PRECISION_M = {"nominal": 1e-4, "feedforward": 3e-4}


@pytest.mark.slow
def test_refined_plan_holds_at_a_finer_time_step(paper_arm):
    """Issue 15's convergence in h (docs/studies.md, *Convergence in the refinement's knobs*):
    the nominal refined plan, optimized through the h = 5 ms rollout of the quick crossing and
    replayed at h / 2 (same motor knots), moves its largest deviation and smallest clearance by
    less than the precision at which they are reported, stays within the 6 mm tolerance and
    touches nothing; the feedforward likewise. (About 30 min on the loaded 2-core CPU: one
    refinement.)"""
    from sccm_jax.studies.refinement_convergence import Variant, convergence_study

    sc = S.load_scenario("configs/scenarios/slit_crossing.toml", quick=True)
    result = convergence_study(paper_arm, sc, (Variant("nominal"),), finer_factors=(2,))
    assert result["friction_law"] == sc.settings.friction_law
    tol = 0.5 * (sc.gap - float(paper_arm.tool_height))
    for row in result["rows"]:
        coarse, fine = row["at_h"], row["at_h_over"]["2"]
        assert coarse["failure"] == fine["failure"] == 0
        assert not coarse["contact"] and not fine["contact"], row["label"]
        assert max(coarse["max_deviation_m"], fine["max_deviation_m"]) < tol
        for key in ("max_deviation_m", "min_clearance_m"):
            move = abs(coarse[key] - fine[key])
            assert move < FIGURE_PRECISION_M[row["label"]], (row["label"], key, move)
