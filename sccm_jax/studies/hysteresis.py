"""Capstan hysteresis (Eq. 30): a quasi-static bend-and-return cycle driven by the motors.

The motors follow the planner program ``l_m(t) = l(theta_plan(t)) - l(0)`` for a segment bent
to ``amplitude`` and back (all other segments straight); without friction this keeps every
cable at its pretension and the arm exactly on the plan. Every step solves the static
equilibrium (`statics.equilibrium`) with the sliding direction tracked from the previous step,
so the holes resist the motion in the direction the cables actually slide. Recorded per step:
the segment's bending angle, the take-up of the cable that pulls it, and that cable's
motor-end and anchor-end tensions. With friction the two curves form loops; with mu = 0 they
retrace themselves (loop area zero to rounding).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.model.cables import cable_state
from sccm_jax.model.kinematics import cable_lengths, joint_angles, segment_angles
from sccm_jax.model.statics import equilibrium
from sccm_jax.studies.paper import KEY_SEC41_FRICTION

# per-joint (N), per-cable (W) and per-crossing (W, N) leaves of the Arm
_JOINT_FIELDS = ("link_length", "link_mass", "link_com", "link_inertia", "link_diameter")
_JOINT_FIELDS += ("disc_offset", "linkage_radius", "linkage_length")
_CABLE_FIELDS = ("cable_modulus", "cable_area", "cable_free_length", "cable_pretension")
_CROSSING_FIELDS = ("hole_radius", "hole_angle")


def leading_segments(arm: Arm, count: int) -> Arm:
    """The arm cut after its first `count` segments, keeping the cables anchored in them."""
    joints = int(arm.segment_start[count])
    cables = np.flatnonzero(np.asarray(arm.cable_segment) < count)
    changes = {f: getattr(arm, f)[:joints] for f in _JOINT_FIELDS}
    changes |= {f: getattr(arm, f)[cables] for f in _CABLE_FIELDS}
    changes |= {f: getattr(arm, f)[cables][:, :joints] for f in _CROSSING_FIELDS}
    return arm.replace(
        name=f"{arm.name}[:{count}]",
        joints_per_segment=arm.joints_per_segment[:count],
        cable_segment=tuple(int(arm.cable_segment[c]) for c in cables),
        **changes,
    )


def bend_plan(arm: Arm, segment: int, amplitude: float, steps: int) -> jax.Array:
    """(2 steps + 1, 2N) planned theta: segment `segment` bent in t1 (alpha) 0 -> amplitude -> 0."""
    up = np.linspace(0.0, amplitude, steps + 1)
    alpha = np.concatenate([up, up[-2::-1]])
    seg = np.zeros((alpha.size, arm.n_segments, 2))
    seg[:, segment, 0] = alpha
    return jax.vmap(lambda s: joint_angles(arm, s))(jnp.asarray(seg))


def loop_area(x: np.ndarray, y: np.ndarray) -> float:
    """Signed area enclosed by the closed polyline (x, y) (shoelace formula)."""
    x, y = np.asarray(x), np.asarray(y)
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def cycle_work(take_up: np.ndarray, tension: np.ndarray) -> float:
    """Net work the motors do over a closed cycle [J]: ``sum_y oint F_y d(take-up_y)``
    (trapezoid rule; take-up and tension (steps, W)). It is what friction dissipated; without
    friction the elastic energy returns to its start and this vanishes."""
    mid = 0.5 * (tension[1:] + tension[:-1])
    return float(np.sum(mid * np.diff(take_up, axis=0)))


@jax.jit
def quasi_static_path(arm: Arm, theta_start: jax.Array, motor: jax.Array):
    """Equilibria along a motor program (steps, W) [m], each step starting from and tracking
    friction against the previous one. Returns per step theta, motor- and anchor-end
    tensions, residual and convergence flag (arrays with a leading steps axis)."""

    def step(theta_prev, motor_k):
        eq = equilibrium(arm, motor_k, theta0=theta_prev, previous=theta_prev)
        state = cable_state(arm, eq.theta, None, motor_k, sliding=eq.sliding)
        out = (eq.theta, state.motor_tension, state.anchor_tension, eq.residual_norm, eq.converged)
        return eq.theta, out

    return jax.lax.scan(step, theta_start, motor)[1]


def bend_cycle(arm: Arm, segment: int, amplitude: float, steps: int) -> dict:
    """Quasi-static cycle: equilibrium after each motor step, friction direction tracked.

    Returns per step: planned and equilibrium bending angle of `segment` [rad]; take-up
    (positive = reeled in) [m] and motor-end tension [N] of every cable (steps, W); the index of
    the cable that pulls the bend and its anchor-end tension [N]; the Newton residual [N m] and
    convergence flags.
    """
    plan = bend_plan(arm, segment, amplitude, steps)
    motor = jax.vmap(lambda th: cable_lengths(arm, th))(plan) - cable_lengths(arm, plan[0])
    owned = np.flatnonzero(np.asarray(arm.cable_segment) == segment)
    pulling = int(owned[np.argmin(np.asarray(motor[steps, owned]))])  # most reeled in at the top

    theta, t_motor, t_anchor, residual, converged = quasi_static_path(arm, plan[0], motor)
    bend = jax.vmap(lambda th: segment_angles(arm, th)[segment, 0])
    return {
        "planned_bend_rad": np.asarray(bend(plan)),
        "bend_rad": np.asarray(bend(theta)),
        "pulling_cable": pulling,
        "take_up_m": -np.asarray(motor),
        "motor_tension_n": np.asarray(t_motor),
        "anchor_tension_n": np.asarray(t_anchor[:, pulling]),
        "residual_n_m": np.asarray(residual),
        "converged": np.asarray(converged),
    }


def cycle_summary(run: dict, steps: int) -> dict:
    """Key numbers of one `bend_cycle`: loop areas, dissipated work, lag, capstan ratio."""
    y = run["pulling_cable"]
    take_up, t_motor = run["take_up_m"][:, y], run["motor_tension_n"][:, y]
    return {
        "dissipated_work_mj": 1e3 * cycle_work(run["take_up_m"], run["motor_tension_n"]),
        "bend_loop_area_mm_deg": loop_area(1e3 * take_up, np.degrees(run["bend_rad"])),
        "tension_loop_area_n2": abs(loop_area(t_motor, run["anchor_tension_n"])),
        "max_bend_lag_deg": float(
            np.degrees(np.max(np.abs(run["bend_rad"] - run["planned_bend_rad"])))
        ),
        "tension_ratio_at_top": float(t_motor[steps] / run["anchor_tension_n"][steps]),
        "unconverged_steps": int(np.sum(~run["converged"])),
    }


def _figure(runs: dict, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for mu, r in runs.items():
        y, label = r["pulling_cable"], f"mu = {mu:g}"
        take_up = 1e3 * r["take_up_m"][:, y]
        axes[0].plot(take_up, np.degrees(r["bend_rad"]), ".-", ms=3, label=label)
        lag = np.degrees(r["bend_rad"] - r["planned_bend_rad"])
        axes[1].plot(take_up, lag, ".-", ms=3, label=label)
        axes[2].plot(r["motor_tension_n"][:, y], r["anchor_tension_n"], ".-", ms=3, label=label)
    axes[0].set_ylabel("bending angle of segment 0 [deg]")
    axes[1].set_ylabel("bending angle minus plan [deg]")
    for ax in axes[:2]:
        ax.set_xlabel(f"take-up of cable {y} [mm]")
    lo = min(axes[2].get_xlim()[0], axes[2].get_ylim()[0])
    hi = max(axes[2].get_xlim()[1], axes[2].get_ylim()[1])
    axes[2].plot([lo, hi], [lo, hi], "k:", lw=0.8, label="equal tensions")
    axes[2].set_xlabel(f"tension of cable {y} at the motor [N]")
    axes[2].set_ylabel(f"tension of cable {y} at the anchor [N]")
    for ax in axes:
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return fig


def reproduce(arm: Arm, out_dir, quick: bool) -> dict:
    """`sccm reproduce` study: the bend-and-return cycle with mu = 0 and with the configured mu.

    Quick mode uses the first segment alone (its own three cables) and 16 steps per stroke; the
    full mode the whole arm and 40 steps per stroke.
    """
    from sccm_jax.app.io import save_figure, write_json

    out_dir = Path(out_dir)
    model = leading_segments(arm, 1) if quick else arm
    steps, amplitude = (16 if quick else 40), np.deg2rad(30.0)
    mu = float(arm.hole_mu)
    runs = {
        m: bend_cycle(model.replace(hole_mu=jnp.asarray(m)), 0, amplitude, steps) for m in (0.0, mu)
    }
    summary = {f"mu={m:g}": cycle_summary(r, steps) for m, r in runs.items()}
    write_json(
        out_dir / "hysteresis.json",
        {
            "arm": model.name,
            "steps_per_stroke": steps,
            "amplitude_rad": amplitude,
            "summary": summary,
            "runs": {f"mu={m:g}": r for m, r in runs.items()},
        },
    )
    title = f"Quasi-static bend-and-return cycle ({model.name}, {steps} steps per stroke)"
    fig_path = save_figure(_figure(runs, title), out_dir / "hysteresis.png")
    s0, s1 = summary["mu=0"], summary[f"mu={mu:g}"]
    pair = "{:.2g} / {:.3g}"
    rows = [
        {
            "quantity": "hole friction coefficient mu (input)",
            "paper": "0.309 (calibrated, Sec. 4.1)",
            "model": f"{mu:g}",
            "difference": "none",
            "cause": "taken from the paper",
            "key": KEY_SEC41_FRICTION,
        },
        {
            "quantity": "work dissipated per cycle, mu = 0 / configured mu [mJ]",
            "paper": "not reported",
            "model": pair.format(s0["dissipated_work_mj"], s1["dissipated_work_mj"]),
            "difference": "n/a",
            "cause": "the paper describes the friction hysteresis only qualitatively (Sec. 6)",
        },
        {
            "quantity": "bend loop area of the pulling cable, mu = 0 / configured mu [mm deg]",
            "paper": "not reported",
            "model": pair.format(s0["bend_loop_area_mm_deg"], s1["bend_loop_area_mm_deg"]),
            "difference": "n/a",
            "cause": "paper: not reported",
        },
        {
            "quantity": "motor/anchor tension ratio of the pulling cable at full bend",
            "paper": "not reported",
            "model": f"{s0['tension_ratio_at_top']:.4f} / {s1['tension_ratio_at_top']:.4f}",
            "difference": "n/a",
            "cause": "Eq. 30 with the geometric wrap angles",
        },
    ]
    notes = [
        f"Arm {model.name}: segment 0 bent in alpha to {np.degrees(amplitude):.0f} deg and back in "
        f"{steps} motor steps per stroke, motors on l_m = l(theta_plan) - l(0). Largest deviation "
        f"from the plan: {s1['max_bend_lag_deg']:.3f} deg with mu = {mu:g}, "
        f"{s0['max_bend_lag_deg']:.3f} deg with mu = 0 (equal tensions do not hold a bent "
        "segment exactly). Cables are stiff (k ~ 1e5 N/m): friction changes tensions by several "
        "N but the bend by a fraction of a degree. Unconverged steps: "
        f"{s0['unconverged_steps']} (mu = 0), {s1['unconverged_steps']} (mu = {mu:g})."
    ]
    return {"rows": rows, "figures": [fig_path], "notes": notes, "summary": summary}
