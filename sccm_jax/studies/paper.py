"""Numbers the paper reports, kept in one place for the side-by-side comparisons.

Each value cites where it is printed in the paper.
"""

import numpy as np

# Eq. 33: segment angles (alpha_s, beta_s); printed with unit "rad" but they are degrees (spec).
CONFIGURATION_EQ33_DEG = np.array(
    [(-6.5, -7.8), (-13.5, -2.0), (15.0, 9.6), (15.0, 8.0), (-12.2, 0.7)]
)


def configuration_eq33(n_segments: int) -> np.ndarray:
    """(S, 2) segment angles [rad] of Eq. 33 for an arm of `n_segments` segments.

    The paper's 5-segment arm gets Eq. 33 itself; another arm (a reduced test arm, say) gets the
    leading segments of Eq. 33, padded with straight segments.
    """
    seg = np.zeros((n_segments, 2))
    k = min(n_segments, CONFIGURATION_EQ33_DEG.shape[0])
    seg[:k] = np.deg2rad(CONFIGURATION_EQ33_DEG[:k])
    return seg


# Eq. 35: end Cartesian stiffness K_e at the Eq. 33 configuration, printed with the unit "Nm/rad"
# for every entry (the driving tension used is left blank in Sec. 5.1).
END_STIFFNESS_EQ35 = np.array(
    [
        [304.3, 110.5, 0.0, 25.1, 0.0, 39.3],
        [110.5, 257.7, 0.0, 60.3, 0.0, 0.0],
        [0.0, 0.0, 145.7, 0.0, 53.2, 19.7],
        [25.1, 60.3, 0.0, 17.8, 0.0, 0.0],
        [0.0, 0.0, 53.2, 0.0, 44.1, 9.7],
        [39.3, 0.0, 19.7, 0.0, 9.7, 62.2],
    ]
)

# Table 3 / Sec. 5.2: stiffness factor sigma at a driving tension [N] over sigma at 0 N
# ("more than 1.8 / 22 / 100 times").
STIFFNESS_FACTOR_RATIO_TABLE3 = {100.0: 1.8, 500.0: 22.0, 1000.0: 100.0}

# Sec. 5.3 / Fig. 9: first-order (fundamental) natural frequency [Hz] at a driving tension [N].
FIRST_FREQUENCY_FIG9_HZ = {100.0: 0.057, 500.0: 0.124, 1000.0: 0.172}

# Sec. 5.5 / Fig. 22-23, slit crossing: smallest slit height of the sailboard, end-tool height and
# largest link outer diameter [mm]; tolerance across the slit (47 - 35) / 2 [mm]; largest
# oscillation amplitude of the end after entering the slit [mm].
SLIT_GAP_MM = 47.0
SLIT_TOOL_HEIGHT_MM = 35.0
SLIT_LINK_DIAMETER_MM = 35.0
SLIT_TOLERANCE_MM = 6.0
SLIT_AMPLITUDE_MM = 3.8

# Sec. 5.4 / Fig. 12-21, task-trajectory dynamics (20 s, 700 g tool): largest driving-cable length
# change ("less than 100 mm"), driving-tension peak ("about 70 N") and the bound it stays under "in
# most cases" (50 N), the time of the tension jump and joint jitter ("about 10 s"), and the bound
# of the linkage tension ("did not exceed 80 N") [mm, N, s].
TRAJECTORY_CABLE_CHANGE_MAX_MM = 100.0
TRAJECTORY_DRIVING_PEAK_N = 70.0
TRAJECTORY_DRIVING_MOSTLY_BELOW_N = 50.0
TRAJECTORY_JUMP_TIME_S = 10.0
TRAJECTORY_LINKAGE_MAX_N = 80.0

# Keys of the report rows that fill a paper number (`studies.base.PaperRow.key`); the report
# (`app.report.paper_numbers`) finds a row by its key, never by its label.
KEY_EQ35_DIAGONAL = "eq35_end_stiffness_{i}{i}"  # .format(i=1..6)
KEY_TABLE3_RATIO = "table3_stiffness_factor_ratio_{tension:g}n"  # .format(tension=...)
KEY_FIG9_FIRST_FREQUENCY = "fig9_first_frequency_{tension:g}n"  # .format(tension=...)
KEY_FIG12_CABLE_CHANGE = "fig12_cable_length_change_max"
KEY_FIG16_DRIVING_PEAK = "fig16_driving_tension_peak"
KEY_FIG16_DRIVING_MOSTLY_BELOW = "fig16_driving_tension_mostly_below"
KEY_FIG19_LINKAGE_PEAK = "fig19_linkage_tension_peak"
KEY_FIG13_JOINT_JITTER = "fig13_joint_jitter"
KEY_FIG23_TOLERANCE = "fig23_slit_tolerance"
KEY_FIG23_AMPLITUDE = "fig23_oscillation_amplitude"
KEY_SEC41_FRICTION = "sec41_capstan_friction"
