"""Reproduce studies of the paper's stiffness results (Sec. 5.1-5.3): Fig. 7 / Eq. 35, Fig. 8 /
Table 3, Fig. 9. Each is ``reproduce(arm, out_dir, quick) -> {"rows", "figures", "notes"}`` for
`sccm reproduce` and writes a JSON of its numbers next to its figures.

Two readings of the joint stiffness appear, always labelled:

* "exact model": K_theta = sum_y F_y H_y + G^T diag(k) G + K_c with the exact cable-length
  Hessian H_y (spec, Eq. 22). For a straight cable between holes symmetric about the pin,
  d^2 l / d t^2 < 0 (-d/2 at theta = 0), so tension *softens* the arm and buckles it at the
  critical tension.
* "sign-flipped active term": K_passive - sum_y F_y H_y. Not physical; it shows what the paper's
  reported stiffening with tension would require of the active term.

Assumption (the paper does not say otherwise): "the driving cable tension" is the same tension in
all W driving cables. The tension behind Eq. 35 is left blank in the paper; Fig. 7 uses the
configured driving-cable pretension (assumed value in configs/paper.toml).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.app import io, plots
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import mass_matrix
from sccm_jax.model.kinematics import end_jacobian, joint_angles
from sccm_jax.model.modal import generalized_eigh, signed_frequency
from sccm_jax.model.stiffness import (
    PLANES,
    critical_tension,
    end_stiffness,
    end_stiffness_matrix,
    joint_stiffness_parts,
    plane_ellipses,
    principal_stiffness,
    slack_limit,
)
from sccm_jax.studies import paper
from sccm_jax.studies.base import paper_row as _row

EXACT = "exact model"
FLIPPED = "sign-flipped active term (not physical: what stiffening would require)"
WRENCH_TWIST = ["v_x", "v_y", "v_z", "w_x", "w_y", "w_z"]  # columns of K_e (twist)
WRENCH = ["f_x", "f_y", "f_z", "m_x", "m_y", "m_z"]  # rows of K_e (wrench)
SLACK_NOTE = (
    "the stiffness model is bilateral (k_y counted for every driving cable at any tension); "
    "it holds only while every cable stays taut: K_e at tension F is valid for end forces below "
    "this limit (linear estimate, any direction), and at 0 N for none"
)


def entry_units() -> np.ndarray:
    """(6, 6) unit of every K_e entry (wrench [f; m] per twist [v; omega])."""
    u = np.empty((6, 6), dtype=object)
    u[:3, :3], u[3:, 3:] = "N/m", "N m/rad"
    u[:3, 3:], u[3:, :3] = "N/rad", "N"  # f per omega [N/rad]; m per v [N m/m = N]
    return u


def eq33_theta(arm: Arm) -> jax.Array:
    """theta of the paper configuration (Eq. 33, degrees as the spec reads it).

    A reduced arm gets the leading segments of Eq. 33 (`paper.configuration_eq33`).
    """
    return joint_angles(arm, jnp.asarray(paper.configuration_eq33(arm.n_segments)))


def _g(x: float, digits: int = 4) -> str:
    return "nan" if not np.isfinite(x) else f"{x:.{digits}g}"


# ------------------------------------------------------------------------------------------
# Fig. 7 / Eq. 35: end stiffness at the Eq. 33 configuration
# ------------------------------------------------------------------------------------------


def fig7(arm: Arm, out_dir, quick: bool = False) -> dict:
    """K_e at Eq. 33 against Eq. 35; principal stiffnesses; XY/XZ/YZ ellipses (Fig. 7b-d)."""
    out_dir = Path(out_dir)
    theta = eq33_theta(arm)
    tension = np.asarray(arm.cable_pretension)
    es = jax.jit(end_stiffness)(arm, theta, tension)
    if not bool(es.positive_definite):
        raise RuntimeError(f"K_theta not positive definite at the pretension {tension} N")
    k_model, k_paper = np.asarray(es.total), paper.END_STIFFNESS_EQ35
    crit = float(jax.jit(critical_tension)(arm, theta, 1.0))
    principal = principal_stiffness(es.total)
    ell_model = plane_ellipses(es.compliance)
    ell_passive = plane_ellipses(linalg.inv(es.passive))
    ell_paper = plane_ellipses(linalg.inv(jnp.asarray(k_paper)))
    paper_eigs = np.linalg.eigvalsh(k_paper)
    units = entry_units()

    closeness = float(
        np.max(np.abs(np.asarray(ell_model.values) / np.asarray(ell_passive.values) - 1.0))
    )
    sets = {
        "model, 0 N (passive)": ell_passive,
        f"model, {tension[0]:.0f} N per cable (semi-axes within {closeness:.1%} of 0 N)": ell_model,
        "paper Eq. 35 (same procedure)": ell_paper,
    }
    figures = [
        plots.stiffness_ellipses(
            {k: (np.asarray(v.values), np.asarray(v.directions)) for k, v in sets.items()},
            out_dir / "stiffness_ellipses.png",
            "End translational stiffness ellipses at Eq. 33 (force in the plane, end free to "
            "rotate)",
        ),
        plots.matrix_heatmaps(
            {
                f"model K_e ({tension[0]:.0f} N per cable)": k_model,
                "paper Eq. 35 (printed 'Nm/rad')": k_paper,
            },
            out_dir / "end_stiffness_matrices.png",
            "K_e: rows f_x f_y f_z m_x m_y m_z, columns v_x v_y v_z w_x w_y w_z",
            labels=WRENCH_TWIST,
            row_labels=WRENCH,
        ),
    ]
    rel_fro = float(np.linalg.norm(k_model - k_paper) / np.linalg.norm(k_paper))
    io.write_json(
        out_dir / "fig7.json",
        {
            "configuration_deg": np.rad2deg(paper.configuration_eq33(arm.n_segments)),
            "tension_n": tension,
            "tension_note": "paper leaves the Eq. 35 tension blank; configured pretension used",
            "entry_units": units,
            "model_end_stiffness": k_model,
            "model_passive_end_stiffness": es.passive,
            "model_active_end_stiffness": es.active,
            "paper_eq35": k_paper,
            "model_principal_stiffness": principal.values,
            "model_principal_directions": principal.directions,
            "paper_principal_stiffness": paper_eigs,
            "model_log10_sigma": float(es.log_sigma) / np.log(10),
            "paper_log10_sigma": float(np.linalg.slogdet(k_paper)[1]) / np.log(10),
            "plane_ellipses_n_per_m": {
                label: {
                    name: {"values": v.values[p], "directions": v.directions[p]}
                    for p, name in enumerate(PLANES)
                }
                for label, v in sets.items()
            },
            "critical_uniform_tension_n": crit,
            "slack_force_n": es.slack.force,
            "slack_force_direction": es.slack.force_direction,
            "slack_moment_nm": es.slack.moment,
            "slack_cable": es.slack.force_cable,
            "slack_note": SLACK_NOTE,
            "relative_frobenius_difference": rel_fro,
        },
    )
    cause_diag = (
        "paper's driving tension, disc offset d, hole pattern and free cable length are not "
        "stated (assumed values, configs/paper.toml); Eq. 35's zero pattern (f_z uncoupled from "
        "v_x, v_y) cannot hold for this spatially bent arm, so its frame or model differs"
    )
    rows = []
    for i in range(6):
        rows.append(
            _row(
                f"K_e[{i + 1},{i + 1}] ({WRENCH_TWIST[i]}) [{units[i, i]}]",
                f"{k_paper[i, i]:.1f}",
                f"{k_model[i, i]:.1f}",
                f"x{k_model[i, i] / k_paper[i, i]:.2f}",
                cause_diag if i == 0 else "as above",
                key=paper.KEY_EQ35_DIAGONAL.format(i=i + 1),
            )
        )
    rows += [
        _row(
            "K_e, relative Frobenius difference",
            "Eq. 35",
            f"{rel_fro:.2f}",
            "",
            "entries mix N/m, N/rad, N m/rad; the paper prints one unit for all",
        ),
        _row(
            "log10 sigma = log10 det K_e at Eq. 33 [mixed units]",
            _g(float(np.linalg.slogdet(k_paper)[1]) / np.log(10)),
            _g(float(es.log_sigma) / np.log(10)),
            _g((float(es.log_sigma) - float(np.linalg.slogdet(k_paper)[1])) / np.log(10), 3),
            "as for the entries",
        ),
        _row(
            "principal stiffnesses of K_e [mixed units]",
            " ".join(f"{v:.3g}" for v in paper_eigs),
            " ".join(f"{v:.3g}" for v in np.asarray(principal.values)),
            "",
            "eigenvalues of a mixed-unit matrix (the paper's sigma definition)",
        ),
        _row(
            f"validity: smallest end force that slackens a driving cable at {tension[0]:.0f} N [N]",
            "not discussed",
            _g(float(es.slack.force), 3),
            f"moment {_g(float(es.slack.moment), 3)} N m, cable {int(es.slack.force_cable)}",
            SLACK_NOTE,
        ),
        _row(
            "critical uniform driving tension at Eq. 33 [N] (K_theta loses PD)",
            "not reported",
            _g(crit),
            "",
            "exact cable Hessian: tension softens the joints (d^2 l/dt^2 < 0)",
        ),
    ]
    notes = [
        f"Fig. 7 / Eq. 35 at the Eq. 33 configuration with {tension[0]:.0f} N in every driving "
        "cable (the paper leaves this tension blank; configured pretension, assumed). K_e = "
        "(J K_theta^-1 J^T)^-1 at P_N in world axes; units: N/m (force/translation), N m/rad "
        "(moment/rotation), N/rad and N (coupling). Ellipses: K_p = (C_pp)^-1 for each plane, "
        "C the end compliance; the paper's Eq. 35 is put through the same procedure.",
    ]
    return {"rows": rows, "figures": figures, "notes": notes}


# ------------------------------------------------------------------------------------------
# Fig. 8 / Table 3: stiffness factor against the driving tension
# ------------------------------------------------------------------------------------------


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


# ------------------------------------------------------------------------------------------
# Fig. 9: natural frequencies against the driving tension
# ------------------------------------------------------------------------------------------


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


# ------------------------------------------------------------------------------------------
# Command-line entry of the experiments/ scripts
# ------------------------------------------------------------------------------------------


def run_experiment(study, name: str, argv=None) -> dict:
    """Parse --config/--out/--quick, run one study, print its paper-vs-model table."""
    import argparse

    from sccm_jax.config.arm import DEFAULT_CONFIG, load_arm

    ap = argparse.ArgumentParser(description=(study.__doc__ or name).splitlines()[0])
    ap.add_argument("--config", default=DEFAULT_CONFIG, help="arm config TOML")
    ap.add_argument("--out", default=f"out/{name}", help=f"output folder (default out/{name})")
    ap.add_argument("--quick", action="store_true", help="coarser sweep")
    args = ap.parse_args(argv)
    res = study(load_arm(args.config), Path(args.out), args.quick)
    for row in res["rows"]:
        extra = [row[k] for k in ("difference", "cause") if row[k]]
        print(f"- {row['quantity']}: paper {row['paper']} | model {row['model']}", end="")
        print("".join(f" | {e}" for e in extra))
    for note in res["notes"]:
        print(note)
    print("figures: " + ", ".join(str(f) for f in res["figures"]))
    return res
