"""Impact of the two readings of the paper's Eq. 15 (linkage stiffness K_c) at Eq. 33.

    python experiments/eq15_reading.py [--config configs/paper.toml]

Spec reading (the model): t1 pairs coupled by k_c1, t2 pairs by k_c2 throughout. Alternating
reading (Eq. 15's D-H rows): each coupled chain alternates k_theta and k_phi from pair to pair,
i.e. the two linkage columns swap on the odd joints of a segment. Prints the critical uniform
tension, f1 (with and without the tool), log10 sigma and the slack force under both readings
(docs/stiffness.md, "The Eq. 15 reading and its impact").
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.config.arm import DEFAULT_CONFIG
from sccm_jax.studies.stiffness_paper import eq33_theta


def alternating_linkage(arm: sj.Arm) -> sj.Arm:
    """The arm with Eq. 15 read as alternating k_theta / k_phi along each coupled chain."""
    local = np.arange(arm.n_joints) - arm.segment_start[arm.joint_segment]
    odd = jnp.asarray(local % 2 == 1)[:, None]
    return arm.replace(
        linkage_radius=jnp.where(odd, arm.linkage_radius[:, ::-1], arm.linkage_radius),
        linkage_length=jnp.where(odd, arm.linkage_length[:, ::-1], arm.linkage_length),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=DEFAULT_CONFIG)
    args = parser.parse_args()
    arm = sj.load_arm(args.config)
    theta = eq33_theta(arm)
    freq = jax.jit(sj.natural_frequencies, static_argnames=("tool",))
    rows = {}
    for name, a in (("spec", arm), ("alternating", alternating_linkage(arm))):
        es = jax.jit(sj.end_stiffness)(a, theta, 30.0)
        rows[name] = {
            "critical tension [N]": float(jax.jit(sj.critical_tension)(a, theta)),
            **{
                f"f1 {'tool' if tool else 'no tool'}, {t:.0f} N [Hz]": float(
                    freq(a, theta, t, tool=tool)[0]
                )
                for tool in (False, True)
                for t in (0.0, 30.0, 100.0, 500.0)
            },
            "log10 sigma, 30 N": float(es.log_sigma) / np.log(10),
            "slack force, 30 N [N]": float(es.slack.force),
        }
    for key, spec in rows["spec"].items():
        alt = rows["alternating"][key]
        print(f"{key:28s} spec {spec:10.4f}  alternating {alt:10.4f}  change {alt / spec - 1:+.1%}")


if __name__ == "__main__":
    main()
