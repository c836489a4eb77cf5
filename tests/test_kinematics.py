import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sccm_jax as sj
from sccm_jax.model import kinematics as kin
from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG


def eq2_length(t1, t2, r, b, d):
    """Paper Eq. 1-2 written out by hand."""
    s1, c1, s2, c2, sb, cb = np.sin(t1), np.cos(t1), np.sin(t2), np.cos(t2), np.sin(b), np.cos(b)
    a = d * s1 + r * c1 * cb - r * cb
    bb = r * cb * s1 * s2 + r * c2 * sb - d * c1 * s2 - r * sb
    c = r * s2 * sb - r * cb * c2 * s1 + d * c1 * c2 + d
    return np.sqrt(a**2 + bb**2 + c**2)


def test_crossing_length_equals_eq2(rng):
    t1, t2 = rng.uniform(-0.6, 0.6, (2, 200))
    r, b, d = (
        rng.uniform(0.005, 0.03, 200),
        rng.uniform(-np.pi, np.pi, 200),
        rng.uniform(0.002, 0.01, 200),
    )
    np.testing.assert_allclose(
        kin.crossing_length(t1, t2, r, b, d), eq2_length(t1, t2, r, b, d), rtol=1e-13
    )


def test_cable_lengths_sum_eq2_over_crossed_joints(paper_arm, rng):
    arm = paper_arm
    theta = rng.uniform(-0.2, 0.2, 2 * arm.n_joints)
    t = theta.reshape(-1, 2)
    r, b, d = np.asarray(arm.hole_radius), np.asarray(arm.hole_angle), np.asarray(arm.disc_offset)
    expect = [
        sum(
            eq2_length(t[j, 0], t[j, 1], r[y, j], b[y, j], d[j])
            for j in range(arm.cable_last_joint[y] + 1)
        )
        for y in range(arm.n_cables)
    ]
    np.testing.assert_allclose(sj.cable_lengths(arm, jnp.asarray(theta)), expect, rtol=1e-13)


def test_lengths_at_zero_are_2d_times_joints_crossed(paper_arm):
    lengths = sj.cable_lengths(paper_arm, jnp.zeros(60))
    crossed = np.asarray(paper_arm.cable_last_joint) + 1
    np.testing.assert_allclose(lengths, 2 * 0.006 * crossed, rtol=1e-14)
    np.testing.assert_array_equal(crossed, np.repeat([6, 12, 18, 24, 30], 3))


def central_fd(f, x, h=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def test_cable_jacobian_matches_finite_differences(paper_arm, rng):
    theta = rng.uniform(-0.3, 0.3, 60)
    g = sj.cable_jacobian(paper_arm, jnp.asarray(theta))
    g_fd = central_fd(lambda t: sj.cable_lengths(paper_arm, jnp.asarray(t)), theta)
    np.testing.assert_allclose(g, g_fd, atol=1e-9)
    # block structure of Eq. 6: cable y has no sensitivity to joints past its anchor
    assert np.all(np.asarray(g).reshape(15, 30, 2)[~paper_arm.crossing_mask] == 0)


def test_crossing_hessians_match_finite_differences_of_gradient(paper_arm, rng):
    theta = rng.uniform(-0.3, 0.3, 60)
    h = np.asarray(kin.crossing_hessians(paper_arm, jnp.asarray(theta)))

    def g(t):  # (W, N, 2)
        return kin.crossing_gradients(paper_arm, jnp.asarray(t))

    fd = central_fd(g, theta, h=1e-5).reshape(15, 30, 2, 30, 2)
    fd_blocks = np.stack([fd[:, j, :, j, :] for j in range(30)], axis=1)
    np.testing.assert_allclose(h, fd_blocks, atol=1e-7)


def test_end_jacobian_matches_finite_differences(paper_arm, rng):
    theta = rng.uniform(-0.3, 0.3, 60)
    jac = np.asarray(sj.end_jacobian(paper_arm, jnp.asarray(theta)))
    lin_fd = central_fd(lambda t: sj.end_pose(paper_arm, jnp.asarray(t))[0], theta)
    np.testing.assert_allclose(jac[:3], lin_fd, atol=1e-8)
    h = 1e-6
    r0 = np.asarray(sj.end_pose(paper_arm, jnp.asarray(theta))[1])
    for i in range(0, 60, 7):
        e = np.zeros(60)
        e[i] = h
        rp = np.asarray(sj.end_pose(paper_arm, jnp.asarray(theta + e))[1])
        rm = np.asarray(sj.end_pose(paper_arm, jnp.asarray(theta - e))[1])
        w = (rp - rm) / (2 * h) @ r0.T  # skew(omega)
        np.testing.assert_allclose(jac[3:, i], [w[2, 1], w[0, 2], w[1, 0]], atol=1e-8)


def test_frames_follow_spec_convention(paper_arm, rng):
    theta = rng.uniform(-0.3, 0.3, 60)
    pos, rot = sj.link_frames(paper_arm, jnp.asarray(theta))
    R, P = np.eye(3), np.zeros(3)
    a = np.asarray(paper_arm.link_length)
    for j in range(30):
        R = R @ np.asarray(kin.rot_x(theta[2 * j + 1])) @ np.asarray(kin.rot_y(theta[2 * j]))
        np.testing.assert_allclose(rot[j], R, atol=1e-13)
        np.testing.assert_allclose(pos[j], P, atol=1e-13)
        P = P + R @ np.array([0, 0, a[j]])
    np.testing.assert_allclose(pos[-1], P, atol=1e-13)
    straight, _ = sj.end_pose(paper_arm, jnp.zeros(60))
    np.testing.assert_allclose(straight, [0, 0, 3 * 6 * 0.085 + 2 * 6 * 0.1], atol=1e-14)


def test_joint_angles_and_inverse(paper_arm, rng):
    seg = np.deg2rad(CONFIGURATION_EQ33_DEG)
    theta = np.asarray(sj.joint_angles(paper_arm, seg))
    np.testing.assert_allclose(theta[0::2][:6], seg[0, 0] / 6)
    np.testing.assert_allclose(theta[1::2][24:], seg[4, 1] / 6)
    np.testing.assert_allclose(sj.segment_angles(paper_arm, theta), seg, atol=1e-15)
    # least squares: for non-synchronous theta, joint_angles(segment_angles(.)) is the projection
    noisy = theta + rng.normal(0, 0.01, 60)
    proj = np.asarray(sj.joint_angles(paper_arm, sj.segment_angles(paper_arm, noisy)))
    resid = noisy - proj
    for s in range(5):
        np.testing.assert_allclose(resid.reshape(30, 2)[6 * s : 6 * s + 6].sum(0), 0, atol=1e-14)


def test_jit_and_vmap_over_configurations_equal_loop(paper_arm, rng):
    thetas = rng.uniform(-0.3, 0.3, (5, 60))
    for fn in (sj.cable_lengths, sj.cable_jacobian, sj.end_jacobian):
        batched = jax.jit(jax.vmap(fn, in_axes=(None, 0)))(paper_arm, jnp.asarray(thetas))
        loop = np.stack([np.asarray(fn(paper_arm, jnp.asarray(t))) for t in thetas])
        np.testing.assert_allclose(batched, loop, rtol=1e-12, atol=1e-15)


def test_vmap_over_arm_parameter_equals_loop(paper_arm, rng):
    theta = jnp.asarray(rng.uniform(-0.3, 0.3, 60))
    scales = jnp.array([0.5, 1.0, 1.7])

    def lengths(scale):
        arm = paper_arm.replace(disc_offset=paper_arm.disc_offset * scale)
        return sj.cable_lengths(arm, theta)

    batched = jax.jit(jax.vmap(lengths))(scales)
    loop = np.stack([np.asarray(lengths(s)) for s in scales])
    np.testing.assert_allclose(batched, loop, rtol=1e-13)
    # the arm itself is a pytree: vmap over a stacked batch of arms
    arms = jax.tree.map(
        lambda *xs: jnp.stack(xs),
        *[paper_arm.replace(disc_offset=paper_arm.disc_offset * s) for s in scales],
    )
    np.testing.assert_allclose(
        jax.vmap(sj.cable_lengths, in_axes=(0, None))(arms, theta), loop, rtol=1e-13
    )


def test_grad_through_arm_parameters(paper_arm, rng):
    theta = jnp.asarray(rng.uniform(-0.3, 0.3, 60))

    def tip_x(link_length):
        return sj.end_pose(paper_arm.replace(link_length=link_length), theta)[0][0]

    g = jax.grad(tip_x)(paper_arm.link_length)
    g_fd = central_fd(lambda a: tip_x(jnp.asarray(a)), np.asarray(paper_arm.link_length))
    np.testing.assert_allclose(g, g_fd, atol=1e-9)


@pytest.mark.parametrize("n_seg,n_j,n_w", [(1, 3, 3), (3, 4, 4)])
def test_other_arm_shapes(n_seg, n_j, n_w):
    from tests.conftest import small_dict

    d = small_dict(n_seg, n_j)
    d["structure"]["cables_per_segment"] = [n_w] * n_seg
    arm = sj.arm_from_dict(d)
    assert arm.n_joints == n_seg * n_j and arm.n_cables == n_seg * n_w
    theta = jnp.zeros(2 * arm.n_joints)
    assert sj.cable_jacobian(arm, theta).shape == (n_seg * n_w, 2 * n_seg * n_j)
    # w cables evenly spaced: at theta = 0 the bending moments of equal tensions cancel
    np.testing.assert_allclose(sj.cable_jacobian(arm, theta).sum(0), 0, atol=1e-15)


def test_per_joint_jvp_matches_plain_autodiff(small_arm, rng):
    """The local JVP of `per_joint` (2 seeded passes, then multiply-adds) gives the same first
    and second derivatives as plain autodiff of the same function, in the angles and in the arm
    leaves (hole radii), for the crossing lengths and for the friction wrap angles."""
    from sccm_jax.model import friction

    arm = small_arm  # the same per-joint code as the paper arm, at a fraction of the compile
    theta = jnp.asarray(rng.uniform(-0.2, 0.2, 2 * arm.n_joints))

    def lengths(fn, th, radius):
        t1, t2 = kin.joint_pairs(arm, th)
        return fn(t1[None], t2[None], radius, arm.hole_angle, arm.disc_offset[None])

    plain, local = kin.crossing_length, kin.per_joint(kin.crossing_length)
    jac = [jax.jacfwd(lengths, 1)(f, theta, arm.hole_radius) for f in (plain, local)]
    np.testing.assert_allclose(jac[1], jac[0], rtol=1e-12, atol=1e-15)
    rev = jax.jacrev(lengths, 1)(local, theta, arm.hole_radius)
    np.testing.assert_allclose(rev, jac[0], rtol=1e-12, atol=1e-15)

    def energy(fn, th, radius):  # a scalar mixing joints, for second derivatives
        return jnp.sum(jnp.sin(3.0 * lengths(fn, th, radius)).sum(0) * jnp.arange(arm.n_joints))

    hess = [jax.hessian(energy, 1)(f, theta, arm.hole_radius) for f in (plain, local)]
    np.testing.assert_allclose(hess[1], hess[0], rtol=1e-10, atol=1e-12)
    mixed = [jax.jacfwd(jax.grad(energy, 1), 2)(f, theta, arm.hole_radius) for f in (plain, local)]
    np.testing.assert_allclose(mixed[1], mixed[0], rtol=1e-10, atol=1e-12)

    # the wrap angles: against central differences of the same function
    jw = jax.jacfwd(lambda th: friction.hole_wrap_angles(arm, th))(theta)
    step = 1e-6
    for i in (0, 1, arm.n_joints + 1, 2 * arm.n_joints - 1):
        e = jnp.zeros_like(theta).at[i].set(step)
        fd = (
            friction.hole_wrap_angles(arm, theta + e) - friction.hole_wrap_angles(arm, theta - e)
        ) / (2 * step)
        np.testing.assert_allclose(jw[..., i], fd, atol=1e-8)


def test_direct_per_joint_derivatives_equal_the_jacobian_blocks(small_arm, rng):
    """`crossing_lengths_and_gradients` and `friction.hole_wrap_angle_derivatives` (the
    `per_joint(...).derivatives` passes of the closed-form force Jacobian) give the own-joint
    blocks of `jax.jacfwd` of the plain functions, and zero is all the rest holds."""
    from sccm_jax.model import friction

    arm = small_arm
    theta = jnp.asarray(rng.uniform(-0.2, 0.2, 2 * arm.n_joints))
    n = arm.n_joints
    own = np.arange(n)
    length, grad = kin.crossing_lengths_and_gradients(arm, theta)
    np.testing.assert_array_equal(length, kin.crossing_lengths(arm, theta))
    jl = np.array(jax.jacfwd(lambda th: kin.crossing_lengths(arm, th))(theta)).reshape(
        arm.n_cables, n, n, 2
    )
    np.testing.assert_allclose(grad, jl[:, own, own], rtol=1e-12, atol=1e-15)
    jl[:, own, own] = 0.0
    assert np.all(jl == 0.0)

    wrap, dwrap = friction.hole_wrap_angle_derivatives(arm, theta)
    np.testing.assert_array_equal(wrap, friction.hole_wrap_angles(arm, theta))
    jw = np.array(jax.jacfwd(lambda th: friction.hole_wrap_angles(arm, th))(theta)).reshape(
        arm.n_cables, n, 2, n, 2
    )
    np.testing.assert_allclose(dwrap, jw[:, own, :, own].transpose(1, 0, 2, 3), atol=1e-13)
    assert np.abs(dwrap).max() > 0.1  # the wrap angles do move with their joint
    jw[:, own, :, own] = 0.0
    assert np.all(jw == 0.0)


def test_prefix_products_every_formulation_equals_the_loop(paper_arm, rng):
    """The GPU's doubling steps (`kinematics._doubling`, not run on the CPU by `link_frames`)
    and the CPU's associative scan both give R_j = L_0 ... L_j, and `small_matmul` is `@`."""
    theta = jnp.asarray(rng.uniform(-0.3, 0.3, 2 * paper_arm.n_joints))
    t1, t2 = kin.joint_pairs(paper_arm, theta)
    local = jax.vmap(lambda a, b: kin.rot_x(b) @ kin.rot_y(a))(t1, t2)
    loop = [local[0]]
    for m in local[1:]:
        loop.append(loop[-1] @ m)
    loop = jnp.stack(loop)
    for n in (1, 2, 5, paper_arm.n_joints):  # powers of two and not
        np.testing.assert_allclose(kin._doubling(local[:n]), loop[:n], rtol=0, atol=1e-14)
    np.testing.assert_allclose(kin.prefix_products(local), loop, rtol=0, atol=1e-14)
    np.testing.assert_allclose(kin.link_frames(paper_arm, theta)[1], loop, rtol=0, atol=1e-14)
    # derivatives and vmap through the barriers, as on the GPU
    scan = lambda m: jax.lax.associative_scan(jnp.matmul, m)  # noqa: E731
    w = jnp.asarray(rng.normal(size=local.shape))
    grad_doubling = jax.grad(lambda m: jnp.sum(w * kin._doubling(m)))(local)
    grad_scan = jax.grad(lambda m: jnp.sum(w * scan(m)))(local)
    np.testing.assert_allclose(grad_doubling, grad_scan, rtol=0, atol=1e-13)
    stacked = jnp.stack([local, local[::-1]])
    batched = jax.vmap(kin._doubling)(stacked)
    np.testing.assert_allclose(batched, jax.vmap(scan)(stacked), rtol=0, atol=1e-14)
    a, b = jnp.asarray(rng.normal(size=(4, 3, 2))), jnp.asarray(rng.normal(size=(4, 2, 5)))
    np.testing.assert_allclose(kin.small_matmul(a, b), a @ b, rtol=1e-14, atol=1e-14)
