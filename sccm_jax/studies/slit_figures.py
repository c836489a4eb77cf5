"""The files of one slit crossing (Sec. 5.5): Fig. 23 (`crossing_figure`) and the series.npz that
`sccm replay` and the animation read (`write_series`). The crossing itself: `studies/slit.py`.
"""

from __future__ import annotations

import numpy as np

from sccm_jax.config.slit import SlitScenario
from sccm_jax.model.arm import Arm
from sccm_jax.model.clearance import body_names

SLIT_FIELDS = ("origin", "axis", "normal", "gap", "depth", "thickness")  # of `clearance.Slit`


def crossing_figure(sims: dict[str, dict], scenario: SlitScenario, tool_height: float, path):
    """Fig. 23: tool centre (solid) and its upper/lower surfaces (dashed) in the slit against
    the safety lines (the plates, red); deviation from the plan; smallest clearance in time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure

    fig, axes = plt.subplots(3, 1, figsize=(10, 11), constrained_layout=True)
    ax = axes[0]
    half = 0.5e3 * tool_height
    gap = 1e3 * scenario.gap
    first = next(iter(sims.values()))
    ax.plot(1e3 * first["tool_plan"][:, 0], 1e3 * first["tool_plan"][:, 1], "k:", label="plan")
    colors = ("tab:blue", "tab:green", "tab:orange")
    for (label, sim), color in zip(sims.items(), colors, strict=False):
        x, y = 1e3 * sim["tool"][:, 0], 1e3 * sim["tool"][:, 1]
        ax.plot(x, y, color=color, label=f"tool centre ({label})")
        ax.plot(x, y + half, "--", color=color, lw=0.8)
        ax.plot(x, y - half, "--", color=color, lw=0.8, label=f"tool surfaces ({label})")
    x_max = 1e3 * max(float(s["tool"][:, 0].max()) for s in sims.values())
    for y in (0.0, gap):
        ax.plot([0.0, max(x_max, 1.0)], [y, y], "r", lw=2)
    ax.axvline(0.0, color="r", lw=0.5, ls=":")
    ax.set_xlabel("X: along the slit from the mouth [mm]")
    ax.set_ylabel("Y: height above the lower surface [mm]")
    ax.set_title(f"slit crossing ({scenario.name}): {gap:.0f} mm gap, safety lines in red")
    # legends beside the panels: inside, "best" still covered the curves
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    for (label, sim), color in zip(sims.items(), colors, strict=False):
        dev = 1e3 * (sim["tool"][:, 1] - sim["tool_plan"][:, 1])
        axes[1].plot(sim["time"], dev, color=color, label=label)
        clear = 1e3 * sim["clearances"].min(axis=2)
        axes[2].plot(sim["time"], clear[:, -1], color=color, label=f"tool ({label})")
        axes[2].plot(
            sim["time"], clear[:, :-1].min(axis=1), "--", color=color, label=f"links ({label})"
        )
    tol = 0.5 * (gap - 2 * half)
    for s in (-tol, tol):
        axes[1].axhline(s, color="r", ls="--", lw=0.8)
    axes[1].set_ylabel("tool height - plan [mm]")
    axes[1].set_title(f"deviation across the slit (tolerance +-{tol:.1f} mm dashed)")
    axes[2].axhline(0.0, color="r", lw=1)
    axes[2].set_ylabel("smallest clearance [mm]")
    axes[2].set_xlabel("time [s]")
    for a in axes[1:]:
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save_figure(fig, path)


def write_series(path, arm: Arm, sim: dict, **extra):
    """series.npz of a `simulate_crossing` result, with the slit's plates (for `sccm replay`
    and the animation) and the `extra` arrays."""
    from sccm_jax.app import io

    return io.write_npz(
        path,
        **{k: sim[k] for k in ("time", "theta", "tool", "tool_plan", "clearances")},
        **extra,
        body_names=np.asarray(body_names(arm)),
        **{f"slit_{f}": np.asarray(getattr(sim["slit"], f)) for f in SLIT_FIELDS},
    )
