"""sccm_jax.model.linalg: same values and derivatives as jnp.linalg, one LAPACK call per matrix
under vmap, and no deadlock on several forced host devices (issue 17)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
import pytest

from sccm_jax.model import linalg

ROOT = Path(__file__).resolve().parents[1]


def _data():
    k = jax.random.split(jax.random.PRNGKey(0), 4)
    a = jax.random.normal(k[0], (5, 6, 6)) + 6 * jnp.eye(6)
    spd = a @ jnp.swapaxes(a, -1, -2) + jnp.eye(6)
    return a, spd, jax.random.normal(k[1], (5, 6)), jax.random.normal(k[2], (5, 6, 3))


CASES = {
    "solve": (lambda a, s, b, m: (a, b), linalg.solve, jnp.linalg.solve),
    "solve_matrix": (lambda a, s, b, m: (a, m), linalg.solve, jnp.linalg.solve),
    "inv": (lambda a, s, b, m: (a,), linalg.inv, jnp.linalg.inv),
    "solve_triangular_lower": (
        lambda a, s, b, m: (a, m),
        lambda t, y: linalg.solve_triangular(t, y, lower=True),
        lambda t, y: jsl.solve_triangular(t, y, lower=True),
    ),
    "solve_triangular_upper": (
        lambda a, s, b, m: (a, b),
        lambda t, y: linalg.solve_triangular(t, y, lower=False),
        lambda t, y: jsl.solve_triangular(t, y, lower=False),
    ),
    "cholesky": (lambda a, s, b, m: (s,), linalg.cholesky, jnp.linalg.cholesky),
    "cho_solve": (
        lambda a, s, b, m: (s, m),
        lambda s, y: linalg.cho_solve(linalg.cholesky(s), y),
        lambda s, y: jsl.cho_solve((jnp.linalg.cholesky(s), True), y),
    ),
    "eigvalsh": (lambda a, s, b, m: (s,), linalg.eigvalsh, jnp.linalg.eigvalsh),
    # eigenvectors are defined up to sign
    "eigh_vectors": (
        lambda a, s, b, m: (s,),
        lambda s: jnp.abs(linalg.eigh(s)[1]),
        lambda s: jnp.abs(jnp.linalg.eigh(s)[1]),
    ),
    "pinv": (lambda a, s, b, m: (a[:, :4, :3],), linalg.pinv, jnp.linalg.pinv),
}


@pytest.mark.parametrize("name", list(CASES))
def test_values_and_derivatives_match_jnp_linalg(name):
    pick, ours, ref = CASES[name]
    args = pick(*_data())

    def loss(f):
        return lambda *z: jnp.sum(jnp.sin(jax.vmap(f)(*z)))

    argnums = tuple(range(len(args)))
    np.testing.assert_allclose(jax.jit(jax.vmap(ours))(*args), jax.vmap(ref)(*args), atol=1e-12)
    for g_ours, g_ref in zip(
        jax.grad(loss(ours), argnums)(*args), jax.grad(loss(ref), argnums)(*args), strict=True
    ):
        np.testing.assert_allclose(g_ours, g_ref, atol=1e-10)
    fwd_ours = jax.jacfwd(lambda z: jax.vmap(ours)(z, *args[1:]))(args[0])
    fwd_ref = jax.jacfwd(lambda z: jax.vmap(ref)(z, *args[1:]))(args[0])
    np.testing.assert_allclose(fwd_ours, fwd_ref, atol=1e-10)


def test_leading_axes_and_failures_as_jnp():
    a, spd, b, _ = _data()
    np.testing.assert_allclose(linalg.solve(a, b), jax.vmap(jnp.linalg.solve)(a, b), atol=1e-12)
    assert linalg.inv(a).shape == (5, 6, 6)
    # not positive definite: NaN in the factor, as jnp.linalg
    np.testing.assert_array_equal(linalg.cholesky(-spd[0]), jnp.linalg.cholesky(-spd[0]))
    assert bool(jnp.isnan(linalg.cholesky(-spd[0])[0, 0]))


def _lapack_batch_dims(fn, *args, platform: str = "cpu") -> list[tuple[str, str]]:
    """(target, num_batch_dims) of every LAPACK / cuSOLVER custom call in the program of `fn`
    lowered for `platform` (lowering needs no device of that platform)."""
    lowered = jax.jit(fn).trace(*args).lower(lowering_platforms=(platform,))
    pattern = r"custom_call @((?:lapack|cusolver)_\w+)\(.*?num_batch_dims = \"(\d+)\""
    calls = re.findall(pattern, lowered.as_text())
    assert calls, "no LAPACK call found: the check would be empty"
    return calls


def test_nested_vmaps_loop_on_the_cpu_and_stay_batched_on_a_gpu():
    a, spd, b, _ = _data()
    a2, b2 = jnp.stack([a, a]), jnp.stack([b, b])  # (2, 5, 6, 6): two vmap levels
    twice = jax.vmap(jax.vmap(linalg.solve))
    np.testing.assert_allclose(twice(a2, b2), jax.vmap(jax.vmap(jnp.linalg.solve))(a2, b2))
    assert all(dims == "0" for _, dims in _lapack_batch_dims(twice, a2, b2))
    # on a GPU the factorizations keep their batched cuSOLVER form (no loop, no such pool)
    gpu = _lapack_batch_dims(jax.vmap(linalg.solve), a, b, platform="cuda")
    assert ("cusolver_getrf_ffi", "1") in gpu, gpu


def test_vmapped_operations_emit_unbatched_lapack_calls():
    a, spd, b, m = _data()
    for fn, args in [
        (jax.vmap(linalg.solve), (a, b)),
        (jax.vmap(jax.grad(lambda x, y: jnp.sum(linalg.solve(x, y)))), (a, b)),
        (jax.vmap(linalg.cholesky), (spd,)),
        (jax.vmap(jax.grad(lambda s: jnp.sum(linalg.eigvalsh(s) ** 2))), (spd,)),
        (jax.vmap(linalg.pinv), (a[:, :4, :3],)),
    ]:
        calls = _lapack_batch_dims(fn, *args)
        assert all(dims == "0" for _, dims in calls), calls
    # the reference: jnp.linalg batches the call (the form that deadlocked)
    assert _lapack_batch_dims(jax.vmap(jnp.linalg.solve), a, b)[0] == ("lapack_dgetrf_ffi", "1")


def test_vmapped_dynamics_step_and_its_gradient_emit_unbatched_lapack_calls(small_arm):
    """The model's hot path as the studies run it (vmap over samples, reverse mode for the
    sensitivities): every LAPACK call is on one matrix."""
    from sccm_jax.sim import rollout as dy

    arm = small_arm
    motor = jnp.zeros(arm.n_cables)
    force_fn = dy.cable_force_fn(arm, jnp.array([0.0, 1.0]), jnp.stack([motor, motor]))
    settings = dy.Settings("linear_implicit_midpoint", 1e-3, output_every=2, jacobian_every=2)

    def final(theta0):
        carry = dy.initial_carry(theta0, None)
        carry, (theta, _) = dy.advance(arm, force_fn, carry, 2, settings)
        return jnp.sum(theta[-1] ** 2)

    thetas = 0.01 * jnp.ones((3, 2 * arm.n_joints))
    for fn in (jax.vmap(final), jax.vmap(jax.grad(final))):
        calls = _lapack_batch_dims(fn, thetas)
        assert all(dims == "0" for _, dims in calls), calls


_LAPACK_OUTSIDE = re.compile(
    r"jnp\.linalg\.(?!norm\b)\w+|jax\.scipy\.linalg|lax\.linalg|from jax\.numpy import linalg"
)


def test_model_code_uses_only_sccm_linalg():
    """Every LAPACK call goes through sccm_jax.model.linalg (the deadlock fix): no jnp.linalg other
    than `norm` (no LAPACK), no jax.scipy.linalg, no lax.linalg elsewhere in the package."""
    offenders = []
    for path in (ROOT / "sccm_jax").rglob("*.py"):
        if path.name == "linalg.py" and path.parent.name == "model":
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            if _LAPACK_OUTSIDE.search(code) and not code.strip().startswith(('"', "'", "`")):
                offenders.append(f"{path.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


# -- the deadlock itself, in subprocesses with forced host devices -------------------------------

_ROLLOUT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp
    import sccm_jax
    from sccm_jax.model import linalg
    from sccm_jax.batch import map_samples

    N = 60  # 2N of the paper's 30-joint arm: the step's (2N, 2N) system

    def sample(static, data, i):
        # independent LU solves in the body of a scan (as in the implicit step): XLA's thunk
        # executor may run them at once on its intra-op pool
        a = data + 0.01 * i * jnp.eye(N)
        def body(x, _):
            ys = [linalg.solve(a + (1e-3 * k) * jnp.outer(x, x), x + k) for k in range(4)]
            return 0.02 * sum(ys), None
        return jax.lax.scan(body, jnp.zeros(N), None, length=100)[0]

    data = jax.random.normal(jax.random.PRNGKey(0), (N, N)) + N * jnp.eye(N)
    n_dev = jax.device_count()
    out = map_samples(sample, n=8 * n_dev, chunk=8 * n_dev, data=data, batch=8)
    assert out.shape == (8 * n_dev, N) and bool(jnp.all(jnp.isfinite(out)))
    print("ok", n_dev)
    """
)


def _run(args, devices: int, timeout: float) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("JAX_PLATFORMS", None)
    try:
        return subprocess.run(
            [sys.executable, *args],
            cwd=ROOT,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"deadlock: no result in {timeout:.0f} s on {devices} forced host devices")


@pytest.mark.parametrize("devices", [2, 4])
def test_batched_solves_in_a_sharded_scan_finish(devices):
    """The mechanism at the study's size: 4 independent solves of 8 vmapped 60 x 60 systems per
    scan step, sharded over forced host devices (~10 s). With jnp.linalg.solve in place of
    linalg.solve this hung for good, 3 of 3 runs on 2 and on 4 devices (jaxlib 0.10.2, 2
    cores); on 1 device it passed."""
    res = _run(["-c", _ROLLOUT], devices, timeout=180)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"ok {devices}" in res.stdout


@pytest.mark.parametrize("devices", [2, pytest.param(4, marks=pytest.mark.slow)])
def test_montecarlo_quick_study_finishes_on_forced_devices(devices, tmp_path):
    """The command of issue 17 at its smallest setting that hung (batch 4: the LU batch is then
    split over the pool), on 2 and 4 forced host devices (the old code hung on both; about a
    minute each on a quiet 2-core machine: the 4-device case is marked slow)."""
    out = tmp_path / "mc"
    args = ["-m", "sccm_jax.cli", "montecarlo", "--study", "configs/studies/slit_mc.toml"]
    args += ["--quick", "--samples", "4", "--batch", "4", "--chunk", str(4 * devices)]
    args += ["--seed", "3", "--sensitivity-samples", "0", "--out", str(out)]
    res = _run(args, devices, timeout=480)
    assert res.returncode == 0, res.stderr[-3000:]
    assert (out / "summary.json").is_file()


def test_lu_factor_solve_pair_reuses_one_factorization():
    """`lu_factor` once, `lu_solve` many times (the Newton iterations of sim.integrators): the
    values and the derivative in b of jnp.linalg.solve, and under vmap every LAPACK call is on
    one matrix (the getrf once, not once per solve)."""
    a, _, b, m = _data()
    factors = jax.vmap(linalg.lu_factor)(a)
    for rhs in (b, m):
        np.testing.assert_allclose(
            jax.vmap(linalg.lu_solve)(factors, rhs), jax.vmap(jnp.linalg.solve)(a, rhs), atol=1e-12
        )
    ref = jax.vmap(jnp.linalg.solve)(a, b)
    np.testing.assert_allclose(linalg.lu_solve(factors, b), ref, atol=1e-12)  # leading axes

    def loss(solver):
        return lambda y: jnp.sum(jnp.sin(jax.vmap(solver)(a, y)))

    reused = loss(lambda ai, yi: linalg.lu_solve(linalg.lu_factor(ai), yi))
    expected = jax.grad(loss(jnp.linalg.solve))(b)
    np.testing.assert_allclose(jax.grad(reused)(b), expected, atol=1e-10)

    def three_solves(ai, yi):
        f = linalg.lu_factor(ai)
        x = linalg.lu_solve(f, yi)
        return linalg.lu_solve(f, linalg.lu_solve(f, x) + yi)

    calls = _lapack_batch_dims(jax.vmap(three_solves), a, b)
    assert all(dims == "0" for _, dims in calls), calls
    assert sum(target == "lapack_dgetrf_ffi" for target, _ in calls) == 1, calls


def _near_inverses(a, size):
    noise = jax.random.normal(jax.random.PRNGKey(7), a.shape)
    return jnp.linalg.inv(a + size * noise)


def test_refined_solve_is_the_direct_solve_with_its_derivatives():
    """From the inverse of a nearby matrix (the window's first step, `sim.linear_implicit`):
    the values and derivatives of jnp.linalg.solve, for vector and matrix right sides; from an
    inverse too far for the refinement to converge (members 0 and 3: a scaled identity), the
    direct LU, also inside a vmap whose other members converge."""
    a, _, b, m = _data()
    near = _near_inverses(a, 1e-3)
    mixed = near.at[0].set(0.1 * jnp.eye(6)).at[3].set(0.1 * jnp.eye(6))
    for inverse in (near, mixed):
        for rhs in (b, m):
            ref = jax.vmap(jnp.linalg.solve)(a, rhs)
            ours = jax.jit(jax.vmap(linalg.refined_solve))(a, inverse, rhs)
            np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-13)
        # unbatched, the far member alone
        np.testing.assert_allclose(
            linalg.refined_solve(a[0], mixed[0], b[0]), jnp.linalg.solve(a[0], b[0]), rtol=1e-12
        )

        def refined(x, y, inverse=inverse):
            return jnp.sum(jnp.sin(jax.vmap(linalg.refined_solve)(x, inverse, y)))

        def direct(x, y):
            return jnp.sum(jnp.sin(jax.vmap(jnp.linalg.solve)(x, y)))

        grads = zip(jax.grad(refined, (0, 1))(a, b), jax.grad(direct, (0, 1))(a, b), strict=True)
        for g_ours, g_ref in grads:
            np.testing.assert_allclose(g_ours, g_ref, rtol=1e-10, atol=1e-12)
        fwd = jax.jacfwd(lambda x, i=inverse: jax.vmap(linalg.refined_solve)(x, i, b))(a)
        fwd_ref = jax.jacfwd(lambda x: jax.vmap(jnp.linalg.solve)(x, b))(a)
        np.testing.assert_allclose(fwd, fwd_ref, rtol=1e-10, atol=1e-12)


def test_refined_solve_factors_only_inside_its_fallback():
    """The direct LU of `refined_solve` sits in the body of its fallback loop in the compiled
    program, not hoisted out of it (XLA moves loop-invariant code out of loops: the LU would
    then run in every solve, and the refinement would cost more than the LU it replaces).
    Under vmap on the CPU the LU is itself a loop over the batch (`per_matrix`): neither the
    LU nor that loop may be in the entry computation."""
    a, _, b, _ = _data()
    near = _near_inverses(a, 1e-3)
    text = jax.jit(jax.vmap(linalg.refined_solve)).lower(a, near, b).compile().as_text()
    computation, holders, calls = None, set(), {}
    for line in text.splitlines():
        if line and not line.startswith(" ") and "{" in line:
            computation = line.split("(")[0].split()[-1]
        if "dgetrf" in line:
            holders.add(computation)
        for body in re.findall(r"body=(%[\w.\-]+)", line):
            calls.setdefault(computation, set()).add(body)
    entry = next(c for c in calls if text.count(f"ENTRY {c}"))
    assert holders, "no LU in the program: the check would be empty"
    assert entry not in holders and not holders & calls[entry], "the fallback LU was hoisted"
