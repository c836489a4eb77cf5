"""Scenarios: a plan and how to simulate it (configs/scenarios/*.toml, read by
`config.scenario.load_scenario`): the `Scenario` dataclass, its plan (`plan_scenario`) and
`simulate`, which plans and runs it through `rollout.simulate_plan`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.sim.planning import Plan
from sccm_jax.sim.settings import Settings

if TYPE_CHECKING:
    from sccm_jax.sim.rollout import Simulation


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A task to simulate: waypoints for `planning.plan_trajectory` and the integration.

    friction / linkage_damping: keep the arm's hole_mu / linkage_damping (False: set to 0);
    gravity: overrides the arm's [m/s^2] (None: keep); end_time: simulated span [s] (None: the
    last waypoint); chunks: compiled pieces of the rollout (progress is reported between them).
    """

    name: str
    waypoints: tuple
    settings: Settings = Settings()
    sample_dt: float = 0.01
    ik_damping: float = 1e-3
    ik_tolerance: float = 1e-4
    joint_limit: float | None = None
    end_time: float | None = None
    friction: bool = True
    linkage_damping: bool = True
    gravity: tuple | None = None
    chunks: int = 1
    source: str = "<dict>"

    def arm_for(self, arm: Arm) -> Arm:
        """The arm as this scenario simulates it (friction, damping and gravity switches)."""
        changes = {}
        if not self.friction:
            changes["hole_mu"] = jnp.zeros_like(arm.hole_mu)
        if not self.linkage_damping:
            changes["linkage_damping"] = jnp.zeros_like(arm.linkage_damping)
        if self.gravity is not None:
            changes["gravity"] = jnp.asarray(self.gravity, dtype=jnp.float64)
        return arm.replace(**changes) if changes else arm

    def for_segments(self, n_segments: int) -> Scenario:
        """The scenario on an arm of `n_segments` segments (a reduced test arm, say).

        Each waypoint's segment angles are cut to (or padded with straight segments to)
        `n_segments`; waypoints given as end points are kept as they are.
        """

        def fit(wp):
            if wp.segment_angles is None or wp.segment_angles.shape[0] == n_segments:
                return wp
            seg = np.zeros((n_segments, 2))
            k = min(n_segments, wp.segment_angles.shape[0])
            seg[:k] = wp.segment_angles[:k]
            return wp._replace(segment_angles=seg)

        return dataclasses.replace(self, waypoints=tuple(fit(wp) for wp in self.waypoints))


def plan_scenario(arm: Arm, scenario: Scenario) -> Plan:
    """The scenario's plan (`planning.plan_trajectory` with its waypoints and options)."""
    from sccm_jax.sim.planning import plan_trajectory

    return plan_trajectory(
        arm,
        scenario.waypoints,
        sample_dt=scenario.sample_dt,
        damping=scenario.ik_damping,
        tolerance=scenario.ik_tolerance,
        joint_limit=scenario.joint_limit,
    )


def simulate(
    arm: Arm,
    scenario: Scenario,
    progress: Callable[[str], None] | None = None,
    raise_on_failure: bool = True,
) -> tuple[Plan, Simulation]:
    """Plan and simulate a scenario (paper Sec. 5.4, Fig. 10): returns (plan, simulation).

    `scenario` is a `Scenario` or a path to its TOML. Raises InputError / ConfigError on bad
    input and PhysicalFailure when the plan is unreachable or the rollout diverges (with the
    time), unless `raise_on_failure` is False for the latter.
    """
    from sccm_jax.sim.rollout import simulate_plan  # rollout re-exports this module's names

    if not isinstance(scenario, Scenario):
        from sccm_jax.config.scenario import load_scenario  # a path: the config layer reads it

        scenario = load_scenario(scenario)
    arm = scenario.arm_for(arm)
    plan = plan_scenario(arm, scenario)
    sim = simulate_plan(
        arm,
        plan,
        scenario.settings,
        end_time=scenario.end_time,
        chunks=scenario.chunks,
        progress=progress,
        raise_on_failure=raise_on_failure,
    )
    return plan, sim
