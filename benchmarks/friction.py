"""Friction law and integrator: speed and convergence on the 20 s paper trajectory (printed).

    python benchmarks/friction.py speed          # new law vs old, same process
    python benchmarks/friction.py convergence    # h = 4, 2, 1, 0.5 ms; tool deviation, order
    python benchmarks/friction.py sigma          # Dahl presliding length: quick slit crossing

Speed: compile and wall time of the compiled 20 s rollout (`dynamics.motor_rollout`, one
`lax.scan`), the stick-slip law with generalized-alpha against the regularized law (tanh(v / v_s))
under generalized-alpha and under the former default (linearly implicit Euler, Jacobian every
25 steps). Convergence: tool-centre position (P_N + tool) against the finest step, the observed
order ``log2(e(2h) / e(h))``.
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.config.scenario import load_scenario
from sccm_jax.model.clearance import tool_centre
from sccm_jax.sim import rollout as dy

SCENARIO = "configs/scenarios/paper_trajectory.toml"


def setup():
    arm = sj.load_arm("configs/paper.toml")
    scenario = load_scenario(SCENARIO)
    arm = scenario.arm_for(arm)
    plan = dy.plan_scenario(arm, scenario)
    return arm, scenario, plan


def run(arm, plan, settings, end=20.0):
    n = int(round(end / settings.output_dt))

    def f(arm, motor, theta0):
        return dy.motor_rollout(arm, plan.time, motor, theta0, None, n, settings)

    t0 = time.perf_counter()
    exe = jax.jit(f).lower(arm, plan.motor, plan.joint_angles[0]).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    carry, (theta, _) = exe(arm, plan.motor, plan.joint_angles[0])
    theta = np.asarray(jax.block_until_ready(theta))
    wall = time.perf_counter() - t0
    return theta, carry, compile_s, wall, n * settings.output_every


def tool_track(arm, theta):
    return np.asarray(jax.jit(jax.vmap(lambda th: tool_centre(arm, *sj.end_pose(arm, th))))(theta))


def speed(end="20"):
    """Compile and wall time of the compiled rollout over `end` seconds of the trajectory: the
    stick_slip law (Dahl, default presliding length) and the regularized law under
    generalized-alpha, and the regularized law under the linearly implicit Euler, one process."""
    import os

    arm, scenario, plan = setup()
    end = float(end)
    sigma = dy.Settings().presliding_length
    cases = [
        (
            f"generalized_alpha, stick_slip (sigma {sigma:g} m)",
            dy.Settings("generalized_alpha", 2e-3, 5, 25, friction_law="stick_slip"),
        ),
        (
            "generalized_alpha, regularized",
            dy.Settings("generalized_alpha", 2e-3, 5, 25, friction_law="regularized"),
        ),
        (
            "linear_implicit_euler, regularized",
            dy.Settings("linear_implicit_euler", 2e-3, 5, 25, friction_law="regularized"),
        ),
    ]
    print(f"paper trajectory, {end:g} s, h = 2 ms, load average {os.getloadavg()[0]:.1f}")
    walls = {}
    for name, s in cases:
        theta, carry, c, w, steps = run(arm, plan, s, end)
        walls[name] = w
        dev = np.abs(theta - np.asarray(plan.joint_angles[1 : theta.shape[0] + 1])).max()
        print(
            f"{name:46s}: compile {c:6.1f} s, wall {w:6.2f} s ({w / steps * 1e3:.3f} ms/step), "
            f"failure {dy.FAILURES[int(carry.failure)]}, max|theta - plan| {dev:.3e} rad",
            flush=True,
        )
    names = list(walls)
    print(
        "ratio stick_slip / regularized (generalized_alpha): "
        f"{walls[names[0]] / walls[names[1]]:.2f}"
    )
    print(
        f"ratio stick_slip / regularized (implicit Euler): {walls[names[0]] / walls[names[2]]:.2f}"
    )
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


def convergence(law="stick_slip", integrator="generalized_alpha"):
    arm, scenario, plan = setup()
    tracks = {}
    for h in (4e-3, 2e-3, 1e-3, 5e-4):
        s = dy.Settings(
            integrator, h, int(round(0.01 / h)), max(1, int(round(0.05 / h))), friction_law=law
        )
        theta, carry, c, w, _ = run(arm, plan, s)
        tracks[h] = tool_track(arm, theta)
        print(
            f"  h = {h * 1e3:g} ms: failure {dy.FAILURES[int(carry.failure)]}, wall {w:.1f} s",
            flush=True,
        )
    ref = tracks[5e-4]
    plan_tool = tool_track(arm, jnp.asarray(plan.joint_angles[1 : ref.shape[0] + 1]))
    print(
        f"{integrator}, {law}: max |tool - plan| at 0.5 ms "
        f"{1e3 * np.abs(ref - plan_tool).max():.4f} mm"
    )
    errs = {}
    for h in (4e-3, 2e-3, 1e-3):
        errs[h] = np.linalg.norm(tracks[h] - tracks[h / 2], axis=1).max()
    for h in (4e-3, 2e-3, 1e-3):
        order = np.log2(errs[h] / errs[h / 2]) if h / 2 in errs else float("nan")
        print(f"| {h * 1e3:g} vs {h * 0.5e3:g} ms | {1e3 * errs[h]:.3e} mm | {order:.2f} |")


def slit(law="stick_slip", integrator="generalized_alpha", steps="4,2,1,0.5"):
    """Slit crossing (configs/scenarios/slit_crossing.toml, full horizon) at several steps:
    first contact, smallest clearance, largest tool deviation, amplitude (20 ms output grid)."""
    import dataclasses

    from sccm_jax.studies import slit as sl

    arm = sj.load_arm("configs/paper.toml")
    scenario = sl.load_scenario("configs/scenarios/slit_crossing.toml")
    crossing = sl.prepare_crossing(arm, scenario)
    print(f"slit crossing, {integrator}, {law}")
    print(
        "| h [ms] | first contact [s] | smallest clearance [mm] | max deviation [mm] "
        "| amplitude [mm] | failure | wall [s] |"
    )
    for h_ms in (float(x) for x in steps.split(",")):
        h = h_ms * 1e-3
        s = dataclasses.replace(
            scenario.settings,
            integrator=integrator,
            friction_law=law,
            time_step=h,
            output_every=int(round(0.02 / h)),
            jacobian_every=max(1, int(round(0.02 / h))),
        )
        t0 = time.perf_counter()
        m = jax.tree.map(
            np.asarray, jax.jit(sl.crossing_sample, static_argnames="settings")(arm, crossing, s)
        )
        w = time.perf_counter() - t0
        print(
            f"| {h_ms:g} | {float(m.first_contact_time):.3f} | "
            f"{1e3 * float(m.min_clearance):.4f} | "
            f"{1e3 * float(m.max_deviation):.4f} | {1e3 * float(m.amplitude):.4f} | "
            f"{dy.FAILURES[int(m.failure)]} | {w:.0f} |",
            flush=True,
        )


def hysteresis(periods="4,8,16"):
    """Dynamic bend-and-return cycles of segment 0 (first segment of the paper arm, its three
    cables; joint legs with minimum-jerk timing, motors on l(theta_plan) - l(0)) at several
    periods: loop area of the bending angle against the pulling cable's take-up, and the
    pulling cable's motor/anchor tension ratio against the capstan bounds
    ``exp(+-mu sum eta)`` (sliding: on the bound; after the reversal: inside)."""
    from sccm_jax.planning import Waypoint, plan_trajectory

    from sccm_jax.model import friction
    from sccm_jax.studies.hysteresis import leading_segments, loop_area

    arm = leading_segments(sj.load_arm("configs/paper.toml"), 1)
    amp = np.deg2rad(20.0)
    top = np.array([[amp, 0.0]])
    horizon = 2 * max(float(x) for x in periods.split(",")) + 2.0
    settings = dy.Settings("generalized_alpha", 2e-3, 5, 5, friction_law="stick_slip")
    print(f"hysteresis, {arm.name}, 20 deg bend and back, {settings.integrator} 2 ms, stick_slip")
    print(
        "| period [s] | loop area [mm deg] | ratio/bound mid-up | ratio/bound mid-down |"
        " max ratio/bound | min ratio/bound | failure |"
    )
    for period in (float(x) for x in periods.split(",")):
        wps = [
            Waypoint(0.0, np.zeros((1, 2))),
            Waypoint(period / 2, top, leg="joint"),
            Waypoint(period, np.zeros((1, 2)), leg="joint"),
            Waypoint(horizon, np.zeros((1, 2)), leg="joint"),
        ]
        plan = plan_trajectory(arm, wps)
        sim = dy.simulate_plan(arm, plan, settings, end_time=horizon, raise_on_failure=False)
        take = -np.asarray(sim.motor)
        y = int(np.argmax(take[np.searchsorted(sim.time, period / 2)]))
        bend = np.degrees(
            np.asarray(jax.vmap(lambda th: sj.segment_angles(arm, th)[0, 0])(sim.theta))
        )
        keep = sim.time <= period
        area = loop_area(1e3 * take[keep, y], bend[keep])
        wrap = np.asarray(jax.vmap(lambda th: friction.hole_wrap_angles(arm, th))(sim.theta))
        total = float(arm.hole_mu) * wrap[:, y].sum(axis=(1, 2))
        ratio = sim.motor_tension[:, y] / sim.anchor_tension[:, y]
        use = np.log(ratio) / np.where(total > 0, total, np.inf)  # +1 / -1: on the bound
        up, down = np.searchsorted(sim.time, [period / 4, 3 * period / 4])
        print(
            f"| {period:g} | {area:.4f} | {use[up]:+.6f} | {use[down]:+.6f} | "
            f"{use[keep].max():+.6f} | {use[keep].min():+.6f} | {sim.failure} |",
            flush=True,
        )


def sigma(values="1e-4,3e-5,1e-5,3e-6,1e-6", quick="1", h_ms=""):
    """Convergence in the Dahl presliding length sigma of the stick_slip law: the slit crossing
    (quick horizon unless quick = 0) under generalized-alpha, first contact, smallest clearance,
    largest tool deviation; the regularized law under the scenario's integrator for reference."""
    import dataclasses

    from sccm_jax.studies import slit as sl

    arm = sj.load_arm("configs/paper.toml")
    scenario = sl.load_scenario("configs/scenarios/slit_crossing.toml", quick=quick == "1")
    crossing = sl.prepare_crossing(arm, scenario)
    base = scenario.settings
    if h_ms:
        h = float(h_ms) * 1e-3
        every = int(round(base.output_dt / h))
        base = dataclasses.replace(base, time_step=h, output_every=every, jacobian_every=every)
    alpha = dataclasses.replace(
        base,
        integrator="generalized_alpha",
        friction_law="stick_slip",
        jacobian_every=5 * base.output_every,
    )
    cases = [
        (f"stick_slip sigma = {v} m", dataclasses.replace(alpha, presliding_length=float(v)))
        for v in values.split(",")
    ]
    cases.append((f"regularized, {base.integrator}", base))
    print(f"slit crossing ({'quick' if quick == '1' else 'full'}), h = {1e3 * base.time_step:g} ms")
    print(
        "| law | first contact [s] | smallest clearance [mm] | max deviation [mm] | failure "
        "| compile + wall [s] |"
    )
    for name, s in cases:
        t0 = time.perf_counter()
        m = jax.tree.map(
            np.asarray, jax.jit(sl.crossing_sample, static_argnames="settings")(arm, crossing, s)
        )
        w = time.perf_counter() - t0
        print(
            f"| {name} | {float(m.first_contact_time):.3f} | {1e3 * float(m.min_clearance):.4f} | "
            f"{1e3 * float(m.max_deviation):.4f} | {dy.FAILURES[int(m.failure)]} | {w:.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "speed"
    {
        "speed": speed,
        "convergence": convergence,
        "slit": slit,
        "hysteresis": hysteresis,
        "sigma": sigma,
    }[what](*sys.argv[2:])
