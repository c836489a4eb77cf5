"""Dynamics rollout speed and integrator study (printed, not asserted).

    python benchmarks/dynamics.py                  # 20 s paper trajectory + MuJoCo C ratio
    python benchmarks/dynamics.py --step-study     # largest stable step, accuracy (slow: minutes)

Trajectory: the scenario (default configs/scenarios/paper_trajectory.toml: friction, linkage
damping, 700 g tool) as one jit-compiled `lax.scan`; "compile" is lower + compile of that
program, "wall" one run of the compiled program (planning excluded, timed apart).
MuJoCo C: the exported MJCF with spatial-tendon springs (driving cables) and fixed-tendon springs
(linkage), i.e. the frictionless, undamped cable network, tool on, released at rest from a small
perturbation with the motors holding; `mj_step` in this process, against our rollout of the same
frictionless arm from the same state. Reported as simulated seconds per wall second.
Batched rollouts (vmap, GPU): `python -m benchmarks.run` (trajectory and frictionless cases).
Step study: each integrator over a range of steps on the scenario; "stable" means the rollout
did not diverge (non-finite, joint angle or kinetic-energy limit); accuracy is the largest joint
angle difference to a reference run (the linearly implicit midpoint rule at 0.5 ms, which the
implicit Euler at 0.5 ms matches to 3e-6 rad). "ms/step" excludes the compile (first quarter).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.config.scenario import load_scenario
from sccm_jax.model import mjcf
from sccm_jax.sim import rollout as dy


def plan_and_settings(config: str, scenario_path: str):
    arm = sj.load_arm(config)
    scenario = load_scenario(scenario_path)
    arm = scenario.arm_for(arm)
    start = time.perf_counter()
    plan = dy.plan_scenario(arm, scenario)
    jax.block_until_ready(plan.motor)
    return arm, scenario, plan, time.perf_counter() - start


def n_samples(scenario, plan, settings) -> int:
    end = scenario.end_time or float(plan.time[-1])
    return int(np.ceil(end / settings.output_dt - 1e-9))


def compiled_rollout(arm, plan, settings, n):
    def run(arm, motor, theta0):
        return dy.motor_rollout(arm, plan.time, motor, theta0, None, n, settings)

    start = time.perf_counter()
    exe = jax.jit(run).lower(arm, plan.motor, plan.joint_angles[0]).compile()
    return exe, time.perf_counter() - start


def trajectory(args) -> None:
    arm, scenario, plan, t_plan = plan_and_settings(args.config, args.scenario)
    settings = scenario.settings
    n = n_samples(scenario, plan, settings)
    exe, t_compile = compiled_rollout(arm, plan, settings, n)
    start = time.perf_counter()
    carry, (theta, _) = exe(arm, plan.motor, plan.joint_angles[0])
    jax.block_until_ready(theta)
    wall = time.perf_counter() - start
    sim_s = n * settings.output_dt
    print(
        f"trajectory {scenario.name}: {sim_s:.1f} s simulated, {settings.integrator}, "
        f"h = {settings.time_step * 1e3:g} ms, Jacobian every {settings.jacobian_every} steps, "
        f"friction mu = {float(arm.hole_mu):.3f}"
    )
    print(f"  planning        {t_plan:8.2f} s (IK + cable lengths, {plan.time.shape[0]} samples)")
    print(f"  compile         {t_compile:8.2f} s")
    print(
        f"  wall            {wall:8.2f} s  ({sim_s / wall:.2f} simulated s per wall s, "
        f"{wall / (n * settings.output_every) * 1e3:.3f} ms per step)"
    )
    dev = np.abs(np.asarray(theta) - np.asarray(plan.joint_angles[1 : n + 1])).max()
    print(f"  failure: {dy.FAILURES[int(carry.failure)]}; max |theta - plan| {dev:.2e} rad")


def mujoco_ratio(args) -> None:
    import mujoco

    arm = sj.load_arm(args.config)
    arm = arm.replace(hole_mu=jnp.zeros(()), linkage_damping=jnp.zeros(()))
    rng = np.random.default_rng(0)
    theta0 = rng.uniform(-5e-4, 5e-4, 2 * arm.n_joints)  # cables stay taut (no compression)
    seconds = args.mujoco_seconds
    rest = mjcf.pretensioned_rest_lengths(arm)
    print(f"\nfrictionless arm, tendon springs, tool on, {seconds:g} s from a perturbed rest")
    mj_rates = {}
    for name, h in (("RK4", 1e-4), ("IMPLICITFAST", 2e-4), ("DISCRETE", 2e-3)):
        model, data = mjcf.load_mujoco(arm, tool=True, springs=True, tendon_rest=rest, timestep=h)
        model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{name}")
        data.qpos[:] = mjcf.theta_to_qpos(arm, theta0)
        steps = int(round(seconds / h))
        start = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        wall = time.perf_counter() - start
        ok = bool(np.all(np.isfinite(data.qpos))) and np.abs(data.qpos).max() < 1.0
        mj_rates[name] = seconds / wall if ok else None
        print(
            f"  MuJoCo C {name:13s} h = {h * 1e3:5.2f} ms: {seconds / wall:9.2f} sim s / wall s"
            f"  ({wall / steps * 1e6:6.1f} us per step){'' if ok else '  DIVERGED'}"
        )
    ours = {}
    runs = (
        ("linear_implicit_euler", 2e-3, 25),
        ("linear_implicit_midpoint", 2e-3, 25),
        ("semi_implicit_euler", 2e-4, 1),
    )
    for integ, h, je in runs:  # samples every 50 ms
        every = int(round(0.05 / h))
        settings = dy.Settings(integrator=integ, time_step=h, output_every=every, jacobian_every=je)
        n = int(round(seconds / settings.output_dt))
        motor = jnp.zeros((2, arm.n_cables))
        plan_time = jnp.array([0.0, 1.0])

        def run(arm, theta0, settings=settings, n=n, motor=motor, plan_time=plan_time):
            return dy.motor_rollout(arm, plan_time, motor, theta0, None, n, settings)

        exe = jax.jit(run).lower(arm, jnp.asarray(theta0)).compile()
        start = time.perf_counter()
        carry, (theta, _) = exe(arm, jnp.asarray(theta0))
        jax.block_until_ready(theta)
        wall = time.perf_counter() - start
        ours[integ] = seconds / wall
        print(
            f"  sccm_jax {integ:24s} h = {h * 1e3:5.2f} ms: {seconds / wall:9.2f} sim s / wall s"
            f"  ({wall / (n * settings.output_every) * 1e6:6.1f} us per step), "
            f"failure: {dy.FAILURES[int(carry.failure)]}"
        )
    for mj_name, rate in mj_rates.items():
        if rate:
            for integ, our in ours.items():
                print(f"  speed ratio MuJoCo C {mj_name} / sccm_jax {integ}: {rate / our:6.2f}")


STUDY = (  # the first entry is the reference
    ("linear_implicit_midpoint", 5e-4, 20),
    ("semi_implicit_euler", 5e-5, 1),
    ("semi_implicit_euler", 1e-4, 1),
    ("semi_implicit_euler", 2e-4, 1),
    ("semi_implicit_euler", 2.5e-4, 1),
    ("semi_implicit_euler", 5e-4, 1),
    ("linear_implicit_midpoint", 1e-3, 10),
    ("linear_implicit_midpoint", 2e-3, 1),
    ("linear_implicit_midpoint", 2e-3, 5),
    ("linear_implicit_midpoint", 2.5e-3, 4),
    ("linear_implicit_midpoint", 5e-3, 2),
    ("linear_implicit_midpoint", 1e-2, 1),
    ("linear_implicit_euler", 5e-4, 20),
    ("linear_implicit_euler", 1e-3, 10),
    ("linear_implicit_euler", 2e-3, 1),
    ("linear_implicit_euler", 2e-3, 5),
    ("linear_implicit_euler", 2.5e-3, 4),
    ("linear_implicit_euler", 5e-3, 2),
    ("linear_implicit_euler", 1e-2, 1),
)


def step_study(args) -> None:
    arm, scenario, plan, _ = plan_and_settings(args.config, args.scenario)
    end = min(args.study_seconds, float(plan.time[-1]))
    print(f"\nstep study on {scenario.name}, {end:g} s, friction mu = {float(arm.hole_mu):.3f}")
    print(
        f"{'integrator':26s} {'h [ms]':>7s} {'Jac/':>4s} {'result':>24s} {'max err':>9s}"
        f" {'ms/step':>8s}"
    )
    reference = None
    for integ, h, je in STUDY:
        settings = dy.Settings(
            integrator=integ, time_step=h, output_every=int(round(0.01 / h)), jacobian_every=je
        )
        marks = []
        sim = dy.simulate_plan(
            arm,
            plan,
            settings,
            end_time=end,
            chunks=4,
            raise_on_failure=False,
            progress=lambda _, marks=marks: marks.append(time.perf_counter()),
        )
        steps = (len(marks) - 1) / 4 * end / h
        per_step = (marks[-1] - marks[0]) / steps * 1e3 if len(marks) > 1 else float("nan")
        if reference is None:
            reference = sim
            err = "ref"
        else:
            k = min(len(sim.time), len(reference.time))
            err = f"{np.abs(sim.theta[:k] - reference.theta[:k]).max():9.2e}"
        result = "stable" if sim.failure == "none" else f"{sim.failure} @ {sim.failure_time:.3f} s"
        err = err if sim.failure == "none" else "-"
        print(
            f"{integ:26s} {h * 1e3:7.2f} {je:4d} {result:>24s} {err:>9s} {per_step:8.3f}",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/paper.toml")
    parser.add_argument("--scenario", default="configs/scenarios/paper_trajectory.toml")
    parser.add_argument("--device", default=None, help="cpu or gpu (default: JAX's default)")
    parser.add_argument("--mujoco-seconds", type=float, default=2.0)
    parser.add_argument("--no-trajectory", action="store_true", help="skip trajectory + MuJoCo")
    parser.add_argument("--step-study", action="store_true", help="integrator step study")
    parser.add_argument("--study-seconds", type=float, default=20.0)
    args = parser.parse_args()
    if args.device:
        jax.config.update("jax_default_device", jax.devices(args.device)[0])
    dev = jax.devices(args.device)[0] if args.device else jax.devices()[0]
    print(f"JAX {jax.__version__} on {dev.device_kind} ({dev.platform}), float64")
    if not args.no_trajectory:
        trajectory(args)
        mujoco_ratio(args)
    if args.step_study:
        step_study(args)


if __name__ == "__main__":
    main()
