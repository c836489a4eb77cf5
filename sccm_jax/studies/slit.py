"""Slit crossing (paper Sec. 5.5, Fig. 22-23): the scenario, the planned crossing, its
simulation and clearances (geometry and contact in `sccm_jax.model.clearance`), the report and
figure.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.config.fields import Fields, read_toml
from sccm_jax.errors import ConfigError, InputError, PhysicalFailure
from sccm_jax.model.arm import Arm
from sccm_jax.model.clearance import (
    Slit,
    body_names,
    contact_report,
    make_slit,
    slit_coordinates,
    tool_centre,
    trajectory_clearances,
)
from sccm_jax.model.kinematics import end_pose, joint_angles
from sccm_jax.model.statics import equilibrium, static_residual
from sccm_jax.sim.planning import Waypoint, aligned_posture, motor_at, plan_trajectory
from sccm_jax.sim.rollout import (
    FAILURES,
    INTEGRATORS,
    Settings,
    motor_rollout,
)

# ------------------------------------------------------------------------------------------
# Study files (TOML)
# ------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------
# The scenario: slit placement and approach path
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SlitScenario:
    """A slit crossing (configs/scenarios/slit_crossing.toml). Lengths [m], times [s].

    The end point P_N moves on a straight line of `approach_length` along `direction` (default:
    the end axis at the start) in `approach_time` (minimum-jerk timing), then the motors hold
    for `settle_time`. The slit's centre line runs along that direction through the planned
    tool centre at the end of the approach, shifted by `path_offset` along the normal; the
    mouth lies `insertion` before that point. `normal_hint` is orthogonalized to the direction.
    """

    name: str
    gap: float
    depth: float
    thickness: float
    insertion: float
    path_offset: float
    normal_hint: tuple[float, float, float]
    start_segment_angles: tuple[tuple[float, float], ...]  # (S, 2) [rad]
    direction: tuple[float, float, float] | None
    approach_length: float
    approach_time: float
    settle_time: float
    settings: Settings
    source: str

    @property
    def horizon(self) -> float:
        return self.approach_time + self.settle_time


_SCENARIO_TIMES = {"duration_s", "settle_s", "time_step_s", "output_every", "jacobian_every"}


def scenario_from_dict(data: dict, source: str = "<dict>", quick: bool = False) -> SlitScenario:
    """Validate a parsed scenario mapping; `quick` applies its ``[quick]`` overrides."""
    top = Fields(
        data, source, "", {"name", "description", "slit", "approach", "simulation", "quick"}
    )
    name = top.string("name")
    sl = top.table(
        "slit",
        {"gap_m", "depth_m", "plate_thickness_m", "insertion_m", "path_offset_m", "normal"},
        required=True,
    )
    ap = top.table(
        "approach",
        {"start_segment_angles_deg", "direction", "length_m", "duration_s", "settle_s"},
        required=True,
    )
    sim = top.table(
        "simulation", {"integrator", "time_step_s", "output_every", "jacobian_every", "tool"}
    )
    fast = top.table("quick", _SCENARIO_TIMES)
    over = fast.data if quick else {}

    def timed(table: Fields, key: str, **kw):
        return (
            Fields(over, source, "quick").number(key, **kw)
            if key in over
            else table.number(key, **kw)
        )

    seg = ap.data.get("start_segment_angles_deg")
    if not isinstance(seg, list) or not seg:
        raise ap.error("start_segment_angles_deg", "must be a list of [alpha, beta] per segment")
    seg = ap.array("start_segment_angles_deg", (len(seg), 2))
    direction = None
    if ap.has("direction"):
        d = ap.array("direction", (3,))
        if np.linalg.norm(d) == 0:
            raise ap.error("direction", "must be a non-zero vector")
        direction = tuple(d / np.linalg.norm(d))
    try:
        settings = Settings(
            integrator=sim.string("integrator", "linear_implicit_euler", tuple(INTEGRATORS)),
            time_step=timed(sim, "time_step_s", default=Settings.time_step, above=0.0),
            output_every=timed(sim, "output_every", default=10, lo=1, integer=True),
            jacobian_every=timed(sim, "jacobian_every", default=1, lo=1, integer=True),
            tool=sim.boolean("tool", True),
        )
    except InputError as e:  # a combination of keys (e.g. jacobian_every vs output_every)
        section = "quick" if e.name in over else "simulation"
        raise ConfigError(source, f"{section}.{e.name}", e.reason) from None
    return SlitScenario(
        name=name,
        gap=sl.number("gap_m", above=0.0),
        depth=sl.number("depth_m", above=0.0),
        thickness=sl.number("plate_thickness_m", above=0.0),
        insertion=sl.number("insertion_m", lo=0.0),
        path_offset=sl.number("path_offset_m", 0.0),
        normal_hint=tuple(sl.array("normal", (3,))),
        start_segment_angles=tuple(map(tuple, np.deg2rad(seg))),
        direction=direction,
        approach_length=ap.number("length_m", above=0.0),
        approach_time=timed(ap, "duration_s", above=0.0),
        settle_time=timed(ap, "settle_s", lo=0.0),
        settings=settings,
        source=source,
    )


def load_scenario(path, quick: bool = False) -> SlitScenario:
    """Read and validate a slit-crossing scenario TOML (ConfigError names file, key, reason)."""
    data, src = read_toml(path)
    return scenario_from_dict(data, src, quick)


class Crossing(NamedTuple):
    """A planned crossing, ready to simulate (a pytree; one shared by every Monte-Carlo sample).

    time: (K,) output grid = motor knots, step `settings.output_dt` [s]; motor: (K, W) planned
    take-up l_m (Eq. 32) [m]; theta_plan: (K, 2N) planned joint angles [rad]; tool_plan: (K, 2)
    planned tool centre in slit coordinates [m]. After the approach the plan holds.
    """

    slit: Slit
    time: jax.Array
    motor: jax.Array
    theta_plan: jax.Array
    tool_plan: jax.Array


def _check_output_grid(scenario: SlitScenario) -> int:
    dt = scenario.settings.output_dt
    for what, t in (("approach.duration_s", scenario.approach_time), ("horizon", scenario.horizon)):
        if abs(t / dt - round(t / dt)) > 1e-6:
            raise ConfigError(
                scenario.source,
                what,
                f"{t} s is not a multiple of the output step {dt} s (time_step_s * output_every)",
            )
    return int(round(scenario.horizon / dt)) + 1


@jax.jit
def _held_plan(arm: Arm, plan_time, plan_motor, plan_theta, time):
    """Motor take-up, joint angles and tool centre (world) of the plan on `time`, held after
    the plan's end."""
    motor = jax.vmap(lambda t: motor_at(plan_time, plan_motor, t))(time)
    k = jnp.minimum(jnp.arange(time.shape[0]), plan_theta.shape[0] - 1)
    theta = plan_theta[k]
    tool = jax.vmap(lambda th: tool_centre(arm, *end_pose(arm, th)))(theta)
    return motor, theta, tool


def prepare_crossing(arm: Arm, scenario: SlitScenario, tolerance: float = 1e-4) -> Crossing:
    """Plan the approach on `arm` and place the slit (`SlitScenario`).

    The end of the approach is the posture with P_N on the straight line and the end axis along
    it (`aligned_posture`); the plan (`planning.plan_trajectory`, one Cartesian leg with
    minimum-jerk timing) follows the line with the posture interpolated between the two. Raises
    PhysicalFailure when no aligned posture reaches the end of the line within `tolerance` [m].
    """
    seg0 = np.asarray(scenario.start_segment_angles)
    if seg0.shape != (arm.n_segments, 2):
        raise ConfigError(
            scenario.source,
            "approach.start_segment_angles_deg",
            f"has {seg0.shape[0]} segments, the arm has {arm.n_segments}",
        )
    if np.any(np.asarray(arm.gravity) != 0):
        raise InputError(
            "environment.gravity_m_s2",
            "the slit crossing starts from the static equilibrium of statics.equilibrium, "
            "which has no gravity: use a zero-gravity arm (space)",
        )
    n_out = _check_output_grid(scenario)
    dt = scenario.settings.output_dt
    p0, r0 = end_pose(arm, joint_angles(arm, jnp.asarray(seg0)))
    direction = np.asarray(r0[:, 2] if scenario.direction is None else scenario.direction)
    direction = direction / np.linalg.norm(direction)
    target = np.asarray(p0) + scenario.approach_length * direction
    seg1, miss = aligned_posture(arm, seg0, target, direction)
    if not miss <= tolerance:
        raise PhysicalFailure(
            f"slit scenario {scenario.name}: no posture puts the end point at "
            f"{np.round(target, 4).tolist()} m with the end axis along the approach "
            f"(residual {1e3 * miss:.2f} mm); shorten approach.length_m or change the start"
        )
    plan = plan_trajectory(
        arm,
        [
            Waypoint(0.0, segment_angles=seg0),
            Waypoint(scenario.approach_time, segment_angles=seg1, leg="cartesian"),
        ],
        sample_dt=dt,
    )
    time = jnp.arange(n_out) * dt
    motor, theta_plan, tool_world = _held_plan(arm, plan.time, plan.motor, plan.joint_angles, time)
    normal = np.asarray(scenario.normal_hint, dtype=float)
    normal = normal - (normal @ direction) * direction
    if np.linalg.norm(normal) < 1e-9:
        raise ConfigError(scenario.source, "slit.normal", "is parallel to the approach direction")
    normal = normal / np.linalg.norm(normal)
    origin = (
        np.asarray(tool_world[-1])
        - (scenario.path_offset + 0.5 * scenario.gap) * normal
        - scenario.insertion * direction
    )
    slit = make_slit(origin, direction, normal, scenario.gap, scenario.depth, scenario.thickness)
    return Crossing(slit, time, motor, theta_plan, slit_coordinates(slit, tool_world))


# ------------------------------------------------------------------------------------------
# Simulating the crossing
# ------------------------------------------------------------------------------------------


def start_equilibrium(arm: Arm, theta: jax.Array, motor: jax.Array):
    """Rest posture under the motor take-up `motor` (W,), near `theta`, differentiable.

    `statics.equilibrium` (damped Newton, frictionless at rest) finds it; one more Newton step
    from that solution, ``theta* - (dr/dtheta)^-1 r(theta*)``, carries the derivatives
    (implicit function theorem: exact first order, as r(theta*) = 0). Returns theta (2N,) [rad]
    and the force imbalance left, max |r| [N m].
    """
    eq = equilibrium(arm, motor, theta0=theta)
    theta0 = jax.lax.stop_gradient(eq.theta)

    def residual(th):
        return static_residual(arm, th, motor)

    theta = theta0 - jnp.linalg.solve(jax.jacfwd(residual)(theta0), residual(theta0))
    return theta, eq.residual_norm


class CrossingMetrics(NamedTuple):
    """Scalars of one simulated crossing (a pytree: vmap gives one array per field).

    Lengths [m], times [s]. Deviation = tool-centre height above the lower surface minus the
    planned height; "after entry" = from the first sample with the tool centre past the mouth.
    amplitude: half the peak-to-peak deviation after entry (the oscillation, Fig. 23);
    max_deviation: largest |deviation| after entry; rms_oscillation: RMS of the deviation about
    its mean after entry; min_clearance: smallest clearance of any body to either plate, with
    its time and body index (N = the tool); first_contact_time: inf when no contact;
    first_contact_body: -1 when none; failure: `dynamics.FAILURES` code; equilibrium_residual:
    of the start [N m].
    """

    amplitude: jax.Array
    max_deviation: jax.Array
    rms_oscillation: jax.Array
    entered: jax.Array
    entry_time: jax.Array
    min_clearance: jax.Array
    min_clearance_time: jax.Array
    min_clearance_body: jax.Array
    contact: jax.Array
    first_contact_time: jax.Array
    first_contact_body: jax.Array
    failure: jax.Array
    failure_time: jax.Array
    equilibrium_residual: jax.Array


def shaped_motor(crossing: Crossing, fraction, delay) -> jax.Array:
    """(K, W) motor take-up through a two-impulse input shaper [m] (differentiable).

    ``l_m'(t) = (1 - fraction) l_m(t) + fraction l_m(t - delay)``: the classic zero-vibration
    shaper cancels a mode of period 2 delay when fraction = 1/2 (no damping). fraction in
    [0, 1], delay [s]; (0, any) is the plan itself.
    """
    late = jax.vmap(lambda t: motor_at(crossing.time, crossing.motor, t - delay))(crossing.time)
    return (1.0 - fraction) * crossing.motor + fraction * late


def crossing_rollout(
    arm: Arm, crossing: Crossing, settings: Settings, motor: jax.Array | None = None
):
    """Simulate the crossing from rest at the static equilibrium of the first motor knots
    (`start_equilibrium`; zero gravity assumed there, as `statics.equilibrium` has none).

    Returns theta (K, 2N) on `crossing.time` [rad], the final `dynamics.Carry` (failure code and
    time) and the equilibrium residual [N m]. motor: (K, W) take-up (default the plan's).
    Pure; jit with `settings` static.
    """
    motor = crossing.motor if motor is None else motor
    theta0, res = start_equilibrium(arm, crossing.theta_plan[0], motor[0])
    n = crossing.time.shape[0] - 1
    carry, (theta, _) = motor_rollout(arm, crossing.time, motor, theta0, None, n, settings)
    return jnp.concatenate([theta0[None], theta]), carry, res


def tool_track(arm: Arm, slit: Slit, thetas: jax.Array) -> jax.Array:
    """(T, 2) tool centre in slit coordinates along joint angles (T, 2N) [m]."""
    world = jax.vmap(lambda th: tool_centre(arm, *end_pose(arm, th)))(thetas)
    return slit_coordinates(slit, world)


def crossing_metrics(arm: Arm, crossing: Crossing, theta: jax.Array, carry, residual):
    """`CrossingMetrics` of a simulated crossing theta (K, 2N) (pure, differentiable a.e.)."""
    time = crossing.time
    tool = tool_track(arm, crossing.slit, theta)
    entered = jax.lax.cummax((tool[:, 0] >= 0).astype(jnp.int32)) > 0
    any_entry = jnp.any(entered)
    n_after = jnp.maximum(jnp.sum(entered), 1)
    dev = tool[:, 1] - crossing.tool_plan[:, 1]
    hi = jnp.max(jnp.where(entered, dev, -jnp.inf))
    lo = jnp.min(jnp.where(entered, dev, jnp.inf))
    mean = jnp.sum(jnp.where(entered, dev, 0.0)) / n_after
    rms = jnp.sqrt(jnp.sum(jnp.where(entered, (dev - mean) ** 2, 0.0)) / n_after)
    clear = trajectory_clearances(arm, crossing.slit, theta)  # (K, B, 2)
    per_time_body = jnp.min(clear, axis=2)  # (K, B)
    flat = jnp.argmin(per_time_body)
    k_min, b_min = jnp.unravel_index(flat, per_time_body.shape)
    touching = per_time_body <= 0
    touch_any = jnp.any(touching, axis=1)
    k_first = jnp.argmax(touch_any)
    contact = jnp.any(touch_any)
    zero = jnp.zeros((), time.dtype)
    return CrossingMetrics(
        amplitude=jnp.where(any_entry, 0.5 * (hi - lo), zero),
        max_deviation=jnp.where(any_entry, jnp.maximum(hi, -lo), zero),
        rms_oscillation=rms,
        entered=any_entry,
        entry_time=jnp.where(any_entry, time[jnp.argmax(entered)], jnp.inf),
        min_clearance=per_time_body[k_min, b_min],
        min_clearance_time=time[k_min],
        min_clearance_body=b_min,
        contact=contact,
        first_contact_time=jnp.where(contact, time[k_first], jnp.inf),
        first_contact_body=jnp.where(contact, jnp.argmin(per_time_body[k_first]), -1),
        failure=carry.failure,
        failure_time=carry.failure_time,
        equilibrium_residual=residual,
    )


def crossing_sample(
    arm: Arm, crossing: Crossing, settings: Settings, motor: jax.Array | None = None
) -> CrossingMetrics:
    """Rollout and metrics of one crossing: the per-sample model of Monte-Carlo and tuning."""
    theta, carry, res = crossing_rollout(arm, crossing, settings, motor)
    return crossing_metrics(arm, crossing, theta, carry, res)


# ------------------------------------------------------------------------------------------
# One crossing: series, report, figure (Fig. 23)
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


def crossing_figure(sims: dict[str, dict], scenario: SlitScenario, tool_height: float, path):
    """Fig. 23: tool centre (solid) and its upper/lower surfaces (dashed) in the slit against
    the safety lines (the plates, red); deviation from the plan; smallest clearance in time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure

    fig, axes = plt.subplots(3, 1, figsize=(10, 11), constrained_layout=True)
    ax = axes[0]
    half = 0.5e3 * tool_height
    gap = 1e3 * scenario.gap
    first = next(iter(sims.values()))
    ax.plot(1e3 * first["tool_plan"][:, 0], 1e3 * first["tool_plan"][:, 1], "k:", label="plan")
    for (label, sim), color in zip(sims.items(), ("tab:blue", "tab:green"), strict=False):
        x, y = 1e3 * sim["tool"][:, 0], 1e3 * sim["tool"][:, 1]
        ax.plot(x, y, color=color, label=f"tool centre ({label})")
        ax.plot(x, y + half, "--", color=color, lw=0.8)
        ax.plot(x, y - half, "--", color=color, lw=0.8, label=f"tool surfaces ({label})")
    x_max = 1e3 * max(float(s["tool"][:, 0].max()) for s in sims.values())
    for y in (0.0, gap):
        ax.plot([0.0, max(x_max, 1.0)], [y, y], "r", lw=2)
    ax.axvline(0.0, color="r", lw=0.5, ls=":")
    ax.set_xlabel("X: along the slit from the mouth [mm]")
    ax.set_ylabel("Y: height above the lower surface [mm]")
    ax.set_title(f"slit crossing ({scenario.name}): {gap:.0f} mm gap, safety lines in red")
    ax.legend(fontsize=8, loc="best")
    for (label, sim), color in zip(sims.items(), ("tab:blue", "tab:green"), strict=False):
        dev = 1e3 * (sim["tool"][:, 1] - sim["tool_plan"][:, 1])
        axes[1].plot(sim["time"], dev, color=color, label=label)
        clear = 1e3 * sim["clearances"].min(axis=2)
        axes[2].plot(sim["time"], clear[:, -1], color=color, label=f"tool ({label})")
        axes[2].plot(
            sim["time"], clear[:, :-1].min(axis=1), "--", color=color, label=f"links ({label})"
        )
    tol = 0.5 * (gap - 2 * half)
    for s in (-tol, tol):
        axes[1].axhline(s, color="r", ls="--", lw=0.8)
    axes[1].set_ylabel("tool height - plan [mm]")
    axes[1].set_title(f"deviation across the slit (tolerance +-{tol:.1f} mm dashed)")
    axes[2].axhline(0.0, color="r", lw=1)
    axes[2].set_ylabel("smallest clearance [mm]")
    axes[2].set_xlabel("time [s]")
    for a in axes[1:]:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    return save_figure(fig, path)


class SlitRun(NamedTuple):
    """`sccm slit` as a `studies.base.CommandStudy` (run by `app.runner.run_command`): the
    crossing, series.npz and crossing.png."""

    arm: Arm
    scenario: SlitScenario
    config: str = ""
    command: str = "slit"

    def inputs(self) -> dict:
        return {
            "scenario_file": self.scenario.source,
            "scenario": dataclasses.asdict(self.scenario),
            "config": self.config,
            "arm": self.arm.name,
        }

    def run(self) -> dict:
        return simulate_crossing(self.arm, self.scenario)

    def summarize(self, sim: dict, seconds: float) -> dict:
        return crossing_numbers(sim)

    def figures(self, sim: dict, out_dir) -> list[str]:
        from pathlib import Path

        from sccm_jax.app import io

        arm, out_dir = self.arm, Path(out_dir)
        io.write_npz(
            out_dir / "series.npz",
            **{k: sim[k] for k in ("time", "theta", "tool", "tool_plan", "clearances")},
            body_names=np.asarray(body_names(arm)),
        )
        fig = crossing_figure(
            {"model": sim}, self.scenario, float(arm.tool_height), out_dir / "crossing.png"
        )
        return ["series.npz", Path(fig).name]

    def lines(self, res: dict) -> list[str]:
        """What `sccm slit` prints."""
        c = res["contact"]
        first = c["first_contact"]
        return [
            f"scenario {self.scenario.name}: {res['steps']} steps in "
            f"{res['wall_seconds']:.1f} s, simulation {res['failure']}",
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
    """`sccm reproduce` study slit_crossing (Sec. 5.5, Fig. 22-23), with and without friction.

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
    fig = crossing_figure(sims, scenario, float(arm.tool_height), out_dir / "crossing.png")
    numbers = {k: crossing_numbers(s) for k, s in sims.items()}
    io.write_json(
        out_dir / "slit_crossing.json",
        {"scenario": dataclasses.asdict(scenario), "results": numbers},
    )
    fric, free = (numbers[k] for k in sims)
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
