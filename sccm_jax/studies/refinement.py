"""Gradient refinement of a motor profile through the differentiable slit-crossing rollout.

The feedforward (`compensation`) is quasi-static: it does not see the inertia, the linkage
damping, nor the transients when a hole's sliding direction flips. A smooth correction on top of
it is optimized through the rollout (`studies.slit.crossing_rollout`, reverse mode with the
rollout's per-window checkpointing)::

    l_m(t) = l_ff(t) + sum_i B_i(t) c_i,        c_i in R^W  [m],

B_i the clamped cubic B-splines on `n_knots` uniform knots over the horizon, without the one
that is non-zero at t = 0 (the start equilibrium stays that of the feedforward). Objective
(`crossing_objective`), with d_k = tool centre - planned tool centre in slit coordinates at
output sample k [m] and g_k the smallest clearance of any body to either plate at k [m]::

    J(c) = mean_k |d_k|^2 / (1 mm)^2  -  (w / K) sum_k log(g_k / g_ref)

the second term `optim.log_barrier` (infinite once any body touches; g_ref = the slit's
tolerance (gap - tool height) / 2, w = `barrier_weight`). Minimized by the project's Adam
(`optim.adam`, box |c| <= `bound`). The barrier needs a contact-free start: when the
feedforward touches, a recovery phase minimizes the tracking term alone and the barrier phase
starts from its best contact-free iterate (`refine_crossing`). When no refinement step is
accepted (or none is contact-free) the correction is zero: the feedforward stands.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import ConfigError, InputError
from sccm_jax.model.arm import Arm
from sccm_jax.model.clearance import trajectory_clearances
from sccm_jax.sim.optim import adam, log_barrier
from sccm_jax.sim.rollout import Settings
from sccm_jax.studies.slit import Crossing, crossing_rollout, tool_track

MM2 = 1e-6  # (1 mm)^2 [m^2]: unit of the tracking term


def spline_basis(time, n_knots: int) -> np.ndarray:
    """(K, n_knots - 1) clamped cubic B-splines on `n_knots` uniform knots over [time[0],
    time[-1]] (Cox-de Boor), without the first (the only one non-zero at time[0])."""
    time = np.asarray(time, dtype=float)
    if not (isinstance(n_knots, int) and n_knots >= 2):
        raise InputError("n_knots", f"must be an integer >= 2, got {n_knots}")
    degree = 3
    inner = np.linspace(time[0], time[-1], n_knots - degree + 1) if n_knots > degree else None
    if inner is None:
        raise InputError("n_knots", f"a cubic spline needs n_knots >= 4, got {n_knots}")
    knots = np.concatenate([[time[0]] * degree, inner, [time[-1]] * degree])
    x = np.clip(time, time[0], np.nextafter(time[-1], -np.inf))
    basis = ((knots[:-1][None] <= x[:, None]) & (x[:, None] < knots[1:][None])).astype(float)
    for p in range(1, degree + 1):
        new = np.zeros((x.size, knots.size - p - 1))
        for i in range(knots.size - p - 1):
            left = knots[i + p] - knots[i]
            right = knots[i + p + 1] - knots[i + 1]
            if left > 0:
                new[:, i] += (x - knots[i]) / left * basis[:, i]
            if right > 0:
                new[:, i] += (knots[i + p + 1] - x) / right * basis[:, i + 1]
        basis = new
    return basis[:, 1:]


def corrected_motor(base: jax.Array, basis: jax.Array, coeffs: jax.Array) -> jax.Array:
    """(K, W) take-up ``base + basis @ coeffs`` [m]; coeffs flat ((n_knots - 1) W,) [m]."""
    return base + basis @ jnp.reshape(coeffs, (basis.shape[1], base.shape[1]))


class CrossingTerms(NamedTuple):
    """The parts of `crossing_objective` (a pytree)."""

    tracking: jax.Array  # () mean |d|^2 [mm^2]
    min_clearance: jax.Array  # (K,) smallest clearance per sample [m]
    deviation: jax.Array  # (K, 2) tool - plan in slit coordinates [m]
    failure: jax.Array  # () dynamics failure code


def crossing_terms(
    arm: Arm, crossing: Crossing, settings: Settings, motor: jax.Array
) -> CrossingTerms:
    """Rollout of the crossing under `motor` (K, W) and the terms of the objective."""
    theta, carry, _ = crossing_rollout(arm, crossing, settings, motor)
    deviation = tool_track(arm, crossing.slit, theta) - crossing.tool_plan
    clear = jnp.min(trajectory_clearances(arm, crossing.slit, theta), axis=(1, 2))
    tracking = jnp.mean(jnp.sum(deviation**2, axis=1)) / MM2
    return CrossingTerms(tracking, clear, deviation, carry.failure)


def crossing_objective(
    arm: Arm,
    crossing: Crossing,
    settings: Settings,
    base: jax.Array,
    basis: jax.Array,
    coeffs: jax.Array,
    barrier_weight=0.0,
    clearance_scale=1.0,
) -> jax.Array:
    """J(c) of the module docstring; barrier_weight 0: the tracking term alone."""
    terms = crossing_terms(arm, crossing, settings, corrected_motor(base, basis, coeffs))
    k = terms.min_clearance.shape[0]
    barrier = log_barrier(terms.min_clearance / clearance_scale, barrier_weight / k)
    barrier = jnp.where(barrier_weight > 0, barrier, 0.0)
    return jnp.where(terms.failure == 0, terms.tracking + barrier, jnp.inf)


class Refinement(NamedTuple):
    """Outcome of `refine_crossing`: the refined take-up and the optimizer's record."""

    motor: np.ndarray  # (K, W) [m]
    coeffs: np.ndarray  # ((n_knots - 1) W,) [m]
    objective: float  # J at the result (barrier included where that phase ran)
    tracking_history: np.ndarray  # (evaluations,) objective values, both phases
    phase: np.ndarray  # (evaluations,) 1: tracking only, 2: with the barrier
    contact_free_start: bool  # the barrier phase ran


def refine_crossing(
    arm: Arm,
    crossing: Crossing,
    settings: Settings,
    base: jax.Array,
    *,
    n_knots: int = 16,
    steps: int = 10,
    recovery_steps: int = 10,
    learning_rate: float = 3e-3,
    bound: float = 5e-4,
    barrier_weight: float = 1.0,
    clearance_scale: float | None = None,
) -> Refinement:
    """Adam on the spline correction (module docstring): `steps` with the clearance barrier
    from a contact-free start. When the base touches, first `recovery_steps` on the tracking
    term alone, and the barrier phase starts from their best contact-free iterate (skipped, and
    `contact_free_start` False, when none was found). bound: box on every coefficient [m];
    learning_rate: fraction of the box per step (decaying 10x over each phase, `optim.adam`)."""
    basis = jnp.asarray(spline_basis(crossing.time, n_knots))
    base = jnp.asarray(base)
    n = basis.shape[1] * base.shape[1]
    if clearance_scale is None:
        clearance_scale = 0.5 * float(crossing.slit.gap - arm.tool_height)
    box = dict(lower=-bound * jnp.ones(n), upper=bound * jnp.ones(n))

    def objective(weight):
        return lambda c: crossing_objective(
            arm, crossing, settings, base, basis, c, weight, clearance_scale
        )

    clear_min = jax.jit(
        lambda c: jnp.min(
            crossing_terms(arm, crossing, settings, corrected_motor(base, basis, c)).min_clearance
        )
    )
    values, phase = [], []
    start = jnp.zeros(n)
    if not float(clear_min(start)) > 0 and recovery_steps > 0:
        first = adam(
            objective(0.0),
            start,
            steps=recovery_steps,
            learning_rate=learning_rate,
            final_learning_rate=0.1 * learning_rate,
            **box,
        )
        values.append(np.asarray(first.history_value))
        phase.append(np.ones(values[0].size, int))
        order = np.argsort(np.where(np.asarray(first.history_accepted), values[0], np.inf))
        start = None
        for i in order[: min(5, order.size)]:
            if np.isfinite(values[0][i]) and float(clear_min(first.history_x[i])) > 0:
                start = first.history_x[i]
                break
    elif not float(clear_min(start)) > 0:
        start = None
    result = None
    if start is not None and steps > 0:
        result = adam(
            objective(barrier_weight),
            start,
            steps=steps,
            learning_rate=learning_rate,
            final_learning_rate=0.1 * learning_rate,
            **box,
        )
        values.append(np.asarray(result.history_value))
        phase.append(np.full(values[-1].size, 2))
    if result is None or not np.isfinite(float(result.value)):
        coeffs, value = np.zeros(n), float("nan")
    else:
        coeffs, value = np.asarray(result.x), float(result.value)
    return Refinement(
        motor=np.asarray(corrected_motor(base, basis, jnp.asarray(coeffs))),
        coeffs=coeffs,
        objective=value,
        tracking_history=np.concatenate(values) if values else np.zeros(0),
        phase=np.concatenate(phase) if phase else np.zeros(0, int),
        contact_free_start=start is not None,
    )


def compensate_crossing(arm: Arm, crossing: Crossing, settings: Settings, options) -> dict:
    """The compensated plan of a crossing: feedforward, then (refine_steps > 0) the refinement.

    options: `compensation.CompensationOptions`. Returns the take-ups ``feedforward`` and
    ``compensated`` (K, W) [m], the `Feedforward` and the `Refinement` (None when not run) and
    the wall time [s].
    """
    import time as _time

    from sccm_jax.sim.compensation import crossing_feedforward

    t0 = _time.perf_counter()
    ff = crossing_feedforward(arm, crossing.time, crossing.theta_plan, options, settings.tool)
    ref = None
    if options.refine_steps > 0:
        ref = refine_crossing(
            arm,
            crossing,
            settings,
            ff.motor,
            n_knots=options.n_knots,
            steps=options.refine_steps,
            recovery_steps=options.recovery_steps,
            learning_rate=options.learning_rate,
            bound=options.bound,
            barrier_weight=options.barrier_weight,
        )
    motor = np.asarray(ff.motor) if ref is None else ref.motor
    return {
        "feedforward": np.asarray(ff.motor),
        "compensated": motor,
        "feedforward_result": ff,
        "refinement": ref,
        "wall_seconds": _time.perf_counter() - t0,
    }


def plan_motors(arm: Arm, crossing: Crossing, scenario, plan: str) -> tuple[dict, dict]:
    """The take-ups (K, W) [m] of a friction-aware `plan` and of its simpler stages, made once
    for `arm` with the scenario's ``[compensation]`` options, and `compensation_numbers`.

    plan "feedforward": the feedforward alone (refine_steps ignored); "refined": feedforward +
    refinement (the scenario's refine_steps, which must be >= 1); "compensated": the options as
    they stand. The dict always holds "open_loop" (Eq. 32) and "feedforward" as well.
    """
    import dataclasses

    options = scenario.compensation
    if plan == "feedforward":
        options = dataclasses.replace(options, refine_steps=0)
    elif plan == "refined" and options.refine_steps < 1:
        raise ConfigError(
            scenario.source, "compensation.refine_steps", "must be >= 1 for the 'refined' plan"
        )
    elif plan not in ("refined", "compensated"):
        raise InputError("plan", f"must be feedforward, refined or compensated, got {plan!r}")
    comp = compensate_crossing(arm, crossing, scenario.settings, options)
    motors = {"open_loop": np.asarray(crossing.motor), "feedforward": comp["feedforward"]}
    motors[plan] = comp["compensated"]
    return motors, compensation_numbers(comp)


def compensation_numbers(result: dict) -> dict:
    """JSON-ready record of `compensate_crossing` (the method's own residuals and history)."""
    ff, ref = result["feedforward_result"], result["refinement"]
    out = {
        "feedforward_static_pose_error_max_m": float(np.max(ff.pose_error)),
        "feedforward_static_axis_error_max": float(np.max(ff.axis_error)),
        "feedforward_force_residual_max_n_m": float(np.max(ff.force_residual)),
        "wall_seconds": result["wall_seconds"],
    }
    if ref is not None:
        out["refinement"] = {
            "objective": ref.objective,
            "objective_history": [float(v) for v in ref.tracking_history],
            "phase": [int(p) for p in ref.phase],
            "barrier_phase_ran": ref.contact_free_start,
        }
    return out
