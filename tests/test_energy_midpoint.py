"""Discrete-gradient midpoint integrator (sccm_jax.sim.energy_midpoint): energy conserved through
slack linkage cables (issue 14 "Energy"), energy falling by the damping work, second order and
agreement with generalized-alpha rho_inf = 1 as h -> 0, failure reporting, gradients."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import small_dict
from test_integrators import (
    energies,
    frictionless,
    low_mode_release,
    released,
    rollout,
    slack_share,
)

import sccm_jax as sj
from sccm_jax.errors import InputError
from sccm_jax.model import cables
from sccm_jax.sim import energy_midpoint as em
from sccm_jax.sim import rollout as dy

H_MS = 1e-3
FAST = dy.Settings("energy_midpoint", H_MS, 1)  # every step sampled: per-step energy balance
FAST_STEPS = 200  # 0.2 s: the linkage cables go slack and taut again within it


@pytest.fixture(scope="module")
def arm2():
    return sj.arm_from_dict(small_dict(2, 2), source="small")


@pytest.fixture(scope="module")
def arm1():
    """One segment of two joints: the default-run arm (compiles in half the time of arm2)."""
    return sj.arm_from_dict(small_dict(1, 2), source="small")


@functools.partial(jax.jit, static_argnames=("n", "settings"))
def em_rollout(arm, theta0, motor, n, settings):
    """Rollout with the arm traced (one compile for the undamped and the damped arm)."""
    force_fn = dy.cable_force_model(arm, jnp.array([0.0, 1.0]), jnp.stack([motor, motor]), settings)
    carry = dy.start_carry(arm, force_fn, theta0, None, settings)
    carry, (theta, theta_dot) = dy.advance(arm, force_fn, carry, n, settings)
    rest = jnp.zeros_like(theta0)[None]
    return carry, jnp.concatenate([theta0[None], theta]), jnp.concatenate([rest, theta_dot])


def release(arm, kick_deg=3.0, seed=12345):
    """Motors holding a random bend, released at rest from a `kick_deg` segment kick:
    (theta0, motor, vibration energy above the static equilibrium [J])."""
    theta0, motor, e_min = released(arm, np.random.default_rng(seed), kick_deg, 0.0)
    e0 = float(cables.cable_energy(arm, jnp.asarray(theta0), motor))
    return jnp.asarray(theta0), motor, e0 - e_min


# The one-segment rollouts below compile the Newton step (forward over reverse mode): 107 s and
# 10 s on the loaded dev CPU, 38 s of CPU for both, over the 5 s default-run budget: slow.
@pytest.mark.slow
def test_energy_is_conserved_through_slack_linkage_cables(arm1):
    """One-segment arm, frictionless, undamped, 3 deg kick, 0.2 s at 1 ms with linkage cables
    going slack and taut again: the energy stays within 1e-8 of the vibration energy (the
    issue's target is 5e-3; generalized-alpha rho_inf = 1 drifts 0.81 % in 1 s on the 2 x 2
    arm: docs/dynamics.md)."""
    arm = frictionless(arm1)
    theta0, motor, vibration = release(arm)
    carry, theta, theta_dot = em_rollout(arm, theta0, motor, FAST_STEPS, FAST)
    assert int(carry.failure) == 0
    assert float(slack_share(arm, theta)) > 0.005  # slack occurs
    energy = np.asarray(energies(arm, theta, theta_dot, motor))
    assert np.abs(energy - energy[0]).max() < 1e-8 * vibration


@jax.jit
def step_work(arm, theta, theta_dot, motor):
    """Per step: the energy change H(x') - H(x) and the work of the non-conservative force
    ``(f + grad V)(theta_m, (theta' - theta) / h) . (theta' - theta)`` [J] (module doc)."""
    split = em.cable_split(arm, jnp.array([0.0, 1.0]), jnp.stack([motor, motor]))
    energy = energies(arm, theta, theta_dot, motor)

    def work(a, b):
        mid, d = 0.5 * (a + b), b - a
        f_nc = split.force(mid, d / H_MS, 0.0) + jax.grad(split.potential)(mid, 0.0)
        return f_nc @ d

    return jnp.diff(energy), jax.vmap(work)(theta[:-1], theta[1:])


@pytest.mark.slow  # shares the compile above
def test_energy_falls_by_the_damping_work(arm1):
    """Linkage damping on (0.02 N m s/rad, the paper arm's), friction off, same release: the
    energy falls at every step, by the damping work of that step to 1e-6 of it (and the
    steps together lose a visible share of the vibration energy)."""
    arm = arm1.replace(hole_mu=jnp.zeros(()))
    assert float(arm.linkage_damping) > 0
    theta0, motor, vibration = release(arm)
    carry, theta, theta_dot = em_rollout(arm, theta0, motor, FAST_STEPS, FAST)
    assert int(carry.failure) == 0
    change, work = (np.asarray(x) for x in step_work(arm, theta, theta_dot, motor))
    assert np.all(work < 0) and np.all(change < 0)
    np.testing.assert_allclose(change, work, rtol=1e-6, atol=1e-12 * vibration)
    assert -change.sum() > 0.02 * vibration  # 4.8 % on the 2 x 2 arm


@pytest.mark.slow  # 20 000 steps: 275 s wall (load ~25), 112 s of CPU
def test_energy_is_conserved_through_slack_over_20_s(arm2):
    """The issue's target as stated: frictionless, undamped, 3 deg kick, 20 s (1 ms): within
    0.5 % of the vibration energy; asserted 1e-6 (generalized-alpha rho_inf = 1: 28 % at
    0.25 ms, growing)."""
    arm = frictionless(arm2)
    theta0, motor, vibration = release(arm)
    s = dy.Settings("energy_midpoint", H_MS, 10)
    carry, theta, theta_dot = em_rollout(arm, theta0, motor, 2000, s)
    assert int(carry.failure) == 0
    assert float(slack_share(arm, theta)) > 0.01
    energy = np.asarray(energies(arm, theta, theta_dot, motor))
    assert np.abs(energy - energy[0]).max() < 1e-6 * vibration


@pytest.mark.slow  # 6 compiles: 604 s wall on the loaded 2-core CPU (load ~25), 167 s of CPU
def test_second_order_and_agrees_with_generalized_alpha(arm2):
    """Released along the two lowest modes (0.1 deg: every cable taut, the modes above 47 rad/s
    hold 1e-9 of the energy, so every excited mode is resolved, omega h <= 0.2 at 4 ms), 0.2 s
    at h = 4, 2, 1 ms: energy_midpoint's successive differences fall 4x per halving (measured
    orders 1.98, 2.01) and its distance to generalized-alpha rho_inf = 1 falls as h^2 (measured
    6.6e-9, 1.5e-9, 4.5e-10 rad: orders 2.10, 1.79). At 1 deg the linkage cables go slack and
    12 % of the energy moves into the 263-272 rad/s modes: neither method is then resolved at
    these steps and both have the same 17 / 4.3 mrad successive differences (docs/dynamics.md)."""
    arm = frictionless(arm2)
    theta0, motor, _ = low_mode_release(arm, np.random.default_rng(3), 0.1)
    theta0 = jnp.asarray(theta0)
    runs_em, diffs = [], []
    for h in (4e-3, 2e-3, 1e-3):
        every = int(round(0.02 / h))
        s_em = dy.Settings("energy_midpoint", h, every, newton_tol=1e-12)
        s_ga = dy.Settings("generalized_alpha", h, every, rho_inf=1.0, newton_tol=1e-12)
        c_em, th_em, _ = em_rollout(arm, theta0, motor, 10, s_em)
        c_ga, th_ga, _ = rollout(arm, theta0, motor, s_ga, 10)
        assert int(c_em.failure) == 0 and int(c_ga.failure) == 0
        th_em = np.asarray(th_em)[1:]
        runs_em.append(th_em)
        diffs.append(np.abs(th_em - th_ga).max())
    assert float(slack_share(arm, jnp.asarray(runs_em[-1]))) == 0.0  # every cable taut
    self_diffs = [np.abs(a - b).max() for a, b in zip(runs_em, runs_em[1:], strict=False)]
    orders = np.log2(self_diffs[0] / self_diffs[1])
    assert 1.7 < orders < 2.3, self_diffs
    agreement = np.log2(np.array(diffs[:-1]) / np.array(diffs[1:]))
    assert np.all(agreement > 1.5) and abs(agreement.mean() - 2.0) < 0.3, diffs
    assert diffs[-1] < 1e-2 * self_diffs[-1]  # the two differ far less than either errs


_A = jnp.array([[2.0, 0.3, 0.0], [0.3, 1.0, -0.2], [0.0, -0.2, 0.5]])
_X = jnp.array([0.3, -0.2, 0.5])
_DIRECTION = jnp.array([0.4, 0.1, -0.3])


def _quartic(x):
    return 0.5 * x @ _A @ x + 0.25 * jnp.sum(x**4) + jnp.cos(x[0] * x[1])


def _quadratic(x):
    return 0.5 * x @ _A @ x + jnp.array([1.0, -2.0, 0.5]) @ x


@functools.partial(jax.jit, static_argnames="energy")
def _dg_check(energy, scale):
    """(dH . dx, H(x') - H(x), |dH - grad H(x_m)|) along `_DIRECTION` at step `scale`."""
    x_new = _X + scale * _DIRECTION
    mid = jax.grad(energy)(0.5 * (_X + x_new))
    dg = em.discrete_gradient(energy, _X, x_new, mid)
    return dg @ (x_new - _X), energy(x_new) - energy(_X), jnp.abs(dg - mid).max()


def test_discrete_gradient_is_exact_and_consistent():
    """Default-run check of the step's kernel: for a non-quadratic energy the discrete gradient
    satisfies dH . dx = H(x') - H(x) to roundoff and differs from the midpoint gradient by
    O(|dx|^2) (4x less per halving of dx); for a quadratic energy it is the midpoint gradient;
    at dx = 0 there is no correction."""
    gaps = []
    for scale in (1e-1, 5e-2, 2.5e-2):
        work, change, gap = _dg_check(_quartic, scale)
        assert float(work) == pytest.approx(float(change), rel=1e-12)
        gaps.append(float(gap))
    assert 3.5 < gaps[0] / gaps[1] < 4.5 and 3.5 < gaps[1] / gaps[2] < 4.5, gaps
    assert float(_dg_check(_quadratic, 0.3)[2]) < 1e-13
    assert float(_dg_check(_quartic, 0.0)[2]) == 0.0


def test_sticking_friction_law_is_refused():
    with pytest.raises(InputError, match="friction_law"):
        dy.Settings("energy_midpoint", friction_law="stick_slip")
    assert dy.Settings("energy_midpoint").friction_law == "regularized"


@pytest.mark.slow  # its own compile (~1 min loaded)
def test_newton_failure_is_reported_with_its_time(arm2):
    theta0, motor, _ = release(arm2, 0.3)
    s = dy.Settings("energy_midpoint", 2e-3, 5, newton_max_iter=1, newton_tol=1e-15)
    carry, _, _ = em_rollout(arm2.replace(hole_mu=jnp.zeros(())), theta0, motor, 4, s)
    assert dy.FAILURES[int(carry.failure)] == "Newton did not converge"
    assert float(carry.failure_time) == pytest.approx(2e-3)


@pytest.mark.slow  # compile of the reverse-mode rollout (~4 min loaded)
def test_gradients_match_finite_differences(arm1):
    """d |theta(50 ms)|^2 / d motor through the Newton solve (one differentiable Newton step from
    the converged point) against central differences (measured agreement 3e-8 relative)."""
    arm = arm1.replace(hole_mu=jnp.zeros(()))
    theta0, motor, _ = release(arm)
    s = dy.Settings("energy_midpoint", H_MS, 10)

    def loss(m):
        return jnp.sum(em_rollout(arm, theta0, m, 5, s)[1][-1] ** 2)

    grad = np.asarray(jax.jit(jax.grad(loss))(motor))
    value = jax.jit(loss)
    for d in (np.eye(motor.shape[0])[0], np.random.default_rng(0).normal(size=motor.shape)):
        fd = (value(motor + 1e-7 * d) - value(motor - 1e-7 * d)) / 2e-7
        assert float(grad @ d) == pytest.approx(float(fd), rel=1e-6)
