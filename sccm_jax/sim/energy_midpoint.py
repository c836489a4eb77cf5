"""Energy-conserving time integration of Eq. 28: Gonzalez's discrete-gradient midpoint rule.

In Hamiltonian form, x = (theta, p) with the joint momentum ``p = M(theta) theta_dot``
[N m s] and the energy [J]::

    H(theta, p, t) = 1/2 p^T M(theta)^-1 p + V(theta, t) + G(theta),

V the elastic energy of the cable network (`cables.cable_energy` at the motor take-ups of the
plan, Eq. 18 and 29 integrated) and G the gravity potential (`chain.gravity_potential`).
One step of size h from x to x' (Gonzalez 1996, "Time integration and discrete Hamiltonian
systems")::

    theta' - theta = h dH_p,      p' - p = -h dH_theta + h f_nc(theta_m, (theta' - theta) / h, t_m),
    dH = grad H(x_m) + [(H(x') - H(x) - grad H(x_m) . dx) / |dx|^2] dx      (discrete gradient)

with x_m = (x + x') / 2, t_m = t + h / 2 (V of both ends at t_m) and the non-conservative force
``f_nc = f + grad V`` (linkage damping, capstan friction: what the applied force f holds beyond
the cable potential). By construction ``dH . dx = H(x') - H(x)``, so per step::

    H(x', t_m) - H(x, t_m) = f_nc . (theta' - theta)                          [J]

exactly (to the Newton tolerance): energy is conserved without damping and friction, for the
nonlinear M(theta) and cable geometry, and falls by the damping work with them (monotone when
``f_nc . v <= 0``). The rule is second order, implicit and free of numerical dissipation: on
a resolved release it converges at h^2 and agrees with generalized-alpha rho_inf = 1 to O(h^2)
(docs/dynamics.md, "The energy-consistent step"); like it, it does not damp the cable modes
that a step leaves unresolved (omega h > 1), whose content it keeps (with its energy).

The norm of dx is taken in the scaled unknowns (theta, q) [rad], ``q = p h / m``, m the mean
diagonal of M(theta) at the step start [kg m^2], so the angle and momentum parts weigh alike.
Newton iterations on the 2 x 2N residual, Jacobian by `jax.jacfwd`, factored by
`linalg.lu_factor` at every iterate, stop when the largest scaled correction is below
`Settings.newton_tol` [rad]; more than `Settings.newton_max_iter` is failure 4 ("Newton did not
converge"), with the other checks of `linear_implicit.advance` (non-finite state 1, angle limit 2,
kinetic energy limit 3). Reverse-mode derivatives: the iterations run on stop-gradient values and
one last Newton step from the converged point carries the derivatives (implicit function).
Only the regularized friction law (stateless force) is supported.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import gravity_potential, mass_matrix
from sccm_jax.sim.settings import failure_code

# f(theta, theta_dot, t) -> (2N,) [N m];  V(theta, t) -> () [J]
Force = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]
Potential = Callable[[jax.Array, jax.Array], jax.Array]


class ConservativeSplit(NamedTuple):
    """The applied force f(theta, theta_dot, t) [N m] and the potential V(theta, t) [J] of its
    conservative part (f + grad V is what the step treats as non-conservative)."""

    force: Force
    potential: Potential


def as_split(force_fn) -> ConservativeSplit:
    """A `ConservativeSplit` as given, or a plain force (V = 0: all of it non-conservative)."""
    if isinstance(force_fn, ConservativeSplit):
        return force_fn
    return ConservativeSplit(force_fn, lambda theta, t: jnp.zeros(()))


def cable_split(arm: Arm, plan_time, motor) -> ConservativeSplit:
    """The cable network (`linear_implicit.cable_force_fn`) with its elastic energy
    `cables.cable_energy` at the motor take-up of the plan (knots `motor` (K, W) [m] at
    `plan_time` (K,) [s])."""
    from sccm_jax.model.cables import cable_energy
    from sccm_jax.sim.linear_implicit import cable_force_fn  # it imports this module lazily
    from sccm_jax.sim.planning import motor_at

    def potential(theta, t):
        return cable_energy(arm, theta, motor_at(plan_time, motor, t))

    return ConservativeSplit(cable_force_fn(arm, plan_time, motor), potential)


def discrete_gradient(energy: Callable[[jax.Array], jax.Array], x, x_new, grad_mid):
    """Gonzalez's discrete gradient of `energy` between x and x_new from its gradient
    `grad_mid` at the midpoint: ``dH . (x_new - x) = energy(x_new) - energy(x)``."""
    dx = x_new - x
    norm2 = dx @ dx
    moved = norm2 > 0.0
    excess = energy(x_new) - energy(x) - grad_mid @ dx
    return grad_mid + jnp.where(moved, excess / jnp.where(moved, norm2, 1.0), 0.0) * dx


class _Step(NamedTuple):
    """What a step needs of its start (all but t constant over the Newton iterations)."""

    theta: jax.Array
    q: jax.Array  # scaled momentum p h / m [rad]
    scale: jax.Array  # m / h [kg m^2 / s]
    t: jax.Array


def _residual(arm, split: ConservativeSplit, settings, start: _Step, z):
    """Scaled residual (2 x 2N) [rad] of the step for the unknown z = (theta', q')."""
    h, n = settings.time_step, start.theta.shape[0]
    chain = dict(tool=settings.tool, backend=settings.backend)
    t_mid = start.t + 0.5 * h

    def chain_energy(x):  # kinetic + gravity [J] of scaled x = (theta, q)
        theta, p = x[:n], x[n:] * start.scale
        mass = mass_matrix(arm, theta, **chain)
        return 0.5 * p @ linalg.solve(mass, p) + gravity_potential(arm, theta, tool=settings.tool)

    def energy(x):
        return chain_energy(x) + split.potential(x[:n], t_mid)

    x0 = jnp.concatenate([start.theta, start.q])
    mid = 0.5 * (x0 + z)
    theta_mid, dtheta = mid[:n], z[:n] - start.theta
    grad_v = jax.grad(split.potential)(theta_mid, t_mid)
    grad_mid = jax.grad(chain_energy)(mid) + jnp.concatenate([grad_v, jnp.zeros(n)])
    dg = discrete_gradient(energy, x0, z, grad_mid)
    # f_nc - (-grad V) = f: the applied force enters whole, the potential only via dg's excess
    force = split.force(theta_mid, dtheta / h, t_mid)
    r_theta = dtheta - h * dg[n:] / start.scale
    r_q = z[n:] - start.q + (h / start.scale) * (dg[:n] - grad_v - force)
    return jnp.concatenate([r_theta, r_q])


def step(arm: Arm, split: ConservativeSplit, theta, theta_dot, t, settings):
    """One step (module doc) from (theta, theta_dot) at t. Returns (theta', theta_dot',
    kinetic energy [J], converged, Newton iterations)."""
    h, n = settings.time_step, theta.shape[0]
    chain = dict(tool=settings.tool, backend=settings.backend)
    sg = jax.lax.stop_gradient
    mass = mass_matrix(arm, theta, **chain)
    scale = sg(jnp.trace(mass) / n / h)
    start = _Step(theta, mass @ theta_dot / scale, scale, jnp.asarray(t))
    frozen = jax.tree.map(sg, start)

    def residual(s: _Step, z):
        return _residual(arm, split, settings, s, z)

    def cond(c):
        return (c[1] > settings.newton_tol) & (c[2] < settings.newton_max_iter)

    def body(c):
        z, _, its, _ = c
        r_and_r = lambda zz: (residual(frozen, zz),) * 2  # noqa: E731
        jac, r = jax.jacfwd(r_and_r, has_aux=True)(z)
        lu = linalg.lu_factor(jac)
        dz = linalg.lu_solve(lu, r)
        return z - dz, jnp.max(jnp.abs(dz)), its + 1, lu

    guess = jnp.concatenate([frozen.theta + h * sg(theta_dot), frozen.q])
    start_loop = (guess, jnp.asarray(jnp.inf), jnp.asarray(0), linalg.lu_factor(jnp.eye(2 * n)))
    z, change, its, lu = jax.lax.while_loop(cond, body, start_loop)
    converged = change <= settings.newton_tol
    # one differentiable Newton step from the converged point with the last iterate's matrix
    # (implicit-function derivative, to the order of the last correction)
    z = sg(z) - linalg.lu_solve(lu, residual(start, sg(z)))
    theta_new, p_new = z[:n], z[n:] * scale
    mass_new = mass_matrix(arm, theta_new, **chain)
    theta_dot_new = linalg.solve(mass_new, p_new)
    return theta_new, theta_dot_new, 0.5 * theta_dot_new @ p_new, converged, its


def step_energy(arm: Arm, split: ConservativeSplit, theta, theta_dot, t, settings):
    """H [J] of (theta, theta_dot) with V at time t (the energy the step conserves)."""
    mass = mass_matrix(arm, theta, tool=settings.tool, backend=settings.backend)
    kinetic = 0.5 * theta_dot @ mass @ theta_dot
    return kinetic + split.potential(theta, t) + gravity_potential(arm, theta, tool=settings.tool)


def advance(arm: Arm, force_fn, carry, n_samples: int, settings, t0=0.0):
    """``n_samples * output_every`` steps from the `linear_implicit.Carry` `carry`; samples (theta,
    theta_dot) after every `output_every` steps. `force_fn`: a `ConservativeSplit` or a plain
    force (V = 0). A failed step (module doc, `settings.FAILURES`) freezes the state and is
    recorded with its time."""
    from sccm_jax.sim.linear_implicit import Carry

    split = as_split(force_fn)
    h = settings.time_step

    def one(c: Carry, _):
        t = t0 + c.step * h
        theta, v, energy, ok, _ = step(arm, split, c.theta, c.theta_dot, t, settings)
        code = failure_code(theta, v, energy, settings, ok)
        fresh = (c.failure == 0) & (code > 0)
        good = (c.failure == 0) & (code == 0)
        return Carry(
            jnp.where(good, theta, c.theta),
            jnp.where(good, v, c.theta_dot),
            c.step + 1,
            jnp.where(fresh, code, c.failure),
            jnp.where(fresh, t + h, c.failure_time),
        ), None

    def sample(c: Carry, _):
        n = settings.output_every
        c, _ = jax.lax.scan(one, c, None, length=n, unroll=min(settings.unroll, n))
        return c, (c.theta, c.theta_dot)

    if settings.checkpoint:
        sample = jax.checkpoint(sample)
    return jax.lax.scan(sample, carry, None, length=n_samples)
