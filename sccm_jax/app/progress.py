"""Progress lines with elapsed time and ETA on stderr (the app layer's only progress printer).

`Progress` counts work items (chunks, samples, studies) and prints ``label: 3/8 (38 %), 12 s
elapsed, ETA 20 s`` at most every `interval` seconds; `phase` wraps work that cannot be counted
(a compilation, a linear solve) and prints a heartbeat while it runs. ``set_quiet(True)``
(``--quiet``) silences both; errors and results are printed elsewhere.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time

_QUIET = False


def set_quiet(quiet: bool) -> None:
    global _QUIET
    _QUIET = bool(quiet)


def quiet() -> bool:
    return _QUIET


def format_seconds(seconds: float) -> str:
    """'42 s', '3 min 05 s', '1 h 02 min'."""
    seconds = max(float(seconds), 0.0)
    if seconds < 60:
        return f"{seconds:.0f} s"
    minutes, sec = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes} min {sec:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def emit(line: str) -> None:
    """One progress line on stderr (nothing with --quiet)."""
    if not _QUIET:
        print(line, file=sys.stderr, flush=True)


class Progress:
    """Count-based progress of `total` items; call `update(done)` after each; `close()` at the
    end prints the total time. ETA = elapsed / done * (total - done), from the first update on
    (the first item often includes compilation: `exclude_first` measures the rate after it)."""

    def __init__(self, label: str, total: int, interval: float = 2.0, exclude_first: bool = False):
        self.label, self.total, self.interval = label, max(int(total), 1), interval
        self.exclude_first = exclude_first
        self.start = time.perf_counter()
        self._last = -float("inf")
        self._first: tuple[float, int] | None = None
        self.done = 0

    def eta(self, now: float) -> float | None:
        if self.done <= 0:
            return None
        if self.exclude_first and self._first is not None and self.done > self._first[1]:
            t0, n0 = self._first
            rate = (now - t0) / (self.done - n0)
        elif self.exclude_first:
            return None
        else:
            rate = (now - self.start) / self.done
        return rate * (self.total - self.done)

    def update(self, done: int, total: int | None = None) -> None:
        now = time.perf_counter()
        if total is not None:
            self.total = max(int(total), 1)
        self.done = int(done)
        if self._first is None:
            self._first = (now, self.done)
        if now - self._last < self.interval and self.done < self.total:
            return
        self._last = now
        eta = self.eta(now)
        tail = "" if eta is None or self.done >= self.total else f", ETA {format_seconds(eta)}"
        emit(
            f"  {self.label}: {self.done}/{self.total} ({100 * self.done / self.total:.0f} %), "
            f"{format_seconds(now - self.start)} elapsed{tail}"
        )

    def close(self) -> float:
        wall = time.perf_counter() - self.start
        emit(f"  {self.label}: done in {format_seconds(wall)}")
        return wall


def _timings_file():
    import os
    from pathlib import Path

    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sccm_jax" / "timings.json"


def last_duration(key: str) -> float | None:
    """Seconds the phase `key` took the last time it finished on this machine (None: never)."""
    import json

    try:
        value = json.loads(_timings_file().read_text()).get(key)
    except (OSError, ValueError):
        return None
    return float(value) if isinstance(value, int | float) else None


def _store_duration(key: str, seconds: float) -> None:
    import json

    path = _timings_file()
    try:
        data = json.loads(path.read_text()) if path.exists() else {}
        data[key] = round(seconds, 2)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1, sort_keys=True))
    except (OSError, ValueError):
        pass  # timings are a convenience: never fail a run for them


@contextlib.contextmanager
def phase(
    label: str, heartbeat: float = 10.0, expected: float | None = None, key: str | None = None
):
    """``with phase("compiling the rollout"):`` prints the label, then every `heartbeat` seconds
    (every 30 s after the first minute) the elapsed time and an ETA, then the time taken. The
    ETA comes from `expected` seconds or, with a `key`, from the last time this phase finished
    on this machine (stored in the user cache folder, ``sccm_jax/timings.json``); none on a
    first run."""
    if expected is None and key is not None:
        expected = last_duration(key)
    start = time.perf_counter()
    stop = threading.Event()
    note = "" if expected is None else f" (last time {format_seconds(expected)})"
    emit(f"  {label}{note} ...")

    def beat() -> None:
        # every `heartbeat` s in the first minute, then every 30 s (or `heartbeat` if longer)
        while not stop.wait(heartbeat if time.perf_counter() - start < 60 else max(heartbeat, 30)):
            elapsed = time.perf_counter() - start
            if expected is None:
                eta = ""
            elif elapsed < expected:
                eta = f", ETA {format_seconds(expected - elapsed)}"
            else:
                eta = f", longer than last time ({format_seconds(expected)})"
            emit(f"  {label}: {format_seconds(elapsed)} elapsed{eta}")

    thread = threading.Thread(target=beat, daemon=True)
    if not _QUIET:
        thread.start()
    ok = False
    try:
        yield
        ok = True
    finally:
        stop.set()
        wall = time.perf_counter() - start
        emit(f"  {label}: {'done' if ok else 'stopped'} after {format_seconds(wall)}")
        if ok and key is not None:
            _store_duration(key, wall)
