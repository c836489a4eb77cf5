"""Cable network: elastic, slack-aware driving and linkage cables (paper Eq. 29-32).

Driving cable y (Eq. 31-32): elongation ``dl_y = l_y(theta) - l0_y - l_m,y`` with ``l_m`` the
motor take-up (negative = cable reeled in) and ``l0_y = l_y(0) - F0_y / k_y``, so the tension is
the pretension ``F0 = arm.cable_pretension`` at theta = 0 with zero take-up; the motor-end
tension is ``F_y = c(k_y dl_y)``, ``k_y = arm.driving_cable_stiffness``. It then decreases (or
grows) hole by hole towards the anchor by capstan friction (`sccm_jax.model.friction`, Eq. 30).

The zero clamp ``c(x) = s softplus(x / s)`` (s = ``arm.slack_sharpness`` [N]) is smooth; it
equals x to machine precision once x exceeds ~40 s and vanishes as exp(-|x|/s) below zero. A
cable with ``x <= 0`` is reported slack.

Linkage cables (Eq. 11-14, 29): each coupled pair (j, j + 1) (``arm.linkage_pairs``) has, per
direction (t1, t2), two cables on opposite sides at radius r. Their stretch is
``+-r (t_j - t_(j+1))`` and their tension ``c(F_c + (E A / l) stretch + c_l stretch_rate)``
(pretension F_c = ``arm.linkage_pretension``; Kelvin-Voigt damping ``c_l = C_c / (2 r^2)`` so that
a taut pair gives the torque ``-k_c dt - C_c dt_dot`` of Eq. 29 with ``k_c = 2 E A r^2 / l``).

Generalized force: a cable pulls towards a shorter length, ``tau = -sum T dl/dtheta`` over
every cable piece whose length depends on theta (driving: joint crossings, with the local
tension of each crossing; linkage: both sides of each pair).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError
from sccm_jax.model.arm import Arm, driving_cable_stiffness
from sccm_jax.model.checks import finite, vector
from sccm_jax.model.friction import (
    capstan_factors,
    hole_sliding_velocity,
    hole_wrap_angles,
    sliding_direction,
)
from sccm_jax.model.kinematics import cable_lengths, crossing_gradients

# Bernoulli numbers B_n (n = 0, 1, 2, 4, ..., 16) for the dilogarithm series in `_softplus_integral`
_BERNOULLI = (
    (0, 1.0),
    (1, -0.5),
    (2, 1 / 6),
    (4, -1 / 30),
    (6, 1 / 42),
    (8, -1 / 30),
    (10, 5 / 66),
    (12, -691 / 2730),
    (14, 7 / 6),
    (16, -3617 / 510),
)


class CableState(NamedTuple):
    """Tensions of the cable network at one state [N]; a pytree (vmap over leading axes).

    driving_tension: (W, N) tension in the piece of cable y across joint j; 0 where not crossed.
    motor_tension: (W,) at the motor end (``c(k dl)``); anchor_tension: (W,) at the anchor.
    elongation: (W,) ``l(theta) - l0 - l_m`` [m]; driving_slack: (W,) ``k dl <= 0``.
    wrap_angle: (W, N, 2) eta at [proximal, distal] holes [rad]; sliding: (W, N, 2) kappa used.
    linkage_tension: (P, 2, 2) per coupled pair, direction (t1, t2), side (+, -);
    linkage_slack: (P, 2, 2) the elastic + viscous force of that cable is <= 0.
    """

    driving_tension: jax.Array
    motor_tension: jax.Array
    anchor_tension: jax.Array
    elongation: jax.Array
    driving_slack: jax.Array
    wrap_angle: jax.Array
    sliding: jax.Array
    linkage_tension: jax.Array
    linkage_slack: jax.Array


def smooth_tension(arm: Arm, force: jax.Array) -> jax.Array:
    """Zero clamp of an elastic force [N] (Eq. 31): ``s softplus(force / s)``, s = sharpness."""
    s = arm.slack_sharpness
    return s * jax.nn.softplus(force / s)


def _softplus_integral(u: jax.Array) -> jax.Array:
    """``int_-inf^u softplus = -Li2(-e^u)``: for u <= 0 the Bernoulli series of Li2 in
    ``w = -log(1 + e^u)`` (|w| <= log 2, converged to 1e-16); for u > 0 the reflection
    ``u^2 / 2 + pi^2 / 6 - F(-u)``."""
    w = -jax.nn.softplus(-jnp.abs(u))
    series = -sum(b * w ** (n + 1) / math.factorial(n + 1) for n, b in _BERNOULLI)
    return jnp.where(u > 0, 0.5 * u * u + math.pi**2 / 6 - series, series)


def tension_energy(arm: Arm, force: jax.Array, stiffness: jax.Array) -> jax.Array:
    """Elastic energy [J] of a cable whose unclamped force is ``force = stiffness * stretch``:
    ``int smooth_tension d(stretch) = s^2 F(force / s) / stiffness`` (F: `_softplus_integral`)."""
    s = arm.slack_sharpness
    return s * s * _softplus_integral(force / s) / stiffness


def rest_lengths(arm: Arm) -> jax.Array:
    """(W,) l0 of Eq. 32: ``l(0) - F0 / k``, the pretension at theta = 0 with zero take-up [m]."""
    zero = jnp.zeros(2 * arm.n_joints)
    return cable_lengths(arm, zero) - arm.cable_pretension / driving_cable_stiffness(arm)


def driving_elongation(
    arm: Arm, theta: jax.Array, motor: jax.Array, rest: jax.Array | None = None
) -> jax.Array:
    """(W,) total deformation ``l(theta) - l0 - l_m`` of every driving cable (Eq. 32) [m].

    rest: `rest_lengths(arm)` when the caller computed it once for the arm (a rollout), else None.
    """
    rest = rest_lengths(arm) if rest is None else rest
    return cable_lengths(arm, theta) - rest - motor


def _linkage_geometry(arm: Arm, theta: jax.Array, theta_dot: jax.Array):
    """Per pair and direction (P, 2): radius, EA/l, and the angle difference and its rate."""
    pairs = arm.linkage_pairs
    t = jnp.reshape(theta, (arm.n_joints, 2))
    td = jnp.reshape(theta_dot, (arm.n_joints, 2))
    radius = arm.linkage_radius[pairs[:, 0]]
    axial = arm.linkage_modulus * arm.linkage_area / arm.linkage_length[pairs[:, 0]]
    diff = t[pairs[:, 0]] - t[pairs[:, 1]]
    rate = td[pairs[:, 0]] - td[pairs[:, 1]]
    return radius, axial, diff, rate


# NumPy, not jnp: a jnp constant at import would start the JAX backend before
# jax.distributed.initialize can run.
_SIDES = np.array([1.0, -1.0])  # side +: stretch +r (t_j - t_(j+1)); side -: the opposite


def _linkage_forces(arm: Arm, theta: jax.Array, theta_dot: jax.Array):
    """Unclamped elastic + viscous forces (P, 2, 2), the pair radius and EA/l (P, 2)."""
    radius, axial, diff, rate = _linkage_geometry(arm, theta, theta_dot)
    damping = arm.linkage_damping / (2 * radius**2)
    stretch = _SIDES * (radius * diff)[..., None]
    stretch_rate = _SIDES * (radius * rate)[..., None]
    force = arm.linkage_pretension + axial[..., None] * stretch + damping[..., None] * stretch_rate
    return force, radius, axial


def sliding_array(arm: Arm, sliding) -> jax.Array:
    """Imposed kappa as (W, N, 2) from a scalar, (W,) per cable or (W, N, 2) per hole."""
    sliding = jnp.asarray(sliding, dtype=jnp.float64)
    full = (arm.n_cables, arm.n_joints, 2)
    shaped = sliding[:, None, None] if sliding.ndim == 1 else sliding
    try:
        return jnp.broadcast_to(shaped, full)
    except ValueError:
        raise InputError(
            "sliding", f"must be a scalar, ({full[0]},) or broadcast to {full}, got {sliding.shape}"
        ) from None


def _check_inputs(arm: Arm, theta, theta_dot, motor, sliding):
    n2, w = 2 * arm.n_joints, arm.n_cables
    theta = vector(theta, (n2,), "theta")
    motor = vector(motor, (w,), "motor", " (one take-up per cable)")
    theta_dot = (
        jnp.zeros(n2, theta.dtype) if theta_dot is None else vector(theta_dot, (n2,), "theta_dot")
    )
    if sliding is not None:
        sliding = finite(sliding_array(arm, sliding), "sliding")
    return theta, theta_dot, motor, sliding


def _state_and_gradients(arm, theta, theta_dot, motor, sliding, rest=None):
    theta, theta_dot, motor, sliding = _check_inputs(arm, theta, theta_dot, motor, sliding)
    grads = crossing_gradients(arm, theta)
    wrap = hole_wrap_angles(arm, theta)
    if sliding is None:
        sliding = sliding_direction(arm, hole_sliding_velocity(arm, grads, theta_dot))
    elongation = driving_elongation(arm, theta, motor, rest)
    elastic = driving_cable_stiffness(arm) * elongation
    motor_tension = smooth_tension(arm, elastic)
    tension = motor_tension[:, None] * capstan_factors(arm, wrap, sliding)
    link_force, link_radius, _ = _linkage_forces(arm, theta, theta_dot)
    state = CableState(
        driving_tension=tension,
        motor_tension=motor_tension,
        anchor_tension=tension[np.arange(arm.n_cables), arm.cable_last_joint],
        elongation=elongation,
        driving_slack=elastic <= 0,
        wrap_angle=wrap,
        sliding=sliding,
        linkage_tension=smooth_tension(arm, link_force),
        linkage_slack=link_force <= 0,
    )
    return state, grads, link_radius


def cable_state(
    arm: Arm,
    theta: jax.Array,
    theta_dot: jax.Array | None,
    motor: jax.Array,
    sliding: jax.Array | None = None,
) -> CableState:
    """Tensions of all driving and linkage cables (Eq. 29-32), a `CableState`.

    theta, theta_dot: (2N,) [rad, rad/s] (None: at rest); motor: (W,) take-up l_m [m].
    sliding: optional kappa of Eq. 30 imposed at every hole (scalar, (W,) per cable, or
    (W, N, 2) per hole; +1 = sliding towards the motor); by default
    ``tanh(v / v_s)`` from the sliding velocities that theta_dot implies (at rest: 0, no
    friction). Pure; jit, vmap and grad compatible.
    """
    return _state_and_gradients(arm, theta, theta_dot, motor, sliding)[0]


def cable_forces(
    arm: Arm,
    theta: jax.Array,
    theta_dot: jax.Array | None,
    motor: jax.Array,
    sliding: jax.Array | None = None,
    rest: jax.Array | None = None,
) -> jax.Array:
    """(2N,) generalized force of the cable network on the joints [N m] (Eq. 18, 29, 30).

    ``tau = -sum_y sum_j T_yj dl_yj/dtheta - sum_linkage T dstretch/dtheta``: driving cables with
    the local (capstan-reduced) tension of each crossing, linkage cables with elasticity and
    damping C_c. Arguments as `cable_state`. Without friction (mu = 0 or kappa = 0) this is
    ``-grad cable_energy``. rest: the arm-only `rest_lengths(arm)`, computed once per arm by a
    rollout (None: computed here).
    """
    state, grads, radius = _state_and_gradients(arm, theta, theta_dot, motor, sliding, rest)
    return generalized_force(arm, state.driving_tension, grads, state.linkage_tension, radius)


def _pair_of_joint(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """(N,) the linkage pair whose first joint is j, and (N,) whose second joint is j; P (the
    number of pairs) where there is none."""
    pairs = arm.linkage_pairs
    first = np.full(arm.n_joints, len(pairs))
    second = np.full(arm.n_joints, len(pairs))
    first[pairs[:, 0]] = np.arange(len(pairs))
    second[pairs[:, 1]] = np.arange(len(pairs))
    return first, second


def generalized_force(
    arm: Arm,
    driving_tension: jax.Array,
    crossing_gradient: jax.Array,
    linkage_tension: jax.Array,
    linkage_radius: jax.Array,
) -> jax.Array:
    """(2N,) ``tau = -sum_y T_yj dl_yj/dtheta_j - sum_linkage T dstretch/dtheta`` [N m] from the
    crossing tensions (W, N), crossing gradients (W, N, 2), linkage tensions (P, 2, 2) and
    radii (P, 2) (`cable_forces`; `stick_slip` with its own crossing tensions)."""
    driving = -jnp.einsum("wn,wnk->nk", driving_tension, crossing_gradient)
    pair_torque = -linkage_radius * (linkage_tension[..., 0] - linkage_tension[..., 1])
    # +torque on joint j, -torque on j + 1 of each pair, gathered with fixed indices (a joint
    # is first in at most one pair and second in at most one; P: no pair, a zero row): a
    # scatter-add here is two scatter kernels per tangent of the force Jacobian on a GPU (~150
    # us per refactoring at batch 1024, docs/performance.md section 12)
    first, second = _pair_of_joint(arm)
    padded = jnp.concatenate([pair_torque, jnp.zeros((1, 2), pair_torque.dtype)])
    linkage = padded[first] - padded[second]
    return jnp.reshape(driving + linkage, (2 * arm.n_joints,))


def linkage_force(arm: Arm, theta: jax.Array, theta_dot: jax.Array) -> jax.Array:
    """(2N,) generalized force of the linkage cables alone (Eq. 29) [N m]."""
    force, radius, _ = _linkage_forces(arm, theta, theta_dot)
    zero = jnp.zeros((arm.n_cables, arm.n_joints))
    return generalized_force(arm, zero, zero[..., None], smooth_tension(arm, force), radius)


def linkage_jacobians(
    arm: Arm, theta: jax.Array, theta_dot: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``K = -d tau / d theta`` [N m/rad] and ``D = -d tau / d theta_dot`` [N m s/rad], (2N, 2N),
    of `linkage_force` (Eq. 29 with the clamp of Eq. 31) in closed form.

    A pair (j, j + 1) and bending axis a pulls with ``tau_j = -tau_(j+1) = -r (c(F+) - c(F-))``,
    ``F+- = F0 +- (EA/l) r (t_ja - t_(j+1)a) +- d r (t_ja - t_(j+1)a)_dot`` (d = damping / 2 r^2),
    so its stiffness is ``s = r^2 (EA/l) (c'(F+) + c'(F-))`` on the joint difference: ``+s`` at
    (ja, ja) and ((j+1)a, (j+1)a), ``-s`` between them; the damping is the same with d for
    EA/l. One pass of the clamp's derivative instead of the 2 x 2N tangents of `jax.jacfwd`
    (same values to rounding, tests/test_cables.py).
    """
    force, radius, axial = _linkage_forces(arm, theta, theta_dot)
    ones = jnp.ones_like(force)
    slope = jnp.sum(jax.jvp(lambda f: smooth_tension(arm, f), (force,), (ones,))[1], axis=-1)
    damping = arm.linkage_damping / (2 * radius**2)
    n2 = 2 * arm.n_joints
    first, second = _pair_of_joint(arm)  # gathers, not scatter-adds (see `generalized_force`)
    shift = np.eye(n2, k=2)  # (i, i + 2): the same axis of the next joint

    def assembled(per_pair):  # (P, 2) pair stiffnesses -> (2N, 2N)
        padded = jnp.concatenate([per_pair, jnp.zeros((1, 2), per_pair.dtype)])
        diagonal = jnp.reshape(padded[first] + padded[second], (n2,))
        coupling = jnp.reshape(padded[first], (n2,))  # joint j to j + 1
        return np.eye(n2) * diagonal - shift * coupling[:, None] - shift.T * coupling[None, :]

    return assembled(radius**2 * axial * slope), assembled(radius**2 * damping * slope)


def cable_energy(arm: Arm, theta: jax.Array, motor: jax.Array) -> jax.Array:
    """Elastic energy of all driving and linkage cables [J] (smooth clamp integrated exactly).

    ``sum_y int c(k_y dl_y) d(dl_y) + sum_linkage int c(.) d(stretch)``; its negative gradient
    in theta is the frictionless `cable_forces` at rest.
    """
    theta, _, motor, _ = _check_inputs(arm, theta, None, motor, None)
    k = driving_cable_stiffness(arm)
    driving = tension_energy(arm, k * driving_elongation(arm, theta, motor), k)
    force, _, axial = _linkage_forces(arm, theta, jnp.zeros_like(theta))
    linkage = tension_energy(arm, force, axial[..., None])
    return jnp.sum(driving) + jnp.sum(linkage)
