"""Scenario TOML loader (configs/scenarios/*.toml) -> `sim.scenario.Scenario`.

Values are read with the one config reader (`config.fields`); defaults are those of the
dataclasses (`Settings`, `Scenario`), and the invariants `Settings` checks itself (integrator
name, positive step, jacobian_every vs output_every, ...) are not checked again here: its
`InputError` is reported as the `ConfigError` of the key it came from.
"""

from __future__ import annotations

import numpy as np

from sccm_jax.config.fields import Fields, read_toml
from sccm_jax.errors import ConfigError, InputError
from sccm_jax.model.chain import BACKENDS
from sccm_jax.model.stick_slip import HOLE_LAWS
from sccm_jax.sim.planning import Waypoint
from sccm_jax.sim.scenario import Scenario
from sccm_jax.sim.settings import Settings

_SCENARIO_KEYS = {
    "": {"name", "description", "plan", "simulation"},
    "plan": {
        "sample_dt_s",
        "ik_damping_m_per_rad",
        "ik_tolerance_m",
        "joint_limit_deg",
        "waypoints",
    },
    "plan.waypoints": {"time_s", "segment_angles_deg", "end_position_m", "leg"},
    "simulation": {
        "end_time_s",
        "integrator",
        "time_step_s",
        "output_dt_s",
        "jacobian_every",
        "tool",
        "friction",
        "linkage_damping",
        "gravity_m_s2",
        "chain_backend",
        "angle_limit_rad",
        "energy_limit_j",
        "chunks",
        "friction_law",
        "rho_inf",
        "newton_tol_rad",
        "newton_max_iter",
        "hole_law",
    },
}
# Settings keyword -> scenario key (for an InputError raised by Settings.__post_init__)
_SETTINGS_KEYS = {
    "integrator": "integrator",
    "time_step": "time_step_s",
    "output_every": "output_dt_s",
    "jacobian_every": "jacobian_every",
    "backend": "chain_backend",
    "angle_limit": "angle_limit_rad",
    "energy_limit": "energy_limit_j",
    "friction_law": "friction_law",
    "rho_inf": "rho_inf",
    "newton_tol": "newton_tol_rad",
    "newton_max_iter": "newton_max_iter",
    "hole_law": "hole_law",
}
# [simulation] keys of the implicit solvers' Newton iteration (generalized_alpha,
# energy_midpoint) and of the sticking law's hole update, read by `solver_options` for the
# scenario and the slit readers alike
SOLVER_KEYS = ("newton_tol_rad", "newton_max_iter", "hole_law")


def solver_options(sim: Fields) -> dict:
    """The Newton and hole-law settings a [simulation] table gives (Settings keywords; absent
    keys: none)."""
    out = {}
    if sim.has("hole_law"):
        out["hole_law"] = sim.string("hole_law", None, tuple(HOLE_LAWS))
    if sim.has("newton_tol_rad"):
        out["newton_tol"] = sim.number("newton_tol_rad", above=0.0)
    if sim.has("newton_max_iter"):
        out["newton_max_iter"] = sim.number("newton_max_iter", lo=1, integer=True)
    return out


_SETTINGS = Settings()
_SCENARIO = Scenario(name="", waypoints=())


def load_scenario(path) -> Scenario:
    """Read and validate a scenario TOML (see configs/scenarios/paper_trajectory.toml)."""
    data, src = read_toml(path)
    return scenario_from_dict(data, source=src)


def _waypoint(wp: Fields) -> Waypoint:
    t = wp.number("time_s")
    seg = pos = None
    try:
        if wp.has("segment_angles_deg"):
            seg = np.deg2rad(np.asarray(wp.data["segment_angles_deg"], dtype=float))
        if wp.has("end_position_m"):
            pos = np.asarray(wp.data["end_position_m"], dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(
            wp.source, wp.prefix, "segment_angles_deg / end_position_m must be numbers"
        ) from None
    return Waypoint(t, seg, pos, wp.data.get("leg", "cartesian"))


def _settings(sim: Fields) -> Settings:
    h = sim.number("time_step_s", _SETTINGS.time_step, above=0.0)
    out_dt = sim.number("output_dt_s", _SETTINGS.output_dt, above=0.0)
    every = int(round(out_dt / h))
    if every < 1 or abs(every * h - out_dt) > 1e-9 * out_dt:
        raise sim.error("output_dt_s", f"must be a whole number of time steps ({h} s)")
    try:
        return Settings(
            integrator=sim.get("integrator", _SETTINGS.integrator),
            time_step=h,
            output_every=every,
            jacobian_every=sim.number("jacobian_every", _SETTINGS.jacobian_every, integer=True),
            tool=sim.boolean("tool", _SETTINGS.tool),
            backend=sim.string("chain_backend", _SETTINGS.backend, BACKENDS),
            angle_limit=sim.number("angle_limit_rad", _SETTINGS.angle_limit),
            energy_limit=sim.number("energy_limit_j", _SETTINGS.energy_limit),
            friction_law=sim.data.get("friction_law"),
            rho_inf=sim.number("rho_inf", _SETTINGS.rho_inf),
            **solver_options(sim),
        )
    except InputError as e:
        raise sim.error(_SETTINGS_KEYS.get(e.name, e.name), e.reason) from None


def scenario_from_dict(data: dict, source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario mapping; ConfigError naming the key and the reason."""
    top = Fields(data, source, "", _SCENARIO_KEYS[""])
    plan = top.table("plan", _SCENARIO_KEYS["plan"], required=True)
    sim = top.table("simulation", _SCENARIO_KEYS["simulation"])
    raw = plan.data.get("waypoints")
    if not isinstance(raw, list) or len(raw) < 2:
        raise plan.error("waypoints", "needs at least two [[plan.waypoints]] tables")
    keys = _SCENARIO_KEYS["plan.waypoints"]
    waypoints = tuple(
        _waypoint(Fields(wp, source, f"plan.waypoints[{i}]", keys)) for i, wp in enumerate(raw)
    )
    gravity = None
    if sim.has("gravity_m_s2"):
        gravity = tuple(sim.array("gravity_m_s2", (3,)))
    limit = plan.number("joint_limit_deg", above=0.0) if plan.has("joint_limit_deg") else None
    return Scenario(
        name=top.string("name", "scenario"),
        waypoints=waypoints,
        settings=_settings(sim),
        sample_dt=plan.number("sample_dt_s", _SCENARIO.sample_dt, above=0.0),
        ik_damping=plan.number("ik_damping_m_per_rad", _SCENARIO.ik_damping, above=0.0),
        ik_tolerance=plan.number("ik_tolerance_m", _SCENARIO.ik_tolerance, above=0.0),
        joint_limit=None
        if limit is None
        else np.deg2rad(plan.number("joint_limit_deg", above=0.0)),
        end_time=sim.number("end_time_s", above=0.0) if sim.has("end_time_s") else None,
        friction=sim.boolean("friction", _SCENARIO.friction),
        linkage_damping=sim.boolean("linkage_damping", _SCENARIO.linkage_damping),
        gravity=gravity,
        chunks=sim.number("chunks", _SCENARIO.chunks, lo=1, integer=True),
        source=source,
    )
