"""Friction-aware motor feedforward: take-ups that realize a planned joint path with capstan
friction and cable elasticity in the loop (inverse statics along the path).

The open-loop plan (`planning`, Eq. 32) reels every cable in by ``l(theta_plan) - l(0)``: the
frictionless arm follows it at the pretension. With friction the tension drops hole by hole
towards the anchor (Eq. 30, ``T_anchor_side = T_motor_side exp(-kappa mu eta)``), the joint torques
no longer balance at the planned posture, and the arm lags (issue 15: 22.7 mm off the path in the
quick slit crossing). The feedforward inverts the statics sample by sample:

1. **Sliding direction from the plan** (`plan_sliding`): the plan's joint rates (central
   differences on its grid) give every cable's sliding velocity through every hole
   (`friction.hole_sliding_velocity`), and the arm's friction law maps it to kappa
   (`friction.sliding_direction`, the same map the rollout applies to the simulated rates): the
   direction in which the cable will slide if the arm follows the plan. Where the plan rests,
   kappa is what the law gives at rest.
2. **Holding take-up** (`statics.holding_tensions` with that kappa): per segment, the tensions of
   its own cables balance the segment-level moments at the planned posture, with the common-mode
   (mean motor-end) tension `common_tension`; Eq. 31-32 turn them into take-ups.
3. **Pose correction** (Gauss-Newton on the W take-ups): the linkage cables absorb the joint-level
   imbalance that the segment balance leaves, so the true equilibrium ``theta*(l_m)`` of
   ``r(theta, l_m) = tau_cable(theta, l_m; kappa) = 0`` (`statics.equilibrium`, kappa imposed)
   still misses the planned tool pose (12.4 mm on the quick slit crossing). The residual

       R(l_m) = [c(theta*) - c_plan;  z_N(theta*) - z_N,plan;  Fbar_s(theta*, l_m) - common_s]

   (tool centre c [m], end axis z_N [-]: the pose that the slit clearances see; Fbar_s the mean
   motor-end tension of segment s's own cables [N]) is driven to zero by minimum-norm steps
   ``dl_m = -pinv(dR/dl_m) R`` from the holding take-up. dtheta*/dl_m comes from the implicit
   function theorem (``-(dr/dtheta)^-1 dr/dl_m``, forward-mode autodiff through one Newton step
   at the converged equilibrium with dr/dtheta held, `statics.implicit_root`). 5 pose + S
   tension conditions against W = 3 S take-ups: the pose is met exactly (the steps are
   minimum-norm, so no weight is involved) where the arm can reach it.

The friction law enters only through `cables.cable_forces` / `statics.static_residual` with the
kappa of step 1 imposed: the method is the same for any law that maps sliding to kappa in [-1, 1]
per hole. It is a feedforward: no sensor, no feedback; what the model does not know (parameter
errors, the dynamics of the transitions between sliding directions) it does not correct.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.cables import cable_state
from sccm_jax.model.chain import bias_forces, mass_matrix
from sccm_jax.model.clearance import tool_centre
from sccm_jax.model.friction import hole_sliding_velocity, sliding_direction
from sccm_jax.model.kinematics import crossing_gradients, end_pose
from sccm_jax.model.statics import (
    Equilibrium,
    equilibrium,
    holding_tensions,
    implicit_root,
    static_residual,
)


class Feedforward(NamedTuple):
    """Result of `feedforward_motor` on K plan samples (a pytree).

    motor (K, W) take-up l_m [m]; sliding (K, W, N, 2) the kappa it assumes; theta (K, 2N) the
    static equilibrium under that take-up and kappa [rad]; pose_error (K,) |tool centre - plan|
    at that equilibrium [m]; axis_error (K,) |z_N - z_N,plan| [-]; force_residual (K,) max |r|
    left by the equilibrium solve [N m]; converged (K,) equilibrium converged and every holding
    tension within its bounds.
    """

    motor: jax.Array
    sliding: jax.Array
    theta: jax.Array
    pose_error: jax.Array
    axis_error: jax.Array
    force_residual: jax.Array
    converged: jax.Array


def plan_sliding(arm: Arm, time: jax.Array, theta_plan: jax.Array) -> jax.Array:
    """(K, W, N, 2) kappa of every cable at every hole along a plan (module docstring, step 1).

    time (K,) uniform [s]; theta_plan (K, 2N) [rad]. Rates by central differences (one-sided at
    the ends); kappa by the arm's friction law from the sliding velocities those rates imply.
    """
    time = jnp.asarray(time, dtype=jnp.float64)
    theta_plan = jnp.asarray(theta_plan, dtype=jnp.float64)
    if time.ndim != 1 or time.shape[0] < 2 or theta_plan.shape != (time.shape[0], 2 * arm.n_joints):
        raise InputError(
            "theta_plan", f"must be (K, {2 * arm.n_joints}) on a time grid (K,) with K >= 2"
        )
    rates = plan_rates(time, theta_plan)[0]

    def one(theta, theta_dot):
        velocity = hole_sliding_velocity(arm, crossing_gradients(arm, theta), theta_dot)
        return sliding_direction(arm, velocity)

    return jax.vmap(one)(theta_plan, rates)


def plan_rates(time: jax.Array, theta_plan: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Joint rates and accelerations (K, 2N) of a plan on a uniform grid `time` (K,) [rad/s,
    rad/s^2]: central differences, one-sided at the ends."""
    rates = jnp.gradient(theta_plan, time, axis=0)
    return rates, jnp.gradient(rates, time, axis=0)


def inertial_load(arm: Arm, time: jax.Array, theta_plan: jax.Array, tool: bool = True) -> jax.Array:
    """(K, 2N) d'Alembert force ``-(M(theta) theta_dd + bias(theta, theta_dot))`` of the planned
    motion [N m] (Eq. 28 read backwards; `chain.mass_matrix`, `chain.bias_forces`, the tool
    included when `tool`): the load the cables must carry on top of the statics."""
    rates, accel = plan_rates(time, theta_plan)

    def one(theta, theta_dot, theta_dd):
        mass = mass_matrix(arm, theta, tool=tool)
        return -(mass @ theta_dd + bias_forces(arm, theta, theta_dot, tool=tool))

    return jax.vmap(one)(theta_plan, rates, accel)


def tool_pose(arm: Arm, theta: jax.Array) -> jax.Array:
    """(6,) tool centre [m] and end axis z_N [-] at joint angles theta (2N,)."""
    position, rotation = end_pose(arm, theta)
    return jnp.concatenate([tool_centre(arm, position, rotation), rotation[:, 2]])


def _segment_means(arm: Arm) -> np.ndarray:
    """(S, W) averaging matrix over each segment's own cables."""
    owner = np.asarray(arm.cable_segment)
    rows = np.stack([(owner == s) / max(np.sum(owner == s), 1) for s in range(arm.n_segments)])
    return rows.astype(float)


def _correct_sample(arm, theta_plan, kappa, load, motor, common, iterations, eq_iter):
    """Gauss-Newton pose correction of one sample's take-up (module docstring, step 3)."""
    target = tool_pose(arm, theta_plan)
    means = jnp.asarray(_segment_means(arm))

    def solve(motor, theta_start):
        return equilibrium(
            arm, motor, theta0=theta_start, sliding=kappa, max_iter=eq_iter, joint_load=load
        )

    def residual(motor, theta_eq):
        # theta*(motor) about the converged theta_eq (implicit function theorem)
        r = lambda th: static_residual(arm, th, motor, sliding=kappa, joint_load=load)  # noqa: E731
        theta = implicit_root(r, theta_eq)
        tension = cable_state(arm, theta, None, motor, sliding=kappa).motor_tension
        return jnp.concatenate([tool_pose(arm, theta) - target, means @ tension - common])

    def body(carry, i):
        motor, _ = carry
        eq = solve(motor, theta_plan)
        jac = jax.jacfwd(residual)(motor, eq.theta)
        step = -linalg.pinv(jac) @ residual(motor, eq.theta)
        # the last pass only solves (one traced equilibrium: a smaller compiled program)
        return (motor + jnp.where(i < iterations, step, 0.0), eq), None

    n2 = theta_plan.shape[0]
    zero = jnp.zeros((), theta_plan.dtype)
    eq0 = Equilibrium(theta_plan, jnp.zeros(n2), zero, jnp.asarray(0), jnp.asarray(False), kappa)
    (motor, eq), _ = jax.lax.scan(body, (motor, eq0), jnp.arange(iterations + 1))
    pose = tool_pose(arm, eq.theta) - target
    return motor, eq, jnp.linalg.norm(pose[:3]), jnp.linalg.norm(pose[3:])


def feedforward_motor(
    arm: Arm,
    theta_plan: jax.Array,
    sliding: jax.Array,
    common_tension=None,
    joint_load=None,
    *,
    iterations: int = 3,
    equilibrium_iterations: int = 60,
) -> Feedforward:
    """Friction-aware take-up along a plan (module docstring, steps 2-3), a `Feedforward`.

    theta_plan (K, 2N) [rad]; sliding (K, W, N, 2) kappa per sample (`plan_sliding`);
    common_tension: mean motor-end tension of each segment's own cables, scalar or (S,) [N]
    (default: the mean pretension); joint_load: (K, 2N) generalized load on top of the cables
    [N m] (`inertial_load`: the balance is then the dynamic one of Eq. 28 along the plan;
    default none: statics); iterations: Gauss-Newton steps of the pose correction.
    Pure; vmap over the K samples; jit with the iteration counts static.
    """
    theta_plan = jnp.asarray(theta_plan, dtype=jnp.float64)
    n2 = 2 * arm.n_joints
    if theta_plan.ndim != 2 or theta_plan.shape[1] != n2:
        raise InputError("theta_plan", f"must be (K, {n2}) joint angles, got {theta_plan.shape}")
    full = (theta_plan.shape[0], arm.n_cables, arm.n_joints, 2)
    if jnp.shape(sliding) != full:
        raise InputError("sliding", f"must be {full} (plan_sliding), got {jnp.shape(sliding)}")
    if common_tension is None:
        common_tension = jnp.mean(arm.cable_pretension)
    common = jnp.broadcast_to(jnp.asarray(common_tension, jnp.float64), (arm.n_segments,))
    load = jnp.zeros_like(theta_plan) if joint_load is None else jnp.asarray(joint_load)
    if load.shape != theta_plan.shape:
        raise InputError("joint_load", f"must be {theta_plan.shape}, got {load.shape}")

    def one(theta, kappa, tau):
        held = holding_tensions(arm, theta, common, sliding=kappa)
        motor, eq, pos, axis = _correct_sample(
            arm, theta, kappa, tau, held.motor, common, iterations, equilibrium_iterations
        )
        ok = eq.converged & jnp.all(held.bounds_met)
        return motor, eq.theta, pos, axis, eq.residual_norm, ok

    motor, theta, pos, axis, res, ok = jax.vmap(one)(theta_plan, sliding, load)
    return Feedforward(motor, jnp.asarray(sliding), theta, pos, axis, res, ok)


@dataclasses.dataclass(frozen=True)
class CompensationOptions:
    """How a crossing's compensated plan is made (scenario table ``[compensation]``).

    common_tension: mean motor-end tension of each segment's own cables [N] (None: the mean
    pretension); inertia: balance the planned motion's d'Alembert force too (`inertial_load`);
    gauss_newton_iterations: pose-correction steps of the feedforward; n_knots, refine_steps
    (Adam steps with the clearance barrier), recovery_steps (tracking-only steps, run only when
    the feedforward touches), learning_rate, bound, barrier_weight: the gradient refinement
    (`refinement.refine_crossing`; refine_steps = 0: the feedforward alone).
    """

    common_tension: float | None = None
    inertia: bool = True
    gauss_newton_iterations: int = 3
    n_knots: int = 16
    refine_steps: int = 10
    recovery_steps: int = 10
    learning_rate: float = 3e-3
    bound: float = 5e-4
    barrier_weight: float = 1.0


_feedforward_jit = jax.jit(
    feedforward_motor, static_argnames=("iterations", "equilibrium_iterations")
)
_plan_sliding_jit = jax.jit(plan_sliding)
_inertial_load_jit = jax.jit(inertial_load, static_argnames="tool")


def crossing_feedforward(
    arm: Arm, time, theta_plan, options: CompensationOptions, tool: bool = True
) -> Feedforward:
    """`feedforward_motor` along a plan sampled on `time`, kappa from `plan_sliding`, the
    d'Alembert load when ``options.inertia`` (tool included when `tool`); raises PhysicalFailure
    naming the first sample time where the inverse statics fails."""
    kappa = _plan_sliding_jit(arm, time, theta_plan)
    load = _inertial_load_jit(arm, time, theta_plan, tool) if options.inertia else None
    ff = _feedforward_jit(
        arm,
        theta_plan,
        kappa,
        options.common_tension,
        load,
        iterations=options.gauss_newton_iterations,
    )
    bad = ~np.asarray(ff.converged)
    if bad.any():
        k = int(np.argmax(bad))
        raise PhysicalFailure(
            f"feedforward: no equilibrium holds the planned pose at t = {float(time[k]):.3f} s "
            f"(force residual {float(ff.force_residual[k]):.3g} N m, or a holding tension "
            "outside its bounds)"
        )
    return ff
