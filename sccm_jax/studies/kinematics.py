"""Kinematics of one configuration: cable lengths, end pose (paper Sec. 2)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import cable_lengths, end_pose, joint_angles


def configuration_report(arm: Arm, seg_angles: np.ndarray) -> dict:
    """Key kinematic numbers of the configuration `seg_angles` (S, 2) [rad]."""
    theta = joint_angles(arm, jnp.asarray(seg_angles))
    lengths = cable_lengths(arm, theta)
    straight = cable_lengths(arm, jnp.zeros_like(theta))
    pos, rot = end_pose(arm, theta)
    tilt = np.degrees(np.arccos(np.clip(float(rot[2, 2]), -1.0, 1.0)))
    return {
        "joint_angles_rad": np.asarray(theta),
        "cable_lengths_m": np.asarray(lengths),
        "cable_length_change_m": np.asarray(lengths - straight),
        "end_position_m": np.asarray(pos),
        "end_rotation": np.asarray(rot),
        "end_tilt_deg": float(tilt),
    }


def reproduce(arm: Arm, out_dir, quick: bool) -> dict:
    """`sccm reproduce` study: kinematics of the paper configuration (Eq. 33)."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure, write_json
    from sccm_jax.model.kinematics import link_frames
    from sccm_jax.studies.paper import configuration_eq33

    seg = configuration_eq33(arm.n_segments)
    result = configuration_report(arm, seg)
    out_dir = Path(out_dir)
    write_json(out_dir / "kinematics.json", {"segment_angles_rad": seg, **result})
    pos, _ = link_frames(arm, jnp.asarray(result["joint_angles_rad"]))
    pos = 1e3 * np.asarray(pos)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    for ax, (i, j, lab) in zip(axes, [(0, 2, "XZ"), (1, 2, "YZ")], strict=True):
        ax.plot(pos[:, i], pos[:, j], "o-", ms=3)
        ax.set_xlabel(f"{lab[0]} [mm]")
        ax.set_ylabel(f"{lab[1]} [mm]")
        ax.set_aspect("equal")
        ax.set_title(f"backbone, {lab} plane")
    fig.suptitle("Paper configuration (Eq. 33)")
    fig_path = save_figure(fig, out_dir / "configuration.png")
    p = 1e3 * result["end_position_m"]
    rows = [
        {
            "quantity": "end position at Eq. 33 [mm]",
            "paper": "not reported",
            "model": f"({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f})",
        },
        {
            "quantity": "largest driving-cable length change at Eq. 33 [mm]",
            "paper": "not reported",
            "model": f"{1e3 * np.abs(result['cable_length_change_m']).max():.2f}",
        },
    ]
    return {"rows": rows, "figures": [fig_path]}
