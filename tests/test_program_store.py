"""The traced programs of `batch.map_samples` kept on disk (`app.program_store`): a second
store loads them without tracing and gives the same numbers; the key follows the inputs;
unusable files and unstorable programs fall back to tracing."""

import subprocess
import sys
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sccm_jax import batch
from sccm_jax.app import compile_cache
from sccm_jax.app.program_store import SUFFIX, ProgramStore, stable_name

ROOT = Path(__file__).resolve().parent.parent


def damped_cosine(scale, data, i):
    """A sample of a study: a few steps of a damped oscillation from sample i's start."""
    stiffness, start = data
    x = start + 0.1 * i

    def step(x, _):
        return x - scale * stiffness * jnp.sin(x), x

    return jax.lax.scan(step, x, None, length=5)[1].sum()


DATA = (jnp.asarray(0.3), jnp.asarray(0.2))


@pytest.fixture
def store(tmp_path):
    s = ProgramStore(tmp_path / "programs")
    batch.set_program_store(s)
    yield s
    batch.set_program_store(None)


def _run(static=0.5, data=DATA, n=7):
    return batch.map_samples(damped_cosine, n, 4, data, static, batch=2)


def _stored(store):
    return sorted(store.folder.glob(f"*{SUFFIX}"))


def test_second_store_loads_without_tracing(store, monkeypatch):
    batch.set_program_store(None)
    plain = _run()
    batch.set_program_store(store)
    first = _run()
    assert len(_stored(store)) == 1
    np.testing.assert_array_equal(first, plain)

    traced = []
    original = jax.export.export
    monkeypatch.setattr(jax.export, "export", lambda *a, **k: traced.append(1) or original(*a, **k))
    batch.set_program_store(ProgramStore(store.folder))  # a new process's store
    again = _run()
    assert traced == []
    np.testing.assert_array_equal(again, plain)
    # other values of the same shapes: the same program
    other = _run(data=(jnp.asarray(0.4), jnp.asarray(-0.1)))
    assert traced == [] and len(_stored(store)) == 1
    batch.set_program_store(None)
    np.testing.assert_array_equal(other, _run(data=(jnp.asarray(0.4), jnp.asarray(-0.1))))


def test_key_follows_static_shapes_dtypes_and_trace_flags(store):
    _run()
    _run(static=0.25)
    _run(data=(jnp.asarray(0.3), jnp.ones(3)))
    _run(data=(jnp.asarray(0.3, jnp.float32), jnp.asarray(0.2)))
    assert len(_stored(store)) == 4
    precision = jax.config.jax_default_matmul_precision
    try:  # a jax setting that changes the trace (TRACE_FLAGS)
        jax.config.update("jax_default_matmul_precision", "highest")
        _run()
    finally:
        jax.config.update("jax_default_matmul_precision", precision)
    assert len(_stored(store)) == 5


def test_unreadable_file_is_exported_again(store):
    plain = _run()
    (path,) = _stored(store)
    path.write_bytes(b"not a program")
    fresh = ProgramStore(store.folder)
    batch.set_program_store(fresh)
    with pytest.warns(UserWarning, match="not used"):
        again = _run()
    np.testing.assert_array_equal(again, plain)
    assert path.read_bytes() != b"not a program"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        batch.set_program_store(ProgramStore(store.folder))
        np.testing.assert_array_equal(_run(), plain)


def test_unstable_names_are_not_stored(store):
    assert stable_name(damped_cosine) == "test_program_store.damped_cosine"
    assert stable_name(lambda: 0) is None
    assert stable_name(object()) is None
    assert stable_name(("x", 2.0)) == "('x', 2.0)"
    batch.map_samples(lambda s, d, i: i * s, 3, 4, None, 2.0, batch=1)
    assert _stored(store) == []


def test_setup_follows_the_cache_switch(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("SCCM_NO_CACHE", raising=False)
    try:
        assert compile_cache.setup() is not None
        assert isinstance(batch._program_store, ProgramStore)
        assert batch._program_store.folder == tmp_path / "sccm_jax" / "programs"
        assert compile_cache.setup(no_cache=True) is None
        assert batch._program_store is None
    finally:
        batch.set_program_store(None)
        jax.config.update("jax_compilation_cache_dir", None)


SHARDED = """
import sys
import jax, numpy as np
from sccm_jax import batch
from sccm_jax.app.program_store import ProgramStore
sys.path.insert(0, sys.argv[2])
from test_program_store import DATA, damped_cosine
assert len(jax.devices()) == 2
plain = batch.map_samples(damped_cosine, 9, 4, DATA, 0.5, batch=2)
batch.set_program_store(ProgramStore(sys.argv[1]))
stored = batch.map_samples(damped_cosine, 9, 4, DATA, 0.5, batch=2)
np.testing.assert_array_equal(stored, plain)
print("ok")
"""


def test_sharded_over_two_devices(tmp_path):
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    env |= {"PYTHONPATH": str(ROOT), "JAX_ENABLE_X64": "1", "PATH": "/usr/bin:/bin"}
    for _ in range(2):  # exported, then loaded
        out = subprocess.run(
            [sys.executable, "-c", SHARDED, str(tmp_path), str(ROOT / "tests")],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert out.returncode == 0, out.stderr[-3000:]
        assert out.stdout.strip() == "ok"
    assert len(list(tmp_path.glob(f"*{SUFFIX}"))) == 1
