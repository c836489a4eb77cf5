import json
import subprocess
import sys

import mujoco

from sccm_jax.app.cli import main


def test_kinematics_json(tmp_path, capsys):
    rc = main(
        [
            "kinematics",
            "--segment-angles-deg",
            "-6.5,-7.8,-13.5,-2,15,9.6,15,8,-12.2,0.7",
            "--json",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["cable_lengths_m"]) == 15 and len(data["end_position_m"]) == 3
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["inputs"]["segment_angles_deg"][0] == [-6.5, -7.8]
    assert "jax" in summary["versions"]


def test_bad_input_is_one_line_error(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "sccm_jax.app.cli",
            "kinematics",
            "--segment-angles-deg",
            "1,2",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "expected 10 numbers" in r.stderr
    assert "Traceback" not in r.stderr


def test_bad_config_is_one_line_error(tmp_path, capsys):
    rc = main(["kinematics", "--config", str(tmp_path / "x.toml"), "--segment-angles-deg", "0,0"])
    assert rc == 2
    assert "file not found" in capsys.readouterr().err


def test_export_mjcf_opens_in_mujoco(tmp_path):
    out = tmp_path / "arm.xml"
    assert main(["export-mjcf", "-o", str(out), "--springs", "--out", str(tmp_path)]) == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nq == 60 and model.ntendon == 15 + 50
