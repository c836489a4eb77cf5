"""Closed-form force Jacobians of the cable network under the regularized capstan law
(`cables.cable_forces`, Eq. 29-32 with kappa = tanh(v / v_s)): the implicit steps' K and D
without the 2 x 2N forward-mode tangents of `jax.jacfwd` through the whole force.

Driving part, per cable y and crossing j (`friction.capstan_factors`): ``tau_j = -sum_y T_yj
g_yj``, g_yj = d l_yj / d(t1_j, t2_j) (W, N, 2), ``T_yj = F_y C_yj``, the motor-end tension
``F_y = c(k_y dl_y)`` (Eq. 31; ``dF_y / dtheta_ib = c' k_y g_yib``) and ``C_yj = exp(U_yj)``,
``U_yj = sum e_p`` over the holes p = 2k + s (s = 0 proximal, 1 distal) of cable y with p <= 2j,
``e_p = -mu kappa_p eta_p`` (Eq. 30). The wrap angle eta_p depends on its own joint only
(``d eta_p / d t_ib = delta_(k i) deta_psb``, `friction.hole_wrap_angle_derivatives`), and the
sliding speed ``v_(k,0) = -sum_(m >= k) g_ym . theta_dot_m``, ``v_(k,1) = -sum_(m > k) ...``
(`friction.hole_shortening`) on the joints beyond the hole. With ``l_psb = -mu kappa_p
deta_psb``, ``a_p = -mu eta_p kappa'_p`` (kappa' = (1 - kappa^2) / v_s), ``B_yj = sum_(p <= 2j)
a_p`` and ``w_yi = H_yi theta_dot_i`` (H_yi the 2 x 2 crossing Hessian)::

    dU_yj / dtheta_ib = [i <= j] l_(2i)b + [i < j] l_(2i+1)b - w_yib B_y,min(i, j),
    dU_yj / dtheta_dot_ib = -g_yib B_y,min(i, j),

    K_(ja, ib) = delta_ij sum_y T_yj H_yjab
                 + sum_y g_yja (C_yj c'_y k_y g_yib + T_yj dU_yj / dtheta_ib),
    D_(ja, ib) = sum_y g_yja T_yj dU_yj / dtheta_dot_ib,

summed over the cables as (2N, W) x (W, 2N) products masked by the joint blocks i <= j, i > j
and i < j (the split of `stick_slip_tangent`). Linkage cables: `cables.linkage_jacobians`.
Same values as `jax.jacfwd` of `cables.cable_forces` to rounding (tests/test_cables_tangent.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm, driving_cable_stiffness
from sccm_jax.model.cables import driving_elongation, linkage_jacobians, smooth_tension
from sccm_jax.model.friction import (
    capstan_factors,
    hole_mask,
    hole_sliding_velocity,
    hole_wrap_angle_derivatives,
    sliding_direction,
)
from sccm_jax.model.kinematics import crossing_gradients, crossing_hessians


def cable_force_jacobians(
    arm: Arm,
    theta: jax.Array,
    theta_dot: jax.Array,
    motor: jax.Array,
    rest: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """``K = -d tau / d theta`` [N m/rad] and ``D = -d tau / d theta_dot`` [N m s/rad], (2N, 2N),
    of `cables.cable_forces` (kappa from the sliding speeds, not imposed) at (theta,
    theta_dot) and the motor take-up `motor` (W,) [m] (module docstring). rest: the arm-only
    `cables.rest_lengths`, as `cable_forces` takes it."""
    w, n = arm.n_cables, arm.n_joints
    g = crossing_gradients(arm, theta)  # (W, N, 2), zero where not crossed
    crossed = arm.crossing_mask[..., None, None]
    hessian = jnp.where(crossed, crossing_hessians(arm, theta), 0.0)  # (W, N, 2, 2)
    wrap, dwrap = hole_wrap_angle_derivatives(arm, theta)  # (W, N, 2), (W, N, 2 holes, 2)
    velocity = hole_sliding_velocity(arm, g, theta_dot)
    kappa = sliding_direction(arm, velocity)
    holes = hole_mask(arm)
    mu = arm.hole_mu
    local = jnp.where(holes[..., None], -mu * kappa[..., None] * dwrap, 0.0)  # l (W, N, 2, 2)
    slope = jnp.where(holes, -mu * wrap * (1.0 - kappa**2) / arm.sliding_velocity_scale, 0.0)

    stiffness = driving_cable_stiffness(arm)
    elastic = stiffness * driving_elongation(arm, theta, motor, rest)
    ones = jnp.ones_like(elastic)
    motor_tension, dtension = jax.jvp(lambda x: smooth_tension(arm, x), (elastic,), (ones,))
    factor = capstan_factors(arm, wrap, kappa)  # C (W, N)
    tension = motor_tension[:, None] * factor  # T (W, N)
    before = np.arange(n) * 2  # crossing j lies after the holes p <= 2j
    big_b = jnp.cumsum(slope.reshape(w, 2 * n), axis=1)[:, before]  # B (W, N)
    rate = jnp.einsum("wnab,nb->wna", hessian, jnp.reshape(theta_dot, (n, 2)))  # w (W, N, 2)

    def over_cables(left, right):  # [ja, ib] = sum_y left_yja right_yib
        return left.reshape(w, 2 * n).T @ right.reshape(w, 2 * n)

    block = np.ones((2, 2))
    lower = np.kron(np.arange(n)[None, :] <= np.arange(n)[:, None], block)  # [ja, ib]: i <= j
    strict = np.kron(np.arange(n)[None, :] < np.arange(n)[:, None], block)  # i < j
    g_tension = g * tension[..., None]
    g_tension_b = g_tension * big_b[..., None]

    def with_speed(right):  # sum_y g_yja T_yj right_yib B_y,min(i, j)
        near = over_cables(g_tension, right * big_b[..., None])  # i <= j: B at i
        far = over_cables(g_tension_b, right)  # i > j: B at j
        return lower * near + (1.0 - lower) * far

    motor_part = over_cables(g * (factor * (dtension * stiffness)[:, None])[..., None], g)
    proximal = over_cables(g_tension, local[:, :, 0])  # the hole of joint i counts for i <= j
    distal = over_cables(g_tension, local[:, :, 1])  # and for i < j
    wrap_part = lower * proximal + strict * distal
    own = jnp.einsum("yj,yjab->jab", tension, hessian)  # (N, 2, 2)
    diagonal = (jnp.eye(n)[:, None, :, None] * own[:, :, None, :]).reshape(2 * n, 2 * n)
    k_drive = diagonal + motor_part + wrap_part - with_speed(rate)
    d_drive = -with_speed(g)

    k_link, d_link = linkage_jacobians(arm, theta, theta_dot)
    return k_drive + k_link, d_drive + d_link
