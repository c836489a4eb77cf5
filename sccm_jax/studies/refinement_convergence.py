"""Convergence of the refined slit-crossing plan in the refinement's numerical knobs (issue 15).

The refined plan (`refinement.refine_crossing` on top of `compensation.crossing_feedforward`)
depends on knobs that are not physics: the number of spline knots, the number of Adam steps and
the learning rate, and the time step h of the rollout it is optimized through. For each
`Variant` this study refines the same feedforward (made once: it does not depend on any of them)
and reports the figures of the result, the largest deviation after entry and the smallest
clearance [m] (`crossing.crossing_metrics`). The nominal variant's plan, and the feedforward's,
are also replayed at finer steps h / f (`finer`: the same output grid, the same Jacobian window
in time): a plan optimized at h must keep its figures when the rollout is resolved better.

Any `Settings.friction_law` runs: the refinement differentiates whatever rollout the scenario's
settings select; the law is recorded with the numbers.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.sim.crossing import Crossing, crossing_sample, prepare_crossing
from sccm_jax.sim.rollout import Settings
from sccm_jax.studies.refinement import refine_crossing


@dataclasses.dataclass(frozen=True)
class Variant:
    """Knobs of one refinement (None: the scenario's ``[compensation]`` value)."""

    label: str
    n_knots: int | None = None
    steps: int | None = None
    learning_rate: float | None = None


DEFAULT_VARIANTS = (
    Variant("nominal"),
    Variant("20 steps", steps=20),
    Variant("8 knots", n_knots=8),
    Variant("24 knots", n_knots=24),
    Variant("learning rate 1e-3", learning_rate=1e-3),
    Variant("learning rate 1e-2", learning_rate=1e-2),
)


def finer(settings: Settings, factor: int) -> Settings:
    """`settings` with the step h / factor and as many more steps per output sample and per
    force Jacobian: the same output grid (the motor knots) and Jacobian window in time."""
    return dataclasses.replace(
        settings,
        time_step=settings.time_step / factor,
        output_every=settings.output_every * factor,
        jacobian_every=settings.jacobian_every * factor,
    )


_sample_jit = jax.jit(crossing_sample, static_argnames="settings")


def plan_figures(arm: Arm, crossing: Crossing, settings: Settings, motor) -> dict:
    """Largest deviation after entry, amplitude, smallest clearance [m], contact and failure of
    the crossing under `motor` (K, W) [m], simulated with `settings`."""
    m = _sample_jit(arm, crossing, settings, jax.numpy.asarray(motor))
    return {
        "max_deviation_m": float(m.max_deviation),
        "amplitude_m": float(m.amplitude),
        "min_clearance_m": float(m.min_clearance),
        "contact": bool(m.contact),
        "failure": int(m.failure),
    }


def convergence_study(
    arm: Arm,
    scenario,
    variants: tuple[Variant, ...] = DEFAULT_VARIANTS,
    finer_factors: tuple[int, ...] = (2, 4),
    on_row: Callable[[dict], None] | None = None,
    on_plans: Callable[[dict], None] | None = None,
) -> dict:
    """Refine the scenario's feedforward once per variant (module docstring).

    scenario: a `config.slit.SlitScenario` (its settings: h, integrator, friction law; its
    ``[compensation]`` table: the nominal knobs). Returns the law, h and one row per plan
    ("feedforward", then the variants): its knobs, its objective history and its figures at h
    (``"at_h"``) and, for the feedforward and the first variant, at h / f for f in
    `finer_factors` (``"at_h_over"``). on_row(row) is called as each row is done; on_plans(plans)
    as soon as the nominal refined plan exists (time and motor_<plan> arrays: a plans.npz for
    `montecarlo`'s plan_file).
    """
    from sccm_jax.sim.compensation import crossing_feedforward

    settings, options = scenario.settings, scenario.compensation
    crossing = prepare_crossing(arm, scenario)
    t0 = time.perf_counter()
    ff = crossing_feedforward(arm, crossing.time, crossing.theta_plan, options, settings.tool)
    pending = [({"label": "feedforward", "wall_seconds": time.perf_counter() - t0}, ff.motor)]
    rows = []
    for i, v in enumerate(variants):
        knots = options.n_knots if v.n_knots is None else v.n_knots
        steps = options.refine_steps if v.steps is None else v.steps
        rate = options.learning_rate if v.learning_rate is None else v.learning_rate
        t0 = time.perf_counter()
        ref = refine_crossing(
            arm,
            crossing,
            settings,
            ff.motor,
            n_knots=knots,
            steps=steps,
            recovery_steps=options.recovery_steps,
            learning_rate=rate,
            bound=options.bound,
            barrier_weight=options.barrier_weight,
        )
        row = {
            "label": v.label,
            "n_knots": knots,
            "steps": steps,
            "learning_rate": rate,
            "objective": ref.objective,
            "objective_history": [float(x) for x in ref.tracking_history],
            "barrier_phase_ran": ref.contact_free_start,
            "wall_seconds": time.perf_counter() - t0,
        }
        if i == 0 and on_plans is not None:  # the nominal plans, before any evaluation
            on_plans(
                {
                    "time": np.asarray(crossing.time),
                    "motor_open_loop": np.asarray(crossing.motor),
                    "motor_feedforward": np.asarray(ff.motor),
                    "motor_refined": np.asarray(ref.motor),
                }
            )
        pending.append((row, ref.motor))
        for done, motor in pending:  # the feedforward and the nominal: replayed at h / f
            done["at_h"] = plan_figures(arm, crossing, settings, motor)
            if i == 0:
                done["at_h_over"] = {
                    str(f): plan_figures(arm, crossing, finer(settings, f), motor)
                    for f in finer_factors
                }
            rows.append(done)
            if on_row is not None:
                on_row(done)
        pending = []
    return {
        "friction_law": settings.friction_law,
        "integrator": settings.integrator,
        "time_step_s": settings.time_step,
        "rows": rows,
    }
