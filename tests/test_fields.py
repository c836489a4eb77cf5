"""Every bad config is a ConfigError naming file, key and reason (issue 17): encodings, nesting,
huge integers, magnitudes, impossible geometry, conflicting keys, seeds and sample counts, the
[quick] overrides, and the command line's common options -- checked before any computation."""

from __future__ import annotations

import copy
import tomllib

import pytest
from conftest import PAPER, paper_dict
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sccm_jax as sj
from sccm_jax.app.cli import main
from sccm_jax.config.fields import SEED_MAX, number, read_toml, seed
from sccm_jax.errors import ConfigError


def _arm_error(change) -> ConfigError:
    d = paper_dict()
    change(d)
    with pytest.raises(ConfigError) as e:
        sj.arm_from_dict(d, source="arm.toml")
    assert e.value.source == "arm.toml"
    return e.value


def test_unreadable_files_are_config_errors(tmp_path):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe" * 10)
    latin = tmp_path / "latin1.toml"
    latin.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    for path, reason in [
        (binary, "UTF-8"),
        (latin, "UTF-8"),
        (deep, "nested too deep"),
        (tmp_path, "not a file"),
        (tmp_path / "missing.toml", "not found"),
    ]:
        with pytest.raises(ConfigError, match=reason) as e:
            read_toml(path)
        assert e.value.source == str(path) and e.value.key == "<file>"
        with pytest.raises(ConfigError, match=reason):
            sj.load_arm(path)  # the API too: never IsADirectoryError or UnicodeDecodeError


@pytest.mark.parametrize(
    "key, value, reason",
    [
        ("segments", 10**12, "<= 64"),
        ("segments", 10**400, "out of range"),
        ("joints_per_segment", [10**30] * 5, "<= 256"),
        ("joints_per_segment", [100_000] * 5, "<= 256"),
        ("cables_per_segment", [1000] * 5, "<= 32"),
    ],
)
def test_huge_counts_are_config_errors_not_memory_errors(key, value, reason):
    err = _arm_error(lambda d: d["structure"].__setitem__(key, value))
    assert err.key == f"structure.{key}" and reason in err.reason


@pytest.mark.parametrize(
    "table, key, value",
    [
        ("links", "length_m", 1e30),
        ("links", "mass_kg", 1e30),
        ("driving_cables", "pretension_n", 1e30),
        ("driving_cables", "youngs_modulus_pa", 1e30),
        ("friction", "hole_mu", 1e30),
        ("tool", "inertia_kg_m2", [1e30, 1.0, 1.0]),
        ("environment", "gravity_m_s2", [0.0, 0.0, -1e30]),
    ],
)
def test_absurd_magnitudes_are_config_errors(table, key, value):
    err = _arm_error(lambda d: d.setdefault(table, {}).__setitem__(key, value))
    assert err.key == f"{table}.{key}" and "exceeds" in err.reason


def test_impossible_geometry_is_a_config_error():
    assert _arm_error(lambda d: d["links"].__setitem__("com_m", 5.0)).key == "links.com_m"
    err = _arm_error(lambda d: d["discs"].__setitem__("disc_offset_m", 0.09))
    assert err.key == "discs.disc_offset_m"
    err = _arm_error(lambda d: d["linkage_cables"].__setitem__("long_radius_m", 0.5))
    assert err.key == "linkage_cables.long_radius_m" and "outside the link" in err.reason


def test_conflicting_hole_angle_keys():
    def both(d):
        d["discs"]["hole_angle_step_deg"] = 10.0
        d["discs"]["hole_angles_deg"] = [[0.0, 120.0, 240.0]] * 5

    err = _arm_error(both)
    assert err.key == "discs.hole_angle_step_deg" and "conflicts" in err.reason


def test_numbers_and_seeds():
    assert seed(SEED_MAX, "s") == SEED_MAX
    for bad in (-1, SEED_MAX + 1, 2**64, 1.5, True):
        with pytest.raises(ConfigError, match="seed"):
            seed(bad, "s")
    with pytest.raises(ConfigError, match="out of range"):
        number(10**400, "s", "k")  # not OverflowError


def test_study_seed_and_samples_checked_at_load(tmp_path, paper_arm):
    from sccm_jax.studies.montecarlo import load_study

    text = (PAPER.parent / "studies" / "slit_mc.toml").read_text()
    for line, key in [("seed = 4294967296", "seed"), ("samples = 1000000000000", "samples")]:
        bad = tmp_path / f"{key}.toml"
        body = "\n".join(
            line if ln.split("=")[0].strip() == key else ln for ln in text.splitlines()
        )
        bad.write_text(body.replace("configs/", str(PAPER.parent) + "/"))
        with pytest.raises(ConfigError) as e:
            load_study(bad, paper_arm)
        assert e.value.key == key


def test_quick_overrides_are_validated_without_quick_too():
    from sccm_jax.studies.slit import scenario_from_dict

    base = tomllib.loads((PAPER.parent / "scenarios" / "slit_crossing.toml").read_text())
    for key, value in [("time_step_s", 0.0), ("settle_s", -1.0)]:
        data = copy.deepcopy(base)
        data["quick"][key] = value
        for quick in (False, True):
            with pytest.raises(ConfigError) as e:
                scenario_from_dict(data, "slit.toml", quick=quick)
            assert e.value.key == f"quick.{key}"


@pytest.mark.parametrize(
    "argv, option",
    [
        (["kinematics", "--segment-angles-deg", "0,0,0,0,0,0,0,0,0,0", "--out", ""], "--out"),
        (["montecarlo", "--study", "x.toml", "--seed", "-1"], "--seed"),
        (["tune", "--study", "x.toml", "--seed", "-1"], "--seed"),
        (["montecarlo", "--study", "x.toml", "--seed", str(2**32)], "--seed"),
        (["montecarlo", "--study", "x.toml", "--samples", str(10**12)], "--samples"),
    ],
)
def test_common_options_are_checked_first(argv, option, capsys):
    """Before any file is read (x.toml does not exist) or anything computed."""
    assert main(argv) == 2
    assert option in capsys.readouterr().err


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("")
    assert main(["kinematics", "--segment-angles-deg", "0,0,0,0,0,0,0,0,0,0", "--out", str(f)])
    assert "not a folder" in capsys.readouterr().err


_JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(-1e3, 1e3), max_size=6),
    st.lists(st.lists(st.integers(-5, 5), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)
_KEYS = [(t, k) for t, table in paper_dict().items() if isinstance(table, dict) for k in table]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(_KEYS), _JUNK), min_size=1, max_size=3))
def test_fuzzed_arm_configs_give_an_arm_or_a_config_error(changes):
    d = paper_dict()
    for (table, key), value in changes:
        d[table][key] = value
    try:
        sj.arm_from_dict(d, source="fuzz.toml")
    except ConfigError as e:
        assert e.source == "fuzz.toml" and e.key and e.reason
