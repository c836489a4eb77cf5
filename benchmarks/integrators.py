"""Generalized-alpha (sim/integrators.py): cost of the Newton solve, order of convergence,
energy and numerical dissipation (printed; docs/dynamics.md, "Generalized-alpha: evidence").

    python benchmarks/integrators.py lu            # LU reused vs refactored per solve, ms/step
    python benchmarks/integrators.py order         # frictionless arm, h = 4, 2, 1, 0.5 ms
    python benchmarks/integrators.py paper         # paper trajectory, regularized law, 4 steps
    python benchmarks/integrators.py slit          # quick slit crossing, regularized law
    python benchmarks/integrators.py energy        # drift through slack cables, 20 s
    python benchmarks/integrators.py dissipation   # energy lost in 1 s against rho_inf (+ plot)
    python benchmarks/integrators.py default       # implicit Euler vs gen-alpha: loss, ms/step

Observed order between successive steps: ``log2(|x(2h) - x(h)| / |x(h) - x(h/2)|)`` (no
reference solution needed: for an order-p method the differences fall 2^p per halving).
"""

from __future__ import annotations

import contextlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.config.scenario import load_scenario
from sccm_jax.model import linalg
from sccm_jax.model.clearance import tool_centre
from sccm_jax.sim import rollout as dy

SCENARIO = "configs/scenarios/paper_trajectory.toml"
STEPS_MS = (4.0, 2.0, 1.0, 0.5)


def paper_setup():
    arm = sj.load_arm("configs/paper.toml")
    scenario = load_scenario(SCENARIO)
    arm = scenario.arm_for(arm)
    return arm, dy.plan_scenario(arm, scenario)


def paper_run(arm, plan, settings, end):
    """Compiled rollout of the plan to `end` [s]: (theta, carry, compile [s], wall [s], steps)."""
    n = int(round(end / settings.output_dt))

    def f(arm, motor, theta0):
        return dy.motor_rollout(arm, plan.time, motor, theta0, None, n, settings)

    t0 = time.perf_counter()
    exe = jax.jit(f).lower(arm, plan.motor, plan.joint_angles[0]).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    carry, (theta, _) = exe(arm, plan.motor, plan.joint_angles[0])
    theta = np.asarray(jax.block_until_ready(theta))
    return theta, carry, compile_s, time.perf_counter() - t0, n * settings.output_every


@contextlib.contextmanager
def factor_per_solve():
    """The code before the factor/solve pair: every Newton solve refactors its matrix."""
    kept = linalg.lu_solve
    linalg.lu_solve = lambda factors, b: linalg.solve(factors.matrix, b)
    try:
        yield
    finally:
        linalg.lu_solve = kept


def lu(end="0.6"):
    """ms/step of generalized-alpha (regularized law, 2 ms, Jacobian every 25 steps) on the
    first `end` seconds of the paper trajectory, LU reused against refactored at every solve."""
    arm, plan = paper_setup()
    s = dy.Settings("generalized_alpha", 2e-3, 5, 25, friction_law="regularized")
    results = {}
    for name in ("reused", "per solve", "reused", "per solve"):  # twice: load drifts
        ctx = factor_per_solve() if name == "per solve" else contextlib.nullcontext()
        with ctx:
            theta, carry, c, w, steps = paper_run(arm, plan, s, float(end))
        results.setdefault(name, []).append((w / steps * 1e3, theta))
        print(
            f"  {name:10s}: compile {c:5.1f} s, {w / steps * 1e3:.3f} ms/step "
            f"({steps} steps), failure {dy.FAILURES[int(carry.failure)]}",
            flush=True,
        )
    best = {k: min(v[0] for v in vals) for k, vals in results.items()}
    diff = np.abs(results["reused"][0][1] - results["per solve"][0][1]).max()
    print(
        f"LU reused {best['reused']:.3f} ms/step, per solve {best['per solve']:.3f} ms/step: "
        f"ratio {best['per solve'] / best['reused']:.2f}; max |dtheta| {diff:.1e} rad"
    )


def tool_track(arm, theta):
    return np.asarray(jax.jit(jax.vmap(lambda th: tool_centre(arm, *sj.end_pose(arm, th))))(theta))


def order_table(rows, unit):
    """rows: {h_ms: value (scalar or array)}; prints | h | value | diff to h/2 | order |."""
    hs = sorted(rows, reverse=True)
    diffs = [np.abs(np.asarray(rows[a]) - np.asarray(rows[b])).max() for a, b in zip(hs, hs[1:])]
    for i, (a, b) in enumerate(zip(hs, hs[1:])):
        order = np.log2(diffs[i - 1] / diffs[i]) if i else float("nan")
        print(f"| {a:g} vs {b:g} | {diffs[i]:.3e} {unit} | {order:.2f} |")
    return diffs


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "lu"
    globals()[what](*sys.argv[2:])
