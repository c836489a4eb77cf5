"""Forward dynamics of the arm (paper Sec. 4.1, Eq. 28-32) and its time integration.

Equation of motion (Eq. 28), the rigid chain driven by the cable network::

    M(theta) theta_dd + bias(theta, theta_dot) = f(theta, theta_dot, t),

M and bias (Coriolis, centrifugal and gravity forces) from `sccm_jax.model.chain` (the tool fixed to
the last link when asked), f [N m] the generalized applied force: by default the cable network
of `sccm_jax.model.cables.cable_forces` (driving cables with capstan friction, Eq. 18, 30-32, and
linkage cables with damping, Eq. 29) at the motor take-up ``l_m(t)`` of the plan.

Integrators (one step of size h from (theta, v) = (theta_n, theta_dot_n); ``g = f - bias``):

* ``"semi_implicit_euler"`` (symplectic Euler, explicit forces):
  ``v' = v + h M^-1 g``, ``theta' = theta + h v'``. Stable only for h below ~2 / omega_max.
* ``"linear_implicit_euler"`` and ``"linear_implicit_midpoint"``: one Newton step of the
  implicit Euler (gamma = 1) or implicit midpoint (gamma = 1/2) rule, linearized with the
  force Jacobians ``K = -df/dtheta`` and ``D = -df/dtheta_dot`` (forward-mode autodiff)::

      (M + gamma h D + gamma^2 h^2 K) dv = h (g - gamma h K v),
      v' = v + dv,   theta' = theta + h (v + gamma dv).

  gamma = 1 is the scheme ``(M + h D + h^2 K) dv = h (f - h K v)``: L-stable, first order,
  damps fast modes numerically; it also damps the stiff regularized friction (kappa =
  tanh(v / v_s)), so it is the default. gamma = 1/2 is A-stable, second order and free of
  numerical damping for a linear system (energy-conserving: use it without friction); under
  friction its stiff sliding mode is not damped and chatters (docs/dynamics.md). M and the
  bias are evaluated at the rule's predicted point ``theta + gamma h v`` with velocity v. The
  Jacobians may be reused for `Settings.jacobian_every` steps (a W-method: still consistent
  and stable while K and D change slowly; they cost most of a step). Over such a window the
  step's matrix changes only through M, so it is inverted once, at the window's first step
  (`window_matrices`), and every step solves its own matrix from that inverse by iterative
  refinement (`linalg.refined_solve`: the same dv as an LU of the step's matrix, to ~1e-10
  relative, and an LU wherever the refinement would not get there).

* ``"generalized_alpha"`` (`sim.integrators`): Chung-Hulbert generalized-alpha, second
  order, numerical dissipation set by `Settings.rho_inf`, Newton iterations to
  `Settings.newton_tol` with one LU of ``M + gamma' h D + beta' h^2 K`` reused over them (and
  over `jacobian_every` steps); the only integrator of the sticking friction law
  (`Settings.friction_law = "stick_slip"`, `model.stick_slip`), whose hole state it carries.
* ``"energy_midpoint"`` (`sim.energy_midpoint`): Gonzalez's discrete-gradient midpoint rule in
  (theta, p = M theta_dot): conserves H = kinetic + cable + gravity energy to the Newton
  tolerance for the nonlinear chain and cables; damping and friction (regularized law) are
  evaluated at the midpoint, so the energy falls exactly by their work.

Divergence is detected, not hidden: after every step the state must be finite, every joint
angle within `Settings.angle_limit` and the kinetic energy ``0.5 v'^T M v'`` within
`Settings.energy_limit`. The first step that fails is recorded (time and reason) and the state
is frozen at the last good one; `simulate` then raises `PhysicalFailure` naming the time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sccm_jax.errors import InputError
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.cables import cable_forces, rest_lengths
from sccm_jax.model.cables_tangent import cable_force_jacobians
from sccm_jax.model.chain import bias_forces, mass_matrix
from sccm_jax.sim.planning import motor_at
from sccm_jax.sim.settings import INTEGRATORS, Settings, failure_code

ForceFn = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]


class Carry(NamedTuple):
    """Integrator state between steps: joint angles and rates, step counter, failure record."""

    theta: jax.Array  # (2N,) [rad]
    theta_dot: jax.Array  # (2N,) [rad/s]
    step: jax.Array  # () int, steps taken
    failure: jax.Array  # () int, key of FAILURES (0 while healthy)
    failure_time: jax.Array  # () [s] time of the first failed step (inf while healthy)


def initial_carry(theta0, theta_dot0) -> Carry:
    theta0 = jnp.asarray(theta0, dtype=jnp.float64)
    theta_dot0 = jnp.zeros_like(theta0) if theta_dot0 is None else jnp.asarray(theta_dot0)
    return Carry(
        theta0, theta_dot0.astype(jnp.float64), jnp.asarray(0), jnp.asarray(0), jnp.asarray(jnp.inf)
    )


def force_jacobians(
    force_fn: ForceFn, theta: jax.Array, theta_dot: jax.Array, t: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """``K = -df/dtheta`` [N m/rad] and ``D = -df/dtheta_dot`` [N m s/rad], (2N, 2N) each: the
    force's own ``jacobians(theta, theta_dot, t)`` where it has one (`CableForce`: closed
    form), else by forward-mode autodiff of the generalized force (one pass each: the velocity
    tangents are much cheaper than the angle tangents, which move the cable geometry)."""
    closed_form = getattr(force_fn, "jacobians", None)
    if closed_form is not None:
        return closed_form(theta, theta_dot, t)
    df_dx = jax.jacfwd(force_fn, argnums=0)(theta, theta_dot, t)
    df_dv = jax.jacfwd(force_fn, argnums=1)(theta, theta_dot, t)
    return -df_dx, -df_dv


def window_matrices(
    arm: Arm, force_fn: ForceFn, theta: jax.Array, theta_dot: jax.Array, t, settings: Settings
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(K, D, X) of a Jacobian window that starts at (theta, theta_dot, t): the force Jacobians
    (`force_jacobians`) and X, the inverse of the first step's matrix
    ``M(theta + gamma h theta_dot) + gamma h D + gamma^2 h^2 K`` (module docstring), from
    which every step of the window solves its own (`linalg.refined_solve`)."""
    h, gamma = settings.time_step, INTEGRATORS[settings.integrator]
    stiffness, damping = force_jacobians(force_fn, theta, theta_dot, t)
    mass = mass_matrix(
        arm, theta + gamma * h * theta_dot, tool=settings.tool, backend=settings.backend
    )
    lhs = mass + gamma * h * damping + (gamma * h) ** 2 * stiffness
    return stiffness, damping, linalg.inv(jax.lax.stop_gradient(lhs))  # held: no derivative


def step(
    arm: Arm,
    force_fn: ForceFn,
    theta: jax.Array,
    theta_dot: jax.Array,
    t: jax.Array,
    settings: Settings,
    jacobians: tuple[jax.Array, ...] | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One step of Eq. 28 (module docstring). Returns theta', theta_dot' and the kinetic energy
    ``0.5 v'^T M v'`` [J] (M as used in the step).

    jacobians: (K, D) to use in the implicit schemes, the step's matrix solved by an LU; or
    (K, D, X) of `window_matrices`, the step's matrix solved from X by refinement (default:
    `force_jacobians` at this state).
    """
    h = settings.time_step
    gamma = INTEGRATORS[settings.integrator]
    chain_args = dict(tool=settings.tool, backend=settings.backend)
    force = force_fn(theta, theta_dot, t)
    if gamma is None:
        mass = mass_matrix(arm, theta, **chain_args)
        bias = bias_forces(arm, theta, theta_dot, **chain_args)
        theta_dot_new = theta_dot + h * linalg.solve(mass, force - bias)
        theta_new = theta + h * theta_dot_new
    else:
        # the chain terms at the predicted theta of the rule (midpoint or end), velocity v
        theta_rule = theta + gamma * h * theta_dot
        mass = mass_matrix(arm, theta_rule, **chain_args)
        bias = bias_forces(arm, theta_rule, theta_dot, **chain_args)
        if jacobians is None:
            jacobians = force_jacobians(force_fn, theta, theta_dot, t)
        stiffness, damping, *inverse = jacobians
        lhs = mass + gamma * h * damping + (gamma * h) ** 2 * stiffness
        rhs = h * (force - bias - gamma * h * stiffness @ theta_dot)
        dv = linalg.refined_solve(lhs, *inverse, rhs) if inverse else linalg.solve(lhs, rhs)
        theta_dot_new = theta_dot + dv
        theta_new = theta + h * (theta_dot + gamma * dv)
    energy = 0.5 * theta_dot_new @ mass @ theta_dot_new
    return theta_new, theta_dot_new, energy


def advance(
    arm: Arm,
    force_fn: ForceFn,
    carry: Carry,
    n_samples: int,
    settings: Settings,
    t0=0.0,
    active=None,
) -> tuple[Carry, tuple[jax.Array, jax.Array]]:
    """Integrate ``n_samples * settings.output_every`` steps with `lax.scan` from `carry`.

    Time of step k (counted in `carry.step`) is ``t0 + k h``. Returns the final carry and the
    stored samples (theta, theta_dot), each (n_samples, 2N), taken after every
    `output_every` steps. The implicit schemes refresh the force Jacobians every
    `jacobian_every` steps (when that is a multiple of `output_every`, `n_samples` must be a
    multiple of the samples per Jacobian window). A failed step freezes the state and records
    `failure` (module docstring); later steps keep it. generalized_alpha: `force_fn` may be an
    `integrators.ForceModel` (with a state) and `carry` an `integrators.AlphaCarry`
    (`start_carry`); a plain `Carry` is converted.

    active: simulate only the first `active` iterations of the outer loop (samples, or Jacobian
    windows of ``jacobian_every / output_every`` samples; a traced int): the later ones hold the
    state and repeat it as their samples, skipped by `lax.cond` in the rollout and in its
    reverse-mode derivative (a derivative that needs only the first samples costs only them;
    `studies.montecarlo_run`). The predicate must not be batched (keep `active` outside any
    vmap), or vmap turns the cond into a select that runs both branches. None: all;
    generalized_alpha and energy_midpoint ignore it (run all).
    """
    if settings.integrator == "generalized_alpha":
        carry, (theta, theta_dot, _) = _alpha_advance(arm, force_fn, carry, n_samples, settings, t0)
        return carry, (theta, theta_dot)
    if settings.integrator == "energy_midpoint":
        from sccm_jax.sim import energy_midpoint

        return energy_midpoint.advance(arm, force_fn, carry, n_samples, settings, t0)
    h = settings.time_step
    implicit = INTEGRATORS[settings.integrator] is not None

    def one(carry: Carry, jacobians):
        t = t0 + carry.step * h
        theta, theta_dot, energy = step(
            arm, force_fn, carry.theta, carry.theta_dot, t, settings, jacobians
        )
        code = failure_code(theta, theta_dot, energy, settings)
        fresh = (carry.failure == 0) & (code > 0)
        healthy = (carry.failure == 0) & (code == 0)
        return Carry(
            jnp.where(healthy, theta, carry.theta),
            jnp.where(healthy, theta_dot, carry.theta_dot),
            carry.step + 1,
            jnp.where(fresh, code, carry.failure),
            jnp.where(fresh, t + h, carry.failure_time),
        )

    def steps(carry: Carry, jacobians, n: int) -> Carry:
        body = lambda c, _: (one(c, jacobians), None)  # noqa: E731
        return jax.lax.scan(body, carry, None, length=n, unroll=min(settings.unroll, n))[0]

    every, reuse = settings.output_every, settings.jacobian_every

    def jacobians_at(carry: Carry):
        if not implicit:
            return None
        t = t0 + carry.step * h
        if reuse == 1:  # one step per window: an LU of its matrix, not an inverse
            return force_jacobians(force_fn, carry.theta, carry.theta_dot, t)
        return window_matrices(arm, force_fn, carry.theta, carry.theta_dot, t, settings)

    if reuse <= every:  # samples of (every / reuse) Jacobian windows

        def window(carry: Carry, _):
            return steps(carry, jacobians_at(carry), reuse), None

        if settings.checkpoint:
            window = jax.checkpoint(window)

        def sample(carry: Carry, _):
            carry, _ = jax.lax.scan(window, carry, None, length=every // reuse)
            return carry, (carry.theta, carry.theta_dot)

        held = lambda c: (c, (c.theta, c.theta_dot))  # noqa: E731
        return _gated_scan(sample, held, carry, n_samples, active)

    per_window = reuse // every  # Jacobian windows of (reuse / every) samples
    if n_samples % per_window:
        raise InputError(
            "n_samples",
            f"{n_samples} is not a multiple of the {per_window} samples per Jacobian window",
        )

    def long_window(carry: Carry, _):
        jacobians = jacobians_at(carry)

        def sample(c: Carry, _):
            c = steps(c, jacobians, every)
            return c, (c.theta, c.theta_dot)

        return jax.lax.scan(sample, carry, None, length=per_window)

    if settings.checkpoint:
        long_window = jax.checkpoint(long_window)

    def held_window(c: Carry):
        rows = lambda x: jnp.broadcast_to(x, (per_window, *x.shape))  # noqa: E731
        return c, (rows(c.theta), rows(c.theta_dot))

    carry, (theta, theta_dot) = _gated_scan(
        long_window, held_window, carry, n_samples // per_window, active
    )
    n2 = theta.shape[-1]
    return carry, (theta.reshape(n_samples, n2), theta_dot.reshape(n_samples, n2))


def _gated_scan(body, held, carry, length: int, active):
    """``lax.scan(body, carry, None, length)``; with `active`, iteration j runs `body` only
    while ``j < active`` and `held(carry)` (the state kept, its samples repeated) after."""
    if active is None:
        return jax.lax.scan(body, carry, None, length=length)

    def gated(c, j):
        return jax.lax.cond(j < active, lambda c: body(c, None), held, c)

    return jax.lax.scan(gated, carry, jnp.arange(length))


# ------------------------------------------------------------------------------------------
# Integrator dispatch: the kernels above, or generalized_alpha (`sim.integrators`)
# ------------------------------------------------------------------------------------------


def _as_model(force_fn):
    from sccm_jax.sim import integrators

    return (
        force_fn
        if isinstance(force_fn, integrators.ForceModel)
        else integrators.stateless(force_fn)
    )


def start_carry(arm: Arm, force_fn, theta0, theta_dot0, settings: Settings, t0=0.0):
    """The integrator's carry at (theta0, theta_dot0): `Carry`, or for generalized_alpha an
    `integrators.AlphaCarry` (acceleration and force-model state at the start)."""
    if settings.integrator != "generalized_alpha":
        return initial_carry(theta0, theta_dot0)
    from sccm_jax.sim import integrators

    return integrators.initial_carry(arm, _as_model(force_fn), theta0, theta_dot0, settings, t0)


def _alpha_advance(arm, force_fn, carry, n_samples, settings, t0):
    from sccm_jax.sim import integrators

    model = _as_model(force_fn)
    if isinstance(carry, Carry):
        carry = integrators.initial_carry(arm, model, carry.theta, carry.theta_dot, settings, t0)
    return integrators.advance(arm, model, carry, n_samples, settings, t0)


def cable_force_model(arm: Arm, plan_time: jax.Array, motor: jax.Array, settings: Settings):
    """The cable network as the integrator takes it: `cable_force_fn` for the older
    integrators, an `integrators.ForceModel` of `Settings.friction_law` for generalized_alpha,
    an `energy_midpoint.ConservativeSplit` (force and cable energy) for energy_midpoint."""
    if settings.integrator == "energy_midpoint":
        from sccm_jax.sim import energy_midpoint

        return energy_midpoint.cable_split(arm, plan_time, motor)
    if settings.integrator != "generalized_alpha":
        return cable_force_fn(arm, plan_time, motor)
    from sccm_jax.sim import integrators

    return integrators.cable_force_model(
        arm,
        plan_time,
        motor,
        settings.friction_law,
        settings.presliding_length,
        settings.hole_law,
        settings.breakaway,
    )


@dataclasses.dataclass(frozen=True)
class CableForce:
    """f(theta, theta_dot, t) [N m] of the cable network (`cables.cable_forces`, regularized
    friction) driven by the motor take-up knots `motor` (K, W) [m] at `plan_time` (K,) [s],
    linear in between (`motor_at`), and its closed-form ``jacobians(theta, theta_dot, t) ->
    (K, D)`` (`cables_tangent.cable_force_jacobians`, the same values as `jax.jacfwd`).
    rest: the arm-only rest lengths l0 (Eq. 32), computed once, not in every force call."""

    arm: Arm
    plan_time: jax.Array
    motor: jax.Array
    rest: jax.Array

    def __call__(self, theta, theta_dot, t):
        m = motor_at(self.plan_time, self.motor, t)
        return cable_forces(self.arm, theta, theta_dot, m, rest=self.rest)

    def jacobians(self, theta, theta_dot, t):
        m = motor_at(self.plan_time, self.motor, t)
        return cable_force_jacobians(self.arm, theta, theta_dot, m, self.rest)


def cable_force_fn(arm: Arm, plan_time: jax.Array, motor: jax.Array) -> CableForce:
    """The `CableForce` of the arm under the motor knots `motor` (K, W) at `plan_time` (K,)."""
    return CableForce(arm, plan_time, motor, rest_lengths(arm))


def motor_rollout(
    arm: Arm,
    plan_time: jax.Array,
    motor: jax.Array,
    theta0: jax.Array,
    theta_dot0: jax.Array | None,
    n_samples: int,
    settings: Settings,
    active=None,
) -> tuple[Carry, tuple[jax.Array, jax.Array]]:
    """Rollout of Eq. 28 under the cable network and a motor profile, from t = 0 (`advance`;
    active: only its first iterations, `advance`).

    Differentiable in every arm leaf (pretension, friction, ...), the motor knots `motor`
    (K, W) and the initial state; jit with `n_samples` and `settings` static.
    """
    force_fn = cable_force_model(arm, plan_time, motor, settings)
    carry = start_carry(arm, force_fn, theta0, theta_dot0, settings)
    return advance(arm, force_fn, carry, n_samples, settings, active=active)
