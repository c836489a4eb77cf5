"""Parameter sweep: end stiffness and lowest natural frequency over pretension and bend.

A reduced paper arm (2 segments of 3 joints). One jit(vmap) call evaluates the whole grid; a
buckled sample (K_theta not positive definite) is flagged, not an error. The stiffness along
world axis i is ``1 / C_ii``, C the translational block of the end compliance J K_theta^-1 J^T
(Eq. 26): a pure force along i, no moment (inf where the model gives no compliance, e.g. along
the axis of the straight arm: links and cables are rigid axially).

    python examples/parameter_sweep.py [--segments 2] [--joints 3]
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from common import reduced_arm

import sccm_jax as sj


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, default=2)
    ap.add_argument("--joints", type=int, default=3)
    args = ap.parse_args()
    arm = reduced_arm(args.segments, args.joints)

    tensions = np.array([5.0, 15.0, 30.0, 60.0, 120.0, 240.0])  # every driving cable [N]
    bends = np.deg2rad([0.0, 10.0, 20.0])  # each segment bent by this about its y axis [rad]
    grid_t, grid_b = (g.ravel() for g in np.meshgrid(tensions, bends, indexing="ij"))

    def one(tension, bend):
        seg = jnp.zeros((arm.n_segments, 2)).at[:, 0].set(bend)
        theta = sj.joint_angles(arm, seg)
        stiff = sj.end_stiffness(arm, theta, tension)
        freq = sj.natural_frequencies(arm, theta, tension, tool=True)
        compliance = jnp.diagonal(stiff.compliance)[:3]  # [m/N]
        return 1.0 / compliance, freq[0], stiff.positive_definite

    k_diag, f1, ok = jax.jit(jax.vmap(one))(jnp.asarray(grid_t), jnp.asarray(grid_b))
    critical = float(sj.critical_tension(arm, jnp.zeros(2 * arm.n_joints)))
    print(f"arm {arm.name}: {arm.n_joints} joints, {arm.n_cables} cables; {grid_t.size} samples")
    print(f"critical uniform tension of the straight arm: {critical:.1f} N")
    print(" tension [N]  bend [deg]   k_x [N/mm]   k_y [N/mm]   k_z [N/mm]  f_1 [Hz]  state")
    for t, b, k, f, good in zip(grid_t, grid_b, np.asarray(k_diag), f1, ok, strict=True):
        state = "ok" if good else "BUCKLED"
        print(
            f"{t:12.0f} {np.rad2deg(b):11.0f} {k[0] / 1e3:12.3f} {k[1] / 1e3:12.3f}"
            f" {k[2] / 1e3:12.3f} {float(f):9.3f}  {state}"
        )


if __name__ == "__main__":
    main()
