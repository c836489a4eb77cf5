"""Figures of a Monte-Carlo run: histograms of the crossing metrics (Fig. 23 quantities) and
the bar chart of the sensitivities."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def histograms(res: dict, out_dir: Path, title: str) -> list[Path]:
    """Histograms of the smallest clearance, the oscillation amplitude and the largest deviation
    of the simulated samples (Fig. 23 quantities), with the paper's amplitude and tolerance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure
    from sccm_jax.studies.paper import SLIT_AMPLITUDE_MM, SLIT_TOLERANCE_MM

    ok = res["failure"] == 0
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    panels = [
        ("min_clearance", "smallest clearance [mm]", [(0.0, "contact", "r")]),
        (
            "amplitude",
            "oscillation amplitude after entry [mm]",
            [(SLIT_AMPLITUDE_MM, "paper 3.8 mm", "k"), (SLIT_TOLERANCE_MM, "tolerance 6 mm", "r")],
        ),
        (
            "max_deviation",
            "largest deviation from the plan [mm]",
            [(SLIT_TOLERANCE_MM, "tolerance 6 mm", "r")],
        ),
    ]
    from matplotlib.ticker import MaxNLocator

    bins = int(np.clip(2 * np.sqrt(max(int(np.sum(ok)), 1)), 5, 30))
    for ax, (key, label, marks) in zip(axes, panels, strict=True):
        ax.hist(1e3 * np.asarray(res[key])[ok], bins=bins, color="tab:blue", alpha=0.8)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts: whole samples
        for x, text, color in marks:
            ax.axvline(x, color=color, ls="--", label=text)
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return [save_figure(fig, Path(out_dir) / "histograms.png")]


def sensitivity_figure(summary: dict, out_dir: Path) -> list[Path]:
    """Bar chart of the one-sigma effects on the smallest clearance [mm]."""
    sens = summary.get("sensitivities")
    if not sens:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure

    names = [p for p, s in sens.items() if s["one_sigma_effect_m"] is not None]
    vals = [1e3 * sens[p]["one_sigma_effect_m"] for p in names]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.barh(names, vals, color=["tab:red" if v < 0 else "tab:green" for v in vals])
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("clearance change per one standard deviation [mm]")
    ax.set_title(f"sensitivities ({summary['sensitivity_samples']} samples, reverse-mode AD)")
    return [save_figure(fig, Path(out_dir) / "sensitivities.png")]
