"""sccm_jax: differentiable JAX simulator of space cable-driven continuous manipulators.

Float64 is the default precision: importing the package enables ``jax_enable_x64``.
"""

import jax

jax.config.update("jax_enable_x64", True)

from sccm_jax.arm import Arm, ConfigError, arm_from_dict, load_arm  # noqa: E402
from sccm_jax.kinematics import (  # noqa: E402
    cable_jacobian,
    cable_lengths,
    crossing_lengths,
    end_jacobian,
    end_pose,
    joint_angles,
    link_frames,
    segment_angles,
)

__version__ = "0.1.0"

__all__ = [
    "Arm",
    "ConfigError",
    "arm_from_dict",
    "cable_jacobian",
    "cable_lengths",
    "crossing_lengths",
    "end_jacobian",
    "end_pose",
    "joint_angles",
    "link_frames",
    "load_arm",
    "segment_angles",
]
