"""Natural frequencies and mode shapes of the arm (paper Eq. 36, Fig. 9).

Small free vibrations about a configuration theta obey ``M(theta) x_dd + K_theta x = 0``, so the
modes solve the generalized symmetric eigenproblem ``K_theta x = lambda M x`` with
``f = sqrt(lambda) / (2 pi)`` [Hz] (Eq. 36 read as an eigenproblem). M comes from the chain model
(`sccm_jax.model.chain.mass_matrix`), K_theta from `sccm_jax.model.stiffness.joint_stiffness`.

Solved in JAX by Cholesky reduction: ``M = L L^T``, ``A = L^-1 K L^-T`` (symmetric),
``A y = lambda y``, ``x = L^-T y`` (M-orthonormal mode shapes).

A negative lambda is a buckled (divergent) mode: the arm is statically unstable under its cable
tension. Such modes are reported, not hidden: `Modes.frequencies_hz` is signed,
``sign(lambda) sqrt(|lambda|) / (2 pi)``, so a buckled mode shows as a negative "frequency" whose
magnitude is its exponential growth rate / (2 pi); `Modes.n_buckled` counts them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from sccm_jax.model import linalg
from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import mass_matrix
from sccm_jax.model.checks import check_theta
from sccm_jax.model.stiffness import joint_stiffness


class Modes(NamedTuple):
    """Modes of ``K x = lambda M x``, ascending in lambda.

    eigenvalues: lambda (2N,) [rad^2/s^2]; frequencies_hz: signed ``sign(l) sqrt(|l|) / (2 pi)``
    (2N,) [Hz], negative = buckled mode; shapes: (2N, 2N), column i is mode i in theta
    coordinates, normalised so that ``shapes^T M shapes = I`` [rad / sqrt(kg m^2)];
    n_buckled: number of negative eigenvalues.
    """

    eigenvalues: jax.Array
    frequencies_hz: jax.Array
    shapes: jax.Array
    n_buckled: jax.Array


def generalized_eigh(stiffness: jax.Array, mass: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Solve ``K x = lambda M x`` for symmetric K and positive definite M (Cholesky reduction).

    Returns ascending eigenvalues (n,) and M-orthonormal eigenvectors (n, n) as columns.
    """
    chol = linalg.cholesky(mass)
    x = linalg.solve_triangular(chol, stiffness, lower=True)  # L^-1 K
    reduced = linalg.solve_triangular(chol, x.T, lower=True)  # L^-1 (L^-1 K)^T = L^-1 K L^-T
    values, vectors = linalg.eigh(0.5 * (reduced + reduced.T))
    return values, linalg.solve_triangular(chol.T, vectors, lower=False)


def signed_frequency(eigenvalues: jax.Array) -> jax.Array:
    """``sign(lambda) sqrt(|lambda|) / (2 pi)`` [Hz]: frequency, or minus a buckled mode's rate."""
    return jnp.sign(eigenvalues) * jnp.sqrt(jnp.abs(eigenvalues)) / (2 * jnp.pi)


def modes(arm: Arm, theta, tension, tool: bool = False, backend: str = "recursive") -> Modes:
    """Natural modes of the arm at theta with driving tensions `tension` (scalar or (W,)) [N].

    tool: include the end tool in M. backend: chain model of M ("recursive" or "mjx").
    """
    theta = check_theta(arm, theta)
    k_theta = joint_stiffness(arm, theta, tension)
    m = mass_matrix(arm, theta, tool=tool, backend=backend)
    values, shapes = generalized_eigh(k_theta, m)
    return Modes(values, signed_frequency(values), shapes, jnp.sum(values < 0))


def natural_frequencies(
    arm: Arm, theta, tension, tool: bool = False, backend: str = "recursive"
) -> jax.Array:
    """(2N,) natural frequencies ascending [Hz] (Eq. 36); buckled modes come first, negative."""
    return modes(arm, theta, tension, tool=tool, backend=backend).frequencies_hz
