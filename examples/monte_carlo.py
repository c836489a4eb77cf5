"""Monte-Carlo study: how manufacturing tolerances spread the end stiffness and the lowest
natural frequency.

A reduced paper arm (2 segments of 3 joints) bent 10 deg per segment, tool on. Each sample
scales the link masses (+-5 %, uniform), the hole-circle radius (normal, 1 % sd), the linkage
cables' Young's modulus (+-10 %, uniform) and draws the driving pretension (normal, 30 +- 3 N).
One jit(vmap) over the samples evaluates k_x = 1 / C_xx (Eq. 26) and f_1 (Eq. 36); the arm is a
pytree, so a batch of arms is just batched leaves. `sccm montecarlo` does this for the full slit
crossing dynamics, sharded over devices.

    python examples/monte_carlo.py [--samples 64] [--seed 0]
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from common import reduced_arm

import sccm_jax as sj


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    arm = reduced_arm(2, 3)
    theta = sj.joint_angles(arm, jnp.zeros((arm.n_segments, 2)).at[:, 0].set(jnp.deg2rad(10.0)))

    rng = np.random.default_rng(args.seed)
    n = args.samples
    draws = {
        "mass": rng.uniform(0.95, 1.05, n),
        "radius": rng.normal(1.0, 0.01, n),
        "linkage_modulus": rng.uniform(0.9, 1.1, n),
        "pretension_n": rng.normal(30.0, 3.0, n),
    }

    def one(mass, radius, modulus, pretension):
        sample = arm.replace(
            link_mass=arm.link_mass * mass,
            hole_radius=arm.hole_radius * radius,
            linkage_modulus=arm.linkage_modulus * modulus,
        )
        stiff = sj.end_stiffness(sample, theta, pretension)
        f1 = sj.natural_frequencies(sample, theta, pretension, tool=True)[0]
        return 1.0 / stiff.compliance[0, 0], f1, stiff.positive_definite

    k_x, f1, ok = jax.jit(jax.vmap(one))(*(jnp.asarray(v) for v in draws.values()))
    k_x, f1, ok = np.asarray(k_x) / 1e3, np.asarray(f1), np.asarray(ok)
    nominal = one(1.0, 1.0, 1.0, 30.0)
    print(f"arm {arm.name}, {n} samples (seed {args.seed}); {int((~ok).sum())} buckled")
    print(f"nominal: k_x = {float(nominal[0]) / 1e3:.4f} N/mm, f_1 = {float(nominal[1]):.4f} Hz")
    for name, x, unit in (("k_x", k_x[ok], "N/mm"), ("f_1", f1[ok], "Hz")):
        p5, p50, p95 = np.percentile(x, [5, 50, 95])
        print(
            f"{name}: mean {x.mean():.4f} {unit}, sd {x.std(ddof=1):.4f} "
            f"({x.std(ddof=1) / x.mean():.2%}), 5/50/95 % {p5:.4f} / {p50:.4f} / {p95:.4f}"
        )
    # which tolerance matters: correlation of each draw with the outputs
    for key, v in draws.items():
        ck = np.corrcoef(v[ok], k_x[ok])[0, 1]
        cf = np.corrcoef(v[ok], f1[ok])[0, 1]
        print(f"  correlation with {key:16s}: k_x {ck:+.2f}, f_1 {cf:+.2f}")


if __name__ == "__main__":
    main()
