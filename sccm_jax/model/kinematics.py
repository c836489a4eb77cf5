"""Kinematics (paper Sec. 2): driving space <-> joint space <-> task space.

All functions are pure, jit/vmap/grad compatible, float64, SI units (m, rad). The public ones
check their angles (`checks`: shape, and finiteness when concrete, as InputError).

Frames (spec): world = base; at theta = 0 the backbone lies along +z with P_0 at the origin;
``R_j = R_(j-1) Rx(t2_j) Ry(t1_j)``, ``P_(j+1) = P_j + R_j [0, 0, a_j]``; the end frame is
(P_N, R_(N-1)).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero

from sccm_jax.model.arm import Arm
from sccm_jax.model.checks import check_theta, vector


def small_matmul(a: jax.Array, b: jax.Array) -> jax.Array:
    """``a @ b`` of small matrices (..., n, k) and (..., k, m) (leading axes broadcast) as
    products and a sum over k: XLA fuses it with its neighbours, where a dot of 3 x 3 matrices
    becomes a GEMM kernel of its own (about 40 us for 1024 x 30 of them on an H100,
    docs/performance.md section 12)."""
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def prefix_products(local: jax.Array) -> jax.Array:
    """``R_j = L_0 L_1 ... L_j`` of (N, 3, 3) matrices, log2 N deep. On the CPU
    `lax.associative_scan` of `jnp.matmul` (fastest there: 3.3 against 11.5 ms at batch 1024,
    `benchmarks/prefix_products.py`); elsewhere `_doubling`, where the scan's 3 x 3 dots are
    one GEMM kernel each (docs/performance.md section 12)."""
    return jax.lax.platform_dependent(
        local, cpu=lambda m: jax.lax.associative_scan(jnp.matmul, m), default=_doubling
    )


def _doubling(local: jax.Array) -> jax.Array:
    """`prefix_products` in ceil(log2 N) doubling steps (Hillis-Steele: ``R_j <- R_(j - d)
    R_j`` for d = 1, 2, 4, ...), each step one `small_matmul` behind an optimization barrier:
    fused across the steps, the products of each step would be recomputed in every later one
    (an associative scan of `small_matmul` took minutes to compile for the GPU)."""
    n = local.shape[0]
    out, d = local, 1
    while d < n:
        eye = jnp.broadcast_to(jnp.eye(3, dtype=local.dtype), (d, 3, 3))
        shifted = jnp.concatenate([eye, out[:-d]], axis=0)
        out = jax.lax.optimization_barrier(small_matmul(shifted, out))
        d *= 2
    return out


def rot_x(angle: jax.Array) -> jax.Array:
    """Rotation matrix about x by `angle` [rad]."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rot_y(angle: jax.Array) -> jax.Array:
    """Rotation matrix about y by `angle` [rad]."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def joint_pairs(arm: Arm, theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Split theta (2N,) into (t1, t2), each (N,)."""
    t = jnp.reshape(theta, (arm.n_joints, 2))
    return t[:, 0], t[:, 1]


def per_joint(fn: Callable) -> Callable:
    """``fn(t1, t2, *params)`` with a JVP that exploits locality in the joints.

    Contract: t1, t2 broadcast against every output leaf, and output element ``[..., j]``
    depends on the angles only through ``t1[..., j], t2[..., j]`` (true of every per-crossing
    and per-hole quantity: a crossing piece and its hole angles move with their own joint only).
    Then ``d out / d t1`` is one forward pass seeded with ones, and the JVP of any tangent is
    ``d1 * dt1 + d2 * dt2``: `jax.jacfwd` over all 2N angles (the force Jacobians of Eq. 28)
    costs two passes of `fn` instead of 2N, whatever the number of tangents. Tangents of
    `params` (arm leaves) take the ordinary JVP of `fn`. Same values and derivatives (every
    order) as `fn` itself. ``.derivatives(t1, t2, *params)`` gives ``(out, d out / d t1,
    d out / d t2)`` directly (a closed-form Jacobian's per-joint blocks, without the rule).
    """

    def derivatives(t1, t2, *params):
        """(out, d out / d t1, d out / d t2): one forward pass per angle (no custom rule)."""
        out, d1 = jax.jvp(lambda a: fn(a, t2, *params), (t1,), (jnp.ones_like(t1),))
        d2 = jax.jvp(lambda b: fn(t1, b, *params), (t2,), (jnp.ones_like(t2),))[1]
        return out, d1, d2

    @jax.custom_jvp
    def local(t1, t2, *params):
        return fn(t1, t2, *params)

    def rule(primals, tangents):
        t1, t2, *params = primals
        dt1, dt2, *dparams = tangents
        out, d1, d2 = derivatives(t1, t2, *params)
        tangent = jax.tree.map(jnp.zeros_like, out)
        for d, dt in ((d1, dt1), (d2, dt2)):
            if not isinstance(dt, SymbolicZero):
                tangent = jax.tree.map(lambda acc, x, dt=dt: acc + x * dt, tangent, d)
        if not all(isinstance(dp, SymbolicZero) for dp in dparams):
            dparams = [
                jnp.zeros_like(p) if isinstance(dp, SymbolicZero) else dp
                for p, dp in zip(params, dparams, strict=True)
            ]
            extra = jax.jvp(lambda *p: fn(t1, t2, *p), tuple(params), tuple(dparams))[1]
            tangent = jax.tree.map(jnp.add, tangent, extra)
        return out, tangent

    local.defjvp(rule, symbolic_zeros=True)
    local.derivatives = derivatives
    return local


# ------------------------------------------------------------------------------------------
# Driving space <-> joint space (Eq. 1-6)
# ------------------------------------------------------------------------------------------


def crossing_vector(t1, t2, radius, angle, offset):
    """Cable piece across one cross-axis joint, in the proximal frame (Eq. 1).

    ``Rx(t2) Ry(t1) [r cos b, r sin b, d] - [r cos b, r sin b, -d]``, elementwise over broadcast
    inputs; returns a tuple of the three components [m].
    """
    x, y, z = radius * jnp.cos(angle), radius * jnp.sin(angle), offset
    # Ry(t1) then Rx(t2), applied to the distal hole
    c1, s1, c2, s2 = jnp.cos(t1), jnp.sin(t1), jnp.cos(t2), jnp.sin(t2)
    x1, y1, z1 = c1 * x + s1 * z, y, -s1 * x + c1 * z
    x2, y2, z2 = x1, c2 * y1 - s2 * z1, s2 * y1 + c2 * z1
    return x2 - x, y2 - y, z2 + offset


def crossing_length(t1, t2, radius, angle, offset):
    """Length of a cable across one joint, Eq. 1-2: ``(a^2 + b^2 + c^2)^(1/2)`` [m]."""
    a, b, c = crossing_vector(t1, t2, radius, angle, offset)
    return jnp.sqrt(a * a + b * b + c * c)


def _crossing_inputs(arm: Arm, theta: jax.Array):
    t1, t2 = joint_pairs(arm, theta)
    return t1[None, :], t2[None, :], arm.hole_radius, arm.hole_angle, arm.disc_offset[None, :]


_local_crossing_length = per_joint(crossing_length)


def crossing_lengths(arm: Arm, theta: jax.Array) -> jax.Array:
    """(W, N) length of every driving cable across every joint; 0 where it does not cross."""
    theta = check_theta(arm, theta)
    length = _local_crossing_length(*_crossing_inputs(arm, theta))
    return jnp.where(arm.crossing_mask, length, 0.0)


def cable_lengths(arm: Arm, theta: jax.Array) -> jax.Array:
    """(W,) driving-cable lengths: sum of the joint-crossing pieces (Eq. 6 integrated) [m].

    At theta = 0 each equals 2 d times the number of joints crossed; the fixed in-link pieces
    are not included.
    """
    return jnp.sum(crossing_lengths(arm, theta), axis=1)


def _crossing_fn(arm: Arm):
    _, _, r, b, d = _crossing_inputs(arm, jnp.zeros(2 * arm.n_joints))
    return lambda t1, t2: crossing_length(t1, t2, r, b, d)


@per_joint
def _crossing_length_gradient(t1, t2, radius, angle, offset):
    """(l, d l / d t1, d l / d t2) of `crossing_length`, elementwise, by forward mode."""

    def f(a, b):
        return crossing_length(a, b, radius, angle, offset)

    t1, t2 = jnp.broadcast_arrays(t1, t2, radius)[:2]
    one, zero = jnp.ones_like(t1), jnp.zeros_like(t1)
    length, g1 = jax.jvp(f, (t1, t2), (one, zero))
    return length, g1, jax.jvp(f, (t1, t2), (zero, one))[1]


def crossing_lengths_and_gradients(arm: Arm, theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """`crossing_lengths` (W, N) [m] and `crossing_gradients` (W, N, 2) [m/rad] in one pass."""
    theta = check_theta(arm, theta)
    length, g1, g2 = _crossing_length_gradient(*_crossing_inputs(arm, theta))
    mask = arm.crossing_mask
    return jnp.where(mask, length, 0.0), jnp.where(mask[..., None], jnp.stack([g1, g2], -1), 0.0)


def crossing_gradients(arm: Arm, theta: jax.Array) -> jax.Array:
    """(W, N, 2) d l_yj / d (t1_j, t2_j) by forward-mode autodiff (the rows of Eq. 4)."""
    return crossing_lengths_and_gradients(arm, theta)[1]


def crossing_hessians(arm: Arm, theta: jax.Array) -> jax.Array:
    """(W, N, 2, 2) second derivatives of each crossing length in its own joint's angles.

    A cable length is a sum of per-joint terms, so the Hessian H_y of Eq. 21 is block diagonal
    with these 2 x 2 blocks; no dense W x 2N x 2N tensor is formed.
    """
    theta = check_theta(arm, theta)
    t1, t2 = joint_pairs(arm, theta)
    f, shape = _crossing_fn(arm), arm.hole_angle.shape
    x = (jnp.broadcast_to(t1, shape), jnp.broadcast_to(t2, shape))
    one, zero = jnp.ones(shape, t1.dtype), jnp.zeros(shape, t1.dtype)
    dirs = ((one, zero), (zero, one))

    def dfd(u):  # directional derivative along u, as a function of the angles
        return lambda a, b: jax.jvp(f, (a, b), u)[1]

    h = [[jax.jvp(dfd(u), x, v)[1] for v in dirs] for u in dirs]
    h = jnp.stack([jnp.stack(row, axis=-1) for row in h], axis=-2)
    return jnp.where(arm.crossing_mask[..., None, None], h, 0.0)


def cable_jacobian(arm: Arm, theta: jax.Array) -> jax.Array:
    """(W, 2N) G_theta of Eq. 4-6: ``dL/dt = G_theta dtheta/dt`` (autodiff of Eq. 1)."""
    g = crossing_gradients(arm, theta)
    return jnp.reshape(g, (arm.n_cables, 2 * arm.n_joints))


# ------------------------------------------------------------------------------------------
# Joint space -> task space (Eq. 7-10)
# ------------------------------------------------------------------------------------------


def link_frames(arm: Arm, theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Joint centres and link orientations (Eq. 7-9, spec conventions).

    Returns ``positions`` (N + 1, 3) = P_0 .. P_N and ``rotations`` (N, 3, 3) = R_0 .. R_(N-1),
    world frame [m]. ``R_j`` is a prefix product of the joint rotations (`prefix_products`,
    log N depth: compile time barely grows with N, and it runs in parallel on a GPU) and
    ``P_(j+1) = sum_(i <= j) a_i R_i z`` a prefix sum.
    """
    theta = check_theta(arm, theta)
    t1, t2 = joint_pairs(arm, theta)
    rots = prefix_products(small_matmul(jax.vmap(rot_x)(t2), jax.vmap(rot_y)(t1)))
    steps = rots[:, :, 2] * arm.link_length.astype(theta.dtype)[:, None]
    pos = jnp.concatenate([jnp.zeros((1, 3), theta.dtype), jnp.cumsum(steps, axis=0)], axis=0)
    return pos, rots


def end_pose(arm: Arm, theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """End position P_N (3,) [m] and orientation R_(N-1) (3, 3) (Eq. 9)."""
    pos, rot = link_frames(arm, theta)
    return pos[-1], rot[-1]


def joint_axes(arm: Arm, theta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World axis (2N, 3) and pivot (2N, 3) of every joint angle, in theta order.

    ``t2_j`` turns about ``R_(j-1) x``; ``t1_j`` about ``R_(j-1) Rx(t2_j) y``; both pivot at P_j.
    """
    theta = check_theta(arm, theta)
    _, t2 = joint_pairs(arm, theta)
    pos, rots = link_frames(arm, theta)
    prev = jnp.concatenate([jnp.eye(3, dtype=theta.dtype)[None], rots[:-1]], axis=0)
    axis_t2 = prev[:, :, 0]
    axis_t1 = prev[:, :, 1] * jnp.cos(t2)[:, None] + prev[:, :, 2] * jnp.sin(t2)[:, None]
    axes = jnp.stack([axis_t1, axis_t2], axis=1).reshape(-1, 3)
    pivots = jnp.repeat(pos[:-1], 2, axis=0)
    return axes, pivots


def point_jacobian(arm: Arm, theta: jax.Array, point: jax.Array, last_joint: int) -> jax.Array:
    """(6, 2N) geometric Jacobian of a point rigidly attached after joint `last_joint`.

    Rows: linear velocity of the point, then angular velocity of its body, world axes.
    """
    point = vector(point, (3,), "point")
    axes, pivots = joint_axes(arm, theta)
    active = (jnp.arange(2 * arm.n_joints) // 2 <= last_joint)[:, None]
    lin = jnp.where(active, jnp.cross(axes, point[None, :] - pivots), 0.0)
    ang = jnp.where(active, axes, 0.0)
    return jnp.concatenate([lin.T, ang.T], axis=0)


def end_jacobian(arm: Arm, theta: jax.Array) -> jax.Array:
    """(6, 2N) J_theta of Eq. 10: rows [dP_N/dtheta; angular velocity of the end frame]."""
    p_end, _ = end_pose(arm, theta)
    return point_jacobian(arm, theta, p_end, arm.n_joints - 1)


# ------------------------------------------------------------------------------------------
# Segment space <-> joint space (synchronous rotation)
# ------------------------------------------------------------------------------------------


def joint_angles(arm: Arm, seg_angles: jax.Array) -> jax.Array:
    """Segment bending angles (S, 2) [alpha_s, beta_s] -> theta (2N,) (synchronous rotation).

    Each joint of segment s turns ``t1 = alpha_s / n_s``, ``t2 = beta_s / n_s`` [rad].
    """
    seg_angles = vector(seg_angles, (arm.n_segments, 2), "seg_angles")
    n = jnp.asarray(arm.joints_per_segment, dtype=seg_angles.dtype)[:, None]
    per_joint = (seg_angles / n)[arm.joint_segment]
    return jnp.reshape(per_joint, (2 * arm.n_joints,))


def segment_angles(arm: Arm, theta: jax.Array) -> jax.Array:
    """theta (2N,) -> least-squares segment angles (S, 2): ``alpha_s = sum_j t1_j`` over s."""
    theta = check_theta(arm, theta)
    t = jnp.reshape(theta, (arm.n_joints, 2))
    return jax.ops.segment_sum(t, jnp.asarray(arm.joint_segment), num_segments=arm.n_segments)
