"""Numbers the paper reports, kept in one place for the side-by-side comparisons.

Each value cites where it is printed in the paper.
"""

import numpy as np

# Eq. 33: segment angles (alpha_s, beta_s); printed with unit "rad" but they are degrees (spec).
CONFIGURATION_EQ33_DEG = np.array(
    [(-6.5, -7.8), (-13.5, -2.0), (15.0, 9.6), (15.0, 8.0), (-12.2, 0.7)]
)
