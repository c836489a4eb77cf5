"""Dense linear algebra that never deadlocks XLA:CPU: one LAPACK call per matrix, under any vmap.

The deadlock this module removes (issue 17). On the CPU, jaxlib 0.10.0 - 0.11.0 runs a batched
LAPACK custom call (``lapack_dgetrf_ffi``, ``dtrsm``, ``dpotrf``, ``dsyevd``, ``dgesdd``, ...: what
`jax.vmap` makes of `jnp.linalg.solve`, `cholesky`, `eigh`, ...) through ``ParallelBatchMap``
(jaxlib/cpu/lapack_kernels.cc): when the batch costs more than ~2e5 flop (two 60 x 60 LUs already
do) it splits the batch into chunks, `Schedule`s every chunk on XLA's intra-op Eigen pool and
blocks its own thread in ``BlockingCounter::Wait`` until they are done. But the custom call
itself runs on a worker of that same pool whenever XLA's thunk executor dispatched it there
(independent thunks, the bodies of loops, one program per device under `shard_map`). Once every
worker of the pool (one per core) is blocked in such a wait, the chunks they wait for have no
thread left to run on: the process hangs for good. On a 2-core machine two concurrent batched
calls suffice, e.g. the LU of `sim` step on 2 forced host devices. Upstream stopped the fan-out
in open-source builds after 0.11.0 (jax commit 8599924, "Don't try to parallelize LAPACK kernels
in opensource builds", from jax issue #36927: it was no faster either).

The fix, at that depth: every LAPACK call made here on the CPU sees ONE matrix.
``ParallelBatchMap`` then takes its inline branch (``chunk_size >= batch_count``) and never waits
on the pool, whatever the vmap, the device count, the thread count or the order XLA schedules
thunks in. Under `vmap` the factorizations below (`per_matrix`) become, on the CPU, a `lax.map`
over the batch, one call per matrix -- numerically the same LAPACK routine on the same matrix as
the batched kernel's own per-matrix loop; on other platforms (`lax.platform_dependent`) they
keep their batched form (cuSOLVER on a GPU has no such pool). A loop has no reverse-mode rule,
so every factorization here is used forward only and the derivatives are built from it:

* solves are `lax.custom_linear_solve` (matvec with the matrix, solve and transpose-solve from
  the factorization), so JAX differentiates through the matrix-vector product and never
  transposes a LAPACK call (this is how `jnp.linalg.solve` is built too);
* `cholesky`, `eigh` and `pinv` have `jax.custom_jvp` rules made of those solves and of matrix
  products (the rules of `jax.lax.linalg` / `jnp.linalg`, restated), linear in the tangent.

Everything is jit/vmap/grad (forward and reverse) compatible; arrays may carry leading batch
axes. Use these instead of `jnp.linalg` / `jax.scipy.linalg` in model code (a test greps for it).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.custom_batching import custom_vmap


def _leading(fn, core: int):
    """`fn` applied over the leading axes of its first argument beyond `core` dims."""

    def wrapped(a, *rest):
        if a.ndim > core:
            return jax.vmap(lambda ai, *ri: wrapped(ai, *ri))(a, *rest)
        return fn(a, *rest)

    return wrapped


# -- forward-only factorizations, one LAPACK call per matrix under any vmap ---------------------


def per_matrix(f):
    """`f` (one matrix in, LAPACK inside) whose `vmap` is, on the CPU, a loop of single-matrix
    calls (`lax.map`; nested vmaps loop again), and on other platforms f's own batched form
    (cuSOLVER's batched kernels on a GPU: no loop there). Forward only: no derivative rule
    (the differentiable operations below use it on primal values only)."""
    g = custom_vmap(f)

    @g.def_vmap
    def rule(axis_size, in_batched, *args):
        mapped = [x for x, b in zip(args, in_batched, strict=True) if b]

        def merged(m):
            it = iter(m)
            return [next(it) if b else x for x, b in zip(args, in_batched, strict=True)]

        def loop(*m):
            return lax.map(lambda one: g(*merged(one)), tuple(m))

        def native(*m):
            return jax.vmap(lambda *one: f(*merged(one)))(*m)

        out = lax.platform_dependent(*mapped, cpu=loop, default=native)
        return out, jax.tree.map(lambda _: True, out)

    return g


def _lu_solve_one(lu, perm, b, transpose: bool):
    """x with ``P^T L U x = b`` (or its transpose) from `lax.linalg.lu` of one matrix."""
    tri = lax.linalg.triangular_solve
    x = b.reshape(b.shape[0], -1)
    if transpose:
        x = tri(lu, x, left_side=True, lower=False, transpose_a=True)
        x = tri(lu, x, left_side=True, lower=True, unit_diagonal=True, transpose_a=True)
        x = jnp.zeros_like(x).at[perm].set(x)
    else:
        x = tri(lu, x[perm], left_side=True, lower=True, unit_diagonal=True)
        x = tri(lu, x, left_side=True, lower=False)
    return x.reshape(b.shape)


_lu = per_matrix(lambda a: lax.linalg.lu(a))
_lu_solve = per_matrix(lambda lu, perm, b: _lu_solve_one(lu, perm, b, False))
_lu_solve_t = per_matrix(lambda lu, perm, b: _lu_solve_one(lu, perm, b, True))
_cholesky = per_matrix(lambda a: lax.linalg.cholesky(a, symmetrize_input=True))
_eigh = per_matrix(lambda a: lax.linalg.eigh(a, symmetrize_input=True))
_pinv = per_matrix(lambda a: jnp.linalg.pinv(a))


def _trsm(lower: bool, transpose: bool):
    def one(t, b):
        x = lax.linalg.triangular_solve(
            t, b.reshape(b.shape[0], -1), left_side=True, lower=lower, transpose_a=transpose
        )
        return x.reshape(b.shape)

    return per_matrix(one)


_TRSM = {(lo, tr): _trsm(lo, tr) for lo in (False, True) for tr in (False, True)}


def _symmetrize(x):
    return 0.5 * (x + x.T)


# -- differentiable operations -----------------------------------------------------------------


class LUFactors(NamedTuple):
    """An LU factorization with partial pivoting (`lu_factor`): the matrix (..., n, n), its
    packed factors (..., n, n) and the row permutation (..., n). A pytree (a `lax.scan` or
    `lax.while_loop` carry may hold it, so one factorization serves many solves)."""

    matrix: jax.Array
    lu: jax.Array
    perm: jax.Array


def _factor(a):
    lu, _, perm = _lu(a)
    return LUFactors(a, lu, perm)


def lu_factor(a) -> LUFactors:
    """LU of a (..., n, n) for `lu_solve`, one LAPACK call per matrix under any vmap. Held
    constant: no derivative flows into the factors (`lax.stop_gradient` of a)."""
    return _leading(_factor, 2)(lax.stop_gradient(jnp.asarray(a)))


def _lu_solve_custom(factors: LUFactors, b):
    lu, perm = factors.lu, factors.perm
    return lax.custom_linear_solve(
        lambda x: factors.matrix @ x,
        b,
        solve=lambda _, x: _lu_solve(lu, perm, x),
        transpose_solve=lambda _, x: _lu_solve_t(lu, perm, x),
    )


def lu_solve(factors: LUFactors, b):
    """x with ``A x = b`` from ``factors = lu_factor(A)``: b (..., n) or (..., n, k). Linear
    in b and differentiable in b (forward and reverse); A is a constant. Reusing the factors
    costs two triangular solves (O(n^2)) against the O(n^3) of a factorization."""
    factors, b = LUFactors(*map(jnp.asarray, factors)), jnp.asarray(b)
    if factors.matrix.ndim > 2:
        return jax.vmap(lu_solve)(factors, b)
    return _lu_solve_custom(factors, b)


def _solve(a, b):
    lu, _, perm = _lu(lax.stop_gradient(a))
    return _lu_solve_custom(LUFactors(a, lu, perm), b)


def solve(a, b):
    """x with ``a x = b``: a (..., n, n), b (..., n) or (..., n, k) (LU with partial pivoting)."""
    return _leading(_solve, 2)(jnp.asarray(a), jnp.asarray(b))


def inv(a):
    """``a^-1`` for a (..., n, n)."""
    a = jnp.asarray(a)
    return solve(a, jnp.broadcast_to(jnp.eye(a.shape[-1], dtype=a.dtype), a.shape))


# corrections of `refined_solve` before its test, and the test's relative size of the last one
REFINEMENTS = 5
REFINE_TOL = 1e-10


def _refine(matrix, inverse, b):
    """`refined_solve` of one system: the corrections, then the direct LU where the last one
    is not below ``REFINE_TOL |x|``. The fallback is a `while_loop` of at most one pass, so that
    under `vmap` it runs once for the whole batch when any member needs it (a `lax.cond`
    would become a select that factors every matrix every time)."""
    x = inverse @ b
    for _ in range(REFINEMENTS):
        dx = inverse @ (b - matrix @ x)
        x = x + dx
    done = jnp.linalg.norm(dx) <= REFINE_TOL * jnp.linalg.norm(x)

    def direct(carry):
        # the barrier ties the factorization to the loop's carry: loop-invariant, XLA would
        # hoist it out of the loop and factor every time
        held, _ = lax.optimization_barrier((matrix, carry[0]))
        lu, _, perm = _lu(held)
        return _lu_solve(lu, perm, b), jnp.asarray(True)

    return lax.while_loop(lambda c: ~c[1], direct, (x, done))[0]


def refined_solve(a, inverse, b):
    """x with ``a x = b`` from ``inverse``, the inverse X of a nearby matrix (a (n, n) changed
    a little since X was formed), by iterative refinement (Newton's method on ``a x = b`` with
    the held matrix X^-1)::

        x_0 = X b,   x_(k+1) = x_k + X (b - a x_k),   k < REFINEMENTS,

    whose error shrinks per correction by the spectral radius of ``I - X a``. Where the last
    correction is larger than ``REFINE_TOL |x|`` (2-norm), x is solved directly (one LU of a),
    so the answer never rests on how close a is to X^-1: it equals `solve`'s to ~REFINE_TOL
    relative. Costs 2 REFINEMENTS + 1 matrix-vector products instead of an O(n^3)
    factorization. b (n,) or (n, k); a, X (n, n) (vmap for batches).

    Differentiable in a and b as `solve` (`lax.custom_linear_solve`: the derivatives are
    solves with a and a^T, done the same way with X and X^T); X is held constant.
    """
    a, b = jnp.asarray(a), jnp.asarray(b)
    inverse = lax.stop_gradient(jnp.asarray(inverse))
    held = lax.stop_gradient(a)
    return lax.custom_linear_solve(
        lambda x: a @ x,
        b,
        solve=lambda _, x: _refine(held, inverse, x),
        transpose_solve=lambda _, x: _refine(held.T, inverse.T, x),
    )


def _solve_triangular(t, b, lower: bool):
    tri = jnp.tril(t) if lower else jnp.triu(t)
    fixed = lax.stop_gradient(t)
    return lax.custom_linear_solve(
        lambda x: tri @ x,
        b,
        solve=lambda _, x: _TRSM[lower, False](fixed, x),
        transpose_solve=lambda _, x: _TRSM[lower, True](fixed, x),
    )


def solve_triangular(t, b, *, lower: bool):
    """x with ``T x = b``, T the lower (or upper) triangle of t (..., n, n); b (..., n[, k])."""
    return _leading(lambda ti, bi: _solve_triangular(ti, bi, lower), 2)(
        jnp.asarray(t), jnp.asarray(b)
    )


def cho_solve(chol, b):
    """x with ``L L^T x = b`` from the lower Cholesky factor L (..., n, n)."""
    y = solve_triangular(chol, b, lower=True)
    return solve_triangular(jnp.swapaxes(chol, -1, -2), y, lower=False)


@jax.custom_jvp
def _cholesky_core(a):
    return _cholesky(a)


@_cholesky_core.defjvp
def _cholesky_jvp(primals, tangents):
    # dL = L phi(L^-1 dA_sym L^-T), phi: lower triangle with the diagonal halved
    (a,), (a_dot,) = primals, tangents
    chol = _cholesky_core(a)
    s = _symmetrize(a_dot)
    inner = solve_triangular(chol, solve_triangular(chol, s, lower=True).T, lower=True)
    n = a.shape[-1]
    phi = jnp.tril(inner) / (1.0 + jnp.eye(n, dtype=a.dtype))
    return chol, chol @ phi


def cholesky(a):
    """Lower Cholesky factor of the symmetric part of a (..., n, n); NaN where not positive
    definite (as `jnp.linalg.cholesky`)."""
    return _leading(_cholesky_core, 2)(jnp.asarray(a))


@jax.custom_jvp
def _eigh_core(a):
    vectors, values = _eigh(a)
    return values, vectors


@_eigh_core.defjvp
def _eigh_jvp(primals, tangents):
    # distinct eigenvalues: dw_i = v_i^T dA v_i, dV = V (F o V^T dA V), F_ij = 1 / (w_j - w_i)
    (a,), (a_dot,) = primals, tangents
    values, vectors = _eigh_core(a)
    n = a.shape[-1]
    eye = jnp.eye(n, dtype=a.dtype)
    f = 1.0 / (eye + values[None, :] - values[:, None]) - eye
    projected = vectors.T @ _symmetrize(a_dot) @ vectors
    return (values, vectors), (jnp.diagonal(projected), vectors @ (f * projected))


def eigh(a):
    """(eigenvalues ascending, eigenvectors as columns) of the symmetric part of a (..., n, n)."""
    return _leading(_eigh_core, 2)(jnp.asarray(a))


def eigvalsh(a):
    """Eigenvalues (ascending) of the symmetric part of a (..., n, n)."""
    return eigh(a)[0]


@jax.custom_jvp
def _pinv_core(a):
    return _pinv(a)


@_pinv_core.defjvp
def _pinv_jvp(primals, tangents):
    # Golub & Pereyra (1973): dP = -P dA P + P P^T dA^T (I - A P) + (I - P A) dA^T P^T P
    (a,), (a_dot,) = primals, tangents
    p = _pinv_core(a)
    m, n = a.shape
    left = jnp.eye(n, dtype=a.dtype) - p @ a
    right = jnp.eye(m, dtype=a.dtype) - a @ p
    p_dot = -p @ a_dot @ p + p @ p.T @ a_dot.T @ right + left @ a_dot.T @ p.T @ p
    return p, p_dot


def pinv(a):
    """Moore-Penrose pseudo-inverse of a (..., m, n) (SVD; `jnp.linalg.pinv`'s cut-off)."""
    return _leading(_pinv_core, 2)(jnp.asarray(a))
