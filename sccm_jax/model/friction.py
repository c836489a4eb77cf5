"""Capstan friction of the driving cables at the disc holes (paper Eq. 30).

A driving cable y runs from its motor (arriving along world +z at the base) through, at every
joint j it crosses, a proximal hole (disc at -d before P_j, on link j - 1) and a distal hole
(disc at +d after P_j, on link j), and is anchored at the distal hole of its last joint. At
every hole the tension changes, going from the motor towards the anchor, by (Eq. 30)

    T_anchor_side = T_motor_side * exp(-kappa mu eta),

with eta the wrap angle at the hole (the angle between the cable's straight pieces on both
sides of it), mu = ``arm.hole_mu`` and kappa in [-1, 1] the direction in which the cable slides
through the hole: +1 towards the motor (the motor pulls in), -1 towards the anchor. kappa is
smoothed as ``tanh(v / v_s)``, v the sliding speed towards the motor and v_s =
``arm.sliding_velocity_scale``.

Per-hole arrays have shape (W, N, 2): ``[..., 0]`` the proximal hole of joint j, ``[..., 1]``
its distal hole. Holes a cable does not pass (joints beyond its anchor, and the anchor hole
itself, where the cable ends) carry zeros.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import crossing_vector, joint_pairs, per_joint


def hole_mask(arm: Arm) -> np.ndarray:
    """(W, N, 2) bool: the cable turns at this hole (proximal holes of crossed joints, distal
    holes of crossed joints before the anchor)."""
    crossed = arm.crossing_mask
    before_anchor = np.arange(arm.n_joints)[None, :] < arm.cable_last_joint[:, None]
    return np.stack([crossed, crossed & before_anchor], axis=-1)


def _inbound_pieces(arm: Arm) -> jax.Array:
    """(W, N, 3) the straight cable piece arriving at the proximal hole of joint j, in frame
    R_(j-1) (constant: it lies inside link j - 1). For j = 0 it is the motor run, along +z.

    Link j - 1 carries the cable from its distal hole of joint j - 1 (``[r cos b, r sin b, d]``
    from P_(j-1)) to the proximal hole of joint j (``[r cos b, r sin b, a - d]`` from P_(j-1)).
    """
    r, b, d, a = arm.hole_radius, arm.hole_angle, arm.disc_offset, arm.link_length
    x, y = r * jnp.cos(b), r * jnp.sin(b)
    dz = a[:-1] - d[1:] - d[:-1]
    piece = jnp.stack(
        [x[:, 1:] - x[:, :-1], y[:, 1:] - y[:, :-1], jnp.broadcast_to(dz, x[:, 1:].shape)], -1
    )
    motor_run = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), (arm.n_cables, 1, 3))
    return jnp.concatenate([motor_run, piece], axis=1)


def _angle_between(u, v) -> jax.Array:
    """Angle [rad] between vectors given as component triples ``(x, y, z)``,
    ``atan2(|u x v|, u . v)``, elementwise.

    The cross-product norm is made safe at exactly parallel vectors (gradient 0 there instead
    of NaN; the wrap angle has a kink, like |x|, at that point). Components, not (..., 3)
    arrays: XLA fuses them into one elementwise loop (2.7x faster on the CPU than stacked
    vectors and `jnp.cross`, docs/performance.md).
    """
    (ux, uy, uz), (vx, vy, vz) = u, v
    cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    sq = cx * cx + cy * cy + cz * cz
    positive = sq > 0
    norm = jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)
    return jnp.arctan2(norm, ux * vx + uy * vy + uz * vz)


@per_joint
def _wrap_angles(t1, t2, radius, angle, offset, inbound, outbound):
    """(proximal, distal) wrap angles (W, N) from the joint angles (1, N) (`hole_wrap_angles`);
    inbound, outbound (W, N, 3): the in-link pieces (`_inbound_pieces`)."""
    cross_piece = crossing_vector(t1, t2, radius, angle, offset)
    inbound = (inbound[..., 0], inbound[..., 1], inbound[..., 2])
    ox, oy, oz = outbound[..., 0], outbound[..., 1], outbound[..., 2]
    c1, s1, c2, s2 = jnp.cos(t1), jnp.sin(t1), jnp.cos(t2), jnp.sin(t2)
    x1, y1, z1 = c1 * ox + s1 * oz, oy, -s1 * ox + c1 * oz  # Ry(t1)
    outbound_prox = (x1, c2 * y1 - s2 * z1, s2 * y1 + c2 * z1)  # then Rx(t2)
    return _angle_between(inbound, cross_piece), _angle_between(cross_piece, outbound_prox)


def _wrap_inputs(arm: Arm, theta: jax.Array):
    t1, t2 = joint_pairs(arm, theta)
    inbound = _inbound_pieces(arm)
    outbound = jnp.concatenate([inbound[:, 1:], inbound[:, :1]], axis=1)  # last column unused
    radius, angle, offset = arm.hole_radius, arm.hole_angle, arm.disc_offset[None, :]
    return t1[None, :], t2[None, :], radius, angle, offset, inbound, outbound


def hole_wrap_angles(arm: Arm, theta: jax.Array) -> jax.Array:
    """(W, N, 2) wrap angle eta of Eq. 30 at every hole [rad].

    Proximal hole of joint j: angle between the inbound piece (link j - 1, or the motor run
    along +z for j = 0) and the crossing piece, both in frame R_(j-1). Distal hole: angle
    between the crossing piece and the outbound piece inside link j (the inbound piece of
    joint j + 1), compared in frame R_(j-1) after rotating the outbound piece by
    ``Rx(t2_j) Ry(t1_j)``. Zero at the anchor and at holes the cable does not pass. Each
    depends on its own joint's angles only (`kinematics.per_joint`: cheap force Jacobians).
    """
    prox, dist = _wrap_angles(*_wrap_inputs(arm, theta))
    return jnp.where(hole_mask(arm), jnp.stack([prox, dist], -1), 0.0)


def hole_wrap_angle_derivatives(arm: Arm, theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """`hole_wrap_angles` (W, N, 2) [rad] and their derivatives in the own joint's angles
    (W, N, 2 holes, 2 angles) d eta_h / d(t1_j, t2_j) [rad/rad] (every other derivative is
    zero): one forward pass per angle (`kinematics.per_joint`)."""
    (prox, dist), d1, d2 = _wrap_angles.derivatives(*_wrap_inputs(arm, theta))
    mask = hole_mask(arm)
    wrap = jnp.where(mask, jnp.stack([prox, dist], -1), 0.0)
    d = jnp.stack([jnp.stack(d1, -1), jnp.stack(d2, -1)], -1)  # (W, N, 2 holes, 2 angles)
    return wrap, jnp.where(mask[..., None], d, 0.0)


def hole_shortening(arm: Arm, crossing_change: jax.Array) -> jax.Array:
    """(W, N, 2) shortening of each cable beyond each hole, from per-crossing changes (W, N).

    With an inextensible cable anchored at its distal end, the cable moves through a hole
    towards the motor by as much as its path beyond that hole (towards the anchor) shortens.
    Pass crossing-length rates [m/s] to get sliding velocities, or crossing-length changes
    [m] for a quasi-static sliding displacement. The in-link pieces are rigid, so only the
    crossings count: beyond the proximal hole of joint j lie crossings j .. last, beyond its
    distal hole crossings j + 1 .. last.
    """
    change = jnp.where(arm.crossing_mask, crossing_change, 0.0)
    beyond_prox = jnp.flip(jnp.cumsum(jnp.flip(change, axis=1), axis=1), axis=1)
    beyond = jnp.stack([beyond_prox, beyond_prox - change], axis=-1)
    return jnp.where(hole_mask(arm), -beyond, 0.0)


def hole_sliding_velocity(
    arm: Arm, crossing_gradient: jax.Array, theta_dot: jax.Array
) -> jax.Array:
    """(W, N, 2) sliding velocity of each cable through each hole, towards the motor [m/s].

    ``crossing_gradient`` is `kinematics.crossing_gradients` (W, N, 2); the crossing-length
    rates ``dl_yj/dt = grad_j l_yj . (t1_j, t2_j)_dot`` go through `hole_shortening`.
    """
    rates = jnp.einsum("wnk,nk->wn", crossing_gradient, jnp.reshape(theta_dot, (-1, 2)))
    return hole_shortening(arm, rates)


def sliding_direction(arm: Arm, velocity: jax.Array) -> jax.Array:
    """kappa of Eq. 30 smoothed: ``tanh(v / v_s)``, v towards the motor [m/s], v_s from the arm."""
    return jnp.tanh(velocity / arm.sliding_velocity_scale)


def capstan_factors(arm: Arm, wrap: jax.Array, kappa: jax.Array) -> jax.Array:
    """(W, N) tension in each crossing piece divided by the motor-end tension (Eq. 30 chained).

    Crossing j of cable y lies after the holes prox_0, dist_0, ..., dist_(j-1), prox_j, so its
    factor is ``exp(-mu sum kappa eta)`` over those holes; zero where the cable does not cross.
    """
    exponent = jnp.where(hole_mask(arm), -arm.hole_mu * kappa * wrap, 0.0)
    prox, dist = exponent[..., 0], exponent[..., 1]
    upto = jnp.cumsum(prox + dist, axis=1) - dist
    return jnp.where(arm.crossing_mask, jnp.exp(upto), 0.0)
