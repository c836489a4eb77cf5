"""Kinematics of one configuration: cable lengths, end pose (paper Sec. 2)."""

from __future__ import annotations

from typing import NamedTuple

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


class KinematicsStudy(NamedTuple):
    """`sccm kinematics` as a `studies.base.CommandStudy` (run by `app.runner.run_command`):
    one configuration, segment angles (S, 2) [deg]; no files besides the summary."""

    arm: Arm
    segment_angles_deg: np.ndarray
    config: str = ""
    command: str = "kinematics"

    def inputs(self) -> dict:
        return {"config": self.config, "segment_angles_deg": self.segment_angles_deg}

    def run(self) -> dict:
        return configuration_report(self.arm, np.deg2rad(self.segment_angles_deg))

    def summarize(self, result: dict, seconds: float) -> dict:
        return dict(result)

    def figures(self, result: dict, out_dir) -> list:
        return []

    def lines(self, result: dict) -> list[str]:
        """What `sccm kinematics` prints."""
        arm = self.arm
        out = [f"arm {arm.name}: {arm.n_segments} segments, {arm.n_joints} joints, "]
        out[0] += f"{arm.n_cables} cables"
        out.append("cable length changes from theta = 0 [mm]:")
        for y, dl in enumerate(result["cable_length_change_m"]):
            out.append(f"  cable {y + 1:2d} (segment {arm.cable_segment[y] + 1}): {1e3 * dl:+9.4f}")
        p = 1e3 * np.asarray(result["end_position_m"])
        out.append(f"end position [mm]: x={p[0]:.3f} y={p[1]:.3f} z={p[2]:.3f}")
        out.append("end orientation R (columns: end-frame axes in world):")
        for row in result["end_rotation"]:
            out.append("  " + " ".join(f"{v:+.6f}" for v in row))
        out.append(f"end z axis tilt from base z [deg]: {result['end_tilt_deg']:.4f}")
        return out


def reproduce(arm: Arm, out_dir, quick: bool) -> dict:
    """`sccm reproduce` study: kinematics of the paper configuration (Eq. 33)."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    from sccm_jax.app.io import save_figure, write_json
    from sccm_jax.model.kinematics import link_frames
    from sccm_jax.studies.paper import configuration_eq33

    seg = configuration_eq33(arm.n_segments)
    result = configuration_report(arm, seg)
    out_dir = Path(out_dir)
    write_json(out_dir / "kinematics.json", {"segment_angles_rad": seg, **result})
    pos, _ = link_frames(arm, jnp.asarray(result["joint_angles_rad"]))
    pos = 1e3 * np.asarray(pos)
    fig, axes = plt.subplots(1, 2, figsize=(10, 6), layout="constrained")
    start = arm.segment_start
    colours = plt.cm.viridis(np.linspace(0, 0.9, arm.n_segments))
    for ax, (i, j, lab) in zip(axes, [(0, 2, "XZ"), (1, 2, "YZ")], strict=True):
        for s in range(arm.n_segments):  # P_(first joint) .. P_(next segment's first joint)
            seg_pos = pos[start[s] : start[s + 1] + 1]
            ax.plot(
                seg_pos[:, i], seg_pos[:, j], "o-", ms=3, color=colours[s], label=f"segment {s + 1}"
            )
        ax.plot(pos[-1, i], pos[-1, j], "s", color="tab:red", label="end P_N")
        ax.set_xlabel(f"{lab[0]} [mm]")
        ax.set_ylabel(f"{lab[1]} [mm]")
        # equal scales, the box filled by widening the data limits (not by squeezing the axes)
        ax.set_aspect("equal", adjustable="datalim")
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(6))
        ax.grid(alpha=0.3)
        ax.set_title(f"backbone, {lab} plane")
    axes[0].legend(fontsize=8, loc="best")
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
