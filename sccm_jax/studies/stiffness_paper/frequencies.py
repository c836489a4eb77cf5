"""Fig. 9 (Sec. 5.3, Eq. 36): the natural frequencies against the driving tension."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from sccm_jax.app import io, plots
from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import mass_matrix
from sccm_jax.model.modal import generalized_eigh, signed_frequency
from sccm_jax.model.stiffness import critical_tension, joint_stiffness_parts
from sccm_jax.studies import paper
from sccm_jax.studies.base import paper_row as _row
from sccm_jax.studies.stiffness_paper.common import EXACT, FLIPPED, _g, eq33_theta


def _frequencies(arm, theta, tension, active_scale, tool):
    parts = joint_stiffness_parts(arm, theta, tension)
    values, _ = generalized_eigh(
        parts.passive + active_scale * parts.active, mass_matrix(arm, theta, tool=tool)
    )
    return signed_frequency(values)


def fig9(arm: Arm, out_dir, quick: bool = False) -> dict:
    """1st-10th order frequencies at 100, 500, 1000 N (Fig. 9) against the paper's first order."""
    out_dir = Path(out_dir)
    theta = eq33_theta(arm)
    first = paper.FIRST_FREQUENCY_FIG9_HZ
    tensions = np.asarray([0.0, *first])
    freq = jax.jit(_frequencies, static_argnames=("tool",))
    res = {}
    for label, scale in ((EXACT, 1.0), (FLIPPED, -1.0)):
        for tool in (False, True):
            res[(label, tool)] = np.stack(
                [np.asarray(freq(arm, theta, t, scale, tool=tool)) for t in tensions]
            )
    exact = res[(EXACT, False)]
    # the paper's own numbers: f1^2 = a + b F fits them if K_1 is a passive part plus a term
    # proportional to tension (both over the modal mass)
    ft = np.asarray(list(first))
    f2 = np.asarray(list(first.values())) ** 2
    b, a = np.polyfit(ft, f2, 1)
    passive_share = a / (a + b * 100.0)
    figures = [
        plots.grouped_bars(
            {f"{t:.0f} N": exact[i + 1, :10] for i, t in enumerate(first)},
            out_dir / "frequencies_exact.png",
            f"Fig. 9, {EXACT}, no tool: 1st-10th order at Eq. 33 (negative: buckled mode, "
            "-growth rate / 2 pi)",
            "mode order",
            "signed frequency [Hz]",
            markers={
                "paper 1st order (100 / 500 / 1000 N)": (
                    1 + (np.arange(len(first)) - (len(first) - 1) / 2) * 0.8 / len(first),
                    np.asarray(list(first.values())),
                )
            },
        ),
        plots.grouped_bars(
            {f"{t:.0f} N": res[(FLIPPED, False)][i + 1, :10] for i, t in enumerate(first)},
            out_dir / "frequencies_sign_flipped.png",
            f"Fig. 9, {FLIPPED}, no tool",
            "mode order",
            "frequency [Hz]",
        ),
    ]
    io.write_json(
        out_dir / "fig9.json",
        {
            "tension_n": tensions,
            "tension_pattern": "same tension in all driving cables (assumed)",
            "frequencies_hz": {
                f"{label}, {'tool' if tool else 'no tool'}": v[:, :10]
                for (label, tool), v in res.items()
            },
            "paper_first_order_hz": first,
            "paper_fit_f1_squared": {
                "a_hz2": a,
                "b_hz2_per_n": b,
                "passive_share_100n": passive_share,
            },
        },
    )
    crit = float(jax.jit(critical_tension)(arm, theta, 1.0))
    f0 = exact[0, 0]
    rows = []
    for i, t in enumerate(first):
        f_e, f_t, f_f = (
            exact[i + 1, 0],
            res[(EXACT, True)][i + 1, 0],
            res[(FLIPPED, False)][i + 1, 0],
        )
        n_b = int(np.sum(exact[i + 1] < 0))
        rows.append(
            _row(
                f"1st-order frequency at {t:.0f} N [Hz], {EXACT}, no tool",
                f"{first[t]:g}",
                _g(f_e, 3) + (f" ({n_b} buckled modes)" if n_b else ""),
                f"x{f_e / first[t]:.3g}" if f_e > 0 else "buckled",
                f"exact H_y < 0: f1 falls from {f0:.3g} Hz at 0 N as tension grows (the paper's "
                "rises ~sqrt(F)); the model's passive stiffness alone is far above the paper's"
                if f_e > 0
                else f"K_theta not positive definite above {crit:.0f} N: {n_b} buckled modes",
                key=paper.KEY_FIG9_FIRST_FREQUENCY.format(tension=float(t)),
            )
        )
        rows.append(
            _row(
                f"1st-order frequency at {t:.0f} N [Hz], {EXACT}, with 700 g tool",
                f"{first[t]:g}",
                _g(f_t, 3),
                f"x{f_t / first[t]:.3g}" if f_t > 0 else "buckled",
                "the tool lowers f1 but does not close the gap"
                if f_t > 0
                else f"buckled (K_theta not positive definite above {crit:.0f} N)",
                key=paper.KEY_FIG9_FIRST_FREQUENCY.format(tension=float(t)),
            )
        )
        rows.append(
            _row(
                f"1st-order frequency at {t:.0f} N [Hz], sign-flipped active term, no tool",
                f"{first[t]:g}",
                _g(f_f, 3),
                f"x{f_f / first[t]:.3g}",
                "rises with tension as the paper's, but far less: |sum F H| is small against the "
                "passive G^T k G + K_c",
                key=paper.KEY_FIG9_FIRST_FREQUENCY.format(tension=float(t)),
            )
        )
    rows.append(
        _row(
            "paper's f1^2 linear in F: passive share of the 100 N first-mode stiffness",
            f"{100 * passive_share:.0f} % (fit of 0.057/0.124/0.172 Hz)",
            f"{100 * f0**2 / exact[1, 0] ** 2:.0f} % ({EXACT}, f1(0)^2 / f1(100)^2: the tension "
            "term is negative)",
            "",
            "the paper's f1 ~ sqrt(F): its first mode is held by a positive term proportional to "
            "tension; in the exact model the passive cable/linkage stiffness dominates",
        )
    )
    notes = [
        "Fig. 9: eigenproblem K_theta x = lambda M x at Eq. 33, same tension in all 15 driving "
        "cables (assumed), tool off unless stated. Frequencies are signed: a negative value is a "
        "buckled mode (K_theta not positive definite), its magnitude the growth rate / (2 pi).",
    ]
    return {"rows": rows, "figures": figures, "notes": notes}
