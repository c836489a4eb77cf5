"""Running a Monte-Carlo study: the shared `Setup` (the nominal crossing and its plan: open
loop, a friction-aware plan made once for the nominal arm, or the take-ups of a plan_file), the
per-sample models and the sharded, chunked runs of the samples and of their sensitivities
(`batch.map_samples`).

Sensitivities: ``d min_clearance / d p`` by reverse-mode autodiff through the rollout up to the
smallest clearance (`_sensitivities`; `studies.montecarlo` module docstring).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.batch import chunk_size, map_samples
from sccm_jax.errors import ConfigError
from sccm_jax.model.arm import Arm
from sccm_jax.sim.crossing import clearance_at
from sccm_jax.sim.settings import Settings
from sccm_jax.studies.montecarlo_sampling import distributions, draw, perturbed_arm
from sccm_jax.studies.montecarlo_study import MonteCarloStudy
from sccm_jax.studies.slit import (
    Crossing,
    crossing_sample,
    load_scenario,
    prepare_crossing,
)


@dataclasses.dataclass(frozen=True)
class Setup:
    """What every sample shares: the nominal arm, the planned crossing and the settings;
    plans: the take-ups (K, W) of the plan and of its simpler stages (`refinement.plan_motors`);
    plan_method: the compensation's own record (None for the open loop)."""

    arm: Arm
    crossing: Crossing
    settings: Settings
    plans: dict | None = None
    plan_method: dict | None = None


def _sample(settings: Settings, data, index):
    """Per-sample model for `batch.map_samples`: (Draw.values, CrossingMetrics) of sample i."""
    dist, arm, crossing = data
    d = draw(dist, arm, index)
    return d.values, crossing_sample(perturbed_arm(arm, d.values, d), crossing, settings)


def _sensitivities(settings: Settings, data, indices):
    """(Draw.values, CrossingMetrics, ``d min_clearance / d p`` (B, 8)) of a group of samples
    (B,) (`batch.map_samples` with batched=True).

    The group's rollouts give the metrics (as `_sample`), hence where each sample's smallest
    clearance lies: sample k_i, body b_i. The derivative is then that of the clearance at
    (k_i, b_i) (`crossing.clearance_at`, the derivative of the minimum), by reverse mode through
    the rollouts simulated only up to the group's latest k_i: nothing after it can change a
    clearance before it, so the rollout's rest and its (costlier) reverse pass are skipped. The
    stop is one number for the group, outside the vmap, so it stays a real `lax.cond`.
    """
    dist, arm, crossing = data
    values, metrics = jax.vmap(lambda i: _sample(settings, data, i))(indices)
    k = jnp.argmax(crossing.time[None, :] == metrics.min_clearance_time[:, None], axis=1)
    active = jnp.max(k)

    def gradient(index, k, body):
        d = draw(dist, arm, index)

        def clearance(values):
            a = perturbed_arm(arm, values, d)
            return clearance_at(a, crossing, settings, k, body, active)

        return jax.grad(clearance)(d.values)

    grads = jax.vmap(gradient)(indices, k, metrics.min_clearance_body)
    return values, metrics, grads


def prepare(study: MonteCarloStudy, arm: Arm, scenario=None) -> Setup:
    """Load the study's scenario (or take `scenario`) and plan the crossing on the nominal arm.

    A friction-aware ``study.plan`` (`refinement.plan_motors`, the scenario's ``[compensation]``
    options) is made once for the nominal arm; every sample replays it.
    """
    sc = load_scenario(study.scenario, quick=study.quick) if scenario is None else scenario
    crossing = prepare_crossing(arm, sc)
    plans, method = {"open_loop": np.asarray(crossing.motor)}, None
    if study.plan_file:
        plans, method = _read_plans(study, crossing), {"plan_file": study.plan_file}
        crossing = crossing._replace(motor=jnp.asarray(plans[study.plan]))
    elif study.plan != "open_loop":
        from sccm_jax.studies.refinement import plan_motors

        plans, method = plan_motors(arm, crossing, sc, study.plan)
        crossing = crossing._replace(motor=jnp.asarray(plans[study.plan]))
    return Setup(arm, crossing, sc.settings, plans, method)


def _read_plans(study: MonteCarloStudy, crossing: Crossing) -> dict:
    """The take-ups of ``study.plan_file`` (a plans.npz: time (K,) [s], motor_<plan> (K, W) [m]),
    checked against the crossing's grid."""
    try:
        with np.load(study.plan_file) as f:
            data = {k: np.asarray(f[k]) for k in f.files}
    except (OSError, ValueError) as e:
        raise ConfigError(study.source, "plan_file", f"cannot be read: {e}") from None
    plans = {k.removeprefix("motor_"): v for k, v in data.items() if k.startswith("motor_")}
    time = np.asarray(crossing.time)
    if (
        "time" not in data
        or data["time"].shape != time.shape
        or not np.allclose(data["time"], time, rtol=0, atol=1e-9)
    ):
        raise ConfigError(study.source, "plan_file", "was made on another crossing time grid")
    if study.plan not in plans or plans[study.plan].shape != tuple(crossing.motor.shape):
        raise ConfigError(
            study.source,
            "plan_file",
            f"has no motor_{study.plan} of shape {tuple(crossing.motor.shape)} (has "
            f"{sorted(plans)})",
        )
    return plans


def run_samples(
    study: MonteCarloStudy, setup: Setup, n: int, chunk: int, mesh=None, progress=None
) -> dict:
    """Values (n, 8) and metrics (dict of (n,) arrays) of samples 0 .. n - 1 (sharded, chunked)."""
    data = (distributions(study), setup.arm, setup.crossing)
    values, metrics = map_samples(
        _sample, n, chunk, data, setup.settings, mesh, progress, study.batch
    )
    return {"values": values, **metrics._asdict()}


def sample_rollout(study: MonteCarloStudy, setup: Setup, index: int) -> dict:
    """The rollout of sample `index` (the same draw as in `run_samples`): time (K,) [s], theta
    (K, 2N) [rad], the slit and the sample's arm; for its animation."""
    from sccm_jax.studies.slit import _rollout_jit

    d = draw(distributions(study), setup.arm, jnp.asarray(index, dtype=jnp.int32))
    arm = perturbed_arm(setup.arm, d.values, d)
    theta, _, _ = _rollout_jit(arm, setup.crossing, setup.settings)
    return {
        "time": np.asarray(setup.crossing.time),
        "theta": np.asarray(theta),
        "slit": setup.crossing.slit,
        "arm": arm,
    }


def run_sensitivities(
    study: MonteCarloStudy,
    setup: Setup,
    n: int,
    chunk: int,
    mesh=None,
    progress=None,
) -> tuple[dict, np.ndarray]:
    """Samples 0 .. n - 1 as `run_samples` gives them (values and metrics, from the same
    rollouts) and their (n, 8) gradients of the smallest clearance; progress(done, n) after
    each chunk. The gradient is the exact derivative of the computed rollout (through the
    implicit step's force Jacobians too: holding them constant was measured to move it by up
    to 100 % under stiff friction, docs/performance.md).
    """
    data = (distributions(study), setup.arm, setup.crossing)
    values, metrics, grads = map_samples(
        _sensitivities, n, chunk, data, setup.settings, mesh, progress, study.batch, batched=True
    )
    return {"values": values, **metrics._asdict()}, grads


def sample_sizes(samples: int, chunk: int, batch: int, devices: int) -> dict:
    """What `run_study` computes for `samples`: N samples cost N, so a batch wider than one
    device's share of the samples is narrowed to that share (results agree with the wider batch
    to round-off, sharding.py); the last chunk's padding (``samples_computed - samples``) is
    computed and dropped."""
    used = min(batch, -(-samples // devices))
    size = chunk_size(min(chunk, samples), used, devices)
    return {
        "samples": samples,
        "samples_computed": -(-samples // size) * size,
        "batch_requested": batch,
        "batch_used": used,
    }
