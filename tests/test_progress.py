"""Progress lines: counts, ETA, heartbeat of an uncounted phase, --quiet."""

import time

from sccm_jax.app import progress


def test_progress_prints_counts_and_eta(capsys):
    p = progress.Progress("samples", 4, interval=0.0)
    p.start -= 10.0  # as if 10 s had passed
    p.update(1)
    err = capsys.readouterr().err
    assert "samples: 1/4 (25 %)" in err and "10 s elapsed" in err and "ETA 30 s" in err
    p.update(4)
    assert "ETA" not in capsys.readouterr().err  # finished: no ETA
    p.close()
    assert "samples: done in" in capsys.readouterr().err


def test_eta_can_leave_out_the_first_item(capsys):
    p = progress.Progress("chunks", 5, interval=0.0, exclude_first=True)
    p.update(1)
    assert "ETA" not in capsys.readouterr().err  # compile-heavy first chunk: no rate yet
    p._first = (p._first[0] - 4.0, 1)  # the next chunk took 2 s each
    p.update(3)
    assert "ETA 4 s" in capsys.readouterr().err


def test_phase_heartbeat_and_quiet(capsys):
    with progress.phase("compiling", heartbeat=0.05, expected=100.0):
        time.sleep(0.2)
    err = capsys.readouterr().err
    assert "compiling (last time 1 min 40 s) ..." in err and "elapsed, ETA" in err
    assert "compiling: done after" in err
    progress.set_quiet(True)
    try:
        with progress.phase("compiling", heartbeat=0.01):
            time.sleep(0.05)
        progress.Progress("x", 2, interval=0.0).update(1)
        assert capsys.readouterr().err == ""
    finally:
        progress.set_quiet(False)


def test_phase_eta_from_the_last_run(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    with progress.phase("slit", key="slit/test", heartbeat=60):
        time.sleep(0.01)
    assert "last time" not in capsys.readouterr().err  # first run: no estimate
    assert 0 < progress.last_duration("slit/test") < 5
    with progress.phase("slit", key="slit/test", heartbeat=60):
        pass
    assert "slit (last time 0 s) ..." in capsys.readouterr().err
    with progress.phase("slow", expected=0.01, heartbeat=0.05):
        time.sleep(0.12)
    assert "longer than last time (0 s)" in capsys.readouterr().err
    try:
        with progress.phase("slit", key="slit/fail", heartbeat=60):
            raise RuntimeError
    except RuntimeError:
        pass
    assert progress.last_duration("slit/fail") is None  # a failed phase is no estimate


def test_format_seconds():
    assert progress.format_seconds(42.4) == "42 s"
    assert progress.format_seconds(185) == "3 min 05 s"
    assert progress.format_seconds(3720) == "1 h 02 min"
