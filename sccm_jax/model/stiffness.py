"""Stiffness model (paper Sec. 3, Eq. 11-27): joint stiffness, end stiffness, buckling.

Joint space (Eq. 21-22): K_theta = sum_y F_y H_y + (G^T diag(k) G + K_c) [N m/rad], active
plus passive part (`sccm_jax.model.joint_stiffness`).

End (task) space (Eq. 26, compliance form of the spec; J is 6 x 2N, not square):

    K_e = (J K_theta^-1 J^T)^-1,   wrench [f; m] against twist [v; omega] at P_N, world axes.

K_e mixes units: the force-translation block is in N/m, the moment-rotation block in N m/rad and
the coupling blocks in N/rad (the paper prints all of Eq. 35 as "Nm/rad").

Where K_theta is not positive definite the arm has buckled under its cable tension: the compliance
form has no physical meaning there. The batched functions then return NaN entries *and* a
``positive_definite`` flag (`EndStiffness`); eager calls of `cartesian_stiffness` raise
`PhysicalFailure`. `critical_tension` gives the tension scale at which this happens.

Modules: K_theta, its parts and `critical_tension` are `sccm_jax.model.joint_stiffness`
(re-exported here); this one holds the end compliance and stiffness, the slack limit, the eager
failure checks and the principal / directional / plane stiffnesses of K_e.

Everything is pure, jit/vmap/grad compatible, float64, SI units.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError, PhysicalFailure
from sccm_jax.model import linalg, structured
from sccm_jax.model.arm import Arm, driving_cable_stiffness
from sccm_jax.model.checks import check_theta
from sccm_jax.model.joint_stiffness import (  # noqa: F401 (re-exported: K_theta, Eq. 13-22)
    JointStiffness,
    _block_diagonal,
    _is_traced,
    active_stiffness,
    critical_tension,
    driving_tension,
    joint_stiffness,
    joint_stiffness_parts,
    linkage_stiffness_matrix,
    passive_stiffness,
    segment_blocks,
)
from sccm_jax.model.kinematics import cable_jacobian, end_jacobian

PLANES = {"XY": (0, 1), "XZ": (0, 2), "YZ": (1, 2)}


# ------------------------------------------------------------------------------------------
# End (Cartesian) stiffness (Eq. 23-27)
# ------------------------------------------------------------------------------------------

METHODS = ("structured", "dense")


class Compliance(NamedTuple):
    """End compliance ``C = J K_theta^-1 J^T`` (6, 6) and whether K_theta was positive definite."""

    compliance: jax.Array
    positive_definite: jax.Array


def end_compliance(jacobian: jax.Array, k_theta: jax.Array) -> Compliance:
    """C = J K^-1 J^T via the Cholesky factor K = L L^T: ``C = X^T X`` with ``X = L^-1 J^T``.

    The dense reference (any K_theta; `structured_compliance` exploits the arm's structure).
    Units: [m/N] (translation per force), [rad/(N m)] (rotation per moment), [1/N] coupling.
    NaN entries where K is not positive definite (the Cholesky factor fails), with the flag.
    """
    chol = linalg.cholesky(k_theta)
    diag = jnp.diagonal(chol)
    pd = jnp.all(jnp.isfinite(chol)) & jnp.all(diag > 0)
    x = linalg.solve_triangular(chol, jacobian.T, lower=True)
    c = x.T @ x
    return Compliance(jnp.where(pd, c, jnp.nan), pd)


def structured_compliance(
    arm: Arm, geometry, rows: jax.Array, tension_scale=1.0, factor: str = "lapack"
) -> Compliance:
    """``R K_theta^-1 R^T`` by block elimination over the segments (`sccm_jax.model.structured`).

    geometry: `structured.cable_geometry` at the pose; K_theta uses ``tension_scale`` times its
    weighted Hessian (0: the passive joint stiffness). rows: R (m, 2N), e.g. the end Jacobian.
    Same result and flag as `end_compliance(R, joint_stiffness(...))` without any 2N x 2N matrix.
    """
    blocks = segment_blocks(arm, tension_scale * geometry.weighted_hessian)
    k = driving_cable_stiffness(arm).astype(rows.dtype)
    c, pd = structured.block_compliance(arm, blocks, geometry.gradient, k, rows, factor)
    return Compliance(jnp.where(pd, c, jnp.nan), pd)


def _check_method(method: str) -> None:
    if method not in METHODS:
        raise InputError("method", f"must be one of {METHODS}, got {method!r}")


def _compliance(arm: Arm, theta, tension, method: str) -> Compliance:
    """End compliance of the total joint stiffness by `method` ("structured" or "dense")."""
    _check_method(method)
    theta = check_theta(arm, theta)
    jac = end_jacobian(arm, theta)
    if method == "dense":
        return end_compliance(jac, joint_stiffness(arm, theta, tension))
    geometry = structured.cable_geometry(arm, theta, driving_tension(arm, tension))
    return structured_compliance(arm, geometry, jac)


def _stiffness_from_compliance(c: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(K_e = C^-1, log det K_e = -log det C, singular) of a PSD compliance C.

    C is scaled to unit diagonal (``C = S R S``, which makes the test independent of the mixed
    units) and R is factored, ``R = L L^T``, ``X = L^-1``, ``K_e = S^-1 X^T X S^-1``: C is
    *singular* where a pivot ``L_ii^2`` is below ``n^2 eps`` (numerical rank < n: K_e would
    have no correct digit along some twist) or a diagonal entry of C is zero. There K_e is NaN
    and log det K_e = +inf (det C -> 0+).
    """
    n, eps = c.shape[0], jnp.finfo(c.dtype).eps
    eye = jnp.eye(n, dtype=c.dtype)
    diag = jnp.diagonal(c)
    positive = jnp.all(diag > 0)
    scale = jnp.sqrt(jnp.where(diag > 0, diag, 1.0))
    r = jnp.where(positive, c / (scale[:, None] * scale[None, :]), eye)
    x, ok = structured.factor_solve(r, eye)
    pivots = 1.0 / jnp.diagonal(x) ** 2
    singular = ~(positive & ok & jnp.all(jnp.isfinite(x)) & jnp.all(pivots > n * n * eps))
    k_e = (x.T @ x) / (scale[:, None] * scale[None, :])
    log_det = -2.0 * jnp.sum(jnp.log(scale)) - jnp.sum(jnp.log(pivots))
    return (
        jnp.where(singular, jnp.nan, 0.5 * (k_e + k_e.T)),
        jnp.where(singular, jnp.inf, log_det),
        singular,
    )


def end_stiffness_matrix(jacobian: jax.Array, k_theta: jax.Array):
    """``(K_e, log det K_e, Compliance)`` of any joint stiffness: K_e = (J K_theta^-1 J^T)^-1.

    The dense building block of `end_stiffness` / `cartesian_stiffness`, for studies that modify
    K_theta. K_e and log det K_e are NaN where K_theta is not positive definite (see the flag);
    at a singular pose (J of rank < 6) K_e is NaN and log det K_e = +inf.
    """
    comp = end_compliance(jacobian, k_theta)
    return (*_from_compliance(comp)[:2], comp)


def _from_compliance(comp: Compliance):
    """(K_e, log det K_e, singular) of a `Compliance`, NaN where K_theta is not PD."""
    pd = comp.positive_definite
    safe = jnp.where(pd, comp.compliance, jnp.eye(6, dtype=comp.compliance.dtype))
    k_e, log_sigma, singular = _stiffness_from_compliance(safe)
    return jnp.where(pd, k_e, jnp.nan), jnp.where(pd, log_sigma, jnp.nan), singular & pd


class SlackLimit(NamedTuple):
    """Where the linear (bilateral) stiffness model stops holding: a driving cable goes slack.

    `passive_stiffness` counts k_y for every driving cable at any tension, i.e. it lets a cable
    push. Under an end wrench w the tensions change by ``dF = diag(k) G K_theta^-1 J^T w``; cable
    y slackens where ``F_y + dF_y = 0``. force: the smallest pure end force [N] (any direction,
    zero moment) that slackens a cable, ``min_y F_y / |dF_y/df|``; force_direction (3,): its
    unit direction; force_cable: which cable. moment [N m], moment_direction, moment_cable: the
    same for a pure end moment. 0 where a cable has zero tension; inf where no wrench of that
    kind changes any tension; NaN where K_theta is not positive definite.
    sensitivity: dF/dw (W, 6) [N/N | N/(N m)].
    """

    force: jax.Array
    force_direction: jax.Array
    force_cable: jax.Array
    moment: jax.Array
    moment_direction: jax.Array
    moment_cable: jax.Array
    sensitivity: jax.Array


def _slack_limit(force: jax.Array, sensitivity: jax.Array, pd: jax.Array) -> SlackLimit:
    out = []
    for part in (sensitivity[:, :3], sensitivity[:, 3:]):
        norm = jnp.linalg.norm(part, axis=1)
        ratio = jnp.where(norm > 0, force / jnp.where(norm > 0, norm, 1.0), jnp.inf)
        y = jnp.argmin(ratio)
        direction = -part[y] / jnp.where(norm[y] > 0, norm[y], 1.0)
        out += [jnp.where(pd, ratio[y], jnp.nan), direction, y]
    return SlackLimit(*out, sensitivity)


class EndStiffness(NamedTuple):
    """End stiffness at P_N (wrench [f; m] per twist [v; omega], world axes).

    total: K_e (6, 6) with the given tensions; passive: K_e of the passive joint stiffness alone
    (zero tension); ``active = total - passive`` is the change the tensions make. (K_e is not
    linear in K_theta, so this is the split the compliance form allows; the paper's
    ``J^-T H F J^-1`` of Eq. 27 needs a square J.) compliance: ``J K_theta^-1 J^T``.
    log_sigma, passive_log_sigma: log of the stiffness factor sigma = det K_e (Sec. 5.2; units
    mixed as K_e's) of the total and of the passive K_e.
    positive_definite / passive_positive_definite: whether the K_theta used is positive
    definite; where not, the arm has buckled and the matching entries are NaN.
    singular: the pose is a kinematic singularity (J of rank < 6, e.g. the straight arm, which
    cannot stretch along nor twist about its axis to first order): K_e is unbounded there, its
    entries NaN and log sigma +inf; the compliance stays finite and valid.
    slack: `SlackLimit`, the end force / moment at which the first driving cable slackens
    (validity range of this linear model).
    """

    total: jax.Array
    passive: jax.Array
    compliance: jax.Array
    log_sigma: jax.Array
    passive_log_sigma: jax.Array
    positive_definite: jax.Array
    passive_positive_definite: jax.Array
    singular: jax.Array
    slack: SlackLimit

    @property
    def active(self) -> jax.Array:
        return self.total - self.passive

    @property
    def sigma(self) -> jax.Array:
        return jnp.exp(self.log_sigma)


def end_stiffness(arm: Arm, theta, tension, method: str = "structured") -> EndStiffness:
    """K_e = (J K_theta^-1 J^T)^-1 (Eq. 26, compliance form), its passive part, log sigma, flags,
    and the slack limit. method: "structured" (block elimination, default) or "dense" (the
    60 x 60 Cholesky reference); both give the same numbers to rounding.

    Never raises for buckling or a singular pose: check the flags (this is the function to vmap).
    """
    _check_method(method)
    theta = check_theta(arm, theta)
    force = driving_tension(arm, tension)
    jac = end_jacobian(arm, theta)
    if method == "dense":
        parts = joint_stiffness_parts(arm, theta, force)
        g = cable_jacobian(arm, theta)
        wide = end_compliance(jnp.concatenate([jac, g]), parts.total)
        comp = Compliance(wide.compliance[:6, :6], wide.positive_definite)
        comp_p = end_compliance(jac, parts.passive)
    else:
        geometry = structured.cable_geometry(arm, theta, force)
        wide = structured_compliance(arm, geometry, jnp.concatenate([jac, geometry.gradient]))
        comp = Compliance(wide.compliance[:6, :6], wide.positive_definite)
        comp_p = structured_compliance(arm, geometry, jac, 0.0)
    k_e, log_sigma, singular = _from_compliance(comp)
    k_p, log_sigma_p, _ = _from_compliance(Compliance(comp_p.compliance, comp_p[1]))
    sensitivity = driving_cable_stiffness(arm)[:, None] * wide.compliance[6:, :6]
    return EndStiffness(
        k_e,
        k_p,
        comp.compliance,
        log_sigma,
        log_sigma_p,
        comp.positive_definite,
        comp_p.positive_definite,
        singular,
        _slack_limit(force, sensitivity, comp.positive_definite),
    )


def slack_limit(arm: Arm, theta, tension, method: str = "structured") -> SlackLimit:
    """`SlackLimit` at theta with driving tensions `tension` (scalar or (W,)) [N]."""
    return end_stiffness(arm, theta, tension, method).slack


def _any_traced(*trees) -> bool:
    return any(_is_traced(x) for x in jax.tree.leaves(trees))


def _raise_if_failed(arm, theta, tension, pd, singular, what: str) -> None:
    """Eager calls only: PhysicalFailure for a buckled arm or a singular pose."""
    if _any_traced(arm, theta, tension, pd, singular):
        return  # under jit / vmap / grad: NaN entries (use end_stiffness for the flags)
    if not bool(pd):
        raise PhysicalFailure(
            f"{what}: K_theta is not positive definite at driving tensions {np.asarray(tension)} N"
            " - the arm has buckled under its cable tension (see critical_tension)"
        )
    if bool(singular):
        raise PhysicalFailure(
            f"{what}: the end Jacobian has rank < 6 at this pose (kinematic singularity, e.g. the"
            " straight arm cannot stretch along nor twist about its axis to first order): K_e is"
            " unbounded; end_stiffness(...).compliance is finite and flags it (singular=True)"
        )


def cartesian_stiffness(arm: Arm, theta, tension, method: str = "structured") -> jax.Array:
    """(6, 6) end stiffness K_e = (J K_theta^-1 J^T)^-1 (Eq. 26) [N/m | N/rad | N m/rad].

    tension: scalar (every driving cable) or (W,) [N]. method: "structured" (default) or
    "dense" (reference). Eager calls raise `PhysicalFailure` if K_theta is not positive definite
    (buckled arm) or the pose is singular (J of rank < 6); traced calls (jit/vmap/grad) return
    NaN there - use `end_stiffness` for the flags.
    """
    comp = _compliance(arm, theta, tension, method)
    k_e, _, singular = _from_compliance(comp)
    _raise_if_failed(arm, theta, tension, comp.positive_definite, singular, "cartesian_stiffness")
    return k_e


def log_stiffness_factor(arm: Arm, theta, tension, method: str = "structured") -> jax.Array:
    """log sigma, sigma = det K_e = product of the eigenvalues of K_e (Sec. 5.2); NaN if buckled,
    +inf at a singular pose."""
    return _from_compliance(_compliance(arm, theta, tension, method))[1]


class Principal(NamedTuple):
    """Eigen-decomposition of a symmetric stiffness: ascending values, unit directions (columns)."""

    values: jax.Array
    directions: jax.Array


def principal_stiffness(k_e: jax.Array) -> Principal:
    """Principal stiffnesses and directions of K_e (6, 6): ``K_e v = s v``, s ascending.

    The eigenvectors of the full K_e mix translation and rotation, so their values mix units
    (this is the decomposition behind sigma); `plane_ellipses` gives unit-consistent ones.
    """
    values, vectors = linalg.eigh(k_e)
    return Principal(values, vectors)


def directional_stiffness(compliance: jax.Array, direction) -> jax.Array:
    """End stiffness along a unit force direction u (3,) [N/m]: ``1 / (u^T C_tt u)``.

    A force along u with zero moment, the end free to rotate: displacement along u per force.
    """
    u = jnp.asarray(direction, dtype=compliance.dtype)
    u = u / jnp.linalg.norm(u)
    return 1.0 / (u @ compliance[:3, :3] @ u)


def plane_ellipses(compliance: jax.Array) -> Principal:
    """Translational stiffness ellipses of the end projected on the XY, XZ and YZ planes (Fig. 7).

    For plane (i, j): ``K_p = (C[[i, j], [i, j]])^-1`` [N/m], the stiffness felt by a force in
    the plane (no moment, other motions free). Returns values (3, 2) ascending [N/m] and
    directions (3, 2, 2) (columns, in-plane axes), planes in `PLANES` order. The ellipse is the
    image of the unit displacement circle under K_p: semi-axes = values along directions.
    """
    idx = jnp.asarray(list(PLANES.values()))
    blocks = compliance[idx[:, :, None], idx[:, None, :]]  # (3, 2, 2)
    values, vectors = linalg.eigh(linalg.inv(blocks))
    return Principal(values, vectors)
