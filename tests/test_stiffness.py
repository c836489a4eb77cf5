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
from sccm_jax.model import structured
from sccm_jax.model.arm import driving_cable_stiffness, linkage_stiffness
from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG

# jit-compiled forms: one compilation each instead of op-by-op dispatch (test time)
joint_stiffness = jax.jit(sj.joint_stiffness)
joint_stiffness_parts = jax.jit(sj.joint_stiffness_parts)
end_stiffness = jax.jit(sj.end_stiffness, static_argnums=3)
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


# ------------------------------------------------------------------------------------------
# Structured K_e (block elimination over the segments) against the dense reference
# ------------------------------------------------------------------------------------------


def _batch_end_stiffness(method, factor=None):
    def fn(arm, theta, tension):
        if factor is None:
            return sj.end_stiffness(arm, theta, tension, method=method)
        geometry = structured.cable_geometry(arm, theta, st.driving_tension(arm, tension))
        jac = sj.end_jacobian(arm, theta)
        comp = st.structured_compliance(arm, geometry, jac, factor=factor)
        return comp, st._from_compliance(comp)

    return jax.jit(jax.vmap(fn, in_axes=(None, 0, 0)))


def _random_poses(arm, rng, n, max_deg=30.0):
    seg = np.deg2rad(rng.uniform(-max_deg, max_deg, (n, arm.n_segments, 2)))
    return jax.vmap(lambda s: sj.joint_angles(arm, s))(jnp.asarray(seg))


def _cases(arm, rng, n):
    """Random poses and tension patterns scaled to 0-1.6 x their critical tension."""
    thetas = _random_poses(arm, rng, n)
    thetas = thetas + 0.02 * jnp.asarray(rng.standard_normal(thetas.shape))
    pattern = jnp.asarray(rng.uniform(0.5, 1.0, (n, arm.n_cables)))
    crit = jax.jit(jax.vmap(sj.critical_tension, in_axes=(None, 0, 0)))(arm, thetas, pattern)
    return thetas, jnp.asarray(rng.uniform(0.0, 1.6, n))[:, None] * crit[:, None] * pattern


@pytest.mark.parametrize("arm_name", ["paper", "two segments x 3"])
def test_structured_matches_dense(arm_name, paper_arm, rng):
    """Random poses and tension patterns, buckled and not: every output and flag of the
    structured path equals the dense 2N x 2N Cholesky reference."""
    arm = paper_arm if arm_name == "paper" else sj.arm_from_dict(small_dict(2, 3), source="s")
    n = 24
    thetas, tensions = _cases(arm, rng, n)
    tensions = tensions.at[0].set(0.0)  # the sigma(0) baseline: B = K_c is singular there
    a = _batch_end_stiffness("structured")(arm, thetas, tensions)
    b = _batch_end_stiffness("dense")(arm, thetas, tensions)
    pd = np.asarray(b.positive_definite)
    assert 0 < pd.sum() < n  # both cases present
    np.testing.assert_array_equal(a.positive_definite, pd)
    np.testing.assert_array_equal(a.passive_positive_definite, b.passive_positive_definite)
    np.testing.assert_array_equal(a.singular, b.singular)
    for name in ("total", "passive", "compliance", "log_sigma", "passive_log_sigma"):
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y))
        scale = np.abs(np.where(np.isfinite(y), y, 0)).reshape(n, -1).max(axis=1)
        scale = np.where(scale > 0, scale, 1.0).reshape((n,) + (1,) * (y.ndim - 1))
        np.testing.assert_allclose(np.nan_to_num(x / scale), np.nan_to_num(y / scale), atol=1e-11)
    np.testing.assert_allclose(
        a.slack.sensitivity[pd], b.slack.sensitivity[pd], rtol=1e-9, atol=1e-9
    )
    np.testing.assert_allclose(a.slack.force[pd], b.slack.force[pd], rtol=1e-9)
    assert np.all(np.isnan(a.slack.force[~pd]))


def test_unrolled_factors_match_lapack(paper_arm, rng):
    """The LAPACK-free small factorization (factor="unrolled") gives the same C and flags."""
    n = 12
    thetas, tensions = _cases(paper_arm, rng, n)
    (ca, (ka, la, sa)) = _batch_end_stiffness("structured", "lapack")(paper_arm, thetas, tensions)
    (cb, (kb, lb, sb)) = _batch_end_stiffness("structured", "unrolled")(paper_arm, thetas, tensions)
    pd = np.asarray(ca.positive_definite)
    assert 0 < pd.sum() < n
    np.testing.assert_array_equal(cb.positive_definite, pd)
    np.testing.assert_allclose(cb.compliance[pd], ca.compliance[pd], rtol=1e-10, atol=1e-16)
    np.testing.assert_allclose(kb[pd], ka[pd], rtol=1e-9, atol=1e-9 * np.abs(ka[pd]).max())
    np.testing.assert_allclose(lb, la, rtol=1e-12)


def test_cable_geometry_matches_autodiff(paper_arm, rng):
    """Closed-form G and sum F H (per-joint trigonometric basis) = nested autodiff of Eq. 1."""
    thetas = _random_poses(paper_arm, rng, 4, 40.0)
    force = jnp.asarray(rng.uniform(0, 300, paper_arm.n_cables))
    for theta in thetas:
        geo = structured.cable_geometry(paper_arm, theta, force)
        np.testing.assert_allclose(
            geo.gradient, sj.cable_jacobian(paper_arm, theta), rtol=0, atol=1e-15
        )
        ref = st.active_stiffness(paper_arm, theta, force)
        np.testing.assert_allclose(st._block_diagonal(geo.weighted_hessian), ref, atol=1e-12)


def test_method_is_checked(paper_arm, eq33):
    with pytest.raises(InputError, match="method"):
        sj.end_stiffness(paper_arm, eq33, 30.0, method="woodbury")


# ------------------------------------------------------------------------------------------
# Singular pose, buckling under grad, slack limit
# ------------------------------------------------------------------------------------------


def test_straight_pose_is_a_flagged_singularity(paper_arm, rng):
    """theta = 0: J has rank 4 (no stretch along z, no twist about z to first order), so K_e is
    unbounded. The compliance stays finite (= the dense reference), the flag says so, log sigma
    is +inf, eager calls raise; a slightly bent pose is not flagged and is finite."""
    zero = jnp.zeros(60)
    for method in st.METHODS:
        es = end_stiffness(paper_arm, zero, 30.0, method)
        assert bool(es.positive_definite) and bool(es.singular)
        assert np.isposinf(float(es.log_sigma)) and np.all(np.isnan(es.total))
        assert np.all(np.isfinite(es.compliance)) and np.all(np.isfinite(es.slack.force))
        np.testing.assert_allclose(es.compliance[2], 0.0, atol=1e-20)  # no z displacement
        np.testing.assert_allclose(es.compliance[5], 0.0, atol=1e-20)  # no twist about z
    jac = sj.end_jacobian(paper_arm, zero)
    dense = np.asarray(jac @ np.linalg.solve(joint_stiffness(paper_arm, zero, 30.0), jac.T))
    np.testing.assert_allclose(es.compliance, dense, rtol=1e-10, atol=1e-14)
    assert np.linalg.matrix_rank(np.asarray(jac)) == 4
    with pytest.raises(PhysicalFailure, match="rank < 6"):
        sj.cartesian_stiffness(paper_arm, zero, 30.0)
    assert np.all(np.isnan(cartesian_stiffness(paper_arm, zero, 30.0)))
    bent = jnp.asarray(1e-3 * rng.standard_normal(60))
    es = end_stiffness(paper_arm, bent, 30.0)
    assert not bool(es.singular) and np.all(np.isfinite(es.total))
    ref = end_stiffness(paper_arm, bent, 30.0, "dense")
    np.testing.assert_allclose(es.total, ref.total, rtol=1e-7, atol=1e-7 * np.abs(ref.total).max())


def test_grad_at_buckled_pose_is_nan_not_an_error(paper_arm, eq33):
    """Eq. 33 at 700 N (above the 614 N critical tension): grad and jit(grad) give NaN, the flag
    says buckled, and only the eager value call raises."""

    def k_xx(tension):
        return sj.cartesian_stiffness(paper_arm, eq33, tension)[0, 0]

    assert np.isnan(float(jax.grad(k_xx)(700.0)))
    assert np.isnan(float(jax.jit(jax.grad(k_xx))(700.0)))
    assert np.isfinite(float(jax.grad(k_xx)(300.0)))
    assert not bool(end_stiffness(paper_arm, eq33, 700.0).positive_definite)
    with pytest.raises(PhysicalFailure, match="buckled"):
        k_xx(700.0)


def test_slack_limit_matches_nonlinear_equilibrium(paper_arm, eq33):
    """Apply the predicted slack force along its worst direction to the nonlinear static model
    (cable energy sum F l + 0.5 k (l - l0)^2, linkage energy, preload holding theta0): the
    named cable's tension F + k (l - l0) reaches zero there, and no other cable is lower."""
    arm, theta0, tension = paper_arm, eq33, 30.0
    k = driving_cable_stiffness(arm)
    rest = sj.cable_lengths(arm, theta0)
    internal = _cable_energy(arm, tension, rest)
    linkage = _linkage_energy(arm)
    preload = jax.jit(jax.grad(lambda t: internal(t) + linkage(t)))(theta0)
    p0 = sj.end_pose(arm, theta0)[0]

    def potential(theta, f):
        return (
            internal(theta)
            + linkage(theta)
            - preload @ theta
            - f @ (sj.end_pose(arm, theta)[0] - p0)
        )

    grad, hess = jax.jit(jax.grad(potential)), jax.jit(jax.hessian(potential))

    def tensions_under(f):
        theta = theta0
        for _ in range(10):
            theta = theta - jnp.linalg.solve(hess(theta, f), grad(theta, f))
        assert float(jnp.abs(grad(theta, f)).max()) < 1e-10
        return np.asarray(tension + k * (sj.cable_lengths(arm, theta) - rest))

    slack = end_stiffness(arm, theta0, tension).slack
    assert 0.5 < float(slack.force) < 5.0  # ~1.2 N at 30 N per cable
    assert float(slack.force_direction @ slack.force_direction) == pytest.approx(1.0)
    y = int(slack.force_cable)
    at = tensions_under(slack.force * slack.force_direction)
    assert abs(at[y]) < 1e-3 * tension and at.min() == at[y]
    below = tensions_under(0.9 * slack.force * slack.force_direction)
    assert below.min() == pytest.approx(0.1 * tension, rel=1e-2)
    # another direction of the same magnitude slackens nothing (the limit is the worst case)
    other = np.cross(np.asarray(slack.force_direction), [0.0, 0.0, 1.0])
    assert tensions_under(slack.force * other / np.linalg.norm(other)).min() > 0
    # nearly proportional to the tension (K_theta softens a little with it), and zero at zero
    # tension: the linear model has no valid range at all there
    assert 1.95 < float(end_stiffness(arm, theta0, 60.0).slack.force) / float(slack.force) < 2.0
    assert float(end_stiffness(arm, theta0, 0.0).slack.force) == 0.0
