"""The Monte-Carlo study file (configs/studies/slit_mc.toml): the parameters a study may draw,
their distributions and the validated `MonteCarloStudy` (`load_study`, `study_from_dict`).

What each parameter does to the arm is in `studies.montecarlo` (module docstring) and
`montecarlo_sampling.perturbed_arm`.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.config.fields import SAMPLES_MAX, Fields, read_toml
from sccm_jax.config.fields import seed as config_seed
from sccm_jax.model.arm import Arm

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
