"""The slit crossing as a differentiable model (paper Sec. 5.5): the planned approach and the
placed slit (`prepare_crossing`), the rollout from the static equilibrium (`crossing_rollout`)
and its metrics (`crossing_metrics`); `crossing_sample` is the per-sample model of Monte-Carlo
and tuning. The scenario is `sccm_jax.config.slit.SlitScenario`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import ConfigError, InputError, PhysicalFailure
from sccm_jax.model.arm import Arm
from sccm_jax.model.clearance import (
    Slit,
    body_clearances,
    make_slit,
    slit_coordinates,
    tool_centre,
    trajectory_clearances,
)
from sccm_jax.model.kinematics import end_pose, joint_angles
from sccm_jax.model.statics import equilibrium, implicit_root, static_residual
from sccm_jax.sim.linear_implicit import motor_rollout
from sccm_jax.sim.planning import Waypoint, aligned_posture, motor_at, plan_trajectory
from sccm_jax.sim.settings import Settings

if TYPE_CHECKING:  # the scenario's type only (config sits above sim)
    from sccm_jax.config.slit import SlitScenario

# ------------------------------------------------------------------------------------------
# The planned crossing
# ------------------------------------------------------------------------------------------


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

    `statics.equilibrium` (damped Newton, frictionless at rest) finds it on stop-gradient inputs
    (no derivative is traced through its iterations); `statics.implicit_root` carries the
    derivatives (the implicit function theorem's). Returns theta (2N,) [rad] and the force
    imbalance left, max |r| [N m].
    """
    fixed_arm, fixed_motor, start = jax.lax.stop_gradient((arm, motor, theta))
    eq = equilibrium(fixed_arm, fixed_motor, theta0=start)
    theta = implicit_root(lambda th: static_residual(arm, th, motor), eq.theta)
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
    arm: Arm,
    crossing: Crossing,
    settings: Settings,
    motor: jax.Array | None = None,
    active=None,
):
    """Simulate the crossing from rest at the static equilibrium of the first motor knots
    (`start_equilibrium`; zero gravity assumed there, as `statics.equilibrium` has none).

    Returns theta (K, 2N) on `crossing.time` [rad], the final `dynamics.Carry` (failure code and
    time) and the equilibrium residual [N m]. motor: (K, W) take-up (default the plan's);
    active: simulate only up to ``theta[active]``, holding the state after
    (`linear_implicit.advance`). Pure; jit with `settings` static.
    """
    motor = crossing.motor if motor is None else motor
    theta0, res = start_equilibrium(arm, crossing.theta_plan[0], motor[0])
    n = crossing.time.shape[0] - 1
    carry, (theta, _) = motor_rollout(
        arm, crossing.time, motor, theta0, None, n, settings, active=active
    )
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


def clearance_at(
    arm: Arm, crossing: Crossing, settings: Settings, k, body, active=None
) -> jax.Array:
    """Clearance [m] of body `body` (the nearer plate) at ``crossing.time[k]`` of the crossing,
    simulated only up to sample `active` >= k (`crossing_rollout`).

    With (k, body) the place of a sample's smallest clearance (`CrossingMetrics`), this is its
    ``min_clearance`` and has the same derivative (that of a minimum is the derivative at the
    minimizing place), at the cost of the rollout up to `active` only: what the Monte-Carlo
    sensitivities differentiate (`studies.montecarlo_run`).
    """
    theta, _, _ = crossing_rollout(arm, crossing, settings, active=active)
    return jnp.min(body_clearances(arm, crossing.slit, theta[k])[body])


def crossing_sample(
    arm: Arm, crossing: Crossing, settings: Settings, motor: jax.Array | None = None
) -> CrossingMetrics:
    """Rollout and metrics of one crossing: the per-sample model of Monte-Carlo and tuning."""
    theta, carry, res = crossing_rollout(arm, crossing, settings, motor)
    return crossing_metrics(arm, crossing, theta, carry, res)
