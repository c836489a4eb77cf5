"""Where the asynchronous sticking-law rollouts spend their time (issue 14's GPU target).

The workload ``async_profile`` of `benchmarks.run`: `batch` rollouts of the paper trajectory
(sticking law, generalized-alpha, `sim.asynchronous` at `wait`) in chunks of `chunk_seconds`,
each chunk timed with the batch's `asynchronous.Counts` (ticks: batched evaluations; rounds:
batched refactorings; splits: rounds with half steps), then the parts of a tick and of a round
timed alone as jit(vmap) over the rollouts' state after the last chunk: one Newton evaluation,
one refactoring, and their pieces (force, closed-form Jacobians, mass matrix, inverse dynamics,
LU factor and solve). With ``trace`` the chunk ``trace_chunk`` runs under the JAX
profiler and its device kernels are summarized (`benchmarks.trace`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Iterator

import jax
import jax.numpy as jnp

import sccm_jax as sj
from benchmarks import trace as trace_tools
from benchmarks.workloads import CONFIG, TRAJECTORY, _block, _pretensions, row, timed_part
from sccm_jax.config.scenario import load_scenario
from sccm_jax.model import linalg
from sccm_jax.model.chain import inverse_dynamics_and_energy, mass_matrix
from sccm_jax.sim import asynchronous, integrators
from sccm_jax.sim import rollout as dy


def async_profile(case: dict) -> Iterator[dict]:
    """case: batch (1024), seconds (0.6), chunk_seconds (0.1), wait (0.5), trace (False: the
    trace goes to $OUT/trace, or /tmp/trace without OUT), trace_chunk (3), repeats (10)."""
    batch = case.get("batch", 1024)
    arm = sj.load_arm(CONFIG)
    scenario = load_scenario(TRAJECTORY)
    arm = scenario.arm_for(arm)
    plan = _block(dy.plan_scenario(arm, scenario))
    settings = dataclasses.replace(
        scenario.settings,
        integrator="generalized_alpha",
        friction_law="stick_slip",
        newton_max_iter=60,
    )
    chunk_s = case.get("chunk_seconds", 0.1)
    per_chunk = int(round(chunk_s / settings.output_dt))
    n_chunks = int(round(case.get("seconds", 0.6) / chunk_s))
    steps = per_chunk * settings.output_every
    wait = case.get("wait", 0.5)
    pretension = _pretensions(arm, batch)
    thetas = jnp.broadcast_to(plan.joint_angles[0], (batch, 2 * arm.n_joints))

    def arm_of(f0):
        return arm.replace(cable_pretension=jnp.full(arm.n_cables, f0))

    def model_of(a):
        return dy.cable_force_model(a, plan.time, plan.motor, settings)

    def one(f0, carry):
        a = arm_of(f0)
        final, _, counts = asynchronous.advance_counted(
            a, model_of(a), carry, per_chunk, settings, axis_name="rollouts", wait=wait
        )
        return final, counts

    def start(f0, th):
        a = arm_of(f0)
        return dy.start_carry(a, model_of(a), th, None, settings)

    carry = jax.tree.map(jnp.copy, jax.vmap(start)(pretension, thetas))
    begin = time.perf_counter()
    exe = (
        jax.jit(jax.vmap(one, axis_name="rollouts"), donate_argnums=1)
        .lower(pretension, carry)
        .compile()
    )
    compile_s = time.perf_counter() - begin
    trace_dir = os.path.join(os.environ.get("OUT", "/tmp"), "trace") if case.get("trace") else None
    trace_chunk = case.get("trace_chunk", 3)
    for k in range(n_chunks):
        begin = time.perf_counter()
        if trace_dir and k == trace_chunk:
            carry, counts = trace_tools.capture(trace_dir, exe, pretension, carry)
        else:
            carry, counts = _block(exe(pretension, carry))
        wall = time.perf_counter() - begin
        ticks, rounds, splits = (int(x[0]) for x in counts)
        traced = " (traced)" if trace_dir and k == trace_chunk else ""
        yield row(
            "async profile",
            f"chunk {k}: {k * chunk_s:.2f}-{(k + 1) * chunk_s:.2f} s{traced}",
            batch,
            compile_s=compile_s if k == 0 else None,
            rate=batch * chunk_s / wall,
            unit="sim s/s",
            wall_s=wall,
            notes=(
                f"{ticks / steps:.2f} ticks and {rounds / steps:.2f} rounds per step, "
                f"{splits} split rounds; {1e3 * wall / steps:.2f} ms per step; "
                f"{int(jnp.sum(carry.failure != 0))} stopped"
            ),
        )
    if trace_dir:
        summary = trace_tools.summarize(trace_dir)
        with open(os.path.join(trace_dir, "summary.json"), "w") as f:
            json.dump(summary, f, indent=1)
        print(trace_tools.render(summary), flush=True)
    yield from _parts(arm_of, model_of, pretension, carry, settings, case.get("repeats", 10))


def _parts(arm_of, model_of, pretension, carry, settings, repeats) -> Iterator[dict]:
    """Each part of a tick and of a round as its own jit(vmap) at the rollouts' state."""
    h = settings.time_step
    coef = integrators.coefficients(settings.rho_inf)

    def end(c):  # the step end at the predictor, and its time
        t = c.step * h
        theta, v, _ = integrators._kinematics(c, integrators.predictor(c, settings), h, coef)
        return theta, v, t + h

    def evaluate(f0, c):
        a = arm_of(f0)
        m = model_of(a)
        n = integrators._newton_start(m, c, c.lu, settings)
        return integrators._newton_evaluate(a, m, c, c.step * h, settings, n, True, False)

    def refactor(f0, c):
        a = arm_of(f0)
        m = model_of(a)
        n = integrators._newton_start(m, c, c.lu, settings)
        return integrators._newton_refactor(a, m, c, c.step * h, settings, n, False)

    def force(f0, c):
        a = arm_of(f0)
        theta, v, t = end(c)
        return model_of(a).force(theta, v, t, c.friction)

    def jacobians(f0, c):
        a = arm_of(f0)
        theta, v, t = end(c)
        return model_of(a).jacobians(theta, v, t, c.friction)

    def mass(f0, c):
        a = arm_of(f0)
        theta, _, _ = end(c)
        return mass_matrix(a, theta, tool=settings.tool, backend=settings.backend)

    def inverse(f0, c):
        a = arm_of(f0)
        theta, v, _ = end(c)
        chain = dict(tool=settings.tool, backend=settings.backend)
        return inverse_dynamics_and_energy(a, theta, v, c.acceleration, **chain)

    def factor(f0, c):
        a = arm_of(f0)
        theta, _, _ = end(c)
        m = mass_matrix(a, theta, tool=settings.tool, backend=settings.backend)
        return linalg.lu_factor(m)

    def solve(f0, c):
        return linalg.lu_solve(c.lu, c.acceleration)

    parts = [
        ("tick part: one Newton evaluation", evaluate),
        ("round part: one refactoring (Jacobians, mass matrix, LU, solve)", refactor),
        ("piece: sticking-law force", force),
        ("piece: closed-form Jacobians K, D", jacobians),
        ("piece: mass matrix", mass),
        ("piece: inverse dynamics + energy", inverse),
        ("piece: mass matrix + LU factor", factor),
        ("piece: LU solve", solve),
    ]
    for name, fn in parts:
        yield timed_part("async profile", name, fn, (pretension, carry), repeats, counts=False)
