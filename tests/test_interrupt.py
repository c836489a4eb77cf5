"""Ctrl-C and SIGTERM of the `sccm` command (sccm_jax/app/interrupt.py, issue 17): exit status 130
(SIGINT) or 143 (SIGTERM) within 2 s at any point, one line on stderr, no traceback, no
"Exception ignored", no segfault, complete earlier results and no partial files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sccm_jax.app import interrupt

ROOT = Path(__file__).resolve().parents[1]
EXIT_WITHIN_S = 2.0


def _start(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.Popen(
        [sys.executable, "-m", "sccm_jax.cli", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,  # progress lines go to stderr: one stream to wait on
        text=True,
    )


def _signal_and_check(proc: subprocess.Popen, sig: int) -> str:
    proc.send_signal(sig)
    try:
        err, _ = proc.communicate(timeout=EXIT_WITHIN_S)  # stdout and stderr together
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"still running {EXIT_WITHIN_S} s after {signal.Signals(sig).name}")
    if proc.returncode == 0:  # finished before the signal: nothing to check at this point
        return "finished"
    assert proc.returncode == interrupt.exit_status(sig), (proc.returncode, err[-2000:])
    assert f"interrupted ({signal.Signals(sig).name})" in err
    for bad in ("Traceback", "Exception ignored", "Segmentation fault", "Fatal Python error"):
        assert bad not in err, err[-2000:]
    return "interrupted"


def _no_partial_files(folder: Path) -> None:
    if not folder.exists():
        return
    leftovers = [p.name for p in folder.rglob("*") if p.name.endswith(".tmp")]
    assert not leftovers, leftovers
    for p in folder.rglob("*.json"):
        json.loads(p.read_text())  # every file there is complete


KINEMATICS = ["kinematics", "--segment-angles-deg", "10,0,0,10,5,5,0,0,3,3"]


@pytest.mark.parametrize("delay_s", [0.3, 1.0, 2.0, 4.0])
def test_sigint_during_kinematics_exits_130(delay_s, tmp_path):
    """From the interpreter's start (imports, JAX's gc callback), through compiling, to the
    computation: every point exits 130 (it used to be swallowed at 1-3 s and exit 0)."""
    proc = _start([*KINEMATICS, "--out", str(tmp_path / "k")])
    time.sleep(delay_s)
    _signal_and_check(proc, signal.SIGINT)
    _no_partial_files(tmp_path / "k")


@pytest.mark.parametrize("delay_s", [0.5, 3.0])
def test_sigterm_exits_143(delay_s, tmp_path):
    proc = _start([*KINEMATICS, "--out", str(tmp_path / "k")])
    time.sleep(delay_s)
    _signal_and_check(proc, signal.SIGTERM)
    _no_partial_files(tmp_path / "k")


def _wait_for_line(proc: subprocess.Popen, marker: str, limit: int = 3000) -> list[str]:
    lines = []
    for _ in range(limit):
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if marker in line:
            return lines
    proc.kill()
    proc.communicate()
    pytest.fail(f"{marker!r} never printed: {''.join(lines)[-2000:]}")


@pytest.mark.parametrize("pause_s", [0.0, 1.5])
def test_sigint_during_reproduce_restores_the_earlier_run(pause_s, tmp_path):
    """`sccm reproduce --quick` signalled after its first study finished, as the second starts
    (pause 0) or compiles (1.5 s later): exit 130 at once; the output folder is the earlier
    run's, complete and alone (no partial study, no report, no temp file, no lock)."""
    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.json").write_text('{"earlier": true}')
    proc = _start(["reproduce", "--quick", "--only", "kinematics,fig7", "--out", str(out)])
    _wait_for_line(proc, "[2/2] fig7")
    assert (out / "kinematics" / "kinematics.json").is_file()  # the run writes into --out
    time.sleep(pause_s)
    if _signal_and_check(proc, signal.SIGINT) == "finished":
        pytest.skip("the study finished before the signal")
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]
    assert json.loads((out / "report.json").read_text()) == {"earlier": True}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]  # no backup, no lock
    _no_partial_files(out)


def test_install_and_uninstall_restore_the_handlers():
    before = signal.getsignal(signal.SIGINT)
    assert interrupt.install("test") is True
    try:
        assert signal.getsignal(signal.SIGINT) is not before
        assert interrupt.install("again") is False  # idempotent
    finally:
        interrupt.uninstall()
    assert signal.getsignal(signal.SIGINT) is before
    assert not interrupt.installed()


def test_temporary_files_are_registered_only_while_written(tmp_path):
    from sccm_jax.app import io

    io.write_json(tmp_path / "a.json", {"x": 1})
    assert not interrupt._pending
    with interrupt.temporary(tmp_path / "b.tmp") as p:
        assert str(p) in interrupt._pending
    assert not interrupt._pending


def test_a_signal_after_the_command_returned_leaves_its_status():
    """A signal while the interpreter exits (the command has returned, its files are complete)
    is ignored: the status stays the command's (it used to be -2, killed by SIGINT, when the
    signal came after CPython had put the default handlers back; CI, session 5)."""
    script = (
        "import atexit, os, signal, sys, time\n"
        # registered before `install`, so it runs after the exit hook that `install` registers
        "atexit.register(lambda: (os.kill(os.getpid(), signal.SIGINT), time.sleep(0.3),"
        " os.kill(os.getpid(), signal.SIGTERM), time.sleep(0.3), print('alive')))\n"
        "from sccm_jax.app import interrupt\n"
        "assert interrupt.install('test')\n"
        "sys.exit(3)\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 3, (done.returncode, done.stderr[-2000:])
    assert "alive" in done.stdout
    assert "interrupted" not in done.stderr
