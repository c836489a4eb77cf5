"""Monte-Carlo robustness of the slit crossing (`sccm montecarlo --study ...slit_mc.toml`).

Every sample is the whole crossing (`slit.crossing_sample`: static equilibrium, rollout of
Eq. 28 under the nominal plan's motor profile, clearances) on an arm whose parameters are drawn
from the study's distributions with `jax.random`. The motors follow the plan made for the
nominal arm: the controller does not know the sample's errors.

Parameters (each optional; absent = nominal):

* ``hole_mu`` (Eq. 30), ``cable_modulus``, ``cable_area``, ``tool_mass``, ``pretension``:
  drawn in absolute units around the arm's (mean) value and applied as a factor on the arm's
  leaf (per-cable arrays keep their pattern; the tool inertia scales with its mass);
* ``link_mass``: a factor on every link's mass and inertia;
* ``hole_position``: manufacturing error of every hole of every disc, independently per
  crossing (W, N): radial ``dr ~ N(0, std)`` on ``hole_radius`` and tangential
  ``dt ~ N(0, std)`` on the circle (``hole_angle += dt / r``);
* ``joint_offset``: assembly error of every joint, modelled as a clocking error of the joint's
  discs about the link axis: ``hole_angle[:, j] += delta_j``, ``delta_j ~ N(0, std)`` (chosen
  so that every model - stiffness, friction, dynamics - sees it through the Arm's existing
  per-crossing leaves; a zero offset of the cross-axis angles themselves would need a new leaf).

Sample i draws from ``fold_in(fold_in(PRNGKey(seed), i), parameter index)``: its parameters
depend on (seed, i) only, not on the chunk size, the device count or the number of samples (the
first 100 samples of a 1000-sample run are those of the 100-sample run); results agree to
round-off across chunkings, devices and processes (`batch.map_samples`).

Sensitivities: ``d min_clearance / d p`` by reverse-mode autodiff through the whole rollout
for the first `sensitivity_samples` samples (when every sample gets one, the same pass gives
the metrics and the value-only rollouts are skipped), per parameter p of the scalar vector
below (for the two error fields, p scales the sample's error pattern, so the derivative is
the linearized effect of that sample's errors). Reported as the mean gradient and the
"one-sigma effect": mean gradient x standard deviation for scalar parameters, RMS of the
derivative for the fields.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.batch import chunk_size, device_summary, map_samples, sample_mesh
from sccm_jax.config.fields import SAMPLES_MAX, Fields, read_toml
from sccm_jax.config.fields import seed as config_seed
from sccm_jax.errors import ConfigError
from sccm_jax.model.arm import Arm
from sccm_jax.model.clearance import body_names
from sccm_jax.sim.rollout import FAILURES, Settings
from sccm_jax.studies.slit import (
    Crossing,
    crossing_sample,
    load_scenario,
    prepare_crossing,
)

# order of the scalar parameter vector p (units of the sampled value)
PARAMETERS = (
    "hole_mu",  # [-]
    "cable_modulus",  # [Pa]
    "cable_area",  # [m^2]
    "link_mass",  # factor [-]
    "tool_mass",  # [kg]
    "pretension",  # [N]
    "hole_position",  # scale of the hole-error field [-] (1 when sampled)
    "joint_offset",  # scale of the joint-offset field [-] (1 when sampled)
)
SCALARS = PARAMETERS[:6]
FIELDS = PARAMETERS[6:]
UNITS = {
    "hole_mu": "-",
    "cable_modulus": "Pa",
    "cable_area": "m^2",
    "link_mass": "factor",
    "tool_mass": "kg",
    "pretension": "N",
    "hole_position": "unit scale of the sample's hole errors",
    "joint_offset": "unit scale of the sample's joint offsets",
}
Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def nominal_values(arm: Arm) -> jax.Array:
    """(6,) nominal scalar parameters of `arm` (means of its leaves; link_mass factor 1)."""
    return jnp.stack(
        [
            arm.hole_mu,
            jnp.mean(arm.cable_modulus),
            jnp.mean(arm.cable_area),
            jnp.ones_like(arm.hole_mu),
            arm.tool_mass,
            jnp.mean(arm.cable_pretension),
        ]
    )


@dataclasses.dataclass(frozen=True)
class Distribution:
    """Distribution of one parameter, in factors of its nominal value.

    kind "normal": ``factor = mean + std * z``, z standard normal truncated to [-4, 4];
    kind "uniform": ``factor ~ U(low, high)``. For the error fields (hole_position,
    joint_offset) `std` is absolute [m] or [rad] and the mean is 0.
    """

    kind: str
    mean: float = 1.0
    std: float = 0.0
    low: float = 1.0
    high: float = 1.0

    @property
    def sigma(self) -> float:
        """Standard deviation of the factor (or of the field entries)."""
        if self.kind == "uniform":
            return (self.high - self.low) / math.sqrt(12.0)
        return self.std


@dataclasses.dataclass(frozen=True)
class MonteCarloStudy:
    """A Monte-Carlo study file (configs/studies/slit_mc.toml), validated."""

    name: str
    description: str
    scenario: str
    samples: int
    seed: int
    chunk: int
    batch: int
    sensitivity_samples: int
    quick: bool
    parameters: tuple[tuple[str, Distribution], ...]
    source: str
    plan: str = "open_loop"  # or a friction-aware plan of the nominal arm (PLANS)
    compare_plans: bool = False  # also run the same samples under the plan's simpler stages
    plan_file: str = ""  # take-ups made earlier (plans.npz) instead of making the plan again

    def distribution(self, name: str) -> Distribution | None:
        return dict(self.parameters).get(name)


_STUDY_KEYS = {
    "name",
    "description",
    "scenario",
    "samples",
    "seed",
    "chunk",
    "batch",
    "sensitivity_samples",
    "quick",
    "parameters",
    "plan",
    "compare_plans",
    "plan_file",
}
# open_loop: Eq. 32; feedforward: `compensation` alone; refined: feedforward + gradient
# refinement (`refinement`); compensated: the scenario's [compensation] table as it stands
PLANS = ("open_loop", "feedforward", "refined", "compensated")
_SCALAR_KEYS = {
    "distribution",
    "mean",
    "std",
    "relative_std",
    "low",
    "high",
    "relative_low",
    "relative_high",
}


# Largest factor on a nominal value a distribution may reach (uniform high, normal mean + 4 std):
# a robustness study perturbs an arm, it does not replace it (mu = 1e29 is a typo, and gives
# "P(contact) = 0" of an arm that cannot move).
MAX_FACTOR = 10.0
# Largest spread of the field errors: 10 mm of hole position, 0.5 rad of disc clocking.
_FIELD_MAX = {"std_m": 1e-2, "std_rad": 0.5}


def _reach_checked(t: Fields, key: str, reach: float) -> None:
    if reach > MAX_FACTOR:
        raise t.error(key, f"reaches {reach:.3g} x the nominal value (at most {MAX_FACTOR:g} x)")


def _scalar_distribution(t: Fields, nominal: float | None) -> Distribution:
    """Factor distribution from absolute keys (need `nominal`) or relative ones."""
    kind = t.string("distribution", choices=("normal", "uniform"))

    def absolute(key: str) -> float:
        if nominal is None:
            raise t.error(key, "this parameter is a factor: use the relative_* keys")
        return t.number(key) / nominal

    if kind == "normal":
        mean = absolute("mean") if t.has("mean") else 1.0
        if t.has("std") == t.has("relative_std"):
            raise t.error("std", "give exactly one of std and relative_std")
        std = absolute("std") if t.has("std") else t.number("relative_std", lo=0.0)
        if std < 0:
            raise t.error("std", "must be >= 0")
        if mean - 4 * std <= 0:
            raise t.error("std", "mean - 4 std must stay positive (a physical quantity)")
        _reach_checked(t, "mean" if t.has("mean") else "std", mean + 4 * std)
        return Distribution("normal", mean=mean, std=std)
    if t.has("low") or t.has("high"):
        low, high = absolute("low"), absolute("high")
    else:
        low, high = t.number("relative_low", above=0.0), t.number("relative_high", above=0.0)
    if not 0 < low <= high:
        raise t.error("low", f"need 0 < low <= high, got factors {low}, {high}")
    _reach_checked(t, "high" if t.has("high") else "relative_high", high)
    return Distribution("uniform", low=low, high=high)


def _field_distribution(t: Fields, unit_key: str) -> Distribution:
    t.string("distribution", choices=("normal",))
    return Distribution("normal", mean=0.0, std=t.number(unit_key, lo=0.0, hi=_FIELD_MAX[unit_key]))


def study_from_dict(data: dict, arm: Arm, source: str = "<dict>") -> MonteCarloStudy:
    """Validate a parsed study mapping against `arm` (for the nominal values)."""
    top = Fields(data, source, "", _STUDY_KEYS)
    name = top.string("name")
    if not name.replace("_", "").replace("-", "").isalnum():
        raise top.error("name", "must be letters, digits, _ or -")
    params = top.table("parameters", set(PARAMETERS))
    nominal = dict(zip(SCALARS, np.asarray(nominal_values(arm)).tolist(), strict=True))
    dists = []
    for p in PARAMETERS:
        if not params.has(p):
            continue
        if p == "hole_position":
            t = params.table(p, {"distribution", "std_m"})
            dists.append((p, _field_distribution(t, "std_m")))
        elif p == "joint_offset":
            t = params.table(p, {"distribution", "std_rad"})
            dists.append((p, _field_distribution(t, "std_rad")))
        else:
            t = params.table(p, _SCALAR_KEYS)
            dists.append((p, _scalar_distribution(t, None if p == "link_mass" else nominal[p])))
    return MonteCarloStudy(
        name=name,
        description=top.string("description", ""),
        scenario=top.string("scenario"),
        samples=top.number("samples", lo=1, integer=True, hi=SAMPLES_MAX),
        seed=config_seed(top.get("seed", 0), top.source, top.key("seed")),
        chunk=top.number("chunk", 256, lo=1, integer=True),
        batch=top.number("batch", 16, lo=1, integer=True),
        sensitivity_samples=top.number("sensitivity_samples", 0, lo=0, integer=True),
        quick=top.boolean("quick", False),
        parameters=tuple(dists),
        source=source,
        plan=top.string("plan", "open_loop", PLANS),
        compare_plans=top.boolean("compare_plans", False),
        plan_file=top.string("plan_file", ""),
    )


def load_study(path, arm: Arm) -> MonteCarloStudy:
    """Read and validate a Monte-Carlo study TOML (ConfigError names file, key and reason)."""
    data, src = read_toml(path)
    return study_from_dict(data, arm, src)


# ------------------------------------------------------------------------------------------
# Sampling
# ------------------------------------------------------------------------------------------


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


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


# ------------------------------------------------------------------------------------------
# Running
# ------------------------------------------------------------------------------------------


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


def _sensitivity(settings: Settings, data, index):
    """(Draw.values, CrossingMetrics, ``d min_clearance / d p`` (8,)) of sample i: one
    reverse-mode pass through the rollout, whose forward half gives the metrics too."""
    dist, arm, crossing = data
    d = draw(dist, arm, index)

    def clearance(values):
        metrics = crossing_sample(perturbed_arm(arm, values, d), crossing, settings)
        return metrics.min_clearance, metrics

    grads, metrics = jax.grad(clearance, has_aux=True)(d.values)
    return d.values, metrics, grads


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
        _sensitivity, n, chunk, data, setup.settings, mesh, progress, study.batch
    )
    return {"values": values, **metrics._asdict()}, grads


def summarize(study: MonteCarloStudy, arm: Arm, res: dict, grads: np.ndarray | None) -> dict:
    """Statistics of a run: P(contact) with its Wilson interval, distributions, failed samples,
    sensitivities."""
    n = res["values"].shape[0]
    diverged = res["failure"] != 0
    ok = ~diverged
    contact = res["contact"].astype(bool) & ok
    n_ok = int(ok.sum())
    lo, hi = wilson_interval(int(contact.sum()), n_ok)
    fail = contact | diverged
    flo, fhi = wilson_interval(int(fail.sum()), n)
    names = body_names(arm)

    def stats(x):
        x = np.asarray(x)[ok]
        if x.size == 0:
            return None
        q = np.quantile(x, [0.05, 0.5, 0.95])
        return {
            "mean": float(x.mean()),
            "std": float(x.std()),
            "min": float(x.min()),
            "max": float(x.max()),
            "q05": float(q[0]),
            "median": float(q[1]),
            "q95": float(q[2]),
        }

    failed = []
    for i in np.flatnonzero(fail):
        row = {
            "index": int(i),
            "parameters": dict(zip(PARAMETERS, res["values"][i].tolist(), strict=True)),
        }
        if diverged[i]:
            row["failure"] = (
                f"simulation {FAILURES[int(res['failure'][i])]} at "
                f"t = {float(res['failure_time'][i]):.3f} s"
            )
        else:
            b = int(res["first_contact_body"][i])
            row["failure"] = (
                f"contact of {names[b]} at t = {float(res['first_contact_time'][i]):.3f} s"
            )
            row["min_clearance_m"] = float(res["min_clearance"][i])
        failed.append(row)
    out = {
        "samples": n,
        "simulated": n_ok,
        "diverged": int(diverged.sum()),
        "contacts": int(contact.sum()),
        "p_contact": (int(contact.sum()) / n_ok) if n_ok else None,
        "p_contact_wilson95": [lo, hi],
        "p_failure": int(fail.sum()) / n,
        "p_failure_wilson95": [flo, fhi],
        "entered": int((res["entered"].astype(bool) & ok).sum()),
        "amplitude_m": stats(res["amplitude"]),
        "max_deviation_m": stats(res["max_deviation"]),
        "min_clearance_m": stats(res["min_clearance"]),
        "failed_samples": failed,
    }
    if grads is not None and grads.shape[0]:
        good = np.all(np.isfinite(grads), axis=1) & ok[: grads.shape[0]]
        g = grads[good]
        sens = {}
        for q, p in enumerate(PARAMETERS):
            d = study.distribution(p)
            mean = float(g[:, q].mean()) if g.size else float("nan")
            if d is None:
                effect = None
            elif p in FIELDS:
                effect = float(np.sqrt(np.mean(g[:, q] ** 2)))
            else:
                effect = mean * d.sigma * float(nominal_values(arm)[q])
            sens[p] = {
                "mean_gradient": mean,
                "unit": f"m per {UNITS[p]}",
                "one_sigma_effect_m": effect,
            }
        out["sensitivity_samples"] = int(good.sum())
        out["sensitivities"] = sens
    return out


def histograms(res: dict, out_dir: Path, title: str) -> list[Path]:
    """Histograms of the smallest clearance, the oscillation amplitude and the largest deviation
    of the simulated samples (Fig. 23 quantities), with the paper's amplitude and tolerance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure
    from sccm_jax.studies.paper import SLIT_AMPLITUDE_MM, SLIT_TOLERANCE_MM

    ok = res["failure"] == 0
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    panels = [
        ("min_clearance", "smallest clearance [mm]", [(0.0, "contact", "r")]),
        (
            "amplitude",
            "oscillation amplitude after entry [mm]",
            [(SLIT_AMPLITUDE_MM, "paper 3.8 mm", "k"), (SLIT_TOLERANCE_MM, "tolerance 6 mm", "r")],
        ),
        (
            "max_deviation",
            "largest deviation from the plan [mm]",
            [(SLIT_TOLERANCE_MM, "tolerance 6 mm", "r")],
        ),
    ]
    from matplotlib.ticker import MaxNLocator

    bins = int(np.clip(2 * np.sqrt(max(int(np.sum(ok)), 1)), 5, 30))
    for ax, (key, label, marks) in zip(axes, panels, strict=True):
        ax.hist(1e3 * np.asarray(res[key])[ok], bins=bins, color="tab:blue", alpha=0.8)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts: whole samples
        for x, text, color in marks:
            ax.axvline(x, color=color, ls="--", label=text)
        ax.set_xlabel(label)
        ax.set_ylabel("samples")
        ax.legend(fontsize=8)
    fig.suptitle(title)
    return [save_figure(fig, Path(out_dir) / "histograms.png")]


def sensitivity_figure(summary: dict, out_dir: Path) -> list[Path]:
    """Bar chart of the one-sigma effects on the smallest clearance [mm]."""
    sens = summary.get("sensitivities")
    if not sens:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure

    names = [p for p, s in sens.items() if s["one_sigma_effect_m"] is not None]
    vals = [1e3 * sens[p]["one_sigma_effect_m"] for p in names]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.barh(names, vals, color=["tab:red" if v < 0 else "tab:green" for v in vals])
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("clearance change per one standard deviation [mm]")
    ax.set_title(f"sensitivities ({summary['sensitivity_samples']} samples, reverse-mode AD)")
    return [save_figure(fig, Path(out_dir) / "sensitivities.png")]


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


class MonteCarloRun(NamedTuple):
    """`sccm montecarlo` as a `studies.base.CommandStudy` (run by `app.runner.run_command`):
    the samples (and sensitivities), samples.npz and the figures. mesh: default every device;
    progress(done, n) after each chunk (sensitivity_progress: of the sensitivities); setup: a
    prepared `Setup` (default: `prepare`). A batch wider than one device's share of the
    samples is narrowed to it (`sample_sizes`)."""

    study: MonteCarloStudy
    arm: Arm
    config: str = ""
    mesh: object = None
    progress: object = None
    setup: Setup | None = None
    sensitivity_progress: object = None
    command: str = "montecarlo"
    phase: object = None  # phase(label, name) -> context manager (app.progress heartbeat)

    def _phase(self, label: str, name: str):
        import contextlib

        return contextlib.nullcontext() if self.phase is None else self.phase(label, name)

    def _mesh(self):
        return sample_mesh() if self.mesh is None else self.mesh

    def _sizes(self) -> dict:
        s = self.study
        return sample_sizes(s.samples, s.chunk, s.batch, self._mesh().devices.size)

    def _sized(self) -> MonteCarloStudy:
        """The study with the batch it runs with (`sample_sizes`)."""
        return dataclasses.replace(self.study, batch=self._sizes()["batch_used"])

    def inputs(self) -> dict:
        from sccm_jax.app import io

        study, arm = self._sized(), self.arm
        return io.study_inputs(
            study,
            self.config,
            arm,
            samples=study.samples,
            chunk=study.chunk,
            batch=study.batch,
            devices=device_summary(self._mesh()),
            nominal_values=dict(
                zip(SCALARS, np.asarray(nominal_values(arm)).tolist(), strict=True)
            ),
        )

    def run(self) -> dict:
        study, arm, mesh = self._sized(), self.arm, self._mesh()
        t0 = time.perf_counter()
        setup = prepare(study, arm) if self.setup is None else self.setup
        t_plan = time.perf_counter() - t0
        t0 = time.perf_counter()
        stamps = []

        def tick(done: int, n: int) -> None:
            stamps.append((done, time.perf_counter() - t0))
            if self.progress is not None:
                self.progress(done, n)

        n_sens = min(study.sensitivity_samples, study.samples)
        res = grads = None
        if n_sens < study.samples:  # else the sensitivity pass gives every sample's metrics
            with self._phase(f"{study.samples} samples (the first chunk compiles)", "samples"):
                res = run_samples(study, setup, study.samples, study.chunk, mesh, tick)
        t_samples = 0.0 if res is None else time.perf_counter() - t0
        t0 = time.perf_counter()
        if n_sens:
            small = dataclasses.replace(study, batch=min(study.batch, n_sens))
            what = "samples and their" if res is None else "the first samples'"
            label = f"{n_sens} {what} sensitivities (reverse mode; the first chunk compiles)"
            with self._phase(label, "sensitivities"):
                res_sens, grads = run_sensitivities(
                    small, setup, n_sens, min(study.chunk, n_sens), mesh, self.sensitivity_progress
                )
            res = res_sens if res is None else res
        t_sens = time.perf_counter() - t0
        t0 = time.perf_counter()
        others = {}  # the same samples under the plan's simpler stages (compare_plans)
        plans = setup.plans or {}
        for name, motor in plans.items() if study.compare_plans else ():
            if name != study.plan and not np.array_equal(motor, plans[study.plan]):
                crossing = setup.crossing._replace(motor=jnp.asarray(motor))
                other = dataclasses.replace(setup, crossing=crossing)
                others[name] = run_samples(study, other, study.samples, study.chunk, mesh)
        seconds = {"plan": t_plan, "samples": t_samples, "sensitivities": t_sens}
        seconds["compared_plans"] = time.perf_counter() - t0
        return {
            "samples": res,
            "gradients": grads,
            "seconds": seconds,
            "stamps": stamps,
            "compared": others,
            "setup": setup,
        }

    def summarize(self, raw: dict, seconds: float) -> dict:
        study, stamps, t = self._sized(), raw["stamps"], raw["seconds"]
        summary = summarize(study, self.arm, raw["samples"], raw["gradients"])
        summary["plan"] = study.plan
        setup = raw.get("setup")
        if setup is not None and setup.plan_method is not None:
            summary["plan_method"] = setup.plan_method
        if raw.get("compared"):  # P(contact) of every plan on the same samples
            keys = ("p_contact", "p_contact_wilson95", "contacts", "simulated", "diverged")
            summary["plans"] = {study.plan: {k: summary[k] for k in keys}}
            for name, res in raw["compared"].items():
                s = summarize(study, self.arm, res, None)
                summary["plans"][name] = {k: s[k] for k in keys} | {
                    "max_deviation_m": s["max_deviation_m"],
                    "min_clearance_m": s["min_clearance_m"],
                }
        summary["seconds"] = t
        # compilation included; the sensitivity pass when it gave the samples
        summary["samples_per_second"] = study.samples / (t["samples"] or t["sensitivities"])
        n_sens = min(study.sensitivity_samples, study.samples)
        summary["sizes"] = self._sizes() | {"sensitivity_samples": n_sens}
        if len(stamps) > 1:  # the chunks after the first (compiled) one
            (n1, t1), (n2, t2) = stamps[0], stamps[-1]
            summary["samples_per_second_after_first_chunk"] = (n2 - n1) / (t2 - t1)
        raw["summary"] = summary  # the sensitivity figure draws from it
        return summary

    def figures(self, raw: dict, out_dir: Path) -> list[str]:
        from sccm_jax.app import io

        study, res, grads = self.study, raw["samples"], raw["gradients"]
        out_dir = Path(out_dir)
        io.write_npz(
            out_dir / "samples.npz",
            parameter_names=np.asarray(PARAMETERS),
            **res,
            **({"clearance_gradients": grads} if grads is not None else {}),
        )
        files = []
        setup = raw.get("setup")
        if setup is not None and setup.plans is not None and study.plan != "open_loop":
            motors = {f"motor_{k}": v for k, v in setup.plans.items()}
            io.write_npz(out_dir / "plans.npz", time=np.asarray(setup.crossing.time), **motors)
            files.append("plans.npz")
        figs = histograms(res, out_dir, f"{study.name}: {study.samples} samples, seed {study.seed}")
        figs += sensitivity_figure(raw["summary"], out_dir)
        return ["samples.npz", *files, *[Path(f).name for f in figs]]

    def lines(self, res: dict) -> list[str]:
        """What `sccm montecarlo` prints."""
        study = self.study
        lo, hi = res["p_contact_wilson95"]
        p = res["p_contact"]
        sizes, sec = res["sizes"], res["seconds"]
        padded = sizes["samples_computed"] - sizes["samples"]
        out = [
            f"study {study.name} ({study.plan} plan): {res['samples']} samples, seed "
            f"{study.seed}, {res['samples_per_second']:.2f} samples/s "
            f"({sec['samples'] or sec['sensitivities']:.1f} s, compilation included)"
        ]
        if sizes["batch_used"] != sizes["batch_requested"] or padded:
            out.append(
                f"  batch {sizes['batch_used']} per device (study: {sizes['batch_requested']}); "
                f"{sizes['samples_computed']} computed, {padded} padding samples dropped"
            )
        if sizes["sensitivity_samples"]:
            both = " (the samples' metrics from the same pass)" if not sec["samples"] else ""
            out.append(
                f"  sensitivities (reverse mode) of the first {sizes['sensitivity_samples']} "
                f"samples: {sec['sensitivities']:.1f} s{both}"
            )
        out.append(
            f"P(contact) = {'n/a' if p is None else f'{p:.4f}'} (95 % Wilson [{lo:.4f}, "
            f"{hi:.4f}]) over {res['simulated']} simulated samples; {res['diverged']} diverged"
        )
        for name, other in res.get("plans", {}).items():
            if name != study.plan:
                lo, hi = other["p_contact_wilson95"]
                p = other["p_contact"]
                out.append(
                    f"  same samples, {name} plan: P(contact) = "
                    f"{'n/a' if p is None else f'{p:.4f}'} (95 % Wilson [{lo:.4f}, {hi:.4f}])"
                )
        a = res["amplitude_m"]
        if a is not None:
            out.append(
                f"amplitude after entry: median {1e3 * a['median']:.2f} mm, q95 "
                f"{1e3 * a['q95']:.2f} mm"
            )
        return out
