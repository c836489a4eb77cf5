"""The tuning study file of `sccm tune` (configs/studies/tune_*.toml): `TuneStudy` and its loader.

`load_study` / `study_from_dict` validate the file through `config.fields.Fields` (every error a
`ConfigError` naming the file, the key and the reason): the objective (``stiffness``,
``frequency`` or ``slit``), the variables with their bounds and start, the optimizer settings
and the objective's own table. The objectives and the optimization: `studies/tune.py`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sccm_jax.config.fields import Fields, read_toml
from sccm_jax.config.fields import seed as config_seed
from sccm_jax.model.arm import Arm

OBJECTIVES = ("stiffness", "frequency", "slit")


PATTERNS = ("uniform", "per_segment", "per_cable")


SLIT_MEASURES = ("rms_oscillation", "amplitude", "max_deviation")


SLIT_VARIABLES = ("pretension_n", "shaper_fraction", "shaper_delay_s")


@dataclasses.dataclass(frozen=True)
class TuneStudy:
    """A tuning study file, validated. Lower/upper/initial are per variable."""

    name: str
    description: str
    objective: str
    steps: int
    learning_rate: float
    beta2: float
    seed: int
    variable_names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    initial: tuple[float, ...]
    options: tuple[tuple[str, object], ...]  # objective-specific settings
    source: str

    def option(self, key: str):
        return dict(self.options)[key]


def _configuration(t: Fields, arm: Arm) -> np.ndarray:
    """(S, 2) segment angles [rad]: "eq33" (the paper's Eq. 33) or a list of [alpha, beta] deg."""
    seg = t.data.get("segment_angles_deg", "eq33")
    if seg == "eq33":
        from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG

        if arm.n_segments != CONFIGURATION_EQ33_DEG.shape[0]:
            raise t.error(
                "segment_angles_deg", f"eq33 needs 5 segments, the arm has {arm.n_segments}"
            )
        return np.deg2rad(CONFIGURATION_EQ33_DEG)
    return np.deg2rad(t.array("segment_angles_deg", (arm.n_segments, 2)))


def _tension_variables(t: Fields, arm: Arm):
    pattern = t.string("pattern", "per_segment", PATTERNS)
    n = {"uniform": 1, "per_segment": arm.n_segments, "per_cable": arm.n_cables}[pattern]
    lo = t.number("lower_n", lo=0.0)
    hi = t.number("upper_n", above=lo)
    x0 = t.number("initial_n")
    if not lo <= x0 <= hi:
        raise t.error("initial_n", f"must lie in [lower_n, upper_n] = [{lo}, {hi}]")
    names = {
        "uniform": ["tension_n"],
        "per_segment": [f"tension_segment{s}_n" for s in range(arm.n_segments)],
        "per_cable": [f"tension_cable{y}_n" for y in range(arm.n_cables)],
    }[pattern]
    opts = {
        "pattern": pattern,
        "buckling_margin": t.number("buckling_margin", 0.5, lo=0.0),
        "barrier_weight": t.number("barrier_weight", 1e-3, above=0.0),
        "tension_cost": t.number("tension_cost", 1e-2, lo=0.0),
    }
    return names, [lo] * n, [hi] * n, [x0] * n, opts


def study_from_dict(
    data: dict, arm: Arm, source: str = "<dict>", steps=None, seed=None, quick=False
) -> TuneStudy:
    """Validate a parsed tuning study (overrides: steps, seed; quick for the slit scenario)."""
    top = Fields(
        data,
        source,
        "",
        {
            "name",
            "description",
            "objective",
            "steps",
            "learning_rate",
            "beta2",
            "seed",
            "configuration",
            "tension",
            "stiffness",
            "frequency",
            "slit",
        },
    )
    name = top.string("name")
    objective = top.string("objective", choices=OBJECTIVES)
    opts: dict = {}
    if objective in ("stiffness", "frequency"):
        opts["segment_angles"] = _configuration(
            top.table("configuration", {"segment_angles_deg"}), arm
        )
        names, lo, hi, x0, tension_opts = _tension_variables(
            top.table(
                "tension",
                {
                    "pattern",
                    "lower_n",
                    "upper_n",
                    "initial_n",
                    "buckling_margin",
                    "barrier_weight",
                    "tension_cost",
                },
                required=True,
            ),
            arm,
        )
        opts |= tension_opts
    if objective == "stiffness":
        t = top.table(
            "stiffness",
            {"measure", "direction", "goal", "target_n_per_m", "target_log_sigma"},
            required=True,
        )
        opts["measure"] = t.string("measure", "directional", ("directional", "log_sigma"))
        opts["goal"] = t.string("goal", "target", ("target", "maximize"))
        if opts["measure"] == "directional":
            u = t.array("direction", (3,))
            if np.linalg.norm(u) == 0:
                raise t.error("direction", "must be a non-zero vector")
            opts["direction"] = u / np.linalg.norm(u)
            if opts["goal"] == "target":
                opts["target"] = t.number("target_n_per_m", above=0.0)
        elif opts["goal"] == "target":
            opts["target"] = t.number("target_log_sigma")
    elif objective == "frequency":
        t = top.table("frequency", {"band_hz", "mode", "tool"}, required=True)
        band = t.array("band_hz", (2,))
        if not 0 <= band[0] < band[1]:
            raise t.error("band_hz", f"must be [low, high] with 0 <= low < high, got {band}")
        opts["band"] = band
        opts["mode"] = t.string("mode", "inside", ("inside", "outside"))
        opts["tool"] = t.boolean("tool", False)
    elif objective == "slit":
        t = top.table(
            "slit",
            {
                "scenario",
                "quick",
                "measure",
                *SLIT_VARIABLES,
                *(f"initial_{v}" for v in SLIT_VARIABLES),
            },
            required=True,
        )
        opts["scenario"] = t.string("scenario")
        opts["quick"] = quick or t.boolean("quick", False)
        opts["measure"] = t.string("measure", "rms_oscillation", SLIT_MEASURES)
        names, lo, hi, x0 = list(SLIT_VARIABLES), [], [], []
        for v in SLIT_VARIABLES:
            b = t.array(v, (2,))
            if not (b[0] < b[1] and b[0] >= 0):
                raise t.error(v, f"must be bounds [low, high] with 0 <= low < high, got {b}")
            start = t.number(f"initial_{v}")
            if not b[0] <= start <= b[1]:
                raise t.error(f"initial_{v}", f"must lie in {b.tolist()}")
            lo.append(float(b[0]))
            hi.append(float(b[1]))
            x0.append(start)
        if hi[1] > 1.0:
            raise t.error("shaper_fraction", "the shaper fraction cannot exceed 1")
    steps = top.number("steps", 100, lo=1, integer=True) if steps is None else steps
    if steps < 1:
        raise top.error("steps", f"must be at least 1, got {steps}")
    seed = config_seed(top.get("seed", 0), top.source, top.key("seed")) if seed is None else seed
    return TuneStudy(
        name=name,
        description=top.string("description", ""),
        objective=objective,
        steps=int(steps),
        learning_rate=top.number("learning_rate", 0.05, above=0.0),
        beta2=top.number("beta2", 0.999, above=0.0),
        seed=int(seed),
        variable_names=tuple(names),
        lower=tuple(lo),
        upper=tuple(hi),
        initial=tuple(x0),
        options=tuple(opts.items()),
        source=source,
    )


def load_study(path, arm: Arm, steps=None, seed=None, quick=False) -> TuneStudy:
    """Read and validate a tuning study TOML (ConfigError names file, key and reason)."""
    data, src = read_toml(path)
    return study_from_dict(data, arm, src, steps=steps, seed=seed, quick=quick)
