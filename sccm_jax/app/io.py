"""Result files: atomic writes, summaries with their inputs and the software versions."""

from __future__ import annotations

import json
import os
import platform
import tempfile
from pathlib import Path
from typing import Any

import numpy as np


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
