"""Natural frequencies and modes (Eq. 36): against SciPy's generalized eigensolver on the same
matrices, mode orthogonality, buckled modes, gradients against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import sccm_jax as sj
from sccm_jax.model import modal
from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG

modes = jax.jit(sj.modes, static_argnames=("tool", "backend"))
joint_stiffness = jax.jit(sj.joint_stiffness)
mass_matrix = jax.jit(sj.mass_matrix, static_argnames=("tool", "backend"))


@pytest.fixture(scope="module")
def eq33(paper_arm):
    return sj.joint_angles(paper_arm, jnp.deg2rad(CONFIGURATION_EQ33_DEG))


def test_frequencies_match_scipy_eigh(paper_arm, eq33, tool=False):
    k = np.asarray(joint_stiffness(paper_arm, eq33, 100.0))
    m = np.asarray(mass_matrix(paper_arm, eq33, tool=tool))
    lam = scipy.linalg.eigh(k, m, eigvals_only=True)
    res = modes(paper_arm, eq33, 100.0, tool=tool)
    np.testing.assert_allclose(res.eigenvalues, lam, rtol=1e-9)
    np.testing.assert_allclose(res.frequencies_hz, np.sqrt(lam) / (2 * np.pi), rtol=1e-9)
    assert np.all(np.diff(res.frequencies_hz) >= 0) and int(res.n_buckled) == 0
    # mode shapes: K x = lambda M x, x^T M x = I
    x = np.asarray(res.shapes)
    np.testing.assert_allclose(x.T @ m @ x, np.eye(60), atol=1e-8)
    np.testing.assert_allclose(k @ x, m @ x * lam, atol=1e-8 * np.abs(k).max())
    # the public function is the frequency column of the modes
    np.testing.assert_allclose(
        jax.jit(sj.natural_frequencies, static_argnames="tool")(paper_arm, eq33, 100.0, tool=tool),
        res.frequencies_hz,
        rtol=1e-12,
    )


def test_buckled_modes_are_reported_not_nan(paper_arm, eq33):
    """Above the critical tension K_theta has negative eigenvalues: signed frequencies, counted."""
    tension = 1.2 * float(jax.jit(sj.critical_tension)(paper_arm, eq33))
    res = modes(paper_arm, eq33, tension)
    k = np.asarray(joint_stiffness(paper_arm, eq33, tension))
    m = np.asarray(mass_matrix(paper_arm, eq33))
    lam = scipy.linalg.eigh(k, m, eigvals_only=True)
    n_neg = int(np.sum(lam < 0))
    assert n_neg >= 1 and int(res.n_buckled) == n_neg
    assert np.all(np.isfinite(res.frequencies_hz))
    f = np.asarray(res.frequencies_hz)
    np.testing.assert_allclose(f[:n_neg], -np.sqrt(-lam[:n_neg]) / (2 * np.pi), rtol=1e-8)
    assert np.all(f[n_neg:] > 0)


def test_generalized_eigh_small_closed_form():
    """Two masses and springs: lambda from det(K - lambda M) = 0 by hand."""
    k = jnp.array([[3.0, -1.0], [-1.0, 1.0]])
    m = jnp.diag(jnp.array([2.0, 1.0]))
    values, vectors = modal.generalized_eigh(k, m)
    # det = (3 - 2 l)(1 - l) - 1 = 2 l^2 - 5 l + 2 = 0 -> l = 0.5, 2
    np.testing.assert_allclose(values, [0.5, 2.0], rtol=1e-14)
    np.testing.assert_allclose(vectors.T @ m @ vectors, np.eye(2), atol=1e-14)


def test_vmap_consistent(small_arm, rng):
    """vmap = per-sample."""
    thetas = jnp.asarray(0.1 * rng.standard_normal((3, 2 * small_arm.n_joints)))
    batched = jax.jit(jax.vmap(sj.natural_frequencies, in_axes=(None, 0, None)))(
        small_arm, thetas, 50.0
    )
    for i in range(3):
        np.testing.assert_allclose(
            batched[i], jax.jit(sj.natural_frequencies)(small_arm, thetas[i], 50.0), rtol=1e-10
        )


@pytest.mark.slow
def test_mjx_backend_gives_same_frequencies(small_arm, rng):
    """The MJX mass matrix (short chain: MJX compile time grows with depth) gives the same modes."""
    theta = jnp.asarray(0.1 * rng.standard_normal(2 * small_arm.n_joints))
    mjx = sj.natural_frequencies(small_arm, theta, 50.0, backend="mjx")
    np.testing.assert_allclose(mjx, sj.natural_frequencies(small_arm, theta, 50.0), rtol=1e-7)


def test_fundamental_frequency_gradients(paper_arm, eq33):
    """d f1 / d tension (per cable) and / d arm parameters (link mass, linkage radius)."""

    def f1(tension, mass_scale, radius_scale):
        arm = paper_arm.replace(
            link_mass=paper_arm.link_mass * mass_scale,
            linkage_radius=paper_arm.linkage_radius * radius_scale,
        )
        return sj.natural_frequencies(arm, eq33, tension)[0]

    tension = jnp.full(paper_arm.n_cables, 100.0)
    f = jax.jit(f1)
    g_t, g_m, g_r = jax.jit(jax.grad(f1, argnums=(0, 1, 2)))(tension, 1.0, 1.0)
    e = jnp.eye(paper_arm.n_cables)
    for y in (0, 14):
        fd = (f(tension + e[y], 1.0, 1.0) - f(tension - e[y], 1.0, 1.0)) / 2.0
        assert float(g_t[y]) == pytest.approx(float(fd), rel=1e-5)
    h = 1e-5
    fd_m = (f(tension, 1 + h, 1.0) - f(tension, 1 - h, 1.0)) / (2 * h)
    fd_r = (f(tension, 1.0, 1 + h) - f(tension, 1.0, 1 - h)) / (2 * h)
    assert float(g_m) == pytest.approx(float(fd_m), rel=1e-6)
    assert float(g_r) == pytest.approx(float(fd_r), rel=1e-6)
    # sanity of sign: heavier links lower the frequency
    assert float(g_m) < 0
