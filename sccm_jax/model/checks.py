"""Argument checks of the public API: shape, real dtype and finiteness, as `InputError`.

One rule for every public function that takes joint angles, velocities, motor take-ups,
tensions or wrenches:

* eager (concrete) arguments are checked at once: a wrong shape, a non-numeric or complex
  array, NaN or inf raise `InputError` naming the argument, before any computation;
* traced arguments (inside `jax.jit`, `jax.vmap`, `jax.grad` of the traced value, `lax.scan`
  bodies) have no value yet: the shape and dtype are still checked at trace time, finiteness
  cannot be. There a non-finite input propagates by IEEE arithmetic to non-finite outputs (the
  model has no `where` that would hide it), so ``~jnp.isfinite(out)`` is the flag; to turn it
  into an error inside a compiled function, wrap it with
  ``jax.experimental.checkify.checkify(fn, errors=checkify.nan_checks)`` (see
  tests/test_checks.py).

Integer arrays are promoted to float64; floating arrays keep their dtype (float32 stays an
explicit choice).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError


def is_traced(x) -> bool:
    """Whether `x` is a JAX tracer (no concrete value at this point)."""
    return isinstance(x, jax.core.Tracer)


def real_array(x, name: str) -> jax.Array:
    """`x` as a real floating JAX array (ints and bools -> float64); InputError otherwise."""
    if not is_traced(x):
        try:
            host = np.asarray(x)
        except (TypeError, ValueError) as e:
            raise InputError(name, f"must be an array of numbers ({e})") from None
        if host.dtype == object or not (
            np.issubdtype(host.dtype, np.number) or host.dtype == np.bool_
        ):
            raise InputError(name, f"must be an array of numbers, got dtype {host.dtype}")
    x = jnp.asarray(x)
    if jnp.issubdtype(x.dtype, jnp.complexfloating):
        raise InputError(name, f"must be real, got dtype {x.dtype}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.float64)
    return x


def finite(x: jax.Array, name: str) -> jax.Array:
    """`x`, after checking (when concrete) that every entry is finite."""
    if not is_traced(x) and not np.all(np.isfinite(np.asarray(x))):
        raise InputError(name, "must be finite (got NaN or inf)")
    return x


def vector(x, shape: tuple[int, ...], name: str, detail: str = "") -> jax.Array:
    """`x` as a finite real array of exactly `shape`; InputError naming `name` otherwise."""
    x = real_array(x, name)
    if x.shape != tuple(shape):
        raise InputError(name, f"must have shape {tuple(shape)}{detail}, got {x.shape}")
    return finite(x, name)


def check_theta(arm, theta, name: str = "theta") -> jax.Array:
    """Joint angles (or rates) of `arm`: a finite real array of shape (2N,) [rad]."""
    return vector(theta, (2 * arm.n_joints,), name, " for this arm")
