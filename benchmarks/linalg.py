"""Cost of the deadlock fix (sccm_jax/model/linalg.py): one LAPACK call per matrix against
jaxlib's batched call, in the same process, on one device (where the batched call finishes).

Two workloads: (1) a scan of vmapped 60 x 60 solves (the step's system size); (2)
`sim.rollout.advance` of the paper arm vmapped over samples, traced once with
`sccm_jax.model.linalg.solve` and once with it replaced by `jnp.linalg.solve`. Prints wall
seconds per call (best of --repeat, interleaved) and the ratio::

    python benchmarks/linalg.py --batch 8 --steps 40
"""

from __future__ import annotations

import argparse
import time


def _best_pair(ref, new, arg, repeat: int) -> tuple[float, float]:
    """Best wall time of each over `repeat` interleaved calls (compiled first)."""
    import jax

    jax.block_until_ready(ref(arg))
    jax.block_until_ready(new(arg))
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeat):
        for fn, out in zip((ref, new), times, strict=True):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(arg))
            out.append(time.perf_counter() - t0)
    return min(times[0]), min(times[1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=8, help="samples vmap-ed together")
    p.add_argument("--steps", type=int, default=40, help="scan / integration steps")
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()

    import jax
    import jax.numpy as jnp

    import sccm_jax as sj
    from sccm_jax.model import linalg
    from sccm_jax.sim import rollout as dy

    n = 60
    a = jax.random.normal(jax.random.PRNGKey(0), (args.batch, n, n)) + n * jnp.eye(n)

    def scan_of(solve):
        def one(m):
            def body(x, _):
                return 0.5 * solve(m + 1e-3 * jnp.outer(x, x), x + 1.0), None

            return jax.lax.scan(body, jnp.zeros(n), None, length=args.steps)[0]

        return jax.jit(jax.vmap(one))

    rows = [("scan of solves", scan_of(jnp.linalg.solve), scan_of(linalg.solve), a)]

    arm = sj.load_arm("configs/paper.toml")
    motor = jnp.zeros(arm.n_cables)
    force_fn = dy.cable_force_fn(arm, jnp.array([0.0, 1.0]), jnp.stack([motor, motor]))
    settings = dy.Settings("linear_implicit_midpoint", 2e-3, output_every=args.steps)

    def rollout(theta0):
        return dy.advance(arm, force_fn, dy.initial_carry(theta0, None), 1, settings)[1][0]

    thetas = 0.01 * jnp.ones((args.batch, 2 * arm.n_joints))
    ours = jax.jit(jax.vmap(rollout)).lower(thetas).compile()  # with sccm_jax.linalg.solve
    original = linalg.solve
    linalg.solve = jnp.linalg.solve
    try:  # the same program with jaxlib's batched LAPACK call
        batched = jax.jit(jax.vmap(lambda t: rollout(t))).lower(thetas).compile()
    finally:
        linalg.solve = original
    rows.append(("rollout.advance, paper arm", batched, ours, thetas))

    dev = jax.devices()[0]
    print(f"device {dev}, batch {args.batch}, {args.steps} steps, best of {args.repeat}")
    print(f"{'workload':30s} {'batched [s]':>12s} {'per matrix [s]':>15s} {'ratio':>7s}")
    for name, ref, new, arg in rows:
        t_ref, t_new = _best_pair(ref, new, arg, args.repeat)
        print(f"{name:30s} {t_ref:12.4f} {t_new:15.4f} {t_new / t_ref:7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
