"""Fig. 8 / Table 3 (Sec. 5.2): the stiffness factor sigma = det K_e against the driving tension."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.app import io, plots
from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import end_jacobian
from sccm_jax.model.stiffness import (
    critical_tension,
    end_stiffness_matrix,
    joint_stiffness_parts,
    slack_limit,
)
from sccm_jax.studies import paper
from sccm_jax.studies.base import paper_row as _row
from sccm_jax.studies.stiffness_paper.common import EXACT, FLIPPED, SLACK_NOTE, _g, eq33_theta


def _log_sigma_curves(arm: Arm, theta, tensions, active_scale):
    """log sigma (T,) for K_passive + active_scale * K_active(F) over uniform tensions F."""
    jac = end_jacobian(arm, theta)

    def one(f):
        parts = joint_stiffness_parts(arm, theta, f)
        return end_stiffness_matrix(jac, parts.passive + active_scale * parts.active)[1]

    return np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(tensions)))


def _bisect_scale(arm, theta, target_log_ratio, tension, hi=1e4, steps=60) -> float:
    """Factor c >= 0 on the sign-flipped active term (K_passive - c K_active) with
    log(sigma(F) / sigma(0)) = target; inf if even c = hi falls short. The ratio grows
    monotonically with c because K_active(F) is negative definite."""
    base = float(_log_sigma_scaled(arm, theta, 0.0, 0.0))
    f = jax.jit(lambda c: _log_sigma_scaled(arm, theta, tension, -c) - base)
    if float(f(hi)) < target_log_ratio:
        return np.inf
    lo = 0.0
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if float(f(mid)) < target_log_ratio else (lo, mid)
    return 0.5 * (lo + hi)


def _log_sigma_scaled(arm, theta, tension, active_scale):
    parts = joint_stiffness_parts(arm, theta, tension)
    k = parts.passive + active_scale * parts.active
    return end_stiffness_matrix(end_jacobian(arm, theta), k)[1]


def _slack_curve(arm: Arm, theta, tensions):
    """`SlackLimit` (exact model) at uniform tensions (T,); NaN where buckled."""
    fn = jax.jit(jax.vmap(lambda f: slack_limit(arm, theta, f)))
    return jax.tree.map(np.asarray, fn(jnp.asarray(tensions)))


def fig8_table3(arm: Arm, out_dir, quick: bool = False) -> dict:
    """sigma(F) / sigma(0) over 0-1000 N at Eq. 33 (Fig. 8) and the Table 3 ratios."""
    out_dir = Path(out_dir)
    theta = eq33_theta(arm)
    tensions = np.linspace(0.0, 1000.0, 21 if quick else 201)
    table = paper.STIFFNESS_FACTOR_RATIO_TABLE3
    points = np.asarray(list(table))
    grid = np.unique(np.concatenate([tensions, points]))
    exact = _log_sigma_curves(arm, theta, grid, 1.0)
    flipped = _log_sigma_curves(arm, theta, grid, -1.0)
    crit = float(jax.jit(critical_tension)(arm, theta, 1.0))
    slack = _slack_curve(arm, theta, grid)
    at = {float(t): i for i, t in enumerate(grid)}
    ratio = {lab: np.exp(c - c[at[0.0]]) for lab, c in ((EXACT, exact), (FLIPPED, flipped))}
    # diagnostic: how large a (sign-flipped) active term reproduces the paper's 1000 N ratio
    scale = _bisect_scale(arm, theta, np.log(table[1000.0]), 1000.0)
    scaled = (
        {
            t: float(
                np.exp(
                    _log_sigma_scaled(arm, theta, t, -scale)
                    - _log_sigma_scaled(arm, theta, 0.0, -scale)
                )
            )
            for t in points
        }
        if np.isfinite(scale)
        else {}
    )
    curves = dict(ratio)
    if np.isfinite(scale):
        scaled_curve = _log_sigma_curves(arm, theta, grid, -scale)
        curves[f"diagnostic: sign-flipped active term x {scale:.2g}"] = np.exp(
            scaled_curve - scaled_curve[at[0.0]]
        )
    figures = [
        plots.lines(
            grid,
            curves,
            out_dir / "stiffness_factor_ratio.png",
            "Fig. 8: sigma(F) / sigma(0 N) at Eq. 33, same tension F in all 15 driving cables\n"
            "(exact model ends where K_theta stops being positive definite)",
            "driving tension per cable [N]",
            "sigma / sigma(0)",
            logy=True,
            markers={"paper Table 3": (points, np.asarray(list(table.values())))},
            vlines={f"critical tension {crit:.0f} N": crit},
        )
    ]
    io.write_json(
        out_dir / "fig8_table3.json",
        {
            "tension_n": grid,
            "tension_pattern": "same tension in all driving cables (assumed)",
            "log_sigma_exact": exact,
            "log_sigma_sign_flipped": flipped,
            "ratio_exact": ratio[EXACT],
            "ratio_sign_flipped": ratio[FLIPPED],
            "critical_uniform_tension_n": crit,
            "slack_force_n": slack.force,
            "slack_moment_nm": slack.moment,
            "slack_force_direction": slack.force_direction,
            "slack_cable": slack.force_cable,
            "slack_note": SLACK_NOTE,
            "paper_table3": table,
            "diagnostic_flipped_active_scale_for_paper_1000n": scale,
            "diagnostic_scaled_ratios": scaled,
        },
    )
    rows = []
    for t in points:
        r_exact, r_flip = ratio[EXACT][at[float(t)]], ratio[FLIPPED][at[float(t)]]
        exact_txt = _g(r_exact, 3) if np.isfinite(r_exact) else f"buckled (F > {crit:.0f} N)"
        rows.append(
            _row(
                f"sigma({t:.0f} N) / sigma(0 N), {EXACT}",
                f"{table[t]:g}",
                exact_txt,
                f"x{r_exact / table[t]:.3g}" if np.isfinite(r_exact) else "",
                "exact H_y < 0: tension softens, sigma falls; the paper reports a rise",
                key=paper.KEY_TABLE3_RATIO.format(tension=float(t)),
            )
        )
        rows.append(
            _row(
                f"sigma({t:.0f} N) / sigma(0 N), sign-flipped active term",
                f"{table[t]:g}",
                _g(r_flip, 3),
                f"x{r_flip / table[t]:.3g}",
                "right direction, but |sum F H| (~F d/2 per cable and joint) is small against "
                "the passive G^T k G + K_c",
                key=paper.KEY_TABLE3_RATIO.format(tension=float(t)),
            )
        )
    for t in (0.0, *points):
        f_s = float(slack.force[at[float(t)]])
        rows.append(
            _row(
                f"validity: smallest end force that slackens a driving cable at {t:.0f} N [N]",
                "not discussed",
                _g(f_s, 3) if np.isfinite(f_s) else f"buckled (F > {crit:.0f} N)",
                ""
                if not np.isfinite(f_s) or t == 0
                else f"moment {_g(float(slack.moment[at[float(t)]]), 3)} N m, "
                f"cable {int(slack.force_cable[at[float(t)]])}",
                SLACK_NOTE if t == 0 else "as above",
            )
        )
    rows.append(
        _row(
            "critical uniform tension at Eq. 33 [N]",
            "none up to 1000 N (implied)",
            _g(crit),
            "",
            "exact cable-length Hessian is negative definite on every crossing",
        )
    )
    if np.isfinite(scale):
        rows.append(
            _row(
                "diagnostic: factor on the sign-flipped active term matching 100x at 1000 N",
                "-",
                f"{scale:.3g}",
                "ratios at 100 / 500 N then " + " / ".join(_g(scaled[t], 3) for t in points[:2]),
                "paper 1.8 / 22: one positive linear active term cannot give all three ratios"
                if abs(np.log(scaled[500.0] / table[500.0])) > np.log(1.5)
                else f"paper 1.8 / 22: its three ratios fit K_passive + {scale:.2g} |sum F H|, a "
                f"positive active term {scale:.2g}x the exact one's magnitude (hypothesis, e.g. "
                "a sign error plus a larger lever than d)",
            )
        )
    notes = [
        "Table 3 / Fig. 8: sigma = det K_e at Eq. 33, the same tension in all 15 driving cables "
        f"(assumed). {EXACT}: tension lowers sigma and buckles the arm at {crit:.0f} N; "
        f"{FLIPPED}: what the paper's stiffening trend would require, still far below its "
        "ratios. The diagnostic row scales the sign-flipped term until the 1000 N ratio matches, "
        "to test whether the three printed ratios are mutually consistent; it is not a model.",
    ]
    return {"rows": rows, "figures": figures, "notes": notes}
