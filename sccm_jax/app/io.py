"""Result files: atomic writes, summaries with their inputs and the software versions."""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from sccm_jax.app import interrupt


def versions() -> dict[str, str]:
    """Versions of Python and of the packages that produce results."""
    import jax
    import mujoco

    import sccm_jax

    out = {"python": platform.python_version(), "sccm_jax": sccm_jax.__version__}
    out["jax"], out["mujoco"] = jax.__version__, mujoco.__version__
    out["numpy"] = np.__version__
    out["backend"] = jax.default_backend()
    return out


def _atomic(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with interrupt.temporary(tmp):  # removed if the process is interrupted meanwhile
        try:
            with os.fdopen(fd, "wb") as fh:
                write(fh)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return path


def print_progress(line: str) -> None:
    """Progress reporter for long runs (`sim.rollout.simulate_plan`'s `progress`): one line on
    stderr. The simulation layer only calls the callback it is given; printing happens here."""
    import sys

    print(f"  simulate: {line}", file=sys.stderr, flush=True)


def to_jsonable(obj: Any) -> Any:
    """Arrays and NumPy scalars to lists and floats; non-finite floats to strings."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "__array__") and not isinstance(obj, str | bytes):
        arr = np.asarray(obj)
        return to_jsonable(arr.tolist()) if arr.ndim else to_jsonable(arr.item())
    if isinstance(obj, float) and not np.isfinite(obj):
        return str(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_text(path: Path, text: str) -> Path:
    return _atomic(path, lambda fh: fh.write(text.encode()))


def write_bytes(path: Path, data: bytes) -> Path:
    return _atomic(path, lambda fh: fh.write(data))


def write_json(path: Path, data: Any) -> Path:
    return write_text(path, json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")


def write_npz(path: Path, **arrays: Any) -> Path:
    return _atomic(path, lambda fh: np.savez(fh, **{k: np.asarray(v) for k, v in arrays.items()}))


def write_csv(path: Path, header: list[str], rows) -> Path:
    lines = [",".join(header)]
    lines += [",".join(f"{float(x):.10g}" for x in row) for row in np.asarray(rows)]
    return write_text(path, "\n".join(lines) + "\n")


def save_figure(fig, path: Path) -> Path:
    """Save a matplotlib figure atomically (PNG) and close it."""
    import io

    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return write_bytes(path, buf.getvalue())


def study_inputs(study, config: str, arm, **extra) -> dict:
    """The inputs block of a study's summary: its file, its fields (a dataclass), the arm config,
    the arm's name, the seed, then `extra`."""
    import dataclasses

    inputs = {
        "study_file": study.source,
        "study": dataclasses.asdict(study),
        "config": config,
        "arm": arm.name,
        "seed": study.seed,
    }
    return {**inputs, **extra}


def write_summary(out_dir: Path, command: str, inputs: dict, results: dict) -> Path:
    """``summary.json``: the command, its inputs, its key numbers and the versions."""
    return write_json(
        Path(out_dir) / "summary.json",
        {"command": command, "inputs": inputs, "results": results, "versions": versions()},
    )


# -- one run per output folder --------------------------------------------------------------

MARKER = ".sccm-run.json"  # written first into every run's folder: what wrote it, and when
_OURS = (MARKER, "summary.json", "report.json")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _acquire_lock(lock: Path, out: Path) -> None:
    from sccm_jax.errors import InputError

    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                pid = int(lock.read_text().split()[0])
            except (OSError, ValueError, IndexError):
                pid = -1
            if pid > 0 and not _pid_alive(pid):  # a stale lock of a killed run
                lock.unlink(missing_ok=True)
                continue
            raise InputError(
                "--out", f"{out} is being written by another sccm run (pid {pid}, lock {lock})"
            ) from None
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        return
    raise InputError("--out", f"cannot take the lock {lock}")


@contextlib.contextmanager
def run_folder(out: Path, command: str):
    """The output folder of one run: never two runs mixed, never a partial run left.

    A lock file beside it (``.<name>.lock``, with the pid) refuses a concurrent second writer.
    An earlier run's folder (one holding `MARKER`, ``summary.json`` or ``report.json``; any
    other non-empty folder is refused, so ``--out ~`` moves nothing) is moved aside; the run
    writes into a fresh folder; on success the earlier one is deleted, on an error or an
    interrupt (`interrupt.on_interrupt`) the partial folder is deleted and the earlier one put
    back."""
    from sccm_jax.errors import InputError

    out = Path(out)
    here = Path.cwd().resolve()
    if out.resolve() in (here, *here.parents, Path.home().resolve()):
        raise InputError("--out", f"{out} is the working folder, one above it or the home folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    lock = out.parent / f".{out.name}.lock"
    _acquire_lock(lock, out)
    backup = out.parent / f".{out.name}.previous-{os.getpid()}"
    state = {"created": False}

    def restore() -> None:
        if state["created"] and out.exists():  # only ever the folder this run made
            shutil.rmtree(out, ignore_errors=True)
        if backup.exists():
            os.replace(backup, out)
        lock.unlink(missing_ok=True)

    try:
        if out.exists():
            if not out.is_dir():
                raise InputError("--out", f"{out} exists and is not a folder")
            entries = [p.name for p in out.iterdir()]
            if entries and not any(name in entries for name in _OURS):
                raise InputError(
                    "--out",
                    f"{out} is a non-empty folder that no sccm run wrote (no {MARKER}): "
                    "choose an empty or new folder",
                )
            os.replace(out, backup)
        out.mkdir()
        state["created"] = True
        write_json(out / MARKER, {"command": command, "pid": os.getpid()})
    except BaseException:
        restore()
        raise
    with interrupt.on_interrupt(restore):
        try:
            yield out
        except BaseException:
            restore()
            raise
    shutil.rmtree(backup, ignore_errors=True)
    lock.unlink(missing_ok=True)
