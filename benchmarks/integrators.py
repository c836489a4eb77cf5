"""Generalized-alpha (sim/integrators.py): cost of the Newton solve, order of convergence,
energy and numerical dissipation (printed; docs/dynamics.md, "Generalized-alpha: evidence").

    python benchmarks/integrators.py lu            # LU reused vs refactored per solve, ms/step
    python benchmarks/integrators.py order         # frictionless arm, h = 4, 2, 1, 0.5 ms
    python benchmarks/integrators.py paper         # paper trajectory, regularized law, 4 steps
    python benchmarks/integrators.py slit          # quick slit crossing, regularized law
    python benchmarks/integrators.py converge slit stick_slip     # sticking law: Newton, order
    python benchmarks/integrators.py converge paper regularized 2,1 1e-5   # v_s = 1e-5 m/s
    python benchmarks/integrators.py energy        # drift through slack cables, 20 s
    python benchmarks/integrators.py energy 1 20 3 energy_midpoint   # the same, discrete gradient
    python benchmarks/integrators.py energy 1 1 3 generalized_alpha,energy_midpoint  # cost ratio
    python benchmarks/integrators.py agreement -0.1   # energy_midpoint vs gen-alpha vs RK4
    python benchmarks/integrators.py dissipation   # energy lost in 1 s against rho_inf (+ plot)
    python benchmarks/integrators.py default       # implicit Euler vs gen-alpha: loss, ms/step

Observed order between successive steps: ``log2(|x(2h) - x(h)| / |x(h) - x(h/2)|)`` (no
reference solution needed: for an order-p method the differences fall 2^p per halving).
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.model import linalg
from sccm_jax.model.clearance import tool_centre
from sccm_jax.sim import integrators
from sccm_jax.sim import rollout as dy

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks import friction as friction_bench  # noqa: E402

STEPS_MS = (4.0, 2.0, 1.0, 0.5)


def paper_setup():
    """The paper arm and the plan of the paper trajectory (`benchmarks/friction.py`'s setup)."""
    arm, _, plan = friction_bench.setup()
    return arm, plan


# Compiled rollout of the plan to `end` [s]: (theta, carry, compile [s], wall [s], steps).
paper_run = friction_bench.run


@contextlib.contextmanager
def factor_per_solve():
    """The code before the factor/solve pair: every Newton solve refactors its matrix."""
    kept = linalg.lu_solve
    linalg.lu_solve = lambda factors, b: linalg.solve(factors.matrix, b)
    try:
        yield
    finally:
        linalg.lu_solve = kept


def lu(end="0.6"):
    """ms/step of generalized-alpha (regularized law, 2 ms, Jacobian every 25 steps) on the
    first `end` seconds of the paper trajectory, LU reused against refactored at every solve."""
    arm, plan = paper_setup()
    s = dy.Settings("generalized_alpha", 2e-3, 5, 25, friction_law="regularized")
    results = {}
    for name in ("reused", "per solve", "reused", "per solve"):  # twice: load drifts
        ctx = factor_per_solve() if name == "per solve" else contextlib.nullcontext()
        with ctx:
            theta, carry, c, w, steps = paper_run(arm, plan, s, float(end))
        results.setdefault(name, []).append((w / steps * 1e3, theta))
        print(
            f"  {name:10s}: compile {c:5.1f} s, {w / steps * 1e3:.3f} ms/step "
            f"({steps} steps), failure {dy.FAILURES[int(carry.failure)]}",
            flush=True,
        )
    best = {k: min(v[0] for v in vals) for k, vals in results.items()}
    diff = np.abs(results["reused"][0][1] - results["per solve"][0][1]).max()
    print(
        f"LU reused {best['reused']:.3f} ms/step, per solve {best['per solve']:.3f} ms/step: "
        f"ratio {best['per solve'] / best['reused']:.2f}; max |dtheta| {diff:.1e} rad"
    )


def tool_track(arm, theta):
    return np.asarray(jax.jit(jax.vmap(lambda th: tool_centre(arm, *sj.end_pose(arm, th))))(theta))


def order_table(rows, unit):
    """rows: {h_ms: value (scalar or array)}; prints | h | value | diff to h/2 | order |."""
    hs = sorted(rows, reverse=True)
    diffs = [
        np.abs(np.asarray(rows[a]) - np.asarray(rows[b])).max()
        for a, b in zip(hs, hs[1:], strict=False)
    ]
    for i, (a, b) in enumerate(zip(hs, hs[1:], strict=False)):
        order = np.log2(diffs[i - 1] / diffs[i]) if i else float("nan")
        print(f"| {a:g} vs {b:g} | {diffs[i]:.3e} {unit} | {order:.2f} |")
    return diffs


def _alpha(h, law="regularized", rho="0.8", every_s=0.02, **kw):
    n = max(1, int(round(every_s / h)))
    return dy.Settings("generalized_alpha", h, n, n, friction_law=law, rho_inf=float(rho), **kw)


def paper(law="regularized", rho="0.8", end="20"):
    """The paper trajectory (friction, linkage damping, tool) at h = 4, 2, 1, 0.5 ms (output
    and Jacobian refresh every 20 ms): largest tool-centre deviation from the planned one and
    the largest difference of the tool track between successive steps, with the order."""
    arm, plan = paper_setup()
    tracks, devs = {}, {}
    print(f"paper trajectory, generalized_alpha rho_inf {rho}, {law}, {end} s")
    for h_ms in STEPS_MS:
        s = _alpha(h_ms * 1e-3, law, rho, every_s=0.02)
        theta, carry, c, w, steps = paper_run(arm, plan, s, float(end))
        tracks[h_ms] = tool_track(arm, theta)
        knots = np.rint(s.output_dt * np.arange(1, theta.shape[0] + 1) / 0.01).astype(int)
        planned = tool_track(arm, np.asarray(plan.joint_angles)[knots])
        devs[h_ms] = np.linalg.norm(tracks[h_ms] - planned, axis=1).max()
        print(
            f"  h = {h_ms:g} ms: max |tool - plan| {devs[h_ms] * 1e3:.6f} mm, failure "
            f"{dy.FAILURES[int(carry.failure)]}, compile {c:.0f} s, {w / steps * 1e3:.2f} ms/step",
            flush=True,
        )
    print("tool track, max over time of |x(h) - x(h/2)|:")
    order_table({h: 1e3 * tracks[h] for h in tracks}, "mm")
    print("max tool deviation from the plan:")
    order_table({h: 1e3 * devs[h] for h in devs}, "mm")


def slit(law="regularized", rho="0.8"):
    """The quick slit crossing (`[quick]` of configs/scenarios/slit_crossing.toml, 20 ms output
    and Jacobian refresh) at h = 4, 2, 1, 0.5 ms: largest tool deviation after entry and smallest
    clearance, with the order of their successive differences."""
    from sccm_jax.studies import slit as sl

    arm = sj.load_arm("configs/paper.toml")
    scenario = sl.load_scenario("configs/scenarios/slit_crossing.toml", quick=True)
    crossing = sl.prepare_crossing(arm, scenario)
    print(f"quick slit crossing, generalized_alpha rho_inf {rho}, {law}")
    dev, clear = {}, {}
    for h_ms in STEPS_MS:
        s = _alpha(h_ms * 1e-3, law, rho)
        s = dataclasses.replace(
            scenario.settings,
            **{
                f.name: getattr(s, f.name)
                for f in dataclasses.fields(s)
                if f.name
                in (
                    "integrator",
                    "time_step",
                    "output_every",
                    "jacobian_every",
                    "friction_law",
                    "rho_inf",
                )
            },
        )
        t0 = time.perf_counter()
        m = jax.jit(sl.crossing_sample, static_argnames="settings")(arm, crossing, s)
        m = jax.tree.map(np.asarray, m)
        dev[h_ms], clear[h_ms] = 1e3 * float(m.max_deviation), 1e3 * float(m.min_clearance)
        print(
            f"  h = {h_ms:g} ms: max deviation {dev[h_ms]:.6f} mm, smallest clearance "
            f"{clear[h_ms]:.6f} mm, contact {bool(m.contact)} at "
            f"{float(m.first_contact_time):.3f} s, failure {dy.FAILURES[int(m.failure)]}, "
            f"{time.perf_counter() - t0:.0f} s",
            flush=True,
        )
    print("max deviation:")
    order_table(dev, "mm")
    print("smallest clearance:")
    order_table(clear, "mm")


@contextlib.contextmanager
def newton_log():
    """Newton evaluations of every generalized-alpha step: `integrators.step` wrapped (at trace
    time) with a host callback of (step end time [s], evaluations); yields the list it fills."""
    kept, log = integrators.step, []

    def counted(arm, model, carry, t, settings, lu, refresh):
        out = kept(arm, model, carry, t, settings, lu, refresh)
        jax.debug.callback(
            lambda tt, e: log.append((float(tt), int(e))), t + settings.time_step, out[5]
        )
        return out

    integrators.step = counted
    try:
        yield log
    finally:
        integrators.step = kept


def _newton_stats(log, until):
    """(mean, max) evaluations per step over the steps ending before `until` [s]."""
    evals = np.array([e for t, e in log if t < until - 1e-9] or [0])
    return evals.mean(), evals.max()


def _paper_case(arm, plan, s, end=20.0):
    """Paper trajectory: {track, deviation (max |tool - plan|), final deviation}, carry,
    compile [s], wall [s]."""
    theta, carry, c, w, _ = paper_run(arm, plan, s, end)
    track = tool_track(arm, theta)
    knots = np.rint(s.output_dt * np.arange(1, theta.shape[0] + 1) / 0.01).astype(int)
    dev = np.linalg.norm(track - tool_track(arm, np.asarray(plan.joint_angles)[knots]), axis=1)
    out = {"track": 1e3 * track, "deviation": 1e3 * dev.max(), "final deviation": 1e3 * dev[-1]}
    return out, carry, c, w


def _slit_case(arm, crossing, scenario, s):
    """Quick slit crossing: {smallest clearance, max deviation, first contact}, metrics as a
    carry (failure, failure_time), compile [s], wall [s]."""
    from sccm_jax.studies import slit as sl

    keys = ("integrator", "time_step", "output_every", "jacobian_every", "friction_law")
    s = dataclasses.replace(
        scenario.settings,
        rho_inf=s.rho_inf,
        newton_max_iter=s.newton_max_iter,
        newton_tol=s.newton_tol,
        **{k: getattr(s, k) for k in keys},
    )
    t0 = time.perf_counter()
    exe = jax.jit(sl.crossing_sample, static_argnames="settings")
    exe = exe.lower(arm, crossing, settings=s).compile()
    c = time.perf_counter() - t0
    t0 = time.perf_counter()
    m = jax.tree.map(np.asarray, jax.block_until_ready(exe(arm, crossing)))
    w = time.perf_counter() - t0
    out = {
        "smallest clearance": 1e3 * float(m.min_clearance),
        "max deviation": 1e3 * float(m.max_deviation),
        "first contact": float(m.first_contact_time),
    }
    return out, m, c, w


def converge(
    case="slit",
    law="stick_slip",
    steps="4,2,1,0.5",
    v_s="",
    max_iter="30",
    retry="60",
    tol="1e-9",
    jacobian_ms="20",
):
    """Generalized-alpha (rho_inf 0.8, output and Jacobian refresh every 20 ms) with `law` on
    the quick slit crossing (case "slit") or the 20 s paper trajectory ("paper") at the steps
    `steps` [ms]: per h the figures, compile and wall time, Newton evaluations per step (mean,
    max, steps before any failure), failure and its time; a step size whose run fails Newton
    at `max_iter` evaluations is run again at `retry`. Then the differences between successive
    steps and the observed order (the retry's figures where the first run failed). v_s [m/s]:
    the regularized law's width (arm leaf; "" the config's); tol: `newton_tol` [rad];
    jacobian_ms: the predictor refresh interval [ms] (output stays every 20 ms)."""
    from sccm_jax.studies import slit as sl

    if case == "paper":
        arm, plan = paper_setup()
    else:
        arm = sj.load_arm("configs/paper.toml")
        scenario = sl.load_scenario("configs/scenarios/slit_crossing.toml", quick=True)
        crossing = sl.prepare_crossing(arm, scenario)
    if v_s:
        arm = arm.replace(sliding_velocity_scale=jnp.asarray(float(v_s)))
    print(
        f"{case}, generalized_alpha rho_inf 0.8, {law}, v_s {float(arm.sliding_velocity_scale):g}"
        f" m/s, Jacobian every {jacobian_ms} ms, newton_tol {tol}"
    )
    print(
        "| h [ms] | newton_max_iter | figures | Newton evals/step mean, max | failure (time) "
        "| compile [s] | wall [s] |"
    )
    rows = {}
    for h_ms in (float(x) for x in steps.split(",")):
        for n_iter in (int(max_iter), int(retry)):
            s = _alpha(h_ms * 1e-3, law, "0.8", newton_max_iter=n_iter, newton_tol=float(tol))
            s = dataclasses.replace(s, jacobian_every=max(1, int(round(float(jacobian_ms) / h_ms))))
            with newton_log() as log:
                if case == "paper":
                    out, carry, c, w = _paper_case(arm, plan, s)
                else:
                    out, carry, c, w = _slit_case(arm, crossing, scenario, s)
            fail = int(carry.failure)
            mean, most = _newton_stats(log, float(carry.failure_time))
            figures = ", ".join(f"{k} {v:.6f}" for k, v in out.items() if k != "track")
            print(
                f"| {h_ms:g} | {n_iter} | {figures} | {mean:.2f}, {most} | {dy.FAILURES[fail]}"
                f" ({float(carry.failure_time):.3f} s) | {c:.0f} | {w:.0f} |",
                flush=True,
            )
            if fail == 0:
                rows[h_ms] = out
            if fail != 4:  # only a Newton failure is retried
                break
    for key in next(iter(rows.values()), {}):
        if key != "first contact":
            print(f"{key} [mm], successive differences:")
            order_table({h: r[key] for h, r in rows.items()}, "mm")


def _small_release(kick_deg, seed=12345):
    """The frictionless, undamped 2 x 2 arm of tests/test_integrators.py, motors holding a
    random bend, released from a `kick_deg` segment kick (negative: along the two lowest modes):
    (arm, theta0, motor, E0, E_vibration)."""
    sys.path.insert(0, "tests")
    from conftest import small_dict
    from test_integrators import frictionless, released

    from sccm_jax.model import cables

    arm = frictionless(sj.arm_from_dict(small_dict(2, 2), source="small"))
    if kick_deg < 0:  # along the two lowest modes, |offset| <= -kick_deg (the order test's)
        from test_integrators import low_mode_release

        _, motor, e_min = released(arm, np.random.default_rng(seed), 0.0, 0.0)
        theta0, motor, _ = low_mode_release(arm, np.random.default_rng(seed), -kick_deg)
    else:
        theta0, motor, e_min = released(arm, np.random.default_rng(seed), kick_deg, 0.0)
    e0 = float(cables.cable_energy(arm, jnp.asarray(theta0), motor))
    return arm, jnp.asarray(theta0), motor, e0, e0 - e_min


def energy_run(kick_deg, settings, seconds):
    """(E(t) - E0) / E_vibration on a 10 ms grid, ms/step of the compiled run, failure."""
    sys.path.insert(0, "tests")
    from test_integrators import energies

    arm, theta0, motor, e0, vib = _small_release(kick_deg)
    force_fn = dy.cable_force_model(arm, jnp.array([0.0, 1.0]), jnp.stack([motor, motor]), settings)
    n = int(round(seconds / settings.output_dt))
    start = jax.jit(lambda th: dy.start_carry(arm, force_fn, th, None, settings))
    run = (
        jax.jit(lambda c: dy.advance(arm, force_fn, c, n, settings)).lower(start(theta0)).compile()
    )
    carry = start(theta0)
    t0 = time.perf_counter()
    carry, (theta, theta_dot) = jax.block_until_ready(run(carry))
    wall = time.perf_counter() - t0
    err = (np.asarray(energies(arm, theta, theta_dot, motor)) - e0) / vib
    steps = n * settings.output_every
    return err, wall / steps * 1e3, dy.FAILURES[int(carry.failure)]


def energy(h_ms="0.25", seconds="20", kick="3.0", integrator="generalized_alpha"):
    """Energy drift of generalized-alpha rho_inf = 1 (or `integrator`, e.g. energy_midpoint;
    a comma-separated list runs each in this process and prints its cost per step against the
    first), frictionless undamped small arm, released from a 3 deg segment kick (linkage
    cables go slack): max |E - E0| / E_vibration, ms/step of the compiled run."""
    h = float(h_ms) * 1e-3
    base = None
    for name in integrator.split(","):
        s = dy.Settings(name, h, int(round(0.01 / h)), rho_inf=1.0)
        err, ms, fail = energy_run(float(kick), s, float(seconds))
        base = ms if base is None else base
        print(
            f"{name} (rho_inf 1), h {h_ms} ms, {seconds} s, kick {kick} deg: max |E - E0| "
            f"{100 * np.abs(err).max():.3g} %, final {100 * err[-1]:+.3g} %, {ms:.2f} ms/step "
            f"({ms / base:.2f}x the first), failure {fail}",
            flush=True,
        )
        k = max(1, len(err) // 20)
        print("  (E - E0)/E_vib [%] every", k * 10, "ms:", np.round(100 * err[k - 1 :: k], 3))


def dissipation(
    h_ms="2", kick="0.3", rhos="1,0.9,0.8,0.6,0.4,0.2,0", plot="docs/img/dissipation_rho_inf.png"
):
    """Energy lost in 1 s by the frictionless, undamped small arm (all the loss is numerical)
    against rho_inf, and the linearly implicit Euler for comparison; plot to `plot`."""
    h = float(h_ms) * 1e-3
    every = int(round(0.01 / h))
    rows = []
    for rho in (float(r) for r in rhos.split(",")):
        s = dy.Settings("generalized_alpha", h, every, rho_inf=rho)
        err, ms, fail = energy_run(float(kick), s, 1.0)
        rows.append((rho, -err[-1], ms))
        print(
            f"| generalized_alpha rho_inf {rho:g} | {100 * -err[-1]:.3f} % | "
            f"{100 * np.abs(err).max():.3f} % | {ms:.2f} | {fail} |",
            flush=True,
        )
    s = dy.Settings("linear_implicit_euler", h, every, every)
    err, ms, fail = energy_run(float(kick), s, 1.0)
    print(
        f"| linear_implicit_euler | {100 * -err[-1]:.3f} % | {100 * np.abs(err).max():.3f} % "
        f"| {ms:.2f} | {fail} |",
        flush=True,
    )
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.4))
        r = np.array(rows)
        ax.plot(r[:, 0], 100 * r[:, 1], "o-", label="generalized-alpha")
        ax.axhline(100 * -err[-1], color="C3", ls="--", label="linear_implicit_euler")
        ax.set_xlabel("rho_inf")
        ax.set_ylabel("energy lost in 1 s [% of vibration]")
        ax.set_title(f"frictionless undamped 2x2 arm, h = {h_ms} ms, {kick} deg kick", fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(plot, dpi=120)
        print("wrote", plot)


def default(end="0.6"):
    """ms/step on the first `end` seconds of the paper trajectory (regularized law, 2 ms,
    Jacobian every 25 steps), same process: linearly implicit Euler against generalized-alpha
    (rho_inf 0.8); largest joint-angle difference between them."""
    arm, plan = paper_setup()
    cases = [
        ("linear_implicit_euler", dy.Settings("linear_implicit_euler", 2e-3, 5, 25)),
        ("generalized_alpha 0.8", _alpha(2e-3, rho="0.8", every_s=0.01)),
    ]
    thetas = {}
    for name, s in cases:
        s = dataclasses.replace(s, jacobian_every=25, output_every=5)
        theta, carry, c, w, steps = paper_run(arm, plan, s, float(end))
        thetas[name] = theta
        print(
            f"  {name:24s}: compile {c:5.1f} s, {w / steps * 1e3:.3f} ms/step ({steps} steps), "
            f"failure {dy.FAILURES[int(carry.failure)]}",
            flush=True,
        )
    a, b = thetas.values()
    print(f"max |theta_LIE - theta_alpha| {np.abs(a - b).max():.2e} rad")


def order(rho="0.8", kick="-0.3", seconds="0.2"):
    """Frictionless small arm released along its two lowest modes (kick < 0) or from a segment
    kick (kick > 0): max |theta(h) - theta(h/2)| over `seconds` (20 ms grid), observed order."""
    sys.path.insert(0, "tests")
    from test_integrators import rollout

    arm, theta0, motor, _, _ = _small_release(float(kick), seed=3)
    runs = {}
    for h_ms in STEPS_MS:
        h = h_ms * 1e-3
        s = dy.Settings(
            "generalized_alpha", h, int(round(0.02 / h)), rho_inf=float(rho), newton_tol=1e-12
        )
        carry, theta, _ = rollout(arm, theta0, motor, s, int(round(float(seconds) / 0.02)))
        runs[h_ms] = theta
        print(f"  h = {h_ms:g} ms: failure {dy.FAILURES[int(carry.failure)]}", flush=True)
    print(f"rho_inf {rho}, kick {kick}, {seconds} s:")
    order_table(runs, "rad")


def _rk4_reference(arm, theta0, motor, seconds, dt=1e-5, every=0.02):
    """Classical RK4 of ``M theta_dd + bias = f`` (frictionless arm, motors fixed) at `dt` [s]
    from rest: theta every `every` s, the reference of `agreement` (omega_max dt = 0.04)."""
    from sccm_jax.model import chain

    force = dy.cable_force_fn(arm, jnp.array([0.0, 1.0]), jnp.stack([motor, motor]))

    def acc(th, v):
        mass = chain.mass_matrix(arm, th, tool=True)
        return linalg.solve(mass, force(th, v, 0.0) - chain.bias_forces(arm, th, v, tool=True))

    def rk4(x, _):
        th, v = x
        k1 = (v, acc(th, v))
        k2 = (v + 0.5 * dt * k1[1], acc(th + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1]))
        k3 = (v + 0.5 * dt * k2[1], acc(th + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1]))
        k4 = (v + dt * k3[1], acc(th + dt * k3[0], v + dt * k3[1]))
        return tuple(
            a + dt / 6 * (b + 2 * c + 2 * d + e)
            for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)
        ), None

    def sample(x, _):
        x, _ = jax.lax.scan(rk4, x, None, length=int(round(every / dt)))
        return x, x[0]

    run = jax.jit(
        lambda th: jax.lax.scan(
            sample, (th, jnp.zeros_like(th)), None, length=int(round(seconds / every))
        )[1]
    )
    return np.asarray(run(theta0))


def agreement(kick="-0.1", seconds="0.2"):
    """energy_midpoint against generalized-alpha rho_inf = 1 and an RK4 reference (10 us), the
    frictionless small arm released along its two lowest modes (kick < 0, |offset| <= -kick deg)
    or from a segment kick: max |dtheta| over `seconds` (20 ms grid) at h = 4, 2, 1, 0.5 ms."""
    sys.path.insert(0, "tests")
    from test_integrators import rollout, slack_share

    arm, theta0, motor, _, _ = _small_release(float(kick), seed=3)
    n = int(round(float(seconds) / 0.02))
    ref = _rk4_reference(arm, theta0, motor, float(seconds))
    slack = float(slack_share(arm, jnp.asarray(ref)))
    print(f"kick {kick} deg, {seconds} s; a linkage tension < 1 N in {slack:.1%} of the samples")
    runs = {}
    for h_ms in STEPS_MS:
        h = h_ms * 1e-3
        for name in ("energy_midpoint", "generalized_alpha"):
            s = dy.Settings(name, h, int(round(0.02 / h)), rho_inf=1.0, newton_tol=1e-12)
            carry, theta, _ = rollout(arm, theta0, motor, s, n)
            assert int(carry.failure) == 0, dy.FAILURES[int(carry.failure)]
            runs[name, h_ms] = theta
    print("| h [ms] | em - RK4 | gen-alpha - RK4 | em - gen-alpha | em(h) - em(h/2) |")
    print("| --- | --- | --- | --- | --- |")
    for k, h_ms in enumerate(STEPS_MS):
        em, ga = runs["energy_midpoint", h_ms], runs["generalized_alpha", h_ms]
        nxt = runs.get(("energy_midpoint", STEPS_MS[k + 1])) if k + 1 < len(STEPS_MS) else None
        self_diff = f"{np.abs(em - nxt).max():.3e}" if nxt is not None else "-"
        print(
            f"| {h_ms:g} | {np.abs(em - ref).max():.3e} | {np.abs(ga - ref).max():.3e} | "
            f"{np.abs(em - ga).max():.3e} | {self_diff} |"
        )


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "lu"
    globals()[what](*sys.argv[2:])
