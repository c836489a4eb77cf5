"""End compliance J K_theta^-1 J^T by block elimination over the segments (no 2N x 2N matrix).

Structure of the joint stiffness (Eq. 13-22, `sccm_jax.stiffness`):

    K_theta = B + G^T diag(k) G,    B = blockdiag_s(B_s),  B_s = sum_y F_y H_y + K_c  on segment s

B is block diagonal over the segments (H_y is 2 x 2 block diagonal per joint, the linkage
cables of Eq. 15-16 couple joints of one segment only), and G (W x 2N) is zero where a cable does
not cross a joint: cable y crosses the joints of segments 0 .. s(y). So the coupling between two
segments r != s is the low-rank block ``G_r^T D G_s`` (D = diag(k)), and after the joints of
segment 0 are eliminated the Schur complement has the same form with D replaced by a small dense
matrix:

    K / K_00 = blockdiag_(r > 0)(B_r) + G_r^T D_1 G_r,   D_1 = D - D G_0 K_00^-1 G_0^T D.

Bordering K with J (the quadratic form ``theta^T K theta + 2 w^T J theta``) and eliminating the
segments from the base outwards carries a small core (D: cables still to be crossed, Y: their
coupling to the end wrench w, C: the compliance so far); with ``K_s = B_s + G_s^T D G_s`` (the
segment's block of the current Schur complement), ``L_s L_s^T = K_s`` and
``X = L_s^-1 [D G_s; Y^T G_s + J_s]^T``:

    D <- D - X_u^T X_u,   Y <- Y - X_u^T X_w,   C <- C + X_w^T X_w

and at the end C = J K_theta^-1 J^T. This is the block Cholesky factorization of K_theta (its
diagonal blocks are chol(K_s)), so it is as stable as the dense one, and the buckling verdict is
exact: by Haynsworth's inertia additivity, In(K_theta) = sum_s In(K_s), so K_theta is positive
definite iff every K_s is (Sylvester), which their Cholesky factors decide. Cost: per segment a
(2 n_s x 2 n_s) factorization and products with at most W + 6 columns, against a 2N x 2N
factorization; the core shrinks as cables end (15, 12, 9, 6, 3 cables on the paper arm).

Pure jnp, jit/vmap/grad compatible. The small factorizations use LAPACK (cuSOLVER on a GPU) or,
with ``factor="unrolled"``, a Cholesky written out in jnp (`cholesky`, no library call).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import joint_pairs

# Per-joint trigonometric basis of the crossing geometry, and each crossing term's coefficients
# on it: rows q, q_1, q_2, q_11, q_12, q_22; columns c1, s1, c2, s2, c2c1, c2s1, s2c1, s2s1,
# each coefficient a product of two of (x, y, d) with a sign (see `crossing_terms`).
_TERMS = (
    ("xx", "xd", "yy", "-yd", "-dd", "dx", "-yd", "xy"),
    ("xd", "-xx", "", "", "dx", "dd", "xy", "yd"),
    ("", "", "-yd", "-yy", "-yd", "xy", "dd", "-dx"),
    ("-xx", "-xd", "", "", "dd", "-dx", "yd", "-xy"),
    ("", "", "", "", "xy", "yd", "-xd", "-dd"),
    ("", "", "-yy", "yd", "dd", "-dx", "yd", "-xy"),
)


def crossing_coefficients(arm: Arm) -> jax.Array:
    """(6, W, N, 8) coefficients of q, q_1, q_2, q_11, q_12, q_22 on the per-joint basis [m^2]."""
    r, b = arm.hole_radius, arm.hole_angle
    d = jnp.broadcast_to(arm.disc_offset[None, :], r.shape)
    axis = {"x": r * jnp.cos(b), "y": r * jnp.sin(b), "d": d}
    zero = jnp.zeros_like(r)

    def coef(term: str) -> jax.Array:
        if not term:
            return zero
        sign, (u, v) = (-1.0, term[1:]) if term[0] == "-" else (1.0, term)
        return sign * axis[u] * axis[v]

    return jnp.stack([jnp.stack([coef(t) for t in row], axis=-1) for row in _TERMS])


def joint_basis(arm: Arm, theta: jax.Array) -> jax.Array:
    """(N, 8) per-joint basis c1, s1, c2, s2, c2 c1, c2 s1, s2 c1, s2 s1 of the angles (t1, t2)."""
    t1, t2 = joint_pairs(arm, theta)
    c1, s1, c2, s2 = jnp.cos(t1), jnp.sin(t1), jnp.cos(t2), jnp.sin(t2)
    return jnp.stack([c1, s1, c2, s2, c2 * c1, c2 * s1, s2 * c1, s2 * s1], axis=-1)


class CableGeometry(NamedTuple):
    """Crossing-length derivatives in the form the stiffness needs.

    gradient: G (W, 2N) [m/rad] (Eq. 4-6, theta order; zero where a cable does not cross);
    weighted_hessian: ``sum_y F_y H_y`` as per-joint (N, 2, 2) blocks [N m/rad] (Eq. 21).
    """

    gradient: jax.Array
    weighted_hessian: jax.Array


def cable_geometry(arm: Arm, theta: jax.Array, force: jax.Array) -> CableGeometry:
    """G and ``sum_y F_y H_y`` in closed form (Eq. 1-2, 4-6, 21), force F (W,) [N].

    With the distal hole h = (x, y, d) and the proximal one p = (x, y, -d) of a crossing
    (x = r cos b, y = r sin b): ``l^2 = 2 (r^2 + d^2) - 2 q``, ``q = p . Rx(t2) Ry(t1) h``, so

        l_i = -q_i / l,    l_ij = -(q_ij + l_i l_j) / l.

    q and its derivatives are linear in the per-joint basis (`joint_basis`: products of
    cos / sin of t1, t2) with per-crossing coefficients (`crossing_coefficients`): one small
    product per joint and no trigonometric function per crossing. Same values as
    `kinematics.cable_jacobian` / `crossing_hessians` (nested autodiff of Eq. 1), to rounding.
    """
    coef = crossing_coefficients(arm)
    q, q1, q2, q11, q12, q22 = jnp.einsum("qwnk,nk->qwn", coef, joint_basis(arm, theta))
    r2 = arm.hole_radius**2 + arm.disc_offset[None, :] ** 2
    mask = arm.crossing_mask
    inv = jnp.where(mask, jax.lax.rsqrt(jnp.where(mask, 2.0 * (r2 - q), 1.0)), 0.0)
    l1, l2 = -q1 * inv, -q2 * inv
    f = force[:, None] * inv
    h11 = -jnp.sum(f * (q11 + l1 * l1), axis=0)
    h12 = -jnp.sum(f * (q12 + l1 * l2), axis=0)
    h22 = -jnp.sum(f * (q22 + l2 * l2), axis=0)
    gradient = jnp.stack([l1, l2], axis=-1).reshape(arm.n_cables, 2 * arm.n_joints)
    blocks = jnp.stack([jnp.stack([h11, h12], -1), jnp.stack([h12, h22], -1)], -2)
    return CableGeometry(gradient, blocks)


def cholesky(a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Lower Cholesky factor L (n, n) of a small symmetric matrix, and whether it is PD.

    Right-looking, one column per step, in plain jnp (no LAPACK call: under vmap it becomes
    elementwise work over the batch). Where a pivot is <= 0 (not positive definite) the flag is
    False and the factor is not meaningful (the pivot is replaced by 1 to keep it finite).
    """
    n = a.shape[-1]
    cols = []
    pd = jnp.asarray(True)
    for j in range(n):
        pivot = a[j, j]
        pd = pd & (pivot > 0)
        root = jnp.sqrt(jnp.where(pivot > 0, pivot, 1.0))
        col = a[:, j] / root
        col = jnp.where(jnp.arange(n) >= j, col, 0.0)
        cols.append(col)
        a = a - jnp.outer(col, col)
    return jnp.stack(cols, axis=1), pd


def forward_substitution(chol: jax.Array, b: jax.Array) -> jax.Array:
    """X = L^-1 B for lower-triangular L (n, n) and B (n, m), row by row in plain jnp."""
    rows = []
    for i in range(chol.shape[0]):
        acc = b[i]
        for k, row in enumerate(rows):
            acc = acc - chol[i, k] * row
        rows.append(acc / chol[i, i])
    return jnp.stack(rows, axis=0)


def segment_plan(arm: Arm) -> list[tuple[slice, np.ndarray, np.ndarray]]:
    """Static elimination plan, base outwards: per segment (theta slice, cables crossing it,
    their positions in the previous core's cable list)."""
    start = arm.segment_start
    last = np.asarray(arm.cable_segment)
    plan, core = [], np.arange(arm.n_cables)
    for s in range(arm.n_segments):
        cables = np.nonzero(last >= s)[0]
        plan.append((slice(2 * start[s], 2 * start[s + 1]), cables, np.searchsorted(core, cables)))
        core = cables
    return plan


def _lapack_factor(a: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    chol = linalg.cholesky(a)
    ok = jnp.all(jnp.isfinite(chol)) & jnp.all(jnp.diagonal(chol) > 0)
    return linalg.solve_triangular(chol, b, lower=True), ok


def _unrolled_factor(a: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    chol, ok = cholesky(a)
    return forward_substitution(chol, b), ok


FACTORS = {"lapack": _lapack_factor, "unrolled": _unrolled_factor}


def factor_solve(a: jax.Array, b: jax.Array, factor: str = "lapack"):
    """``(L^-1 B, a is PD)`` with ``L L^T = a`` for a small symmetric a.

    factor: "lapack" (default: `model.linalg` cholesky + solve_triangular, i.e. LAPACK on the CPU,
    cuSOLVER / cuBLAS on a GPU; the faster one on the CPU at batches of 1024 and more, measured
    in benchmarks/stiffness.py) or "unrolled" (`cholesky` / `forward_substitution`: elementwise
    work over a batch, no library call; a candidate for GPUs, not yet measured there).
    """
    return FACTORS[factor](a, b)


def block_compliance(
    arm: Arm,
    segment_blocks: list[jax.Array],
    cable_jacobian: jax.Array,
    cable_stiffness: jax.Array,
    rows: jax.Array,
    factor: str = "lapack",
) -> tuple[jax.Array, jax.Array]:
    """(C = R K_theta^-1 R^T (m, m), positive_definite) by the segment elimination above.

    segment_blocks: per segment the (2 n_s, 2 n_s) block B_s = active + K_c [N m/rad];
    cable_jacobian: G (W, 2N) [m/rad]; cable_stiffness: k (W,) [N/m]; rows: R (m, 2N), the end
    Jacobian J (m = 6) or J with more rows (e.g. [J; G]). factor: see `factor_solve`.
    Units of C as `stiffness.end_compliance`. C is not meaningful where the flag is False.
    """
    dt = rows.dtype
    m = rows.shape[0]
    core_d = jnp.diag(cable_stiffness).astype(dt)
    core_y = jnp.zeros((arm.n_cables, m), dt)
    comp = jnp.zeros((m, m), dt)
    pd = jnp.asarray(True)
    for (sl, cables, pos), block in zip(segment_plan(arm), segment_blocks, strict=True):
        d = core_d[pos[:, None], pos[None, :]]
        y = core_y[pos]
        g = cable_jacobian[cables, sl]  # (c, 2 n_s)
        dg = d @ g
        k_s = block + g.T @ dg
        rhs = jnp.concatenate([dg, y.T @ g + rows[:, sl]], axis=0)  # (c + m, 2 n_s)
        x, ok = factor_solve(0.5 * (k_s + k_s.T), rhs.T, factor)  # (2 n_s, c + m)
        pd = pd & ok
        xu, xw = x[:, : len(cables)], x[:, len(cables) :]
        core_d, core_y, comp = d - xu.T @ xu, y - xu.T @ xw, comp + xw.T @ xw
    return 0.5 * (comp + comp.T), pd
