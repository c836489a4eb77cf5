"""The wheel: packaged configs (importlib.resources) and a non-editable install that runs from an
empty folder (issue 16)."""

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import sccm_jax as sj
from sccm_jax.config import resources
from sccm_jax.config.fields import resolve_path

REPO = Path(__file__).resolve().parent.parent


def test_packaged_names_resolve_to_the_package_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing relative to the repository
    names = resources.packaged_configs()
    assert "paper.toml" in names and "studies/slit_mc.toml" in names
    assert "scenarios/slit_crossing.toml" in names
    root = resources.packaged_root()
    for name in ("paper", "paper.toml", "configs/paper.toml"):
        assert resolve_path(name) == root / "paper.toml"
    assert resolve_path("slit_mc") == root / "studies" / "slit_mc.toml"
    assert resolve_path("configs/scenarios/slit_crossing.toml").is_file()
    assert sj.load_arm("paper").n_joints == 30
    (tmp_path / "paper.toml").write_text((root / "paper.toml").read_text().replace("30.0", "31.0"))
    assert float(sj.load_arm("paper.toml").cable_pretension[0]) == 31.0  # a path wins
    with pytest.raises(sj.ConfigError, match="nor a packaged config: .*paper"):
        sj.load_arm("no_such_arm")
    assert resources.packaged_path("../pyproject") is None
    assert "slit" in resources.description("slit_mc")  # its description key
    assert resources.description("paper").startswith("Reference arm")  # its opening comment


def _source_copy(dst: Path) -> Path:
    """The working tree's tracked and untracked-not-ignored files (no stale build/ folder)."""
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", "-z"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for rel in filter(None, files):
        src = REPO / rel.decode()
        if src.is_file():
            (dst / rel.decode()).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel.decode())
    return dst


def test_wheel_installs_and_runs_from_an_empty_folder(tmp_path):
    """Build the wheel (pip, build isolation: setuptools from pip's cache or index), install it
    non-editable with --no-deps into a target folder, run `sccm` from an empty folder with that
    folder first on sys.path (the dependencies come from this interpreter)."""
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs the git checkout")
    src = _source_copy(tmp_path / "src")
    wheels, target, work = tmp_path / "wheels", tmp_path / "site", tmp_path / "empty"
    work.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "-w", str(wheels), str(src)], check=True)
    (wheel,) = wheels.glob("sccm_jax-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    assert "sccm_jax/configs/paper.toml" in names
    assert "sccm_jax/configs/studies/slit_mc.toml" in names
    subprocess.run([*pip, "install", "--no-deps", "--target", str(target), str(wheel)], check=True)
    env = os.environ | {"PYTHONPATH": str(target), "MPLBACKEND": "Agg"}

    def sccm(*args):
        done = subprocess.run(
            [sys.executable, str(target / "bin" / "sccm"), *args],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr
        return done.stdout

    where = subprocess.run(
        [sys.executable, "-c", "import sccm_jax; print(sccm_jax.__file__)"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert Path(where.strip()).is_relative_to(target)  # the installed copy, not the checkout
    out = sccm("kinematics", "--segment-angles-deg", "10,0,0,0,0,0,0,0,0,0")
    assert "end position [mm]" in out
    assert (work / "out" / "kinematics" / "summary.json").is_file()
    sccm("export-mjcf", "--config", "paper", "--springs")
    assert (work / "out" / "export-mjcf" / "arm.xml").is_file()
