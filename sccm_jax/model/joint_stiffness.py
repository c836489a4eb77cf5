"""Joint stiffness (paper Sec. 3, Eq. 13-22) and the tension at which it buckles the arm.

Joint space (Eq. 21-22, spec): with F_y the driving-cable tensions [N], H_y the exact Hessian of
cable y's length in theta [m/rad^2], G the cable Jacobian (W, 2N) [m/rad], k the axial cable
stiffnesses [N/m] and K_c the linkage-cable stiffness [N m/rad],

    K_theta = sum_y F_y H_y  +  (G^T diag(k) G + K_c)      [N m/rad]
              active part       passive part

Where K_theta is not positive definite the arm has buckled under its cable tension;
`critical_tension` gives the tension scale at which this happens. The end stiffness built on
K_theta: `sccm_jax.model.stiffness` (which re-exports this module's names).

Everything is pure, jit/vmap/grad compatible, float64, SI units.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm, driving_cable_stiffness, linkage_stiffness
from sccm_jax.model.checks import check_theta
from sccm_jax.model.kinematics import cable_jacobian, crossing_hessians


def _is_traced(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def driving_tension(arm: Arm, tension, name: str = "tension") -> jax.Array:
    """(W,) driving-cable tensions F_y [N] from a scalar (every cable) or a (W,) array.

    InputError naming `name` on a wrong shape, or (when the value is concrete) on negative or
    non-finite entries: a cable can only pull.
    """
    tension = jnp.asarray(tension)
    if not jnp.issubdtype(tension.dtype, jnp.floating):
        tension = tension.astype(jnp.float64)
    if tension.shape not in ((), (arm.n_cables,)):
        raise InputError(
            name, f"must be a scalar or have shape ({arm.n_cables},), got {tension.shape}"
        )
    if not _is_traced(tension):
        if not np.all(np.isfinite(np.asarray(tension))):
            raise InputError(name, "must be finite")
        if np.any(np.asarray(tension) < 0):
            raise InputError(name, f"cables can only pull: got negative entries {tension}")
    return jnp.broadcast_to(tension, (arm.n_cables,))


class JointStiffness(NamedTuple):
    """K_theta of Eq. 22 split as the paper does [N m/rad], each (2N, 2N).

    active: ``sum_y F_y H_y`` (tension-dependent, "joint active stiffness");
    passive: ``G^T diag(k) G + K_c`` (cable elasticity, "joint passive stiffness").
    """

    active: jax.Array
    passive: jax.Array

    @property
    def total(self) -> jax.Array:
        return self.active + self.passive


def linkage_stiffness_matrix(arm: Arm) -> jax.Array:
    """(2N, 2N) K_c of Eq. 13-16 [N m/rad], assembled from the routing.

    Each coupled pair (j, j + 1) of `arm.linkage_pairs` adds the energy
    ``0.5 k_c (t_j - t_(j+1))^2`` per direction, with ``k_c = linkage_stiffness(arm)[j]``
    (Eq. 13: t1 pairs, short cables; Eq. 14: t2 pairs, long cables). Within a segment and a
    direction this is the path-graph Laplacian; its null space is the synchronous rotation.
    """
    n2 = 2 * arm.n_joints
    pairs = arm.linkage_pairs
    if pairs.size == 0:
        return jnp.zeros((n2, n2))
    k = linkage_stiffness(arm)[pairs[:, 0]]  # (P, 2)
    a = (2 * pairs[:, :1] + np.arange(2)).reshape(-1)  # theta index of joint j, t1 then t2
    b = a + 2  # same direction at joint j + 1
    kv = k.reshape(-1)
    rows = np.concatenate([a, b, a, b])
    cols = np.concatenate([a, b, b, a])
    vals = jnp.concatenate([kv, kv, -kv, -kv])
    return jnp.zeros((n2, n2), dtype=kv.dtype).at[rows, cols].add(vals)


def _block_diagonal(blocks: jax.Array) -> jax.Array:
    """(N, 2, 2) -> (2N, 2N) block-diagonal matrix."""
    n = blocks.shape[0]
    eye = jnp.eye(n, dtype=blocks.dtype)
    return jnp.einsum("nij,nm->nimj", blocks, eye).reshape(2 * n, 2 * n)


def active_stiffness(arm: Arm, theta, tension) -> jax.Array:
    """(2N, 2N) ``sum_y F_y H_y`` of Eq. 21 [N m/rad]: the tension acting on the cable curvature.

    H_y = d^2 l_y / d theta^2 is block diagonal (a cable length is a sum of per-joint terms), so
    the sum is assembled from `kinematics.crossing_hessians` (W, N, 2, 2) without a dense
    W x 2N x 2N tensor. For a straight cable between holes symmetric about the pin the diagonal
    entries are negative (-d/2 at theta = 0): tension softens the arm.
    """
    theta = check_theta(arm, theta)
    force = driving_tension(arm, tension)
    blocks = jnp.einsum("w,wnij->nij", force, crossing_hessians(arm, theta))
    return _block_diagonal(blocks)


def passive_stiffness(arm: Arm, theta) -> jax.Array:
    """(2N, 2N) ``G^T diag(k) G + K_c`` of Eq. 21-22 [N m/rad] (cable elasticity only)."""
    theta = check_theta(arm, theta)
    g = cable_jacobian(arm, theta)
    k = driving_cable_stiffness(arm)
    return g.T @ (k[:, None] * g) + linkage_stiffness_matrix(arm)


def joint_stiffness_parts(arm: Arm, theta, tension) -> JointStiffness:
    """K_theta of Eq. 22 as (active, passive) parts; ``.total`` is their sum [N m/rad]."""
    return JointStiffness(active_stiffness(arm, theta, tension), passive_stiffness(arm, theta))


def joint_stiffness(arm: Arm, theta, tension) -> jax.Array:
    """(2N, 2N) joint stiffness K_theta = sum_y F_y H_y + G^T diag(k) G + K_c (Eq. 22) [N m/rad].

    tension: scalar (the same tension in every driving cable) or (W,) [N].
    """
    return joint_stiffness_parts(arm, theta, tension).total


def segment_blocks(arm: Arm, weighted_hessian: jax.Array) -> list[jax.Array]:
    """Per segment the block ``B_s = sum_y F_y H_y + K_c`` (2 n_s, 2 n_s) of K_theta - G^T k G."""
    kc = linkage_stiffness_matrix(arm)
    out = []
    for s in range(arm.n_segments):
        a, b = arm.segment_start[s], arm.segment_start[s + 1]
        out.append(_block_diagonal(weighted_hessian[a:b]) + kc[2 * a : 2 * b, 2 * a : 2 * b])
    return out


def critical_tension(arm: Arm, theta, direction=1.0) -> jax.Array:
    """Smallest scale s >= 0 at which ``K_passive + s K_active(direction)`` stops being PD [-].

    direction: tension pattern, scalar (all cables equal) or (W,) [N]; with a scalar 1 the result
    is the critical tension of every cable [N]. Generalized eigenproblem: with K_passive = L L^T
    and mu_min the smallest eigenvalue of ``L^-1 K_active L^-T``, s = -1 / mu_min if mu_min < 0,
    else inf (tension never buckles the arm in this pattern); 0 if K_passive itself is not PD.
    """
    theta = check_theta(arm, theta)
    parts = joint_stiffness_parts(arm, theta, driving_tension(arm, direction, "direction"))
    chol = linalg.cholesky(parts.passive)
    pd = jnp.all(jnp.isfinite(chol)) & jnp.all(jnp.diagonal(chol) > 0)
    chol = jnp.where(pd, chol, jnp.eye(chol.shape[0], dtype=chol.dtype))
    x = linalg.solve_triangular(chol, parts.active, lower=True)
    reduced = linalg.solve_triangular(chol, x.T, lower=True)
    mu_min = linalg.eigvalsh(0.5 * (reduced + reduced.T))[0]
    scale = jnp.where(mu_min < 0, -1.0 / jnp.where(mu_min < 0, mu_min, -1.0), jnp.inf)
    return jnp.where(pd, scale, 0.0)
