"""Sampling of a Monte-Carlo study: the distributions as traced arrays (`distributions`), the
parameters of sample i (`draw`, a function of (seed, i) only) and the arm they make
(`perturbed_arm`).

Sample i draws from ``fold_in(fold_in(PRNGKey(seed), i), parameter index)``: its parameters
depend on (seed, i) only, not on the chunk size, the device count or the number of samples.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from sccm_jax.model.arm import Arm
from sccm_jax.studies.montecarlo_study import (
    FIELDS,
    PARAMETERS,
    SCALARS,
    Distribution,
    MonteCarloStudy,
    nominal_values,
)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Distributions:
    """The study's distributions as arrays (traced: another seed or spread reuses the compiled
    program). kind (6,): 0 nominal, 1 truncated normal, 2 uniform, per scalar parameter;
    mean, std, low, high (6,) factors; field_std (2,): hole_position [m], joint_offset [rad]."""

    seed: jax.Array
    kind: jax.Array
    mean: jax.Array
    std: jax.Array
    low: jax.Array
    high: jax.Array
    field_std: jax.Array


_KINDS = {"normal": 1, "uniform": 2}


def distributions(study: MonteCarloStudy) -> Distributions:
    """`Distributions` of a study (arrays in `SCALARS` and `FIELDS` order)."""
    ds = [study.distribution(p) or Distribution("nominal") for p in SCALARS]
    fields = [study.distribution(p) for p in FIELDS]
    f = lambda xs: jnp.asarray(xs, dtype=jnp.float64)  # noqa: E731
    return Distributions(
        seed=jnp.asarray(study.seed, dtype=jnp.uint32),
        kind=jnp.asarray([_KINDS.get(d.kind, 0) for d in ds], dtype=jnp.int32),
        mean=f([d.mean for d in ds]),
        std=f([d.std for d in ds]),
        low=f([d.low for d in ds]),
        high=f([d.high for d in ds]),
        field_std=f([0.0 if d is None else d.std for d in fields]),
    )


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Draw:
    """One sample's parameters: the scalar vector p (8,) and the error fields."""

    values: jax.Array  # (8,) in PARAMETERS order (units in UNITS)
    hole_radial: jax.Array  # (W, N) [m]
    hole_tangential: jax.Array  # (W, N) [m]
    joint_offset: jax.Array  # (N,) [rad]


def draw(dist: Distributions, arm: Arm, index: jax.Array) -> Draw:
    """Parameters of sample `index` (pure: a function of the seed and the index only)."""
    key = jax.random.fold_in(jax.random.PRNGKey(dist.seed), index)
    factors = []
    for q in range(len(SCALARS)):
        k = jax.random.fold_in(key, q)
        z = jax.random.truncated_normal(k, -4.0, 4.0, (), jnp.float64)
        u = jax.random.uniform(k, (), jnp.float64)
        normal = dist.mean[q] + dist.std[q] * z
        uniform = dist.low[q] + (dist.high[q] - dist.low[q]) * u
        factors.append(
            jnp.where(dist.kind[q] == 1, normal, jnp.where(dist.kind[q] == 2, uniform, 1.0))
        )
    values = jnp.concatenate([jnp.stack(factors) * nominal_values(arm), jnp.ones(2)])
    shape = (arm.n_cables, arm.n_joints)
    k_hole = jax.random.fold_in(key, PARAMETERS.index("hole_position"))
    k_joint = jax.random.fold_in(key, PARAMETERS.index("joint_offset"))
    hole = jax.random.normal(k_hole, (2, *shape), jnp.float64) * dist.field_std[0]
    joint = jax.random.normal(k_joint, (arm.n_joints,), jnp.float64) * dist.field_std[1]
    return Draw(values, hole[0], hole[1], joint)


def perturbed_arm(arm: Arm, values: jax.Array, d: Draw) -> Arm:
    """The arm of one sample: scalar parameters `values` (8,) and the error fields of `d`."""
    f = values[:6] / nominal_values(arm)
    mu, modulus, area, link_mass, tool_mass, pretension = (f[i] for i in range(6))
    radius = arm.hole_radius + values[6] * d.hole_radial
    angle = (
        arm.hole_angle
        + values[6] * d.hole_tangential / arm.hole_radius
        + values[7] * d.joint_offset[None, :]
    )
    return arm.replace(
        hole_mu=arm.hole_mu * mu,
        cable_modulus=arm.cable_modulus * modulus,
        cable_area=arm.cable_area * area,
        link_mass=arm.link_mass * link_mass,
        link_inertia=arm.link_inertia * link_mass,
        tool_mass=arm.tool_mass * tool_mass,
        tool_inertia=arm.tool_inertia * tool_mass,
        cable_pretension=arm.cable_pretension * pretension,
        hole_radius=radius,
        hole_angle=angle,
    )
