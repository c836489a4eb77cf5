"""Statics of the cable-driven arm: equilibrium under motor take-up and an end wrench, and the
inverse problem, the motor take-up (tension distribution) that holds a configuration.

Equilibrium (Eq. 18, 24, 29-32 at rest): ``r(theta) = tau_cable(theta, l_m) + J(theta)^T w = 0``
with w = [f; m] the external wrench at P_N (world axes). Solved by damped Newton: the Jacobian
``dr/dtheta = -K`` is the tangent stiffness from autodiff (with friction it need not be
symmetric), steps are capped and backtracked on |r|.

At rest the smoothed sliding direction ``tanh(v / v_s)`` is zero, so an equilibrium without a
sliding argument is frictionless. Quasi-static friction needs the sliding direction: either
imposed (``sliding``, kappa per cable or per hole) or tracked from the previous configuration of
a quasi-static sequence (``previous``): kappa = tanh(s / slide_length) with s the shortening of
the cable beyond each hole since ``previous`` (`friction.hole_shortening`). Within
``slide_length`` of no motion the hole holds the cable like an elastic stick, so a reversal
passes through the friction dead band instead of jumping.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm, driving_cable_stiffness
from sccm_jax.model.cables import cable_forces, rest_lengths, sliding_array
from sccm_jax.model.checks import vector
from sccm_jax.model.friction import capstan_factors, hole_shortening, hole_wrap_angles
from sccm_jax.model.kinematics import (
    cable_lengths,
    crossing_gradients,
    crossing_lengths,
    end_jacobian,
)


class Equilibrium(NamedTuple):
    """Result of `equilibrium` (a pytree: vmap-able).

    theta (2N,) [rad]; residual (2N,) force imbalance left [N m]; residual_norm max |residual|;
    iterations; converged (residual_norm <= tol); sliding (W, N, 2) the kappa used at theta.
    The stiffness at the solution is `tangent_stiffness`.
    """

    theta: jax.Array
    residual: jax.Array
    residual_norm: jax.Array
    iterations: jax.Array
    converged: jax.Array
    sliding: jax.Array

    def raise_if_failed(self, where: str = "equilibrium") -> Equilibrium:
        """Raise `PhysicalFailure` (eager use) if Newton did not converge; returns self."""
        if not bool(np.all(np.asarray(self.converged))):
            norm = np.max(np.asarray(self.residual_norm))
            raise PhysicalFailure(
                f"{where}: no static equilibrium found after {np.max(np.asarray(self.iterations))}"
                f" Newton iterations (force imbalance {norm:.3g} N m left)"
            )
        return self


def _vector(x, shape, name):
    return vector(x, shape, name)


def sliding_since(arm: Arm, theta, previous, slide_length) -> jax.Array:
    """(W, N, 2) kappa from the quasi-static motion since `previous`: ``tanh(s / slide_length)``,
    s the shortening of each cable beyond each hole [m] (positive: slides towards the motor)."""
    change = crossing_lengths(arm, theta) - crossing_lengths(arm, previous)
    return jnp.tanh(hole_shortening(arm, change) / slide_length)


def static_residual(
    arm: Arm, theta, motor, external_wrench=None, sliding=None, joint_load=None
) -> jax.Array:
    """(2N,) force imbalance ``tau_cable + J^T w + tau_load`` at rest [N m] (zero at an
    equilibrium); joint_load: an optional generalized force tau_load (2N,) [N m], e.g. the
    d'Alembert force ``-(M theta_dd + bias)`` of a planned motion."""
    tau = cable_forces(arm, theta, None, motor, sliding=sliding)
    if joint_load is not None:
        tau = tau + joint_load
    if external_wrench is None:
        return tau
    return tau + end_jacobian(arm, theta).T @ external_wrench


def tangent_stiffness(arm: Arm, theta, motor, external_wrench=None, sliding=None) -> jax.Array:
    """(2N, 2N) ``-d static_residual / d theta`` at fixed sliding directions [N m/rad].

    Frictionless and without a wrench it is the Hessian of the cable energy; with taut cables
    it equals the paper's K_theta = sum F H + G^T K G + K_c (Eq. 22) up to the smooth clamp.
    """
    return -jax.jacfwd(lambda th: static_residual(arm, th, motor, external_wrench, sliding))(theta)


def equilibrium(
    arm: Arm,
    motor,
    external_wrench=None,
    theta0=None,
    *,
    sliding=None,
    previous=None,
    slide_length: float = 1e-6,
    tol: float = 1e-9,
    max_iter: int = 60,
    max_step: float = 0.05,
    joint_load=None,
) -> Equilibrium:
    """Static equilibrium of the arm under motor take-up `motor` (W,) [m] and an end wrench.

    external_wrench: (6,) [f; m] at P_N, world axes [N, N m] (default none). theta0: Newton
    start (default: straight). sliding: imposed kappa (scalar, (W,), (W, N, 2)); previous:
    configuration (2N,) of the preceding quasi-static step, kappa from the motion since then
    (module doc); at most one of the two; neither: frictionless. tol: on max |residual| [N m].
    max_step: cap on max |Newton step| [rad]. joint_load: constant generalized force (2N,)
    [N m] added to the balance (`static_residual`). Pure and jit/vmap compatible (a
    `lax.while_loop`; not reverse-differentiable); check ``converged`` or call
    ``.raise_if_failed()``.
    """
    n2 = 2 * arm.n_joints
    motor = _vector(motor, (arm.n_cables,), "motor")
    wrench = None if external_wrench is None else _vector(external_wrench, (6,), "external_wrench")
    theta0 = jnp.zeros(n2) if theta0 is None else _vector(theta0, (n2,), "theta0")
    if sliding is not None and previous is not None:
        raise InputError("sliding", "give either an imposed sliding or a previous configuration")
    if previous is not None:
        previous = _vector(previous, (n2,), "previous")
    if isinstance(slide_length, int | float) and not slide_length > 0:
        raise InputError("slide_length", f"must be positive, got {slide_length}")

    def kappa(theta):
        if previous is not None:
            return sliding_since(arm, theta, previous, slide_length)
        if sliding is not None:
            return sliding_array(arm, sliding)
        return sliding_array(arm, 0.0)

    def residual(theta):
        return static_residual(arm, theta, motor, wrench, kappa(theta), joint_load)

    def merit(r):
        return jnp.max(jnp.abs(r))

    alphas = 0.5 ** jnp.arange(10.0)

    def body(carry):
        theta, r, it, _ = carry
        jac = jax.jacfwd(residual)(theta)
        step = linalg.solve(jac, -r)
        step = step * jnp.minimum(1.0, max_step / jnp.max(jnp.abs(step)))
        trials = theta + alphas[:, None] * step
        r_trials = jax.vmap(residual)(trials)
        m_trials = jax.vmap(merit)(r_trials)
        m_trials = jnp.where(jnp.isfinite(m_trials), m_trials, jnp.inf)
        accept = m_trials <= (1.0 - 1e-4 * alphas) * merit(r)
        pick = jnp.where(jnp.any(accept), jnp.argmax(accept), jnp.argmin(m_trials))
        stalled = m_trials[pick] >= merit(r)
        theta = jnp.where(stalled, theta, trials[pick])
        r = jnp.where(stalled, r, r_trials[pick])
        return theta, r, it + 1, stalled

    def cond(carry):
        _, r, it, stalled = carry
        return (it < max_iter) & (merit(r) > tol) & ~stalled

    r0 = residual(theta0)
    theta, r, it, _ = jax.lax.while_loop(
        cond, body, (theta0, r0, jnp.asarray(0), jnp.asarray(False))
    )
    norm = merit(r)
    return Equilibrium(
        theta=theta,
        residual=r,
        residual_norm=norm,
        iterations=it,
        converged=norm <= tol,
        sliding=kappa(theta),
    )


# ------------------------------------------------------------------------------------------
# Inverse statics: tension distribution and motor take-up that hold a configuration
# ------------------------------------------------------------------------------------------


class HoldingTensions(NamedTuple):
    """Result of `holding_tensions`.

    motor (W,) take-up l_m [m]; tension (W,) motor-end tensions [N]; common_mode (S,) mean
    tension of each segment's own cables used [N]; bounds_met (S,) every crossing tension of
    the segment's own cables within [t_min, t_max] with the balance met; segment_residual
    (S, 2) segment-level moment imbalance left [N m]; joint_residual (2N,) joint-level force
    imbalance at theta with these tensions [N m] (what the linkage cables must absorb: the
    true equilibrium deviates from theta by about K^-1 joint_residual).
    """

    motor: jax.Array
    tension: jax.Array
    common_mode: jax.Array
    bounds_met: jax.Array
    segment_residual: jax.Array
    joint_residual: jax.Array


def implicit_root(residual, root: jax.Array) -> jax.Array:
    """A root of ``residual(theta) = 0`` found by an iteration (`equilibrium`), differentiable in
    what `residual` closes over (arm, motor, ...): one Newton step from it with the Jacobian
    held, ``root - A^-1 r(root)``, ``A = dr/dtheta`` at the root (a constant). Its value is the
    root to within the residual left; its derivative ``-A^-1 dr/dp`` is the implicit function
    theorem's. (Differentiating A too would add ``-d(A^-1)/dp r(root)``, of the size of the
    residual, at the cost of second derivatives of the cable network in every derivative pass:
    docs/performance.md section 13.)"""
    root = jax.lax.stop_gradient(root)
    held = jax.lax.stop_gradient(jax.jacfwd(residual)(root))
    return root - linalg.solve(held, residual(root))


def _tension_to_elongation(arm: Arm, tension: jax.Array) -> jax.Array:
    """Inverse of the smooth clamp: elongation [m] whose motor-end tension is `tension` (> 0)."""
    s = arm.slack_sharpness
    force = tension + s * jnp.log(-jnp.expm1(-tension / s))  # s log(exp(T / s) - 1), stable
    return force / driving_cable_stiffness(arm)


def holding_tensions(
    arm: Arm,
    theta,
    common_tension,
    external_wrench=None,
    *,
    t_min: float = 1.0,
    t_max: float = 500.0,
    sliding=None,
) -> HoldingTensions:
    """Motor take-up that holds `theta` (2N,) with segment common-mode tension `common_tension`
    (scalar or (S,)) [N], under an optional end wrench (6,) and imposed sliding (kappa).

    Per segment s (distal first, as its own cables also load the segments before it): its own
    cables' tensions F_s solve the segment-level balance (2 equations: the t1 and t2 moments
    summed over the segment's joints, in which linkage torques cancel) and ``mean(F_s) = c_s``;
    ``F_s = p + c_s q`` is affine in c_s, and c_s is moved into the interval where every
    crossing tension of those cables lies in [t_min, t_max] (reported in ``bounds_met`` when the
    interval is empty). The take-up then inverts Eq. 31-32: ``l_m = l(theta) - l0 - dl(F)``.
    """
    n2, n_seg = 2 * arm.n_joints, arm.n_segments
    theta = _vector(theta, (n2,), "theta")
    wrench = None if external_wrench is None else _vector(external_wrench, (6,), "external_wrench")
    common = jnp.broadcast_to(jnp.asarray(common_tension, dtype=jnp.float64), (n_seg,))
    if isinstance(t_min, int | float) and isinstance(t_max, int | float) and not 0 < t_min < t_max:
        raise InputError("t_min, t_max", f"need 0 < t_min < t_max, got {t_min}, {t_max}")
    kappa = sliding_array(arm, 0.0 if sliding is None else sliding)
    factors = capstan_factors(arm, hole_wrap_angles(arm, theta), kappa)  # (W, N)
    # segment moments per unit motor-end tension: (S, 2, W)
    per_joint = factors[..., None] * crossing_gradients(arm, theta)  # (W, N, 2)
    seg_of_joint = jnp.asarray(arm.joint_segment)
    unit = jax.ops.segment_sum(jnp.moveaxis(per_joint, 1, 0), seg_of_joint, num_segments=n_seg)
    unit = jnp.moveaxis(unit, 1, 2)  # (S, 2, W)
    if wrench is None:
        load = jnp.zeros((n_seg, 2))
    else:
        load = jnp.reshape(end_jacobian(arm, theta).T @ wrench, (arm.n_joints, 2))
        load = jax.ops.segment_sum(load, seg_of_joint, num_segments=n_seg)  # (S, 2)
    # per-cable bounds on the motor-end tension from the crossing tensions (F > 0 scales them)
    crossed = jnp.asarray(arm.crossing_mask)
    lo = t_min / jnp.min(jnp.where(crossed, factors, jnp.inf), axis=1)
    hi = t_max / jnp.max(jnp.where(crossed, factors, -jnp.inf), axis=1)

    owner = np.asarray(arm.cable_segment)
    tension = jnp.zeros(arm.n_cables)
    used, met = [], []
    for s in range(n_seg - 1, -1, -1):
        own = np.flatnonzero(owner == s)
        if own.size == 0:
            used.append(jnp.asarray(jnp.nan))
            met.append(jnp.asarray(False))
            continue
        # balance: -(unit_s @ F) + load_s = 0  (tau = -sum F g); other cables already set
        rhs = load[s] - unit[s] @ tension
        system = jnp.concatenate([unit[s][:, own], jnp.full((1, own.size), 1.0 / own.size)])
        pinv = linalg.pinv(system)
        p = pinv @ jnp.concatenate([rhs, jnp.zeros(1)])
        q = pinv @ jnp.array([0.0, 0.0, 1.0])
        low = jnp.where(q > 0, (lo[own] - p) / q, jnp.where(q < 0, (hi[own] - p) / q, -jnp.inf))
        high = jnp.where(q > 0, (hi[own] - p) / q, jnp.where(q < 0, (lo[own] - p) / q, jnp.inf))
        c_lo, c_hi = jnp.max(low), jnp.min(high)
        c = jnp.clip(common[s], c_lo, c_hi)
        f_own = p + c * q
        ok = (c_lo <= c_hi) & jnp.all(
            (f_own >= lo[own] * (1 - 1e-12)) & (f_own <= hi[own] * (1 + 1e-12))
        )
        tension = tension.at[own].set(f_own)
        used.append(c)
        met.append(ok)
    segment_residual = load - jnp.einsum("skw,w->sk", unit, tension)
    balance_ok = jnp.max(jnp.abs(segment_residual), axis=1) <= 1e-9 * (1 + jnp.max(jnp.abs(load)))
    motor = cable_lengths(arm, theta) - rest_lengths(arm) - _tension_to_elongation(arm, tension)
    joint_residual = static_residual(arm, theta, motor, wrench, kappa)
    return HoldingTensions(
        motor=motor,
        tension=tension,
        common_mode=jnp.stack(used[::-1]),
        bounds_met=jnp.stack(met[::-1]) & balance_ok,
        segment_residual=segment_residual,
        joint_residual=joint_residual,
    )
