"""The fit of `sccm identify` and its diagnosis (the method: `studies/identify.py`).

`identify`: projected Adam in the log parameters from the best admissible start (config values
or random samples), the trend pushes per target, and dr/dx at the fit (`residual_jacobian`).
`summarize`: JSON-ready numbers (fitted values against their bounds, residual per target,
trends, the least-determined parameter combination) and the `conclusions` they support.
"""

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import ConfigError
from sccm_jax.model.arm import Arm
from sccm_jax.sim.optim import adam, random_search
from sccm_jax.studies.identify_model import evaluate, objective_of
from sccm_jax.studies.identify_problem import PARAMETERS, PRETENSION, Parameter, Problem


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
