"""Rigid chain model (Eq. 28, 36) against MuJoCo C, closed forms and the Lagrangian."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from sccm_jax.errors import InputError
from sccm_jax.model import chain, mjcf

GRAVITY = jnp.array([1.5, -2.0, -9.81])
# compiled once per (arm structure, tool) and shared by the tests
mass_matrix = jax.jit(chain.mass_matrix, static_argnums=2)
bias_forces = jax.jit(chain.bias_forces, static_argnums=3)
kinetic_energy = jax.jit(chain.kinetic_energy, static_argnums=3)


def mujoco_reference(arm, theta, theta_dot, tool):
    """MuJoCo C on the exported MJCF: dense M (mj_fullM) and qfrc_bias, in theta order."""
    model, data = mjcf.load_mujoco(arm, tool=tool)
    data.qpos[:] = mjcf.theta_to_qpos(arm, theta)
    data.qvel[:] = mjcf.theta_to_qpos(arm, theta_dot)
    mujoco.mj_forward(model, data)
    n = model.nv
    dense = np.zeros((n, n))
    mujoco.mj_fullM(model, data, dense)
    idx = mjcf.qpos_index(arm)
    return dense[np.ix_(idx, idx)], data.qfrc_bias[idx].copy()


def random_state(arm, rng):
    n = 2 * arm.n_joints
    return rng.uniform(-0.35, 0.35, n), rng.normal(scale=2.0, size=n)


@pytest.mark.parametrize("tool", [False, True])
def test_recursive_matches_mujoco_on_paper_arm(paper_arm, rng, tool):
    heavy = paper_arm.replace(gravity=GRAVITY)
    for _ in range(3):
        theta, theta_dot = random_state(paper_arm, rng)
        m_ref, b_ref = mujoco_reference(paper_arm, theta, theta_dot, tool)
        np.testing.assert_allclose(mass_matrix(paper_arm, theta, tool), m_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            bias_forces(paper_arm, theta, theta_dot, tool), b_ref, atol=1e-11
        )
        _, b_grav = mujoco_reference(heavy, theta, theta_dot, tool)
        np.testing.assert_allclose(bias_forces(heavy, theta, theta_dot, tool), b_grav, atol=1e-11)
        assert np.abs(b_ref).max() > 1.0 and np.abs(b_grav - b_ref).max() > 1.0  # not trivial


inverse_dynamics = jax.jit(chain.inverse_dynamics, static_argnums=4)


@pytest.mark.parametrize("tool", [False, True])
def test_inverse_dynamics_matches_mujoco_inverse(paper_arm, rng, tool):
    """M theta_dd + bias in one Newton-Euler pass (the implicit integrators' residual) against
    MuJoCo C's mj_inverse (passive forces added back: qfrc_inverse = M qacc + bias - passive)
    and against M theta_dd + bias_forces, gravity on."""
    heavy = paper_arm.replace(gravity=GRAVITY)
    model, data = mjcf.load_mujoco(heavy, tool=tool)
    idx = mjcf.qpos_index(heavy)
    for _ in range(3):
        theta, theta_dot = random_state(heavy, rng)
        theta_dd = rng.normal(scale=20.0, size=theta.shape)
        data.qpos[:] = mjcf.theta_to_qpos(heavy, theta)
        data.qvel[:] = mjcf.theta_to_qpos(heavy, theta_dot)
        data.qacc[:] = mjcf.theta_to_qpos(heavy, theta_dd)
        mujoco.mj_inverse(model, data)
        ref = (data.qfrc_inverse + data.qfrc_passive)[idx]
        got = inverse_dynamics(heavy, theta, theta_dot, theta_dd, tool)
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
        via_m = mass_matrix(heavy, theta, tool) @ theta_dd + bias_forces(
            heavy, theta, theta_dot, tool
        )
        np.testing.assert_allclose(got, via_m, rtol=0, atol=1e-12 * np.abs(ref).max())
        assert np.abs(ref - bias_forces(heavy, theta, theta_dot, tool)).max() > 1.0


def test_mass_matrix_symmetric_positive_definite(paper_arm, rng):
    theta, _ = random_state(paper_arm, rng)
    m = np.asarray(mass_matrix(paper_arm, theta, True))
    np.testing.assert_array_equal(m, m.T)
    assert np.linalg.eigvalsh(m).min() > 0


def test_straight_arm_base_inertia_closed_form(paper_arm):
    """At theta = 0, M[t1_0, t1_0] = sum_k (I_yy,k + m_k z_k^2) about the base pivot (y axis)."""
    a = np.asarray(paper_arm.link_length)
    p = np.concatenate([[0.0], np.cumsum(a)])
    z = p[:-1] + np.asarray(paper_arm.link_com)
    inertia_yy = np.asarray(paper_arm.link_inertia)[:, 1]
    links = np.sum(inertia_yy + np.asarray(paper_arm.link_mass) * z**2)
    tool = (
        float(paper_arm.tool_inertia[1])
        + float(paper_arm.tool_mass) * (p[-1] + float(paper_arm.tool_com)) ** 2
    )
    m = mass_matrix(paper_arm, jnp.zeros(60), True)
    np.testing.assert_allclose(m[0, 0], links + tool, rtol=1e-13)


@pytest.mark.parametrize("tool", [False, True])
def test_bias_forces_are_the_lagrangian_ones(paper_arm, rng, tool):
    """bias = d/dt(dT/dtheta_dot) - dT/dtheta + dU/dtheta at theta_dd = 0 (Euler-Lagrange).

    T and U are summed over the links independently of the recursion; also T = 0.5 qd^T M qd.
    """
    arm = paper_arm.replace(gravity=GRAVITY)
    theta, theta_dot = map(jnp.asarray, random_state(arm, rng))

    def kinetic(q, qd):
        return chain.kinetic_energy(arm, q, qd, tool)

    def momentum(q):
        return jax.grad(kinetic, argnums=1)(q, theta_dot)

    @jax.jit
    def lagrange(q, qd):
        return (
            jax.jvp(momentum, (q,), (qd,))[1]
            - jax.grad(kinetic, argnums=0)(q, qd)
            + jax.grad(chain.gravity_potential, argnums=1)(arm, q, tool)
        )

    bias = bias_forces(arm, theta, theta_dot, tool)
    np.testing.assert_allclose(bias, lagrange(theta, theta_dot), atol=1e-11)
    m = mass_matrix(arm, theta, tool)
    energy = kinetic_energy(arm, theta, theta_dot, tool)
    np.testing.assert_allclose(energy, 0.5 * theta_dot @ m @ theta_dot, rtol=1e-13)


def test_power_balance(paper_arm, rng):
    """With tau = M theta_dd + bias: d/dt (T + U) = theta_dot . tau (work-energy)."""
    arm = paper_arm.replace(gravity=GRAVITY)
    theta, theta_dot = map(jnp.asarray, random_state(arm, rng))
    accel = jnp.asarray(rng.normal(size=60))
    tau = mass_matrix(arm, theta, True) @ accel + bias_forces(arm, theta, theta_dot, True)

    def energy(q, qd):
        return chain.kinetic_energy(arm, q, qd, True) + chain.gravity_potential(arm, q, True)

    rate = jax.jvp(energy, (theta, theta_dot), (theta_dot, accel))[1]
    np.testing.assert_allclose(rate, theta_dot @ tau, rtol=1e-12)


def test_jit_and_vmap_equal_a_loop(paper_arm, rng):
    states = [random_state(paper_arm, rng) for _ in range(3)]
    thetas = jnp.asarray(np.stack([s[0] for s in states]))
    rates = jnp.asarray(np.stack([s[1] for s in states]))
    batched_m = jax.jit(jax.vmap(lambda q: chain.mass_matrix(paper_arm, q, tool=True)))(thetas)
    batched_b = jax.jit(jax.vmap(lambda q, v: chain.bias_forces(paper_arm, q, v)))(thetas, rates)
    for i, (theta, theta_dot) in enumerate(states):
        np.testing.assert_allclose(batched_m[i], mass_matrix(paper_arm, theta, True), atol=1e-13)
        np.testing.assert_allclose(
            batched_b[i], bias_forces(paper_arm, theta, theta_dot, False), atol=1e-12
        )


def test_gradients_in_arm_parameters_match_finite_differences(small_arm, rng):
    theta, theta_dot = map(jnp.asarray, random_state(small_arm, rng))
    probe = jnp.asarray(rng.normal(size=2 * small_arm.n_joints))
    arm = small_arm.replace(gravity=GRAVITY)

    @jax.jit
    def scalar(arm, theta):
        m = chain.mass_matrix(arm, theta, tool=True)
        return probe @ m @ probe + probe @ chain.bias_forces(arm, theta, theta_dot, tool=True)

    grad_arm, grad_theta = jax.jit(jax.grad(scalar, argnums=(0, 1)))(arm, theta)
    h = 1e-6
    checks = [
        ("link_length", (1,)),
        ("link_mass", (2,)),
        ("link_com", (0,)),
        ("link_inertia", (3, 0)),
        ("tool_mass", ()),
        ("tool_com", ()),
    ]
    for field, index in checks:
        value = getattr(arm, field)

        def shifted(step, field=field, value=value, index=index):
            return scalar(arm.replace(**{field: value.at[index].add(step)}), theta)

        fd = (shifted(h) - shifted(-h)) / (2 * h)
        analytic = getattr(grad_arm, field)[index]
        np.testing.assert_allclose(analytic, fd, rtol=1e-6, err_msg=field)
        assert abs(float(fd)) > 1e-6, field
    direction = jnp.asarray(rng.normal(size=theta.shape))
    fd = (scalar(arm, theta + h * direction) - scalar(arm, theta - h * direction)) / (2 * h)
    np.testing.assert_allclose(grad_theta @ direction, fd, rtol=1e-6)


def test_mjx_backend_matches_mujoco_on_small_arm(small_arm, rng):
    arm = small_arm.replace(gravity=GRAVITY)
    states = [random_state(arm, rng) for _ in range(2)]
    thetas = jnp.asarray(np.stack([s[0] for s in states]))
    rates = jnp.asarray(np.stack([s[1] for s in states]))

    def with_tool(q, qd):
        return chain.mass_matrix(arm, q, True, "mjx"), chain.bias_forces(arm, q, qd, True, "mjx")

    masses, biases = jax.jit(jax.vmap(with_tool))(thetas, rates)
    for i, (theta, theta_dot) in enumerate(states):
        m_ref, b_ref = mujoco_reference(arm, theta, theta_dot, True)
        np.testing.assert_allclose(masses[i], m_ref, atol=1e-13)
        np.testing.assert_allclose(biases[i], b_ref, atol=1e-12)


def test_bad_inputs_are_named(small_arm):
    n = 2 * small_arm.n_joints
    with pytest.raises(InputError, match="theta"):
        chain.mass_matrix(small_arm, jnp.zeros(n + 1))
    with pytest.raises(InputError, match="theta_dot"):
        chain.bias_forces(small_arm, jnp.zeros(n), jnp.zeros((n, 1)))
    with pytest.raises(InputError, match="backend"):
        chain.mass_matrix(small_arm, jnp.zeros(n), backend="adams")
    with pytest.raises(InputError, match="arm"):  # MJX needs the arm's numbers at trace time
        jax.jit(lambda arm: chain.mass_matrix(arm, jnp.zeros(n), backend="mjx"))(small_arm)
