"""Trajectory planning (paper Sec. 5.4, Fig. 10, 12): task path -> segment angles -> motor take-up.

A plan is a list of waypoints joined by legs timed by the minimum-jerk profile
``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` (u = normalized time of the leg; zero velocity and
acceleration at both ends). A leg is either

* ``"joint"``: the segment angles (S, 2) move from one waypoint configuration to the next,
  ``q(t) = q_a + s (q_b - q_a)``, or
* ``"cartesian"``: the end point P_N moves on the straight line between the waypoints,
  ``p(t) = p_a + s (p_b - p_a)``, and damped least-squares inverse kinematics over the 2S
  constant-curvature segment angles follows it (below).

Inverse kinematics (per sample, warm-started from the previous one) iterates the damped
least-squares step over the segment angles q (2S,)::

    (J^T J + lambda^2 I) dq = J^T (p_target - p(q)) + lambda^2 (q_ref - q),

J = (dP_N/dtheta) (dtheta/dq) (3 x 2S, position rows of Eq. 10 times the synchronous-rotation
map of `kinematics.joint_angles`). The damping lambda [m/rad] keeps the step finite near the
straight-arm singularity and pulls q towards a reference posture q_ref: the minimum-jerk
interpolation of the leg's end configurations when both are given (so the plan lands on them
exactly), else the previous sample's solution (plain damped least squares). A target the arm
cannot follow leaves a residual ``|p(q) - p_target|`` above the tolerance, reported as a
`PhysicalFailure` with the leg and the time; nothing is clipped.

Joint angles then give the cable lengths (Eq. 1-6) and the motor take-up of Eq. 32,
``l_m(t) = l(theta_plan(t)) - l(0)`` [m] (negative: reeled in), which keeps the configured
pretension along the plan when the arm follows it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import cable_lengths, end_jacobian, end_pose, joint_angles

LEG_SPACES = ("joint", "cartesian")


class Waypoint(NamedTuple):
    """A point of the plan, reached at `time` [s] by the leg from the previous waypoint.

    Give `segment_angles` (S, 2) [rad] (a configuration; its end point is the Cartesian target)
    or `end_position` (3,) [m] (a point only; then the leg must be ``"cartesian"``). `leg` is
    the space of the leg arriving here; ignored for the first waypoint (the initial posture).
    """

    time: float
    segment_angles: np.ndarray | None = None
    end_position: np.ndarray | None = None
    leg: str = "cartesian"


class Plan(NamedTuple):
    """A planned trajectory sampled at `time` (K,) [s]."""

    time: jax.Array  # (K,) [s]
    segment_angles: jax.Array  # (K, S, 2) [rad]
    joint_angles: jax.Array  # (K, 2N) [rad], synchronous rotation
    end_target: jax.Array  # (K, 3) path the plan follows [m]
    end_position: jax.Array  # (K, 3) P_N of the planned posture [m]
    ik_residual: jax.Array  # (K,) |end_position - end_target| [m]
    cable_lengths: jax.Array  # (K, W) Eq. 1-6 [m]
    motor: jax.Array  # (K, W) l_m = l(theta_plan) - l(0) of Eq. 32 [m]


def minimum_jerk(u: jax.Array) -> jax.Array:
    """Minimum-jerk phase ``s = 10 u^3 - 15 u^4 + 6 u^5`` of a normalized time u in [0, 1]."""
    u = jnp.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def segment_map(arm: Arm) -> jax.Array:
    """(2N, 2S) constant d theta / d q of the synchronous rotation (`joint_angles`); q is (2S,)."""
    q0 = jnp.zeros(2 * arm.n_segments)
    return jax.jacfwd(lambda q: joint_angles(arm, q.reshape(-1, 2)))(q0)


def _ik_sample(arm: Arm, seg_map, q, target, q_ref, damping, iterations, axis=None):
    """Damped least-squares iterations (module docstring) from q (2S,) towards `target` (3,).

    With `axis` (3,) the end axis z_N is driven to it as well: rows ``(axis - z_N) * 1 m`` (the
    axis error weighs like a position error) with ``dz_N/dtheta_i = a_i x z_N`` (a_i: joint
    axis, world; Eq. 10's angular rows). With ``q_ref=None`` the step has no pull towards a
    reference (Levenberg-Marquardt: the damping keeps it near the current q). Returns q and
    the residual norm [m].
    """
    lam2 = damping**2
    eye = jnp.eye(q.shape[0], dtype=q.dtype)

    def error_and_jacobian(q):
        theta = seg_map @ q
        p_end, rot = end_pose(arm, theta)
        jac = end_jacobian(arm, theta)
        if axis is None:
            return target - p_end, jac[:3] @ seg_map
        z = rot[:, 2]
        err = jnp.concatenate([target - p_end, axis - z])
        return err, jnp.concatenate([jac[:3], jnp.cross(jac[3:].T, z).T]) @ seg_map

    def iterate(_, q):
        err, jac = error_and_jacobian(q)
        rhs = jac.T @ err
        if q_ref is not None:
            rhs = rhs + lam2 * (q_ref - q)
        return q + linalg.solve(jac.T @ jac + lam2 * eye, rhs)

    q = jax.lax.fori_loop(0, iterations, iterate, q)
    return q, jnp.linalg.norm(error_and_jacobian(q)[0])


def aligned_posture(
    arm: Arm, seg_start, target, direction, damping: float = 1e-2, iterations: int = 30
) -> tuple[np.ndarray, float]:
    """Segment angles (S, 2) [rad] with P_N at `target` and the end axis z_N along `direction`.

    Levenberg-Marquardt iterations over the 2S segment angles q from `seg_start` on the
    residual ``r = [P_N(q) - target; (z_N(q) - direction) * 1 m]`` (the axis error weighs like a
    position error): ``(J^T J + lambda^2 I) dq = -J^T r`` (`_ik_sample` with an axis and no
    reference). With more angles than constraints the damped steps stay near the start
    posture. Returns q and the residual norm [m] (the caller checks it).
    """
    q0 = jnp.asarray(seg_start, dtype=jnp.float64).reshape(-1)
    q, miss = _aligned_jit(
        arm, q0, jnp.asarray(target), jnp.asarray(direction), damping, iterations
    )
    return np.asarray(q).reshape(-1, 2), float(miss)


@jax.jit(static_argnames="iterations")
def _aligned_jit(arm: Arm, q0, target, direction, damping, iterations: int):
    return _ik_sample(arm, segment_map(arm), q0, target, None, damping, iterations, direction)


def solve_ik(
    arm: Arm,
    targets: jax.Array,
    q_start: jax.Array,
    q_ref: jax.Array,
    ref_is_previous: jax.Array,
    solve: jax.Array,
    damping: float = 1e-3,
    iterations: int = 8,
) -> tuple[jax.Array, jax.Array]:
    """Segment angles along a path by warm-started damped least squares (module docstring).

    targets (K, 3) [m]; q_start (2S,) the posture before the first sample; q_ref (K, 2S) the
    reference postures; ref_is_previous (K,) bool: use the previous solution as the reference
    instead; solve (K,) bool: where False the sample takes q_ref as is (joint-space legs).
    Returns q (K, 2S) [rad] and the residual |p(q) - target| (K,) [m] (0 where not solved).
    """
    seg_map = segment_map(arm)

    def body(q_prev, xs):
        target, ref, use_prev, do_solve = xs
        ref = jnp.where(use_prev, q_prev, ref)

        def ik(_):
            return _ik_sample(arm, seg_map, q_prev, target, ref, damping, iterations)

        def take(_):
            return ref, jnp.zeros((), q_prev.dtype)

        q, res = jax.lax.cond(do_solve, ik, take, None)
        return q, (q, res)

    _, (q, residual) = jax.lax.scan(body, q_start, (targets, q_ref, ref_is_previous, solve))
    return q, residual


_solve_ik_jit = jax.jit(solve_ik, static_argnames=("iterations",))


def _check_waypoints(arm: Arm, waypoints) -> list[Waypoint]:
    if len(waypoints) < 2:
        raise InputError("waypoints", "need at least two (the start and one target)")
    out = []
    shape = (arm.n_segments, 2)
    reach = float(jnp.sum(arm.link_length))
    for i, wp in enumerate(waypoints):
        name = f"waypoints[{i}]"
        t = float(wp.time)
        if not np.isfinite(t):
            raise InputError(f"{name}.time", "must be finite")
        if i == 0 and t != 0.0:
            raise InputError(f"{name}.time", f"the first waypoint is the start, t = 0 (got {t})")
        if i > 0 and t <= out[-1].time:
            raise InputError(f"{name}.time", f"{t} s is not after the previous ({out[-1].time} s)")
        seg = None if wp.segment_angles is None else np.asarray(wp.segment_angles, float)
        pos = None if wp.end_position is None else np.asarray(wp.end_position, float)
        if (seg is None) == (pos is None):
            raise InputError(name, "give exactly one of segment_angles and end_position")
        if seg is not None and (seg.shape != shape or not np.all(np.isfinite(seg))):
            raise InputError(f"{name}.segment_angles", f"must be {shape} finite [rad]")
        if pos is not None:
            if pos.shape != (3,) or not np.all(np.isfinite(pos)):
                raise InputError(f"{name}.end_position", "must be 3 finite numbers [m]")
            if np.linalg.norm(pos) > reach:
                raise InputError(
                    f"{name}.end_position",
                    f"{np.linalg.norm(pos):.4f} m from the base is beyond the arm's reach "
                    f"({reach:.4f} m, the straight arm)",
                )
        if i == 0 and seg is None:
            raise InputError(name, "the start needs segment_angles (the initial posture)")
        if wp.leg not in LEG_SPACES:
            raise InputError(f"{name}.leg", f"must be one of {LEG_SPACES}, got {wp.leg!r}")
        if i > 0 and wp.leg == "joint" and seg is None:
            raise InputError(f"{name}.leg", "a joint-space leg needs segment_angles at its end")
        out.append(Waypoint(t, seg, pos, wp.leg))
    return out


def plan_trajectory(
    arm: Arm,
    waypoints,
    sample_dt: float = 0.01,
    damping: float = 1e-3,
    iterations: int = 8,
    tolerance: float = 1e-4,
    joint_limit: float | None = None,
) -> Plan:
    """Plan the waypoints (sequence of `Waypoint`) on a grid of `sample_dt` [s] (module docstring).

    damping: lambda of the damped least squares [m/rad]; tolerance: largest accepted IK residual
    [m]; joint_limit: largest |theta_i| of a joint angle [rad] (None: unlimited). Raises
    InputError for malformed waypoints and PhysicalFailure (naming the leg and the time) where
    the end point cannot follow the path or the plan needs a joint past its limit.
    """
    wps = _check_waypoints(arm, waypoints)
    if not (np.isfinite(sample_dt) and sample_dt > 0):
        raise InputError("sample_dt", f"must be a positive time step [s], got {sample_dt}")
    t_end = wps[-1].time
    n = int(round(t_end / sample_dt))
    if not np.isclose(n * sample_dt, t_end, rtol=0, atol=1e-9 * max(t_end, 1.0)):
        raise InputError("sample_dt", f"{sample_dt} s does not divide the duration {t_end} s")
    time = np.linspace(0.0, t_end, n + 1)
    times = np.array([w.time for w in wps])
    leg = np.clip(np.searchsorted(times, time, side="left"), 1, len(wps) - 1)  # leg ends at `leg`
    phase = np.asarray(minimum_jerk((time - times[leg - 1]) / (times[leg] - times[leg - 1])))

    def point(w: Waypoint) -> np.ndarray:
        if w.end_position is not None:
            return w.end_position
        return np.asarray(end_pose(arm, joint_angles(arm, jnp.asarray(w.segment_angles)))[0])

    pts = np.stack([point(w) for w in wps])
    targets = pts[leg - 1] + phase[:, None] * (pts[leg] - pts[leg - 1])
    flat = [
        np.zeros(2 * arm.n_segments) if w.segment_angles is None else w.segment_angles.ravel()
        for w in wps
    ]
    flat = np.stack(flat)
    q_ref = flat[leg - 1] + phase[:, None] * (flat[leg] - flat[leg - 1])
    has_seg = np.array([w.segment_angles is not None for w in wps])
    ref_prev = ~(has_seg[leg - 1] & has_seg[leg])
    solve = np.array([wps[k].leg == "cartesian" for k in leg])
    q, residual = _solve_ik_jit(
        arm,
        jnp.asarray(targets),
        jnp.asarray(flat[0]),
        jnp.asarray(q_ref),
        jnp.asarray(ref_prev),
        jnp.asarray(solve),
        damping,
        iterations,
    )
    residual_np = np.asarray(residual)
    bad = ~(residual_np <= tolerance)
    if bad.any():
        k = int(np.argmax(bad))
        i = int(leg[k])
        raise PhysicalFailure(
            f"planning: the end point cannot follow leg {i} (waypoint {i - 1} -> {i}) at "
            f"t = {time[k]:.3f} s: IK residual {1e3 * residual_np[k]:.3f} mm > tolerance "
            f"{1e3 * tolerance:.3f} mm (target {np.round(targets[k], 4).tolist()} m)"
        )
    plan = _finish_plan(
        arm, jnp.asarray(time), q, jnp.asarray(targets), jnp.asarray(solve), residual
    )
    if joint_limit is not None:
        over = np.abs(np.asarray(plan.joint_angles)) > joint_limit
        if over.any():
            k, i = np.argwhere(over)[0]
            raise PhysicalFailure(
                f"planning: leg {leg[k]} (waypoint {leg[k] - 1} -> {leg[k]}) needs joint "
                f"{i // 2} angle t{i % 2 + 1} = {np.degrees(plan.joint_angles[k, i]):.2f} deg at "
                f"t = {time[k]:.3f} s, past the joint limit {np.degrees(joint_limit):.2f} deg"
            )
    return plan


@jax.jit
def _finish_plan(arm: Arm, time, q, targets, solved, residual) -> Plan:
    seg = q.reshape(q.shape[0], arm.n_segments, 2)
    theta = jax.vmap(lambda s: joint_angles(arm, s))(seg)
    lengths = jax.vmap(lambda t: cable_lengths(arm, t))(theta)
    straight = cable_lengths(arm, jnp.zeros(2 * arm.n_joints))
    end = jax.vmap(lambda t: end_pose(arm, t)[0])(theta)
    targets = jnp.where(solved[:, None], targets, end)  # joint legs follow their own end path
    return Plan(time, seg, theta, targets, end, residual, lengths, lengths - straight[None, :])


def motor_at(plan_time: jax.Array, motor: jax.Array, t: jax.Array) -> jax.Array:
    """(W,) motor take-up l_m at time t [s], linear between the plan samples (held after the end).

    plan_time (K,) uniform; motor (K, W) [m]. Differentiable in `motor` (the motor-profile knots).
    """
    dt = plan_time[1] - plan_time[0]
    x = jnp.clip((t - plan_time[0]) / dt, 0.0, plan_time.shape[0] - 1.0)
    i = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, plan_time.shape[0] - 2)
    frac = x - i
    return motor[i] * (1.0 - frac) + motor[i + 1] * frac
