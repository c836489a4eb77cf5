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

from sccm_jax.arm import Arm
from sccm_jax.cables import cable_state
from sccm_jax.kinematics import cable_lengths, joint_angles, segment_angles
from sccm_jax.statics import equilibrium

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


def bend_cycle(arm: Arm, segment: int, amplitude: float, steps: int) -> dict:
    """Quasi-static cycle: equilibrium after each motor step, friction direction tracked.

    Returns arrays per step: plan and equilibrium bending angle of `segment` [rad], take-up of
    the pulling cable [m] (positive = reeled in), its motor- and anchor-end tensions [N], the
    Newton residual and convergence flags.
    """
    plan = bend_plan(arm, segment, amplitude, steps)
    motor = jax.vmap(lambda th: cable_lengths(arm, th))(plan) - cable_lengths(arm, plan[0])
    owned = np.flatnonzero(np.asarray(arm.cable_segment) == segment)
    pulling = int(owned[np.argmin(np.asarray(motor[steps, owned]))])  # most reeled in at the top

    def step(theta_prev, motor_k):
        eq = equilibrium(arm, motor_k, theta0=theta_prev, previous=theta_prev)
        state = cable_state(arm, eq.theta, None, motor_k, sliding=eq.sliding)
        out = (eq.theta, state.motor_tension, state.anchor_tension, eq.residual_norm, eq.converged)
        return eq.theta, out

    _, (theta, t_motor, t_anchor, residual, converged) = jax.jit(
        lambda m: jax.lax.scan(step, plan[0], m)
    )(motor)
    bend = jax.vmap(lambda th: segment_angles(arm, th))(theta)[:, segment, 0]
    return {
        "planned_bend_rad": np.asarray(jax.vmap(lambda th: segment_angles(arm, th))(plan))[
            :, segment, 0
        ],
        "bend_rad": np.asarray(bend),
        "pulling_cable": pulling,
        "take_up_m": -np.asarray(motor[:, pulling]),
        "motor_tension_n": np.asarray(t_motor[:, pulling]),
        "anchor_tension_n": np.asarray(t_anchor[:, pulling]),
        "residual_n_m": np.asarray(residual),
        "converged": np.asarray(converged),
    }


def reproduce(arm: Arm, out_dir, quick: bool) -> dict:
    """`sccm reproduce` study: hysteresis loops with mu = 0 and with the configured mu."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.io import save_figure, write_json

    out_dir = Path(out_dir)
    model = leading_segments(arm, 1) if quick else arm
    steps, amplitude = (16, np.deg2rad(30.0)) if quick else (40, np.deg2rad(30.0))
    mu = float(arm.hole_mu)
    runs = {
        m: bend_cycle(model.replace(hole_mu=jnp.asarray(m)), 0, amplitude, steps) for m in (0.0, mu)
    }
    failed = {m: int(np.sum(~r["converged"])) for m, r in runs.items()}
    summary = {}
    for m, r in runs.items():
        summary[f"mu={m:g}"] = {
            "bend_loop_area_mm_deg": loop_area(1e3 * r["take_up_m"], np.degrees(r["bend_rad"])),
            "tension_loop_area_n2": loop_area(r["motor_tension_n"], r["anchor_tension_n"]),
            "max_bend_lag_deg": float(
                np.degrees(np.max(np.abs(r["bend_rad"] - r["planned_bend_rad"])))
            ),
            "tension_ratio_at_top": float(
                r["motor_tension_n"][steps] / r["anchor_tension_n"][steps]
            ),
            "unconverged_steps": failed[m],
        }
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
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for m, r in runs.items():
        label = f"mu = {m:g}"
        axes[0].plot(1e3 * r["take_up_m"], np.degrees(r["bend_rad"]), ".-", ms=3, label=label)
        axes[1].plot(r["motor_tension_n"], r["anchor_tension_n"], ".-", ms=3, label=label)
    axes[0].set_xlabel(f"take-up of cable {runs[mu]['pulling_cable']} [mm]")
    axes[0].set_ylabel("bending angle of segment 0 [deg]")
    lims = [
        min(axes[1].get_xlim()[0], axes[1].get_ylim()[0]),
        max(axes[1].get_xlim()[1], axes[1].get_ylim()[1]),
    ]
    axes[1].plot(lims, lims, "k:", lw=0.8, label="equal tensions")
    axes[1].set_xlabel("tension at the motor [N]")
    axes[1].set_ylabel("tension at the anchor [N]")
    for ax in axes:
        ax.legend()
        ax.grid(alpha=0.3)
    fig.suptitle(f"Quasi-static bend-and-return cycle ({model.name}, {steps} steps per stroke)")
    fig_path = save_figure(fig, out_dir / "hysteresis.png")
    s0, s1 = summary["mu=0"], summary[f"mu={mu:g}"]
    rows = [
        {
            "quantity": "hole friction coefficient mu (input)",
            "paper": "0.309 (calibrated, Sec. 4.1)",
            "model": f"{mu:g}",
            "difference": "none",
            "cause": "taken from the paper",
        },
        {
            "quantity": "bend hysteresis loop area, mu = 0 / mu = configured [mm deg]",
            "paper": "not reported",
            "model": f"{s0['bend_loop_area_mm_deg']:.2e} / {s1['bend_loop_area_mm_deg']:.3g}",
            "difference": "n/a",
            "cause": "paper states the hysteresis qualitatively (Sec. 6) only",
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
        f"Arm {model.name}: segment 0 bent to {np.degrees(amplitude):.0f} deg and back in "
        f"{steps} motor steps per stroke; motors follow l_m = l(theta_plan) - l(0). "
        f"Maximum lag behind the plan: {s1['max_bend_lag_deg']:.2f} deg with mu = {mu:g}, "
        f"{s0['max_bend_lag_deg']:.1e} deg with mu = 0. Unconverged steps: {failed}."
    ]
    return {"rows": rows, "figures": [fig_path], "notes": notes, "summary": summary}
