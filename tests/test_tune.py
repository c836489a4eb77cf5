"""Gradient-based tension tuning (sccm_jax.studies.tune): known optimum, gradients, CLI."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tomli_w
from conftest import small_dict
from scipy.optimize import brentq

import sccm_jax as sj
from sccm_jax.app.cli import main
from sccm_jax.errors import ConfigError
from sccm_jax.model.stiffness import directional_stiffness, end_stiffness
from sccm_jax.studies import tune as T

CONFIG_DEG = [[10.0, 5.0], [-8.0, 3.0]]


@pytest.fixture(scope="module")
def arm():
    return sj.arm_from_dict(small_dict(2, 2), source="small2x2")


def _study(objective="stiffness", pattern="uniform", **extra):
    d = {
        "name": f"t_{objective}",
        "objective": objective,
        "steps": 200,
        "learning_rate": 0.1,
        "configuration": {"segment_angles_deg": CONFIG_DEG},
        "tension": {
            "pattern": pattern,
            "lower_n": 0.0,
            "upper_n": 1000.0,
            "initial_n": 30.0,
            "buckling_margin": 0.5,
            "barrier_weight": 1e-10,
            "tension_cost": 0.0,
        },
        "stiffness": {
            "measure": "directional",
            "goal": "target",
            "direction": [1.0, 0.0, 0.0],
            "target_n_per_m": 1940.0,
        },
        "frequency": {"band_hz": [19.5, 19.6], "mode": "inside"},
    }
    d.pop("frequency" if objective == "stiffness" else "stiffness")
    for k, v in extra.items():
        d[k] = v
    return d


def test_target_stiffness_found(arm):
    """One uniform tension, a target k_x: the optimum is the root of k_x(F) = target, found here
    independently by bracketing (k_x decreases with tension in this model)."""
    study = T.study_from_dict(_study(), arm)
    theta = sj.joint_angles(arm, jnp.deg2rad(jnp.asarray(CONFIG_DEG)))

    @jax.jit
    def k_x(f):
        es = end_stiffness(arm, theta, f)
        return directional_stiffness(es.compliance, jnp.array([1.0, 0.0, 0.0]))

    exact = brentq(lambda f: float(k_x(f)) - 1940.0, 0.0, 1000.0, xtol=1e-10)
    res = T.optimize(study, arm, lambda x: T.static_objective(study, arm, x), warm=False)
    assert float(res["adam"].x[0]) == pytest.approx(exact, abs=0.05)
    assert res["evaluations"] == 201 and res["search"].values.shape == (201,)
    assert float(res["adam"].value) < 1e-8


@pytest.mark.parametrize("objective", ["stiffness", "frequency"])
def test_tuning_gradients_match_central_differences(arm, objective):
    study = T.study_from_dict(
        _study(
            objective,
            pattern="per_cable",
            tension={
                **_study()["tension"],
                "pattern": "per_cable",
                "barrier_weight": 1e-3,
                "tension_cost": 1e-2,
            },
        ),
        arm,
    )

    @jax.jit
    def f(x):
        return T.static_objective(study, arm, x)

    x = jnp.asarray(np.random.default_rng(3).uniform(20.0, 300.0, arm.n_cables))
    grad = np.asarray(jax.grad(f)(x))
    h = 1e-3
    fd = np.array([(f(x.at[i].add(h)) - f(x.at[i].add(-h))) / (2 * h) for i in range(x.size)])
    assert np.all(np.isfinite(grad))
    assert grad == pytest.approx(fd, rel=1e-5, abs=1e-12 * np.abs(fd).max())


def test_bad_study_names_key(arm):
    with pytest.raises(ConfigError, match=r"tension\.initial_n.*must lie in"):
        T.study_from_dict(_study(tension={**_study()["tension"], "initial_n": 2000.0}), arm)
    with pytest.raises(ConfigError, match=r"objective.*must be one of"):
        T.study_from_dict(_study(objective="stiffness") | {"objective": "speed"}, arm)
    with pytest.raises(ConfigError, match=r"configuration\.segment_angles_deg.*eq33 needs 5"):
        T.study_from_dict(_study(configuration={"segment_angles_deg": "eq33"}), arm)


def test_cli_tune_writes_history_and_constraints(tmp_path, arm):
    cfg = tmp_path / "arm.toml"
    cfg.write_text(tomli_w.dumps(small_dict(2, 2)))
    study = tmp_path / "study.toml"
    d = _study("frequency", pattern="per_segment")
    d["tension"] |= {"barrier_weight": 1e-4, "tension_cost": 1e-3}
    study.write_text(tomli_w.dumps(d))
    out = tmp_path / "out"
    rc = main(
        ["tune", "--config", str(cfg), "--study", str(study), "--steps", "40", "--out", str(out)]
    )
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    res = summary["results"]
    assert res["evaluations"] == 41
    assert res["adam"]["objective"] <= res["initial_objective"]
    cons = res["constraints"]["adam"]
    assert cons["buckling_ok"] and "fundamental_hz" in cons
    assert summary["inputs"]["seed"] == 0 and "jax" in summary["versions"]
    hist = np.load(out / "history.npz")
    assert hist["adam_value"].shape == (41,) and hist["search_value"].shape == (41,)
    assert (out / "history.png").exists()
