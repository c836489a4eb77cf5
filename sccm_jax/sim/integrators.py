"""Generalized-alpha time integration of Eq. 28 with Newton iterations to a tolerance.

Chung & Hulbert's generalized-alpha method in the form of Arnold & Bruls (2007) for
``M(theta) theta_dd + bias(theta, theta_dot) = f(theta, theta_dot, t, s)``, where the true
acceleration q_dd satisfies the equation of motion at every step end and an auxiliary
acceleration a carries the method's memory::

    theta' = theta + h v + h^2 (1/2 - beta) a + h^2 beta a'
    v'     = v + h (1 - gamma) a + h gamma a'
    (1 - alpha_m) a' + alpha_m a = (1 - alpha_f) q_dd' + alpha_f q_dd
    M(theta') q_dd' + bias(theta', v') = f(theta', v', t + h, s')

with, from the spectral radius at infinite frequency rho_inf in [0, 1],
``alpha_m = (2 rho - 1) / (rho + 1)``, ``alpha_f = rho / (rho + 1)``,
``gamma = 1/2 + alpha_f - alpha_m``, ``beta = (gamma + 1/2)^2 / 4``: second order for every
rho_inf; rho_inf = 1 is the trapezoidal rule (no numerical dissipation), rho_inf = 0 annihilates
the highest frequencies in one step. f may carry an internal state s (the slip state of the
sticking capstan friction, `model.stick_slip`): it is updated by the force model from the
committed s of the step start at every iterate (a backward-Euler return mapping), and
committed with the step.

The unknown q_dd' is found by Newton iterations on the residual r above with the iteration
matrix ``A = M + gamma' h D + beta' h^2 K`` (``gamma' = gamma (1 - alpha_f) / (1 - alpha_m)``,
likewise beta'; K = -df/dtheta, D = -df/dtheta_dot at the predictor (`predictor`: ``q_dd_n +
rho_inf (q_dd_(n-1) - q_dd_n)``, where the end accelerations' alternation goes next; also the
iterations' start): `ForceModel.jacobians`, closed form for both cable laws, else
forward-mode autodiff), LU-factored once and reused over
the iterations and over `Settings.jacobian_every` steps (modified Newton). The iterations stop
when the angle correction ``beta' h^2 |A^-1 r|`` is below `Settings.newton_tol` [rad], and the
step's result is that iterate with the force-model state its evaluation gave (no evaluation
after the loop; `_evaluated` gives the state its derivatives); a step that needs more than
`Settings.newton_max_iter` is retried once from the predictor with the matrix refactored there
(for the elasto-plastic sticking law, if that fails too, once more by full Newton on the hinge
force of `stick_slip.hinge_forces`), then from the end acceleration that two steps of h / 2 give
(`_split_guess`: the step stays the full step's root), and if that fails it is a failure (code
4, "Newton did not converge"), as are the checks of `rollout.advance` (non-finite state, angle
limit, kinetic-energy limit). Derivatives (forward and reverse mode): the iterations run on
stop-gradient values; `jax.lax.custom_root` differentiates the converged ``r(q_dd') = 0`` by the
implicit function theorem, ``dq_dd' = -(dr/dq_dd')^-1 dr``, with the exact Jacobian of the whole
residual at the root (M(theta'), bias and the friction update's consistent tangent included; 2N
linearized residual calls, only when differentiating). The iteration matrix A is not used there:
it is the predictor's or an earlier iterate's, stale where a hole switched between sticking and
sliding within the step (8 % gradient error, docs/dynamics.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import bias_forces, inverse_dynamics_and_energy, mass_matrix
from sccm_jax.model.stick_slip import DEFAULT_HOLE_LAW
from sccm_jax.sim.planning import motor_at
from sccm_jax.sim.settings import failure_code

_HALVINGS = 6  # backtracking halvings of one Newton correction
_STALE = 0.25  # refactor where a correction shrinks by less than this factor (4x)

# f(theta, theta_dot, t, state) -> (force (2N,), new state)
StatefulForce = Callable[[jax.Array, jax.Array, jax.Array, jax.Array], tuple[jax.Array, jax.Array]]


class ForceModel(NamedTuple):
    """A generalized force with an internal state: ``force(theta, theta_dot, t, state) ->
    (f, state')``, ``initial(theta0, t0) -> state`` (the state a rollout starts from) and
    optionally ``jacobians(theta, theta_dot, t, state, forced=None) -> (K, D)``,
    ``K = -df/dtheta``, ``D = -df/dtheta_dot`` (None: `linear_implicit.force_jacobians`,
    forward mode), and ``hinge(theta, theta_dot, t, state, forced, previous, active) -> (f,
    classes, forced', state')``, the force the retry of a failed step iterates on where the
    law has one (`stick_slip.hinge_forces`; `forced` and the classes (W, N, 2); `active`
    False: no hole kept, the law's own force) and the state of those holes, with `jacobians`
    of the same `forced` holes."""

    force: StatefulForce
    initial: Callable[[jax.Array, jax.Array], jax.Array]
    jacobians: Callable | None = None
    hinge: Callable | None = None


def stateless(force_fn) -> ForceModel:
    """A `ForceModel` of a plain ``f(theta, theta_dot, t)`` (empty state), with the force's own
    ``jacobians(theta, theta_dot, t) -> (K, D)`` where it has one (`linear_implicit.CableForce`:
    closed form), else None (forward mode)."""
    own = getattr(force_fn, "jacobians", None)

    def jacobians(theta, theta_dot, t, state, forced=None):
        return own(theta, theta_dot, t)

    return ForceModel(
        lambda th, td, t, s: (force_fn(th, td, t), s),
        lambda th, t: jnp.zeros((0,)),
        None if own is None else jacobians,
    )


def cable_force_model(
    arm: Arm,
    plan_time,
    motor,
    law: str,
    presliding_length: float = 0.0,
    hole_law: str = DEFAULT_HOLE_LAW,
    breakaway: float = 1.0,
) -> ForceModel:
    """The cable network driven by the motor knots `motor` (K, W) at `plan_time` (K,) under
    the friction law: "stick_slip" (`stick_slip.stick_slip_forces`, slip state starting from
    the frictionless tension distribution, hole law `hole_law` of `stick_slip.HOLE_LAWS` with
    the breakaway share `breakaway` of "elastoplastic", presliding length `presliding_length`
    [m]; the arm-only constants computed once; closed-form Jacobians,
    `stick_slip_tangent.stick_slip_jacobians`) or "regularized" (`cables.cable_forces`,
    kappa = tanh(v / v_s), no state; closed-form Jacobians, `linear_implicit.CableForce`)."""
    from sccm_jax.model.stick_slip import (
        constants,
        hinge_forces,
        relaxed_state,
        stick_slip_forces,
    )
    from sccm_jax.model.stick_slip_tangent import stick_slip_jacobians

    if law == "regularized":
        from sccm_jax.sim.linear_implicit import cable_force_fn  # it imports this module

        return stateless(cable_force_fn(arm, plan_time, motor))
    consts = constants(arm)
    extra = (presliding_length, consts, hole_law, breakaway)

    def force(theta, theta_dot, t, state):
        m = motor_at(plan_time, motor, t)
        return stick_slip_forces(arm, theta, theta_dot, m, state, *extra)

    def jacobians(theta, theta_dot, t, state, forced=None):
        m = motor_at(plan_time, motor, t)
        return stick_slip_jacobians(arm, theta, theta_dot, m, state, *extra, forced)

    def hinge(theta, theta_dot, t, state, forced, previous, active):
        m = motor_at(plan_time, motor, t)
        return hinge_forces(
            arm, theta, theta_dot, m, state, forced, previous, presliding_length, consts, active
        )

    def initial(theta0, t0):
        return relaxed_state(arm, theta0, motor_at(plan_time, motor, t0))

    pure_clip = hole_law == "elastoplastic" and breakaway == 1.0
    return ForceModel(force, initial, jacobians, hinge if pure_clip else None)


def coefficients(rho_inf: float) -> tuple[float, float, float, float]:
    """(alpha_m, alpha_f, gamma, beta) of generalized-alpha for rho_inf in [0, 1]."""
    alpha_m = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
    alpha_f = rho_inf / (rho_inf + 1.0)
    gamma = 0.5 + alpha_f - alpha_m
    beta = 0.25 * (gamma + 0.5) ** 2
    return alpha_m, alpha_f, gamma, beta


class AlphaCarry(NamedTuple):
    """State between steps. theta, theta_dot (2N,); acceleration: q_dd at the step end;
    auxiliary: a; friction: the force model's state; step, failure, failure_time as
    `rollout.Carry`; newton: iterations of the last step; previous_acceleration: q_dd at the
    end of the step before (the Newton start, `predictor`); lu: the factored iteration matrix
    (`linalg.LUFactors`) in use. friction is any pytree (`stick_slip.FrictionState`, or (0,))."""

    theta: jax.Array
    theta_dot: jax.Array
    step: jax.Array
    failure: jax.Array
    failure_time: jax.Array
    acceleration: jax.Array
    auxiliary: jax.Array
    friction: jax.Array
    newton: jax.Array
    previous_acceleration: jax.Array
    lu: linalg.LUFactors


def initial_carry(arm: Arm, model: ForceModel, theta0, theta_dot0, settings, t0=0.0):
    """Carry at rest-or-not (theta0, theta_dot0): q_dd from the equation of motion, a = q_dd."""
    theta0 = jnp.asarray(theta0, dtype=jnp.float64)
    v0 = jnp.zeros_like(theta0) if theta_dot0 is None else jnp.asarray(theta_dot0, jnp.float64)
    chain = dict(tool=settings.tool, backend=settings.backend)
    force, state = model.force(theta0, v0, jnp.asarray(t0), model.initial(theta0, t0))
    mass = mass_matrix(arm, theta0, **chain)
    qdd = linalg.solve(mass, force - bias_forces(arm, theta0, v0, **chain))
    zero = jnp.asarray(0)
    carry = AlphaCarry(
        theta0, v0, zero, zero, jnp.asarray(jnp.inf), qdd, qdd, state, zero, qdd, None
    )
    return carry._replace(lu=iteration_matrix(arm, model, carry, jnp.asarray(t0), settings))


def predictor(carry: AlphaCarry, settings) -> jax.Array:
    """The Newton start of the next step's end acceleration [rad/s^2]: ``q_dd_n + rho_inf
    (q_dd_(n-1) - q_dd_n)``. The end accelerations of the stiff cable network alternate from
    step to step: the modes the step does not resolve have the amplification -rho_inf per
    step, so ``q_dd_n = s + x (-rho_inf)^n`` over a smooth part s, and the value that
    continues it is this one (the paper trajectory with the sticking law: the part of q_dd
    that alternates is larger than q_dd itself, median 0.097 against 0.062 rad/s^2; started
    here instead of at q_dd_n, Newton needs 4.4 instead of 5.2 evaluations and 1.2 instead of
    1.6 refactorings per step, docs/performance.md section 16). Only the start: every step
    is still the root to `newton_tol`."""
    q = carry.acceleration
    return q + settings.rho_inf * (carry.previous_acceleration - q)


def _kinematics(carry: AlphaCarry, qdd_new, h, coef):
    """theta', v', a' of the step for the end acceleration q_dd'."""
    alpha_m, alpha_f, gamma, beta = coef
    a = carry.auxiliary
    a_new = ((1 - alpha_f) * qdd_new + alpha_f * carry.acceleration - alpha_m * a) / (1 - alpha_m)
    theta = carry.theta + h * carry.theta_dot + h * h * ((0.5 - beta) * a + beta * a_new)
    v = carry.theta_dot + h * ((1 - gamma) * a + gamma * a_new)
    return theta, v, a_new


def iteration_matrix(arm, model: ForceModel, carry: AlphaCarry, t, settings, qdd=None, forced=None):
    """`linalg.lu_factor` of ``M + gamma' h D + beta' h^2 K`` at the step's end for the end
    acceleration `qdd` (default: the `predictor`), K and D with the hinge holes
    `forced` (`ForceModel.hinge`; None: the law's own)."""
    from sccm_jax.sim.linear_implicit import force_jacobians  # it imports this module

    h = settings.time_step
    coef = coefficients(settings.rho_inf)
    alpha_m, alpha_f, gamma, beta = coef
    qdd = predictor(carry, settings) if qdd is None else qdd
    theta, v, _ = _kinematics(carry, qdd, h, coef)
    t_new = t + h

    def force(th, td, tt):
        return model.force(th, td, tt, carry.friction)[0]

    if model.jacobians is None:
        stiffness, damping = force_jacobians(force, theta, v, t_new)
    elif forced is None:
        stiffness, damping = model.jacobians(theta, v, t_new, carry.friction)
    else:
        stiffness, damping = model.jacobians(theta, v, t_new, carry.friction, forced)
    ratio = (1 - alpha_f) / (1 - alpha_m)
    mass = mass_matrix(arm, theta, tool=settings.tool, backend=settings.backend)
    lhs = mass + ratio * gamma * h * damping + ratio * beta * h * h * stiffness
    return linalg.lu_factor(lhs)  # one LAPACK call per matrix under vmap (deadlock-free on CPU)


class Newton(NamedTuple):
    """The Newton iteration of one step (`step`): iterate (the accepted end acceleration
    q_dd'), correction (``A^-1 r`` there), change (``beta' h^2 |correction|_inf`` [rad]), lu
    (the matrix in use), halvings (of the correction being tried), evaluations, renew (the
    matrix is stale: refactor at the iterate), residual (r at the iterate), forced and classes
    (the hinge's kept holes and hole classes, (W, N, 2); (0,) without a hinge) and state (the
    force model's state at the iterate: the step's result, no evaluation after), energy (the
    kinetic energy there [J], for the step's checks)."""

    iterate: jax.Array
    correction: jax.Array
    change: jax.Array
    lu: linalg.LUFactors
    halvings: jax.Array
    evaluations: jax.Array
    renew: jax.Array
    residual: jax.Array
    forced: jax.Array
    classes: jax.Array
    state: jax.Array
    energy: jax.Array


def _angle_scale(settings) -> float:
    """beta' h^2: the angle change [rad] per unit of end acceleration [rad/s^2]."""
    alpha_m, alpha_f, _, beta = coefficients(settings.rho_inf)
    return beta * settings.time_step**2 * (1 - alpha_f) / (1 - alpha_m)


def _residual(arm, model: ForceModel, frozen: AlphaCarry, t, settings, qdd):
    """``M q_dd' + bias - f`` at the step's end for q_dd' (M not formed: inverse dynamics),
    and (theta', v', state', kinetic energy there [J])."""
    h = settings.time_step
    theta, v, _ = _kinematics(frozen, qdd, h, coefficients(settings.rho_inf))
    force, state = model.force(theta, v, t + h, frozen.friction)
    lhs, energy = _left_side(arm, theta, v, qdd, settings)
    return lhs - force, (theta, v, state, energy)


def _left_side(arm, theta, v, qdd, settings):
    """``M q_dd + bias`` (inverse dynamics) and the kinetic energy [J] at (theta, v)."""
    chain = dict(tool=settings.tool, backend=settings.backend)
    return inverse_dynamics_and_energy(arm, theta, v, qdd, **chain)


def _iterate(arm, model: ForceModel, frozen: AlphaCarry, t, settings, qdd, forced, previous, hinge):
    """(residual, forced', classes, state, energy) of what Newton iterates on: the residual,
    or where `hinge` is not False (a traced flag: the retry's second try) that of the hinge
    force, which keeps no hole while the flag is not set and is then the law's own
    (`stick_slip.hinge_forces`)."""
    if hinge is False:
        r, (_, _, state, energy) = _residual(arm, model, frozen, t, settings, qdd)
        return r, forced, previous, state, energy
    h = settings.time_step
    theta, v, _ = _kinematics(frozen, qdd, h, coefficients(settings.rho_inf))
    force, classes, forced, state = model.hinge(
        theta, v, t + h, frozen.friction, forced, previous, hinge
    )
    lhs, energy = _left_side(arm, theta, v, qdd, settings)
    return lhs - force, forced, classes, state, energy


def _newton_start(model: ForceModel, frozen: AlphaCarry, lu, settings, iterate=None) -> Newton:
    """The iteration at the `predictor` (or at `iterate`) with the matrix `lu`, nothing
    evaluated."""
    q0 = predictor(frozen, settings) if iterate is None else iterate
    zero, no = jnp.asarray(0), jnp.asarray(False)
    shape = frozen.friction.q.shape if model.hinge is not None else (0,)
    forced, classes = jnp.zeros(shape, bool), jnp.zeros(shape, jnp.int8)
    inf = jnp.asarray(jnp.inf)
    return Newton(
        q0, q0 * 0, inf, lu, zero, zero, no, q0 * 0, forced, classes, frozen.friction, inf
    )


def _consistent(c: Newton) -> jax.Array:
    """Every hinge hole inside its bound: the residual is the true one."""
    return jnp.all(~c.forced | (c.classes == 0))


def _unconverged(c: Newton, settings) -> jax.Array:
    return (c.change > settings.newton_tol) | ~_consistent(c)


def _running(c: Newton, settings) -> jax.Array:
    return _unconverged(c, settings) & (c.evaluations < settings.newton_max_iter)


def _newton_evaluate(arm, model, frozen, t, settings, c: Newton, at_predictor, hinge) -> Newton:
    """One evaluation of modified Newton with the matrix ``c.lu`` held: at the iterate minus
    the correction halved ``c.halvings`` times, accepted where the change there is smaller
    (else the next evaluation halves once more, up to `_HALVINGS`); `renew` where an accepted
    change shrank by less than 4x (the matrix is stale: a hole switched between sticking and
    sliding or a cable went slack), after the first evaluation where `at_predictor`, and at
    every evaluation of the hinge (full Newton)."""
    trial = c.iterate - 0.5**c.halvings * c.correction
    r, forced_t, classes_t, state_t, energy_t = _iterate(
        arm, model, frozen, t, settings, trial, c.forced, c.classes, hinge
    )
    dq_t = linalg.lu_solve(c.lu, r)
    change_t = _angle_scale(settings) * jnp.max(jnp.abs(dq_t))
    accept = (change_t < c.change) | (c.halvings >= _HALVINGS) | hinge
    stale = (change_t > _STALE * c.change) | (at_predictor & (c.evaluations == 0)) | hinge
    renew = accept & stale & (change_t > settings.newton_tol)

    def pick(new, old):
        return jax.tree.map(lambda a, b: jnp.where(accept, a, b), new, old)

    return c._replace(
        iterate=pick(trial, c.iterate),
        correction=pick(dq_t, c.correction),
        change=pick(change_t, c.change),
        halvings=jnp.where(accept, 0, c.halvings + 1),
        evaluations=c.evaluations + 1,
        renew=renew,
        residual=pick(r, c.residual),
        forced=pick(forced_t, c.forced),
        classes=pick(classes_t, c.classes),
        state=pick(state_t, c.state),
        energy=pick(energy_t, c.energy),
    )


def _newton_refactor(arm, model, frozen, t, settings, c: Newton, hinge) -> Newton:
    """The matrix refactored at the accepted iterate (K, D with the hinge's kept holes while
    `hinge` is set), and the correction of the iterate's residual with it."""
    kept = None if hinge is False else c.forced  # none kept while `hinge` is not set
    lu = iteration_matrix(arm, model, frozen, t, settings, c.iterate, kept)
    dq = linalg.lu_solve(lu, c.residual)
    change = _angle_scale(settings) * jnp.max(jnp.abs(dq))
    return c._replace(correction=dq, change=change, lu=lu, renew=jnp.asarray(False))


def _tries_allowed(model: ForceModel) -> int:
    """Solves a step may take: the first, the plain retry and, with a hinge, the hinge retry."""
    return 2 if model.hinge is None else 3


def _hinge_flag(model: ForceModel, tries):
    """The `hinge` argument of the solve after `tries` solves: False without a hinge."""
    return False if model.hinge is None else tries == 2


def _solve(arm, model, frozen, t, settings, lu0, at_predictor, hinge=False, start=None) -> Newton:
    """Modified Newton from the predictor (or from the iterate `start`) with the matrix `lu0`
    held: the inner loop stops when it converges, runs out of iterations or finds the matrix
    stale (`renew`); the outer loop refactors there and goes on. Two loops, not a `cond` in
    one: under vmap a `cond` on a per-rollout predicate runs both branches, that is a force
    Jacobian and an LU at every iteration of every rollout; here it runs once per refactoring
    round. hinge (`ForceModel.hinge`): full Newton (every correction taken, the matrix
    refactored at every iterate) on the hinge force; converged when the correction is below
    the tolerance and every kept hole lies inside its bound."""

    def inner(c):
        return jax.lax.while_loop(
            lambda c: _running(c, settings) & ~c.renew,
            lambda c: _newton_evaluate(arm, model, frozen, t, settings, c, at_predictor, hinge),
            c,
        )

    def refactor(c):
        return inner(_newton_refactor(arm, model, frozen, t, settings, c, hinge))

    first = inner(_newton_start(model, frozen, lu0, settings, start))
    return jax.lax.while_loop(lambda c: c.renew, refactor, first)


def _acceleration_for(carry: AlphaCarry, theta_end, h, coef):
    """The end acceleration q_dd' whose step from `carry` ends at the angles `theta_end`
    (`_kinematics` solved for q_dd')."""
    alpha_m, alpha_f, _, beta = coef
    a = carry.auxiliary
    drift = carry.theta + h * carry.theta_dot + h * h * (0.5 - beta) * a
    a_new = (theta_end - drift) / (h * h * beta)
    return ((1 - alpha_m) * a_new + alpha_m * a - alpha_f * carry.acceleration) / (1 - alpha_f)


def _split_guess(arm, model, frozen: AlphaCarry, t, settings, lu):
    """(q_dd', evaluations): a start for the step's Newton from two steps of h / 2 (each from
    its predictor, the matrix `lu` refactored there): the end acceleration of the full step
    that ends at their angles. Where the solves of the full step from its predictor fail (a cycle
    of the sticking law's hole classes), the same step converges from there (the paper arm at
    pretension 27.01 N, 1.318 s: 180 evaluations without converging from the predictor, then
    3 + 5 for the halves and 2 from their guess, 8e-9 rad from the halves' angles)."""
    h = settings.time_step
    half = dataclasses.replace(settings, time_step=h / 2)
    coef = coefficients(settings.rho_inf)

    def one(c, k):
        n = _solve(arm, model, c, t + k * h / 2, half, c.lu, jnp.asarray(True))
        theta, v, a_new = _kinematics(c, n.iterate, h / 2, coef)
        moved = c._replace(
            theta=theta,
            theta_dot=v,
            acceleration=n.iterate,
            previous_acceleration=c.acceleration,
            auxiliary=a_new,
            friction=n.state,
            lu=n.lu,
        )
        return moved, n.evaluations

    end, evaluations = jax.lax.scan(one, frozen._replace(lu=lu), jnp.arange(2))
    return _acceleration_for(frozen, end.theta, h, coef), jnp.sum(evaluations)


def step(arm: Arm, model: ForceModel, carry: AlphaCarry, t, settings, lu, refresh):
    """One generalized-alpha step from `carry` at time t with the factored matrix `lu`
    (refactored at the predictor when `refresh`, and at any iterate where the corrections
    shrink by less than 4x: `_newton_evaluate`). Each Newton correction is backtracked (halved
    up to `_HALVINGS` times) until the scaled correction at the new iterate is smaller: plain
    Newton can cycle at the kinks of the friction law. A step not converged in
    `newton_max_iter` evaluations is retried once from the predictor with the matrix
    refactored there (and, with a hinge, once more on the hinge force), and where that fails
    too once more from the guess of two half steps (`_split_guess`). The result is the
    accepted iterate (its correction below `newton_tol`) with the state its evaluation gave.

    Returns (theta', v', q_dd', a', state', evaluations, converged, kinetic energy [J], LU).
    """
    h = settings.time_step
    coef = coefficients(settings.rho_inf)
    frozen = jax.tree.map(jax.lax.stop_gradient, carry)

    def solve(lu0, at_predictor, hinge=False, start=None):
        return _solve(arm, model, frozen, t, settings, lu0, at_predictor, hinge, start)

    # Started from an earlier step's matrix the refactored iterates can 2-cycle (each refreshed
    # matrix sends the iterate back to the other one: the elasto-plastic hole law at 2 ms,
    # 0.342 s into the bend); started from a matrix fresh at the predictor the same step
    # converges in 11 evaluations. So a step that fails is redone from the predictor with the
    # matrix refactored there (another `newton_max_iter` evaluations); steps that converge are
    # unchanged. A while_loop, not a cond: under vmap the retry runs only while some rollout
    # needs it. Where the model has a hinge (the elasto-plastic sticking law) a step that fails
    # that retry too gets a second one, full Newton on the hinge force: the steps that still
    # failed were 2-cycles of holes of nearly straight joints jumping between their bounds
    # (docs/dynamics.md, session 7). The plain retry comes first: the hinge alone does not
    # converge the 0.342 s step (tests/test_stick_slip_tangent.py, session 8).
    first = solve(lu, refresh)

    def retry(a):
        c, tries, spent = a
        c = solve(c.lu, jnp.asarray(True), hinge=_hinge_flag(model, tries))
        return c, tries + 1, spent + c.evaluations

    def failed(a):
        return _unconverged(a[0], settings) & (a[1] < _tries_allowed(model))

    start = (first, jnp.asarray(1), first.evaluations)
    tried = jax.lax.while_loop(failed, retry, start)

    # Where every solve from the predictor failed, once more from the guess of two half steps
    # (`_split_guess`): the step stays the full step's root, its derivative unchanged.
    def rescue(a):
        c, tries, spent = a
        # the loop's own matrix as an argument: the guess depends on the loop state, so XLA
        # does not hoist it out of the loop as an invariant (and run it at every step)
        guess, half_evaluations = _split_guess(arm, model, frozen, t, settings, c.lu)
        c = solve(c.lu, jnp.asarray(True), start=guess)
        return c, tries + 1, spent + half_evaluations + c.evaluations

    def rescuing(a):
        return _unconverged(a[0], settings) & (a[1] == _tries_allowed(model))

    c, _, evaluations = jax.lax.while_loop(rescuing, rescue, tried)
    # the accepted iterate (its correction is below newton_tol) and what its evaluation gave
    root, lu, known_state, energy = c.iterate, c.lu, c.state, c.energy

    def residual(c, qdd):
        return _residual(arm, model, c, t, settings, qdd)

    def tangent_solve(linear, b):  # the exact Jacobian dr/dq_dd at the root (2N linear calls)
        return linalg.solve(jax.jacfwd(linear)(b), b)

    # implicit-function derivative of r(carry, q_dd) = 0 in the carry and in what the residual
    # closes over (arm, motor), with the exact Jacobian at the root (the iterations' matrix is
    # the predictor's or an iterate's, stale where a hole switched between stick and slip)
    qdd = jax.lax.custom_root(lambda q: residual(carry, q)[0], root, lambda _, x: x, tangent_solve)
    converged = ~_unconverged(c, settings)
    theta, v, a_new = _kinematics(carry, qdd, h, coef)
    state = _evaluated(lambda q: residual(carry, q)[1][2], known_state, qdd)
    return theta, v, qdd, a_new, state, evaluations, converged, energy, lu


def _evaluated(fn, value, *args):
    """``fn(*args)``, known to be `value` (computed earlier without derivatives, for example by
    a Newton loop on stop-gradient values): `value` itself, fn not evaluated again, with the
    derivatives of fn in forward and reverse mode (`jax.closure_convert` makes what fn closes
    over explicit arguments of the custom rule)."""
    converted, hoisted = jax.closure_convert(fn, *args)
    return _reuse(converted, value, args, tuple(hoisted))


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def _reuse(fn, value, args, hoisted):
    return value


@_reuse.defjvp
def _reuse_jvp(fn, primals, tangents):
    value, args, hoisted = primals
    _, d_args, d_hoisted = tangents
    _, tangent = jax.jvp(lambda a, c: fn(*a, *c), (args, hoisted), (d_args, d_hoisted))
    return value, tangent


def commit(c: AlphaCarry, t, result, settings) -> AlphaCarry:
    """The carry after the step from `c` at time t with `result` (`step`'s tuple): its end
    where the checks pass (`settings.failure_code`), else `c` held with the failure's code and
    time recorded (the first failure only)."""
    theta, v, qdd, a, state, evaluations, converged, energy, lu = result
    code = failure_code(theta, v, energy, settings, converged)
    fresh = (c.failure == 0) & (code > 0)
    good = (c.failure == 0) & (code == 0)

    def keep(new, old):
        return jax.tree.map(lambda a, b: jnp.where(good, a, b), new, old)

    return AlphaCarry(
        keep(theta, c.theta),
        keep(v, c.theta_dot),
        c.step + 1,
        jnp.where(fresh, code, c.failure),
        jnp.where(fresh, t + settings.time_step, c.failure_time),
        keep(qdd, c.acceleration),
        keep(a, c.auxiliary),
        keep(state, c.friction),
        evaluations,
        keep(c.acceleration, c.previous_acceleration),
        lu,
    )


def advance(
    arm: Arm, model: ForceModel, carry: AlphaCarry, n_samples: int, settings, t0=0.0
) -> tuple[AlphaCarry, tuple[jax.Array, jax.Array, jax.Array]]:
    """``n_samples * output_every`` steps; samples (theta, theta_dot, state) after every
    `output_every` steps. The iteration matrix is refreshed at the predictor on steps
    ``k % jacobian_every == 0`` (k counted from the start of this call) and wherever Newton
    contracts slowly (`step`).
    A failed step (module doc, `rollout.FAILURES`) freezes the state and is recorded."""
    h = settings.time_step
    every, reuse = settings.output_every, settings.jacobian_every

    def one(c: AlphaCarry, k):
        t = t0 + c.step * h
        refresh = k % reuse == 0
        return commit(c, t, step(arm, model, c, t, settings, c.lu, refresh), settings)

    def sample(c: AlphaCarry, k0):
        ks = k0 + jnp.arange(every)
        c, _ = jax.lax.scan(lambda cc, k: (one(cc, k), None), c, ks, unroll=settings.unroll)
        return c, (c.theta, c.theta_dot, c.friction)

    if settings.checkpoint:
        sample = jax.checkpoint(sample)
    starts = jnp.arange(n_samples) * every
    return jax.lax.scan(sample, carry, starts)
