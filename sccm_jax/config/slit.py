"""The slit-crossing scenario file (configs/scenarios/slit_crossing.toml, paper Sec. 5.5):
`SlitScenario` and its reader (errors name file, key and reason)."""

from __future__ import annotations

import dataclasses

import numpy as np

from sccm_jax.config.fields import Fields, read_toml
from sccm_jax.errors import ConfigError, InputError
from sccm_jax.sim.rollout import INTEGRATORS, Settings

# ------------------------------------------------------------------------------------------
# The scenario: slit placement and approach path
# ------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SlitScenario:
    """A slit crossing (configs/scenarios/slit_crossing.toml). Lengths [m], times [s].

    The end point P_N moves on a straight line of `approach_length` along `direction` (default:
    the end axis at the start) in `approach_time` (minimum-jerk timing), then the motors hold
    for `settle_time`. The slit's centre line runs along that direction through the planned
    tool centre at the end of the approach, shifted by `path_offset` along the normal; the
    mouth lies `insertion` before that point. `normal_hint` is orthogonalized to the direction.
    """

    name: str
    gap: float
    depth: float
    thickness: float
    insertion: float
    path_offset: float
    normal_hint: tuple[float, float, float]
    start_segment_angles: tuple[tuple[float, float], ...]  # (S, 2) [rad]
    direction: tuple[float, float, float] | None
    approach_length: float
    approach_time: float
    settle_time: float
    settings: Settings
    source: str

    @property
    def horizon(self) -> float:
        return self.approach_time + self.settle_time


_SCENARIO_TIMES = {"duration_s", "settle_s", "time_step_s", "output_every", "jacobian_every"}


def scenario_from_dict(data: dict, source: str = "<dict>", quick: bool = False) -> SlitScenario:
    """Validate a parsed scenario mapping; `quick` applies its ``[quick]`` overrides."""
    top = Fields(
        data, source, "", {"name", "description", "slit", "approach", "simulation", "quick"}
    )
    name = top.string("name")
    sl = top.table(
        "slit",
        {"gap_m", "depth_m", "plate_thickness_m", "insertion_m", "path_offset_m", "normal"},
        required=True,
    )
    ap = top.table(
        "approach",
        {"start_segment_angles_deg", "direction", "length_m", "duration_s", "settle_s"},
        required=True,
    )
    sim = top.table(
        "simulation", {"integrator", "time_step_s", "output_every", "jacobian_every", "tool"}
    )
    fast = top.table("quick", _SCENARIO_TIMES)
    over = fast.data if quick else {}

    def timed(table: Fields, key: str, **kw):
        return (
            Fields(over, source, "quick").number(key, **kw)
            if key in over
            else table.number(key, **kw)
        )

    seg = ap.data.get("start_segment_angles_deg")
    if not isinstance(seg, list) or not seg:
        raise ap.error("start_segment_angles_deg", "must be a list of [alpha, beta] per segment")
    seg = ap.array("start_segment_angles_deg", (len(seg), 2))
    direction = None
    if ap.has("direction"):
        d = ap.array("direction", (3,))
        if np.linalg.norm(d) == 0:
            raise ap.error("direction", "must be a non-zero vector")
        direction = tuple(d / np.linalg.norm(d))
    try:
        settings = Settings(
            integrator=sim.string("integrator", "linear_implicit_euler", tuple(INTEGRATORS)),
            time_step=timed(sim, "time_step_s", default=Settings.time_step, above=0.0),
            output_every=timed(sim, "output_every", default=10, lo=1, integer=True),
            jacobian_every=timed(sim, "jacobian_every", default=1, lo=1, integer=True),
            tool=sim.boolean("tool", True),
        )
    except InputError as e:  # a combination of keys (e.g. jacobian_every vs output_every)
        section = "quick" if e.name in over else "simulation"
        raise ConfigError(source, f"{section}.{e.name}", e.reason) from None
    return SlitScenario(
        name=name,
        gap=sl.number("gap_m", above=0.0),
        depth=sl.number("depth_m", above=0.0),
        thickness=sl.number("plate_thickness_m", above=0.0),
        insertion=sl.number("insertion_m", lo=0.0),
        path_offset=sl.number("path_offset_m", 0.0),
        normal_hint=tuple(sl.array("normal", (3,))),
        start_segment_angles=tuple(map(tuple, np.deg2rad(seg))),
        direction=direction,
        approach_length=ap.number("length_m", above=0.0),
        approach_time=timed(ap, "duration_s", above=0.0),
        settle_time=timed(ap, "settle_s", lo=0.0),
        settings=settings,
        source=source,
    )


def load_scenario(path, quick: bool = False) -> SlitScenario:
    """Read and validate a slit-crossing scenario TOML (ConfigError names file, key, reason)."""
    data, src = read_toml(path)
    return scenario_from_dict(data, src, quick)
