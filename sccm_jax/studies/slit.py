"""Slit crossing (paper Sec. 5.5, Fig. 22-23): one simulated crossing, its NumPy series and
numbers, `sccm slit` (`SlitRun`) and the report study. The scenario file is read by
`sccm_jax.config.slit`, the crossing model (plan, rollout, metrics) is `sccm_jax.sim.crossing`,
geometry and contact `sccm_jax.model.clearance`, Fig. 23 and series.npz `studies.slit_figures`;
their names are re-exported here.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.config.slit import SlitScenario, load_scenario, scenario_from_dict
from sccm_jax.errors import InputError
from sccm_jax.model.arm import Arm
from sccm_jax.model.clearance import body_names, contact_report, trajectory_clearances
from sccm_jax.sim.crossing import (
    Crossing,
    CrossingMetrics,
    crossing_metrics,
    crossing_rollout,
    crossing_sample,
    prepare_crossing,
    shaped_motor,
    start_equilibrium,
    tool_track,
)
from sccm_jax.sim.planning import aligned_posture
from sccm_jax.sim.rollout import FAILURES
from sccm_jax.studies.base import failure_text
from sccm_jax.studies.slit_figures import SLIT_FIELDS, crossing_figure, write_series

__all__ = [  # re-exported: the scenario (config.slit), the crossing model (sim.crossing), files
    "SLIT_FIELDS",
    "Crossing",
    "CrossingMetrics",
    "SlitScenario",
    "aligned_posture",
    "crossing_metrics",
    "crossing_figure",
    "crossing_rollout",
    "crossing_sample",
    "load_scenario",
    "prepare_crossing",
    "scenario_from_dict",
    "shaped_motor",
    "start_equilibrium",
    "tool_track",
    "write_series",
]


# ------------------------------------------------------------------------------------------
# One crossing: series and report (its figure and files: slit_figures)
# ------------------------------------------------------------------------------------------

_rollout_jit = jax.jit(crossing_rollout, static_argnames="settings")
_metrics_jit = jax.jit(crossing_metrics)
_clearances_jit = jax.jit(trajectory_clearances)
_track_jit = jax.jit(tool_track)


def simulate_crossing(arm: Arm, scenario: SlitScenario, crossing: Crossing | None = None) -> dict:
    """Simulate one crossing; NumPy series, `CrossingMetrics` and the `contact_report`.

    Series on the output grid: time (K,), theta (K, 2N), tool (K, 2) and tool_plan (K, 2) in
    slit coordinates, clearances (K, N + 1, 2) [m].
    """
    import time as _time

    cr = prepare_crossing(arm, scenario) if crossing is None else crossing
    t0 = _time.perf_counter()
    theta, carry, res = _rollout_jit(arm, cr, scenario.settings)
    theta.block_until_ready()
    wall = _time.perf_counter() - t0
    metrics = jax.tree.map(np.asarray, _metrics_jit(arm, cr, theta, carry, res))
    clear = np.asarray(_clearances_jit(arm, cr.slit, theta))
    time = np.asarray(cr.time)
    plan_clear = np.asarray(_clearances_jit(arm, cr.slit, cr.theta_plan))
    return {
        "time": time,
        "theta": np.asarray(theta),
        "tool": np.asarray(_track_jit(arm, cr.slit, theta)),
        "tool_plan": np.asarray(cr.tool_plan),
        "clearances": clear,
        "slit": cr.slit,
        "metrics": metrics,
        "contact": contact_report(time, clear, body_names(arm)),
        "planned_contact": contact_report(time, plan_clear, body_names(arm)),
        "failure": FAILURES[int(metrics.failure)],
        "wall_seconds": wall,
        "steps": (time.size - 1) * scenario.settings.output_every,
    }


def crossing_numbers(sim: dict) -> dict:
    """The key numbers of `simulate_crossing` for summaries (JSON-ready)."""
    m = sim["metrics"]
    return {
        "amplitude_m": float(m.amplitude),
        "max_deviation_m": float(m.max_deviation),
        "rms_oscillation_m": float(m.rms_oscillation),
        "entered": bool(m.entered),
        "entry_time_s": float(m.entry_time),
        "contact": sim["contact"],
        "planned_path": sim["planned_contact"],
        "failure": sim["failure"],
        "failure_time_s": float(m.failure_time),
        "equilibrium_residual_n_m": float(m.equilibrium_residual),
        "steps": sim["steps"],
        "wall_seconds": sim["wall_seconds"],
    }


def compensated_simulations(arm: Arm, scenario: SlitScenario, crossing: Crossing) -> dict:
    """The compensated plan of the crossing (`refinement.compensate_crossing`, the scenario's
    ``[compensation]`` options) and its simulations: ``{"feedforward": sim, "compensated": sim,
    "method": numbers}`` (``compensated`` is the feedforward when no refinement ran)."""
    from sccm_jax.studies.refinement import compensate_crossing, compensation_numbers

    comp = compensate_crossing(arm, crossing, scenario.settings, scenario.compensation)
    out = {"method": compensation_numbers(comp)}
    for key in ("feedforward", "compensated"):
        motor = jnp.asarray(comp[key])
        out[key] = simulate_crossing(arm, scenario, crossing._replace(motor=motor))
    return out


PLANS = ("open_loop", "compensated")


class SlitRun(NamedTuple):
    """`sccm slit` as a `studies.base.CommandStudy` (run by `app.runner.run_command`): the
    crossing, series.npz and crossing.png.

    plan "compensated": also the friction-aware plan (`compensated_simulations`); its numbers go
    to ``results["compensated"]`` (with ``feedforward_only`` and ``method``), the figure shows
    open loop against compensated, series.npz gets ``tool_compensated``.
    """

    arm: Arm
    scenario: SlitScenario
    config: str = ""
    plan: str = "open_loop"
    command: str = "slit"

    def inputs(self) -> dict:
        return {
            "scenario_file": self.scenario.source,
            "scenario": dataclasses.asdict(self.scenario),
            "config": self.config,
            "arm": self.arm.name,
            "plan": self.plan,
        }

    def run(self) -> dict:
        if self.plan not in PLANS:
            raise InputError("plan", f"must be 'open_loop' or 'compensated', got {self.plan!r}")
        crossing = prepare_crossing(self.arm, self.scenario)
        sim = simulate_crossing(self.arm, self.scenario, crossing)
        comp = None
        if self.plan == "compensated":
            comp = compensated_simulations(self.arm, self.scenario, crossing)
        return {"sim": sim, "compensated": comp}

    def summarize(self, raw: dict, seconds: float) -> dict:
        results = crossing_numbers(raw["sim"])
        comp = raw["compensated"]
        if comp is not None:
            results["compensated"] = crossing_numbers(comp["compensated"]) | {
                "feedforward_only": crossing_numbers(comp["feedforward"]),
                "method": comp["method"],
            }
        return results

    def figures(self, raw: dict, out_dir) -> list[str]:
        from pathlib import Path

        arm, out_dir, sim, comp = self.arm, Path(out_dir), raw["sim"], raw["compensated"]
        sims, extra = {"open loop": sim}, {}
        if comp is not None:
            sims["compensated"] = comp["compensated"]
            extra = {"tool_compensated": comp["compensated"]["tool"]}
        write_series(out_dir / "series.npz", arm, sim, **extra)
        height = float(arm.tool_height)
        fig = crossing_figure(sims, self.scenario, height, out_dir / "crossing.png")
        return ["series.npz", Path(fig).name]

    def lines(self, res: dict) -> list[str]:
        """What `sccm slit` prints."""
        c = res["contact"]
        first = c["first_contact"]
        out = [
            f"scenario {self.scenario.name}: {res['steps']} steps in "
            f"{res['wall_seconds']:.1f} s, {failure_text(res['failure'])}",
            f"oscillation amplitude after entry {1e3 * res['amplitude_m']:.2f} mm, largest "
            f"deviation {1e3 * res['max_deviation_m']:.2f} mm, smallest clearance "
            f"{1e3 * c['smallest_clearance_m']:.2f} mm ({c['smallest_clearance_body']}, "
            f"{c['smallest_clearance_surface']} surface, t = "
            f"{c['smallest_clearance_time_s']:.2f} s)",
            "no contact"
            if first is None
            else f"CONTACT: {first['body']} touches the {first['surface']} surface at "
            f"t = {first['time_s']:.2f} s",
        ]
        for label, r in (
            ("feedforward only", res.get("compensated", {}).get("feedforward_only")),
            ("compensated", res.get("compensated")),
        ):
            if r is not None:
                first = r["contact"]["first_contact"]
                out.append(
                    f"{label}: amplitude {1e3 * r['amplitude_m']:.2f} mm, largest deviation "
                    f"{1e3 * r['max_deviation_m']:.2f} mm, smallest clearance "
                    f"{1e3 * r['contact']['smallest_clearance_m']:.2f} mm, "
                    + ("no contact" if first is None else f"CONTACT at t = {first['time_s']:.2f} s")
                )
        return out


def _scaled_to(arm: Arm, scenario: SlitScenario, reference: Arm) -> SlitScenario:
    """The scenario of the `reference` arm (the paper's) on another arm (a reduced test arm): the
    leading segments of its start posture, approach and insertion lengths scaled by the arm's
    length over the reference arm's."""
    share = float(jnp.sum(arm.link_length)) / float(jnp.sum(reference.link_length))
    n_start = len(scenario.start_segment_angles)
    if arm.n_segments == n_start and abs(share - 1.0) < 1e-9:
        return scenario
    seg0 = np.zeros((arm.n_segments, 2))
    k = min(arm.n_segments, n_start)
    seg0[:k] = np.asarray(scenario.start_segment_angles)[:k]
    return dataclasses.replace(
        scenario,
        start_segment_angles=tuple(map(tuple, seg0)),
        approach_length=scenario.approach_length * share,
        insertion=scenario.insertion * share,
    )


def reproduce(arm: Arm, out_dir, quick: bool, reference: Arm | None = None) -> dict:
    """`sccm reproduce` study slit_crossing (Sec. 5.5, Fig. 22-23), with and without friction,
    and the friction-aware compensated plan (feedforward alone in the quick report).

    reference: the arm the scenario file was written for (the paper arm, configs/paper.toml;
    None: `arm` itself); on another arm the scenario is scaled (`_scaled_to`).
    """
    from pathlib import Path

    from sccm_jax.app import io
    from sccm_jax.studies import paper

    out_dir = Path(out_dir)
    scenario = load_scenario("configs/scenarios/slit_crossing.toml", quick=quick)
    scenario = _scaled_to(arm, scenario, arm if reference is None else reference)
    crossing = prepare_crossing(arm, scenario)
    sims = {
        f"mu = {float(arm.hole_mu):.3f}": simulate_crossing(arm, scenario, crossing),
        "mu = 0": simulate_crossing(arm.replace(hole_mu=jnp.zeros(())), scenario, crossing),
    }
    # the friction-aware plan (issue 15); the quick report runs its feedforward alone
    if quick:
        options = dataclasses.replace(scenario.compensation, refine_steps=0)
        scenario = dataclasses.replace(scenario, compensation=options)
    comp = compensated_simulations(arm, scenario, crossing)
    comp_label = "compensated" + (" (feedforward only)" if quick else "")
    sims[comp_label] = comp["compensated"]
    fig = crossing_figure(sims, scenario, float(arm.tool_height), out_dir / "crossing.png")
    write_series(out_dir / "series.npz", arm, next(iter(sims.values())))  # with friction
    numbers = {k: crossing_numbers(s) for k, s in sims.items()}
    io.write_json(
        out_dir / "slit_crossing.json",
        {"scenario": dataclasses.asdict(scenario), "results": numbers},
    )
    fric, free, compensated = (numbers[k] for k in sims)
    tol = 0.5 * (scenario.gap - float(arm.tool_height))
    cause_amp = (
        f"with friction (mu = {float(arm.hole_mu):.3f}) the largest deviation from the plan is "
        f"{1e3 * fric['max_deviation_m']:.1f} mm; without friction the amplitude is "
        f"{1e3 * free['amplitude_m']:.2f} mm. The paper's approach path, timing and Adams model "
        "are not given: this scenario's are assumed (configs/scenarios/slit_crossing.toml)"
    )
    rows = [
        {
            "quantity": "tolerance across the slit (gap - tool height) / 2 [mm]",
            "paper": paper.SLIT_TOLERANCE_MM,
            "model": round(1e3 * tol, 2),
            "difference": round(1e3 * tol - paper.SLIT_TOLERANCE_MM, 2) + 0.0,
            "cause": "",
            "key": paper.KEY_FIG23_TOLERANCE,
        },
        {
            "quantity": "largest oscillation amplitude after entry [mm] (half peak-to-peak)",
            "paper": paper.SLIT_AMPLITUDE_MM,
            "model": round(1e3 * fric["amplitude_m"], 2),
            "difference": round(1e3 * fric["amplitude_m"] - paper.SLIT_AMPLITUDE_MM, 2),
            "cause": cause_amp,
            "key": paper.KEY_FIG23_AMPLITUDE,
        },
        {
            "quantity": "same without friction (mu = 0) [mm]",
            "paper": "",
            "model": round(1e3 * free["amplitude_m"], 2),
            "difference": "",
            "cause": "elastic cable network alone",
        },
        {
            "quantity": "largest deviation from the plan after entry [mm]",
            "paper": "not reported",
            "model": round(1e3 * fric["max_deviation_m"], 2),
            "difference": "",
            "cause": "",
        },
        {
            "quantity": "smallest clearance [mm] (negative: penetration)",
            "paper": "not reported",
            "model": round(1e3 * fric["contact"]["smallest_clearance_m"], 2),
            "difference": "",
            "cause": "",
        },
        {
            "quantity": f"{comp_label} plan: largest oscillation amplitude after entry [mm]",
            "paper": paper.SLIT_AMPLITUDE_MM,
            "model": round(1e3 * compensated["amplitude_m"], 2),
            "difference": round(1e3 * compensated["amplitude_m"] - paper.SLIT_AMPLITUDE_MM, 2),
            "cause": "friction-aware feedforward (inverse statics along the plan)"
            + ("" if quick else " + gradient refinement through the rollout")
            + " (sccm_jax.sim.compensation, sccm_jax.studies.refinement; docs/studies.md)",
        },
        {
            "quantity": f"{comp_label} plan: largest deviation from the plan after entry [mm]",
            "paper": f"tolerance {paper.SLIT_TOLERANCE_MM:g}",
            "model": round(1e3 * compensated["max_deviation_m"], 2),
            "difference": "",
            "cause": "",
        },
        {
            "quantity": f"{comp_label} plan: smallest clearance [mm] (negative: penetration)",
            "paper": "not reported",
            "model": round(1e3 * compensated["contact"]["smallest_clearance_m"], 2),
            "difference": "",
            "cause": "",
        },
    ]
    notes = [
        f"Scenario {scenario.source} ({'quick' if quick else 'full'}): approach "
        f"{scenario.approach_length:.2f} m in {scenario.approach_time:g} s, hold "
        f"{scenario.settle_time:g} s, h = {scenario.settings.time_step:g} s "
        f"({scenario.settings.integrator}).",
    ]
    for label, n in numbers.items():
        c = n["contact"]["first_contact"]
        where = (
            "no contact"
            if c is None
            else f"first contact: {c['body']} with the {c['surface']} surface at "
            f"t = {c['time_s']:.2f} s"
        )
        notes.append(
            f"{label}: amplitude {1e3 * n['amplitude_m']:.2f} mm, largest deviation "
            f"{1e3 * n['max_deviation_m']:.2f} mm, {where}; simulation "
            f"{n['failure']}, {n['steps']} steps in {n['wall_seconds']:.1f} s."
        )
    return {"rows": rows, "figures": [fig], "notes": notes}
