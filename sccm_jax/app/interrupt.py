"""Ctrl-C and SIGTERM for the `sccm` command line: exit at once, cleanly, at any point.

Why not Python's default (a ``KeyboardInterrupt`` raised in the main thread): the main thread of
a study spends most of its time inside XLA (compiling, or waiting for a device result), where
Python handlers do not run, so the exception comes only when that call returns (tens of
seconds). When it comes, it is raised wherever the interpreter happens to be: inside JAX's
garbage-collection callback (``_xla_gc_callback``) it is printed as "Exception ignored" and
swallowed, and the run goes on and exits 0; unwinding out of the middle of JAX and then
finalizing the interpreter while XLA's threads are still compiling or executing segfaults.

What this does instead (`install`, from the CLI's first line; stdlib only, so it can be
installed before JAX is imported). For SIGINT and SIGTERM:

* a Python handler that never raises: it terminates at once (below) when the main thread is in
  Python code;
* ``signal.set_wakeup_fd``: CPython's C-level handler writes the signal number to a pipe as the
  signal arrives, whichever thread is running; a daemon watcher thread blocked on that pipe
  terminates within milliseconds even while the main thread sits in XLA (XLA releases the
  GIL while it compiles and runs; a C call that kept the GIL longer would delay it).

Terminating: remove the temporary files registered by `temporary` (the atomic writers of
`io`: a result file is either complete or absent), flush stdout and stderr, print one line,
and ``os._exit``: no Python unwinding and no interpreter finalization, so nothing half-done
in JAX or XLA can run or crash afterwards. Exit status: 130 for SIGINT, 143 for SIGTERM
(128 + signal number, the shell convention). Files already complete stay as they are.

After the command has returned (`atexit`, registered by `install` before JAX is imported, so it
runs after JAX's own exit hooks), both signals are ignored: the results are complete, and the
process exits with the command's status. Without this, a signal in the last part of
interpreter finalization, after CPython has put back the default handlers, kills the process
with the signal (a status of -2 to a parent) although it had finished.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import select
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143}

_lock = threading.Lock()
_pending: set[str] = set()
_state: dict = {}  # installed: previous handlers, wakeup fds, watcher, label


def exit_status(signum: int) -> int:
    """The process exit status for a terminating signal: 128 + its number."""
    return EXIT_STATUS.get(signum, 128 + int(signum))


@contextlib.contextmanager
def temporary(path) -> Iterator[Path]:
    """Register `path` (a file being written) for removal if the process is interrupted."""
    key = str(path)
    _pending.add(key)
    try:
        yield Path(path)
    finally:
        _pending.discard(key)


_cleanups: list = []  # callables run on interruption (e.g. restore an output folder), last first


@contextlib.contextmanager
def on_interrupt(cleanup) -> Iterator[None]:
    """Run `cleanup()` if the process is interrupted inside the block (fast file operations
    only: it runs just before ``os._exit``)."""
    _cleanups.append(cleanup)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            _cleanups.remove(cleanup)


def _terminate(signum: int) -> None:
    """Remove pending temporary files, run the cleanups, flush, report and ``os._exit``."""
    _lock.acquire()  # a second caller waits here until the process is gone
    for path in list(_pending):
        with contextlib.suppress(OSError):
            os.unlink(path)
    for cleanup in reversed(list(_cleanups)):
        with contextlib.suppress(Exception):
            cleanup()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # e.g. reentrant flush inside a print
            stream.flush()
    name = signal.Signals(signum).name
    with contextlib.suppress(OSError):
        os.write(2, f"{_state.get('label', 'sccm')}: interrupted ({name})\n".encode())
    os._exit(exit_status(signum))


def _handler(signum, frame) -> None:
    _terminate(signum)


def _watch(read_fd: int, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            select.select([read_fd], [], [])
            data = os.read(read_fd, 64)
        except BlockingIOError:
            continue
        except OSError:
            return
        for signum in data:
            if signum in SIGNALS and not stop.is_set():
                _terminate(signum)


def _ignore_late_signals() -> None:
    """At interpreter exit (the command has returned): ignore SIGINT / SIGTERM from now on."""
    if not _state:  # uninstalled (in-process use): the caller's handlers stay
        return
    for s in SIGNALS:
        with contextlib.suppress(ValueError, OSError):
            signal.signal(s, signal.SIG_IGN)


def installed() -> bool:
    return bool(_state)


def install(label: str = "sccm") -> bool:
    """Install the handlers (main thread only; idempotent). Returns whether this call did it.

    label: the program name in the one-line message (e.g. ``sccm kinematics``)."""
    if threading.current_thread() is not threading.main_thread():
        return False
    if _state:
        _state["label"] = label
        return False
    read_fd, write_fd = os.pipe()
    os.set_blocking(read_fd, False)
    os.set_blocking(write_fd, False)
    previous_fd = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    previous = {s: signal.signal(s, _handler) for s in SIGNALS}
    stop = threading.Event()
    watcher = threading.Thread(
        target=_watch, args=(read_fd, stop), name="sccm-interrupt", daemon=True
    )
    _state.update(
        label=label,
        previous=previous,
        previous_fd=previous_fd,
        fds=(read_fd, write_fd),
        stop=stop,
        watcher=watcher,
    )
    watcher.start()
    atexit.register(_ignore_late_signals)
    return True


def uninstall() -> None:
    """Restore the previous handlers (used when `cli.main` is called in-process, e.g. tests)."""
    if not _state or threading.current_thread() is not threading.main_thread():
        return
    for s, h in _state["previous"].items():
        signal.signal(s, h)
    signal.set_wakeup_fd(_state["previous_fd"])
    _state["stop"].set()
    with contextlib.suppress(OSError):
        os.write(_state["fds"][1], b"\0")  # wake the watcher: it sees `stop` and returns
    _state["watcher"].join(timeout=1.0)
    for fd in _state["fds"]:
        with contextlib.suppress(OSError):
            os.close(fd)
    _state.clear()
    atexit.unregister(_ignore_late_signals)


def launched_as_cli() -> bool:
    """Whether this process is the `sccm` command (console script or ``python -m sccm_jax...``).

    Checked while `sccm_jax` is first imported, so the handlers are in place before JAX is:
    under ``python -m`` the interpreter sets ``sys.argv[0]`` to ``"-m"`` while it imports the
    module's parent packages."""
    argv0 = sys.argv[0] if sys.argv else ""
    return argv0 == "-m" or Path(argv0).name == "sccm"
