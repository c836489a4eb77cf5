"""Host-side rollout driver of the arm (paper Sec. 4.1, Eq. 28-32; Sec. 5.4, Fig. 10).

`simulate_plan` runs a `Plan` in jit-compiled chunks with progress and observes the result
(cable tensions, end position, energies) as a `Simulation`. The step kernels and the integrator
dispatch are in `sim.linear_implicit` (generalized_alpha: `sim.integrators`), the `Settings` in
`sim.settings` and the scenarios (`Scenario`, `plan_scenario`, `simulate`) in `sim.scenario`;
their public names are re-exported here.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.model.arm import Arm
from sccm_jax.model.cables import cable_energy, cable_state
from sccm_jax.model.chain import gravity_potential, kinetic_energy
from sccm_jax.model.kinematics import end_pose
from sccm_jax.sim.linear_implicit import (  # noqa: F401 (re-exported)
    Carry,
    ForceFn,
    _alpha_advance,
    advance,
    cable_force_fn,
    cable_force_model,
    force_jacobians,
    initial_carry,
    motor_rollout,
    start_carry,
    step,
)
from sccm_jax.sim.planning import Plan, motor_at
from sccm_jax.sim.scenario import Scenario, plan_scenario, simulate  # noqa: F401 (re-exported)
from sccm_jax.sim.settings import (  # noqa: F401 (re-exported)
    DEFAULT_FRICTION_LAW,
    DEFAULT_INTEGRATOR,
    FAILURES,
    FRICTION_LAWS,
    INTEGRATORS,
    Settings,
)


def _chunk_advance(arm, plan_time, motor, carry, n_samples, settings):
    """Samples (theta, theta_dot, force-model state: (n, 0) without one) of one chunk."""
    force_fn = cable_force_model(arm, plan_time, motor, settings)
    if settings.integrator == "generalized_alpha":
        return _alpha_advance(arm, force_fn, carry, n_samples, settings, 0.0)
    carry, (theta, theta_dot) = advance(arm, force_fn, carry, n_samples, settings)
    return carry, (theta, theta_dot, jnp.zeros((n_samples, 0)))


_start_jit = jax.jit(
    lambda arm, plan_time, motor, theta0, settings: start_carry(
        arm, cable_force_model(arm, plan_time, motor, settings), theta0, None, settings
    ),
    static_argnames="settings",
)


_chunk = jax.jit(_chunk_advance, static_argnames=("n_samples", "settings"))


def _chunk_runner(arm: Arm, settings: Settings):
    """The jit-compiled chunk: the arm is a traced argument (one compile for every arm of the
    same structure), except for the MJX chain backend, which needs it concrete (closed over)."""
    if settings.backend != "mjx":
        return _chunk
    return jax.jit(
        lambda _, *args, **kw: _chunk_advance(arm, *args, **kw),
        static_argnames=("n_samples", "settings"),
    )


class Simulation(NamedTuple):
    """Time series of a simulated plan (numpy arrays), sampled every `Settings.output_dt`."""

    time: np.ndarray  # (T,) [s], starting at 0
    theta: np.ndarray  # (T, 2N) [rad]
    theta_dot: np.ndarray  # (T, 2N) [rad/s]
    theta_plan: np.ndarray  # (T, 2N) [rad]
    motor: np.ndarray  # (T, W) take-up l_m [m]
    motor_tension: np.ndarray  # (T, W) driving tension at the motor end [N]
    anchor_tension: np.ndarray  # (T, W) driving tension at the anchor [N]
    linkage_tension: np.ndarray  # (T, P, 2, 2) pair, direction (t1, t2), side (+, -) [N]
    end_position: np.ndarray  # (T, 3) P_N [m]
    end_position_plan: np.ndarray  # (T, 3) [m]
    kinetic_energy: np.ndarray  # (T,) [J]
    elastic_energy: np.ndarray  # (T,) cable network [J]
    gravity_energy: np.ndarray  # (T,) [J]
    failure: str  # "none" or the reason of the divergence
    failure_time: float  # [s], inf when none
    wall_time: float  # [s] of the rollout (compile included)


def _interp_rows(t_new, t_old, rows):
    rows = np.asarray(rows)
    flat = rows.reshape(rows.shape[0], -1)
    out = np.stack([np.interp(t_new, t_old, col) for col in flat.T], axis=-1)
    return out.reshape((len(t_new),) + rows.shape[1:])


def _hole_states(friction):
    """The q of a stick-slip `FrictionState` (samples or one), else the empty array."""
    return getattr(friction, "q", friction)


def _observe(arm: Arm, theta, theta_dot, motor, q, tool: bool):
    """Per-sample cable tensions, end position and energies (vmap over samples); `q`
    (T, W, N, 2) the hole states of the stick-slip law, or (T, 0) for the regularized law."""
    from sccm_jax.model.stick_slip import kappa_of

    def one(th, td, m, s):
        sliding = None if s.ndim == 1 else kappa_of(arm, th, s)
        state, elastic = cable_state(arm, th, td, m, sliding), cable_energy(arm, th, m)
        return (
            state.motor_tension,
            state.anchor_tension,
            state.linkage_tension,
            end_pose(arm, th)[0],
            kinetic_energy(arm, th, td, tool=tool),
            elastic,
            gravity_potential(arm, th, tool=tool),
        )

    return jax.vmap(one)(theta, theta_dot, motor, q)


_observe_jit = jax.jit(_observe, static_argnames=("tool",))


def simulate_plan(
    arm: Arm,
    plan: Plan,
    settings: Settings = Settings(),
    end_time: float | None = None,
    chunks: int = 1,
    progress: Callable[[str], None] | None = None,
    raise_on_failure: bool = True,
) -> Simulation:
    """Simulate the arm following `plan` with the motors on `plan.motor` (Sec. 5.4, Fig. 10).

    Starts at rest on the plan's first posture; runs to `end_time` [s] (default: the plan's
    end; the motors hold after it) in `chunks` jit-compiled pieces (the same program each),
    reporting "t = ... s" lines to `progress` after each. Raises `PhysicalFailure` with the time
    of divergence unless `raise_on_failure` is False (then `Simulation.failure` says it).
    """
    plan_time = jnp.asarray(plan.time)
    t_end = float(plan_time[-1]) if end_time is None else float(end_time)
    if not (np.isfinite(t_end) and t_end > 0):
        raise InputError("end_time", f"must be a positive time [s], got {end_time}")
    if not (isinstance(chunks, int) and chunks >= 1):
        raise InputError("chunks", f"must be an integer >= 1, got {chunks}")
    n_total = int(np.ceil(t_end / settings.output_dt - 1e-9))
    per_window = max(1, settings.jacobian_every // settings.output_every)
    per_chunk = per_window * int(np.ceil(n_total / (chunks * per_window)))
    motor = jnp.asarray(plan.motor)
    if settings.backend == "mjx":
        force_fn = cable_force_model(arm, plan_time, motor, settings)
        carry = start_carry(arm, force_fn, plan.joint_angles[0], None, settings)
    else:
        carry = _start_jit(arm, plan_time, motor, jnp.asarray(plan.joint_angles[0]), settings)
    slip0 = _hole_states(getattr(carry, "friction", jnp.zeros((0,))))
    thetas, rates, slips = [], [], []
    run = _chunk_runner(arm, settings)
    wall0 = _time.perf_counter()
    for c in range(chunks):
        carry, (th, td, sl) = run(
            arm, plan_time, motor, carry, n_samples=per_chunk, settings=settings
        )
        thetas.append(np.asarray(th))
        rates.append(np.asarray(td))
        slips.append(np.asarray(_hole_states(sl)))
        if progress is not None:
            t_now = min((c + 1) * per_chunk, n_total) * settings.output_dt
            wall = _time.perf_counter() - wall0
            progress(
                f"t = {t_now:7.3f} / {n_total * settings.output_dt:.3f} s simulated, "
                f"{wall:6.1f} s wall"
            )
        if int(carry.failure) != 0:
            break
    wall = _time.perf_counter() - wall0
    theta0 = np.asarray(plan.joint_angles[0])[None]
    theta = np.concatenate([theta0] + thetas)[: n_total + 1]
    theta_dot = np.concatenate([np.zeros_like(theta0)] + rates)[: n_total + 1]
    slip = np.concatenate([np.asarray(slip0)[None]] + slips)[: n_total + 1]
    t = np.arange(theta.shape[0]) * settings.output_dt
    failure, failure_time = FAILURES[int(carry.failure)], float(carry.failure_time)
    if failure != "none":
        keep = t < failure_time
        t, theta, theta_dot, slip = t[keep], theta[keep], theta_dot[keep], slip[keep]
        if raise_on_failure:
            raise PhysicalFailure(
                f"simulation diverged at t = {failure_time:.4f} s ({failure}; integrator "
                f"{settings.integrator}, h = {settings.time_step:g} s): try a smaller time_step "
                "or an implicit integrator"
            )
    motor_t = np.asarray(jax.vmap(lambda s: motor_at(plan_time, motor, s))(jnp.asarray(t)))
    obs = _observe_jit(
        arm,
        jnp.asarray(theta),
        jnp.asarray(theta_dot),
        jnp.asarray(motor_t),
        jnp.asarray(slip),
        settings.tool,
    )
    obs = [np.asarray(o) for o in obs]
    plan_t = np.asarray(plan_time)
    return Simulation(
        time=t,
        theta=theta,
        theta_dot=theta_dot,
        theta_plan=_interp_rows(t, plan_t, plan.joint_angles),
        motor=motor_t,
        motor_tension=obs[0],
        anchor_tension=obs[1],
        linkage_tension=obs[2],
        end_position=obs[3],
        end_position_plan=_interp_rows(t, plan_t, plan.end_position),
        kinetic_energy=obs[4],
        elastic_energy=obs[5],
        gravity_energy=obs[6],
        failure=failure,
        failure_time=failure_time,
        wall_time=wall,
    )
