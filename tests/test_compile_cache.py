"""The persistent compilation cache of the `sccm` commands: folder, switches, and that a warm
cache gives the same numbers. The commands run in child processes (jax's cache is process-wide
configuration) with a temporary XDG_CACHE_HOME."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import tomli_w
from conftest import small_dict

from sccm_jax.app import compile_cache

ROOT = Path(__file__).resolve().parent.parent


def test_cache_folder_follows_xdg_cache_home(tmp_path):
    home = Path.home()
    assert compile_cache.cache_dir({}) == home / ".cache" / "sccm_jax" / "jax"
    assert compile_cache.cache_dir({"XDG_CACHE_HOME": ""}) == home / ".cache" / "sccm_jax" / "jax"
    assert compile_cache.cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "sccm_jax/jax"


def test_environment_switch():
    for off in ("1", "true", "YES", "on"):
        assert compile_cache.disabled_by_env({"SCCM_NO_CACHE": off})
    for on in ("", "0", "false", "No"):
        assert not compile_cache.disabled_by_env({"SCCM_NO_CACHE": on})
    assert not compile_cache.disabled_by_env({})


def _kinematics(tmp_path: Path, cache_home: Path, *extra: str, env_off: bool = False):
    """`sccm kinematics` on a 2 x 2-joint arm, started (not waited for); its summary's path."""
    cfg = tmp_path / "arm.toml"
    cfg.write_text(tomli_w.dumps(small_dict(2, 2)))
    env = {k: v for k, v in os.environ.items() if k != "SCCM_NO_CACHE"}
    env |= {"PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(cache_home), "JAX_PLATFORMS": "cpu"}
    if env_off:
        env["SCCM_NO_CACHE"] = "1"
    out = cache_home.with_name(cache_home.name + "_out")
    argv = ["kinematics", "--config", str(cfg), "--segment-angles-deg", "10,-5,20,3"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "sccm_jax.cli", *argv, "--out", str(out), *extra],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    return proc, out / "summary.json"


def _results(started) -> dict:
    proc, summary = started
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-2000:]
    return json.loads(summary.read_text())["results"]


def _entries(cache_home: Path) -> list[Path]:
    folder = cache_home / "sccm_jax" / "jax"
    return sorted(folder.iterdir()) if folder.exists() else []


def test_commands_fill_the_cache_unless_turned_off(tmp_path):
    on, flag, env = tmp_path / "on", tmp_path / "flag", tmp_path / "env"
    first = _results(_kinematics(tmp_path, on))
    stored = _entries(on)
    assert stored, "no compiled program was stored"
    again = _results(_kinematics(tmp_path, on))  # from the cache: same programs, same numbers
    assert again == first
    assert _entries(on) == stored  # nothing compiled afresh
    runs = [_kinematics(tmp_path, flag, "--no-cache"), _kinematics(tmp_path, env, env_off=True)]
    assert [_results(r) for r in runs] == [first, first]
    assert _entries(flag) == [] and _entries(env) == []


def _programs(cache_home: Path) -> list[Path]:
    folder = cache_home / "sccm_jax" / "programs"
    return sorted(folder.iterdir()) if folder.exists() else []


def test_second_sweep_loads_its_traced_programs(tmp_path):
    """`sccm sweep` keeps its batched programs (`app.program_store`) beside the compiled ones:
    the second run finds both, stores nothing new and writes the same numbers."""
    study = tmp_path / "tiny.toml"
    study.write_text(
        'name = "tiny"\nseed = 3\nchunk_size = 3\n[tension]\nvalues_n = [0.0, 700.0]\n'
        "[configurations]\npaper_eq33 = true\nrandom_count = 1\nrandom_max_deg = 10.0\n"
        "[modal]\nmodes = 2\n"
    )
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k != "SCCM_NO_CACHE"}
    env |= {"PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(cache), "JAX_PLATFORMS": "cpu"}
    results, stored = [], []
    for run in ("first", "second"):
        out = tmp_path / run
        argv = ["sweep", "--study", str(study), "--out", str(out), "--quiet"]
        proc = subprocess.run(
            [sys.executable, "-m", "sccm_jax.cli", *argv],
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "not stored" not in proc.stderr and "not used" not in proc.stderr
        with np.load(out / "results.npz") as z:
            results.append({k: z[k] for k in z.files})
        stored.append((_programs(cache), _entries(cache)))
    assert stored[0][0], "no traced program was stored"
    assert stored[1] == stored[0]
    assert results[1].keys() == results[0].keys()
    for k in results[0]:
        np.testing.assert_array_equal(results[1][k], results[0][k], err_msg=k)
