"""Capstan hysteresis against the rate (issue 14): dynamic bend-and-return cycles with the
stick_slip law against the quasi-static cycle (printed table and a figure).

    python benchmarks/friction.py hysteresis [PERIODS MUS FIGURE SIGMA H_MS]
    python benchmarks/hysteresis.py [PERIODS MUS FIGURE SIGMA H_MS]

Results: docs/dynamics.md, "Hysteresis against the rate".
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import sccm_jax as sj
from sccm_jax.sim import rollout as dy


def hysteresis(
    periods="4,8,16,32",
    mus="0.309,0",
    figure="docs/img/hysteresis_rate.png",
    sigma="0",
    h_ms="2",
):
    """Dynamic bend-and-return cycles of segment 0 (the first segment of the paper arm alone,
    `leading_segments(arm, 1)`: 6 joints, its 3 cables; joint legs with minimum-jerk timing,
    motors on l(theta_plan) - l(0)), 20 deg and back in `period` seconds, generalized-alpha
    at `h_ms` with the stick_slip law (presliding length `sigma` [m]), for each mu of `mus`.

    Printed per period: the loop area of the bending angle against the pulling cable's
    take-up; the loop width (bend of the return stroke minus that of the up stroke at half
    the largest take-up), against the quasi-static cycle of `studies.hysteresis.bend_cycle`
    (equilibria, sliding direction tracked: the rate -> 0 reference); the pulling cable's
    motor/anchor ratio as a fraction of the capstan bound, ``ln(T_m / T_a) / (mu sum eta)``
    (+-1: on the bound), at mid-stroke and its extremes over the run, and the share of the
    cycle spent on the bound. One horizon (the longest period + 1 s) for every period: one
    compiled program. `figure`: loops and ratio fractions ("" to skip)."""
    import os

    from sccm_jax.model import friction
    from sccm_jax.sim.planning import Waypoint, plan_trajectory
    from sccm_jax.studies.hysteresis import bend_cycle, leading_segments, loop_area

    arm0 = leading_segments(sj.load_arm("configs/paper.toml"), 1)
    amp = np.deg2rad(20.0)
    top = np.array([[amp, 0.0]])
    periods = [float(x) for x in periods.split(",")]
    horizon = max(periods) + 1.0
    h = float(h_ms) * 1e-3
    every = int(round(0.01 / h))
    settings = dy.Settings(
        "generalized_alpha",
        h,
        every,
        every,
        friction_law="stick_slip",
        presliding_length=float(sigma),
    )
    bend_of = jax.jit(jax.vmap(lambda th: sj.segment_angles(arm0, th)[0, 0]))
    wrap_of = jax.jit(jax.vmap(lambda th: friction.hole_wrap_angles(arm0, th)))

    def width(take, bend):
        """Return-stroke bend minus up-stroke bend at half the largest take-up [deg]."""
        k_top = int(np.argmax(take))
        half = 0.5 * take[k_top]
        up = np.interp(half, take[: k_top + 1], bend[: k_top + 1])
        down_take, down_bend = take[k_top:][::-1], bend[k_top:][::-1]
        return float(np.interp(half, down_take, down_bend) - up)

    print(
        f"hysteresis, {arm0.name}, 20 deg bend and back, {settings.integrator} {h_ms} ms, "
        f"stick_slip (sigma {float(sigma):g} m), horizon {horizon:g} s, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    rows, curves = [], {}
    for mu in (float(m) for m in mus.split(",")):
        arm = arm0.replace(hole_mu=jnp.asarray(mu))
        qs = bend_cycle(arm, 0, amp, 80)
        y = qs["pulling_cable"]
        qs_take, qs_bend = 1e3 * qs["take_up_m"][:, y], np.degrees(qs["bend_rad"])
        qs_lag = qs_bend - np.degrees(qs["planned_bend_rad"])
        curves[(mu, "quasi-static")] = (qs_take, qs_lag, None, None)
        print(
            f"| mu {mu:g} | quasi-static (80 steps a stroke) | loop area "
            f"{loop_area(qs_take, qs_bend):.4f} mm deg | width "
            f"{width(qs_take, qs_bend):.5f} deg |",
            flush=True,
        )
        print(
            "| mu | period [s] | loop area [mm deg] | loop width [deg] | ratio/bound mid-up "
            "| mid-down | max | min | on the bound [% of strokes] | failure | wall [s] |"
        )
        for period in periods:
            wps = [
                Waypoint(0.0, np.zeros((1, 2))),
                Waypoint(period / 2, top, leg="joint"),
                Waypoint(period, np.zeros((1, 2)), leg="joint"),
                Waypoint(horizon, np.zeros((1, 2)), leg="joint"),
            ]
            plan = plan_trajectory(arm, wps)
            t0 = time.perf_counter()
            sim = dy.simulate_plan(arm, plan, settings, end_time=horizon, raise_on_failure=False)
            wall = time.perf_counter() - t0
            if sim.time[-1] < period:
                print(
                    f"| {mu:g} | {period:g} | failure {sim.failure} at t = "
                    f"{sim.failure_time:.3f} s | wall {wall:.0f} s |",
                    flush=True,
                )
                continue
            take = -1e3 * np.asarray(sim.motor)[:, y]
            bend = np.degrees(np.asarray(bend_of(sim.theta)))
            keep = sim.time <= period + 1e-9
            area = loop_area(take[keep], bend[keep])
            w = width(take[keep], bend[keep])
            total = mu * np.asarray(wrap_of(sim.theta))[:, y].sum(axis=(1, 2))
            ratio = sim.motor_tension[:, y] / sim.anchor_tension[:, y]
            use = np.log(ratio) / np.where(total > 0, total, np.inf)
            up, down = np.searchsorted(sim.time, [period / 4, 3 * period / 4])
            on = float(np.mean(np.abs(use[keep]) > 0.999)) if mu > 0 else float("nan")
            rows.append((mu, period, area, w, use[up], use[down], use.max(), use.min(), on))
            lag = bend - np.degrees(np.asarray(bend_of(sim.theta_plan)))
            curves[(mu, period)] = (take[keep], lag[keep], sim.time / period, use)
            print(
                f"| {mu:g} | {period:g} | {area:.4f} | {w:.5f} | {use[up]:+.6f} | "
                f"{use[down]:+.6f} | {use.max():+.6f} | {use.min():+.6f} | {100 * on:.1f} | "
                f"{sim.failure} | {wall:.0f} |",
                flush=True,
            )
    if figure:
        np.savez(  # the curves, to redraw the figure without re-running
            "/tmp/hysteresis_curves.npz",
            **{
                f"{mu}_{p}_{i}": a
                for (mu, p), c in curves.items()
                for i, a in enumerate(c)
                if a is not None
            },
        )
        _hysteresis_figure(curves, figure)
        print(f"figure: {figure}")


def _hysteresis_figure(curves, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(13, 4.8))
    for (mu, period), (take, bend, tau, use) in curves.items():
        if period == "quasi-static":
            ax0.plot(take, bend, "k--", lw=1.5, label=f"mu = {mu:g}, quasi-static")
            continue
        ax0.plot(take, bend, lw=1, label=f"mu = {mu:g}, period {period:g} s")
        if mu > 0:
            ax1.plot(tau, use, lw=1, label=f"period {period:g} s")
    ax0.set_xlabel("take-up of the pulling cable [mm]")
    ax0.set_ylabel("bend of segment 0 minus planned bend [deg]")
    ax0.set_title("bend lag against take-up, 20 deg and back (loop area = bend loop area)")
    ax0.legend(fontsize=7)
    for b in (1, -1):
        ax1.axhline(b, color="r", lw=0.8, ls=":")
    ax1.set_xlim(0, 1.25)
    ax1.set_xlabel("t / period")
    ax1.set_ylabel("ln(T_motor / T_anchor) / (mu sum eta)")
    ax1.set_title("pulling cable: tension ratio against the capstan bounds (+-1)")
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    hysteresis(*sys.argv[2 if sys.argv[1:2] == ["hysteresis"] else 1 :])
