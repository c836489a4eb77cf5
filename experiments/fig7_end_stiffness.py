"""Fig. 7 / Eq. 35: end Cartesian stiffness at the Eq. 33 configuration (paper Sec. 5).

    python experiments/fig7_end_stiffness.py [--quick] [--out out/fig7]
                                             [--config configs/paper.toml]

Writes figures and fig7.json to the output folder and prints the paper-vs-model table;
the same study runs in `sccm reproduce --only fig7`
(sccm_jax.studies.stiffness_paper.fig7).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sccm_jax.studies.stiffness_paper import fig7, run_experiment  # noqa: E402

if __name__ == "__main__":
    run_experiment(fig7, "fig7")
