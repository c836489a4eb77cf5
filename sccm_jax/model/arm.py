"""The arm description: an immutable pytree `Arm` and its derived stiffnesses.

The TOML loader is `sccm_jax.config.arm` (`load_arm`, `arm_from_dict`).

Numeric values are pytree leaves (float64 arrays), so `jax.grad` and `jax.vmap` act on cable
moduli, areas, radii, masses, ...; counts and the cable routing are static metadata, so they
fix array shapes at trace time. Conventions follow `shared/spec/reference-model.md`:

* joint ``j`` (0 at the base) belongs to segment ``s(j)``; theta is ``[t1_0, t2_0, t1_1, ...]``;
* driving cable ``y`` belongs to segment ``cable_segment[y]``, crosses every joint of segments
  ``0 .. cable_segment[y]`` and is anchored at the distal end of that segment.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True)
class Arm:
    """A cable-driven continuous manipulator: S segments of rigid links, 2-DOF cross-axis joints.

    Shapes: N joints, W driving cables. Per-joint arrays are indexed by joint, per-crossing arrays
    by (cable, joint); entries for joints a cable does not cross are present but unused.
    """

    # --- static metadata (hashable; fixes shapes and routing) ---
    name: str
    joints_per_segment: tuple[int, ...]
    cable_segment: tuple[int, ...]  # (W,) segment whose distal end anchors cable y

    # --- links, per joint (N,): link j spans P_j -> P_(j+1) ---
    link_length: jax.Array  # a [m]
    link_mass: jax.Array  # [kg]
    link_com: jax.Array  # centre of mass along local +z from P_j [m]
    link_inertia: jax.Array  # (N, 3) principal inertia about the COM, link axes [kg m^2]
    link_diameter: jax.Array  # outer diameter [m]

    # --- discs and holes, per crossing (W, N) ---
    disc_offset: jax.Array  # (N,) d: disc distance before/after the joint centre [m]
    hole_radius: jax.Array  # (W, N) r [m]
    hole_angle: jax.Array  # (W, N) b, about local z from local x [rad]

    # --- driving cables ---
    cable_modulus: jax.Array  # (W,) E [Pa]
    cable_area: jax.Array  # (W,) A [m^2]
    cable_free_length: jax.Array  # (W,) L_drive, motor to base [m]
    cable_pretension: jax.Array  # (W,) tension at theta = 0 with zero motor take-up [N]
    slack_sharpness: jax.Array  # () width of the smooth zero clamp [N]

    # --- linkage cables (Eq. 11-16, 29), per joint (N, 2): [t1 pair, t2 pair] ---
    linkage_modulus: jax.Array  # () E [Pa]
    linkage_area: jax.Array  # () A [m^2]
    linkage_radius: jax.Array  # (N, 2) r_theta, r_phi [m]
    linkage_length: jax.Array  # (N, 2) l_c1, l_c2 [m]
    linkage_pretension: jax.Array  # () [N]
    linkage_damping: jax.Array  # () C_c per coupled pair [N m s/rad]

    # --- friction (Eq. 30) ---
    hole_mu: jax.Array  # ()
    sliding_velocity_scale: jax.Array  # () v_s of kappa = tanh(v / v_s) [m/s]

    # --- tool at the end (optional in the mass model) ---
    tool_mass: jax.Array  # () [kg]
    tool_com: jax.Array  # () beyond P_N along the last link axis [m]
    tool_inertia: jax.Array  # (3,) [kg m^2]
    tool_height: jax.Array  # () [m]

    gravity: jax.Array  # (3,) world gravity [m/s^2]

    # ---- derived static quantities ----
    @property
    def n_segments(self) -> int:
        return len(self.joints_per_segment)

    @property
    def n_joints(self) -> int:
        return sum(self.joints_per_segment)

    @property
    def n_cables(self) -> int:
        return len(self.cable_segment)

    @property
    def joint_segment(self) -> np.ndarray:
        """(N,) segment index of every joint."""
        return np.repeat(np.arange(self.n_segments), self.joints_per_segment)

    @property
    def segment_start(self) -> np.ndarray:
        """(S + 1,) index of the first joint of each segment, and N."""
        return np.concatenate([[0], np.cumsum(self.joints_per_segment)])

    @property
    def cable_last_joint(self) -> np.ndarray:
        """(W,) index of the last joint crossed by each cable."""
        return self.segment_start[np.asarray(self.cable_segment) + 1] - 1

    @property
    def crossing_mask(self) -> np.ndarray:
        """(W, N) bool: cable y crosses joint j."""
        return np.arange(self.n_joints)[None, :] <= self.cable_last_joint[:, None]

    @property
    def linkage_pairs(self) -> np.ndarray:
        """(P, 2) joint pairs (j, j + 1) of the same segment coupled by linkage cables."""
        j = np.arange(self.n_joints - 1)
        same = self.joint_segment[:-1] == self.joint_segment[1:]
        return np.stack([j[same], j[same] + 1], axis=1)

    def replace(self, **changes: Any) -> Arm:
        return dataclasses.replace(self, **changes)


_META = ("name", "joints_per_segment", "cable_segment")
jax.tree_util.register_dataclass(
    Arm,
    data_fields=[f.name for f in dataclasses.fields(Arm) if f.name not in _META],
    meta_fields=list(_META),
)


def driving_cable_stiffness(arm: Arm) -> jax.Array:
    """(W,) axial stiffness ``k_y = E A / (L_drive + sum of crossed link lengths)`` [N/m] (Eq. 20).

    The elastic length of cable y is its free run from the motor plus the links of segments
    0..s(y) it runs along (spec).
    """
    crossed = jnp.sum(jnp.where(arm.crossing_mask, arm.link_length[None, :], 0.0), axis=1)
    return arm.cable_modulus * arm.cable_area / (arm.cable_free_length + crossed)


def linkage_stiffness(arm: Arm) -> jax.Array:
    """(N, 2) joint-level linkage stiffness ``k_c = 2 E A r^2 / l`` (Eq. 13-14) [N m/rad].

    Column 0 couples t1 (short cables, r_theta, l_c1), column 1 couples t2 (long, r_phi, l_c2).
    """
    return 2 * arm.linkage_modulus * arm.linkage_area * arm.linkage_radius**2 / arm.linkage_length
