"""Capstan friction that sticks: a per-hole friction state with a rate-independent
elastic-predictor / return-mapping update (a "bristle" per hole: Dahl or elasto-plastic).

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
* the hole law (`hole_law`, `Settings.hole_law`), with the presliding length ``s = sigma + mu
  eta / lambda`` [m], the band of slide over which a hole goes from sticking to sliding: the
  cable-elastic ``mu eta / lambda`` (sigma = 0, the default) plus an optional sigma
  (`Settings.presliding_length`; it smooths the law for Newton but moves the results and lets
  the arm vibrate in the presliding spring, docs/dynamics.md):

  - "dahl": Dahl's law ``dq/dw = (mu eta / s)(1 - q sign(w) / (mu eta))``
    integrated exactly over the slide, ``q = q* + (q_n - q*) exp(-|w| / s)`` (q* = +-mu eta in
    the direction of w), then ``q = clip(q, -mu eta(theta), +mu eta(theta))``. Its stiffness
    inside the band depends on the direction of the slide (``lambda (1 - q sign(w) / (mu
    eta))`` at sigma = 0), so a back-and-forth slide of amplitude a moves q by about ``-2 q a /
    s``: a residual vibration relaxes a sticking hole (a creep, docs/dynamics.md, session 5);
  - "elastoplastic" (the default, `DEFAULT_HOLE_LAW`): perfect plasticity by the
    backward-Euler return mapping (Simo & Hughes,
    Computational Inelasticity, 1998, Ch. 1, the frictional device; the elasto-plastic friction
    model of Dupont et al., IEEE TAC 47(5), 2002, with the breakaway at the bound): the elastic
    predictor ``q_trial = q_n + k w`` with the constant stiffness ``k = mu eta / s`` (= lambda
    at sigma = 0, the initial slope of Dahl's law), then the return onto the bound ``q =
    clip(q_trial, -mu eta(theta), +mu eta(theta))``. Inside the band the hole is elastic: a
    slide and its reverse give back q (to the change of lambda with the committed tensions,
    second order in the slide), so vibration inside the band cannot ratchet the holes; no new
    parameter. An optional breakaway share z < 1 (`Settings.breakaway`, `_elastoplastic`)
    replaces the corner at the bound by Dahl's approach over the outer (1 - z) of the band.
    Measured (docs/dynamics.md, session 6): holds a stopped arm to ~8e-8 rad over 10 s at h = 2,
    1 and 0.5 ms (at 2 ms thanks to `integrators.step`'s retry of a failed step: started from
    an earlier step's matrix the pure clip makes Newton 2-cycle).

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

from sccm_jax.errors import InputError
from sccm_jax.model.arm import Arm, driving_cable_stiffness
from sccm_jax.model.cables import (
    CableState,
    _linkage_forces,
    cable_state,
    driving_elongation,
    generalized_force,
    rest_lengths,
    smooth_tension,
)
from sccm_jax.model.friction import (
    _inbound_pieces,
    capstan_factors,
    hole_mask,
    hole_shortening,
    hole_wrap_angles,
)
from sccm_jax.model.kinematics import crossing_lengths, crossing_lengths_and_gradients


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


class Constants(NamedTuple):
    """Arm-only quantities of the law, computed once per rollout (`constants`): the `Pieces`,
    rest lengths l0 (W,) [m] (Eq. 32), driving stiffness k (W,) [N/m] and the compliance of the
    cable beyond every hole (W, N, 2) [m/N]."""

    pieces: Pieces
    rest: jax.Array
    stiffness: jax.Array
    beyond: jax.Array


def constants(arm: Arm) -> Constants:
    """`Constants` of `arm` (pass them to `update` / `stick_slip_forces` in a loop)."""
    p = pieces(arm)
    return Constants(p, rest_lengths(arm), driving_cable_stiffness(arm), _beyond_compliance(arm, p))


HOLE_LAWS = ("elastoplastic", "dahl")  # `hole_law`, `Settings.hole_law`
# no creep of a held pose (8e-8 rad over 10 s at every h; Dahl 1e-6 .. 3e-5), 0.6-0.7x Dahl's
# Newton evaluations, and the paper trajectory completes at h = 4 and 5 ms, where Dahl's Newton
# stalls (docs/dynamics.md "Elasto-plastic hole law")
DEFAULT_HOLE_LAW = "elastoplastic"


def hole_law(q_n, slide, bound, lam, presliding_length, law=DEFAULT_HOLE_LAW, breakaway=1.0):
    """Elementwise hole update (module docstring) from q_n after the slide w [m], bound mu eta,
    lambda [1/m], sigma [m]. law "dahl": ``q = q* + (q_n - q*) exp(-|w| / s)``, q* = +-mu eta
    in the direction of w, s = sigma + mu eta / lambda; "elastoplastic" (`_elastoplastic`):
    ``q = q_n + w mu eta / s`` (= q_n + lambda w at sigma = 0) up to the breakaway share
    `breakaway` of the bound, Dahl's approach beyond it. Then clipped to [-mu eta, mu eta]
    (the return mapping)."""
    if law == "elastoplastic":
        q = _elastoplastic(q_n, slide, bound, lam, presliding_length, breakaway)
    elif law == "dahl":
        length = jnp.maximum(presliding_length + bound / lam, 1e-30)
        # Dahl's law dq/dw = (mu eta / s)(1 - q sign(w) / (mu eta)), integrated exactly over w
        target = jnp.where(slide >= 0, bound, -bound)
        q = target + (q_n - target) * jnp.exp(-jnp.abs(slide) / length)
    else:
        raise InputError("hole_law", f"must be one of {list(HOLE_LAWS)}, got {law!r}")
    return jnp.clip(q, -bound, bound)


def elastic_stiffness(lam, bound, presliding_length):
    """The slope of a hole's elastic line ``k = mu eta / s`` [1/m] with ``s = sigma + mu eta /
    lambda``: exactly lambda at sigma = 0 (a zero bound counts as 1: q is clipped to 0)."""
    safe = jnp.where(bound > 0, bound, 1.0)
    return lam / (1.0 + presliding_length * lam / safe)


def _elastoplastic(q_n, slide, bound, lam, presliding_length, breakaway):
    """Elasto-plastic update with a breakaway share z (Dupont et al. 2002, single-state
    elasto-plastic model). In the direction sigma = sign(w) of the slide, x = sigma q:
    ``dx/du = k`` (u = |w|, k = mu eta / s, = lambda at sigma = 0) while x < z mu eta or
    unloading, ``dx/du = k (mu eta - x) / ((1 - z) mu eta)`` (Dahl's law on the remaining band,
    slope continuous at z mu eta) beyond, integrated exactly over u. z = 1: the pure return
    mapping ``clip(q_n + k w)`` (elastic-perfectly plastic); below z mu eta the hole is
    elastic (a slide and its reverse give q back), beyond it small cycles relax q towards
    z mu eta (by at most (1 - z) mu eta)."""
    k = elastic_stiffness(lam, bound, presliding_length)
    sign = jnp.where(slide >= 0, 1.0, -1.0)
    x, u = sign * q_n, jnp.abs(slide)
    start = breakaway * bound  # where the Dahl part begins
    elastic = x + k * u
    length = jnp.maximum((1.0 - breakaway) * bound / k, 1e-30)  # (1 - z) s [m]
    rest = jnp.maximum(u - jnp.maximum(start - x, 0.0) / k, 0.0)  # slide beyond z mu eta
    dahl = bound - (bound - jnp.maximum(x, start)) * jnp.exp(-rest / length)
    return sign * jnp.where(elastic <= start, elastic, dahl)


class Holes(NamedTuple):
    """What the update of one configuration shares with the force and its tangent: crossing
    lengths (W, N) [m] and their gradients (W, N, 2) [m/rad], wrap angles (W, N, 2) [rad], the
    unclamped motor-end force k dl (W,) [N], the kinematic slide (W, N, 2) [m], the bound
    mu eta and lambda (W, N, 2)."""

    crossing: jax.Array
    gradient: jax.Array
    wrap: jax.Array
    elastic: jax.Array
    slide: jax.Array
    bound: jax.Array
    lam: jax.Array


def holes(arm: Arm, theta, motor, state: FrictionState, consts: Constants) -> Holes:
    """The `Holes` quantities at (theta, l_m) from the committed `state`."""
    crossing, gradient = crossing_lengths_and_gradients(arm, theta)
    wrap = hole_wrap_angles(arm, theta)
    elastic = consts.stiffness * (jnp.sum(crossing, axis=1) - consts.rest - motor)
    t0 = smooth_tension(arm, elastic)
    slide = hole_shortening(arm, crossing - state.crossing)
    slide = slide + consts.beyond * (t0 - state.motor_tension)[:, None, None]
    lam = presliding_stiffness(arm, state, consts.pieces)
    return Holes(crossing, gradient, wrap, elastic, slide, arm.hole_mu * wrap, lam)


def update(
    arm: Arm,
    theta: jax.Array,
    motor: jax.Array,
    state: FrictionState,
    presliding_length: float = 0.0,
    consts: Constants | None = None,
    law: str = DEFAULT_HOLE_LAW,
    breakaway: float = 1.0,
) -> FrictionState:
    """The hole law `law` (a `HOLE_LAWS` name, `hole_law`) over the slide from the committed
    `state` to (theta, l_m) (module docstring) with the presliding length ``s_h = sigma +
    mu eta_h / lambda_h`` [m]: `presliding_length` sigma [m] in series with the cable's own
    elasticity (sigma = 0: the cable-elastic law alone); `breakaway` the elastic share of the
    band of the "elastoplastic" law. consts: `constants(arm)` (None: computed here)."""
    return _update(arm, theta, motor, state, presliding_length, consts, law, breakaway)[0]


def _update(arm, theta, motor, state, presliding_length, consts, law, breakaway):
    consts = constants(arm) if consts is None else consts
    h = holes(arm, theta, motor, state, consts)
    q = hole_law(state.q, h.slide, h.bound, h.lam, presliding_length, law, breakaway)
    new = FrictionState(
        jnp.where(hole_mask(arm), q, 0.0), h.crossing, smooth_tension(arm, h.elastic)
    )
    return new, h


def hinge_forces(
    arm: Arm,
    theta: jax.Array,
    theta_dot: jax.Array,
    motor: jax.Array,
    state: FrictionState,
    forced: jax.Array,
    previous: jax.Array,
    presliding_length: float = 0.0,
    consts: Constants | None = None,
    active=True,
) -> tuple[jax.Array, jax.Array, jax.Array, FrictionState]:
    """The "elastoplastic" (breakaway 1) force of `stick_slip_forces` with some holes kept on
    their elastic line ``q_n + k w`` beyond the bound (up to twice it); the class of every
    hole under the true law (W, N, 2) int8: +1 / -1 where the elastic predictor lies beyond
    the upper / lower bound (sliding), 0 inside (sticking); the holes kept on the line; and
    the `FrictionState` of these hole states (that of `stick_slip_forces` where every kept
    hole lies inside its bound).

    Those are `forced` (W, N, 2) bool, the set of the iterate before, updated against its
    classes `previous`: a hole joins where its class changed sign (it jumped from one bound to
    the other), and leaves where it stays beyond the same bound as before. `active` (a bool,
    traced or not): False keeps no hole, the force is then the elasto-plastic one (the plain
    retry of `integrators.step`, which runs in the same program as the hinge retry).

    A device of Newton's method (`integrators.step`'s retry of a failed step), not a friction
    law: where the kept holes lie inside their bounds (what the iteration converges to) the
    force is the true one. Holes of nearly straight joints (mu eta < 5e-4: a band of slide of
    ~1e-9 m) otherwise jump from one bound to the other and back between iterates while the
    step's root holds them inside: Newton 2-cycles (docs/dynamics.md, session 7)."""
    consts = constants(arm) if consts is None else consts
    h = holes(arm, theta, motor, state, consts)
    elastic = state.q + elastic_stiffness(h.lam, h.bound, presliding_length) * h.slide
    real = hole_mask(arm) & (h.bound > 0)
    beyond = jnp.sign(elastic) * (jnp.abs(elastic) > h.bound)
    classes = jnp.where(real, beyond, 0).astype(jnp.int8)
    jumped = classes * previous < 0
    forced = (forced | jumped) & ~((classes == previous) & (classes != 0)) & active
    line = jnp.clip(elastic, -2 * h.bound, 2 * h.bound)
    q = jnp.where(forced & real, line, jnp.clip(elastic, -h.bound, h.bound))
    q = jnp.where(hole_mask(arm), q, 0.0)
    new = FrictionState(q, h.crossing, smooth_tension(arm, h.elastic))
    return _hole_force(arm, theta, theta_dot, h, new.q, new.motor_tension), classes, forced, new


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
    consts: Constants | None = None,
    law: str = DEFAULT_HOLE_LAW,
    breakaway: float = 1.0,
) -> tuple[jax.Array, FrictionState]:
    """(2N,) generalized cable force [N m] (driving cables with sticking capstan friction,
    linkage cables with damping, Eq. 18, 29-32) and the `FrictionState` updated by the hole
    law `law` (`update`): the tensions of `cables.cable_forces` with ``sliding = q / (mu
    eta)``, the geometry computed once."""
    new, h = _update(arm, theta, motor, state, presliding_length, consts, law, breakaway)
    return _hole_force(arm, theta, theta_dot, h, new.q, new.motor_tension), new


def _hole_force(arm, theta, theta_dot, h: Holes, q, motor_tension) -> jax.Array:
    """(2N,) generalized force of the hole states q (W, N, 2) at the geometry `h` with the
    motor-end tension (W,) [N]: Eq. 30 with kappa mu eta = q, plus the linkage cables."""
    positive = h.bound > 0
    kappa = jnp.where(positive, q / jnp.where(positive, h.bound, 1.0), 0.0)
    tension = motor_tension[:, None] * capstan_factors(arm, h.wrap, kappa)
    link, radius, _ = _linkage_forces(arm, theta, theta_dot)
    return generalized_force(arm, tension, h.gradient, smooth_tension(arm, link), radius)


def stick_slip_state(arm: Arm, theta, theta_dot, motor, state: FrictionState) -> CableState:
    """`cables.CableState` of a committed friction state (``sliding``: kappa = q / (mu eta))."""
    return cable_state(arm, theta, theta_dot, motor, sliding=kappa_of(arm, theta, state.q))
