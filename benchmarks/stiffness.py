"""Benchmark of the stiffness model (printed, never asserted).

1. First-call compile time of every public stiffness / modal function (jit lower + compile).
2. Per-sample cost of batched `cartesian_stiffness` (jit + vmap, chunked) for batch 1 ... 65536,
   next to plain NumPy implementations of the same equations written the way a Matlab script
   would be (loops over cables and joints, finite-difference gradients and Hessians of the cable
   lengths, homogeneous transforms, explicit inverses), run in the same process, in two
   variants: "dense" follows Eq. 21 literally (H = dG^T/dTheta by differences of G over all 2N
   angles), "block" uses the block-diagonal structure (2 x 2 second differences per crossing).
3. Per-sample cost of the batched functions built on a 60 x 60 `eigh` (natural_frequencies,
   critical_tension): the batched-eigh check of jax issue 31368 when run on a GPU.
4. With ``--dtype float32``: the float32 error against float64 on the same samples.

    python benchmarks/stiffness.py                         # CPU, float64, batch 1 ... 65536
    python benchmarks/stiffness.py --dtype float32 --batch 1,1024,65536
    python benchmarks/stiffness.py --skip-compile --numpy-samples 2 --eigh-batch ""

Importable: `run(batches, dtype, ...)` returns the measured numbers; the device is printed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# XLA already parallelizes a batch over the cores; OpenBLAS threads inside each batched LAPACK
# call (and inside NumPy's) oversubscribe them (a 60 x 60 batched trsm ran 15x slower here).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import sccm_jax as sj  # noqa: E402
from sccm_jax.model import stiffness as st  # noqa: E402
from sccm_jax.model import structured  # noqa: E402
from sccm_jax.model.arm import driving_cable_stiffness, linkage_stiffness  # noqa: E402
from sccm_jax.studies import sweep  # noqa: E402
from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG  # noqa: E402

DEFAULT_BATCHES = (1, 4, 16, 64, 256, 1024, 4096, 16384, 65536)


# ------------------------------------------------------------------------------------------
# The "Matlab-style" reference: loops, finite differences, no vectorization
# ------------------------------------------------------------------------------------------


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _crossing_length(t1, t2, r, b, d):
    """Eq. 1: |Rx(t2) Ry(t1) [r cos b, r sin b, d] - [r cos b, r sin b, -d]|."""
    hole = np.array([r * np.cos(b), r * np.sin(b), d])
    prox = np.array([r * np.cos(b), r * np.sin(b), -d])
    return np.linalg.norm(_rx(t2) @ _ry(t1) @ hole - prox)


def numpy_params(arm) -> dict:
    """The arm's numbers as plain NumPy arrays (what a script would load)."""
    return {
        "n": arm.n_joints,
        "w": arm.n_cables,
        "mask": np.asarray(arm.crossing_mask),
        "r": np.asarray(arm.hole_radius),
        "b": np.asarray(arm.hole_angle),
        "d": np.asarray(arm.disc_offset),
        "a": np.asarray(arm.link_length),
        "k": np.asarray(driving_cable_stiffness(arm)),
        "kc": np.asarray(linkage_stiffness(arm)),
        "pairs": np.asarray(arm.linkage_pairs),
    }


H1, H2 = 1e-6, 1e-4  # steps of the first and second central differences [rad]


def _crossings(p: dict, theta: np.ndarray):
    """(y, j, length(t1, t2), t1_j, t2_j) for every crossing of cable y over joint j."""
    for y in range(p["w"]):
        for j in range(p["n"]):
            if p["mask"][y, j]:
                r, b, d = p["r"][y, j], p["b"][y, j], p["d"][j]

                def length(a1, a2, r=r, b=b, d=d):
                    return _crossing_length(a1, a2, r, b, d)

                yield y, j, length, theta[2 * j], theta[2 * j + 1]


def _cable_jacobian_loops(p: dict, theta: np.ndarray) -> np.ndarray:
    """G (W, 2N) by central differences of every crossing length (Eq. 4-6)."""
    g = np.zeros((p["w"], 2 * p["n"]))
    for y, j, length, t1, t2 in _crossings(p, theta):
        g[y, 2 * j] = (length(t1 + H1, t2) - length(t1 - H1, t2)) / (2 * H1)
        g[y, 2 * j + 1] = (length(t1, t2 + H1) - length(t1, t2 - H1)) / (2 * H1)
    return g


def _active_dense_fd(p: dict, theta: np.ndarray, tension: np.ndarray) -> np.ndarray:
    """sum_y F_y H_y with H = dG^T / dTheta (paper Eq. 21) by central differences of G over all
    2N angles: the dense W x 2N x 2N tensor a script following the paper would build."""
    n2 = 2 * p["n"]
    k_active = np.zeros((n2, n2))
    for i in range(n2):
        step = np.zeros(n2)
        step[i] = H2
        dg = (_cable_jacobian_loops(p, theta + step) - _cable_jacobian_loops(p, theta - step)) / (
            2 * H2
        )
        for y in range(p["w"]):
            k_active[:, i] += tension[y] * dg[y, :]
    return 0.5 * (k_active + k_active.T)


def _active_block_fd(p: dict, theta: np.ndarray, tension: np.ndarray) -> np.ndarray:
    """sum_y F_y H_y from per-crossing 2 x 2 second differences (uses the block structure)."""
    k_active = np.zeros((2 * p["n"], 2 * p["n"]))
    for y, j, length, t1, t2 in _crossings(p, theta):
        l0 = length(t1, t2)
        h11 = (length(t1 + H2, t2) - 2 * l0 + length(t1 - H2, t2)) / H2**2
        h22 = (length(t1, t2 + H2) - 2 * l0 + length(t1, t2 - H2)) / H2**2
        h12 = (
            length(t1 + H2, t2 + H2)
            - length(t1 + H2, t2 - H2)
            - length(t1 - H2, t2 + H2)
            + length(t1 - H2, t2 - H2)
        ) / (4 * H2**2)
        k_active[2 * j, 2 * j] += tension[y] * h11
        k_active[2 * j + 1, 2 * j + 1] += tension[y] * h22
        k_active[2 * j, 2 * j + 1] += tension[y] * h12
        k_active[2 * j + 1, 2 * j] += tension[y] * h12
    return k_active


def _end_jacobian_loops(p: dict, theta: np.ndarray) -> np.ndarray:
    """Homogeneous transforms link by link, then the geometric Jacobian column by column."""
    t = np.eye(4)
    axes, pivots = [], []
    for j in range(p["n"]):
        rot_prev = t[:3, :3].copy()
        axes.append(rot_prev @ _rx(theta[2 * j + 1]) @ np.array([0.0, 1.0, 0.0]))  # t1
        axes.append(rot_prev @ np.array([1.0, 0.0, 0.0]))  # t2
        pivots += [t[:3, 3].copy(), t[:3, 3].copy()]
        step = np.eye(4)
        step[:3, :3] = _rx(theta[2 * j + 1]) @ _ry(theta[2 * j])
        link = np.eye(4)
        link[2, 3] = p["a"][j]
        t = t @ step @ link
    p_end = t[:3, 3]
    jac = np.zeros((6, 2 * p["n"]))
    for i in range(2 * p["n"]):
        jac[:3, i] = np.cross(axes[i], p_end - pivots[i])
        jac[3:, i] = axes[i]
    return jac


def numpy_cartesian_stiffness(
    p: dict, theta: np.ndarray, tension: np.ndarray, hessian: str = "dense"
) -> np.ndarray:
    """K_e = (J K^-1 J^T)^-1, K = sum F H + G^T diag(k) G + K_c, by loops and finite differences.

    hessian: "dense" (paper Eq. 21 literally, H = dG^T/dTheta over all angles) or "block"
    (per-crossing 2 x 2 second differences).
    """
    g = _cable_jacobian_loops(p, theta)
    active = _active_dense_fd if hessian == "dense" else _active_block_fd
    k_theta = active(p, theta, tension) + g.T @ np.diag(p["k"]) @ g
    for i, j in p["pairs"]:
        for c in range(2):
            kk = p["kc"][i, c]
            a, bb = 2 * i + c, 2 * j + c
            k_theta[a, a] += kk
            k_theta[bb, bb] += kk
            k_theta[a, bb] -= kk
            k_theta[bb, a] -= kk
    jac = _end_jacobian_loops(p, theta)
    return np.linalg.inv(jac @ np.linalg.inv(k_theta) @ jac.T)


# ------------------------------------------------------------------------------------------
# Measurements
# ------------------------------------------------------------------------------------------


def samples(arm, batch: int, seed: int = 0, dtype=jnp.float64):
    """Random configurations (segment angles Eq. 33 +- 10 deg) and tensions 0-400 N (W,)."""
    rng = np.random.default_rng(seed)
    seg = np.deg2rad(CONFIGURATION_EQ33_DEG[None] + rng.uniform(-10, 10, (batch, 5, 2)))
    thetas = jax.vmap(lambda s: sj.joint_angles(arm, s))(jnp.asarray(seg))
    tensions = rng.uniform(0.0, 400.0, (batch, arm.n_cables))
    return thetas.astype(dtype), jnp.asarray(tensions, dtype=dtype)


def _cartesian(arm, theta, tension):
    return sj.cartesian_stiffness(arm, theta, tension)


def _cartesian_dense(arm, theta, tension):
    return sj.cartesian_stiffness(arm, theta, tension, method="dense")


def structured_variant(factor: str):
    """K_e by the structured path with a given small-factor kernel ("lapack" or "unrolled")."""

    def k_e(arm, theta, tension):
        geometry = structured.cable_geometry(arm, theta, st.driving_tension(arm, tension))
        comp = st.structured_compliance(arm, geometry, sj.end_jacobian(arm, theta), factor=factor)
        return st._from_compliance(comp)[0]

    return k_e


VARIANTS = {
    "structured": _cartesian,
    "dense": _cartesian_dense,
    "structured-lapack": structured_variant("lapack"),
    "structured-unrolled": structured_variant("unrolled"),
}


def cast_arm(arm, dtype):
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=dtype), arm)


def compile_times(arm) -> dict[str, float]:
    """Seconds to trace, lower and compile each public function (first call without run)."""
    theta = jnp.zeros(2 * arm.n_joints)
    calls = {
        "joint_stiffness": (sj.joint_stiffness, (arm, theta, 100.0)),
        "joint_stiffness_parts": (sj.joint_stiffness_parts, (arm, theta, 100.0)),
        "cartesian_stiffness": (sj.cartesian_stiffness, (arm, theta, 100.0)),
        "end_stiffness": (sj.end_stiffness, (arm, theta, 100.0)),
        "critical_tension": (sj.critical_tension, (arm, theta, 1.0)),
        "natural_frequencies": (sj.natural_frequencies, (arm, theta, 100.0)),
        "modes": (sj.modes, (arm, theta, 100.0)),
        "vmap(cartesian_stiffness), batch 1024": (
            jax.vmap(_cartesian, in_axes=(None, 0, 0)),
            (arm, jnp.zeros((1024, 2 * arm.n_joints)), jnp.zeros((1024, arm.n_cables))),
        ),
    }
    out = {}
    for name, (fn, args) in calls.items():
        t0 = time.perf_counter()
        jax.jit(fn).lower(*args).compile()
        out[name] = time.perf_counter() - t0
    return out


def time_numpy(arm, n_samples: int, hessian: str) -> tuple[float, float]:
    """(seconds per sample, max relative difference to JAX) of a NumPy reference variant."""
    p = numpy_params(arm)
    thetas, tensions = samples(arm, n_samples, seed=1)
    thetas, tensions = np.asarray(thetas), np.asarray(tensions)
    t0 = time.perf_counter()
    ref = [numpy_cartesian_stiffness(p, thetas[i], tensions[i], hessian) for i in range(n_samples)]
    seconds = (time.perf_counter() - t0) / n_samples
    jx = np.asarray(jax.jit(jax.vmap(_cartesian, in_axes=(None, 0, 0)))(arm, thetas, tensions))
    diff = max(np.abs(r - j).max() / np.abs(j).max() for r, j in zip(ref, jx, strict=True))
    return seconds, diff


def time_batched(arm, batch: int, chunk: int, repeats: int, dtype, fn=_cartesian) -> float:
    """Seconds per sample of chunked jit(vmap(fn)) (default `cartesian_stiffness`), best of
    `repeats`."""
    thetas, tensions = samples(arm, batch, dtype=dtype)
    a = cast_arm(arm, dtype)
    sweep.chunked_map(fn, a, thetas[:1], tensions[:1], chunk_size=min(batch, chunk))
    sweep.chunked_map(fn, a, thetas, tensions, chunk_size=chunk)  # compile all sizes
    best, best_cpu = np.inf, np.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        sweep.chunked_map(fn, a, thetas, tensions, chunk_size=chunk)
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    CPU_SECONDS[id(fn), batch] = best_cpu / batch
    return best / batch


CPU_SECONDS: dict = {}  # process CPU seconds per sample of the last `time_batched` calls


def _frequencies(arm, theta, tension):
    return sj.natural_frequencies(arm, theta, tension)


def _critical(arm, theta, tension):
    return sj.critical_tension(arm, theta, tension)


def time_eigh_users(arm, batch: int, chunk: int, repeats: int) -> dict[str, float]:
    """Seconds per sample of the batched functions built on a 60 x 60 `eigh`."""
    thetas, tensions = samples(arm, batch)
    out = {}
    for name, fn in (("natural_frequencies", _frequencies), ("critical_tension", _critical)):
        sweep.chunked_map(fn, arm, thetas, tensions, chunk_size=chunk)
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            sweep.chunked_map(fn, arm, thetas, tensions, chunk_size=chunk)
            best = min(best, time.perf_counter() - t0)
        out[name] = best / batch
    return out


def float32_errors(arm, batch: int = 1024, fn=None, seed: int = 0) -> np.ndarray:
    """Per sample: max |K32 - K64| / max |K64| of `fn` (default `cartesian_stiffness`), (batch,)."""
    th, te = samples(arm, batch, seed=seed)
    f = jax.jit(jax.vmap(fn or _cartesian, in_axes=(None, 0, 0)))
    k64 = np.asarray(f(arm, th, te))
    k32 = np.asarray(f(cast_arm(arm, jnp.float32), th.astype(jnp.float32), te.astype(jnp.float32)))
    scale = np.abs(k64).reshape(batch, -1).max(axis=1)
    return np.abs(k32 - k64).reshape(batch, -1).max(axis=1) / scale


def run(
    batches=DEFAULT_BATCHES,
    dtype="float64",
    numpy_samples=3,
    chunk=4096,
    repeats=2,
    skip_compile=False,
    eigh_batches=(1, 1024),
    variants=("structured", "dense"),
) -> dict:
    arm = sj.load_arm("configs/paper.toml")
    dt = jnp.float32 if dtype == "float32" else jnp.float64
    dev = jax.devices()[0]
    print(f"device: {dev.platform} ({dev.device_kind}), jax {jax.__version__}, dtype {dtype}")
    print(f"arm: {arm.n_joints} joints (2N = {2 * arm.n_joints}), {arm.n_cables} cables")
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, cores {os.cpu_count()}")
    result: dict = {"device": f"{dev.platform} {dev.device_kind}", "dtype": dtype}
    if not skip_compile:
        print("\nfirst-call compile time (jit lower + compile) [s]:")
        result["compile_s"] = compile_times(arm)
        for name, s in result["compile_s"].items():
            print(f"  {name:40s} {s:7.2f}")
    refs = {}
    for hessian, n_samples in (("dense", 1), ("block", numpy_samples)):
        per, diff = time_numpy(arm, n_samples, hessian)
        refs[hessian] = per
        result[f"numpy_{hessian}_s_per_sample"] = per
        print(
            f"\nNumPy loop reference, {hessian} FD Hessian: {1e3 * per:.1f} ms per sample "
            f"({n_samples} samples; max relative difference to JAX {diff:.1e})"
        )
    print(
        "  dense = paper Eq. 21 literally (H = dG^T/dTheta by differences of G over all 2N angles),"
        "\n  block = per-crossing 2 x 2 second differences (uses the block structure)"
    )
    print(f"\nbatched cartesian_stiffness (jit + vmap, chunks of {chunk}), {dtype}:")
    print(
        f"  {'method':22s} {'batch':>7s} {'us/sample':>10s} {'CPU us':>8s} {'samples/s':>11s}"
        f" {'x NumPy dense':>14s} {'x NumPy block':>14s}"
    )
    result["batched"] = {}
    try:
        for b in batches:
            for name in variants:
                per = time_batched(arm, b, chunk, repeats, dt, VARIANTS[name])
                result["batched"][(name, b)] = per
                print(
                    f"  {name:22s} {b:7d} {1e6 * per:10.1f}"
                    f" {1e6 * CPU_SECONDS[id(VARIANTS[name]), b]:8.1f} {1 / per:11.0f}"
                    f" {refs['dense'] / per:14.0f} {refs['block'] / per:14.0f}",
                    flush=True,
                )
    except TypeError as e:  # float32 through code that builds float64 tangents
        print(f"  {dtype} failed: {str(e).splitlines()[0]}")
        return result
    if eigh_batches:
        print("\nbatched eigh users (60 x 60 eigh per sample), float64 [us/sample]:")
        result["eigh_users"] = {}
        for b in eigh_batches:
            per = result["eigh_users"][b] = time_eigh_users(arm, b, chunk, repeats)
            print(f"  batch {b:6d}: " + ", ".join(f"{k} {1e6 * v:.1f}" for k, v in per.items()))
    if dtype == "float32":
        err = result["float32_rel_error"] = float(np.nanmax(float32_errors(arm)))
        print(f"\nfloat32 error: max over samples of max|K_e32 - K_e64| / max|K_e64| = {err:.1e}")
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--batch", default=",".join(map(str, DEFAULT_BATCHES)), help="comma-separated batch sizes"
    )
    ap.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    ap.add_argument("--numpy-samples", type=int, default=3)
    ap.add_argument("--chunk", type=int, default=4096, help="samples per jit(vmap) call")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--skip-compile", action="store_true")
    ap.add_argument(
        "--eigh-batch",
        default="1,1024",
        help="batch sizes for natural_frequencies / critical_tension ('' to skip)",
    )
    ap.add_argument(
        "--methods",
        default="structured,dense",
        help=f"comma-separated K_e variants, of {sorted(VARIANTS)}",
    )
    args = ap.parse_args(argv)
    batches = [int(b) for b in args.batch.split(",") if b]
    eigh = [int(b) for b in args.eigh_batch.split(",") if b]
    methods = tuple(m for m in args.methods.split(",") if m)
    run(
        batches,
        args.dtype,
        args.numpy_samples,
        args.chunk,
        args.repeats,
        args.skip_compile,
        eigh,
        methods,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
