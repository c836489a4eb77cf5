"""Share of the implicit step's 60 x 60 solve in one rollout step (linear implicit Euler).

    python benchmarks/step_solve.py [--batch 1,64] [--repeat 20]

The step (`sim.rollout.step`, paper arm, friction, tool, Jacobians given as in the steps that
reuse them) solves ``(M + h D + h^2 K) dv = h (g - h K v)`` with `model.linalg.solve` (one LU
per matrix). Times, as jit(vmap) at each batch, best of --repeat (microseconds per batched
call; the machine is shared, so compare rows of one run only):

* the whole step with its LU solve;
* the same step with the solve replaced by a diagonal scaling (``rhs / diag(lhs)``: same
  inputs and outputs, no factorization): the rest of the step;
* the LU solve (`model.linalg.solve`) alone on the step's matrix (``M + h D + h^2 K`` at
  the sample's state);
* the batched jaxlib solve (`jnp.linalg.solve`) and a Cholesky solve of the same matrix (only
  valid where the matrix is symmetric positive definite: here D is not symmetric under
  friction, so this row is a lower bound on what a symmetric factorization could give).

share = (whole - rest) / whole. The rows are timed round-robin, so that load from other
processes hits them alike.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _best(calls, repeat: int) -> list[float]:
    """Best wall time of each (fn, args) over `repeat` rounds, interleaved (compiled first)."""
    import jax

    for fn, args in calls:
        jax.block_until_ready(fn(*args))
    best = [float("inf")] * len(calls)
    for _ in range(repeat):
        for i, (fn, args) in enumerate(calls):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", default="1,64")
    p.add_argument("--repeat", type=int, default=20)
    args = p.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    import sccm_jax as sj
    from sccm_jax.config.scenario import load_scenario
    from sccm_jax.model import chain, linalg
    from sccm_jax.sim import rollout as dy

    scenario = load_scenario("configs/scenarios/paper_trajectory.toml")
    arm = scenario.arm_for(sj.load_arm("configs/paper.toml"))
    # the linearly implicit step (`dy.step`), not the scenario's generalized_alpha
    settings = dataclasses.replace(
        scenario.settings, integrator="linear_implicit_euler", friction_law="regularized"
    )
    h = settings.time_step
    plan_time = jnp.array([0.0, 100.0])

    def parts(th, td, m):
        f = dy.cable_force_fn(arm, plan_time, jnp.stack([m, m]))
        jac = dy.force_jacobians(f, th, td, 0.0)
        return f, jac

    def whole(th, td, m, k, d):
        f = dy.cable_force_fn(arm, plan_time, jnp.stack([m, m]))
        return dy.step(arm, f, th, td, 0.0, settings, (k, d))

    def lhs_of(th, td, k, d):
        mass = chain.mass_matrix(arm, th + h * td, tool=settings.tool)
        return mass + h * d + h * h * k

    def cholesky(a, b):
        a = 0.5 * (a + a.T)  # timing only (module docstring)
        return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a), b)

    rng = np.random.default_rng(0)
    print(f"device {jax.devices()[0]}, best of {args.repeat} (interleaved), us per batched call")
    print(
        f"{'batch':>5s} {'whole':>9s} {'rest':>9s} {'LU alone':>9s} {'jnp LU':>9s} "
        f"{'Cholesky':>9s} {'share':>6s}"
    )
    for batch in [int(b) for b in args.batch.split(",") if b]:
        th = jnp.asarray(rng.uniform(-0.05, 0.05, (batch, 2 * arm.n_joints)))
        td = jnp.asarray(rng.uniform(-0.05, 0.05, (batch, 2 * arm.n_joints)))
        m = jnp.asarray(rng.uniform(-1e-3, 1e-3, (batch, arm.n_cables)))
        k, d = jax.jit(jax.vmap(lambda a, b, c: parts(a, b, c)[1]))(th, td, m)
        step_args = (th, td, m, k, d)
        full = jax.jit(jax.vmap(whole)).lower(*step_args).compile()
        original = linalg.solve
        linalg.solve = lambda a, b: b / jnp.diagonal(a)
        try:
            rest = jax.jit(jax.vmap(whole)).lower(*step_args).compile()
        finally:
            linalg.solve = original
        solve_args = (jax.jit(jax.vmap(lhs_of))(th, td, k, d), td)
        calls = [(full, step_args), (rest, step_args)]
        calls += [
            (jax.jit(jax.vmap(f)), solve_args) for f in (linalg.solve, jnp.linalg.solve, cholesky)
        ]
        t_whole, t_rest, *row = _best(calls, args.repeat)
        us = [1e6 * t for t in (t_whole, t_rest, *row)]
        share = (t_whole - t_rest) / t_whole
        print(f"{batch:5d} " + " ".join(f"{u:9.1f}" for u in us) + f" {share:6.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
