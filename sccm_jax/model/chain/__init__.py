"""Rigid link chain of the arm (paper Eq. 28, 36): mass matrix, bias forces, energies.

Two backends give the same quantities, in theta ordering ``[t1_0, t2_0, t1_1, ...]``:

* ``"recursive"`` (default): pure JAX (`sccm_jax.model.chain.recursive`), compile time constant
  in the number of links, differentiable in theta, theta_dot and every arm leaf.
* ``"mjx"``: MuJoCo MJX on the exported MJCF (`sccm_jax.model.chain.mjx`); the arm's numbers are
  read at trace time, so it is not differentiable in arm parameters, and its compile time grows
  steeply with the number of links on CPU (see docs/chain.md).
"""

from __future__ import annotations

import jax

from sccm_jax.errors import InputError
from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import recursive
from sccm_jax.model.checks import check_theta

BACKENDS = ("recursive", "mjx")


def _backend(name: str):
    if name == "recursive":
        return recursive
    if name == "mjx":
        from sccm_jax.model.chain import mjx  # imports mujoco.mjx only when asked for

        return mjx
    raise InputError("backend", f"must be one of {BACKENDS}, got {name!r}")


def _vector(arm: Arm, x, name: str) -> jax.Array:
    return check_theta(arm, x, name)


def mass_matrix(arm: Arm, theta, tool: bool = False, backend: str = "recursive") -> jax.Array:
    """(2N, 2N) symmetric positive definite mass matrix M(theta) of Eq. 28 and 36 [kg m^2, rad].

    tool: include the tool fixed to the last link. backend: "recursive" or "mjx".
    """
    return _backend(backend).mass_matrix(arm, _vector(arm, theta, "theta"), tool)


def bias_forces(
    arm: Arm, theta, theta_dot, tool: bool = False, backend: str = "recursive"
) -> jax.Array:
    """(2N,) Coriolis, centrifugal and gravity forces c + g of Eq. 28 [N m].

    Convention of MuJoCo's ``qfrc_bias``: ``M(theta) theta_dd + bias_forces = tau``; gravity is
    ``arm.gravity`` (zero by default).
    """
    theta, theta_dot = _vector(arm, theta, "theta"), _vector(arm, theta_dot, "theta_dot")
    return _backend(backend).bias_forces(arm, theta, theta_dot, tool)


def inverse_dynamics(
    arm: Arm, theta, theta_dot, theta_dd, tool: bool = False, backend: str = "recursive"
) -> jax.Array:
    """(2N,) joint forces ``M(theta) theta_dd + bias_forces(theta, theta_dot)`` of Eq. 28
    [N m]: the left side of the equation of motion. "recursive": one Newton-Euler pass, M is not
    formed (the implicit integrators' residual); "mjx": ``M theta_dd + bias``."""
    return inverse_dynamics_and_energy(arm, theta, theta_dot, theta_dd, tool, backend)[0]


def inverse_dynamics_and_energy(
    arm: Arm, theta, theta_dot, theta_dd, tool: bool = False, backend: str = "recursive"
) -> tuple[jax.Array, jax.Array]:
    """(`inverse_dynamics`, `kinetic_energy` [J]) at (theta, theta_dot): "recursive" from one
    Newton-Euler pass (the energy from its link velocities and momenta)."""
    theta, theta_dot = _vector(arm, theta, "theta"), _vector(arm, theta_dot, "theta_dot")
    theta_dd = _vector(arm, theta_dd, "theta_dd")
    if backend == "recursive":
        return recursive.inverse_dynamics_and_energy(arm, theta, theta_dot, theta_dd, tool)
    impl = _backend(backend)
    lhs = impl.mass_matrix(arm, theta, tool) @ theta_dd + impl.bias_forces(
        arm, theta, theta_dot, tool
    )
    return lhs, recursive.kinetic_energy(arm, theta, theta_dot, tool)


def kinetic_energy(arm: Arm, theta, theta_dot, tool: bool = False) -> jax.Array:
    """Kinetic energy of the links (and tool) ``0.5 theta_dot^T M theta_dot`` [J]."""
    theta, theta_dot = _vector(arm, theta, "theta"), _vector(arm, theta_dot, "theta_dot")
    return recursive.kinetic_energy(arm, theta, theta_dot, tool)


def gravity_potential(arm: Arm, theta, tool: bool = False) -> jax.Array:
    """Gravitational potential energy ``-sum m g . c`` of the links (and tool) [J]."""
    return recursive.gravity_potential(arm, _vector(arm, theta, "theta"), tool)


__all__ = [
    "BACKENDS",
    "bias_forces",
    "gravity_potential",
    "inverse_dynamics",
    "inverse_dynamics_and_energy",
    "kinetic_energy",
    "mass_matrix",
]
