"""Fig. 9: 1st-10th order natural frequencies at 100, 500 and 1000 N (paper Sec. 5).

    python experiments/fig9_frequencies.py [--quick] [--out out/fig9]
                                             [--config configs/paper.toml]

Writes figures and fig9.json to the output folder and prints the paper-vs-model table;
the same study runs in `sccm reproduce --only fig9`
(sccm_jax.studies.stiffness_paper.fig9).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sccm_jax.studies.stiffness_paper import fig9, run_experiment  # noqa: E402

if __name__ == "__main__":
    run_experiment(fig9, "fig9")
