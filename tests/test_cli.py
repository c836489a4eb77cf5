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
    assert main(["export-mjcf", "--springs", "--out", str(tmp_path)]) == 0
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "arm.xml"))  # one --out: file and summary
    assert (tmp_path / "summary.json").is_file() and model.nu == 15  # one motor per cable
    assert model.nq == 60 and model.ntendon == 15 + 50


def test_version(capsys):
    import pytest

    import sccm_jax

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert (
        done.value.code == 0
        and capsys.readouterr().out.strip() == f"sccm_jax {sccm_jax.__version__}"
    )


def test_configs_lists_prints_and_copies(tmp_path, capsys):
    assert main(["configs"]) == 0
    listing = capsys.readouterr().out
    assert "studies/slit_mc" in listing and "paper" in listing
    assert main(["configs", "slit_crossing"]) == 0
    assert 'name = "slit_crossing"' in capsys.readouterr().out
    assert main(["configs", "paper", "--copy", str(tmp_path)]) == 0
    copied = tmp_path / "paper.toml"
    assert "pretension_n" in copied.read_text()
    assert main(["configs", "paper", "--copy", str(tmp_path)]) == 2  # no silent overwrite
    assert "exists" in capsys.readouterr().err
    assert (
        main(
            [
                "kinematics",
                "--config",
                str(copied),
                "--segment-angles-deg",
                "0,0,0,0,0,0,0,0,0,0",
                "--out",
                str(tmp_path / "k"),
            ]
        )
        == 0
    )
    assert main(["configs", "no_such"]) == 2


def test_replay_writes_an_animation_and_needs_a_display_for_the_viewer(
    tmp_path, capsys, monkeypatch
):
    import numpy as np
    import tomli_w
    from conftest import small_dict

    cfg = tmp_path / "small.toml"
    cfg.write_text(tomli_w.dumps(small_dict(2, 2)))
    time = np.linspace(0.0, 0.2, 5)
    theta = np.outer(time, np.full(8, 0.5))
    np.savez(tmp_path / "r.npz", time=time, theta=theta)
    gif = tmp_path / "r.gif"
    argv = ["replay", str(tmp_path / "r.npz"), "--config", str(cfg)]
    assert main([*argv, "--animation", str(gif)]) == 0
    assert gif.stat().st_size > 0 and "frames" in capsys.readouterr().out
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(argv) == 2
    assert "needs a display" in capsys.readouterr().err


# -- one run per output folder (app.io.run_folder, issue 17) ----------------------------------

KIN = ["kinematics", "--segment-angles-deg", "0,0,0,0,0,0,0,0,0,0"]


def test_a_rerun_replaces_the_earlier_run_entirely(tmp_path):
    out = tmp_path / "k"
    assert main([*KIN, "--out", str(out)]) == 0
    (out / "stale.png").write_bytes(b"old")  # a file of the earlier run only
    assert main([*KIN, "--out", str(out)]) == 0
    assert not (out / "stale.png").exists() and (out / "summary.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k"]  # no backup, no lock left


def test_a_failed_run_leaves_the_earlier_run_intact(tmp_path):
    out = tmp_path / "k"
    assert main([*KIN, "--out", str(out)]) == 0
    before = (out / "summary.json").read_text()
    assert main(["kinematics", "--segment-angles-deg", "1,2", "--out", str(out)]) == 2
    assert (out / "summary.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k"]


def test_a_foreign_folder_is_refused_and_left_alone(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert main([*KIN, "--out", str(tmp_path)]) == 2
    assert "no sccm run wrote" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert main([*KIN, "--out", "."]) == 2  # never the working folder


def test_a_concurrent_writer_is_refused(tmp_path, capsys):
    import os

    out = tmp_path / "k"
    lock = tmp_path / ".k.lock"
    lock.write_text(f"{os.getppid()}\n")  # a live process holds it
    assert main([*KIN, "--out", str(out)]) == 2
    assert "being written by another sccm run" in capsys.readouterr().err
    lock.write_text("999999999\n")  # a dead one: the stale lock is taken over
    assert main([*KIN, "--out", str(out)]) == 0
    assert not lock.exists()
