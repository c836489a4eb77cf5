import copy

import jax
import numpy as np
import pytest

import sccm_jax as sj
from sccm_jax.model.arm import driving_cable_stiffness, linkage_stiffness
from tests.conftest import PAPER, paper_dict


def test_paper_arm_matches_spec(paper_arm):
    arm = paper_arm
    assert (arm.n_segments, arm.n_joints, arm.n_cables) == (5, 30, 15)
    assert arm.cable_segment == tuple(np.repeat(range(5), 3))
    np.testing.assert_allclose(linkage_stiffness(arm)[0], [103.0, 313.5], atol=0.05)
    np.testing.assert_allclose(
        np.asarray(arm.hole_angle)[:, 0],
        np.deg2rad([0, 120, 240, 24, 144, 264, 48, 168, 288, 72, 192, 312, 96, 216, 336]),
    )
    np.testing.assert_allclose(
        np.asarray(arm.hole_radius)[0, [0, 17, 18, 29]], [0.021, 0.021, 0.016, 0.016]
    )
    k = driving_cable_stiffness(arm)
    np.testing.assert_allclose(k[0], 206e9 * 5.03e-7 / (0.5 + 6 * 0.085))
    np.testing.assert_allclose(k[-1], 206e9 * 5.03e-7 / (0.5 + 18 * 0.085 + 12 * 0.1))
    assert len(arm.linkage_pairs) == 25


def test_arm_is_a_pytree_with_static_routing(paper_arm):
    leaves, treedef = jax.tree.flatten(paper_arm)
    assert all(isinstance(x, jax.Array) for x in leaves)
    assert jax.tree.unflatten(treedef, leaves).cable_segment == paper_arm.cable_segment


def write(tmp_path, data):
    import tomli_w

    p = tmp_path / "arm.toml"
    p.write_text(tomli_w.dumps(data))
    return p


def edit(fn):
    d = copy.deepcopy(paper_dict())
    fn(d)
    return d


BAD = [
    ("unknown key", lambda d: d["links"].update(colour=1), "links.colour"),
    ("unknown section", lambda d: d.update(motors={}), "motors"),
    ("missing key", lambda d: d["links"].pop("mass_kg"), "links.mass_kg"),
    ("missing section", lambda d: d.pop("friction"), "friction.hole_mu"),
    ("wrong type", lambda d: d["driving_cables"].update(area_m2="thin"), "driving_cables.area_m2"),
    ("bool as number", lambda d: d["friction"].update(hole_mu=True), "friction.hole_mu"),
    (
        "non-positive length",
        lambda d: d["links"].update(length_m=[0.085, 0, 0.085, 0.1, 0.1]),
        "links.length_m",
    ),
    ("negative mass", lambda d: d["links"].update(mass_kg=-0.1), "links.mass_kg"),
    (
        "zero modulus",
        lambda d: d["linkage_cables"].update(youngs_modulus_pa=0.0),
        "linkage_cables.youngs_modulus_pa",
    ),
    (
        "cable past last segment",
        lambda d: d["structure"].update(cable_end_segment=[0] * 14 + [5]),
        "structure.cable_end_segment",
    ),
    ("mismatched list", lambda d: d["links"].update(com_m=[0.03, 0.03]), "links.com_m"),
    (
        "mismatched joints list",
        lambda d: d["structure"].update(joints_per_segment=[6, 6, 6]),
        "structure.joints_per_segment",
    ),
    ("non-integer count", lambda d: d["structure"].update(segments=2.5), "structure.segments"),
    ("bad inertia", lambda d: d["tool"].update(inertia_kg_m2=[1e-4, 1e-4]), "tool.inertia_kg_m2"),
    (
        "hole angles count",
        lambda d: (
            d["discs"].pop("hole_angle_step_deg", None),
            d["discs"].update(hole_angles_deg=[[0, 120]] * 5),
        ),
        "discs.hole_angles_deg",
    ),
]


@pytest.mark.parametrize("name,mutate,key", BAD, ids=[b[0] for b in BAD])
def test_bad_config_raises_config_error_naming_key(tmp_path, name, mutate, key):
    path = write(tmp_path, edit(mutate))
    with pytest.raises(sj.ConfigError) as info:
        sj.load_arm(path)
    assert key in str(info.value)
    assert str(path) in str(info.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(sj.ConfigError, match="file not found"):
        sj.load_arm(tmp_path / "nope.toml")
    p = tmp_path / "broken.toml"
    p.write_text("[links\nmass = 1")
    with pytest.raises(sj.ConfigError, match="not valid TOML"):
        sj.load_arm(p)


def test_config_describes_other_arms(tmp_path):
    def mutate(d):
        d["structure"] = {"segments": 2, "joints_per_segment": [4, 3], "cables_per_segment": [4, 3]}
        for table in ("links", "discs", "linkage_cables"):
            for k, v in list(d[table].items()):
                if isinstance(v, list) and len(v) == 5:
                    d[table][k] = v[:2]
        d["discs"].pop("hole_angle_step_deg", None)  # the two keys conflict (issue 17)
        d["discs"]["hole_angles_deg"] = [[0, 90, 180, 270], [45, 165, 285]]

    arm = sj.load_arm(write(tmp_path, edit(mutate)))
    assert (arm.n_joints, arm.n_cables) == (7, 7)
    np.testing.assert_allclose(
        np.rad2deg(np.asarray(arm.hole_angle)[:, 0]), [0, 90, 180, 270, 45, 165, 285]
    )
    assert arm.crossing_mask.sum(1).tolist() == [4, 4, 4, 4, 7, 7, 7]
    assert len(arm.linkage_pairs) == 3 + 2


def test_shipped_config_resolves_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert sj.load_arm("configs/paper.toml").n_joints == 30
    assert PAPER.exists()
