"""Fig. 8 / Table 3: stiffness factor sigma against the driving tension (paper Sec. 5).

    python experiments/fig8_stiffness_factor.py [--quick] [--out out/fig8_table3]
                                             [--config configs/paper.toml]

Writes figures and fig8_table3.json to the output folder and prints the paper-vs-model table;
the same study runs in `sccm reproduce --only fig8_table3`
(sccm_jax.studies.stiffness_paper.fig8_table3).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sccm_jax.studies.stiffness_paper import fig8_table3, run_experiment  # noqa: E402

if __name__ == "__main__":
    run_experiment(fig8_table3, "fig8_table3")
