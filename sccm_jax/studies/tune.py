"""Gradient-based tension tuning (`sccm tune --study configs/studies/tune_*.toml`).

Three objectives, each minimized by projected Adam (`sccm_jax.sim.optim.adam`, gradients by
autodiff through the model) and, side by side, by a `vmap` random search with the same number
of model evaluations (`optim.random_search`):

* ``stiffness`` (a): the driving tensions F [N] (uniform, per segment or per cable) at a fixed
  configuration, for a target or maximal directional end stiffness ``k_u = 1 / (u^T C_tt u)``
  [N/m] or stiffness factor log sigma (Eq. 26, Sec. 5.2);
* ``frequency`` (b): the tensions for a fundamental frequency f1 (Eq. 36) inside or outside a
  band [Hz];
* ``slit`` (c): the driving pretension [N] and two motor-profile parameters (a two-impulse input
  shaper, `slit.shaped_motor`: fraction [-] and delay [s]) for the smallest oscillation of the
  slit crossing, through the full dynamics (`slit.crossing_sample`).

Constraints: box bounds on every variable (projection); for (a) and (b) a buckling margin m:
the tensions scaled by (1 + m) must keep K_theta positive definite, i.e. the critical scale
s(F) of `stiffness.critical_tension` (direction F) satisfies ``g = 1 - (1 + m) / s >= 0``,
enforced by a log barrier ``-w log g``. For (a) and (b) a tension cost ``c * mean(F) / F_max``
picks the least tension among equally good solutions (set c = 0 to drop it). The penalties of
(b) are ``((distance of f1 outside the band) / band width)^2`` ("inside") or ``((depth of f1
inside the band) / band width)^2`` ("outside").

The study file and its loader (`TuneStudy`, `load_study`): `studies/tune_study.py`, re-exported.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import joint_angles
from sccm_jax.model.modal import natural_frequencies
from sccm_jax.model.stiffness import critical_tension, directional_stiffness, end_stiffness
from sccm_jax.sim.optim import adam, log_barrier, random_search
from sccm_jax.studies.base import describe, number_text
from sccm_jax.studies.slit import (
    Crossing,
    crossing_sample,
    load_scenario,
    prepare_crossing,
    shaped_motor,
)
from sccm_jax.studies.tune_study import (  # noqa: F401 (re-exported: the study file, its loader)
    OBJECTIVES,
    PATTERNS,
    SLIT_MEASURES,
    SLIT_VARIABLES,
    TuneStudy,
    load_study,
    study_from_dict,
)

# ------------------------------------------------------------------------------------------
# Objectives: x (variables) -> scalar, pure jnp
# ------------------------------------------------------------------------------------------


def cable_tensions(arm: Arm, pattern: str, x: jax.Array) -> jax.Array:
    """(W,) driving tensions [N] from the variables: one value, one per segment or per cable."""
    if pattern == "uniform":
        return jnp.broadcast_to(x[0], (arm.n_cables,))
    if pattern == "per_segment":
        return x[jnp.asarray(arm.cable_segment)]
    return x


def buckling_margin(arm: Arm, theta: jax.Array, tension: jax.Array, margin) -> jax.Array:
    """``g = 1 - (1 + margin) / s`` with s the critical scale of the tension pattern
    (`stiffness.critical_tension`): g > 0 iff K_theta stays positive definite up to
    (1 + margin) F; g = 1 when tension never buckles the arm in this pattern."""
    return 1.0 - (1.0 + margin) / critical_tension(arm, theta, tension)


def static_terms(study: TuneStudy, arm: Arm, x: jax.Array) -> dict:
    """The quantities of objectives (a) and (b) at variables x (pure)."""
    opt = dict(study.options)
    theta = joint_angles(arm, jnp.asarray(opt["segment_angles"]))
    tension = cable_tensions(arm, opt["pattern"], x)
    out = {
        "tension": tension,
        "buckling_margin": buckling_margin(arm, theta, tension, opt["buckling_margin"]),
    }
    if study.objective == "stiffness":
        es = end_stiffness(arm, theta, tension)
        if opt["measure"] == "directional":
            out["stiffness"] = directional_stiffness(es.compliance, jnp.asarray(opt["direction"]))
        else:
            out["stiffness"] = es.log_sigma
    else:
        out["fundamental_hz"] = natural_frequencies(arm, theta, tension, tool=opt["tool"])[0]
    return out


def static_objective(study: TuneStudy, arm: Arm, x: jax.Array) -> jax.Array:
    """Objective (a) or (b) plus the tension cost and the buckling barrier (module docstring)."""
    opt = dict(study.options)
    terms = static_terms(study, arm, x)
    if study.objective == "stiffness":
        value = terms["stiffness"]
        log_value = jnp.log(value) if opt["measure"] == "directional" else value
        if opt["goal"] == "maximize":
            main = -log_value
        else:
            target = opt["target"]
            main = (
                log_value - (np.log(target) if opt["measure"] == "directional" else target)
            ) ** 2
    else:
        lo, hi = opt["band"]
        f1 = terms["fundamental_hz"]
        if opt["mode"] == "inside":
            miss = jnp.maximum(lo - f1, 0.0) + jnp.maximum(f1 - hi, 0.0)
        else:
            miss = jnp.maximum(jnp.minimum(f1 - lo, hi - f1), 0.0)
        main = (miss / (hi - lo)) ** 2
    cost = opt["tension_cost"] * jnp.mean(terms["tension"]) / max(study.upper)
    barrier = log_barrier(terms["buckling_margin"][None], opt["barrier_weight"])
    return main + cost + barrier


@dataclasses.dataclass(frozen=True)
class SlitProblem:
    """Objective (c): the crossing planned on the nominal arm and the rollout settings."""

    crossing: Crossing
    settings: object
    measure: str


def slit_problem(study: TuneStudy, arm: Arm) -> SlitProblem:
    opt = dict(study.options)
    scenario = load_scenario(opt["scenario"], quick=opt["quick"])
    return SlitProblem(prepare_crossing(arm, scenario), scenario.settings, opt["measure"])


def slit_metrics(problem: SlitProblem, arm: Arm, x: jax.Array):
    """`slit.CrossingMetrics` with pretension x[0] [N] and the input shaper (x[1], x[2] [s])."""
    arm = arm.replace(cable_pretension=jnp.broadcast_to(x[0], arm.cable_pretension.shape))
    motor = shaped_motor(problem.crossing, x[1], x[2])
    return crossing_sample(arm, problem.crossing, problem.settings, motor)


def slit_objective(problem: SlitProblem, arm: Arm, x: jax.Array) -> jax.Array:
    """Objective (c): the chosen oscillation measure [m]; inf if the rollout diverged."""
    m = slit_metrics(problem, arm, x)
    return jnp.where(m.failure == 0, getattr(m, problem.measure), jnp.inf)


# ------------------------------------------------------------------------------------------
# Running a study
# ------------------------------------------------------------------------------------------


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - t0


def optimize(study: TuneStudy, arm: Arm, objective, warm: bool | None = None) -> dict:
    """Adam and the random search on `objective(x)`, each with steps + 1 model evaluations.

    Wall times include compilation; with `warm` (default: static objectives only, a rollout
    objective is timed once) ``seconds_warm`` reruns the compiled programs.
    """
    lower, upper = np.asarray(study.lower), np.asarray(study.upper)
    x0 = jnp.asarray(study.initial)
    evaluations = study.steps + 1

    def run_adam(x_start):
        return adam(
            objective,
            x_start,
            steps=study.steps,
            learning_rate=study.learning_rate,
            b2=study.beta2,
            lower=lower,
            upper=upper,
        )

    def run_search(key):
        return random_search(objective, lower, upper, evaluations, key)

    adam_jit, search_jit = jax.jit(run_adam), jax.jit(run_search)
    key = jax.random.PRNGKey(study.seed)
    res_a, t_a = _timed(adam_jit, x0)
    res_s, t_s = _timed(search_jit, key)
    out = {"adam": res_a, "search": res_s, "seconds": (t_a, t_s), "evaluations": evaluations}
    if study.objective != "slit" if warm is None else warm:
        _, w_a = _timed(adam_jit, x0)
        _, w_s = _timed(search_jit, key)
        out["seconds_warm"] = (w_a, w_s)
    return out


def _static_constraints(study: TuneStudy, arm: Arm, x: np.ndarray) -> dict:
    terms = jax.tree.map(np.asarray, static_terms(study, arm, jnp.asarray(x)))
    opt = dict(study.options)
    lo, hi = np.asarray(study.lower), np.asarray(study.upper)
    tol = 1e-6 * (hi - lo)
    out = {
        "tension_bounds_n": [float(lo.min()), float(hi.max())],
        "at_lower_bound": [
            n for n, v, b in zip(study.variable_names, x, lo, strict=True) if v <= b + tol[0]
        ],
        "at_upper_bound": [
            n for n, v, b in zip(study.variable_names, x, hi, strict=True) if v >= b - tol[0]
        ],
        "buckling_margin_required": opt["buckling_margin"],
        "buckling_g": float(terms["buckling_margin"]),
        "buckling_ok": bool(terms["buckling_margin"] > 0),
    }
    if study.objective == "stiffness":
        out["stiffness"] = float(terms["stiffness"])
        out["stiffness_unit"] = "N/m" if opt["measure"] == "directional" else "log sigma"
        if opt["goal"] == "target":
            out["target"] = opt["target"]
    else:
        f1 = float(terms["fundamental_hz"])
        lo_b, hi_b = opt["band"]
        inside = lo_b <= f1 <= hi_b
        out |= {
            "fundamental_hz": f1,
            "band_hz": [lo_b, hi_b],
            "mode": opt["mode"],
            "band_ok": inside if opt["mode"] == "inside" else not inside,
        }
    return out


def _slit_constraints(problem: SlitProblem, arm: Arm, study: TuneStudy, x: np.ndarray) -> dict:
    m = jax.tree.map(np.asarray, jax.jit(lambda v: slit_metrics(problem, arm, v))(jnp.asarray(x)))
    lo, hi = np.asarray(study.lower), np.asarray(study.upper)
    return {
        "bounds": {
            n: [float(a), float(b)] for n, a, b in zip(study.variable_names, lo, hi, strict=True)
        },
        "amplitude_m": float(m.amplitude),
        "max_deviation_m": float(m.max_deviation),
        "rms_oscillation_m": float(m.rms_oscillation),
        "min_clearance_m": float(m.min_clearance),
        "contact": bool(m.contact),
        "simulation_ok": bool(m.failure == 0),
    }


def history_figure(study: TuneStudy, res: dict, out_dir: Path) -> Path:
    """Objective history of Adam against the running best of the random search."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure

    ha = np.asarray(res["adam"].history_value)
    hs = np.minimum.accumulate(np.asarray(res["search"].values))
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(np.where(np.isfinite(ha), ha, np.nan), label="Adam (evaluated point)")
    ax.plot(
        np.minimum.accumulate(np.where(np.isfinite(ha), ha, np.inf)),
        "--",
        label="Adam (best so far)",
    )
    ax.plot(np.where(np.isfinite(hs), hs, np.nan), label="random search (best so far)")
    ax.set_xlabel("model evaluation")
    ax.set_ylabel("objective")
    ax.set_title(f"{study.name}: {study.objective}")
    if np.all(ha[np.isfinite(ha)] > 0) and np.all(hs[np.isfinite(hs)] > 0):
        ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    return save_figure(fig, Path(out_dir) / "history.png")


class TuneRun(NamedTuple):
    """`sccm tune` as a `studies.base.CommandStudy` (run by `app.runner.run_command`)."""

    study: TuneStudy
    arm: Arm
    config: str = ""
    command: str = "tune"

    def inputs(self) -> dict:
        from sccm_jax.app import io

        return io.study_inputs(self.study, self.config, self.arm)

    def run(self) -> dict:
        """Adam and the random search on the study's objective, and their constraints."""
        from sccm_jax.errors import InputError

        study, arm = self.study, self.arm
        if study.objective == "slit":
            problem = slit_problem(study, arm)

            def objective(x):
                return slit_objective(problem, arm, x)
        else:
            problem = None

            def objective(x):
                return static_objective(study, arm, x)

        f0 = float(jax.jit(objective)(jnp.asarray(study.initial)))
        if not np.isfinite(f0):
            raise InputError(
                "initial",
                f"the objective is not finite at the initial point {study.initial} "
                "(buckled or diverged): start from a feasible point",
            )
        res = optimize(study, arm, objective)
        x_a, x_s = np.asarray(res["adam"].x), np.asarray(res["search"].x)
        if problem is None:
            cons = {
                "adam": _static_constraints(study, arm, x_a),
                "random_search": _static_constraints(study, arm, x_s),
            }
        else:
            cons = {
                "adam": _slit_constraints(problem, arm, study, x_a),
                "random_search": _slit_constraints(problem, arm, study, x_s),
            }
        return res | {"initial_objective": f0, "constraints": cons}

    def summarize(self, res: dict, seconds: float) -> dict:
        study = self.study
        x_a, x_s = np.asarray(res["adam"].x), np.asarray(res["search"].x)
        warm = res.get("seconds_warm", (None, None))
        return {
            "objective_name": study.objective,
            "evaluations": res["evaluations"],
            "initial_objective": res["initial_objective"],
            "adam": {
                "x": dict(zip(study.variable_names, x_a.tolist(), strict=True)),
                "objective": float(res["adam"].value),
                "seconds": res["seconds"][0],
                "seconds_warm": warm[0],
                "rejected_steps": int(np.sum(~np.asarray(res["adam"].history_accepted))),
            },
            "random_search": {
                "x": dict(zip(study.variable_names, x_s.tolist(), strict=True)),
                "objective": float(res["search"].value),
                "seconds": res["seconds"][1],
                "seconds_warm": warm[1],
                "infeasible_points": int(np.sum(~np.isfinite(np.asarray(res["search"].values)))),
            },
            "constraints": res["constraints"],
        }

    def figures(self, res: dict, out_dir: Path) -> list[str]:
        """history.npz (every evaluated point of both optimizers) and history.png."""
        from sccm_jax.app import io

        out_dir = Path(out_dir)
        io.write_npz(
            out_dir / "history.npz",
            variable_names=np.asarray(self.study.variable_names),
            adam_x=res["adam"].history_x,
            adam_value=res["adam"].history_value,
            adam_accepted=res["adam"].history_accepted,
            adam_grad_norm=res["adam"].history_grad_norm,
            search_x=res["search"].points,
            search_value=res["search"].values,
        )
        fig = history_figure(self.study, res, out_dir)
        return ["history.npz", Path(fig).name]

    def lines(self, res: dict) -> list[str]:
        """What `sccm tune` prints."""
        a, r = res["adam"], res["random_search"]
        study = self.study
        out = [
            f"study {study.name} ({study.objective}): {res['evaluations']} model evaluations each"
        ]
        out.append(f"  adam:          objective {a['objective']:.6g} in {a['seconds']:.1f} s")
        out.append(f"  random search: objective {r['objective']:.6g} in {r['seconds']:.1f} s")
        for name, label in (("adam", "adam"), ("random_search", "random search")):
            x = ", ".join(f"{k} = {number_text(v)}" for k, v in res[name]["x"].items())
            out.append(f"  {label} result: {x}")
            out.append(f"    {describe(res['constraints'][name])}")
        return out
