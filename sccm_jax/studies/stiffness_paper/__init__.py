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

One module a figure: `end_stiffness` (Fig. 7 / Eq. 35), `stiffness_factor` (Fig. 8 / Table 3),
`frequencies` (Fig. 9); what they share is in `common`, the entry of experiments/fig*.py in
`experiment`.
"""

from sccm_jax.studies.stiffness_paper.common import (
    EXACT,
    FLIPPED,
    SLACK_NOTE,
    WRENCH,
    WRENCH_TWIST,
    entry_units,
    eq33_theta,
)
from sccm_jax.studies.stiffness_paper.end_stiffness import fig7
from sccm_jax.studies.stiffness_paper.experiment import run_experiment
from sccm_jax.studies.stiffness_paper.frequencies import fig9
from sccm_jax.studies.stiffness_paper.stiffness_factor import fig8_table3

__all__ = [
    "EXACT",
    "FLIPPED",
    "SLACK_NOTE",
    "WRENCH",
    "WRENCH_TWIST",
    "entry_units",
    "eq33_theta",
    "fig7",
    "fig8_table3",
    "fig9",
    "run_experiment",
]
