"""Projected Adam with a barrier safeguard, and the random search (sccm_jax.sim.optim)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sccm_jax  # noqa: F401  (float64)
from sccm_jax.errors import InputError
from sccm_jax.sim.optim import adam, log_barrier, random_search

A = jnp.array([[3.0, 1.0, 0.2], [1.0, 2.0, -0.4], [0.2, -0.4, 1.5]])


def quadratic(centre):
    return lambda x: 0.5 * (x - centre) @ A @ (x - centre)


def test_unconstrained_optimum_inside_the_box():
    c = jnp.array([0.3, -0.2, 0.7])
    res = adam(quadratic(c), jnp.zeros(3), steps=400, learning_rate=0.05, lower=-1.0, upper=1.0)
    assert np.asarray(res.x) == pytest.approx(np.asarray(c), abs=1e-6)
    assert res.history_value.shape == (401,) and bool(jnp.all(res.history_accepted))
    assert float(res.value) == pytest.approx(0.0, abs=1e-10)


def test_active_bound_gives_the_constrained_optimum():
    """Optimum outside the box in x0: x0 sits on the bound, the rest solves the reduced system
    ``A[1:, 1:] x_rest = A[1:, 1:] c_rest - A[1:, 0] (bound - c0)`` (KKT, closed form)."""
    c = jnp.array([0.3, -0.2, 0.7])
    bound = 0.6
    res = adam(
        quadratic(c),
        jnp.full(3, 0.7),
        steps=500,
        learning_rate=0.05,
        lower=jnp.array([bound, -1.0, -1.0]),
        upper=1.0,
    )
    rest = np.asarray(c[1:]) - np.linalg.solve(np.asarray(A[1:, 1:]), np.asarray(A[1:, 0])) * (
        bound - float(c[0])
    )
    assert float(res.x[0]) == bound
    assert np.asarray(res.x[1:]) == pytest.approx(rest, abs=1e-6)


def test_barrier_optimum_and_rejected_steps():
    """min (x - 2)^2 - w log(1 - x): stationary point 2 (x - 2)(1 - x) + w = 0 (closed form).
    A first step of half the box lands past the barrier: it is rejected, the rate halved."""
    w = 0.1
    f = lambda x: (x[0] - 2.0) ** 2 + log_barrier(jnp.array([1.0 - x[0]]), w)  # noqa: E731
    res = adam(f, jnp.array([0.9]), steps=400, learning_rate=0.5, lower=-3.0, upper=3.0)
    exact = min(np.roots([-2.0, 6.0, -4.0 + w]))
    assert not bool(res.history_accepted[1])
    assert not np.isfinite(float(res.history_value[1]))
    assert float(res.x[0]) == pytest.approx(exact, abs=1e-6)
    assert float(res.x[0]) < 1.0


def test_log_barrier_is_infinite_outside():
    assert float(log_barrier(jnp.array([0.5, 1.0]), 2.0)) == pytest.approx(-2.0 * np.log(0.5))
    assert not np.isfinite(float(log_barrier(jnp.array([0.5, -1e-9]), 2.0)))
    g = jax.grad(lambda m: log_barrier(m, 1.0))(jnp.array([0.5, 2.0]))
    assert np.asarray(g) == pytest.approx([-2.0, -0.5])


def test_adam_under_jit_and_bad_steps():
    c = jnp.array([0.1, 0.2, 0.3])
    run = jax.jit(lambda x0: adam(quadratic(c), x0, steps=300, lower=-1.0, upper=1.0).x)
    assert np.asarray(run(jnp.zeros(3))) == pytest.approx(np.asarray(c), abs=1e-5)
    with pytest.raises(InputError, match="steps"):
        adam(quadratic(c), jnp.zeros(3), steps=0)


def test_random_search_is_the_best_of_its_points():
    c = jnp.array([0.3, -0.2, 0.7])
    f = quadratic(c)
    key = jax.random.PRNGKey(4)
    res = random_search(f, -jnp.ones(3), jnp.ones(3), 200, key, batch_size=64)
    values = np.asarray(jax.vmap(f)(res.points))
    assert res.points.shape == (200, 3)
    assert np.all(np.abs(np.asarray(res.points)) <= 1.0)
    assert np.asarray(res.values) == pytest.approx(values, rel=1e-12)
    assert float(res.value) == pytest.approx(values.min(), rel=1e-12)
    again = random_search(f, -jnp.ones(3), jnp.ones(3), 200, key)
    assert np.array_equal(np.asarray(again.x), np.asarray(res.x))
    with pytest.raises(InputError, match="finite"):
        random_search(f, -jnp.inf * jnp.ones(3), jnp.ones(3), 10, key)
