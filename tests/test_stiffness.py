"""Stiffness model (Eq. 13-27): independent checks by dense autodiff energies, closed forms,
nonlinear static deflection and finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict

import sccm_jax as sj
from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.model import stiffness as st
from sccm_jax.model.arm import driving_cable_stiffness, linkage_stiffness
from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG

# jit-compiled forms: one compilation each instead of op-by-op dispatch (test time)
joint_stiffness = jax.jit(sj.joint_stiffness)
joint_stiffness_parts = jax.jit(sj.joint_stiffness_parts)
end_stiffness = jax.jit(sj.end_stiffness)
critical_tension = jax.jit(sj.critical_tension)
cartesian_stiffness = jax.jit(sj.cartesian_stiffness)


@pytest.fixture(scope="module")
def eq33(paper_arm):
    return sj.joint_angles(paper_arm, jnp.deg2rad(CONFIGURATION_EQ33_DEG))


def _linkage_energy(arm):
    """0.5 k (t_j - t_(j+1))^2 per coupled pair and direction, written out pair by pair."""
    k = np.asarray(linkage_stiffness(arm))

    def energy(theta):
        e = 0.0
        for i, j in arm.linkage_pairs:
            for c in range(2):
                e = e + 0.5 * k[i, c] * (theta[2 * i + c] - theta[2 * j + c]) ** 2
        return e

    return energy


def _cable_energy(arm, tension, rest):
    """sum F l + 0.5 k (l - l0)^2 over the driving cables [J]."""
    k = driving_cable_stiffness(arm)

    def energy(theta):
        length = sj.cable_lengths(arm, theta)
        return jnp.sum(tension * length + 0.5 * k * (length - rest) ** 2)

    return energy


def test_parts_symmetric_and_consistent(paper_arm, eq33, rng):
    tension = jnp.asarray(rng.uniform(0, 400, paper_arm.n_cables))
    parts = joint_stiffness_parts(paper_arm, eq33, tension)
    total = joint_stiffness(paper_arm, eq33, tension)
    assert total.shape == (60, 60)
    np.testing.assert_allclose(total, parts.active + parts.passive, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(total, total.T, atol=1e-12)
    # scalar tension = the same tension in every cable
    np.testing.assert_allclose(
        joint_stiffness(paper_arm, eq33, 250.0),
        joint_stiffness(paper_arm, eq33, jnp.full(15, 250.0)),
        rtol=0,
        atol=0,
    )


def test_driving_part_is_hessian_of_cable_energy(paper_arm, eq33, rng):
    """sum F H + G^T k G = jax.hessian of sum F l + 0.5 k (l - l0)^2 at l = l0 (dense, 60 x 60)."""
    tension = jnp.asarray(rng.uniform(0, 800, paper_arm.n_cables))
    rest = sj.cable_lengths(paper_arm, eq33)
    dense = jax.jit(jax.hessian(_cable_energy(paper_arm, tension, rest)))(eq33)
    parts = joint_stiffness_parts(paper_arm, eq33, tension)
    driving = parts.active + parts.passive - st.linkage_stiffness_matrix(paper_arm)
    scale = np.abs(dense).max()
    np.testing.assert_allclose(driving, dense, atol=1e-11 * scale, rtol=0)
    # and the linkage part is the Hessian of the pairwise linkage energy
    np.testing.assert_allclose(
        st.linkage_stiffness_matrix(paper_arm),
        jax.jit(jax.hessian(_linkage_energy(paper_arm)))(eq33),
        atol=1e-10,
    )


def test_active_term_softens_closed_form(paper_arm):
    """At theta = 0 a straight cable between holes symmetric about the pin has
    d^2 l / d t^2 = -d / 2 in both directions (l^2 = 2 x^2 (1 - cos t) + 2 d^2 (1 + cos t) - 4 x d
    sin t for one axis): sum_y F H_y = -F d / 2 (number of cables crossing joint j) I."""
    theta = jnp.zeros(60)
    active = st.active_stiffness(paper_arm, theta, 100.0)
    d = np.asarray(paper_arm.disc_offset)
    crossing = paper_arm.crossing_mask.sum(axis=0)
    expected = np.diag(np.repeat(-100.0 * d / 2 * crossing, 2))
    np.testing.assert_allclose(active, expected, atol=1e-12)
    assert expected[0, 0] == pytest.approx(-100 * 0.006 / 2 * 15)


def test_linkage_matrix_eq15_pattern():
    """One 6-joint segment: K_c written out row by row in the spec's reading of Eq. 15 (t1 pairs
    coupled by k_c1 = 2 E A r_theta^2 / l_c1, t2 pairs by k_c2), no coupling across segments."""
    arm = sj.arm_from_dict(small_dict(1, 6), source="one segment")
    k1 = 2 * 206e9 * 5.03e-7 * 0.0065**2 / 0.085
    k2 = 2 * 206e9 * 5.03e-7 * 0.0123**2 / 0.100
    assert k1 == pytest.approx(103.0, abs=0.05) and k2 == pytest.approx(313.5, abs=0.05)
    kc = np.asarray(st.linkage_stiffness_matrix(arm))
    expected = np.zeros((12, 12))
    for c, k in ((0, k1), (1, k2)):  # rows [k, -k], [-k, 2k, -k], ..., [-k, k] per direction
        idx = np.arange(c, 12, 2)
        lap = np.diag([1, 2, 2, 2, 2, 1]) - np.eye(6, k=1) - np.eye(6, k=-1)
        expected[np.ix_(idx, idx)] = k * lap
    np.testing.assert_allclose(kc, expected, rtol=1e-12)
    # null space = synchronous rotation of the segment in each direction
    sync = np.asarray(sj.joint_angles(arm, jnp.array([[0.3, -0.2]])))
    np.testing.assert_allclose(kc @ sync, 0, atol=1e-10)
    # two segments: block diagonal (Eq. 16)
    arm2 = sj.arm_from_dict(small_dict(2, 3), source="two segments")
    kc2 = np.asarray(st.linkage_stiffness_matrix(arm2))
    assert np.all(kc2[:6, 6:] == 0) and np.count_nonzero(kc2[:6, :6]) == 14


def _twist(arm, theta, theta0):
    """[P_N - P_N0; sin-vector of R R0^T]: first order equals [v; omega] dt."""
    p, r = sj.end_pose(arm, theta)
    p0, r0 = sj.end_pose(arm, theta0)
    q = r @ r0.T
    return jnp.concatenate(
        [p - p0, 0.5 * jnp.array([q[2, 1] - q[1, 2], q[0, 2] - q[2, 0], q[1, 0] - q[0, 1]])]
    )


def test_end_compliance_matches_static_deflection(paper_arm, eq33):
    """K_e^-1 w = end twist of the nonlinear static equilibrium under a small end wrench w
    (central difference), solved by Newton on the dense potential: cable energy + linkage energy
    - preload torque (dead load holding theta0) - w . twist."""
    arm, theta0, tension = paper_arm, eq33, 100.0
    rest = sj.cable_lengths(arm, theta0)
    cable, linkage = _cable_energy(arm, tension, rest), _linkage_energy(arm)

    def internal(theta):
        return cable(theta) + linkage(theta)

    preload = jax.jit(jax.grad(internal))(theta0)

    def potential(theta, wrench):
        return internal(theta) - preload @ theta - wrench @ _twist(arm, theta, theta0)

    grad = jax.jit(jax.grad(potential))
    # fixed-matrix Newton: the dense Hessian of the internal energy at theta0 as iteration
    # matrix; the fixed point grad = 0 does not depend on it (converges at rate O(|w|))
    lu = jax.scipy.linalg.lu_factor(jax.jit(jax.hessian(internal))(theta0))
    step = jax.jit(lambda theta, g: theta - jax.scipy.linalg.lu_solve(lu, g))

    def solve(wrench):
        theta = theta0
        for _ in range(8):
            theta = step(theta, grad(theta, wrench))
        return theta, jnp.abs(grad(theta, wrench)).max()

    eps = 1e-3
    measured = []
    for w in np.eye(6) * np.array([1, 1, 1, 0.1, 0.1, 0.1]):  # [N, N, N, N m, N m, N m]
        (tp, rp), (tm, rm) = solve(eps * w), solve(-eps * w)
        assert max(rp, rm) < 1e-11  # equilibrium reached [N m] (preload torques ~10 N m)
        plus, minus = _twist(arm, tp, theta0), _twist(arm, tm, theta0)
        measured.append((plus - minus) / (2 * eps))
    measured = np.stack(measured, axis=1)  # columns: twist per unit wrench component
    es = end_stiffness(arm, theta0, tension)
    predicted = np.asarray(es.compliance) * np.array([1, 1, 1, 0.1, 0.1, 0.1])
    np.testing.assert_allclose(measured, predicted, rtol=1e-5, atol=1e-7 * np.abs(predicted).max())
    np.testing.assert_allclose(
        np.linalg.inv(np.asarray(es.compliance)), es.total, rtol=1e-9, atol=1e-9
    )


def test_end_stiffness_outputs(paper_arm, eq33):
    es = end_stiffness(paper_arm, eq33, 30.0)
    assert bool(es.positive_definite) and bool(es.passive_positive_definite)
    np.testing.assert_allclose(es.total, cartesian_stiffness(paper_arm, eq33, 30.0))
    np.testing.assert_allclose(es.total, es.total.T, atol=1e-9)
    sign, logdet = np.linalg.slogdet(np.asarray(es.total))
    assert sign > 0 and float(es.log_sigma) == pytest.approx(logdet, rel=1e-10)
    # passive part: K_e of the joint stiffness at zero tension
    np.testing.assert_allclose(es.passive, cartesian_stiffness(paper_arm, eq33, 0.0), rtol=1e-9)
    np.testing.assert_allclose(es.active, es.total - es.passive)
    pr = st.principal_stiffness(es.total)
    assert np.all(pr.values > 0)
    assert float(jnp.sum(jnp.log(pr.values))) == pytest.approx(float(es.log_sigma), rel=1e-9)
    np.testing.assert_allclose(es.total @ pr.directions, pr.directions * pr.values, atol=1e-8)
    # plane ellipses: along each principal in-plane direction the directional stiffness
    # 1 / (u^T C u) equals the principal value
    ell = st.plane_ellipses(es.compliance)
    for p, (i, j) in enumerate(st.PLANES.values()):
        for a in range(2):
            u = np.zeros(3)
            u[[i, j]] = ell.directions[p][:, a]
            k_u = st.directional_stiffness(es.compliance, u)
            assert float(k_u) == pytest.approx(float(ell.values[p, a]), rel=1e-9)


def test_critical_tension_crosses_zero(paper_arm, eq33, rng):
    s = float(critical_tension(paper_arm, eq33))  # uniform tension [N]
    assert 0 < s < np.inf

    def min_eig(t):
        return float(jnp.linalg.eigvalsh(joint_stiffness(paper_arm, eq33, t))[0])

    assert min_eig(0.999 * s) > 0 > min_eig(1.001 * s)
    assert abs(min_eig(s)) < 1e-9 * abs(min_eig(0.0))
    pattern = jnp.asarray(rng.uniform(0, 2, paper_arm.n_cables))
    sp = float(critical_tension(paper_arm, eq33, pattern))
    assert min_eig(0.999 * sp * pattern) > 0 > min_eig(1.001 * sp * pattern)
    # a zero pattern never buckles
    assert float(critical_tension(paper_arm, eq33, 0.0)) == np.inf
    # above it: flagged, NaN-filled under tracing, an error in eager calls
    es = end_stiffness(paper_arm, eq33, 1.05 * s)
    assert not bool(es.positive_definite) and bool(es.passive_positive_definite)
    assert np.all(np.isnan(es.total)) and np.isnan(es.log_sigma)
    with pytest.raises(PhysicalFailure, match="buckled"):
        sj.cartesian_stiffness(paper_arm, eq33, 1.05 * s)
    traced = cartesian_stiffness(paper_arm, eq33, 1.05 * s)
    assert np.all(np.isnan(traced))


def test_jit_vmap_consistent(paper_arm, eq33, rng):
    thetas = jnp.asarray(eq33[None] + 0.05 * rng.standard_normal((3, 60)))
    tensions = jnp.asarray(rng.uniform(0, 300, (3, 15)))
    batched = jax.jit(jax.vmap(sj.cartesian_stiffness, in_axes=(None, 0, 0)))(
        paper_arm, thetas, tensions
    )
    crit = jax.jit(jax.vmap(sj.critical_tension, in_axes=(None, 0, 0)))(paper_arm, thetas, tensions)
    # eager (op by op) = jit = jit(vmap)
    np.testing.assert_allclose(
        batched[0], sj.cartesian_stiffness(paper_arm, thetas[0], tensions[0]), rtol=1e-10
    )
    for i in range(3):
        np.testing.assert_allclose(
            batched[i], cartesian_stiffness(paper_arm, thetas[i], tensions[i]), rtol=1e-10
        )
        assert float(crit[i]) == pytest.approx(
            float(critical_tension(paper_arm, thetas[i], tensions[i])), rel=1e-10
        )


def _central(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


def test_gradients_match_finite_differences(paper_arm, eq33, rng):
    """d log sigma and d k_x (directional end stiffness) w.r.t. tensions and arm parameters."""
    arm, theta = paper_arm, eq33
    tension = jnp.asarray(rng.uniform(20, 200, arm.n_cables))
    u = jnp.array([1.0, 0.5, 0.2])

    def quantities(ten, radius_scale, modulus_scale):
        a = arm.replace(
            linkage_radius=arm.linkage_radius * radius_scale,
            cable_modulus=arm.cable_modulus * modulus_scale,
        )
        es = sj.end_stiffness(a, theta, ten)
        return jnp.stack([es.log_sigma, st.directional_stiffness(es.compliance, u)])

    f = jax.jit(quantities)
    g_t, g_r, g_m = jax.jit(jax.jacrev(quantities, argnums=(0, 1, 2)))(tension, 1.0, 1.0)
    e = jnp.eye(arm.n_cables)
    for y in (0, 7, 14):
        fd = _central(lambda h, y=y: f(tension + h * e[y], 1.0, 1.0), 0.0, 1e-2)
        np.testing.assert_allclose(g_t[:, y], fd, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(g_r, _central(lambda s: f(tension, s, 1.0), 1.0, 1e-5), rtol=1e-6)
    np.testing.assert_allclose(g_m, _central(lambda s: f(tension, 1.0, s), 1.0, 1e-5), rtol=1e-6)


def test_bad_inputs_name_the_argument(paper_arm, eq33):
    with pytest.raises(InputError, match="tension"):
        sj.joint_stiffness(paper_arm, eq33, jnp.ones(14))
    with pytest.raises(InputError, match="only pull"):
        sj.cartesian_stiffness(paper_arm, eq33, -1.0)
    with pytest.raises(InputError, match="theta"):
        sj.joint_stiffness(paper_arm, jnp.zeros(58), 1.0)
    with pytest.raises(InputError, match="theta"):
        sj.cartesian_stiffness(paper_arm, eq33.at[3].set(jnp.nan), 1.0)
    with pytest.raises(InputError, match="direction"):
        sj.critical_tension(paper_arm, eq33, jnp.ones(3))
