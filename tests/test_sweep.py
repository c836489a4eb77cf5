"""Batched sweeps: chunked jit + vmap, study validation, `sccm sweep` outputs."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sccm_jax as sj
from sccm_jax.app.cli import main
from sccm_jax.errors import ConfigError
from sccm_jax.studies import sweep
from sccm_jax.studies.paper import CONFIGURATION_EQ33_DEG


def _scaled(arm, x, y):
    return {"sum": jnp.sum(x) * arm.link_length[0], "outer": jnp.outer(x, y)}


def test_chunked_map_equals_vmap_with_padding(paper_arm, rng):
    x, y = rng.standard_normal((7, 3)), rng.standard_normal((7, 2))
    out = sweep.chunked_map(_scaled, paper_arm, x, y, chunk_size=3)  # chunks 3, 3, 1 (+2 pad)
    ref = jax.vmap(_scaled, in_axes=(None, 0, 0))(paper_arm, x, y)
    assert out["sum"].shape == (7,) and out["outer"].shape == (7, 3, 2)
    np.testing.assert_allclose(out["sum"], ref["sum"], rtol=1e-15)
    np.testing.assert_allclose(out["outer"], ref["outer"], rtol=1e-15)
    with pytest.raises(ValueError, match="differ in length"):
        sweep.chunked_map(_scaled, paper_arm, x, y[:5])


BASE = {
    "name": "tiny",
    "tension": {"values_n": [0.0, 700.0]},
    "configurations": {"paper_eq33": True, "random_count": 1, "random_max_deg": 10.0},
    "modal": {"modes": 2},
    "seed": 3,
    "chunk_size": 3,
}


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"tension": {"values_n": [-1.0]}}, "tension.values_n"),
        ({"tension": {"start_n": 0.0, "count": 3}}, "tension.stop_n"),
        ({"tension": {"values_n": [1.0], "count": 3}}, "tension.values_n"),
        ({"configurations": {}}, "configurations"),
        ({"modal": {"modes": 2, "tol": 1}}, "modal.tol"),
        ({"chunk_size": 0}, "chunk_size"),
        ({"name": "a b"}, "name"),
        ({"extra": 1}, "extra"),
        ({"configurations": {"segment_angles_deg": [[1, 2, 3]]}}, "segment_angles_deg"),
    ],
)
def test_study_validation_names_the_key(change, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        sweep.study_from_dict(BASE | change, source="s.toml")


def test_study_shape_checked_against_arm(small_arm):
    study = sweep.study_from_dict(BASE, source="s.toml")
    with pytest.raises(ConfigError, match="paper_eq33"):
        study.configurations(small_arm)  # a 2-segment arm has no Eq. 33 configuration


def test_sccm_sweep_writes_outputs(paper_arm, tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(
        'name = "tiny"\nseed = 3\nchunk_size = 3\n[tension]\nvalues_n = [0.0, 700.0]\n'
        "[configurations]\npaper_eq33 = true\nrandom_count = 1\nrandom_max_deg = 10.0\n"
        "[modal]\nmodes = 2\n"
    )
    out = tmp_path / "out"
    assert main(["sweep", "--study", str(path), "--out", str(out)]) == 0
    res = np.load(out / "results.npz")
    assert res["log_sigma"].shape == (2, 2) and res["frequencies_hz"].shape == (2, 2, 2)
    theta = sj.joint_angles(paper_arm, jnp.deg2rad(CONFIGURATION_EQ33_DEG))
    es = jax.jit(sj.end_stiffness)(paper_arm, theta, 0.0)
    np.testing.assert_allclose(res["theta"][0], theta)
    np.testing.assert_allclose(res["log_sigma"][0, 0], es.log_sigma, rtol=1e-10)
    np.testing.assert_allclose(res["end_stiffness"][0, 0], es.total, rtol=1e-10)
    np.testing.assert_allclose(
        res["frequencies_hz"][0, 0], jax.jit(sj.natural_frequencies)(paper_arm, theta, 0.0)[:2]
    )
    # 700 N is above the critical tension (~614 N at Eq. 33): flagged, NaN, buckled modes
    assert res["critical_tension_n"][0] < 700
    assert bool(res["positive_definite"][0, 0]) and not bool(res["positive_definite"][0, 1])
    assert np.isnan(res["log_sigma"][0, 1]) and res["n_buckled"][0, 1] >= 1
    assert res["frequencies_hz"][0, 1, 0] < 0
    # the random configuration is reproducible from the seed
    rng = np.random.default_rng(3)
    np.testing.assert_allclose(
        res["segment_angles_rad"][1], np.deg2rad(rng.uniform(-10, 10, (5, 2)))
    )
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0].startswith("configuration,tension_n,positive_definite,log10_sigma")
    assert len(lines) == 1 + 4
    summary = json.loads((out / "summary.json").read_text())
    assert summary["command"] == "sweep" and summary["inputs"]["seed"] == 3
    assert "jax" in summary["versions"] and summary["results"]["buckled_samples"] == 2
    for name in summary["results"]["files"]:
        assert (out / name).exists()
    # a bad study is a one-line error naming the key
    path.write_text('name = "tiny"\n[tension]\nvalues_n = []\n')
    assert main(["sweep", "--study", str(path), "--out", str(out)]) == 2
