"""Persistent compilation cache of CLI runs: location (XDG_CACHE_HOME), opt-out, reuse."""

import os
import subprocess
import sys
from pathlib import Path

from sccm_jax.app import cache

REPO = Path(__file__).resolve().parent.parent
PROGRAM = """
import sys
from sccm_jax.app.cache import enable_compilation_cache
folder = enable_compilation_cache(min_compile_seconds=0.0)
import jax, jax.numpy as jnp
jax.jit(lambda x: jnp.linalg.solve(x @ x.T + 3.0 * jnp.eye(8), x).sum())(jnp.ones((8, 8)))
print(folder)
"""


def run(env_extra: dict) -> str:
    env = {k: v for k, v in os.environ.items() if k != "SCCM_NO_CACHE"}
    env |= {"PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu"} | env_extra
    done = subprocess.run(
        [sys.executable, "-c", PROGRAM], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_cache_folder_follows_xdg_and_home(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.cache_dir() == tmp_path / "sccm_jax" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "sccm_jax" / "jax"


def test_compiled_programs_are_stored_and_the_env_var_turns_it_off(tmp_path):
    on, off = tmp_path / "on", tmp_path / "off"
    assert run({"XDG_CACHE_HOME": str(on)}) == str(on / "sccm_jax" / "jax")
    entries = list((on / "sccm_jax" / "jax").iterdir())
    assert entries  # the jit-compiled program is on disk
    assert run({"XDG_CACHE_HOME": str(on)}) == str(on / "sccm_jax" / "jax")
    assert sorted(p.name for p in (on / "sccm_jax" / "jax").iterdir()) == sorted(
        p.name for p in entries
    )  # the second run found it: no new entry
    assert run({"XDG_CACHE_HOME": str(off), "SCCM_NO_CACHE": "1"}) == "None"
    assert not off.exists()
