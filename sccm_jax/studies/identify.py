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
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.app import io, plots
from sccm_jax.errors import ConfigError
from sccm_jax.model.arm import Arm
from sccm_jax.model.chain import mass_matrix
from sccm_jax.model.kinematics import end_jacobian, joint_angles
from sccm_jax.model.modal import generalized_eigh
from sccm_jax.model.stiffness import end_stiffness_matrix, joint_stiffness_parts
from sccm_jax.sim.optim import adam, random_search
from sccm_jax.studies import paper
from sccm_jax.studies.identify_problem import (
    PAPER_TARGETS,
    PARAMETERS,
    PRETENSION,
    Parameter,
    Problem,
    Target,
    load_problem,
)

# ------------------------------------------------------------------------------------------
# The model of the targets
# ------------------------------------------------------------------------------------------


def with_parameters(arm: Arm, problem: Problem, values: jax.Array) -> Arm:
    """The arm with each identified leaf set (every entry) to its value in `values` (K,) [SI]."""
    changes = {
        p.name: jnp.broadcast_to(values[k], jnp.shape(getattr(arm, p.name))).astype(jnp.float64)
        for k, p in enumerate(problem.parameters)
    }
    return arm.replace(**changes)


class Pose(NamedTuple):
    """What the targets at one configuration share: theta (2N,), the end Jacobian (6, 2N), the
    passive joint stiffness and the active one per newton of uniform tension [N m/rad (/N)]."""

    theta: jax.Array
    jacobian: jax.Array
    passive: jax.Array
    active_per_newton: jax.Array


def pose(arm: Arm, configuration_deg: np.ndarray) -> Pose:
    """`Pose` at segment angles (S, 2) [deg] (the active part is linear in the tensions)."""
    theta = joint_angles(arm, jnp.deg2rad(configuration_deg))
    parts = joint_stiffness_parts(arm, theta, 1.0)
    return Pose(theta, end_jacobian(arm, theta), parts.passive, parts.active)


def target_model(arm: Arm, target: Target, at: Pose | None = None) -> tuple[jax.Array, jax.Array]:
    """(model quantity, admissible) of one target: K_e (6, 6) [N/m | N/rad | N m/rad], the
    ratios sigma(F) / sigma(F_ref) (T,) or the frequencies f_n (T,) [Hz]; admissible is False
    where K_theta is not positive definite at one of the target's tensions (buckled arm).
    `at`: the target's `pose`, when already computed.
    """
    at = pose(arm, target.configuration_deg) if at is None else at

    def k_theta(f):
        if f is None:  # the arm's own (possibly per-cable) pretension
            return at.passive + joint_stiffness_parts(arm, at.theta, arm.cable_pretension).active
        return at.passive + f * at.active_per_newton

    if target.kind == "end_stiffness":
        k_e, _, comp = end_stiffness_matrix(at.jacobian, k_theta(target.tensions[0]))
        return k_e, comp.positive_definite
    if target.is_ratio:
        levels = (target.reference_tension, *target.tensions)
        out = [end_stiffness_matrix(at.jacobian, k_theta(f)) for f in levels]
        log_sigma = jnp.stack([o[1] for o in out])
        ok = jnp.all(jnp.stack([o[2].positive_definite for o in out]))
        return jnp.exp(log_sigma[1:] - log_sigma[0]), ok
    m = mass_matrix(arm, at.theta, tool=target.tool)
    lam = jnp.stack([generalized_eigh(k_theta(f), m)[0] for f in target.tensions])
    stable = lam[:, 0] > 0  # per tension; NaN frequencies where buckled
    safe = jnp.where(stable, lam[:, target.order - 1], 1.0)
    return jnp.where(stable, jnp.sqrt(safe) / (2 * jnp.pi), jnp.nan), jnp.all(stable)


def target_residuals(target: Target, model: jax.Array) -> jax.Array:
    """Dimensionless residuals of one target (module docstring)."""
    if target.kind == "end_stiffness":
        t = jnp.asarray(target.values)
        i, j = target.entries[:, 0], target.entries[:, 1]
        return (model[i, j] - t[i, j]) / jnp.sqrt(t[i, i] * t[j, j])
    return jnp.log(model) - jnp.log(jnp.asarray(target.values))


def model_growth(target: Target, model: jax.Array) -> jax.Array:
    """ln q(F_max) - ln q(F_min) of the model quantities of a trend target."""
    f, v = target.trend_levels(model)
    return jnp.log(v[int(np.argmax(f))]) - jnp.log(v[int(np.argmin(f))])


def evaluate(arm: Arm, problem: Problem, x: jax.Array) -> dict:
    """Everything at log-parameters x (K,): models, residuals, growths, admissible, objective."""
    fitted = with_parameters(arm, problem, jnp.exp(x))
    poses: dict[bytes, Pose] = {}
    for t in problem.targets:  # one pose per distinct configuration
        key = t.configuration_deg.tobytes()
        if key not in poses:
            poses[key] = pose(fitted, t.configuration_deg)
    models, oks = zip(
        *(target_model(fitted, t, poses[t.configuration_deg.tobytes()]) for t in problem.targets),
        strict=True,
    )
    res = [target_residuals(t, m) for t, m in zip(problem.targets, models, strict=True)]
    growth = [model_growth(t, m) for t, m in zip(problem.targets, models, strict=True) if t.trend]
    growth = jnp.stack(growth) if growth else jnp.zeros(0)
    inside = jnp.all((x >= problem.lower - 1e-12) & (x <= problem.upper + 1e-12))
    admissible = jnp.all(jnp.stack(oks)) & inside
    weights = jnp.asarray([t.weight for t in problem.targets])
    misfit = 0.5 * jnp.sum(weights * jnp.stack([jnp.mean(r**2) for r in res]))
    return {
        "models": list(models),
        "residuals": list(res),
        "growth": growth,
        "admissible": admissible,
        "misfit": misfit,
    }


def objective_of(evaluated: dict, misfit_weight, growth_weights) -> jax.Array:
    """``misfit_weight * J - growth_weights . g`` of an `evaluate` result; +inf if inadmissible."""
    value = misfit_weight * evaluated["misfit"] - jnp.sum(growth_weights * evaluated["growth"])
    return jnp.where(evaluated["admissible"] & jnp.isfinite(value), value, jnp.inf)


# ------------------------------------------------------------------------------------------
# Identification
# ------------------------------------------------------------------------------------------


def identify(arm: Arm, problem: Problem) -> dict:
    """Fit the problem's parameters; return the raw numbers (`IdentifyStudy` keeps and draws them).

    Raises ConfigError if neither the start nor any random sample is admissible.
    """
    t0 = time.perf_counter()
    n_trend = sum(t.trend for t in problem.targets)
    lo, hi = jnp.asarray(problem.lower), jnp.asarray(problem.upper)
    x_init = jnp.asarray(problem.initial)
    no_growth = jnp.zeros(n_trend)

    @jax.jit
    def run(x0, misfit_weight, growth_weights):  # one compilation for the fit and the trends
        return adam(
            lambda x: objective_of(evaluate(arm, problem, x), misfit_weight, growth_weights),
            x0,
            steps=problem.steps,
            learning_rate=problem.learning_rate,
            lower=lo,
            upper=hi,
        )

    evaluate_jit = jax.jit(lambda x: evaluate(arm, problem, x))

    def at(x) -> dict:
        e = jax.tree.map(np.asarray, evaluate_jit(x))
        return e | {"objective": float(objective_of(e, 1.0, no_growth))}

    def sample(x):  # objective (the search's value) and the trend growths (its aux)
        e = evaluate(arm, problem, x)
        return objective_of(e, 1.0, no_growth), e["growth"]

    # random search of the log box for the start (sequential: one compiled evaluation)
    key = jax.random.PRNGKey(problem.seed)
    search = random_search(sample, lo, hi, problem.random_samples, key, has_aux=True)
    samples, values = np.asarray(search.points), np.asarray(search.values)
    sample_growth = np.asarray(search.aux)
    initial = at(x_init)
    best = int(np.argmin(values))
    # the best sample's objective by the evaluation of the start and the fit (`at`): the scan
    # of the search compiles it differently (same value to ~1e-13)
    best_value = at(samples[best])["objective"] if np.isfinite(values[best]) else np.inf
    start, start_from = x_init, "initial values"
    if best_value < initial["objective"]:
        start, start_from = jnp.asarray(samples[best]), "best random-search sample"
    if not np.isfinite(min(initial["objective"], best_value)):
        raise ConfigError(
            problem.source,
            "parameters",
            f"no admissible parameter set among the start and {problem.random_samples} random "
            "samples (K_theta not positive definite at some target): widen the bounds",
        )
    # a parameter no target depends on starts at its initial value, not at the random sample's:
    # Adam leaves it there (zero gradient), so history.csv and the report show the same value
    start_jac = residual_jacobian(lambda x: weighted_residuals(problem, at(x)), np.asarray(start))
    start = jnp.where(np.linalg.norm(start_jac, axis=0) == 0.0, x_init, start)
    fit = jax.tree.map(np.asarray, run(start, 1.0, no_growth))
    jac = residual_jacobian(lambda x: weighted_residuals(problem, at(x)), fit.x)
    # a parameter without effect on any target keeps its initial value (checked: J unchanged)
    col = np.linalg.norm(jac, axis=0)
    idle = col == 0.0
    x_fit = np.where(idle, np.asarray(x_init), fit.x)
    if not at(x_fit)["objective"] <= at(fit.x)["objective"]:
        x_fit, idle = fit.x, np.zeros_like(idle)
    trends = {}
    for k, t in enumerate(x for x in problem.targets if x.trend):
        sign = 1.0 if t.target_growth() >= 0 else -1.0  # push the model the target's way
        extreme = run(jnp.asarray(x_fit), 0.0, jnp.zeros(n_trend).at[k].set(sign))
        # the furthest the target's way among Adam's result and the admissible samples
        ok = np.isfinite(values)
        pushed = [-float(extreme.value)] + list(sign * sample_growth[:, k])
        points = [np.asarray(extreme.x)] + list(samples)
        pushed = np.where(np.append(True, ok), pushed, -np.inf)
        i = int(np.argmax(pushed))
        trends[t.name] = {
            "x": points[i],
            "growth": sign * float(pushed[i]),
            "samples_in_target_direction": int(np.sum(pushed[1:] > 0)),
        }
    return {
        "x_initial": np.asarray(x_init),
        "x_fitted": x_fit,
        "idle": idle,
        "start_from": start_from,
        "initial": initial,
        "fitted": at(x_fit),
        "history": fit,
        "random_search": {
            "samples": problem.random_samples,
            "admissible": int(np.sum(np.isfinite(values))),
            "best_objective": float(best_value),
        },
        "trends": trends,
        "jacobian": jac,
        "seconds": time.perf_counter() - t0,
    }


def weighted_residuals(problem: Problem, evaluated: dict) -> np.ndarray:
    """All residuals of an `evaluate` result, each scaled by sqrt(w_t / n_t): J = 1/2 |r|^2."""
    return np.concatenate(
        [
            np.sqrt(t.weight / np.size(r)) * np.ravel(r)
            for t, r in zip(problem.targets, evaluated["residuals"], strict=True)
        ]
    )


def residual_jacobian(residuals, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """dr/dx (R, K) by central differences in the log parameters (exactly zero for a parameter
    no target depends on); a diagnostic, so it reuses the compiled evaluation."""
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = step
        cols.append((residuals(x + e) - residuals(x - e)) / (2 * step))
    return np.stack(cols, axis=1)


def _at_bound(x: float, p: Parameter) -> str:
    width = math.log(p.upper / p.lower)
    if x <= math.log(p.lower) + 1e-3 * width:
        return "lower"
    if x >= math.log(p.upper) - 1e-3 * width:
        return "upper"
    return ""


def summarize(problem: Problem, out: dict) -> dict:
    """JSON-ready results: fitted values with bounds, residual per target, trends, sensitivity."""
    jac = out["jacobian"]
    col = np.linalg.norm(jac, axis=0)
    sv = np.linalg.svd(jac, compute_uv=False)
    params = {}
    for k, p in enumerate(problem.parameters):
        x = float(out["x_fitted"][k])
        idle = bool(out["idle"][k])
        params[p.name] = {
            "unit": p.unit,
            "meaning": PARAMETERS[p.name][1],
            "initial": p.initial,
            "fitted": None if idle else math.exp(x),  # None: no effect on any target
            "value_used": math.exp(x),
            "lower": p.lower,
            "upper": p.upper,
            "at_bound": "" if idle else _at_bound(x, p),
            "sensitivity": float(col[k]),  # |d r / d ln p| at the fit
            "affects_targets": not idle,
        }
    targets = {}
    trend_list = [t for t in problem.targets if t.trend]
    for i, t in enumerate(problem.targets):
        row = {
            "kind": t.kind,
            "source": t.source,
            "tension_n": [PRETENSION if f is None else f for f in t.tensions],
            "target": t.values,
            "initial_model": out["initial"]["models"][i],
            "fitted_model": out["fitted"]["models"][i],
            "initial_residual": out["initial"]["residuals"][i],
            "fitted_residual": out["fitted"]["residuals"][i],
            "fitted_rms_residual": float(np.sqrt(np.mean(out["fitted"]["residuals"][i] ** 2))),
        }
        if t.kind == "end_stiffness":
            row["entries_1based"] = t.entries + 1
        if t.trend:
            k = trend_list.index(t)
            g_max = out["trends"][t.name]["growth"]
            g_t = t.target_growth()
            sign = 1.0 if g_t >= 0 else -1.0
            row["trend"] = {
                "target_growth_ln": g_t,
                "fitted_growth_ln": float(out["fitted"]["growth"][k]),
                "extreme_admissible_growth_ln": g_max,  # furthest the target's way
                "extreme_growth_parameters": dict(
                    zip(
                        [p.name for p in problem.parameters],
                        np.exp(np.asarray(out["trends"][t.name]["x"])),
                        strict=True,
                    )
                ),
                "admissible_samples_in_target_direction": out["trends"][t.name][
                    "samples_in_target_direction"
                ],
                "direction_reproduced": bool(sign * g_max > 0),
                "reproduced": bool(sign * g_max >= sign * g_t),
            }
        targets[t.name] = row
    hist = out["history"]
    return {
        "parameters": params,
        "targets": targets,
        "objective_initial": out["initial"]["objective"],  # inf: start not admissible
        "objective_fitted": out["fitted"]["objective"],
        "initial_admissible": bool(out["initial"]["admissible"]),
        "start_from": out["start_from"],
        "adam_steps": problem.steps,
        "accepted_steps": int(np.sum(hist.history_accepted)),
        "random_search": out["random_search"],
        "singular_values": sv,  # of dr / d ln p at the fit
        "least_determined_combination": least_determined(problem, jac, out["idle"]),
        "seconds": out["seconds"],
        "conclusions": conclusions(targets),
    }


def least_determined(problem: Problem, jac: np.ndarray, idle: np.ndarray) -> dict:
    """Direction in ln p (unit, over the parameters that affect the targets) that changes the
    residuals least: the right singular vector of dr/dx with the smallest singular value."""
    active = [k for k in range(jac.shape[1]) if not idle[k]]
    if not active:
        return {}
    _, sv, vt = np.linalg.svd(jac[:, active], full_matrices=False)
    v = vt[-1] * np.sign(vt[-1][np.argmax(np.abs(vt[-1]))])
    names = [problem.parameters[k].name for k in active]
    return {"singular_value": float(sv[-1]), "direction": dict(zip(names, v, strict=True))}


def conclusions(targets: dict) -> list[str]:
    """One sentence per trend target: can any admissible parameter set reproduce it?"""
    lines = []
    for name, row in targets.items():
        tr = row.get("trend")
        if tr is None:
            continue
        g_t, g_max = tr["target_growth_ln"], tr["extreme_admissible_growth_ln"]
        if tr["reproduced"]:
            verdict = "an admissible parameter set reproduces it"
        elif tr["direction_reproduced"]:
            verdict = "admissible sets give the direction but at most part of the size"
        else:
            verdict = "NO admissible parameter set found gives even its direction"
        lines.append(
            f"{name} ({row['kind']}): target change x{math.exp(g_t):.3g} from the lowest to the "
            f"highest tension; the furthest in that direction any admissible parameter set "
            f"reached is x{math.exp(g_max):.3g}: {verdict}."
        )
    return lines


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
