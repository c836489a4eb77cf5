"""sccm_jax: differentiable JAX simulator of space cable-driven continuous manipulators.

Float64 is the default precision: importing the package enables ``jax_enable_x64``.
"""

import os
import sys

from sccm_jax.app import interrupt as _interrupt

# The `sccm` command handles Ctrl-C / SIGTERM itself (sccm_jax/app/interrupt.py), from before JAX is
# imported; importing the library anywhere else leaves the signal handlers alone.
if _interrupt.launched_as_cli():
    _interrupt.install()

# jaxlib's CPU LAPACK kernels (Cholesky, trsm, eigh) call OpenBLAS, which loads at the first
# linear-algebra call; its own threads oversubscribe the cores XLA already uses (on the 2-core
# machine a 60 x 60 triangular solve ran ~40x slower under load). Set before that first call.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# MuJoCo picks its OpenGL platform when it is imported: without a display, the offscreen
# renderer (sccm_jax.app.render) needs EGL (an explicit MUJOCO_GL is kept; no GL: a matplotlib
# fallback).
if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) and sys.platform.startswith(
    "linux"
):
    os.environ.setdefault("MUJOCO_GL", "egl")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from sccm_jax.config.arm import arm_from_dict, load_arm  # noqa: E402
from sccm_jax.config.scenario import load_scenario  # noqa: E402
from sccm_jax.errors import ConfigError  # noqa: E402
from sccm_jax.model.arm import Arm  # noqa: E402
from sccm_jax.model.cables import CableState, cable_energy, cable_forces, cable_state  # noqa: E402
from sccm_jax.model.chain import mass_matrix  # noqa: E402
from sccm_jax.model.kinematics import (  # noqa: E402
    cable_jacobian,
    cable_lengths,
    crossing_lengths,
    end_jacobian,
    end_pose,
    joint_angles,
    link_frames,
    segment_angles,
)
from sccm_jax.model.modal import modes, natural_frequencies  # noqa: E402
from sccm_jax.model.statics import equilibrium, holding_tensions, tangent_stiffness  # noqa: E402
from sccm_jax.model.stiffness import (  # noqa: E402
    cartesian_stiffness,
    critical_tension,
    end_stiffness,
    joint_stiffness,
    joint_stiffness_parts,
)
from sccm_jax.sim.planning import Waypoint, plan_trajectory  # noqa: E402
from sccm_jax.sim.rollout import Scenario, Settings, simulate, simulate_plan  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Arm",
    "CableState",
    "Scenario",
    "Settings",
    "Waypoint",
    "ConfigError",
    "arm_from_dict",
    "cable_energy",
    "cable_forces",
    "cable_jacobian",
    "cable_lengths",
    "cable_state",
    "cartesian_stiffness",
    "critical_tension",
    "crossing_lengths",
    "end_jacobian",
    "end_pose",
    "end_stiffness",
    "equilibrium",
    "holding_tensions",
    "joint_angles",
    "joint_stiffness",
    "joint_stiffness_parts",
    "link_frames",
    "load_arm",
    "load_scenario",
    "mass_matrix",
    "modes",
    "natural_frequencies",
    "plan_trajectory",
    "segment_angles",
    "simulate",
    "simulate_plan",
    "tangent_stiffness",
]
