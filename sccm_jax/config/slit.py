"""The slit-crossing scenario file (configs/scenarios/slit_crossing.toml, paper Sec. 5.5):
`SlitScenario` and its reader (errors name file, key and reason)."""

from __future__ import annotations

import dataclasses

import numpy as np

from sccm_jax.config.fields import Fields, read_toml
from sccm_jax.config.scenario import SOLVER_KEYS, solver_options
from sccm_jax.errors import ConfigError, InputError
from sccm_jax.sim.compensation import CompensationOptions
from sccm_jax.sim.settings import DEFAULT_INTEGRATOR, FRICTION_LAWS, INTEGRATORS, Settings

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
    compensation: CompensationOptions = CompensationOptions()

    @property
    def horizon(self) -> float:
        return self.approach_time + self.settle_time


_SCENARIO_TIMES = {"duration_s", "settle_s", "time_step_s", "output_every", "jacobian_every"}


def scenario_from_dict(data: dict, source: str = "<dict>", quick: bool = False) -> SlitScenario:
    """Validate a parsed scenario mapping; `quick` applies its ``[quick]`` overrides."""
    top = Fields(
        data,
        source,
        "",
        {"name", "description", "slit", "approach", "simulation", "quick", "compensation"},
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
        "simulation",
        {
            "integrator",
            "time_step_s",
            "output_every",
            "jacobian_every",
            "tool",
            "friction_law",
            "rho_inf",
            *SOLVER_KEYS,
        },
    )
    fast = top.table("quick", _SCENARIO_TIMES | _COMPENSATION_STEPS)
    over = fast.data if quick else {}
    if fast.data and not quick:  # the [quick] variant is validated the same way, in every mode
        scenario_from_dict(data, source, quick=True)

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
            integrator=sim.string("integrator", DEFAULT_INTEGRATOR, tuple(INTEGRATORS)),
            friction_law=sim.string("friction_law", None, FRICTION_LAWS)
            if sim.has("friction_law")
            else None,
            rho_inf=sim.number("rho_inf", Settings.rho_inf, lo=0.0),
            time_step=timed(sim, "time_step_s", default=Settings.time_step, above=0.0),
            output_every=timed(sim, "output_every", default=10, lo=1, integer=True),
            jacobian_every=timed(sim, "jacobian_every", default=1, lo=1, integer=True),
            tool=sim.boolean("tool", True),
            **solver_options(sim),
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
        compensation=_compensation_options(top, Fields(over, source, "quick")),
    )


_COMPENSATION_STEPS = {"refine_steps", "recovery_steps"}


def _compensation_options(top: Fields, quick: Fields) -> CompensationOptions:
    """The ``[compensation]`` table (`compensation.CompensationOptions`; defaults where absent),
    with the ``[quick]`` overrides of its step counts."""
    t = top.table(
        "compensation",
        {
            "common_tension_n",
            "inertia",
            "gauss_newton_iterations",
            "n_knots",
            "learning_rate",
            "bound_m",
            "barrier_weight",
        }
        | _COMPENSATION_STEPS,
    )
    d = CompensationOptions()
    steps = {
        k: (quick if quick.has(k) else t).number(k, getattr(d, k), lo=0, integer=True)
        for k in sorted(_COMPENSATION_STEPS)
    }
    return CompensationOptions(
        common_tension=t.number("common_tension_n", above=0.0)
        if t.has("common_tension_n")
        else None,
        inertia=t.boolean("inertia", d.inertia),
        gauss_newton_iterations=t.number(
            "gauss_newton_iterations", d.gauss_newton_iterations, lo=0, integer=True
        ),
        n_knots=t.number("n_knots", d.n_knots, lo=4, integer=True),
        learning_rate=t.number("learning_rate", d.learning_rate, above=0.0),
        bound=t.number("bound_m", d.bound, above=0.0),
        barrier_weight=t.number("barrier_weight", d.barrier_weight, above=0.0),
        **steps,
    )


def load_scenario(path, quick: bool = False) -> SlitScenario:
    """Read and validate a slit-crossing scenario TOML (ConfigError names file, key, reason)."""
    data, src = read_toml(path)
    return scenario_from_dict(data, src, quick)
