"""Matplotlib figures of the library's results (Agg backend, written with `io.save_figure`).

Plot helpers take plain arrays and return the written paths; they compute nothing physical.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sccm_jax.app.io import save_figure  # noqa: E402

PLANE_NAMES = ("XY", "XZ", "YZ")


def ellipse_points(values, directions, n: int = 181) -> np.ndarray:
    """(n, 2) points of the ellipse with semi-axes `values` (2,) along `directions` (columns)."""
    phi = np.linspace(0.0, 2 * np.pi, n)
    circle = np.stack([np.cos(phi), np.sin(phi)])
    return (np.asarray(directions) @ (np.asarray(values)[:, None] * circle)).T


def stiffness_ellipses(
    sets: dict[str, tuple[np.ndarray, np.ndarray]], path: Path, title: str, unit: str = "N/m"
) -> Path:
    """One panel per plane (XY, XZ, YZ): ellipses of several labelled sets.

    sets: label -> (values (3, 2), directions (3, 2, 2)) in `PLANE_NAMES` order.
    """
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), gridspec_kw={"wspace": 0.35})
    # nearly equal sets must stay visible: the first drawn widest and lightest, later ones
    # thinner and dashed on top of it
    styles = [
        {"lw": 5.0, "alpha": 0.35, "ls": "-"},
        {"lw": 1.8, "alpha": 1.0, "ls": "--"},
        {"lw": 1.2, "alpha": 1.0, "ls": ":"},
    ]
    for p, ax in enumerate(axes):
        for k, (label, (values, directions)) in enumerate(sets.items()):
            pts = ellipse_points(values[p], directions[p])
            style = styles[k] if k < len(styles) else {"lw": 1.0, "ls": "-."}
            ax.plot(pts[:, 0], pts[:, 1], label=label, zorder=2 + k, **style)
        a, b = PLANE_NAMES[p]
        ax.set_xlabel(f"stiffness along {a} [{unit}]")
        ax.set_ylabel(f"stiffness along {b} [{unit}]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.axhline(0, color="0.8", lw=0.5)
        ax.axvline(0, color="0.8", lw=0.5)
        ax.set_title(f"{PLANE_NAMES[p]} plane")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.02), ncol=len(sets))
    fig.suptitle(title)
    return save_figure(fig, path)


def matrix_heatmaps(
    mats: dict[str, np.ndarray], path: Path, title: str, labels=None, row_labels=None
) -> Path:
    """Side-by-side annotated heat maps of equally shaped matrices; `labels` name the columns
    (and the rows, unless `row_labels` is given)."""
    fig, axes = plt.subplots(1, len(mats), figsize=(5.2 * len(mats), 4.6))
    axes = np.atleast_1d(axes)
    for ax, (name, m) in zip(axes, mats.items(), strict=True):
        m = np.asarray(m)
        lim = np.nanmax(np.abs(m)) or 1.0
        ax.imshow(m, cmap="RdBu_r", vmin=-lim, vmax=lim)
        for (i, j), v in np.ndenumerate(m):
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7)
        if labels is not None:
            ax.set_xticks(range(len(labels)), labels)
        rows = labels if row_labels is None else row_labels
        if rows is not None:
            ax.set_yticks(range(len(rows)), rows)
        ax.set_title(name, fontsize=9)
    fig.suptitle(title)
    return save_figure(fig, path)


def lines(
    x: np.ndarray,
    series: dict[str, np.ndarray],
    path: Path,
    title: str,
    xlabel: str,
    ylabel: str,
    logy: bool = False,
    markers: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
    vlines: dict[str, float] | None = None,
) -> Path:
    """Curves y(x) per label, optional labelled point sets (e.g. the paper's values) and
    vertical marker lines (e.g. a critical tension)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    for label, y in series.items():
        ax.plot(x, y, label=label)
    for label, (mx, my) in (markers or {}).items():
        ax.plot(mx, my, "o", label=label)
    for label, xv in (vlines or {}).items():
        if np.isfinite(xv):
            ax.axvline(xv, ls="--", color="0.4", lw=1)
            ax.text(xv, ax.get_ylim()[1], f" {label}", va="top", fontsize=8, color="0.3")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def grouped_bars(
    groups: dict[str, np.ndarray],
    path: Path,
    title: str,
    xlabel: str,
    ylabel: str,
    markers: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> Path:
    """Bars of several equally long series side by side (e.g. mode order x tension), with
    optional labelled points (x is the 1-based bar position)."""
    fig, ax = plt.subplots(figsize=(8.5, 4.6))
    n = len(groups)
    width = 0.8 / max(n, 1)
    for i, (label, y) in enumerate(groups.items()):
        y = np.asarray(y)
        ax.bar(np.arange(1, y.size + 1) + (i - (n - 1) / 2) * width, y, width, label=label)
    for label, (mx, my) in (markers or {}).items():
        ax.plot(mx, my, "k*", ms=9, label=label)
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def _band_or_lines(res_key: np.ndarray, labels: list[str], max_lines: int = 8) -> dict:
    if res_key.shape[0] <= max_lines:
        return dict(zip(labels, res_key, strict=True))
    with warnings.catch_warnings():  # all-NaN columns (every sample buckled) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        q = np.nanpercentile(res_key, [10, 50, 90], axis=0)
    return {"10th percentile": q[0], "median": q[1], "90th percentile": q[2]}


def sweep_figures(res: dict, labels: list[str], out_dir: Path, title: str) -> list[Path]:
    """Figures of a sweep result (`studies.sweep.evaluate`): sigma, axis stiffness, f1 vs tension.

    Buckled samples are NaN in the stiffness arrays and leave gaps in the curves.
    """
    out_dir = Path(out_dir)
    t = res["tension_n"]
    figs = [
        lines(
            t,
            _band_or_lines(res["log_sigma"] / np.log(10), labels),
            out_dir / "log10_sigma.png",
            f"{title}\nstiffness factor (gaps: K_theta not positive definite)",
            "driving tension per cable [N]",
            "log10 det K_e [mixed units]",
        )
    ]
    series = {}
    for a, name in enumerate("xyz"):
        for label, y in _band_or_lines(res["axis_stiffness"][..., a], labels, 2).items():
            series[f"k_{name} {label}"] = y
    figs.append(
        lines(
            t,
            series,
            out_dir / "axis_stiffness.png",
            f"{title}\nend stiffness along the world axes (force only, end free to rotate)",
            "driving tension per cable [N]",
            "stiffness [N/m]",
        )
    )
    if "frequencies_hz" in res:
        figs.append(
            lines(
                t,
                _band_or_lines(res["frequencies_hz"][..., 0], labels),
                out_dir / "fundamental_frequency.png",
                f"{title}\nlowest mode (negative: buckled mode, -growth rate / 2 pi)",
                "driving tension per cable [N]",
                "signed frequency [Hz]",
            )
        )
    return figs
