"""The model of the identification targets (`sccm identify`; the problem statement and the
objective J are in `studies/identify.py`): an arm with the fitted parameters set
(`with_parameters`), the end stiffness K_e (Eq. 26), the stiffness factor sigma = det K_e
(Sec. 5.2) and the natural frequencies (Eq. 36) at each target, and the residuals r_ti.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import mass_matrix
from sccm_jax.model.kinematics import end_jacobian, joint_angles
from sccm_jax.model.modal import generalized_eigh
from sccm_jax.model.stiffness import end_stiffness_matrix, joint_stiffness_parts
from sccm_jax.studies.identify_problem import Problem, Target


def with_parameters(arm: Arm, problem: Problem, values: jax.Array) -> Arm:
    """The arm with each identified leaf set (every entry) to its value in `values` (K,) [SI]."""
    changes = {
        p.name: jnp.broadcast_to(values[k], jnp.shape(getattr(arm, p.name))).astype(jnp.float64)
        for k, p in enumerate(problem.parameters)
    }
    return arm.replace(**changes)


class Pose(NamedTuple):
    """What the targets at one configuration share: theta (2N,), the end Jacobian (6, 2N), the
    passive joint stiffness and the active one per newton of uniform tension [N m/rad (/N)]."""

    theta: jax.Array
    jacobian: jax.Array
    passive: jax.Array
    active_per_newton: jax.Array


def pose(arm: Arm, configuration_deg: np.ndarray) -> Pose:
    """`Pose` at segment angles (S, 2) [deg] (the active part is linear in the tensions)."""
    theta = joint_angles(arm, jnp.deg2rad(configuration_deg))
    parts = joint_stiffness_parts(arm, theta, 1.0)
    return Pose(theta, end_jacobian(arm, theta), parts.passive, parts.active)


def target_model(arm: Arm, target: Target, at: Pose | None = None) -> tuple[jax.Array, jax.Array]:
    """(model quantity, admissible) of one target: K_e (6, 6) [N/m | N/rad | N m/rad], the
    ratios sigma(F) / sigma(F_ref) (T,) or the frequencies f_n (T,) [Hz]; admissible is False
    where K_theta is not positive definite at one of the target's tensions (buckled arm).
    `at`: the target's `pose`, when already computed.
    """
    at = pose(arm, target.configuration_deg) if at is None else at

    def k_theta(f):
        if f is None:  # the arm's own (possibly per-cable) pretension
            return at.passive + joint_stiffness_parts(arm, at.theta, arm.cable_pretension).active
        return at.passive + f * at.active_per_newton

    if target.kind == "end_stiffness":
        k_e, _, comp = end_stiffness_matrix(at.jacobian, k_theta(target.tensions[0]))
        return k_e, comp.positive_definite
    if target.is_ratio:
        levels = (target.reference_tension, *target.tensions)
        out = [end_stiffness_matrix(at.jacobian, k_theta(f)) for f in levels]
        log_sigma = jnp.stack([o[1] for o in out])
        ok = jnp.all(jnp.stack([o[2].positive_definite for o in out]))
        return jnp.exp(log_sigma[1:] - log_sigma[0]), ok
    m = mass_matrix(arm, at.theta, tool=target.tool)
    lam = jnp.stack([generalized_eigh(k_theta(f), m)[0] for f in target.tensions])
    stable = lam[:, 0] > 0  # per tension; NaN frequencies where buckled
    safe = jnp.where(stable, lam[:, target.order - 1], 1.0)
    return jnp.where(stable, jnp.sqrt(safe) / (2 * jnp.pi), jnp.nan), jnp.all(stable)


def target_residuals(target: Target, model: jax.Array) -> jax.Array:
    """Dimensionless residuals of one target (module docstring)."""
    if target.kind == "end_stiffness":
        t = jnp.asarray(target.values)
        i, j = target.entries[:, 0], target.entries[:, 1]
        return (model[i, j] - t[i, j]) / jnp.sqrt(t[i, i] * t[j, j])
    return jnp.log(model) - jnp.log(jnp.asarray(target.values))


def model_growth(target: Target, model: jax.Array) -> jax.Array:
    """ln q(F_max) - ln q(F_min) of the model quantities of a trend target."""
    f, v = target.trend_levels(model)
    return jnp.log(v[int(np.argmax(f))]) - jnp.log(v[int(np.argmin(f))])


def evaluate(arm: Arm, problem: Problem, x: jax.Array) -> dict:
    """Everything at log-parameters x (K,): models, residuals, growths, admissible, objective."""
    fitted = with_parameters(arm, problem, jnp.exp(x))
    poses: dict[bytes, Pose] = {}
    for t in problem.targets:  # one pose per distinct configuration
        key = t.configuration_deg.tobytes()
        if key not in poses:
            poses[key] = pose(fitted, t.configuration_deg)
    models, oks = zip(
        *(target_model(fitted, t, poses[t.configuration_deg.tobytes()]) for t in problem.targets),
        strict=True,
    )
    res = [target_residuals(t, m) for t, m in zip(problem.targets, models, strict=True)]
    growth = [model_growth(t, m) for t, m in zip(problem.targets, models, strict=True) if t.trend]
    growth = jnp.stack(growth) if growth else jnp.zeros(0)
    inside = jnp.all((x >= problem.lower - 1e-12) & (x <= problem.upper + 1e-12))
    admissible = jnp.all(jnp.stack(oks)) & inside
    weights = jnp.asarray([t.weight for t in problem.targets])
    misfit = 0.5 * jnp.sum(weights * jnp.stack([jnp.mean(r**2) for r in res]))
    return {
        "models": list(models),
        "residuals": list(res),
        "growth": growth,
        "admissible": admissible,
        "misfit": misfit,
    }


def objective_of(evaluated: dict, misfit_weight, growth_weights) -> jax.Array:
    """``misfit_weight * J - growth_weights . g`` of an `evaluate` result; +inf if inadmissible."""
    value = misfit_weight * evaluated["misfit"] - jnp.sum(growth_weights * evaluated["growth"])
    return jnp.where(evaluated["admissible"] & jnp.isfinite(value), value, jnp.inf)
