"""Batched generalized-alpha rollouts whose Newton iterations do not wait for each other.

Under `jax.vmap` the step of `integrators.advance` runs in lockstep: every step of the batch
costs as many evaluations (and refactorings of the iteration matrix) as its slowest rollout
needs in that step. With the sticking law that is far above the mean: in 16 rollouts of the
paper trajectory (first 1.5 s, 2 ms) a rollout needs 5.0 evaluations per step on average,
the batch pays 13.8 and 3.7 refactorings (docs/performance.md section 11).

Here every rollout runs its own iteration of `integrators.step` as a state machine: one
"tick" is one Newton evaluation of every rollout that has one to do. A rollout whose step
converged commits it and starts its next step within the same tick, so rollouts drift apart
in time, and the batch pays for the mean rollout instead of each step's slowest one. What
cannot be spread like that is the refactoring (force Jacobians and LU, several evaluations'
cost): a rollout whose matrix is stale waits, and all waiting rollouts are refactored
together once `wait` of the live ones (or all that can go on) wait. Each rollout goes through
exactly the iterates, matrices and retries of `integrators.step` (the same functions), so its
result does not depend on the batch it runs in or on `wait`; rollouts that fail stop
evaluating.

The batch is the named `jax.vmap` axis `axis_name` (the loop conditions are `psum` over
it); without one (None) it is a single rollout. No derivatives: the rollout is computed on
stop-gradient values, and differentiating it raises `InputError` (use `integrators.advance`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sccm_jax.errors import InputError
from sccm_jax.model.arm import Arm
from sccm_jax.sim.integrators import (
    AlphaCarry,
    ForceModel,
    Newton,
    _hinge_flag,
    _kinematics,
    _newton_evaluate,
    _newton_refactor,
    _newton_start,
    _running,
    _split_guess,
    _tries_allowed,
    _unconverged,
    coefficients,
    commit,
)


class Rollout(NamedTuple):
    """One rollout's place: carry (committed at the start of its current step), newton (the
    step's iteration), tries (solves of the step so far, 1 = the first), at_predictor (the
    solve refactors after its first evaluation), spent (evaluations of the step, all its
    solves), steps (done in this call), failed_at (the step that failed, or -1), samples
    (theta, theta_dot, state) after every `output_every` steps, rescue (every solve from the
    predictor failed: it waits for the guess of two half steps, `integrators._split_guess`)."""

    carry: AlphaCarry
    newton: Newton
    tries: jax.Array
    at_predictor: jax.Array
    spent: jax.Array
    steps: jax.Array
    failed_at: jax.Array
    samples: tuple
    rescue: jax.Array


class Counts(NamedTuple):
    """What the batch ran in one call (the same for every rollout): ticks (batched Newton
    evaluations), rounds (batched refactorings of the iteration matrix) and splits (rounds
    that ran the two half steps of `integrators._split_guess`)."""

    ticks: jax.Array
    rounds: jax.Array
    splits: jax.Array


def _total(x, axis_name):
    """Sum over the batch (the named vmap axis; None: one rollout)."""
    x = x.astype(jnp.int32)
    return x if axis_name is None else jax.lax.psum(x, axis_name)


def _where(mask, new, old):
    return jax.tree.map(lambda a, b: jnp.where(mask, a, b), new, old)


def advance(
    arm: Arm,
    model: ForceModel,
    carry: AlphaCarry,
    n_samples: int,
    settings,
    axis_name: str | None = None,
    t0=0.0,
    wait: float = 0.5,
) -> tuple[AlphaCarry, tuple[jax.Array, jax.Array, jax.Array]]:
    """`integrators.advance` (``n_samples * output_every`` steps, samples (theta, theta_dot,
    state) after every `output_every`; same failures, codes and times) for a rollout of a
    batch vmapped over `axis_name`, without lockstep (module docstring). wait: refactor the
    waiting rollouts once this share of the live ones waits, in (0, 1]. The returned carry's
    `newton` is the evaluations of the last step each rollout took."""
    final, samples, _ = advance_counted(arm, model, carry, n_samples, settings, axis_name, t0, wait)
    return final, samples


def advance_counted(
    arm: Arm,
    model: ForceModel,
    carry: AlphaCarry,
    n_samples: int,
    settings,
    axis_name: str | None = None,
    t0=0.0,
    wait: float = 0.5,
) -> tuple[AlphaCarry, tuple[jax.Array, jax.Array, jax.Array], Counts]:
    """`advance` and the `Counts` of the call (ticks, refactoring rounds, half-step rounds)."""
    if not 0.0 < wait <= 1.0:
        raise InputError("wait", f"must lie in (0, 1], got {wait}")
    h = settings.time_step
    every, reuse = settings.output_every, settings.jacobian_every
    n_steps = n_samples * every
    coef = coefficients(settings.rho_inf)
    # refused at once where the arm is differentiated (not after tracing the loop's tangents)
    arm = _no_derivatives(arm)
    carry = jax.tree.map(jax.lax.stop_gradient, carry)

    def row(c: AlphaCarry):
        return (c.theta, c.theta_dot, c.friction)

    empty = jax.tree.map(lambda x: jnp.zeros((n_samples,) + jnp.shape(x), x.dtype), row(carry))
    one, zero = jnp.asarray(1), jnp.asarray(0)
    failed = carry.failure != 0  # held already: it stays so (its samples are its state)
    steps, failed_at = jnp.where(failed, n_steps, 0), jnp.where(failed, 0, -1)
    newton = _newton_start(model, carry, carry.lu, settings)
    no = jnp.asarray(False)
    start = Rollout(carry, newton, one, jnp.asarray(True), zero, steps, failed_at, empty, no)

    def live(r: Rollout):
        return r.steps < n_steps

    def now(r: Rollout):  # the start of the rollout's current step [s]
        return t0 + r.carry.step * h

    def tick(r: Rollout) -> Rollout:
        t = now(r)
        hinge = _hinge_flag(model, r.tries)
        ready = live(r) & ~r.newton.renew & ~r.rescue
        runs = ready & _running(r.newton, settings)
        evaluated = _newton_evaluate(
            arm, model, r.carry, t, settings, r.newton, r.at_predictor, hinge
        )
        c = _where(runs, evaluated, r.newton)
        spent = r.spent + runs
        ended = ready & ~c.renew & ~_running(c, settings)
        unconverged = _unconverged(c, settings)
        retry = ended & unconverged & (r.tries < _tries_allowed(model))
        rescue = r.rescue | (ended & unconverged & (r.tries == _tries_allowed(model)))
        finish = ended & ~retry & ~rescue

        # the step's end (as `integrators.step` and `integrators.advance`); the matrix in use
        # is the iteration's (`newton.lu`), the carry's own is set after the loop: a select of
        # the factors at every tick would move 60 MB at batch 1024 (docs/performance.md 12)
        theta, v, a_new = _kinematics(r.carry, c.iterate, h, coef)
        old = r.carry
        result = (theta, v, c.iterate, a_new, c.state, spent, ~unconverged, c.energy, old.lu)
        committed = commit(old, t, result, settings)
        fresh = finish & (old.failure == 0) & (committed.failure != 0)
        steps = r.steps + finish
        # a rollout that failed holds its state from here on: it stops, and its later samples
        # are filled after the loop
        steps = jnp.where(fresh, n_steps, steps)
        failed_at = jnp.where(fresh, r.steps, r.failed_at)
        record = finish & ~fresh & (steps % every == 0)
        index = jnp.maximum(steps // every - 1, 0)
        samples = jax.tree.map(
            lambda buf, x: buf.at[index].set(jnp.where(record, x, buf[index])),
            r.samples,
            row(committed),
        )
        carry_next = _where(finish, committed, old)
        restart = _newton_start(model, carry_next, c.lu, settings)
        newton = _where(finish | retry, restart, c)
        return Rollout(
            carry_next,
            newton,
            jnp.where(finish, 1, r.tries + retry),
            jnp.where(finish, steps % reuse == 0, r.at_predictor | retry),
            jnp.where(finish, 0, spent),
            steps,
            failed_at,
            samples,
            rescue,
        )

    def refactor(r: Rollout) -> Rollout:
        t = now(r)
        hinge = _hinge_flag(model, r.tries)
        fresh = _newton_refactor(arm, model, r.carry, t, settings, r.newton, hinge)
        return r._replace(newton=_where(live(r) & r.newton.renew, fresh, r.newton))

    def split(r: Rollout) -> Rollout:  # as the rescue of `integrators.step`
        t = now(r)
        guess, evaluations = _split_guess(arm, model, r.carry, t, settings, r.newton.lu)
        m = live(r) & r.rescue
        restart = _newton_start(model, r.carry, r.newton.lu, settings, guess)
        return r._replace(
            newton=_where(m, restart, r.newton),
            tries=r.tries + m,
            at_predictor=r.at_predictor | m,
            spent=r.spent + jnp.where(m, evaluations, 0),
            rescue=jnp.asarray(False),
        )

    def evaluating(r: Rollout):
        alive = _total(live(r), axis_name)
        busy = _total(live(r) & ~r.newton.renew & ~r.rescue, axis_name)
        waiting = alive - busy
        return (busy > 0) & (waiting < wait * alive)

    def counted_tick(a):
        r, n = a
        return tick(r), n._replace(ticks=n.ticks + 1)

    def round_(a):
        r, n = jax.lax.while_loop(lambda a: evaluating(a[0]), counted_tick, a)
        r = refactor(r)
        # the half steps only in rounds where some rollout needs them (psum: one branch runs)
        needed = _total(r.rescue, axis_name) > 0
        r = jax.lax.cond(needed, split, lambda r: r, r)
        return r, Counts(n.ticks, n.rounds + 1, n.splits + needed)

    counts = Counts(zero, zero, zero)
    r, counts = jax.lax.while_loop(
        lambda a: _total(live(a[0]), axis_name) > 0, round_, (start, counts)
    )
    # samples after a failure: the held state, as `integrators.advance` records it
    first = jnp.where(r.failed_at >= 0, (r.failed_at + every) // every - 1, n_samples)
    held = jnp.arange(n_samples) >= first
    samples = jax.tree.map(
        lambda buf, x: jnp.where(held.reshape((-1,) + (1,) * x.ndim), x, buf),
        r.samples,
        row(r.carry),
    )
    final = r.carry._replace(step=carry.step + n_steps, lu=r.newton.lu)
    return _no_derivatives((final, samples, counts))


@jax.custom_jvp
def _no_derivatives(result):
    """`result`, refusing to be differentiated: the iterations here carry no implicit-function
    derivative (`integrators.step` has it), and a derivative of the loop itself would be
    neither zero nor right."""
    return result


@_no_derivatives.defjvp
def _refuse(primals, tangents):
    raise InputError(
        "asynchronous.advance",
        "has no derivatives (its Newton iterations run on stop-gradient values); "
        "differentiate integrators.advance (the same rollout, in lockstep) instead",
    )
