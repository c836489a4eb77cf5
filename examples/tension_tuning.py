"""Gradient-based tension tuning: per-segment driving tensions for a target end stiffness.

A reduced paper arm (2 segments of 3 joints) bent 10 deg per segment. The directional stiffness
along x, ``k_x = 1 / C_xx`` (C = J K_theta^-1 J^T, Eq. 26), depends on the driving tensions F
through the active joint stiffness (it softens as F grows). We look for the per-segment tensions
that give a target k_x with the least mean tension: minimize
``((k_x(F) - k_target) / scale)^2 + c mean(F) / F_max`` over log F (F in [F_min, F_max]) with
Adam in plain jax.numpy; the gradient comes from jax.grad through the whole model and is checked
against a central finite difference first. `sccm tune` does the same at full size, with a
buckling barrier and a random-search baseline.

    python examples/tension_tuning.py [--target-n-per-mm 0.736] [--steps 150]
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from common import reduced_arm

import sccm_jax as sj

F_MIN, F_MAX = 5.0, 500.0  # tension bounds [N]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target-n-per-mm", type=float, default=0.736)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--tension-cost", type=float, default=1e-3)
    args = ap.parse_args()
    arm = reduced_arm(2, 3)
    seg = jnp.zeros((arm.n_segments, 2)).at[:, 0].set(jnp.deg2rad(10.0))
    theta = sj.joint_angles(arm, seg)
    cable_segment = jnp.asarray(arm.cable_segment)

    def k_x(segment_tension):  # (S,) [N] -> [N/m]
        stiff = sj.end_stiffness(arm, theta, segment_tension[cable_segment])
        return 1.0 / stiff.compliance[0, 0]

    k_lo, k_hi = float(k_x(jnp.full(2, F_MAX))), float(k_x(jnp.full(2, F_MIN)))
    target = 1e3 * args.target_n_per_mm
    print(
        f"k_x over uniform tensions {F_MIN:g}..{F_MAX:g} N: {k_hi / 1e3:.4f}..{k_lo / 1e3:.4f} N/mm"
    )
    if not k_lo <= target <= k_hi:
        raise SystemExit(f"target {args.target_n_per_mm} N/mm is outside that range")
    scale = k_hi - k_lo

    def objective(log_f):
        f = jnp.exp(log_f)
        return ((k_x(f) - target) / scale) ** 2 + args.tension_cost * jnp.mean(f) / F_MAX

    value_and_grad = jax.jit(jax.value_and_grad(objective))
    x = jnp.log(jnp.full(2, 30.0))
    _, g = value_and_grad(x)
    eps = 1e-5
    f = jax.jit(objective)
    fd = [(f(x.at[i].add(eps)) - f(x.at[i].add(-eps))) / (2 * eps) for i in range(2)]
    print(f"gradient at 30 N: autodiff {np.asarray(g)}, finite difference {np.asarray(fd)}")

    lo, hi = np.log(F_MIN), np.log(F_MAX)
    m = v = jnp.zeros_like(x)
    rate, b1, b2 = 0.1, 0.9, 0.99
    for step in range(1, args.steps + 1):  # Adam with projection on the box
        value, g = value_and_grad(x)
        m, v = b1 * m + (1 - b1) * g, b2 * v + (1 - b2) * g * g
        lr = rate * (0.02 ** (step / args.steps))  # decays to 2 % of the rate
        x = jnp.clip(x - lr * (m / (1 - b1**step)) / (jnp.sqrt(v / (1 - b2**step)) + 1e-12), lo, hi)
        if step % 30 == 0 or step == 1:
            print(
                f"step {step:4d}: objective {float(value):.3e}, tensions {np.exp(np.asarray(x))} N"
            )
    f = jnp.exp(x)
    reached = float(k_x(f))
    print(f"tensions per segment (base first): {', '.join(f'{t:.1f}' for t in np.asarray(f))} N")
    print(
        f"k_x = {reached / 1e3:.5f} N/mm (target {args.target_n_per_mm:.5f}); "
        f"miss {abs(reached - target) / scale:.1%} of the reachable range"
    )


if __name__ == "__main__":
    main()
