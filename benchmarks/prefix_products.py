"""Prefix products of the link rotations (`kinematics.prefix_products`) against the variants
it replaced, batched: compile and run time of jit(vmap) at a batch (one variant per process,
so that one that compiles for minutes can be killed alone).

    python -m benchmarks.prefix_products VARIANT [--batch 1024]

VARIANT: "scan-matmul" (`lax.associative_scan` of `jnp.matmul`, before session 11),
"scan-small" (the same scan of `kinematics.small_matmul`), "doubling" (`kinematics._doubling`),
"package" (`kinematics.prefix_products`: the scan on the CPU, doubling elsewhere),
"inverse-dynamics" (the package's `inverse_dynamics_and_energy` of the paper arm with tool),
"jacobians" and "force" (`stick_slip_jacobians`, `stick_slip_forces` from the relaxed state):
these two check that the package's cable forces compile in seconds for the device.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.model import kinematics
from sccm_jax.model.chain.recursive import inverse_dynamics_and_energy

VARIANTS = {
    "scan-matmul": lambda m: jax.lax.associative_scan(jnp.matmul, m),
    "scan-small": lambda m: jax.lax.associative_scan(kinematics.small_matmul, m),
    "doubling": kinematics._doubling,
    "package": kinematics.prefix_products,
}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variant", choices=[*VARIANTS, "inverse-dynamics", "jacobians", "force"])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    arm = sj.load_arm("configs/paper.toml")
    n2 = 2 * arm.n_joints
    theta = jnp.asarray(rng.uniform(-0.2, 0.2, (args.batch, n2)))
    if args.variant in ("jacobians", "force"):
        from sccm_jax.model.stick_slip import relaxed_state, stick_slip_forces
        from sccm_jax.model.stick_slip_tangent import stick_slip_jacobians

        law = stick_slip_jacobians if args.variant == "jacobians" else stick_slip_forces

        def fn(th):
            motor = 1e-3 * th[: arm.n_cables]
            state = relaxed_state(arm, 0.5 * th, motor)
            return law(arm, th, 0.3 * th, motor, state)

        inputs = theta
    elif args.variant == "inverse-dynamics":

        def fn(th):
            return inverse_dynamics_and_energy(arm, th, 0.3 * th, 2.0 * th, tool=True)

        inputs = theta
    else:
        one = VARIANTS[args.variant]

        def fn(th):
            t1, t2 = kinematics.joint_pairs(arm, th)
            local = jax.vmap(lambda a, b: kinematics.rot_x(b) @ kinematics.rot_y(a))(t1, t2)
            return one(local)

        inputs = theta
    begin = time.perf_counter()
    exe = jax.jit(jax.vmap(fn)).lower(inputs).compile()
    compile_s = time.perf_counter() - begin
    jax.block_until_ready(exe(inputs))
    best = np.inf
    for _ in range(args.repeats):
        begin = time.perf_counter()
        jax.block_until_ready(exe(inputs))
        best = min(best, time.perf_counter() - begin)
    ref = jax.jit(jax.vmap(lambda th: kinematics.link_frames(arm, th)[1]))(theta)
    note = ""
    if args.variant in VARIANTS:
        err = float(jnp.max(jnp.abs(exe(inputs) - ref)))
        note = f", max |R - link_frames| {err:.1e}"
    print(
        f"{args.variant:18s} batch {args.batch}: compile {compile_s:6.2f} s, "
        f"{1e6 * best:8.1f} us per batched call{note}",
        flush=True,
    )


if __name__ == "__main__":
    main()
