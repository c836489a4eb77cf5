"""Capstan friction that sticks: a per-hole friction state with a rate-independent
elastic-predictor / return-mapping update (an elastic-plastic "bristle" per hole).

Eq. 30 bounds the tension ratio across every hole h of a driving cable, between the piece on
its motor side (T_h) and the one on its anchor side (T_(h+1)), by the wrap angle eta_h:

    q_h = ln(T_h / T_(h+1)) in [-mu eta_h, +mu eta_h].

The state of a hole is q_h itself (the share of the bound in use, ``kappa = q / (mu eta)``).
Inside the bounds the cable sticks at the hole; at +mu eta it slides towards the motor, at
-mu eta towards the anchor (the sliding kappa = +-1 of Eq. 30).

Update from the committed state (q_n, crossing lengths l_n, motor-end tension T0_n) to a new
(theta, l_m), as in rate-independent plasticity:

* kinematic slide ``w_h`` [m]: how far the cable material at hole h would move towards the
  motor without friction: the shortening of the path beyond the hole
  (`friction.hole_shortening` of ``l(theta) - l_n``) plus the growth of the elastic stretch
  beyond it, ``C_h (T0 - T0_n)`` (C_h the compliance of the cable beyond hole h);
* elastic predictor ``q_trial = q_n + lambda_h w_h``: a sticking hole makes the two pieces
  next to it take up the slide, ``d ln T_h = w / (c_h T_h)``, ``d ln T_(h+1) = -w /
  (c_(h+1) T_(h+1))``, so ``lambda_h = 1 / (c_h T_h) + 1 / (c_(h+1) T_(h+1))`` [1/m] with the
  piece compliances ``c_p = L_p / (E A)`` (`pieces`): the presliding stiffness is the cable's
  own elasticity (for the paper arm a hole traverses its whole band within about 0.1 um of
  slide), not a regularization;
* Dahl's law ``dq/dw = (mu eta / s)(1 - q sign(w) / (mu eta))`` integrated exactly over the
  slide, ``q = q* + (q_n - q*) exp(-|w| / s)`` (q* = +-mu eta in the direction of w), then
  ``q = clip(q, -mu eta(theta), +mu eta(theta))``; the presliding length ``s = sigma + mu eta /
  lambda`` [m] is the band of slide over which a hole goes from sticking to sliding: the
  cable-elastic ``mu eta / lambda`` (sigma = 0, the default) plus an optional sigma
  (`Settings.presliding_length`; it smooths the law for Newton but moves the results and lets
  the arm vibrate in the presliding spring, docs/dynamics.md).

Tensions: motor end ``T0 = c(k dl)`` (Eq. 31-32, one elastic cable as in `cables`), then hole
by hole ``T_(h+1) = T_h e^(-q_h)`` (Eq. 30 with kappa mu eta = q): `cables.cable_forces` with
``sliding = q / (mu eta)``. Pure jnp; jit / vmap / grad compatible and differentiable almost
everywhere (the clip), with the consistent tangent: a sticking hole contributes the stiffness
lambda of its pieces, a sliding one the capstan-coupled one. There is no velocity scale: the
result depends on the time step only through the states it is evaluated at.

Approximation: each hole takes its slide with its own two pieces (neighbouring holes are not
solved together, and ``w`` is the frictionless motion of the material); the presliding range
is ~1e-7 m against cable motions of mm, which makes the law effectively rigid-plastic.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm, driving_cable_stiffness
from sccm_jax.model.cables import (
    CableState,
    cable_forces,
    cable_state,
    driving_elongation,
    smooth_tension,
)
from sccm_jax.model.friction import _inbound_pieces, hole_mask, hole_shortening, hole_wrap_angles
from sccm_jax.model.kinematics import crossing_lengths


class Pieces(NamedTuple):
    """Per cable y and piece p (W, 2N + 1): length at theta = 0 [m], compliance [m/N], valid."""

    length0: jax.Array
    compliance: jax.Array
    valid: np.ndarray


def pieces(arm: Arm) -> Pieces:
    """Reference lengths and compliances of every cable piece (module docstring)."""
    w, n = arm.n_cables, arm.n_joints
    crossing0 = crossing_lengths(arm, jnp.zeros(2 * n))  # (W, N)
    inlink = jnp.linalg.norm(_inbound_pieces(arm)[:, 1:], axis=-1)  # (W, N - 1): j -> j + 1
    inlink = jnp.concatenate([inlink, jnp.ones((w, 1))], axis=1)  # last column: padding
    body = jnp.stack([crossing0, inlink], axis=-1).reshape(w, 2 * n)  # pieces 1 .. 2N
    last = np.asarray(arm.cable_last_joint)
    valid = np.arange(2 * n + 1)[None, :] <= 2 * last[:, None] + 1
    ea = arm.cable_modulus * arm.cable_area
    body = jnp.where(valid[:, 1:], body, 1.0)
    inner = jnp.sum(jnp.where(valid[:, 1:], body, 0.0), axis=1)
    motor_run = ea / driving_cable_stiffness(arm) - inner
    length0 = jnp.concatenate([motor_run[:, None], body], axis=1)
    return Pieces(length0, length0 / ea[:, None], valid)


class FrictionState(NamedTuple):
    """Committed state of the holes (a pytree): q (W, N, 2) ``ln(T_h / T_(h+1))`` at the
    [proximal, distal] holes; crossing (W, N) crossing lengths [m] and motor_tension (W,)
    motor-end tension [N] at the commit (the references of the next kinematic slide)."""

    q: jax.Array
    crossing: jax.Array
    motor_tension: jax.Array


def relaxed_state(arm: Arm, theta: jax.Array, motor: jax.Array) -> FrictionState:
    """The frictionless distribution at (theta, l_m): every hole at q = 0 (the cable tensioned
    with every hole free), the state a rollout starts from."""
    t0 = smooth_tension(arm, driving_cable_stiffness(arm) * driving_elongation(arm, theta, motor))
    q = jnp.zeros((arm.n_cables, arm.n_joints, 2))
    return FrictionState(q, crossing_lengths(arm, theta), t0)


def _beyond_compliance(arm: Arm, p: Pieces) -> jax.Array:
    """(W, N, 2) compliance of the cable beyond every hole, towards the anchor [m/N]."""
    c = jnp.where(p.valid, p.compliance, 0.0)
    beyond = jnp.flip(jnp.cumsum(jnp.flip(c, 1), 1), 1)[:, 1:]  # pieces h + 1 .. end
    return beyond.reshape(arm.n_cables, arm.n_joints, 2)


def presliding_stiffness(arm: Arm, state: FrictionState, p: Pieces | None = None) -> jax.Array:
    """(W, N, 2) lambda_h = 1 / (c_h T_h) + 1 / (c_(h+1) T_(h+1)) [1/m] (module docstring),
    with the piece tensions of the committed state."""
    p = pieces(arm) if p is None else p
    w, n = arm.n_cables, arm.n_joints
    flat_q = jnp.where(hole_mask(arm), state.q, 0.0).reshape(w, 2 * n)
    log_drop = jnp.concatenate([jnp.zeros((w, 1)), jnp.cumsum(flat_q, 1)], 1)  # (W, 2N + 1)
    tension = jnp.maximum(state.motor_tension, arm.slack_sharpness)[:, None] * jnp.exp(-log_drop)
    flex = p.compliance * tension
    lam = 1.0 / flex[:, :-1] + 1.0 / flex[:, 1:]
    return lam.reshape(w, n, 2)


def update(
    arm: Arm,
    theta: jax.Array,
    motor: jax.Array,
    state: FrictionState,
    presliding_length: float = 0.0,
) -> FrictionState:
    """Dahl's law integrated exactly over the slide from the committed `state` to
    (theta, l_m) (module docstring): ``q = q* + (q_n - q*) exp(-|w| / s_h)``, q* = +-mu eta in
    the direction of the slide w, with the presliding length ``s_h = sigma + mu eta_h /
    lambda_h`` [m]: `presliding_length` sigma [m] in series with the cable's own elasticity
    (sigma = 0: the cable-elastic law alone)."""
    p = pieces(arm)
    crossing = crossing_lengths(arm, theta)
    t0 = smooth_tension(arm, driving_cable_stiffness(arm) * driving_elongation(arm, theta, motor))
    slide = hole_shortening(arm, crossing - state.crossing)
    slide = slide + _beyond_compliance(arm, p) * (t0 - state.motor_tension)[:, None, None]
    lam = presliding_stiffness(arm, state, p)
    bound = arm.hole_mu * hole_wrap_angles(arm, theta)
    length = jnp.maximum(presliding_length + bound / lam, 1e-30)
    # Dahl's law dq/dw = (mu eta / s)(1 - q sign(w) / (mu eta)), integrated exactly over w
    target = jnp.where(slide >= 0, bound, -bound)
    q = target + (state.q - target) * jnp.exp(-jnp.abs(slide) / length)
    q = jnp.clip(q, -bound, bound)
    return FrictionState(jnp.where(hole_mask(arm), q, 0.0), crossing, t0)


def kappa_of(arm: Arm, theta: jax.Array, q: jax.Array) -> jax.Array:
    """kappa of Eq. 30 that gives q: ``q / (mu eta)`` (0 where mu eta = 0)."""
    bound = arm.hole_mu * hole_wrap_angles(arm, theta)
    safe = jnp.where(bound > 0, bound, 1.0)
    return jnp.where(bound > 0, q / safe, 0.0)


def stick_slip_forces(
    arm: Arm,
    theta: jax.Array,
    theta_dot: jax.Array,
    motor: jax.Array,
    state: FrictionState,
    presliding_length: float = 0.0,
) -> tuple[jax.Array, FrictionState]:
    """(2N,) generalized cable force [N m] (driving cables with sticking capstan friction,
    linkage cables with damping, Eq. 18, 29-32) and the updated `FrictionState`."""
    new = update(arm, theta, motor, state, presliding_length)
    tau = cable_forces(arm, theta, theta_dot, motor, sliding=kappa_of(arm, theta, new.q))
    return tau, new


def stick_slip_state(arm: Arm, theta, theta_dot, motor, state: FrictionState) -> CableState:
    """`cables.CableState` of a committed friction state (``sliding``: kappa = q / (mu eta))."""
    return cable_state(arm, theta, theta_dot, motor, sliding=kappa_of(arm, theta, state.q))
