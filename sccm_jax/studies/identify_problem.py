"""The identification problem of `sccm identify`: parameters, targets and their TOML file.

A problem file names the arm leaves to fit (with bounds, `PARAMETERS`) and the targets: end
stiffness entries (Eq. 26), stiffness-factor ratios (Sec. 5.2, Table 3) and natural frequencies
(Eq. 36, Fig. 9) at given configurations and tensions, each with a weight. `load_problem` and
`problem_from_dict` validate it; every error is a `ConfigError` naming the file, the key and the
reason. The fit itself is `sccm_jax.studies.identify`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from sccm_jax.config.fields import number, read_toml
from sccm_jax.errors import ConfigError
from sccm_jax.model.arm import Arm
from sccm_jax.studies import paper

PAPER_TARGETS = "configs/studies/identify_paper.toml"

# Arm leaves that can be identified: name -> (unit, meaning). A fitted value sets every entry.
PARAMETERS: dict[str, tuple[str, str]] = {
    "disc_offset": ("m", "disc-to-joint-centre distance d"),
    "cable_area": ("m^2", "driving-cable cross-section A"),
    "cable_free_length": ("m", "free driving cable from the motor to the base L_drive"),
    "cable_modulus": ("Pa", "driving-cable Young's modulus E"),
    "cable_pretension": ("N", "driving-cable tension at theta = 0"),
    "linkage_area": ("m^2", "linkage-cable cross-section"),
    "linkage_modulus": ("Pa", "linkage-cable Young's modulus"),
    "linkage_pretension": ("N", "linkage-cable pretension"),
    "linkage_damping": ("N m s/rad", "linkage damping C_c of Eq. 29"),
    "hole_mu": ("-", "hole friction coefficient of Eq. 30"),
    "tool_mass": ("kg", "end tool mass"),
}
KINDS = ("end_stiffness", "stiffness_factor_ratio", "frequency")
ENTRY_SETS = ("upper", "diagonal")
PRETENSION = "pretension"


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One identified value: an `Arm` leaf (set uniformly), its bounds and its start [SI]."""

    name: str
    lower: float
    upper: float
    initial: float

    @property
    def unit(self) -> str:
        return PARAMETERS[self.name][0]


@dataclasses.dataclass(frozen=True)
class Target:
    """One target quantity of the model (see the module docstring for the residuals).

    tensions: uniform driving tension per cable [N] of each value (None: the arm's pretension);
    values: (T,) targets, or (6, 6) for ``end_stiffness``; entries: (E, 2) 0-based K_e indices.
    """

    name: str
    kind: str
    configuration_deg: np.ndarray  # (S, 2) segment angles [deg]
    tensions: tuple[float | None, ...]
    values: np.ndarray
    reference_tension: float = 0.0
    order: int = 1
    tool: bool = False
    entries: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2), int))
    weight: float = 1.0
    source: str = ""

    @property
    def trend(self) -> bool:
        """Whether the target states a change with tension (two tension levels or more)."""
        levels = set(self.tensions) | ({self.reference_tension} if self.is_ratio else set())
        return self.kind != "end_stiffness" and len(levels) >= 2

    @property
    def is_ratio(self) -> bool:
        return self.kind == "stiffness_factor_ratio"

    def target_growth(self) -> float:
        """ln q(F_max) - ln q(F_min) of the targets (a ratio's reference counts as q = 1)."""
        f, v = self.trend_levels(np.asarray(self.values, float))
        return float(np.log(v[np.argmax(f)]) - np.log(v[np.argmin(f)]))

    def trend_levels(self, values):
        """(tensions, values) including the reference level of a ratio (value 1)."""
        f = np.asarray(self.tensions, float)
        if self.is_ratio:
            return np.append(f, self.reference_tension), jnp.append(values, 1.0)
        return f, values


@dataclasses.dataclass(frozen=True)
class Problem:
    """An identification: parameters, targets and the optimizer settings."""

    name: str
    description: str
    parameters: tuple[Parameter, ...]
    targets: tuple[Target, ...]
    steps: int
    learning_rate: float
    random_samples: int
    seed: int
    source: str

    @property
    def lower(self) -> np.ndarray:
        return np.log([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.log([p.upper for p in self.parameters])

    @property
    def initial(self) -> np.ndarray:
        return np.log([p.initial for p in self.parameters])


# ------------------------------------------------------------------------------------------
# Loading
# ------------------------------------------------------------------------------------------

_TOP_KEYS = {"name", "description", "steps", "learning_rate", "random_samples", "seed"}
_TARGET_KEYS = {
    "name",
    "kind",
    "configuration_deg",
    "tension_n",
    "values",
    "matrix",
    "entries",
    "reference_tension_n",
    "order",
    "tool",
    "weight",
}


def load_problem(
    path, arm: Arm, quick: bool = False, steps: int | None = None, reduced_eq33: bool = False
) -> Problem:
    """Read and validate an identification TOML (see configs/studies/identify_paper.toml).

    ConfigError names the file, the key and the reason. quick: use the ``[quick]`` settings;
    steps: override the Adam steps; reduced_eq33: a target at "paper:CONFIGURATION_EQ33_DEG" on
    an arm without 5 segments gets the leading segments of Eq. 33 (`paper.configuration_eq33`,
    as the other paper studies do) instead of a ConfigError.
    """
    data, src = read_toml(path)
    return problem_from_dict(data, arm, src, quick, steps, reduced_eq33)


def _number(x: Any, src: str, key: str, positive=False, integer=False) -> float:
    return number(x, src, key, above=0 if positive else None, integer=integer)


def _paper_value(x: Any, src: str, key: str):
    """'paper:NAME' -> sccm_jax.studies.paper.NAME (the paper's numbers, never copied)."""
    if isinstance(x, str):
        if not x.startswith("paper:") or not hasattr(paper, x[6:]):
            known = [n for n in dir(paper) if n.isupper()]
            raise ConfigError(src, key, f"{x!r} is not 'paper:NAME' with NAME one of {known}")
        return getattr(paper, x[6:])
    return x


def _array(x: Any, src: str, key: str, shape=None) -> np.ndarray:
    try:
        a = np.asarray(_paper_value(x, src, key), dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(src, key, "must be a list of numbers") from None
    if not np.all(np.isfinite(a)) or a.size == 0:
        raise ConfigError(src, key, "must be a non-empty list of finite numbers")
    if shape is not None and a.shape != shape:
        raise ConfigError(src, key, f"must have shape {shape}, got {a.shape}")
    return a


def _configuration(t: dict, arm: Arm, src: str, key: str, reduced_eq33: bool) -> np.ndarray:
    raw = t.get("configuration_deg", [[0.0, 0.0]] * arm.n_segments)
    if reduced_eq33 and raw == "paper:CONFIGURATION_EQ33_DEG":
        return np.rad2deg(paper.configuration_eq33(arm.n_segments))
    c = _array(raw, src, key)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ConfigError(src, key, f"must be a list of [alpha, beta] pairs [deg], got {c.shape}")
    if c.shape[0] != arm.n_segments:
        raise ConfigError(src, key, f"has {c.shape[0]} segments, the arm has {arm.n_segments}")
    return c


def _tension(x: Any, src: str, key: str, pretension_ok: bool = False) -> float | None:
    """A uniform driving tension [N]; "pretension" (None) where allowed."""
    if pretension_ok and x == PRETENSION:
        return None
    f = float(_number(x, src, key))
    if f < 0:
        raise ConfigError(src, key, f"a driving tension must not be negative, got {f:g}")
    return f


def _target(t: Any, i: int, arm: Arm, src: str, reduced_eq33: bool) -> Target:
    where = f"targets[{i}]"
    if not isinstance(t, dict):
        raise ConfigError(src, where, "must be a table")
    for k in t:
        if k not in _TARGET_KEYS:
            raise ConfigError(src, f"{where}.{k}", "unknown key")
    kind = t.get("kind")
    if kind not in KINDS:
        raise ConfigError(src, f"{where}.kind", f"must be one of {KINDS}, got {kind!r}")
    name = t.get("name", f"{kind}_{i}")
    if not isinstance(name, str) or not name:
        raise ConfigError(src, f"{where}.name", "must be a non-empty string")
    common = {
        "name": name,
        "kind": kind,
        "configuration_deg": _configuration(
            t, arm, src, f"{where}.configuration_deg", reduced_eq33
        ),
        "weight": float(_number(t.get("weight", 1.0), src, f"{where}.weight", positive=True)),
    }
    if kind == "end_stiffness":
        for k in ("values", "reference_tension_n", "order", "tool"):
            if k in t:
                raise ConfigError(src, f"{where}.{k}", "not used by kind end_stiffness")
        if "matrix" not in t:
            raise ConfigError(src, f"{where}.matrix", "missing required key")
        m = _array(t["matrix"], src, f"{where}.matrix", (6, 6))
        if np.any(np.diagonal(m) <= 0):
            raise ConfigError(src, f"{where}.matrix", "diagonal entries must be positive")
        entries = t.get("entries", "upper")
        if entries == "upper":
            idx = np.stack(np.triu_indices(6), axis=1)
        elif entries == "diagonal":
            idx = np.stack([np.arange(6)] * 2, axis=1)
        else:
            idx = _array(entries, src, f"{where}.entries")
            if idx.ndim != 2 or idx.shape[1] != 2 or np.any(idx % 1) or np.any(idx < 1):
                raise ConfigError(
                    src, f"{where}.entries", f"{ENTRY_SETS} or a list of 1-based [row, column]"
                )
            if np.any(idx > 6):
                raise ConfigError(src, f"{where}.entries", "K_e indices run from 1 to 6")
            idx = idx.astype(int) - 1
        tension = _tension(t.get("tension_n", PRETENSION), src, f"{where}.tension_n", True)
        source = t["matrix"] if isinstance(t["matrix"], str) else "given matrix"
        return Target(**common, tensions=(tension,), values=m, entries=idx, source=source)
    if "matrix" in t or "entries" in t:
        raise ConfigError(src, where, f"matrix/entries are not used by kind {kind}")
    raw = _paper_value(t.get("values"), src, f"{where}.values")
    if isinstance(raw, dict):  # the paper's {tension [N]: value}
        if "tension_n" in t:
            raise ConfigError(src, f"{where}.tension_n", f"{t['values']} already gives tensions")
        tensions, values = list(raw), list(raw.values())
    else:
        if "tension_n" not in t or "values" not in t:
            raise ConfigError(src, where, "needs tension_n = [...] and values = [...]")
        tensions, values = t["tension_n"], raw
        if not isinstance(tensions, list):
            raise ConfigError(src, f"{where}.tension_n", "must be a list")
    tensions = tuple(_tension(f, src, f"{where}.tension_n") for f in tensions)
    values = _array(values, src, f"{where}.values")
    if values.shape != (len(tensions),):
        raise ConfigError(src, f"{where}.values", f"needs one value per tension ({len(tensions)})")
    if np.any(values <= 0):
        raise ConfigError(src, f"{where}.values", "ratios and frequencies must be positive")
    extra: dict[str, Any] = {}
    if kind == "stiffness_factor_ratio":
        for k in ("order", "tool"):
            if k in t:
                raise ConfigError(src, f"{where}.{k}", f"not used by kind {kind}")
        ref = t.get("reference_tension_n", 0.0)
        extra["reference_tension"] = _tension(ref, src, f"{where}.reference_tension_n")
    else:
        if "reference_tension_n" in t:
            raise ConfigError(src, f"{where}.reference_tension_n", "only for ratio targets")
        order = int(_number(t.get("order", 1), src, f"{where}.order", positive=True, integer=True))
        if order > 2 * arm.n_joints:
            raise ConfigError(src, f"{where}.order", f"the arm has {2 * arm.n_joints} modes")
        tool = t.get("tool", False)
        if not isinstance(tool, bool):
            raise ConfigError(src, f"{where}.tool", "must be true or false")
        extra |= {"order": order, "tool": tool}
    source = t["values"] if isinstance(t["values"], str) else "given values"
    return Target(**common, tensions=tensions, values=values, source=source, **extra)


def _parameter(name: str, spec: Any, arm: Arm, src: str) -> Parameter:
    where = f"parameters.{name}"
    if name not in PARAMETERS:
        raise ConfigError(src, where, f"unknown parameter (known: {', '.join(PARAMETERS)})")
    if not isinstance(spec, dict) or set(spec) - {"lower", "upper", "initial"}:
        raise ConfigError(src, where, "must be a table of lower, upper and optional initial")
    for k in ("lower", "upper"):
        if k not in spec:
            raise ConfigError(src, f"{where}.{k}", "missing required key")
    lo = float(_number(spec["lower"], src, f"{where}.lower", positive=True))
    hi = float(_number(spec["upper"], src, f"{where}.upper", positive=True))
    if hi <= lo:
        raise ConfigError(src, f"{where}.upper", f"must exceed lower ({lo:g}), got {hi:g}")
    start = spec.get("initial", float(np.mean(np.asarray(getattr(arm, name)))))
    start = float(_number(start, src, f"{where}.initial"))
    if not lo <= start <= hi:
        what = "initial" if "initial" in spec else "the config's value"
        raise ConfigError(
            src, f"{where}.initial", f"{what} {start:g} lies outside [{lo:g}, {hi:g}]"
        )
    return Parameter(name, lo, hi, start)


def problem_from_dict(
    data: dict,
    arm: Arm,
    source: str = "<dict>",
    quick: bool = False,
    steps: int | None = None,
    reduced_eq33: bool = False,
) -> Problem:
    """Validate a parsed identification mapping (see `load_problem`)."""
    for k in data:
        if k not in _TOP_KEYS | {"quick", "parameters", "targets"}:
            raise ConfigError(source, k, "unknown key")
    settings = dict(data)
    if quick:
        q = data.get("quick", {})
        if not isinstance(q, dict) or set(q) - {"steps", "random_samples"}:
            raise ConfigError(source, "quick", "may set steps and random_samples only")
        settings |= q
    if steps is not None:
        settings["steps"] = steps
    params = data.get("parameters")
    if not isinstance(params, dict) or not params:
        raise ConfigError(source, "parameters", "needs at least one [parameters.<name>] table")
    targets = data.get("targets")
    if not isinstance(targets, list) or not targets:
        raise ConfigError(source, "targets", "needs at least one [[targets]] table")
    parsed = tuple(_target(t, i, arm, source, reduced_eq33) for i, t in enumerate(targets))
    names = [t.name for t in parsed]
    if len(set(names)) != len(names):
        raise ConfigError(source, "targets", f"target names must be unique, got {names}")
    name = data.get("name", Path(source).stem)
    desc = data.get("description", "")
    if not isinstance(name, str) or not isinstance(desc, str):
        raise ConfigError(source, "name", "name and description must be strings")
    return Problem(
        name=name,
        description=desc,
        parameters=tuple(_parameter(n, s, arm, source) for n, s in params.items()),
        targets=parsed,
        steps=int(_number(settings.get("steps", 300), source, "steps", True, True)),
        learning_rate=float(
            _number(settings.get("learning_rate", 0.05), source, "learning_rate", True)
        ),
        random_samples=int(
            _number(settings.get("random_samples", 256), source, "random_samples", True, True)
        ),
        seed=int(_number(settings.get("seed", 0), source, "seed", integer=True)),
        source=source,
    )
