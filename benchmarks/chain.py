"""Chain model speed: recursive JAX vs MJX vs MuJoCo C (printed, not asserted).

    python benchmarks/chain.py                 # recursive at 10/20/30 links, MJX at 5/10, MuJoCo C
    python benchmarks/chain.py --mjx-links 5   # fewer MJX sizes (MJX compile grows with depth)
    python benchmarks/chain.py --batch 1024    # batched (vmap) throughput, e.g. on a GPU

Arms are the paper arm with 1, 2, 4 or 6 joints per segment (5, 10, 20, 30 links), tool on.
"First call" is trace + compile + one run of a fresh `jit`; "per call" the median of repeated
calls on fixed inputs (dispatch included). MJX is also run in a subprocess with
``XLA_FLAGS=--xla_disable_hlo_passes=fusion`` (the flag must be set before JAX starts).
MuJoCo C: mj_kinematics + mj_comPos + mj_crb + mj_fullM for M; + mj_comVel + mj_rne for the
bias. The "alternatives" section times the designs not chosen: M as a sum of body Jacobians
``sum_k J_k^T I_k J_k`` and the bias by autodiff of the Lagrangian.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.model import chain, mjcf
from sccm_jax.model.chain import recursive

ROOT = Path(__file__).resolve().parent.parent


def arm_with(joints_per_segment: int) -> sj.Arm:
    data = tomllib.loads((ROOT / "sccm_jax" / "configs" / "paper.toml").read_text())
    data["structure"]["joints_per_segment"] = [joints_per_segment] * 5
    data["name"] = f"paper{5 * joints_per_segment}"
    return sj.arm_from_dict(data)


def state(arm: sj.Arm, batch: int | None = None):
    rng = np.random.default_rng(0)
    shape = (2 * arm.n_joints,) if batch is None else (batch, 2 * arm.n_joints)
    return jnp.asarray(rng.uniform(-0.3, 0.3, shape)), jnp.asarray(rng.normal(size=shape))


def first_and_per_call(fn, *args, repeats: int = 200) -> tuple[float, float]:
    """(seconds of the first call of a fresh jit, fastest of `repeats` later calls).

    The minimum, not the mean: the CPU is shared, and the minimum is the cost without
    interference.
    """
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return first, float(np.min(times))


def chain_functions(arm: sj.Arm, backend: str):
    mass = jax.jit(lambda q: chain.mass_matrix(arm, q, tool=True, backend=backend))
    bias = jax.jit(lambda q, v: chain.bias_forces(arm, q, v, tool=True, backend=backend))
    return mass, bias


def time_backend(arm: sj.Arm, backend: str, repeats: int) -> dict:
    theta, theta_dot = state(arm)
    mass, bias = chain_functions(arm, backend)
    m_first, m_call = first_and_per_call(mass, theta, repeats=repeats)
    b_first, b_call = first_and_per_call(bias, theta, theta_dot, repeats=repeats)
    return {"M first": m_first, "M call": m_call, "bias first": b_first, "bias call": b_call}


def time_batched(arm: sj.Arm, batch: int, backend: str) -> dict:
    theta, theta_dot = state(arm, batch)

    def both(q, v):
        mass = chain.mass_matrix(arm, q, tool=True, backend=backend)
        return mass, chain.bias_forces(arm, q, v, tool=True, backend=backend)

    fn = jax.jit(jax.vmap(both))
    first, call = first_and_per_call(fn, theta, theta_dot, repeats=20)
    return {"first": first, "per sample": call / batch, "batch": call}


def time_mujoco_c(arm: sj.Arm, repeats: int = 2000) -> dict:
    import mujoco

    model, data = mjcf.load_mujoco(arm, tool=True)
    theta, theta_dot = (np.asarray(x) for x in state(arm))
    data.qpos[:] = mjcf.theta_to_qpos(arm, theta)
    data.qvel[:] = mjcf.theta_to_qpos(arm, theta_dot)
    dense = np.zeros((model.nv, model.nv))
    out = np.zeros(model.nv)

    def mass():
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_crb(model, data)
        mujoco.mj_fullM(model, data, dense)

    def bias():
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        mujoco.mj_rne(model, data, 0, out)

    result = {}
    for name, fn in (("M call", mass), ("bias call", bias)):
        fn()
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        result[name] = (time.perf_counter() - start) / repeats
    return result


def jacobian_sum_mass_matrix(arm: sj.Arm, theta: jax.Array, tool: bool) -> jax.Array:
    """Alternative M = sum_k J_k^T I_k J_k with masked spatial body Jacobians (not chosen)."""
    s = recursive.motion_subspaces(arm, theta).reshape(-1, 6)
    inertia = recursive.link_inertias(arm, theta, tool)
    moves = (jnp.arange(2 * arm.n_joints) // 2)[None, :] <= jnp.arange(arm.n_joints)[:, None]
    jac = jnp.where(moves[:, :, None], s[None], 0.0)  # (N, 2N, 6)
    momentum = jax.vmap(inertia.apply, in_axes=1, out_axes=1)(jac)
    return jnp.einsum("kai,kbi->ab", jac, momentum)


def lagrangian_bias(arm: sj.Arm, theta: jax.Array, theta_dot: jax.Array, tool: bool):
    """Alternative bias by autodiff of T + U (Euler-Lagrange at theta_dd = 0, not chosen)."""

    def kinetic(q, qd):
        return recursive.kinetic_energy(arm, q, qd, tool)

    def momentum(q):
        return jax.grad(kinetic, argnums=1)(q, theta_dot)

    return (
        jax.jvp(momentum, (theta,), (theta_dot,))[1]
        - jax.grad(kinetic, argnums=0)(theta, theta_dot)
        + jax.grad(recursive.gravity_potential, argnums=1)(arm, theta, tool)
    )


def time_alternatives(arm: sj.Arm, repeats: int) -> dict:
    theta, theta_dot = state(arm)
    mass = jax.jit(lambda q: jacobian_sum_mass_matrix(arm, q, True))
    bias = jax.jit(lambda q, v: lagrangian_bias(arm, q, v, True))
    m_first, m_call = first_and_per_call(mass, theta, repeats=repeats)
    b_first, b_call = first_and_per_call(bias, theta, theta_dot, repeats=repeats)
    return {"M first": m_first, "M call": m_call, "bias first": b_first, "bias call": b_call}


def mjx_subprocess(links: list[int], repeats: int) -> dict:
    env = dict(os.environ, XLA_FLAGS="--xla_disable_hlo_passes=fusion")
    cmd = [sys.executable, __file__, "--mjx-json", "--repeats", str(repeats), "--mjx-links"]
    cmd += [str(n) for n in links]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def fmt(seconds: float) -> str:
    return f"{seconds * 1e6:9.1f} us" if seconds < 0.1 else f"{seconds:9.2f} s "


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--links", type=int, nargs="*", default=[10, 20, 30])
    parser.add_argument("--mjx-links", type=int, nargs="*", default=[5, 10])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--batch", type=int, default=0, help="also time vmap over this batch")
    parser.add_argument("--no-mujoco", action="store_true", help="skip MuJoCo C and MJX")
    parser.add_argument("--mjx-json", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.mjx_json:  # child process: MJX only, one JSON line
        res = {n: time_backend(arm_with(n // 5), "mjx", args.repeats) for n in args.mjx_links}
        print(json.dumps(res))
        return

    print(f"JAX {jax.__version__} on {jax.devices()[0].device_kind}, float64; tool on")
    rows: dict[tuple[str, int], dict] = {}
    for n in args.links:
        rows[("recursive", n)] = time_backend(arm_with(n // 5), "recursive", args.repeats)
    if not args.no_mujoco:
        for n in sorted(set(args.links) | set(args.mjx_links)):
            rows[("MuJoCo C", n)] = time_mujoco_c(arm_with(n // 5))
        for n in args.mjx_links:
            rows[("mjx", n)] = time_backend(arm_with(n // 5), "mjx", min(args.repeats, 50))
        for n, res in mjx_subprocess(args.mjx_links, min(args.repeats, 50)).items():
            rows[("mjx no-fusion", int(n))] = res
    rows[("alternatives", 30)] = time_alternatives(arm_with(6), args.repeats)

    print(f"{'backend':14s} {'links':>5s} {'M first':>12s} {'M call':>12s}", end="")
    print(f" {'bias first':>12s} {'bias call':>12s}")
    for (backend, n), res in sorted(rows.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        cells = [fmt(res[k]) if k in res else " " * 12 for k in ("M first", "M call")]
        cells += [fmt(res[k]) if k in res else " " * 12 for k in ("bias first", "bias call")]
        print(f"{backend:14s} {n:5d} " + " ".join(f"{c:>12s}" for c in cells))

    print("\nratios of per-call time (same process)")
    for (backend, n), res in sorted(rows.items(), key=lambda kv: kv[0][1]):
        c = rows.get(("MuJoCo C", n))
        r = rows.get(("recursive", n))
        if backend == "recursive" and c:
            print(
                f"  recursive / MuJoCo C at {n:2d} links: M {res['M call'] / c['M call']:6.1f}x,"
                f" bias {res['bias call'] / c['bias call']:6.1f}x"
            )
        if backend.startswith("mjx") and r:
            print(
                f"  {backend} / recursive at {n:2d} links: M {res['M call'] / r['M call']:6.1f}x,"
                f" first call {res['M first'] / r['M first']:6.1f}x"
            )
        if backend == "alternatives" and r:
            print(
                f"  Jacobian-sum M / CRBA M at {n} links: {res['M call'] / r['M call']:6.1f}x;"
                f" Lagrangian bias / RNEA bias: {res['bias call'] / r['bias call']:6.1f}x"
            )

    if args.batch:
        print(f"\nbatched (vmap) M + bias, batch {args.batch}")
        runs = [("recursive", n) for n in args.links]
        runs += [] if args.no_mujoco else [("mjx", n) for n in args.mjx_links]
        for backend, n in runs:
            res = time_batched(arm_with(n // 5), args.batch, backend)
            print(
                f"  {backend:9s} {n:2d} links: first call {fmt(res['first'])},"
                f" batch {fmt(res['batch'])}, per sample {fmt(res['per sample'])}"
            )


if __name__ == "__main__":
    main()
