"""Closed-form force Jacobians of the sticking capstan law (`stick_slip`): the iteration matrix
of generalized-alpha without forward-mode passes through the whole force.

The driving part of the generalized force is ``tau_j = -sum_y T_yj g_yj`` with g_yj = d l_yj /
d(t1_j, t2_j) (W, N, 2) and the crossing tension ``T_yj = T0_y exp(-Q_yj)``, Q_yj the sum of
the hole states q_p over the holes p = 0 .. 2j of cable y before crossing j (proximal hole of
joint i: p = 2i, distal: 2i + 1). With the per-hole partials of `stick_slip.hole_law`,
``alpha_p = dq_p / dw_p`` [1/m] (cable elasticity while sticking: lambda_p for the
"elastoplastic" law, Dahl's direction-dependent slope for "dahl"; 0 on the bound) and
``beta_p = dq_p / d(mu eta_p)`` (1 while sliding on the bound), the chain rule through the
kinematic slide ``w_p = -sum_(2k >= p) dl_yk + C_p dT0_y`` and ``dT0_y = a_y sum_k dl_yk``
(a_y = k_y c'(k dl), Eq. 31) gives ``K = -d tau / d theta`` in closed form:

    K_(ja, kb) = delta_jk sum_y T_yj H_yjab + sum_y g_yja dT_yj / dtheta_kb,
    dT_yj / dtheta_kb = g_ykb (e^(-Q_yj) a_y - T_yj (A_yj - B_yjk)) - T_yj E_yjkb,

with ``A_yj = a_y sum_(p <= 2j) alpha_p C_p``, ``B_yjk = sum_(p <= 2 min(j, k)) alpha_p``,
``E_yjkb = beta_(2k) d(mu eta_(2k)) / dt_kb [k <= j] + beta_(2k+1) d(mu eta_(2k+1)) / dt_kb
[k < j]`` and H_yj the 2 x 2 crossing Hessians. Every per-joint derivative (g, H, d eta) takes
two forward passes of its joint-local function (`kinematics.per_joint`), the rest is four
(2N, W) x (W, 2N) products over the cables, masked by the joint blocks k <= j, k > j and
k < j (no (W, N, N) tensor: 4x cheaper on the CPU than the batched einsum over it,
docs/performance.md optimization 8): a few force evaluations instead of the 2N tangents of
`jax.jacfwd`.
Linkage cables: `cables.linkage_jacobians` (closed form, Eq. 29). The driving force
does not depend on theta_dot (the hole state carries the friction), so D is the linkage
damping. Same values as `jax.jacfwd` of `stick_slip.stick_slip_forces` to rounding
(tests/test_stick_slip.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.model.cables import linkage_jacobians, smooth_tension
from sccm_jax.model.friction import hole_mask, hole_wrap_angle_derivatives
from sccm_jax.model.kinematics import crossing_hessians
from sccm_jax.model.stick_slip import (
    DEFAULT_HOLE_LAW,
    Constants,
    FrictionState,
    constants,
    elastic_stiffness,
    hole_law,
    holes,
)


def stick_slip_jacobians(
    arm: Arm,
    theta: jax.Array,
    theta_dot: jax.Array,
    motor: jax.Array,
    state: FrictionState,
    presliding_length: float = 0.0,
    consts: Constants | None = None,
    law: str = DEFAULT_HOLE_LAW,
    breakaway: float = 1.0,
    sticking: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """``K = -d tau / d theta`` [N m/rad] and ``D = -d tau / d theta_dot`` [N m s/rad], (2N, 2N),
    of `stick_slip.stick_slip_forces` at (theta, theta_dot, l_m) from the committed `state`
    under the hole law `law` (`stick_slip.HOLE_LAWS`, breakaway share `breakaway`; module
    docstring). sticking: (W, N, 2) bool, holes whose tangent is the elastic one of their band
    whatever their state (`stick_slip.hinge_forces`; None: the law's own)."""
    consts = constants(arm) if consts is None else consts
    w, n = arm.n_cables, arm.n_joints
    h = holes(arm, theta, motor, state, consts)
    positive = hole_mask(arm) & (h.bound > 0)  # the holes whose q enters the tensions

    def updated(slide, bound):
        return hole_law(state.q, slide, bound, h.lam, presliding_length, law, breakaway)

    ones = jnp.ones_like(h.slide)
    q, alpha = jax.jvp(lambda s: updated(s, h.bound), (h.slide,), (ones,))
    beta = jax.jvp(lambda b: updated(h.slide, b), (h.bound,), (ones,))[1]
    if sticking is not None:  # the elastic tangent of the band at these holes
        k = elastic_stiffness(h.lam, h.bound, presliding_length)
        alpha = jnp.where(sticking, k, alpha)
        beta = jnp.where(sticking, 0.0, beta)
    q, alpha, beta = (jnp.where(positive, x, 0.0) for x in (q, alpha, beta))

    t0, dt0 = jax.jvp(lambda e: smooth_tension(arm, e), (h.elastic,), (jnp.ones_like(h.elastic),))
    a = dt0 * consts.stiffness  # (W,) dT0 / dl [N/m]
    flat = lambda x: x.reshape(w, 2 * n)  # noqa: E731  (W, N, 2) -> holes p = 0 .. 2N - 1
    before = np.arange(n) * 2  # crossing j lies after holes p <= 2j
    decay = jnp.where(arm.crossing_mask, jnp.exp(-jnp.cumsum(flat(q), 1)[:, before]), 0.0)
    tension = t0[:, None] * decay  # (W, N)
    big_a = a[:, None] * jnp.cumsum(flat(alpha * consts.beyond), 1)[:, before]  # (W, N)
    cum_alpha = jnp.cumsum(flat(alpha), 1)[:, before]  # (W, N)

    dbound = arm.hole_mu * hole_wrap_angle_derivatives(arm, theta)[1]  # (W, N, 2 holes, 2)
    e_hole = beta[..., None] * dbound  # (W, N, 2 holes, 2 angles)
    g = h.gradient  # (W, N, 2) crossing gradients

    # K_(ja, kb) - delta_jk (T H)_jab = sum_y g_yja dT_yj / dtheta_kb (module docstring) as
    # sums over the cables y of (2N, W) x (W, 2N) products, split by the joint blocks k <= j
    # (min(j, k) = k), k > j (= j) and k < j: no (W, N, N) tensor.
    def over_cables(left, right):  # [ja, kb] = sum_y left_yja right_ykb
        return left.reshape(w, 2 * n).T @ right.reshape(w, 2 * n)

    block = np.ones((2, 2))
    lower = np.kron(np.arange(n)[None, :] <= np.arange(n)[:, None], block)  # [ja, kb]: k <= j
    strict = np.kron(np.arange(n)[None, :] < np.arange(n)[:, None], block)  # k < j
    g_scaled = g * (decay * a[:, None] - tension * big_a)[..., None]
    g_tension = g * tension[..., None]
    g_alpha = g * cum_alpha[..., None]
    driving = (
        over_cables(g_scaled, g)
        + lower * over_cables(g_tension, g_alpha - e_hole[:, :, 0])
        + (1.0 - lower) * over_cables(g_tension * cum_alpha[..., None], g)
        - strict * over_cables(g_tension, e_hole[:, :, 1])
    )
    local = jnp.einsum("yj,yjab->jab", tension, crossing_hessians(arm, theta))  # (N, 2, 2)
    diagonal = jnp.eye(n)[:, None, :, None] * local[:, :, None, :]  # blocks delta_jk (T H)_j
    driving = driving + diagonal.reshape(2 * n, 2 * n)

    k_link, d_link = linkage_jacobians(arm, theta, theta_dot)
    return driving + k_link, d_link
