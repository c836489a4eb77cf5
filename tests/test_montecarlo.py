"""Monte-Carlo robustness of the slit crossing: sampling, chunking, sharding, statistics, CLI.

The crossing runs on a 3-segment x 2-joint arm with a short horizon. Its friction smoothing
``v_s`` is raised from the config's 1e-4 to 1e-3 m/s: at h = 2 ms the config's value makes a
sample's result sensitive to the last bit of its arithmetic (a different vmap width changes the
smallest clearance by ~1e-5 m), which would hide what these tests check (the machinery).
"""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tomli_w
from conftest import small_dict
from test_slit import _scenario_dict

import sccm_jax as sj
from sccm_jax.app.cli import main
from sccm_jax.config.fields import read_toml
from sccm_jax.errors import ConfigError
from sccm_jax.studies import montecarlo as MC
from sccm_jax.studies import slit as S

ROOT = Path(__file__).resolve().parent.parent
N_SAMPLES = 4


def _arm_dict():
    d = small_dict(3, 2)
    d["friction"]["sliding_velocity_scale_m_s"] = 1e-3
    return d


def _study_dict(**changes):
    data, _ = read_toml("configs/studies/slit_mc.toml")
    data |= {"samples": N_SAMPLES, "chunk": 2, "batch": 2, "sensitivity_samples": 2}
    data |= changes
    return data


@pytest.fixture(scope="module")
def case():
    arm = sj.arm_from_dict(_arm_dict(), source="small3x2")
    scenario = S.scenario_from_dict(_scenario_dict())
    study = MC.study_from_dict(_study_dict(), arm)
    return arm, scenario, study, MC.prepare(study, arm, scenario)


@pytest.fixture(scope="module")
def chunked(case):
    arm, _, study, setup = case
    return MC.run_samples(study, setup, N_SAMPLES, chunk=2)


def test_sample_sizes_cost_what_was_asked():
    # 4 samples with the study's batch of 64: a batch of 4, nothing padded
    assert MC.sample_sizes(4, 256, 64, 1) == {
        "samples": 4,
        "samples_computed": 4,
        "batch_requested": 64,
        "batch_used": 4,
    }
    # 5 samples on 4 devices: 2 per device, 3 padding samples computed and dropped
    sizes = MC.sample_sizes(5, 256, 64, 4)
    assert sizes["batch_used"] == 2 and sizes["samples_computed"] == 8
    # large studies keep the requested batch; the last chunk is padded to batch x devices
    assert MC.sample_sizes(1000, 256, 64, 1)["samples_computed"] == 1024


def _group_sum(static, data, indices):
    """A batch-level study: each sample's value and what its group shares (the group's sum)."""
    x = data * indices.astype(float)
    return x, jnp.broadcast_to(jnp.sum(x), x.shape)


def test_map_samples_batched_hands_fn_whole_groups():
    """batched=True: fn gets the (batch,) indices of one group (the Monte-Carlo sensitivities
    compute the group's stop from them); results in sample order, the padded tail dropped."""
    from sccm_jax.batch import map_samples

    values, group = map_samples(_group_sum, 5, 4, jnp.asarray(2.0), batch=2, batched=True)
    np.testing.assert_array_equal(values, 2.0 * np.arange(5))
    # groups {0, 1}, {2, 3}, {4, 5 (padding)}
    np.testing.assert_array_equal(group, [2.0, 2.0, 10.0, 10.0, 18.0])


def test_wilson_interval_known_values():
    assert MC.wilson_interval(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-5)
    assert MC.wilson_interval(5, 10) == pytest.approx((0.23659, 0.76341), abs=1e-5)
    assert MC.wilson_interval(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-5)


def test_draws_depend_on_seed_and_index_only(case):
    arm, _, study, _ = case
    dist = MC.distributions(study)
    idx = jnp.arange(4000)
    draws = jax.vmap(lambda i: MC.draw(dist, arm, i))(idx)
    again = jax.vmap(lambda i: MC.draw(dist, arm, i))(idx[::-1])
    assert np.array_equal(np.asarray(draws.values), np.asarray(again.values)[::-1])
    other = MC.distributions(MC.study_from_dict(_study_dict(seed=1), arm))
    assert not np.allclose(np.asarray(MC.draw(other, arm, 0).values), draws.values[0])
    v = np.asarray(draws.values)
    mu = v[:, MC.PARAMETERS.index("hole_mu")]
    assert mu.min() >= 0.25 and mu.max() <= 0.37
    assert mu.mean() == pytest.approx(0.31, abs=5 * 0.12 / np.sqrt(12 * 4000))
    e = v[:, MC.PARAMETERS.index("cable_modulus")] / 206e9
    assert e.mean() == pytest.approx(1.0, abs=5 * 0.05 / np.sqrt(4000))
    assert e.std() == pytest.approx(0.05, rel=0.05)
    radial = np.asarray(draws.hole_radial)
    assert radial.shape == (4000, arm.n_cables, arm.n_joints)
    assert radial.std() == pytest.approx(5e-5, rel=0.01)


def test_nominal_values_reproduce_the_arm(case):
    arm = case[0]
    zero = MC.Draw(
        jnp.concatenate([MC.nominal_values(arm), jnp.ones(2)]),
        jnp.zeros_like(arm.hole_radius),
        jnp.zeros_like(arm.hole_radius),
        jnp.zeros(arm.n_joints),
    )
    same = MC.perturbed_arm(arm, zero.values, zero)
    for a, b in zip(jax.tree.leaves(arm), jax.tree.leaves(same), strict=True):
        assert np.allclose(np.asarray(a), np.asarray(b), rtol=1e-15, atol=0)


def test_bad_study_names_the_key(case):
    arm = case[0]
    with pytest.raises(ConfigError, match=r"parameters\.speed.*unknown key"):
        MC.study_from_dict(_study_dict(parameters={"speed": {}}), arm)
    bad = {"tool_mass": {"distribution": "normal", "std": 0.5}}
    with pytest.raises(ConfigError, match=r"parameters\.tool_mass\.std.*positive"):
        MC.study_from_dict(_study_dict(parameters=bad), arm)
    with pytest.raises(ConfigError, match=r"link_mass\.low.*factor"):
        bad = {"link_mass": {"distribution": "uniform", "low": 0.9, "high": 1.1}}
        MC.study_from_dict(_study_dict(parameters=bad), arm)


def _same(a, b, key):
    # the equilibrium residual is round-off itself (~1e-13 N m): compared absolutely
    atol = 1e-12 if key == "equilibrium_residual" else 1e-15
    return np.allclose(a, b, rtol=1e-12, atol=atol)


def test_chunked_equals_unchunked(case, chunked):
    """Chunks of 2 and one call of 4, both vmap-ing 2 samples at a time: equal to round-off."""
    arm, _, study, setup = case
    whole = MC.run_samples(study, setup, N_SAMPLES, chunk=N_SAMPLES)
    for key, value in chunked.items():
        assert _same(value, whole[key], key), key
    assert np.unique(chunked["min_clearance"]).size == N_SAMPLES  # the samples differ


def test_crossing_samples_are_physical(chunked):
    """Every sample simulates, starts at rest in equilibrium, enters the slit and stays within
    millimetres of the plan on this short arm (the tool lags and oscillates a little)."""
    assert np.all(chunked["failure"] == 0) and np.all(chunked["entered"])
    assert np.all(chunked["equilibrium_residual"] < 1e-8)
    assert np.all(chunked["amplitude"] > 0)
    assert np.all(chunked["amplitude"] <= chunked["max_deviation"])
    assert np.all(chunked["max_deviation"] < 0.01)
    assert np.all(chunked["min_clearance"] < 0.0035 + 1e-3)  # the links start with 3.5 mm


def test_sharded_over_four_host_devices_equals_one_device(case, chunked, tmp_path):
    script = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {str(ROOT / "tests")!r})
        import jax, numpy as np
        import sccm_jax as sj
        from test_montecarlo import _arm_dict, _study_dict, N_SAMPLES
        from test_slit import _scenario_dict
        from sccm_jax.studies import montecarlo as MC, slit as S
        assert len(jax.devices()) == 4, jax.devices()
        arm = sj.arm_from_dict(_arm_dict(), source="small3x2")
        sc = S.scenario_from_dict(_scenario_dict())
        study = MC.study_from_dict(_study_dict(), arm)
        res = MC.run_samples(study, MC.prepare(study, arm, sc), N_SAMPLES, chunk=8)
        np.savez({str(tmp_path / "sharded.npz")!r}, **res)
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    run = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-3000:]
    sharded = np.load(tmp_path / "sharded.npz")
    for key, value in chunked.items():
        assert _same(sharded[key], value, key), key


def test_summary_statistics_and_failed_samples(case):
    arm, _, study, _ = case
    n = 5
    res = {k: np.zeros(n) for k in S.CrossingMetrics._fields}
    res["values"] = np.tile(np.concatenate([np.asarray(MC.nominal_values(arm)), [1, 1]]), (n, 1))
    res["failure"] = np.array([0, 0, 0, 0, 1])
    res["failure_time"] = np.array([np.inf] * 4 + [0.2])
    res["contact"] = np.array([1, 0, 0, 1, 0])
    res["first_contact_body"] = np.array([arm.n_joints, -1, -1, 2, -1])
    res["first_contact_time"] = np.array([0.31, np.inf, np.inf, 0.4, np.inf])
    res["min_clearance"] = np.array([-1e-3, 2e-3, 1e-3, -2e-4, 0.0])
    res["entered"] = np.ones(n)
    grads = np.zeros((2, len(MC.PARAMETERS)))
    grads[:, MC.PARAMETERS.index("pretension")] = [1e-5, 3e-5]
    grads[:, MC.PARAMETERS.index("joint_offset")] = [3e-4, -4e-4]
    out = MC.summarize(study, arm, res, grads)
    assert out["simulated"] == 4 and out["diverged"] == 1 and out["contacts"] == 2
    assert out["p_contact"] == 0.5
    assert out["p_contact_wilson95"] == pytest.approx(list(MC.wilson_interval(2, 4)))
    assert [f["index"] for f in out["failed_samples"]] == [0, 3, 4]
    assert "tool" in out["failed_samples"][0]["failure"]
    assert "non-finite" in out["failed_samples"][2]["failure"]
    assert out["min_clearance_m"]["min"] == -1e-3  # diverged sample left out
    s = out["sensitivities"]
    sigma = (35.0 - 25.0) / np.sqrt(12)  # uniform pretension [25, 35] N
    assert s["pretension"]["one_sigma_effect_m"] == pytest.approx(2e-5 * sigma)
    assert s["joint_offset"]["one_sigma_effect_m"] == pytest.approx(np.sqrt((9 + 16) / 2) * 1e-4)


@pytest.mark.slow
def test_clearance_sensitivities_match_finite_differences(case):
    """Reverse-mode d(min clearance)/d(pretension, mu, joint-offset scale) through the rollout."""
    arm, _, study, setup = case
    res, grads = MC.run_sensitivities(study, setup, 1, 1)
    grads = grads[0]
    dist = MC.distributions(study)
    d = MC.draw(dist, arm, 0)

    @jax.jit
    def clearance(values):
        arm_i = MC.perturbed_arm(arm, values, d)
        return S.crossing_sample(arm_i, setup.crossing, setup.settings).min_clearance

    for name, h in (("pretension", 1e-3), ("hole_mu", 1e-5), ("joint_offset", 1e-4)):
        q = MC.PARAMETERS.index(name)
        e = jnp.zeros(len(MC.PARAMETERS)).at[q].set(h)
        fd = (float(clearance(d.values + e)) - float(clearance(d.values - e))) / (2 * h)
        assert grads[q] == pytest.approx(fd, rel=1e-4), name
    assert float(res["min_clearance"][0]) == pytest.approx(float(clearance(d.values)), rel=1e-9)


@pytest.mark.slow
def test_montecarlo_run_takes_the_samples_from_the_sensitivity_pass(case, chunked):
    """Every sample with a sensitivity: one reverse pass gives the metrics (equal to the
    value-only rollouts to round-off) and the gradients; no value-only rollouts run."""
    arm, _, study, setup = case
    study = dataclasses.replace(study, sensitivity_samples=N_SAMPLES)
    raw = MC.MonteCarloRun(study, arm, setup=setup).run()
    assert raw["seconds"]["samples"] == 0.0  # no value-only rollouts
    for key, value in chunked.items():
        np.testing.assert_allclose(raw["samples"][key], value, rtol=1e-9, atol=1e-12, err_msg=key)
    assert raw["gradients"].shape == (N_SAMPLES, len(MC.PARAMETERS))
    assert np.all(np.isfinite(raw["gradients"]))


def test_cli_montecarlo_end_to_end(tmp_path, case):
    cfg, scen, study = tmp_path / "arm.toml", tmp_path / "scenario.toml", tmp_path / "mc.toml"
    cfg.write_text(tomli_w.dumps(_arm_dict()))
    scen.write_text(tomli_w.dumps(_scenario_dict()))
    study.write_text(tomli_w.dumps(_study_dict(scenario=str(scen), sensitivity_samples=0)))
    out = tmp_path / "out"
    argv = ["montecarlo", "--config", str(cfg), "--study", str(study), "--out", str(out)]
    assert main([*argv, "--samples", "2", "--seed", "1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["seed"] == 1 and summary["inputs"]["samples"] == 2
    assert summary["results"]["samples"] == 2 and "jax" in summary["versions"]
    assert summary["inputs"]["devices"]["device_count"] == len(jax.devices())
    first = np.load(out / "samples.npz")
    assert first["values"].shape == (2, len(MC.PARAMETERS))
    assert (out / "histograms.png").exists()
    # same seed, same result; and the worst sample simulated again and animated
    assert main([*argv, "--samples", "2", "--seed", "1", "--animate-sample", "worst"]) == 0
    again = np.load(out / "samples.npz")
    for key in first.files:
        assert np.array_equal(first[key], again[key]), key
    worst = int(np.argmin(np.where(again["failure"] == 0, again["min_clearance"], np.inf)))
    replayed = np.load(out / f"sample_{worst}.npz")
    assert replayed["theta"].shape[0] == replayed["time"].shape[0] and "slit_gap" in replayed
    assert (out / f"sample_{worst}.gif").stat().st_size > 0


def test_distributions_reaching_absurd_values_are_config_errors(case):
    """mu = 1e29 used to run and report P(contact) = 0 (issue 17)."""
    arm = case[0]
    for param, table, key in [
        ("hole_mu", {"distribution": "uniform", "low": 0.25, "high": 1e29}, "high"),
        ("pretension", {"distribution": "normal", "mean": 1e30, "std": 1.0}, "mean"),
        ("link_mass", {"distribution": "uniform", "relative_low": 1, "relative_high": 50}, "high"),
        ("hole_position", {"distribution": "normal", "std_m": 1.0}, "std_m"),
    ]:
        with pytest.raises(ConfigError, match=rf"parameters\.{param}\.\w*{key}"):
            MC.study_from_dict(_study_dict(parameters={param: table}), arm)


def _stored_programs(tmp_path, run):
    """`run()` exporting its programs into a fresh store at tmp_path, then again from a second
    store of the same folder (a later process: nothing traced); both results."""
    from sccm_jax import batch
    from sccm_jax.app.program_store import ProgramStore

    exported = []
    original = jax.export.export
    try:
        batch.set_program_store(ProgramStore(tmp_path))
        first = run()
        jax.export.export = lambda *a, **k: exported.append(1) or original(*a, **k)
        batch.set_program_store(ProgramStore(tmp_path))
        second = run()
    finally:
        jax.export.export = original
        batch.set_program_store(None)
    assert exported == [] and len(list(tmp_path.iterdir())) == 1
    return first, second


def test_samples_through_stored_programs_equal_the_traced_ones(case, chunked, tmp_path):
    """`app.program_store` (on in every `sccm` run with the cache): the Monte-Carlo sample
    program exported, then loaded, gives the traced program's numbers bit for bit."""
    _, _, study, setup = case
    runs = _stored_programs(tmp_path, lambda: MC.run_samples(study, setup, N_SAMPLES, chunk=2))
    for res in runs:
        for key, value in chunked.items():
            np.testing.assert_array_equal(res[key], value, err_msg=key)


@pytest.mark.slow
def test_sensitivities_through_stored_programs_equal_the_traced_ones(case, tmp_path):
    _, _, study, setup = case
    plain = MC.run_sensitivities(study, setup, 2, 2)
    runs = _stored_programs(tmp_path, lambda: MC.run_sensitivities(study, setup, 2, 2))
    for res, grads in runs:
        np.testing.assert_array_equal(grads, plain[1])
        for key, value in plain[0].items():
            np.testing.assert_array_equal(res[key], value, err_msg=key)
