"""The workloads of `benchmarks.run`: each measures one thing and returns table rows.

A workload is ``fn(case: dict) -> Iterator[dict]``; it runs in a child process of
`benchmarks.run` (fresh JAX, its own peak-memory figure, its own time limit) and yields one row
per measurement, as soon as it is made:

    {"workload", "variant", "batch", "precision", "compile_s", "rate", "unit", "wall_s",
     "peak_mb", "notes"}

``rate`` is samples (or simulated seconds, or steps) per wall second of the compiled program,
compile excluded; ``compile_s`` is trace + lower + compile of that program; ``peak_mb`` the
device's peak allocation so far in this process (GPU: the allocator's ``peak_bytes_in_use``;
CPU: the process's peak resident set). Workloads run their batches in increasing order, so the
peak belongs to the row's batch.
"""

from __future__ import annotations

import dataclasses
import os
import resource
import time
from collections.abc import Iterator

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from benchmarks import chain as chain_bench
from benchmarks import stiffness as stiffness_bench
from sccm_jax.config.scenario import load_scenario
from sccm_jax.model import mjcf
from sccm_jax.sim import asynchronous
from sccm_jax.sim import rollout as dy

CONFIG = "configs/paper.toml"
TRAJECTORY = "configs/scenarios/paper_trajectory.toml"


def peak_mb() -> float:
    stats = jax.devices()[0].memory_stats() or {}
    if "peak_bytes_in_use" in stats:
        return stats["peak_bytes_in_use"] / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**10  # kB on Linux


def row(workload: str, variant: str, batch: int, **fields) -> dict:
    out = {
        "workload": workload,
        "variant": variant,
        "batch": batch,
        "precision": "float64",
        "compile_s": None,
        "rate": None,
        "unit": "",
        "wall_s": None,
        "notes": "",
    }
    out.update(fields)
    out["peak_mb"] = peak_mb()
    return out


def _block(x):
    return jax.block_until_ready(x)


def _best(repeats: int, fn, *args) -> float:
    """Fastest of `repeats` timed calls ``fn(*args)`` [s]."""
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        _block(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best


# ------------------------------------------------------------------------------------------
# Stiffness kernels (Eq. 13-27, 36)
# ------------------------------------------------------------------------------------------

KERNELS = {
    "cartesian_stiffness": sj.cartesian_stiffness,  # structured (the default method)
    "cartesian_stiffness, structured-lapack": stiffness_bench.VARIANTS["structured-lapack"],
    "cartesian_stiffness, structured-unrolled": stiffness_bench.VARIANTS["structured-unrolled"],
    "cartesian_stiffness, dense": stiffness_bench.VARIANTS["dense"],
    "natural_frequencies": sj.natural_frequencies,
}


def _chunked(exe, arm, thetas, tensions, chunk: int):
    return [
        exe(arm, thetas[i : i + chunk], tensions[i : i + chunk])
        for i in range(0, thetas.shape[0], chunk)
    ]


def kernel(case: dict) -> Iterator[dict]:
    """Batched `cartesian_stiffness` or `natural_frequencies` (jit(vmap), chunks of `chunk`).

    case: kernel, batches, chunk, dtype ("float64" or "float32"), repeats, trace (a profiler
    trace of one more call of each batch, `benchmarks.trace`). float32 casts the
    arm and the inputs and reports ``max_samples max|K32 - K64| / max|K64|`` on 1024 samples.
    """
    name, dtype = case["kernel"], case.get("dtype", "float64")
    dt = jnp.float32 if dtype == "float32" else jnp.float64
    arm64 = sj.load_arm(CONFIG)
    arm = stiffness_bench.cast_arm(arm64, dt)
    fn = KERNELS[name]
    notes = ""
    if dtype == "float32":
        err = stiffness_bench.float32_errors(arm64, 1024, fn, seed=3)
        notes = f"float32 error vs float64: max {np.nanmax(err):.1e}, median {np.median(err):.1e}"
        notes += f", non-finite {int(np.sum(~np.isfinite(err)))}/1024"
    exes = {}
    for batch in case["batches"]:
        chunk = min(batch, case["chunk"])
        thetas, tensions = stiffness_bench.samples(arm64, batch, dtype=dt)
        compile_s = None
        if chunk not in exes:
            start = time.perf_counter()
            exes[chunk] = (
                jax.jit(jax.vmap(fn, in_axes=(None, 0, 0)))
                .lower(arm, thetas[:chunk], tensions[:chunk])
                .compile()
            )
            compile_s = time.perf_counter() - start
        exe = exes[chunk]
        _block(_chunked(exe, arm, thetas, tensions, chunk))  # warm
        wall = _best(case.get("repeats", 3), _chunked, exe, arm, thetas, tensions, chunk)
        if case.get("trace"):  # the device kernels of one more call ($OUT/trace_kernel)
            from benchmarks import trace as trace_tools

            where = os.path.join(os.environ.get("OUT", "/tmp"), "trace_kernel")
            trace_tools.capture(where, _chunked, exe, arm, thetas, tensions, chunk)
            print(trace_tools.render(trace_tools.summarize(where)), flush=True)
        yield row(
            name,
            f"jit(vmap), chunk {chunk}",
            batch,
            precision=dtype,
            compile_s=compile_s,
            rate=batch / wall,
            unit="samples/s",
            wall_s=wall,
            notes=notes,
        )


# ------------------------------------------------------------------------------------------
# Rollouts of Eq. 28 (project default path)
# ------------------------------------------------------------------------------------------


def _pretensions(arm, batch: int) -> jax.Array:
    """Per-rollout uniform pretension [N]: the arm's own for one rollout, else spread +-17 %."""
    f0 = float(np.mean(np.asarray(arm.cable_pretension)))
    if batch == 1:
        return jnp.full((1,), f0)
    return jnp.linspace(f0 * 5 / 6, f0 * 7 / 6, batch)


def timed_chunks(one, batched, carry, n_chunks: int, deadline: float):
    """Compile ``jit(vmap(one))(*batched, carry) -> carry`` (carry donated; the vmap axis is
    named "rollouts", for `sim.asynchronous`) and call it
    `n_chunks` times, each call timed. Returns (compile_s, wall_s, chunks_run, failed, note),
    failed: (rollout index, failure code, failure time [s]) of each rollout that stopped; it
    stops early once the next chunk would end past `deadline` (a time.perf_counter() value)
    and says so in the note; the rate is then measured on the chunks run."""
    start = time.perf_counter()
    batched_one = jax.vmap(one, axis_name="rollouts")
    exe = jax.jit(batched_one, donate_argnums=len(batched)).lower(*batched, carry).compile()
    compile_s = time.perf_counter() - start
    wall, done, note = 0.0, 0, ""
    for k in range(n_chunks):
        start = time.perf_counter()
        carry = _block(exe(*batched, carry))
        took = time.perf_counter() - start
        wall += took
        done += 1
        if k + 1 < n_chunks and time.perf_counter() + took > deadline:
            note = f"stopped at the time limit: {done} of {n_chunks} chunks"
            break
    codes, times = np.asarray(carry.failure), np.asarray(carry.failure_time)
    failed = [(int(i), int(codes[i]), float(times[i])) for i in np.flatnonzero(codes)]
    return compile_s, wall, done, failed, note


def stopped_note(failed, pretension, listed: int = 8) -> str:
    """The rollouts that stopped, where and when: "#i (pretension N) failure at t s", the
    first `listed` of them."""
    out = []
    for i, code, t in failed[:listed]:
        f0 = "" if pretension is None else f" ({float(pretension[i]):.4f} N)"
        out.append(f"#{i}{f0} {dy.FAILURES[code]} at {t:.3f} s")
    more = len(failed) - listed
    return "stopped: " + ", ".join(out) + (f" and {more} more" if more > 0 else "")


def rollout_rows(workload, variant, arm, force_for, thetas, pretension, case, settings):
    """One row: vmap over rollouts (initial angles `thetas` (B, 2N), per-rollout pretension
    (B,) or None) of `dy.advance` in chunks of ``case["chunk_seconds"]``, or with
    ``case["asynchronous"]`` of `asynchronous.advance` (generalized_alpha: rollouts that do not
    wait for each other's Newton iterations)."""
    per_chunk = int(round(case["chunk_seconds"] / settings.output_dt))
    n_chunks = int(round(case["seconds"] / case["chunk_seconds"]))
    batched = () if pretension is None else (pretension,)

    def arm_of(f0):  # the rollout's arm: its own pretension, if given
        return arm if not f0 else arm.replace(cable_pretension=jnp.full(arm.n_cables, f0[0]))

    def one(*args):
        *f0, carry = args
        a = arm_of(f0)
        if case.get("asynchronous"):
            wait = case.get("wait", 0.5)
            return asynchronous.advance(
                a, force_for(a), carry, per_chunk, settings, axis_name="rollouts", wait=wait
            )[0]
        return dy.advance(a, force_for(a), carry, per_chunk, settings)[0]

    def start(*args):
        *f0, th = args
        a = arm_of(f0)
        return dy.start_carry(a, force_for(a), th, None, settings)

    # every leaf its own buffer: the carry is donated, and leaves of equal value may share one
    carry = jax.tree.map(jnp.copy, jax.vmap(start)(*batched, thetas))
    compile_s, wall, done, failed, note = timed_chunks(
        one, batched, carry, n_chunks, _deadline(case)
    )
    batch = thetas.shape[0]
    rate = batch * done * case["chunk_seconds"] / wall
    notes = [f"{len(failed)} diverged"]
    if workload.startswith("trajectory"):
        notes.append(
            f"1024 x {case['seconds']:g} s would take {1024 * case['seconds'] / rate:.1f} s"
        )
    return row(
        workload,
        variant,
        batch,
        compile_s=compile_s,
        rate=rate,
        unit="sim s/s",
        wall_s=wall,
        notes="; ".join(
            notes
            + ([note] if note else [])
            + ([stopped_note(failed, pretension)] if failed else [])
        ),
    )


def _deadline(case: dict) -> float:
    """The case's end (perf_counter value), fixed at the first call: time_limit_s from then."""
    return case.setdefault("_deadline", time.perf_counter() + case.get("time_limit_s", 1e9))


def trajectory(case: dict) -> Iterator[dict]:
    """The 20 s paper trajectory with friction (configs/scenarios/paper_trajectory.toml).

    case: batches, seconds, chunk_seconds, unroll (list: one row per value), time_limit_s,
    integrator (default linear_implicit_euler, the earlier GPU rows; "generalized_alpha" is
    the package default, issue 14's 1024-rollout target), friction_law (default
    "regularized", the law of the earlier rows; the scenario names "stick_slip" since session
    7), newton_max_iter (default: the scenario's) and time_step_ms (default: the scenario's
    2 ms; when given, output and Jacobian refresh every 20 ms), asynchronous (default False:
    `sim.asynchronous` instead of the lockstep vmap; generalized_alpha only; its `wait`: case
    "wait", default 0.5). Rate = rollouts
    x simulated seconds per wall second; rollout i has its own pretension.
    """
    arm = sj.load_arm(CONFIG)
    scenario = load_scenario(TRAJECTORY)
    arm = scenario.arm_for(arm)
    plan = _block(dy.plan_scenario(arm, scenario))

    for batch in case["batches"]:
        thetas = jnp.broadcast_to(plan.joint_angles[0], (batch, 2 * arm.n_joints))
        for unroll in case.get("unroll", [1]):
            integrator = case.get("integrator", "linear_implicit_euler")
            settings = dataclasses.replace(
                scenario.settings,
                integrator=integrator,
                unroll=unroll,
                friction_law=case.get("friction_law", "regularized"),
                newton_max_iter=case.get("newton_max_iter", scenario.settings.newton_max_iter),
            )
            if "time_step_ms" in case:
                h = 1e-3 * case["time_step_ms"]
                every = max(1, int(round(0.02 / h)))
                settings = dataclasses.replace(
                    settings, time_step=h, output_every=every, jacobian_every=every
                )
            name = {"linear_implicit_euler": "implicit Euler"}.get(integrator, integrator)
            variant = f"{name} {1e3 * settings.time_step:g} ms, unroll {unroll}"
            if settings.friction_law != "regularized":
                variant += f", {settings.friction_law}"
            if case.get("asynchronous"):
                variant += f", asynchronous (wait {case.get('wait', 0.5):g})"

            def force_for(a, settings=settings):
                return dy.cable_force_model(a, plan.time, plan.motor, settings)

            pretension = _pretensions(arm, batch)
            yield rollout_rows(
                "trajectory, friction", variant, arm, force_for, thetas, pretension, case, settings
            )


# ------------------------------------------------------------------------------------------
# Frictionless arm with tendon springs: MuJoCo C rollout, MJX, project default path
# ------------------------------------------------------------------------------------------


def frictionless_arm(joints_per_segment: int = 6):
    arm = chain_bench.arm_with(joints_per_segment)
    return arm.replace(hole_mu=jnp.zeros(()), linkage_damping=jnp.zeros(()))


def initial_thetas(arm, batch: int, seed: int = 0) -> np.ndarray:
    """Perturbed rest states (cables stay taut), one per rollout, (batch, 2N) [rad]."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-5e-4, 5e-4, (batch, 2 * arm.n_joints))


def mujoco_c(case: dict) -> Iterator[dict]:
    """`mujoco.rollout` on the exported frictionless arm with spatial-tendon springs, tool on.

    case: batches, integrators ([name, h, simulated seconds] triples), threads (default: all
    CPUs; one MjData per thread).
    """
    import mujoco
    from mujoco import rollout

    arm = frictionless_arm(case.get("joints_per_segment", 6))
    rest = mjcf.pretensioned_rest_lengths(arm)
    threads = case.get("threads") or os.cpu_count()
    for name, h, seconds in case["integrators"]:
        model, data = mjcf.load_mujoco(arm, tool=True, springs=True, tendon_rest=rest, timestep=h)
        model.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{name}")
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        size = mujoco.mj_stateSize(model, spec)
        datas = [mujoco.MjData(model) for _ in range(threads)]
        nstep = int(round(seconds / h))
        for batch in case["batches"]:
            init = np.zeros((batch, size))
            for i, theta in enumerate(initial_thetas(arm, batch)):
                data.qpos[:] = mjcf.theta_to_qpos(arm, theta)
                data.qvel[:] = 0.0
                mujoco.mj_getState(model, data, init[i], spec)
            rollout.rollout(model, datas, init[: min(batch, threads)], nstep=10)  # warm
            start = time.perf_counter()
            state, _ = rollout.rollout(model, datas, init, nstep=nstep)
            wall = time.perf_counter() - start
            qpos = state[:, -1, 1 : 1 + model.nq]
            bad = int(np.sum(~np.all(np.isfinite(qpos), axis=1) | (np.abs(qpos).max(axis=1) > 1)))
            yield row(
                "frictionless rollout",
                f"MuJoCo C {name} h = {h * 1e3:g} ms, {threads} threads",
                batch,
                rate=batch * seconds / wall,
                unit="sim s/s",
                wall_s=wall,
                notes=f"{bad} diverged; {nstep} steps; CPU",
            )


def frictionless(case: dict) -> Iterator[dict]:
    """The project's default rollout (linearly implicit Euler, 2 ms, Jacobian every 25 steps)
    of the same frictionless arm and states as `mujoco_c`, motors holding.

    case: batches, seconds, chunk_seconds, unroll (list), time_limit_s.
    """
    arm = frictionless_arm(case.get("joints_per_segment", 6))
    plan_time, motor = jnp.array([0.0, 1.0]), jnp.zeros((2, arm.n_cables))

    def force_for(a):
        return dy.cable_force_fn(a, plan_time, motor)

    for batch in case["batches"]:
        thetas = jnp.asarray(initial_thetas(arm, batch))
        for unroll in case.get("unroll", [1]):
            settings = dy.Settings(
                time_step=2e-3, output_every=25, jacobian_every=25, unroll=unroll
            )
            variant = f"sccm_jax implicit Euler 2 ms, unroll {unroll}"
            yield rollout_rows(
                "frictionless rollout", variant, arm, force_for, thetas, None, case, settings
            )


def mjx_rollout(case: dict) -> Iterator[dict]:
    """MJX `mjx.step` (IMPLICITFAST, 0.2 ms: 2 ms diverges) of the frictionless arm with tendon
    springs at `links` links: compile time and rate at each batch (vmap), `steps` per call.

    The depth check: run at 10, 20, 30 links and compare the per-step time at batch 1.
    """
    import mujoco
    from mujoco import mjx

    links = case["links"]
    arm = frictionless_arm(links // 5)
    rest = mjcf.pretensioned_rest_lengths(arm)
    h = case.get("time_step", 2e-4)
    model, _ = mjcf.load_mujoco(arm, tool=True, springs=True, tendon_rest=rest, timestep=h)
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    device_model = mjx.put_model(model)
    steps = case.get("steps", 100)
    idx = mjcf.qpos_index(arm)
    for batch in case["batches"]:
        thetas = jnp.asarray(initial_thetas(arm, batch))
        qpos = jnp.zeros_like(thetas).at[:, idx].set(thetas)
        datas = jax.vmap(lambda q: mjx.make_data(device_model).replace(qpos=q))(qpos)
        first = jax.jit(jax.vmap(lambda d: mjx.step(device_model, d)))
        start = time.perf_counter()
        datas = _block(first(datas))  # fixes the dtypes of the carry (int32 -> int64 fields)
        first_s = time.perf_counter() - start

        def roll(d):
            body = lambda c, _: (mjx.step(device_model, c), None)  # noqa: E731
            return jax.lax.scan(body, d, None, length=steps)[0]

        start = time.perf_counter()
        exe = jax.jit(jax.vmap(roll)).lower(datas).compile()
        compile_s = time.perf_counter() - start
        datas = _block(exe(datas))
        wall = _best(case.get("repeats", 2), exe, datas)
        out = exe(datas)
        bad = int(np.sum(~np.all(np.isfinite(np.asarray(out.qpos)), axis=1)))
        yield row(
            "mjx depth" if batch == 1 else "frictionless rollout",
            f"MJX IMPLICITFAST h = {h * 1e3:g} ms, {links} links",
            batch,
            compile_s=compile_s,
            rate=batch * steps * h / wall,
            unit="sim s/s",
            wall_s=wall,
            notes=f"{1e6 * wall / steps:.1f} us/step; first step call {first_s:.1f} s; "
            f"{bad} diverged",
        )


# ------------------------------------------------------------------------------------------
# Slit-crossing Monte Carlo
# ------------------------------------------------------------------------------------------


def montecarlo(case: dict) -> Iterator[dict]:
    """`sccm montecarlo` on configs/studies/slit_mc.toml: case samples, batch, chunk, quick.

    The first call compiles; a second, timed call runs if the first took under a third of the
    time limit (compile_s = first - second); otherwise the rate includes the compile (noted).
    """
    from sccm_jax.batch import sample_mesh
    from sccm_jax.studies import montecarlo as mc
    from sccm_jax.studies.slit import load_scenario

    deadline = _deadline(case)
    arm = sj.load_arm(CONFIG)
    study = mc.load_study("configs/studies/slit_mc.toml", arm)
    scenario = load_scenario(study.scenario, quick=case.get("quick", False))
    n, chunk = case["samples"], case.get("chunk", case["samples"])
    study = dataclasses.replace(
        study, samples=n, chunk=chunk, batch=case["batch"], quick=case.get("quick", False)
    )
    mesh = sample_mesh(jax.devices()[: case.get("devices")] if case.get("devices") else None)
    setup = mc.prepare(study, arm, scenario)
    start = time.perf_counter()
    res = mc.run_samples(study, setup, n, chunk, mesh)
    first = wall = time.perf_counter() - start
    compile_s, timing = None, "rate includes the compile"
    if time.perf_counter() + 1.2 * first < deadline:
        start = time.perf_counter()
        res = mc.run_samples(study, setup, n, chunk, mesh)
        wall = time.perf_counter() - start
        compile_s, timing = max(first - wall, 0.0), "second call timed"
    ok = res["failure"] == 0
    contacts = int((res["contact"].astype(bool) & ok).sum())
    steps = (setup.crossing.time.shape[0] - 1) * setup.settings.output_every
    yield row(
        "slit Monte Carlo",
        f"{'quick' if case.get('quick') else 'full'} crossing, {steps} steps, "
        f"{len(mesh.devices.flat)} device(s)",
        n,
        compile_s=compile_s,
        rate=n / wall,
        unit="samples/s",
        wall_s=wall,
        notes=f"{timing}; batch {case['batch']}, chunk {chunk}; {int(ok.sum())} simulated, "
        f"{contacts} contact; mean min clearance "
        f"{1e3 * float(np.mean(res['min_clearance'][ok])):.3f} mm",
    )


# ------------------------------------------------------------------------------------------
# Profile: the parts of one rollout step and of one K_e evaluation, batched
# ------------------------------------------------------------------------------------------


def _hlo_counts(compiled) -> str:
    """Kernels of the optimized program, roughly: fusion call sites, custom calls, loops."""
    text = compiled.as_text()
    return (
        f"HLO: {text.count(' fusion(')} fusions, {text.count(' custom-call(')} custom calls, "
        f"{text.count(' while(')} while loops"
    )


def profile(case: dict) -> Iterator[dict]:
    """Time each part of the rollout step (paper arm, friction, tool) and of `cartesian_stiffness`
    as its own jit(vmap) at `batch`: microseconds per batched call (rate = calls/s)."""
    from jax.scipy.linalg import cho_solve

    from sccm_jax.model import chain, kinematics, linalg, stiffness
    from sccm_jax.model.cables import cable_forces, rest_lengths
    from sccm_jax.model.cables_tangent import cable_force_jacobians
    from sccm_jax.model.friction import hole_wrap_angles

    batch = case["batch"]
    arm = sj.load_arm(CONFIG)
    scenario = load_scenario(TRAJECTORY)
    arm = scenario.arm_for(arm)
    rng = np.random.default_rng(0)
    theta = jnp.asarray(rng.uniform(-0.05, 0.05, (batch, 2 * arm.n_joints)))
    theta_dot = jnp.asarray(rng.uniform(-0.05, 0.05, (batch, 2 * arm.n_joints)))
    motor = jnp.asarray(rng.uniform(-1e-3, 1e-3, (batch, arm.n_cables)))
    # the linearly implicit step is what is profiled (`dy.step`), not the scenario's integrator
    settings = dataclasses.replace(
        scenario.settings, integrator="linear_implicit_euler", friction_law="regularized"
    )
    plan_time = jnp.array([0.0, 100.0])

    def force_fn(th, td, m):
        return cable_forces(arm, th, td, m)

    def jac(th, td, m):
        return dy.force_jacobians(lambda a, b, _t: force_fn(a, b, m), th, td, 0.0)

    rest = rest_lengths(arm)

    def jac_closed(th, td, m):
        return cable_force_jacobians(arm, th, td, m, rest)

    def chain_terms(th, td, m):
        return chain.mass_matrix(arm, th, tool=True), chain.bias_forces(arm, th, td, tool=True)

    def solve(th, td, m):
        mass = chain.mass_matrix(arm, th, tool=True) + jnp.eye(th.shape[0])
        return jnp.linalg.solve(mass, td)

    def step_given(th, td, m):
        motors = jnp.stack([m, m])
        f = dy.cable_force_fn(arm, plan_time, motors)
        k = jnp.eye(th.shape[0]) * 50.0
        return dy.step(arm, f, th, td, 0.0, settings, (k, 0.1 * k))

    h = settings.time_step

    def step_matrix(th, td):  # the matrix of `step_given`'s step (K = 50, D = 5 N m s/rad)
        mass = chain.mass_matrix(arm, th + h * td, tool=True)
        return mass + h * 5.0 * jnp.eye(th.shape[0]) + h * h * 50.0 * jnp.eye(th.shape[0])

    # X of a window (`dy.window_matrices`) formed a little way back
    window_inverse = jax.jit(
        jax.vmap(lambda th, td: jnp.linalg.inv(step_matrix(th - 0.01 * td, td)))
    )
    inverse = window_inverse(theta, theta_dot)

    def refined(th, td, x):
        return linalg.refined_solve(step_matrix(th, td), x, td)

    def step_window(th, td, x):
        f = dy.cable_force_fn(arm, plan_time, jnp.zeros((2, arm.n_cables)))
        k = jnp.eye(th.shape[0]) * 50.0
        return dy.step(arm, f, th, td, 0.0, settings, (k, 0.1 * k, x))

    def step_fresh(th, td, m):
        motors = jnp.stack([m, m])
        f = dy.cable_force_fn(arm, plan_time, motors)
        return dy.step(arm, f, th, td, 0.0, settings)

    tension = jnp.asarray(rng.uniform(0.0, 400.0, (batch, arm.n_cables)))

    def k_theta(th, td, te):
        return stiffness.joint_stiffness(arm, th, te)

    def end_jac(th, td, te):
        return kinematics.end_jacobian(arm, th)

    def compliance(th, td, te):
        k = stiffness.joint_stiffness(arm, th, te)
        j = kinematics.end_jacobian(arm, th)
        return stiffness.end_compliance(j, k)

    def inverse6(th, td, te):
        c = jnp.eye(6) * (1.0 + th[:6, None])
        chol = jnp.linalg.cholesky(c)
        return cho_solve((chol, True), jnp.eye(6))

    def cartesian(th, td, te):
        return sj.cartesian_stiffness(arm, th, te)

    parts = [
        ("step: cable_forces", force_fn, motor),
        ("step: hole_wrap_angles", lambda th, td, m: hole_wrap_angles(arm, th), motor),
        ("step: force_jacobians (K, D), jax.jacfwd", jac, motor),
        ("step: cable_force_jacobians (K, D), closed form", jac_closed, motor),
        ("step: mass_matrix + bias_forces", chain_terms, motor),
        ("step: 60 x 60 solve", solve, motor),
        ("step: 60 x 60 solve from a window's inverse (refined)", refined, inverse),
        ("step: whole, Jacobians given", step_given, motor),
        ("step: whole, Jacobians and window inverse given", step_window, inverse),
        ("step: whole, Jacobians fresh", step_fresh, motor),
        ("K_e: joint_stiffness", k_theta, tension),
        ("K_e: end_jacobian", end_jac, tension),
        ("K_e: joint_stiffness + end_compliance", compliance, tension),
        ("K_e: 6 x 6 Cholesky inverse", inverse6, tension),
        ("K_e: cartesian_stiffness", cartesian, tension),
    ]
    for name, fn, third in parts:
        yield timed_part("profile", name, fn, (theta, theta_dot, third), 20)


def timed_part(workload: str, name: str, fn, args: tuple, repeats: int, counts=True) -> dict:
    """A row of ``jit(vmap(fn))(*args)`` (the batch: the leading axis of args[0]):
    microseconds per batched call (rate = calls/s), compile apart, best of `repeats`, and the
    optimized program's kernel counts (`_hlo_counts`) unless not `counts`."""
    start = time.perf_counter()
    exe = jax.jit(jax.vmap(fn)).lower(*args).compile()
    compile_s = time.perf_counter() - start
    _block(exe(*args))
    wall = _best(repeats, exe, *args)
    notes = f"{1e6 * wall:.1f} us per batched call" + (f"; {_hlo_counts(exe)}" if counts else "")
    return row(
        workload,
        name,
        args[0].shape[0],
        compile_s=compile_s,
        rate=1.0 / wall,
        unit="calls/s",
        wall_s=wall,
        notes=notes,
    )


def async_profile(case: dict) -> Iterator[dict]:
    """`benchmarks.async_profile` (imported here: it builds on this module)."""
    from benchmarks.async_profile import async_profile as profile_rollouts

    yield from profile_rollouts(case)


WORKLOADS = {
    "kernel": kernel,
    "trajectory": trajectory,
    "mujoco_c": mujoco_c,
    "frictionless": frictionless,
    "mjx_rollout": mjx_rollout,
    "montecarlo": montecarlo,
    "profile": profile,
    "async_profile": async_profile,
}
