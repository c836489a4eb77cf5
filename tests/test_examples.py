"""The examples/ scripts run and say what they should (slow: ~15 s of CPU each, compile included;
also run by .ci/run)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run(name: str, *args: str) -> str:
    env = os.environ | {"PYTHONPATH": str(EXAMPLES.parent), "MPLBACKEND": "Agg"}
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.slow
def test_parameter_sweep():
    out = run("parameter_sweep.py")
    rows = [line.split() for line in out.splitlines() if re.match(r"^\s+\d+\s+\d+\s", line)]
    assert len(rows) == 18 and all(r[-1] == "ok" for r in rows)
    k_x = [float(r[2]) for r in rows if r[1] == "10"]
    assert k_x == sorted(k_x, reverse=True)  # more tension, softer (the active stiffness)


@pytest.mark.slow
def test_tension_tuning_reaches_the_target():
    out = run("tension_tuning.py", "--steps", "120")
    ad, fd = re.search(r"autodiff \[([^\]]+)\], finite difference \[([^\]]+)\]", out).groups()
    for a, f in zip(ad.split(), fd.split(), strict=True):
        assert abs(float(a) - float(f)) <= 1e-6 * abs(float(f))
    miss = float(re.search(r"miss ([\d.]+)%", out).group(1))
    assert miss < 1.0


@pytest.mark.slow
def test_monte_carlo():
    out = run("monte_carlo.py", "--samples", "32")
    assert "32 samples" in out and "0 buckled" in out
    sd = float(re.search(r"f_1: mean [\d.]+ Hz, sd ([\d.]+)", out).group(1))
    assert 0 < sd < 0.5
