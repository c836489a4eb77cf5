"""Task-trajectory dynamics of the paper (Sec. 5.4, Fig. 10-21): plan, simulate, figures, table.

`run` plans and simulates a scenario (`dynamics.simulate`), writes the time series with their
inputs (``trajectory.npz``), the figures matching the paper's Fig. 12-21 and returns the key
numbers; `reproduce` is the `sccm reproduce` study (paper values beside ours). The paper's
trajectory is not printed: configs/scenarios/paper_trajectory.toml is an assumed, paper-like one.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sccm_jax.app.io import save_figure, to_jsonable, write_json, write_npz
from sccm_jax.config.fields import resolve_path
from sccm_jax.config.scenario import load_scenario
from sccm_jax.model.arm import Arm
from sccm_jax.sim import rollout as dy
from sccm_jax.studies.base import failure_text
from sccm_jax.studies.base import paper_row as _row

DEFAULT_SCENARIO = "configs/scenarios/paper_trajectory.toml"
SEGMENTS_SHOWN = (0, 2, 4)  # the paper's 1st, 3rd and 5th segments


def _shown(arm: Arm) -> tuple[int, ...]:
    return tuple(s for s in SEGMENTS_SHOWN if s < arm.n_segments) or (0,)


def summary_numbers(arm: Arm, plan, sim: dy.Simulation) -> dict:
    """Key numbers of a simulated plan (SI and the units named in the keys)."""
    seg_of_cable = np.asarray(arm.cable_segment)
    change = np.abs(np.asarray(plan.motor))  # planned length change l(theta) - l(0) (Fig. 12)
    per_segment = [float(change[:, seg_of_cable == s].max()) for s in range(arm.n_segments)]
    drive = sim.motor_tension
    peak = np.unravel_index(np.argmax(drive), drive.shape)
    deviation = np.abs(sim.theta - sim.theta_plan)
    dev_at = np.unravel_index(np.argmax(deviation), deviation.shape)
    joints = sim.theta.reshape(len(sim.time), arm.n_joints, 2)
    spread = 0.0
    for s in range(arm.n_segments):
        block = joints[:, arm.segment_start[s] : arm.segment_start[s + 1]]
        spread = max(spread, float((block.max(axis=1) - block.min(axis=1)).max()))
    end_error = np.linalg.norm(sim.end_position - sim.end_position_plan, axis=1)
    return {
        "simulated_s": float(sim.time[-1]),
        "failure": sim.failure,
        "wall_s": sim.wall_time,
        "cable_length_change_max_mm": 1e3 * max(per_segment),
        "cable_length_change_max_per_segment_mm": [1e3 * v for v in per_segment],
        "driving_tension_max_n": float(drive.max()),
        "driving_tension_max_time_s": float(sim.time[peak[0]]),
        "driving_tension_max_cable": int(peak[1]),
        "driving_tension_min_n": float(drive.min()),
        "anchor_tension_max_n": float(sim.anchor_tension.max()),
        "driving_below_50n_fraction": float(np.mean(drive.max(axis=1) < 50.0)),
        "linkage_tension_max_n": float(sim.linkage_tension.max()),
        "linkage_tension_min_n": float(sim.linkage_tension.min()),
        "joint_deviation_max_deg": float(np.degrees(deviation.max())),
        "joint_deviation_max_time_s": float(sim.time[dev_at[0]]),
        "joint_spread_in_segment_max_deg": float(np.degrees(spread)),  # the plan is synchronous
        "end_deviation_max_mm": float(1e3 * end_error.max()),
        "end_deviation_final_mm": float(1e3 * end_error[-1]),
    }


def save_npz(path: Path, arm: Arm, scenario: dy.Scenario, plan, sim: dy.Simulation) -> Path:
    """The time series of plan and simulation with the inputs that made them (arm leaves,
    scenario, settings) as JSON text in ``inputs_json``."""
    import dataclasses

    import jax

    leaves = {f.name: getattr(arm, f.name) for f in dataclasses.fields(arm)}
    source = resolve_path(scenario.source)
    inputs = {
        "arm": {k: v for k, v in leaves.items() if not isinstance(v, jax.Array) or v.size < 2000},
        "scenario": dataclasses.asdict(scenario)
        | {"waypoints": [w._asdict() for w in scenario.waypoints]},
        "scenario_toml": source.read_text() if source.exists() else "",
    }
    series = {k: v for k, v in sim._asdict().items() if isinstance(v, np.ndarray)}
    planned = {f"plan_{k}": np.asarray(v) for k, v in plan._asdict().items()}
    return write_npz(
        path,
        **series,
        **planned,
        failure=np.asarray(sim.failure),
        failure_time=np.asarray(sim.failure_time),
        inputs_json=np.asarray(json.dumps(to_jsonable(inputs))),
    )


def figures(arm: Arm, plan, sim: dy.Simulation, out_dir: Path) -> list[Path]:
    """Figures like the paper's Fig. 12 (cable length change), 13-15 (joint angles), 16-18
    (driving tension), 19-21 (linkage tension), and the end point against its plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    shown = _shown(arm)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    paths = []

    fig, ax = plt.subplots(figsize=(8, 4.5))
    motor = 1e3 * np.asarray(plan.motor)
    seen = set()
    for y in range(arm.n_cables):
        s = arm.cable_segment[y]
        k = sum(1 for c in range(y) if arm.cable_segment[c] == s)
        label = f"segment {s + 1}" if s not in seen else None
        seen.add(s)
        style = ("-", "--", ":")[k % 3]
        ax.plot(plan.time, motor[:, y], style, color=colors[s % len(colors)], label=label)
    ax.set(
        xlabel="time [s]",
        ylabel="cable length change [mm]",
        title="Fig. 12: planned cable length change l(theta) - l(0) (3 cables per segment)",
    )
    # colour: the segment anchoring the cable; line style: the cable within its segment
    for k, style in enumerate(("-", "--", ":")):
        ax.plot([], [], style, color="0.3", label=f"cable {k + 1} of its segment")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, out_dir / "fig12_cable_length_change.png"))

    fig, axes = plt.subplots(len(shown), 2, figsize=(11, 3.2 * len(shown)), squeeze=False)
    theta = np.degrees(sim.theta).reshape(len(sim.time), arm.n_joints, 2)
    plan_theta = np.degrees(sim.theta_plan).reshape(len(sim.time), arm.n_joints, 2)
    for row, s in enumerate(shown):
        j0, j1 = arm.segment_start[s], arm.segment_start[s + 1]
        for col, name in enumerate(("alpha (t1)", "beta (t2)")):
            ax = axes[row, col]
            for j in range(j0, j1):
                ax.plot(sim.time, theta[:, j, col], lw=0.9, label=f"joint {j - j0 + 1}")
            ax.plot(sim.time, plan_theta[:, j0, col], "k--", lw=1.2, label="plan")
            ax.set(xlabel="time [s]", ylabel="joint angle [deg]", title=f"segment {s + 1}, {name}")
        axes[row, 0].legend(fontsize=7, ncol=2)
    fig.suptitle("Fig. 13-15: planned and simulated joint angles")
    fig.tight_layout()
    paths.append(save_figure(fig, out_dir / "fig13_15_joint_angles.png"))

    fig, axes = plt.subplots(1, len(shown), figsize=(5 * len(shown), 3.8), squeeze=False)
    for col, s in enumerate(shown):
        ax = axes[0, col]
        for k, y in enumerate(c for c in range(arm.n_cables) if arm.cable_segment[c] == s):
            ax.plot(
                sim.time, sim.motor_tension[:, y], color=colors[k], label=f"cable {y + 1} motor"
            )
            ax.plot(sim.time, sim.anchor_tension[:, y], ":", color=colors[k], label="anchor")
        ax.set(xlabel="time [s]", ylabel="driving tension [N]", title=f"segment {s + 1}")
        ax.legend(fontsize=7)
    fig.suptitle("Fig. 16-18: driving-cable tension (solid: motor end, dotted: anchor end)")
    fig.tight_layout()
    paths.append(save_figure(fig, out_dir / "fig16_18_driving_tension.png"))

    pairs = arm.linkage_pairs
    fig, axes = plt.subplots(len(shown), 2, figsize=(11, 3.2 * len(shown)), squeeze=False)
    for row, s in enumerate(shown):
        mine = [p for p, (j, _) in enumerate(pairs) if arm.joint_segment[j] == s]
        for col, name in enumerate(("alpha (t1) pairs", "beta (t2) pairs")):
            ax = axes[row, col]
            for k, p in enumerate(mine):
                c = colors[k % len(colors)]
                ax.plot(sim.time, sim.linkage_tension[:, p, col, 0], color=c, label=f"pair {k + 1}")
                ax.plot(sim.time, sim.linkage_tension[:, p, col, 1], "--", color=c)
            ax.set(
                xlabel="time [s]", ylabel="linkage tension [N]", title=f"segment {s + 1}, {name}"
            )
        axes[row, 0].legend(fontsize=7, ncol=2)
    fig.suptitle("Fig. 19-21: linkage-cable tension (solid / dashed: the two sides of a pair)")
    fig.tight_layout()
    paths.append(save_figure(fig, out_dir / "fig19_21_linkage_tension.png"))

    # one axis per coordinate: x, y and z differ by metres, their deviations by millimetres
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True, layout="constrained")
    for i, axis in enumerate("xyz"):
        axes[i].plot(sim.time, 1e3 * sim.end_position[:, i], color=colors[i], label="simulated")
        axes[i].plot(sim.time, 1e3 * sim.end_position_plan[:, i], "k--", lw=1, label="plan")
        axes[i].set(ylabel=f"{axis} [mm]")
        axes[i].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title("end point P_N against its plan")
    error = 1e3 * np.linalg.norm(sim.end_position - sim.end_position_plan, axis=1)
    axes[3].plot(sim.time, error, color="tab:red")
    axes[3].set(xlabel="time [s]", ylabel="|end - plan| [mm]")
    axes[3].grid(alpha=0.3)
    paths.append(save_figure(fig, out_dir / "end_point.png"))
    return paths


def run(
    arm: Arm,
    scenario,
    out_dir: Path,
    progress=None,
    raise_on_failure: bool = True,
    figures_on: bool = True,
) -> dict:
    """Plan + simulate `scenario` (a `dynamics.Scenario` or a TOML path), write
    ``trajectory.npz`` and (figures_on) the figures into `out_dir`; returns numbers, files and
    figure paths."""
    if not isinstance(scenario, dy.Scenario):
        scenario = load_scenario(scenario)
    plan, sim = dy.simulate(arm, scenario, progress=progress, raise_on_failure=raise_on_failure)
    out_dir = Path(out_dir)
    npz = save_npz(out_dir / "trajectory.npz", scenario.arm_for(arm), scenario, plan, sim)
    figs = figures(arm, plan, sim, out_dir) if figures_on else []
    return {"numbers": summary_numbers(arm, plan, sim), "files": [npz], "figures": figs}


class SimulateStudy(NamedTuple):
    """`sccm simulate` as a `studies.base.CommandStudy` (run by `app.runner.run_command`):
    plan + simulate `scenario`; ``trajectory.npz`` and (figures_on) the figures."""

    arm: Arm
    scenario: dy.Scenario
    config: str = ""
    scenario_file: str = ""
    progress: Callable[[str], None] | None = None
    figures_on: bool = True
    command: str = "simulate"

    def inputs(self) -> dict:
        return {"config": self.config, "scenario": self.scenario_file}

    def run(self):
        return dy.simulate(self.arm, self.scenario, progress=self.progress)

    def summarize(self, raw, seconds: float) -> dict:
        return summary_numbers(self.arm, *raw)

    def figures(self, raw, out_dir: Path) -> list[Path]:
        plan, sim = raw
        out_dir = Path(out_dir)
        npz = save_npz(
            out_dir / "trajectory.npz", self.scenario.arm_for(self.arm), self.scenario, plan, sim
        )
        return [npz] + (figures(self.arm, plan, sim, out_dir) if self.figures_on else [])

    def lines(self, n: dict) -> list[str]:
        """What `sccm simulate` prints."""
        s = self.scenario.settings
        return [
            f"scenario {self.scenario.name}: {n['simulated_s']:.2f} s simulated in "
            f"{n['wall_s']:.1f} s wall ({s.integrator}, h = {1e3 * s.time_step:g} ms), "
            f"{failure_text(n['failure'])}",
            f"cable length change max {n['cable_length_change_max_mm']:.1f} mm; driving tension "
            f"{n['driving_tension_min_n']:.1f}..{n['driving_tension_max_n']:.1f} N (peak at "
            f"{n['driving_tension_max_time_s']:.1f} s); linkage tension max "
            f"{n['linkage_tension_max_n']:.1f} N",
            f"joint deviation from the plan max {n['joint_deviation_max_deg']:.3f} deg; end point "
            f"deviation max {n['end_deviation_max_mm']:.2f} mm",
        ]


def comparison_rows(numbers: dict) -> list[dict]:
    """The paper's Sec. 5.4 statements beside our numbers."""
    from sccm_jax.studies import paper

    assumed = "assumed trajectory, pretension (30 N) and friction smoothing; see notes"
    n = numbers
    per_segment = n["cable_length_change_max_per_segment_mm"]
    return [
        _row(
            "largest driving-cable length change [mm] (Fig. 12)",
            f"< {paper.TRAJECTORY_CABLE_CHANGE_MAX_MM:g}",
            f"{n['cable_length_change_max_mm']:.1f}",
            "within"
            if n["cable_length_change_max_mm"] < paper.TRAJECTORY_CABLE_CHANGE_MAX_MM
            else "exceeds",
            "assumed trajectory (bends of Eq. 33, at most 15 deg per segment)",
            key=paper.KEY_FIG12_CABLE_CHANGE,
        ),
        _row(
            "length change by segment, base to tip [mm]",
            "smaller closer to the base",
            ", ".join(f"{v:.1f}" for v in per_segment),
            "agrees" if np.all(np.diff(per_segment) >= 0) else "not increasing toward the tip",
            "assumed bends alternate in sign (Eq. 33): a distal cable's changes partly cancel "
            "along the segments it crosses",
        ),
        _row(
            "driving-tension peak [N] (Fig. 16-18)",
            f"about {paper.TRAJECTORY_DRIVING_PEAK_N:g}",
            f"{n['driving_tension_max_n']:.1f} at {n['driving_tension_max_time_s']:.1f} s",
            f"{n['driving_tension_max_n'] - paper.TRAJECTORY_DRIVING_PEAK_N:+.1f}",
            assumed,
            key=paper.KEY_FIG16_DRIVING_PEAK,
        ),
        _row(
            "time with every driving tension < 50 N",
            "most of the motion",
            f"{100 * n['driving_below_50n_fraction']:.0f}%",
            "",
            assumed,
            key=paper.KEY_FIG16_DRIVING_MOSTLY_BELOW,
        ),
        _row(
            "smallest driving tension [N]",
            "not reported",
            f"{n['driving_tension_min_n']:.1f}",
            "",
            "slack below 0 (none if positive)",
        ),
        _row(
            "linkage-tension peak [N] (Fig. 19-21)",
            f"< {paper.TRAJECTORY_LINKAGE_MAX_N:g}",
            f"{n['linkage_tension_max_n']:.1f}",
            "within" if n["linkage_tension_max_n"] < paper.TRAJECTORY_LINKAGE_MAX_N else "exceeds",
            "linkage pretension 40 N assumed",
            key=paper.KEY_FIG19_LINKAGE_PEAK,
        ),
        _row(
            "largest joint deviation from the plan [deg] (Fig. 13-15)",
            f"jitter at about {paper.TRAJECTORY_JUMP_TIME_S:g} s (700 g tool)",
            f"{n['joint_deviation_max_deg']:.3f} at {n['joint_deviation_max_time_s']:.1f} s",
            "no jitter reproduced",
            "assumed legs of 10 s start and stop with zero acceleration (minimum jerk)",
            key=paper.KEY_FIG13_JOINT_JITTER,
        ),
        _row(
            "largest spread of joint angles within a segment [deg]",
            "synchronous (linkage cables)",
            f"{n['joint_spread_in_segment_max_deg']:.3f}",
            "",
            "",
        ),
        _row(
            "largest end-point deviation from the plan [mm]",
            "not reported",
            f"{n['end_deviation_max_mm']:.2f} (final {n['end_deviation_final_mm']:.2f})",
            "",
            "",
        ),
    ]


def reproduce(arm: Arm, out_dir, quick: bool, progress=None) -> dict:
    """`sccm reproduce` study: the assumed paper trajectory (Sec. 5.4, Fig. 12-21).

    progress: callback of one progress line (the app's printer; None: silent).

    quick: the same trajectory at a 5 ms step (Jacobian every 10 steps) instead of 2 ms.
    """
    import dataclasses

    scenario = load_scenario(DEFAULT_SCENARIO).for_segments(arm.n_segments)
    if quick:
        settings = dataclasses.replace(
            scenario.settings, time_step=5e-3, output_every=2, jacobian_every=10
        )
        scenario = dataclasses.replace(scenario, settings=settings)
    result = run(arm, scenario, Path(out_dir), progress=progress)
    numbers = result["numbers"]
    write_json(Path(out_dir) / "trajectory.json", numbers)
    s = scenario.settings
    notes = [
        "The paper does not print its task trajectory. The assumed one "
        f"({DEFAULT_SCENARIO}): from the straight arm, a joint-space swing to the alpha angles "
        "of Eq. 33 (0-10 s, minimum jerk), then a straight end-point line to the Eq. 33 "
        "configuration (10-20 s) by damped least-squares IK; motors follow l(theta_plan) - l(0). "
        "700 g tool, zero gravity, capstan friction mu = 0.309, linkage damping of the config.",
        f"Friction law: {s.friction_law}"
        + (
            f" ({s.hole_law} holes: static friction, no velocity scale)"
            if s.friction_law == "stick_slip"
            else " (kappa = tanh(v / v_s): depends on v_s)"
        )
        + f". Integration: {s.integrator}, h = {1e3 * s.time_step:g} ms, force Jacobian every "
        f"{s.jacobian_every} steps; simulated {numbers['simulated_s']:.1f} s in "
        f"{numbers['wall_s']:.1f} s wall (compile included). docs/dynamics.md has the "
        "integrator measurements.",
    ]
    return {"rows": comparison_rows(numbers), "figures": result["figures"], "notes": notes}
