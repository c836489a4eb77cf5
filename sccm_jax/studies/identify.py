"""Parameter identification (`sccm identify`): fit arm values the paper does not state to targets.

Given parameters p_k (arm leaves such as the disc offset d, the driving-cable area and free
length, the pretensions, the linkage damping) with bounds ``lower_k <= p_k <= upper_k``, fit them
in log coordinates ``x_k = ln p_k`` by projected Adam (`sccm_jax.sim.optim.adam`) on

    J(x) = 1/2 sum_t w_t mean_i r_ti(x)^2

over the targets t of a TOML file (`load_problem`), with dimensionless residuals:

* ``end_stiffness`` (K_e of Eq. 26 at a configuration and a tension):
  ``r_ij = (K_ij - T_ij) / sqrt(T_ii T_jj)`` over the chosen entries (relative error on the
  diagonal; off the diagonal normalised like a correlation, so mixed units do not matter);
* ``stiffness_factor_ratio`` (Sec. 5.2, Table 3): ``r = ln(sigma(F) / sigma(F_ref)) - ln T``,
  sigma = det K_e;
* ``frequency`` (Eq. 36, Fig. 9): ``r = ln f_n(F) - ln T`` for mode order n.

A parameter set is *physically admissible* when it lies inside the bounds and K_theta is positive
definite at every target (the arm has not buckled under its cable tension, so K_e and the
frequencies exist); elsewhere J = +inf and Adam rejects the step. The fit starts from the
config's values (or ``initial``), or from the best of ``random_samples`` points drawn uniformly
in the log box when that is better or the start is not admissible (evaluated one after another
with the one compiled evaluation: batched LAPACK under vmap can deadlock jaxlib on 2 CPUs).

Trend check: for every per-tension target, the change of the model quantity from the lowest to
the highest target tension, ``g = ln q(F_max) - ln q(F_min)``, is pushed as far as it goes in the
target's direction over the admissible box (Adam again, from the fit; the random samples count
too) and compared to the target's change: this says whether ANY admissible parameter set found
reproduces the trend (e.g. the paper's stiffening with tension), not only the best least-squares
compromise. Identifiability: dr/dx at the fit by central differences, its singular values, and a
parameter whose column is exactly zero affects no target (it keeps its initial value).

Modules: the problem file `identify_problem`, the model of the targets `identify_model`, the fit
and its numbers `identify_fit`; this one draws the figures, is the `sccm identify` command study
and the report's study, and re-exports the others' public names.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sccm_jax.app import io, plots
from sccm_jax.model.arm import Arm
from sccm_jax.studies import paper
from sccm_jax.studies.identify_fit import (
    conclusions,
    identify,
    least_determined,
    residual_jacobian,
    summarize,
    weighted_residuals,
)
from sccm_jax.studies.identify_model import (
    Pose,
    evaluate,
    model_growth,
    objective_of,
    pose,
    target_model,
    target_residuals,
    with_parameters,
)
from sccm_jax.studies.identify_problem import (
    PAPER_TARGETS,
    PARAMETERS,
    PRETENSION,
    Problem,
    load_problem,
)

# the model (identify_model), the fit (identify_fit) and the loader (identify_problem) are
# re-exported here: `sccm_jax.studies.identify` is the documented entry point
__all__ = [
    "PAPER_TARGETS",
    "PARAMETERS",
    "IdentifyStudy",
    "Pose",
    "conclusions",
    "evaluate",
    "figures",
    "identify",
    "least_determined",
    "load_problem",
    "model_growth",
    "objective_of",
    "pose",
    "problem_inputs",
    "reproduce",
    "residual_jacobian",
    "summarize",
    "target_model",
    "target_residuals",
    "weighted_residuals",
    "with_parameters",
]

# ------------------------------------------------------------------------------------------
# Figures and the command study
# ------------------------------------------------------------------------------------------


def figures(problem: Problem, out: dict, out_dir: Path) -> list[Path]:
    """Fit history (objective, parameters in their log box) and residuals before / after."""
    hist = out["history"]
    steps = np.arange(hist.history_value.shape[0])
    value = np.where(np.isfinite(hist.history_value), hist.history_value, np.nan)
    lo, hi = problem.lower, problem.upper
    pos = (np.asarray(hist.history_x) - lo) / (hi - lo)
    names = [p.name for p in problem.parameters]
    paths = [
        plots.lines(
            steps,
            {"objective J (evaluated point)": value},
            out_dir / "fit_objective.png",
            f"{problem.name}: Adam on J = 1/2 sum w mean r^2 (rejected steps are gaps)",
            "model evaluation",
            "J",
            logy=bool(np.nanmin(value) > 0),
        ),
        plots.lines(
            steps,
            {n: pos[:, k] for k, n in enumerate(names)},
            out_dir / "fit_parameters.png",
            f"{problem.name}: parameters in their bounds, (ln p - ln lower) / ln(upper / lower)",
            "model evaluation",
            "position in the log box [0, 1]",
        ),
    ]
    r0 = np.concatenate([np.ravel(r) for r in out["initial"]["residuals"]])
    r1 = np.concatenate([np.ravel(r) for r in out["fitted"]["residuals"]])
    paths.append(
        plots.grouped_bars(
            {"initial (no bar: not admissible there)": r0, "fitted": r1},
            out_dir / "residuals.png",
            f"{problem.name}: residuals in target order ("
            + ", ".join(
                f"{t.name}: {np.size(r)}"
                for t, r in zip(problem.targets, out["fitted"]["residuals"], strict=True)
            )
            + ")",
            "residual index",
            "dimensionless residual",
        )
    )
    return paths


def problem_inputs(problem: Problem) -> dict:
    """The problem as JSON-ready inputs (for summary.json)."""
    return {
        "source": problem.source,
        "name": problem.name,
        "description": problem.description,
        "steps": problem.steps,
        "learning_rate": problem.learning_rate,
        "random_samples": problem.random_samples,
        "seed": problem.seed,
        "parameters": [dataclasses.asdict(p) for p in problem.parameters],
        "targets": [
            dataclasses.asdict(t)
            | {"tensions": [PRETENSION if f is None else f for f in t.tensions]}
            for t in problem.targets
        ],
    }


class IdentifyStudy(NamedTuple):
    """`sccm identify` as a `studies.base.CommandStudy` (run by `app.runner.run_command`)."""

    arm: Arm
    problem: Problem
    config: str = ""
    command: str = "identify"

    def inputs(self) -> dict:
        return {"config": self.config, "arm": self.arm.name, **problem_inputs(self.problem)}

    def run(self) -> dict:
        return identify(self.arm, self.problem)

    def summarize(self, out: dict, seconds: float) -> dict:
        return summarize(self.problem, out)

    def figures(self, out: dict, out_dir: Path) -> list[str]:
        """fit_objective.png, residuals.png, ... and history.csv (one row per evaluation)."""
        out_dir, problem, hist = Path(out_dir), self.problem, out["history"]
        io.write_csv(
            out_dir / "history.csv",
            ["evaluation", "objective", "accepted"] + [p.name for p in problem.parameters],
            np.column_stack(
                [
                    np.arange(hist.history_value.shape[0]),
                    np.asarray(hist.history_value),
                    np.asarray(hist.history_accepted),
                    np.exp(np.asarray(hist.history_x)),
                ]
            ),
        )
        return [str(p) for p in figures(problem, out, out_dir)] + [str(out_dir / "history.csv")]

    def lines(self, res: dict) -> list[str]:
        """What `sccm identify` prints."""
        out = [
            f"{self.problem.name}: objective {res['objective_initial']:.4g} -> "
            f"{res['objective_fitted']:.4g} in {res['seconds']:.1f} s ({res['start_from']})"
        ]
        for name, p in res["parameters"].items():
            value = "no effect on the targets" if p["fitted"] is None else f"{p['fitted']:.4g}"
            bound = f" (at the {p['at_bound']} bound)" if p["at_bound"] else ""
            out.append(
                f"  {name} [{p['unit']}]: {value}{bound}, bounds [{p['lower']:g}, {p['upper']:g}]"
            )
        for name, t in res["targets"].items():
            out.append(f"  target {name}: rms residual {t['fitted_rms_residual']:.3g}")
        return out + [f"  {line}" for line in res["conclusions"]]


# ------------------------------------------------------------------------------------------
# `sccm reproduce` study
# ------------------------------------------------------------------------------------------

_SOFTENING = (
    "the exact active stiffness sum_y F_y H_y softens: d^2 l / dt^2 = -d/2 < 0 on every "
    "crossing at theta = 0 for any d > 0, so tension lowers K_theta; the paper reports a rise"
)


def _paper_rows(problem: Problem, res: dict) -> list[dict]:
    """One row per paper number the fit targets, plus the fitted values and the trend verdicts."""
    rows = []
    for p in res["parameters"].values():
        if p["fitted"] is None:
            value, cause = f"{p['value_used']:.4g} (unchanged)", "enters none of the targets"
        else:
            at = f", at the {p['at_bound']} bound" if p["at_bound"] else ""
            value = f"{p['fitted']:.4g} in [{p['lower']:g}, {p['upper']:g}]{at}"
            cause = "best admissible least-squares compromise of Eq. 35, Table 3 and Fig. 9"
        row = {"quantity": f"fitted {p['meaning']} [{p['unit']}]", "paper": "not stated"}
        rows.append(row | {"model": value, "difference": "", "cause": cause})
    for t in problem.targets:
        r = res["targets"][t.name]
        model = np.asarray(r["fitted_model"])
        if t.kind == "end_stiffness":
            rows += [
                {
                    "quantity": f"K_e[{i + 1},{i + 1}] at the best fit (Eq. 35)",
                    "paper": f"{t.values[i, i]:.1f}",
                    "model": f"{model[i, i]:.1f}",
                    "difference": f"x{model[i, i] / t.values[i, i]:.2f}",
                    "cause": "compromise with Table 3 / Fig. 9 on the same parameters; Eq. 35's "
                    "zero pattern cannot hold for the bent arm (see fig7)",
                }
                for i in range(6)
            ]
            continue
        if t.is_ratio:
            label = f"sigma({{:g}} N) / sigma({t.reference_tension:g} N)"
        else:
            label = f"order-{t.order} frequency at {{:g}} N [Hz]"
        for f, target, value in zip(t.tensions, t.values, model, strict=True):
            rows.append(
                {
                    "quantity": label.format(f) + " at the best admissible fit",
                    "paper": f"{target:g}",
                    "model": f"{value:.3g}",
                    "difference": f"x{value / target:.3g}",
                    "cause": "tension softens the exact model (see the change row below)"
                    if not r["trend"]["direction_reproduced"]
                    else "",
                }
            )
        tr = r["trend"]
        f_lo, f_hi = min(t.trend_levels(t.values)[0]), max(t.trend_levels(t.values)[0])
        rows.append(
            {
                "quantity": f"{t.name}: change {f_lo:g} N -> {f_hi:g} N, the furthest any "
                "admissible parameter set reaches",
                "paper": f"x{math.exp(tr['target_growth_ln']):.3g}",
                "model": f"x{math.exp(tr['extreme_admissible_growth_ln']):.3g}",
                "difference": "reproduced"
                if tr["reproduced"]
                else ("direction only" if tr["direction_reproduced"] else "opposite direction"),
                "cause": "" if tr["direction_reproduced"] else _SOFTENING,
            }
        )
    return rows


def reproduce(arm: Arm, out_dir, quick: bool) -> dict:
    """`sccm reproduce` study: identification on the paper's targets (PAPER_TARGETS).

    On an arm without the paper's 5 segments the targets use the leading segments of Eq. 33
    (`paper.configuration_eq33`, as the other paper studies do); the comparison with the paper is
    then a pipeline check only.
    """
    out_dir = Path(out_dir)
    reduced = arm.n_segments != paper.CONFIGURATION_EQ33_DEG.shape[0]
    problem = load_problem(PAPER_TARGETS, arm, quick=quick, reduced_eq33=reduced)
    from sccm_jax.app.runner import run_command

    res = run_command(IdentifyStudy(arm, problem), out_dir).numbers
    notes = [
        f"{PAPER_TARGETS} ({'quick' if quick else 'full'}: {problem.steps} Adam steps, "
        f"{problem.random_samples} random samples; {res['seconds']:.0f} s). Objective J = 1/2 "
        f"sum mean r^2: {res['objective_initial']:.4g} at the config's values (inf: buckled at a "
        f"target tension) -> {res['objective_fitted']:.4g}, started from the "
        f"{res['start_from']}. Admissible: within the bounds and K_theta positive definite at "
        "every target tension. Full numbers: identify/summary.json.",
        *res["conclusions"],
    ]
    if reduced:
        notes.insert(
            0,
            f"Reduced arm ({arm.n_segments} segments): the paper's targets belong to the "
            "5-segment arm; they use the leading segments of Eq. 33, so these rows only check the "
            "pipeline.",
        )
    figs = [f for f in res["files"] if f.endswith(".png")]
    return {"rows": _paper_rows(problem, res), "figures": figs, "notes": notes}
