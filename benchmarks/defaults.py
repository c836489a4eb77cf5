"""The default integrator, measured (issue 14, "the default is the measured best choice").

    python benchmarks/defaults.py speed [repeats]             # 20 s paper trajectory, 2 ms
    python benchmarks/defaults.py paper [steps_ms] [hold_s]   # paper trajectory, both schemes
    python benchmarks/defaults.py slit [steps_ms] [quick]     # slit crossing, both schemes

Both compare `linear_implicit_euler` with `generalized_alpha` (rho_inf 0.8), the regularized
friction law in both, in one process (ratios count, absolute times hang on the shared CPU's
load, printed at the start and the end), against a fine-step reference (generalized-alpha,
h = 0.5 ms).

speed: compile time of each scheme's 20 s rollout at 2 ms, then the compiled rollouts run in
turn `repeats` times (the load drifts; the smallest wall of each is printed with the others).

paper: the paper trajectory (configs/scenarios/paper_trajectory.toml) rolled out to 20 s +
`hold_s` (motors hold after the plan's end) at each step of `steps_ms` (output every 20 ms,
Jacobian every 40 ms: a grid every step fits): largest |theta - plan|, largest tool deviation
from the planned tool, the residual vibration after the stop (half the peak-to-peak of the
tool centre's distance from its last sample over the hold, largest over x, y, z), the error
against the reference (largest |theta - theta_ref| and |tool - tool_ref| over the horizon) and
the wall time of each rollout (compile excluded).

slit: the slit crossing (`[quick]` variant unless quick = 0; output and Jacobian every 20 ms):
compile and wall of `crossing_sample`, oscillation amplitude and largest deviation after entry,
smallest clearance, first contact, the residual vibration over the hold (half the peak-to-peak
of the tool-centre deviation after the approach ends) and the differences to the reference.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

import sccm_jax as sj
from sccm_jax.sim import rollout as dy

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks import friction as friction_bench  # noqa: E402

SCHEMES = ("linear_implicit_euler", "generalized_alpha")
REFERENCE_MS = 0.5
OUT_S = 0.02  # output grid of the accuracy runs [s] (the Jacobian is refreshed every 2 samples)
CHOSEN = ("integrator", "time_step", "output_every", "jacobian_every", "friction_law", "rho_inf")


def settings(integrator: str, h_ms: float, out_s: float = 0.01, jac_s: float = 0.05):
    """The regularized law under `integrator` at step h, output and Jacobian refresh in seconds."""
    h = h_ms * 1e-3
    out = max(1, int(round(out_s / h)))
    jac = max(1, int(round(jac_s / h)))
    return dy.Settings(integrator, h, out, jac, friction_law="regularized", rho_inf=0.8)


def load() -> str:
    return "load average " + " ".join(f"{x:.1f}" for x in os.getloadavg())


def speed(repeats="3"):
    arm, _, plan = friction_bench.setup()
    args = (arm, plan.motor, plan.joint_angles[0])
    print(f"paper trajectory 20 s, h = 2 ms, regularized law; {load()}", flush=True)
    exes, walls = {}, {}
    for name in SCHEMES:
        s = settings(name, 2.0)
        n = int(round(20.0 / s.output_dt))

        def f(arm, motor, theta0, s=s, n=n):
            return dy.motor_rollout(arm, plan.time, motor, theta0, None, n, s)

        t0 = time.perf_counter()
        exes[name] = jax.jit(f).lower(*args).compile()
        print(f"  {name}: compile {time.perf_counter() - t0:.1f} s; {load()}", flush=True)
    for _ in range(int(repeats)):
        for name, exe in exes.items():
            t0 = time.perf_counter()
            carry, _ = jax.block_until_ready(exe(*args))
            walls.setdefault(name, []).append(time.perf_counter() - t0)
            print(
                f"  {name}: wall {walls[name][-1]:.2f} s, failure "
                f"{dy.FAILURES[int(carry.failure)]}; {load()}",
                flush=True,
            )
    best = {k: min(v) for k, v in walls.items()}
    for k, v in walls.items():
        print(f"| {k} | {' / '.join(f'{w:.2f}' for w in v)} | {best[k]:.2f} | {best[k] / 10:.3f} |")
    print(f"best-of ratio {best[SCHEMES[1]] / best[SCHEMES[0]]:.2f}")


def paper(steps_ms="4,2,1", hold_s="3"):
    arm, _, plan = friction_bench.setup()
    hold = float(hold_s)
    end = 20.0 + hold
    runs = {}
    for name, h_ms in [("generalized_alpha", REFERENCE_MS)] + [
        (n, float(h)) for h in steps_ms.split(",") for n in SCHEMES
    ]:
        s = settings(name, h_ms, OUT_S, 2 * OUT_S)
        theta, carry, c, w, steps = friction_bench.run(arm, plan, s, end)
        runs[name, h_ms] = (theta, w, steps, dy.FAILURES[int(carry.failure)])
        print(f"  {name} {h_ms:g} ms: compile {c:.0f} s, wall {w:.1f} s; {load()}", flush=True)
    ref = runs["generalized_alpha", REFERENCE_MS][0]
    n = ref.shape[0]
    knots = np.rint(OUT_S * np.arange(1, n + 1) / float(plan.time[1] - plan.time[0])).astype(int)
    planned = np.asarray(plan.joint_angles)[np.minimum(knots, len(plan.time) - 1)]
    tool_plan = friction_bench.tool_track(arm, planned)
    tool_ref = friction_bench.tool_track(arm, ref)
    after = np.arange(1, n + 1) * OUT_S > 20.0 + 1e-9
    print(
        f"\nrollout to {end:g} s (hold {hold:g} s), reference generalized_alpha "
        f"{REFERENCE_MS:g} ms; {load()}"
    )
    print(
        "| integrator | h [ms] | max \\|theta - plan\\| [mrad] | max \\|tool - plan\\| [mm] "
        "| residual vibration [um] | \\|theta - ref\\| [rad] | \\|tool - ref\\| [mm] "
        "| wall [s] | failure |"
    )
    for (name, h_ms), (theta, w, _, fail) in runs.items():
        tool = friction_bench.tool_track(arm, theta)
        hold_track = tool[after] - tool[-1]
        residual = 0.5 * (hold_track.max(axis=0) - hold_track.min(axis=0)).max()
        print(
            f"| {name} | {h_ms:g} | {1e3 * np.abs(theta - planned).max():.4f} | "
            f"{1e3 * np.linalg.norm(tool - tool_plan, axis=1).max():.6f} | "
            f"{1e6 * residual:.3f} | {np.abs(theta - ref).max():.2e} | "
            f"{1e3 * np.linalg.norm(tool - tool_ref, axis=1).max():.2e} | {w:.1f} | {fail} |",
            flush=True,
        )
    print(load())


def slit(steps_ms="5,2", quick="1"):
    from sccm_jax.sim.crossing import crossing_metrics, crossing_rollout, tool_track
    from sccm_jax.studies import slit as sl

    arm = sj.load_arm("configs/paper.toml")
    scenario = sl.load_scenario("configs/scenarios/slit_crossing.toml", quick=quick == "1")
    crossing = sl.prepare_crossing(arm, scenario)
    stop = float(scenario.approach_time)
    print(
        f"slit crossing ({'quick' if quick == '1' else 'full'}), approach ends {stop} s; {load()}"
    )

    def sample(arm, crossing, s):
        theta, carry, res = crossing_rollout(arm, crossing, s)
        return theta, crossing_metrics(arm, crossing, theta, carry, res)

    rows = {}
    for name, h_ms in [("generalized_alpha", REFERENCE_MS)] + [
        (n, float(h)) for h in steps_ms.split(",") for n in SCHEMES
    ]:
        chosen = settings(name, h_ms, 0.02, 0.02)
        s = dataclasses.replace(scenario.settings, **{k: getattr(chosen, k) for k in CHOSEN})
        t0 = time.perf_counter()
        exe = jax.jit(sample, static_argnames="s").lower(arm, crossing, s=s).compile()
        c = time.perf_counter() - t0
        t0 = time.perf_counter()
        theta, m = jax.block_until_ready(exe(arm, crossing))
        w = time.perf_counter() - t0
        dev = (
            np.asarray(tool_track(arm, crossing.slit, theta))[:, 1]
            - np.asarray(crossing.tool_plan)[:, 1]
        )
        held = np.asarray(crossing.time) >= stop
        rows[name, h_ms] = (jax.tree.map(np.asarray, m), 0.5 * np.ptp(dev[held]), c, w)
    ref_m, ref_res, _, _ = rows["generalized_alpha", REFERENCE_MS]
    print(
        "| integrator | h [ms] | amplitude [mm] | max deviation [mm] | smallest clearance [mm] "
        "| first contact [s] | residual vibration in the hold [mm] | amplitude - ref [um] "
        "| residual - ref [um] | clearance - ref [um] | compile [s] | wall [s] | failure |"
    )
    for (name, h_ms), (m, res, c, w) in rows.items():
        print(
            f"| {name} | {h_ms:g} | {1e3 * float(m.amplitude):.4f} | "
            f"{1e3 * float(m.max_deviation):.4f} | {1e3 * float(m.min_clearance):.4f} | "
            f"{float(m.first_contact_time):.3f} | {1e3 * res:.4f} | "
            f"{1e6 * float(m.amplitude - ref_m.amplitude):+.2f} | {1e6 * (res - ref_res):+.2f} | "
            f"{1e6 * float(m.min_clearance - ref_m.min_clearance):+.2f} | {c:.1f} | {w:.2f} | "
            f"{dy.FAILURES[int(m.failure)]} |",
            flush=True,
        )
    print(load())


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "paper"
    {"speed": speed, "paper": paper, "slit": slit}[what](*sys.argv[2:])
