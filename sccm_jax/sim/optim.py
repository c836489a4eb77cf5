"""Gradient-based optimizers in jax.numpy: projected Adam with a feasibility safeguard, and the
vmap random search it is compared against.

Bounds are treated by projection (``x <- clip(x, lower, upper)`` after each step); general
inequality constraints ``g(x) >= 0`` by a logarithmic barrier added to the objective
(`log_barrier`). A barrier is infinite outside the feasible set, so a step that lands there is
rejected and retried from the last accepted point with half the step (one model evaluation per
iteration either way). Everything runs in one `lax.scan`: `adam` is jit-compatible.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError


class OptimizeResult(NamedTuple):
    """Outcome of `adam`; histories have one row per model evaluation (``steps + 1`` rows)."""

    x: jax.Array  # (n,) best accepted point
    value: jax.Array  # () objective at x
    history_x: jax.Array  # (steps + 1, n) evaluated points
    history_value: jax.Array  # (steps + 1,) objective at those points (inf where infeasible)
    history_accepted: jax.Array  # (steps + 1,) bool: the point was accepted
    history_grad_norm: jax.Array  # (steps + 1,) |gradient| in normalized coordinates


def log_barrier(margins: jax.Array, weight: float | jax.Array) -> jax.Array:
    """``-weight * sum(log(g))`` for constraints ``g >= 0``; ``+inf`` where any ``g <= 0``.

    `margins` should be normalized (order 1 at the nominal point) so that `weight` sets the
    relative size of the barrier against the objective.
    """
    g = jnp.asarray(margins)
    safe = jnp.where(g > 0, g, 1.0)
    return jnp.where(jnp.all(g > 0), -weight * jnp.sum(jnp.log(safe)), jnp.inf)


def _box(x0: jax.Array, lower, upper) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Validated bounds and the per-coordinate scale (box width, or 1 where unbounded)."""
    x0 = jnp.asarray(x0, dtype=jnp.float64)
    lo = jnp.broadcast_to(jnp.asarray(-jnp.inf if lower is None else lower, x0.dtype), x0.shape)
    hi = jnp.broadcast_to(jnp.asarray(jnp.inf if upper is None else upper, x0.dtype), x0.shape)
    width = hi - lo
    scale = jnp.where(jnp.isfinite(width), width, 1.0)
    return lo, hi, scale


def adam(
    fun: Callable[[jax.Array], jax.Array],
    x0: jax.Array,
    *,
    steps: int,
    learning_rate: float = 0.05,
    final_learning_rate: float | None = None,
    lower=None,
    upper=None,
    b1: float = 0.9,
    b2: float = 0.999,
    eps: float = 1e-8,
) -> OptimizeResult:
    """Minimize a scalar `fun` by Adam (Kingma & Ba 2015) with box bounds by projection.

    The update works in coordinates normalized by the box width (``u = x / (upper - lower)``,
    1 where unbounded), so `learning_rate` is a fraction of the box. The rate decays
    geometrically from `learning_rate` to `final_learning_rate` (default: 1e-2 of it). A
    non-finite value (e.g. a barrier's outside) rejects the step and halves the rate from there
    on. `x0` must lie inside the bounds and give a finite value (callers check
    ``history_value[0]``).
    """
    if steps < 1:
        raise InputError("steps", f"must be at least 1, got {steps}")
    lo, hi, scale = _box(x0, lower, upper)
    x0 = jnp.asarray(x0, dtype=jnp.float64)
    lr_end = learning_rate * 1e-2 if final_learning_rate is None else final_learning_rate
    decay = (lr_end / learning_rate) ** (1.0 / max(steps - 1, 1))
    value_and_grad = jax.value_and_grad(lambda u: fun(u * scale))

    def propose(x, m, v, t, shrink):
        mhat, vhat = m / (1 - b1**t), v / (1 - b2**t)
        rate = learning_rate * decay ** (t - 1) * shrink
        return jnp.clip(x - scale * rate * mhat / (jnp.sqrt(vhat) + eps), lo, hi)

    f0, g0 = value_and_grad(x0 / scale)
    m0, v0 = (1 - b1) * g0, (1 - b2) * g0**2
    start = (x0, f0, m0, v0, jnp.asarray(1.0), jnp.asarray(1.0), propose(x0, m0, v0, 1.0, 1.0))

    def step(carry, _):
        x, f, m, v, t, shrink, cand = carry
        fc, gc = value_and_grad(cand / scale)
        ok = jnp.isfinite(fc) & jnp.all(jnp.isfinite(gc))
        gc = jnp.where(ok, gc, 0.0)
        t_new = jnp.where(ok, t + 1, t)
        m_new = jnp.where(ok, b1 * m + (1 - b1) * gc, m)
        v_new = jnp.where(ok, b2 * v + (1 - b2) * gc**2, v)
        x_new, f_new = jnp.where(ok, cand, x), jnp.where(ok, fc, f)
        shrink_new = jnp.where(ok, shrink, 0.5 * shrink)
        nxt = propose(x_new, m_new, v_new, t_new, shrink_new)
        row = (cand, jnp.where(jnp.isfinite(fc), fc, jnp.inf), ok, jnp.linalg.norm(gc))
        return (x_new, f_new, m_new, v_new, t_new, shrink_new, nxt), row

    _, (xs, fs, oks, gns) = jax.lax.scan(step, start, None, length=steps)
    hx = jnp.concatenate([x0[None], xs])
    hf = jnp.concatenate([f0[None], fs])
    hok = jnp.concatenate([jnp.array([True]), oks])
    hg = jnp.concatenate([jnp.linalg.norm(g0)[None], gns])
    best = jnp.argmin(jnp.where(hok, hf, jnp.inf))
    return OptimizeResult(hx[best], hf[best], hx, hf, hok, hg)


class SearchResult(NamedTuple):
    """Outcome of `random_search`: the best of `values` and where it was."""

    x: jax.Array  # (n,)
    value: jax.Array  # ()
    points: jax.Array  # (evaluations, n)
    values: jax.Array  # (evaluations,)
    aux: Any = None  # `fun`'s auxiliary output at every point (``has_aux``), stacked


def random_search(
    fun: Callable[[jax.Array], jax.Array],
    lower: jax.Array,
    upper: jax.Array,
    evaluations: int,
    key: jax.Array,
    batch_size: int | None = None,
    has_aux: bool = False,
) -> SearchResult:
    """Evaluate `fun` at `evaluations` points uniform in the box, batched with `vmap`.

    `batch_size` bounds memory: points are evaluated `batch_size` at a time (`lax.map`); without
    it they are evaluated one after another by one compiled call. Non-finite values count as
    infeasible. With `has_aux`, `fun` returns ``(value, aux)`` and `SearchResult.aux` holds the
    aux pytree of every point (leading axis: the points).
    """
    try:  # checked when the bounds are concrete (they usually are)
        finite = bool(np.all(np.isfinite(np.asarray(upper) - np.asarray(lower))))
    except jax.errors.TracerArrayConversionError:
        finite = True
    if not finite:
        raise InputError("bounds", "random search needs finite lower and upper bounds")
    lo, hi = jnp.asarray(lower, jnp.float64), jnp.asarray(upper, jnp.float64)
    points = lo + (hi - lo) * jax.random.uniform(key, (evaluations, lo.size), jnp.float64)
    out = jax.lax.map(fun, points, batch_size=batch_size)
    values, aux = out if has_aux else (out, None)
    values = jnp.where(jnp.isfinite(values), values, jnp.inf)
    best = jnp.argmin(values)
    return SearchResult(points[best], values[best], points, values, aux)
