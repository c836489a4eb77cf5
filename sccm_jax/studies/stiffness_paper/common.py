"""What the stiffness studies share: the labels of the two readings of K_theta, the names
and units of the K_e entries, the Eq. 33 configuration and the number format."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import joint_angles
from sccm_jax.studies import paper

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
