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
likewise beta'; K = -df/dtheta, D = -df/dtheta_dot at the predictor: `ForceModel.jacobians`,
closed form for the sticking law, else forward-mode autodiff), LU-factored once and reused over
the iterations and over `Settings.jacobian_every` steps (modified Newton). The iterations stop
when the angle correction ``beta' h^2 |A^-1 r|`` is below `Settings.newton_tol` [rad], and the
step's result is that iterate with the force-model state its evaluation gave (no
evaluation after the loop; `_evaluated` gives the state its derivatives); a step
that needs more than `Settings.newton_max_iter` is retried once from the predictor with the
matrix refactored there (for the elasto-plastic sticking law, if that fails too, once more by
full Newton on the hinge force of `stick_slip.hinge_forces`), and if that fails it is a failure
(code 4, "Newton did not converge"), as are the checks of `rollout.advance` (non-finite state,
angle limit, kinetic-energy limit). Derivatives (forward and reverse mode): the iterations run on
stop-gradient values; `jax.lax.custom_root` differentiates the converged ``r(q_dd') = 0`` by the
implicit function theorem, ``dq_dd' = -(dr/dq_dd')^-1 dr``, with the exact Jacobian of the whole
residual at the root (M(theta'), bias and the friction update's consistent tangent included; 2N
linearized residual calls, only when differentiating). The iteration matrix A is not used there:
it is the predictor's or an earlier iterate's, stale where a hole switched between sticking and
sliding within the step (8 % gradient error, docs/dynamics.md).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import bias_forces, inverse_dynamics, kinetic_energy, mass_matrix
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
    """A `ForceModel` of a plain ``f(theta, theta_dot, t)`` (empty state)."""
    return ForceModel(lambda th, td, t, s: (force_fn(th, td, t), s), lambda th, t: jnp.zeros((0,)))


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
    kappa = tanh(v / v_s), no state)."""
    from sccm_jax.model.cables import cable_forces
    from sccm_jax.model.stick_slip import (
        constants,
        hinge_forces,
        relaxed_state,
        stick_slip_forces,
    )
    from sccm_jax.model.stick_slip_tangent import stick_slip_jacobians

    if law == "regularized":
        return stateless(lambda th, td, t: cable_forces(arm, th, td, motor_at(plan_time, motor, t)))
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
    `rollout.Carry`; newton: iterations of the last step; lu: the factored iteration matrix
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
    carry = AlphaCarry(theta0, v0, zero, zero, jnp.asarray(jnp.inf), qdd, qdd, state, zero, None)
    return carry._replace(lu=iteration_matrix(arm, model, carry, jnp.asarray(t0), settings))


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
    acceleration `qdd` (default: the predictor q_dd' = q_dd), K and D with the hinge holes
    `forced` (`ForceModel.hinge`; None: the law's own)."""
    from sccm_jax.sim.linear_implicit import force_jacobians  # it imports this module

    h = settings.time_step
    coef = coefficients(settings.rho_inf)
    alpha_m, alpha_f, gamma, beta = coef
    qdd = carry.acceleration if qdd is None else qdd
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


def step(arm: Arm, model: ForceModel, carry: AlphaCarry, t, settings, lu, refresh):
    """One generalized-alpha step from `carry` at time t with the factored matrix `lu`
    (refactored at the predictor when `refresh`, and at any iterate where the corrections
    shrink by less than 4x: the matrix is stale, a hole switched between sticking and sliding
    or a cable went slack). Each Newton correction is backtracked (halved up to `_HALVINGS`
    times) until the scaled correction at the new iterate is smaller: plain Newton can cycle
    at the kinks of the friction law. A step not converged in `newton_max_iter` evaluations is
    retried once from the predictor with the matrix refactored there. The result is the
    accepted iterate (its correction below `newton_tol`) with the state its evaluation gave.

    Returns (theta', v', q_dd', a', state', evaluations, converged, kinetic energy [J], LU).
    """
    h = settings.time_step
    coef = coefficients(settings.rho_inf)
    alpha_m, alpha_f, _, beta = coef
    angle_scale = beta * h * h * (1 - alpha_f) / (1 - alpha_m)
    chain = dict(tool=settings.tool, backend=settings.backend)
    t_new = t + h

    def residual(c: AlphaCarry, qdd):  # M q_dd' + bias - f, M not formed (inverse dynamics)
        theta, v, _ = _kinematics(c, qdd, h, coef)
        force, state = model.force(theta, v, t_new, c.friction)
        r = inverse_dynamics(arm, theta, v, qdd, **chain) - force
        return r, (theta, v, state)

    def iterate(c: AlphaCarry, qdd, forced, previous, hinge):  # what Newton iterates on
        if hinge is False:
            r, (_, _, state) = residual(c, qdd)
            return r, forced, previous, state
        # hinge: a traced flag (the retry's second try); not set, the hinge force keeps no hole
        # and is the law's own (`stick_slip.hinge_forces`)
        theta, v, _ = _kinematics(c, qdd, h, coef)
        force, classes, forced, state = model.hinge(
            theta, v, t_new, c.friction, forced, previous, hinge
        )
        return inverse_dynamics(arm, theta, v, qdd, **chain) - force, forced, classes, state

    def consistent(c):  # every hinge hole inside its bound: the residual is the true one
        return jnp.all(~c[8] | (c[9] == 0))

    sg = jax.lax.stop_gradient
    frozen = jax.tree.map(sg, carry)

    def running(c):
        change, evals = c[2], c[5]
        busy = (change > settings.newton_tol) | ~consistent(c)
        return busy & (evals < settings.newton_max_iter)

    # Modified Newton with the matrix `lu_k` held: the inner loop stops when it converges, runs
    # out of iterations or finds the matrix stale (`renew`, the accepted iterate's residual `r`
    # kept); the outer loop refactors there and goes on. Two loops, not a `cond` in one: under
    # vmap a `cond` on a per-rollout predicate runs both branches, that is a force Jacobian and
    # an LU at every iteration of every rollout; here it runs once per refactoring round.
    # hinge (the retry, where the model has `ForceModel.hinge`): full Newton (every correction
    # taken, the matrix refactored at every iterate) on the hinge force, whose kept holes
    # (c[8]) and hole classes (c[9]) the iterate carries; converged when the correction is
    # below the tolerance and every kept hole lies inside its bound. c[10]: the force model's
    # state at the accepted iterate (the step's result: no evaluation after).
    def solve(lu0, at_predictor, hinge=False):  # Newton from the predictor with `lu0`
        def inner_body(c):
            qdd, dq, change, lu_k, halvings, evals, _, r_keep, forced, classes, known = c
            trial = qdd - 0.5**halvings * dq
            r, forced_t, classes_t, known_t = iterate(frozen, trial, forced, classes, hinge)
            dq_t = linalg.lu_solve(lu_k, r)
            change_t = angle_scale * jnp.max(jnp.abs(dq_t))
            accept = (change_t < change) | (halvings >= _HALVINGS) | hinge
            stale = (change_t > _STALE * change) | (at_predictor & (evals == 0)) | hinge
            renew = accept & stale & (change_t > settings.newton_tol)
            return (
                jnp.where(accept, trial, qdd),
                jnp.where(accept, dq_t, dq),
                jnp.where(accept, change_t, change),
                lu_k,
                jnp.where(accept, 0, halvings + 1),
                evals + 1,
                renew,
                jnp.where(accept, r, r_keep),
                jnp.where(accept, forced_t, forced),
                jnp.where(accept, classes_t, classes),
                jax.tree.map(lambda a, b: jnp.where(accept, a, b), known_t, known),
            )

        def inner(c):
            return jax.lax.while_loop(lambda c: running(c) & ~c[6], inner_body, c)

        def refactor(c):  # at the accepted iterate, whose residual is c[7]
            qdd, _, _, _, halvings, evals, _, r, forced, classes, known = c
            kept = None if hinge is False else forced  # none kept while `hinge` is not set
            lu_new = iteration_matrix(arm, model, frozen, t, settings, qdd, kept)
            dq_new = linalg.lu_solve(lu_new, r)
            change = angle_scale * jnp.max(jnp.abs(dq_new))
            no = jnp.asarray(False)
            c = (qdd, dq_new, change, lu_new, halvings, evals, no, r, forced, classes, known)
            return inner(c)

        q0 = frozen.acceleration
        zero, no = jnp.asarray(0), jnp.asarray(False)
        shape = frozen.friction.q.shape if model.hinge is not None else (0,)
        holes = (jnp.zeros(shape, bool), jnp.zeros(shape, jnp.int8))
        start = (q0, jnp.zeros_like(q0), jnp.asarray(jnp.inf), lu0, zero, zero, no, q0 * 0)
        known = frozen.friction  # replaced at the first evaluation
        return jax.lax.while_loop(lambda c: c[6], refactor, inner(start + holes + (known,)))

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
    tries_allowed = 1 if model.hinge is None else 2

    def retry(a):
        c, tries, spent = a
        hinge = False if model.hinge is None else tries == 1
        c = solve(c[3], jnp.asarray(True), hinge=hinge)
        return c, tries + 1, spent + c[5]

    def unconverged(c):
        return (c[2] > settings.newton_tol) | ~consistent(c)

    def failed(a):
        return unconverged(a[0]) & (a[1] < tries_allowed)

    c, _, evaluations = jax.lax.while_loop(failed, retry, (first, jnp.asarray(0), first[5]))
    # the accepted iterate (its correction is below newton_tol) and what its evaluation gave
    root, lu, known_state = c[0], c[3], c[10]

    def tangent_solve(linear, b):  # the exact Jacobian dr/dq_dd at the root (2N linear calls)
        return linalg.solve(jax.jacfwd(linear)(b), b)

    # implicit-function derivative of r(carry, q_dd) = 0 in the carry and in what the residual
    # closes over (arm, motor), with the exact Jacobian at the root (the iterations' matrix is
    # the predictor's or an iterate's, stale where a hole switched between stick and slip)
    qdd = jax.lax.custom_root(lambda q: residual(carry, q)[0], root, lambda _, x: x, tangent_solve)
    converged = ~unconverged(c)
    theta, v, a_new = _kinematics(carry, qdd, h, coef)
    state = _evaluated(lambda q: residual(carry, q)[1][2], known_state, qdd)
    energy = kinetic_energy(arm, theta, v, tool=settings.tool)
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
        theta, v, qdd, a, state, its, ok, energy, lu = step(
            arm, model, c, t, settings, c.lu, refresh
        )
        code = failure_code(theta, v, energy, settings, ok)
        fresh = (c.failure == 0) & (code > 0)
        good = (c.failure == 0) & (code == 0)

        def keep(new, old):
            return jax.tree.map(lambda a, b: jnp.where(good, a, b), new, old)

        return AlphaCarry(
            keep(theta, c.theta),
            keep(v, c.theta_dot),
            c.step + 1,
            jnp.where(fresh, code, c.failure),
            jnp.where(fresh, t + h, c.failure_time),
            keep(qdd, c.acceleration),
            keep(a, c.auxiliary),
            keep(state, c.friction),
            its,
            lu,
        )

    def sample(c: AlphaCarry, k0):
        ks = k0 + jnp.arange(every)
        c, _ = jax.lax.scan(lambda cc, k: (one(cc, k), None), c, ks, unroll=settings.unroll)
        return c, (c.theta, c.theta_dot, c.friction)

    if settings.checkpoint:
        sample = jax.checkpoint(sample)
    starts = jnp.arange(n_samples) * every
    return jax.lax.scan(sample, carry, starts)
