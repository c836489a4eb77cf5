"""Fig. 7 / Eq. 35 (Sec. 5.1): the end stiffness K_e at the Eq. 33 configuration."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.app import io, plots
from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.stiffness import (
    PLANES,
    critical_tension,
    end_stiffness,
    plane_ellipses,
    principal_stiffness,
)
from sccm_jax.studies import paper
from sccm_jax.studies.base import paper_row as _row
from sccm_jax.studies.stiffness_paper.common import (
    SLACK_NOTE,
    WRENCH,
    WRENCH_TWIST,
    _g,
    entry_units,
    eq33_theta,
)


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
