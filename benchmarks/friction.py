"""Friction law and integrator: speed and convergence on the 20 s paper trajectory (printed).

    python benchmarks/friction.py speed [end_s] [before]  # stick_slip vs regularized, one process
    python benchmarks/friction.py convergence    # h = 4, 2, 1, 0.5 ms; tool deviation, order
    python benchmarks/friction.py sigma          # Dahl presliding length: quick slit crossing
    python benchmarks/friction.py vs             # v_s of tanh(v / v_s): quick slit crossing
    python benchmarks/friction.py hysteresis     # loop against the rate (benchmarks/hysteresis.py)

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
from sccm_jax.sim import integrators
from sccm_jax.sim import rollout as dy

SCENARIO = "configs/scenarios/paper_trajectory.toml"


def setup():
    arm = sj.load_arm("configs/paper.toml")
    scenario = load_scenario(SCENARIO)
    arm = scenario.arm_for(arm)
    plan = dy.plan_scenario(arm, scenario)
    return arm, scenario, plan


def run(arm, plan, settings, end=20.0, autodiff_jacobians=False):
    """Compile and run the rollout; `autodiff_jacobians`: the stick_slip iteration matrix from
    `jax.jacfwd` of the force (the former route) instead of `stick_slip_tangent`."""
    n = int(round(end / settings.output_dt))

    def f(arm, motor, theta0):
        if not autodiff_jacobians:
            return dy.motor_rollout(arm, plan.time, motor, theta0, None, n, settings)
        model = dy.cable_force_model(arm, plan.time, motor, settings)._replace(jacobians=None)
        carry = integrators.initial_carry(arm, model, theta0, None, settings)
        carry, (theta, theta_dot, _) = integrators.advance(arm, model, carry, n, settings)
        return carry, (theta, theta_dot)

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


def speed(end="20", before="1"):
    """Compile and wall time of the compiled rollout over `end` seconds of the trajectory, one
    process: the stick_slip law (default hole law and presliding length, newton_max_iter 60 as
    the paper-trajectory scenario) under generalized-alpha with
    the closed-form iteration matrix and, unless before = "0", with the former `jax.jacfwd`
    one; the regularized law under generalized-alpha and under the linearly implicit Euler.
    Ratios against the regularized generalized-alpha run."""
    import os

    arm, scenario, plan = setup()
    end = float(end)
    sigma = dy.Settings().presliding_length
    stick = dy.Settings(
        "generalized_alpha", 2e-3, 5, 25, friction_law="stick_slip", newton_max_iter=60
    )
    cases = [(f"generalized_alpha, stick_slip (sigma {sigma:g} m)", stick, False)]
    if before != "0":
        cases.append(("  same, jacfwd iteration matrix (before)", stick, True))
    cases += [
        (
            "generalized_alpha, regularized",
            dy.Settings("generalized_alpha", 2e-3, 5, 25, friction_law="regularized"),
            False,
        ),
        (
            "linear_implicit_euler, regularized",
            dy.Settings("linear_implicit_euler", 2e-3, 5, 25, friction_law="regularized"),
            False,
        ),
    ]
    print(f"paper trajectory, {end:g} s, h = 2 ms, load average {os.getloadavg()[0]:.1f}")
    walls, tracks = {}, {}
    for name, s, autodiff in cases:
        theta, carry, c, w, steps = run(arm, plan, s, end, autodiff)
        walls[name], tracks[name] = w, theta
        dev = np.abs(theta - np.asarray(plan.joint_angles[1 : theta.shape[0] + 1])).max()
        print(
            f"{name:46s}: compile {c:6.1f} s, wall {w:7.2f} s ({w / steps * 1e3:.3f} ms/step), "
            f"failure {dy.FAILURES[int(carry.failure)]} (t = {float(carry.failure_time):g} s), "
            f"max|theta - plan| {dev:.3e} rad, "
            f"load {os.getloadavg()[0]:.1f}",
            flush=True,
        )
    names = list(walls)
    ref = "generalized_alpha, regularized"
    for name in names:
        print(f"ratio {name.strip()} / {ref}: {walls[name] / walls[ref]:.2f}")
    if before != "0":
        diff = np.abs(tracks[names[0]] - tracks[names[1]]).max()
        print(f"stick_slip closed-form vs jacfwd iteration matrix: max |d theta| {diff:.2e} rad")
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


def vs(
    values="1e-3,3e-4,1e-4,3e-5,1e-5",
    integrators="linear_implicit_euler,generalized_alpha",
    quick="1",
    h_ms="",
    jacobian_every="",
):
    """Convergence in the regularization width v_s [m/s] of the regularized law
    (kappa = tanh(v / v_s), `arm.sliding_velocity_scale`): the slit crossing (quick horizon
    unless quick = 0) under each integrator and each time step of `h_ms` (comma list [ms];
    "": the scenario's), first contact, smallest clearance, largest tool deviation, amplitude.
    v_s is an Arm leaf, so one compiled program per (integrator, h) serves every value; the
    plan and the start equilibrium (kappa = 0 at rest) do not depend on it. The output grid
    stays the scenario's (20 ms), the Jacobian refresh every 20 ms unless `jacobian_every`
    (steps) is given."""
    import dataclasses

    from sccm_jax.studies import slit as sl

    arm = sj.load_arm("configs/paper.toml")
    scenario = sl.load_scenario("configs/scenarios/slit_crossing.toml", quick=quick == "1")
    crossing = sl.prepare_crossing(arm, scenario)
    base = dataclasses.replace(scenario.settings, friction_law="regularized")
    steps = [float(x) * 1e-3 for x in h_ms.split(",")] if h_ms else [base.time_step]
    print(
        f"slit crossing ({'quick' if quick == '1' else 'full'}), regularized law, "
        f"config v_s = {float(arm.sliding_velocity_scale):g} m/s"
    )
    print(
        f"Jacobian every {jacobian_every or '20 ms'}\n"
        "| integrator | h [ms] | v_s [m/s] | first contact [s] | smallest clearance [mm] "
        "| max deviation [mm] | amplitude [mm] | failure | (compile +) wall [s] |"
    )
    for name in integrators.split(","):
        for h in steps:
            every = int(round(base.output_dt / h))
            jac = int(jacobian_every) if jacobian_every else every
            s = dataclasses.replace(
                base, integrator=name, time_step=h, output_every=every, jacobian_every=jac
            )
            f = jax.jit(sl.crossing_sample, static_argnames="settings")
            for v in values.split(","):
                t0 = time.perf_counter()
                a = arm.replace(sliding_velocity_scale=jnp.asarray(float(v)))
                m = jax.tree.map(np.asarray, f(a, crossing, settings=s))
                w = time.perf_counter() - t0
                print(
                    f"| {name} | {1e3 * h:g} | {v} | {float(m.first_contact_time):.3f} | "
                    f"{1e3 * float(m.min_clearance):.4f} | {1e3 * float(m.max_deviation):.4f} | "
                    f"{1e3 * float(m.amplitude):.4f} | {dy.FAILURES[int(m.failure)]} | {w:.0f} |",
                    flush=True,
                )


def hysteresis(*args):
    """The hysteresis-rate study: `benchmarks/hysteresis.py` (its docstring)."""
    from benchmarks.hysteresis import hysteresis as study

    study(*args)


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "speed"
    {
        "speed": speed,
        "convergence": convergence,
        "slit": slit,
        "hysteresis": hysteresis,
        "sigma": sigma,
        "vs": vs,
    }[what](*sys.argv[2:])
