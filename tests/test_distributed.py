"""Several processes on JAX's multi-process runtime: option checks, chunk partition, and the
`sccm sweep` / `sccm montecarlo` commands run by 2 processes of 2 host CPU devices each on
localhost, against one process (the summaries and every per-sample array agree to 1e-12)."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
import tomli_w
from conftest import small_dict
from test_montecarlo import _arm_dict, _study_dict
from test_slit import _scenario_dict

import sccm_jax as sj
from sccm_jax.app import distributed
from sccm_jax.app.cli import main
from sccm_jax.batch import map_samples
from sccm_jax.errors import InputError
from sccm_jax.studies import montecarlo as MC

ROOT = Path(__file__).resolve().parent.parent
TIMINGS = {  # wall-clock fields of the summaries: the only ones allowed to differ
    "seconds",
    "seconds_including_compilation",
    "samples_per_second",
    "samples_per_second_after_first_chunk",
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _run_processes(argv: list[str], outs: list[Path], timeout: float = 600) -> list[str]:
    """`sccm <argv>` as len(outs) processes on localhost (2 host devices each); their stderr."""
    n = len(outs)
    env = dict(
        os.environ,
        PYTHONPATH=str(ROOT),
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        JAX_PLATFORMS="cpu",
    )
    flags = ["--coordinator", f"localhost:{_free_port()}", "--num-processes", str(n)]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "sccm_jax.cli", *argv, "--out", str(out), *flags]
            + ["--process-id", str(i)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i, out in enumerate(outs)
    ]
    try:
        results = [p.communicate(timeout=timeout) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, (_, err) in zip(procs, results, strict=True):
        assert p.returncode == 0, err[-3000:]
    return [out for out, _ in results]


def _run_script(code: str, n: int, timeout: float = 300) -> None:
    """`code` as n processes (2 host devices each); it finds the process id in sys.argv[1]
    and the coordinator port in sys.argv[2]."""
    env = dict(
        os.environ,
        PYTHONPATH=f"{ROOT}{os.pathsep}{ROOT / 'tests'}",
        XLA_FLAGS="--xla_force_host_platform_device_count=2",
        JAX_PLATFORMS="cpu",
    )
    port = str(_free_port())
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(i), port],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(n)
    ]
    try:
        errs = [p.communicate(timeout=timeout)[1] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, err in zip(procs, errs, strict=True):
        assert p.returncode == 0, err[-3000:]


def _assert_same(a, b, where=""):
    """Equal structure; numbers equal to 1e-12 relative (1e-15 absolute near 0)."""
    if isinstance(a, dict):
        assert set(a) - TIMINGS == set(b) - TIMINGS, where
        for k in set(a) - TIMINGS:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15, nan_ok=True), where
    else:
        assert a == b, where


def _assert_same_arrays(a_path: Path, b_path: Path, atol: dict | None = None):
    a, b = np.load(a_path), np.load(b_path)
    assert sorted(a.files) == sorted(b.files)
    for key in a.files:
        x, y = a[key], b[key]
        assert x.shape == y.shape, key
        if x.dtype.kind in "fc":
            tol = (atol or {}).get(key, 1e-15)
            assert np.allclose(x, y, rtol=1e-12, atol=tol, equal_nan=True), key
        else:
            assert np.array_equal(x, y), key


def test_importing_the_package_does_not_start_jax():
    """jax.distributed.initialize must come before the backend starts: no import may start it."""
    code = (
        "import sccm_jax, sccm_jax.cli, sccm_jax.app.cli, sccm_jax.app.report\n"
        "from sccm_jax.studies import montecarlo, sweep, slit\n"
        "from jax._src import xla_bridge\n"
        "assert not xla_bridge.backends_are_initialized()\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]


def test_options_are_checked_before_connecting():
    assert distributed.initialize() is False  # no option: one process, nothing started
    with pytest.raises(InputError, match="--process-id.*needed"):
        distributed.initialize("localhost:1234", 2)
    with pytest.raises(InputError, match="--coordinator.*needed"):
        distributed.initialize(None, 2, 0)
    for bad in ("localhost", "host:0", "host:70000", ":80", "a b:80"):
        with pytest.raises(InputError, match="--coordinator.*HOST:PORT"):
            distributed.initialize(bad, 2, 0)
    with pytest.raises(InputError, match="--num-processes.*at least 1"):
        distributed.initialize("localhost:1234", 0, 0)
    with pytest.raises(InputError, match="--process-id.*below --num-processes 2"):
        distributed.initialize("localhost:1234", 2, 2)
    with pytest.raises(InputError, match="--process-id.*>= 0"):
        distributed.initialize("[::1]:1234", 2, -1)
    jax.devices()  # the backend runs: too late to connect, said as such
    with pytest.raises(InputError, match="--coordinator.*before any JAX"):
        distributed.initialize("localhost:1234", 2, 0)


def test_cli_reports_bad_options_as_one_line(tmp_path, capsys):
    rc = main(["sweep", "--study", "x.toml", "--num-processes", "2", "--out", str(tmp_path)])
    assert rc == 2
    assert "--coordinator" in capsys.readouterr().err
    # --distributed outside a cluster: nothing to detect, one line naming the option
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM_", "OMPI_", "JAX_CO"))}
    env |= {"PYTHONPATH": str(ROOT), "JAX_PLATFORMS": "cpu"}
    argv = ["sweep", "--study", "x.toml", "--distributed", "--out", str(tmp_path)]
    run = subprocess.run(
        [sys.executable, "-m", "sccm_jax.cli", *argv], env=env, capture_output=True, text=True
    )
    assert run.returncode == 2, run.stderr[-2000:]
    assert run.stderr.strip().splitlines()[-1].startswith("sccm sweep: error: --distributed")


def draws(static, data, index):
    """A cheap per-sample function for `map_samples`: the Monte-Carlo draw of sample `index`."""
    dist, arm = data
    d = MC.draw(dist, arm, index)
    return {"values": d.values, "hole_radial": d.hole_radial, "index": index}


MAP_SAMPLES = """
import sys
import jax
from sccm_jax.app import distributed
distributed.initialize(f"localhost:{sys.argv[2]}", 2, int(sys.argv[1]))
import numpy as np
import sccm_jax as sj
from conftest import small_dict
from test_distributed import draws
from test_montecarlo import _study_dict
from sccm_jax.batch import is_writer, map_samples
from sccm_jax.studies import montecarlo as MC
assert jax.process_count() == 2 and len(jax.devices()) == 4 and len(jax.local_devices()) == 2
arm = sj.arm_from_dict(small_dict(3, 2))
dist = MC.distributions(MC.study_from_dict(_study_dict(), arm))
res = map_samples(draws, 21, chunk=8, data=(dist, arm), batch=2)
if is_writer():
    np.savez(OUT, **res)
"""


def test_map_samples_on_two_processes_equals_one(tmp_path):
    """The Monte-Carlo mapper over a mesh of 2 processes x 2 devices: each process computes the
    indices of its own shards; the gathered draws equal one process's (21 samples: 3 chunks of
    8, the last one padded)."""
    out = tmp_path / "two.npz"
    _run_script(MAP_SAMPLES.replace("OUT", repr(str(out))), 2)
    arm = sj.arm_from_dict(small_dict(3, 2))
    dist = MC.distributions(MC.study_from_dict(_study_dict(), arm))
    one = map_samples(draws, 21, chunk=8, data=(dist, arm), batch=2)
    two = np.load(out)
    assert np.array_equal(two["index"], np.arange(21))
    for key in one:
        assert np.array_equal(one[key], two[key]), key


SWEEP = {
    "name": "tiny",
    "seed": 3,
    "chunk_size": 2,  # 6 samples: 3 chunks, so process 0 runs two and process 1 one
    "tension": {"values_n": [0.0, 1500.0]},  # critical: ~1300-1330 N
    "configurations": {"paper_eq33": True, "random_count": 2, "random_max_deg": 10.0},
    "modal": {"modes": 2},
}


# two processes each compile the sweep; test_map_samples_on_two_processes_equals_one stays in the
# default run
@pytest.mark.slow
def test_sweep_on_two_processes_equals_one(tmp_path):
    """A 5-segment arm of 2 joints per segment (fast to compile)."""
    study, cfg = tmp_path / "tiny.toml", tmp_path / "arm.toml"
    study.write_text(tomli_w.dumps(SWEEP))
    cfg.write_text(tomli_w.dumps(small_dict(5, 2)))
    one, two, other = tmp_path / "one", tmp_path / "two", tmp_path / "other"
    argv = ["sweep", "--study", str(study), "--config", str(cfg)]
    assert main([*argv, "--out", str(one)]) == 0
    stdout = _run_processes(argv, [two, other])
    assert not other.exists()  # process 1 writes nothing and prints nothing but gloo's lines
    assert [line for line in stdout[1].splitlines() if not line.startswith("[Gloo]")] == []
    assert "6 samples" in stdout[0]
    a = json.loads((one / "summary.json").read_text())
    b = json.loads((two / "summary.json").read_text())
    assert (a["inputs"]["processes"], b["inputs"]["processes"]) == (1, 2)
    _assert_same(a["results"], b["results"])
    assert b["results"]["buckled_samples"] == 3  # 1500 N buckles all three configurations
    _assert_same_arrays(one / "results.npz", two / "results.npz")
    assert (one / "results.csv").read_text() == (two / "results.csv").read_text()


def _montecarlo_files(tmp_path):
    cfg, scen, study = tmp_path / "arm.toml", tmp_path / "scenario.toml", tmp_path / "mc.toml"
    cfg.write_text(tomli_w.dumps(_arm_dict()))
    scen.write_text(tomli_w.dumps(_scenario_dict()))
    study.write_text(tomli_w.dumps(_study_dict(scenario=str(scen), sensitivity_samples=0)))
    return ["montecarlo", "--config", str(cfg), "--study", str(study), "--samples", "5"]


@pytest.mark.slow  # ~5 min on the loaded 2-core machine: both processes compile the rollout
def test_montecarlo_on_two_processes_equals_one(tmp_path):
    """5 samples, batch 2: one process, one device runs 3 vmaps of 2; two processes of two
    devices each run one chunk of 8 indices over the 4-device mesh (each process draws and
    simulates its own 4, the padding included), gathered; process 0 writes."""
    argv = _montecarlo_files(tmp_path)
    one, two, other = tmp_path / "one", tmp_path / "two", tmp_path / "other"
    assert main([*argv, "--out", str(one)]) == 0
    _run_processes(argv, [two, other])
    assert not other.exists()
    a = json.loads((one / "summary.json").read_text())
    b = json.loads((two / "summary.json").read_text())
    assert a["inputs"]["devices"]["process_count"] == 1
    assert b["inputs"]["devices"]["process_count"] == 2
    assert b["inputs"]["devices"]["device_count"] == 4
    # the layout differs by design: 3 vmaps of 2 (6 computed) against one chunk of 8
    assert a["results"]["sizes"].pop("samples_computed") == 6
    assert b["results"]["sizes"].pop("samples_computed") == 8
    _assert_same(a["results"], b["results"])
    assert b["results"]["samples"] == 5 and b["results"]["simulated"] == 5
    # the equilibrium residual is round-off itself (~1e-13 N m): compared absolutely
    _assert_same_arrays(
        one / "samples.npz", two / "samples.npz", atol={"equilibrium_residual": 1e-12}
    )
