"""Rigid chain model in pure JAX: mass matrix and bias forces of the link chain (paper Eq. 28).

Spatial-vector algebra in world coordinates, about the world origin (Featherstone's notation):
a motion vector is ``[omega; v_O]``, a force vector ``[moment about O; force]``. Every joint angle
is a revolute axis ``u`` through pivot ``p`` (`kinematics.joint_axes`), so its motion subspace is
``S = [u; p x u]``. Because every quantity is expressed in the one world frame, the recursions
over the chain become prefix sums over links: no Python loop over links is traced and the compile
time does not grow with N (the only recursion is the associative scan of `link_frames`).

* `mass_matrix`: composite-rigid-body algorithm. With ``I^c_k`` the summed spatial inertia of
  links k..N-1 (and the tool), ``M[a, b] = S_a^T I^c_max(k(a), k(b)) S_b`` for joint angles a, b
  on links k(a), k(b).
* `inverse_dynamics`: recursive Newton-Euler with base acceleration ``[0; -g]``:
  ``M theta_dd + c(theta, theta_dot) + g(theta)`` without forming M; `bias_forces` is it at
  zero joint acceleration (``M theta_dd + bias = tau``, MuJoCo's ``qfrc_bias``).

Link j: body frame (P_j, R_j), mass ``link_mass[j]``, centre of mass
``P_j + R_j [0, 0, link_com[j]]``, principal inertia ``link_inertia[j]`` about it in link axes.
The tool (``tool=True``) is fixed to the last link: mass ``tool_mass``, centre of mass
``P_N + R_(N-1) [0, 0, tool_com]``, inertia ``tool_inertia`` in the last link's axes; exactly the
bodies `mjcf.export_mjcf` writes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import joint_axes, link_frames, small_matmul


def _motion_cross(vel: jax.Array, motion: jax.Array) -> jax.Array:
    """Spatial motion cross product ``vel x motion`` [(rad/s) (unit of motion)], (..., 6)."""
    w, v = vel[..., :3], vel[..., 3:]
    mw, mv = motion[..., :3], motion[..., 3:]
    return jnp.concatenate([jnp.cross(w, mw), jnp.cross(w, mv) + jnp.cross(v, mw)], axis=-1)


def _force_cross(vel: jax.Array, force: jax.Array) -> jax.Array:
    """Spatial force cross product ``vel x* force``, (..., 6)."""
    w, v = vel[..., :3], vel[..., 3:]
    n, f = force[..., :3], force[..., 3:]
    return jnp.concatenate([jnp.cross(w, n) + jnp.cross(v, f), jnp.cross(w, f)], axis=-1)


class SpatialInertia(NamedTuple):
    """Rigid-body inertia about the world origin, compact form (leading axes = bodies).

    mass m [kg]; first moment ``h = m c`` [kg m] (c: centre of mass); rotational inertia about
    the origin ``J = I_c + m (|c|^2 1 - c c^T)`` [kg m^2]. It is the 6 x 6 spatial inertia
    ``[[J, [h]x], [[h]x^T, m 1]]`` (kinetic energy ``0.5 V^T I V``); inertias of bodies moving
    together add part by part.
    """

    mass: jax.Array
    first_moment: jax.Array
    rotational: jax.Array

    def apply(self, motion: jax.Array) -> jax.Array:
        """Inertia times a motion vector ``[omega; v]``: ``[J omega + h x v; m v - h x omega]``."""
        w, v = motion[..., :3], motion[..., 3:]
        h = self.first_moment
        moment = jnp.sum(self.rotational * w[..., None, :], axis=-1) + jnp.cross(h, v)
        return jnp.concatenate([moment, self.mass[..., None] * v - jnp.cross(h, w)], axis=-1)


def _about_origin(mass: jax.Array, com: jax.Array, inertia_com: jax.Array) -> SpatialInertia:
    """Bodies of mass m, centre of mass c, world inertia ``I_c`` about c -> about the origin."""
    shift = jnp.sum(com * com, -1)[..., None, None] * jnp.eye(3, dtype=com.dtype)
    shift = shift - com[..., :, None] * com[..., None, :]
    return SpatialInertia(mass, mass[..., None] * com, inertia_com + mass[..., None, None] * shift)


def _bodies(arm: Arm, theta: jax.Array, tool: bool):
    """Masses (B,), world centres of mass (B, 3), world inertias about them (B, 3, 3), frames.

    B = N links, plus the tool as body N when `tool`; also returns (positions, rotations) of
    `link_frames`.
    """
    pos, rots = link_frames(arm, theta)
    dtype = theta.dtype
    mass = arm.link_mass.astype(dtype)
    com = pos[:-1] + rots[:, :, 2] * arm.link_com.astype(dtype)[:, None]
    principal = arm.link_inertia.astype(dtype)
    if tool:
        mass = jnp.concatenate([mass, jnp.reshape(arm.tool_mass.astype(dtype), (1,))])
        tool_com = pos[-1] + rots[-1, :, 2] * arm.tool_com.astype(dtype)
        com = jnp.concatenate([com, tool_com[None]], axis=0)
        principal = jnp.concatenate([principal, arm.tool_inertia.astype(dtype)[None]], axis=0)
        rots_b = jnp.concatenate([rots, rots[-1:]], axis=0)
    else:
        rots_b = rots
    inertia = small_matmul(rots_b, principal[:, :, None] * jnp.swapaxes(rots_b, -1, -2))
    return mass, com, inertia, (pos, rots)


def link_inertias(arm: Arm, theta: jax.Array, tool: bool = False) -> SpatialInertia:
    """Spatial inertia of each of the N links about the world origin; the tool adds to the last."""
    mass, com, inertia, _ = _bodies(arm, theta, tool)
    links = _about_origin(mass, com, inertia)
    if tool:
        links = jax.tree.map(lambda x: x[:-1].at[-1].add(x[-1]), links)
    return links


def motion_subspaces(arm: Arm, theta: jax.Array) -> jax.Array:
    """(N, 2, 6) motion axis ``S = [u; p x u]`` of (t1_j, t2_j) of every joint j (world, origin)."""
    axes, pivots = joint_axes(arm, theta)
    s = jnp.concatenate([axes, jnp.cross(pivots, axes)], axis=-1)
    return jnp.reshape(s, (arm.n_joints, 2, 6))


def _reverse_cumsum(x: jax.Array) -> jax.Array:
    return jnp.flip(jnp.cumsum(jnp.flip(x, axis=0), axis=0), axis=0)


def mass_matrix(arm: Arm, theta: jax.Array, tool: bool = False) -> jax.Array:
    """(2N, 2N) joint-space mass matrix M(theta) of Eq. 28 and 36, theta ordering [kg m^2].

    Composite rigid bodies: ``M[a, b] = S_a^T I^c_max(k(a), k(b)) S_b`` with ``I^c_k`` the spatial
    inertia of links k..N-1 (and the tool) and S the joint motion axes.
    """
    s = motion_subspaces(arm, theta)  # (N, 2, 6)
    composite = jax.tree.map(_reverse_cumsum, link_inertias(arm, theta, tool))
    moment = jax.vmap(composite.apply, in_axes=1, out_axes=1)(s).reshape(-1, 6)  # I^c_k(a) S_a
    cross = moment @ s.reshape(-1, 6).T  # [a, b] = S_b^T I^c_k(a) S_a, exact where a >= b
    return jnp.tril(cross) + jnp.tril(cross, -1).T


def _link_velocities(s: jax.Array, theta_dot: jax.Array):
    """Spatial velocity of every link (N, 6) and of the frame between t2_j and t1_j (N, 6)."""
    rate = jnp.reshape(theta_dot, (-1, 2))
    joint_vel = s[:, 0] * rate[:, :1] + s[:, 1] * rate[:, 1:]  # (N, 6)
    vel = jnp.cumsum(joint_vel, axis=0)
    parent = vel - joint_vel
    middle = parent + s[:, 1] * rate[:, 1:]  # after t2_j (first in the chain), before t1_j
    return vel, parent, middle


def inverse_dynamics(
    arm: Arm, theta: jax.Array, theta_dot: jax.Array, theta_dd: jax.Array, tool: bool = False
) -> jax.Array:
    """(2N,) joint forces of Eq. 28 [N m]: `inverse_dynamics_and_energy` without the energy."""
    return inverse_dynamics_and_energy(arm, theta, theta_dot, theta_dd, tool)[0]


def inverse_dynamics_and_energy(
    arm: Arm, theta: jax.Array, theta_dot: jax.Array, theta_dd: jax.Array, tool: bool = False
) -> tuple[jax.Array, jax.Array]:
    """(2N,) joint forces ``M(theta) theta_dd + c(theta, theta_dot) + g(theta)`` of Eq. 28 [N m]
    in one recursive Newton-Euler pass, without forming M.

    Link velocities ``V_k = sum_(j <= k) S_j theta_dot_j``, accelerations ``A_k = [0; -g] +
    sum_(j <= k) (S_j theta_dd_j + (V_parent x S_j) theta_dot_j)``, link forces ``f_k = I_k A_k
    + V_k x* I_k V_k``, and ``tau_a = S_a^T sum_(k >= k(a)) f_k``. Each axis turns with the
    frame that carries it: t2_j with link j-1, t1_j with the frame after t2_j. Also the
    kinetic energy ``sum_k 0.5 V_k^T I_k V_k`` [J] (`kinetic_energy`) from the same V_k and
    I_k V_k."""
    s = motion_subspaces(arm, theta)
    rate = jnp.reshape(theta_dot, (-1, 2))
    accel = jnp.reshape(theta_dd, (-1, 2))
    vel, parent, middle = _link_velocities(s, theta_dot)
    axis_rate = _motion_cross(middle, s[:, 0]) * rate[:, :1]  # t1_j
    axis_rate = axis_rate + _motion_cross(parent, s[:, 1]) * rate[:, 1:]  # t2_j
    axis_rate = axis_rate + s[:, 0] * accel[:, :1] + s[:, 1] * accel[:, 1:]
    base = jnp.concatenate([jnp.zeros(3, theta.dtype), -arm.gravity.astype(theta.dtype)])
    acc = base + jnp.cumsum(axis_rate, axis=0)
    inertia = link_inertias(arm, theta, tool)
    momentum = inertia.apply(vel)
    force = inertia.apply(acc) + _force_cross(vel, momentum)
    transmitted = _reverse_cumsum(force)  # (N, 6)
    energy = 0.5 * jnp.sum(vel * momentum)
    return jnp.sum(s * transmitted[:, None, :], axis=-1).reshape(-1), energy


def bias_forces(arm: Arm, theta: jax.Array, theta_dot: jax.Array, tool: bool = False) -> jax.Array:
    """(2N,) bias forces ``c(theta, theta_dot) + g(theta)`` of Eq. 28, theta ordering [N m]:
    `inverse_dynamics` at theta_dd = 0 (``M theta_dd + bias = tau``, MuJoCo's ``qfrc_bias``)."""
    return inverse_dynamics(arm, theta, theta_dot, jnp.zeros_like(theta_dot), tool)


def kinetic_energy(
    arm: Arm, theta: jax.Array, theta_dot: jax.Array, tool: bool = False
) -> jax.Array:
    """Kinetic energy ``sum_k 0.5 V_k^T I_k V_k`` of the links (and tool) [J]."""
    s = motion_subspaces(arm, theta)
    vel, _, _ = _link_velocities(s, theta_dot)
    inertia = link_inertias(arm, theta, tool)
    return 0.5 * jnp.sum(vel * inertia.apply(vel))


def gravity_potential(arm: Arm, theta: jax.Array, tool: bool = False) -> jax.Array:
    """Gravitational potential ``-sum_k m_k g . c_k`` of the links (and tool) [J]; 0 at g = 0."""
    mass, com, _, _ = _bodies(arm, theta, tool)
    return -jnp.sum(mass * (com @ arm.gravity.astype(theta.dtype)))
