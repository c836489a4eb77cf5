"""The `sccm` commands: the registry (`command`) and the helpers the command groups share.

One module per group of commands registers its handlers with `command` when imported
(`app/cli.py` imports them all): `arm` (kinematics, export-mjcf), `dynamics` (sweep, simulate,
slit), `studies` (montecarlo, tune, identify, reproduce), `utilities` (configs, replay). Each
command is a ``_<name>_args(parser)`` function adding its options and a ``cmd_<name>(args)``
handler returning the exit status.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sccm_jax.errors import InputError

Handler = Callable[[argparse.Namespace], int]
_COMMANDS: dict[str, tuple[Callable[[argparse.ArgumentParser], None], Handler, str]] = {}


def command(name: str, help: str, args: Callable[[argparse.ArgumentParser], None] | None = None):
    """Register a handler as ``sccm <name>``; `args` adds the command's own options."""

    def register(handler: Handler) -> Handler:
        _COMMANDS[name] = (args or (lambda p: None), handler, help)
        return handler

    return register


def parse_floats(text: str, name: str, count: int | None = None) -> np.ndarray:
    """'1,2,3' -> array; InputError naming the option when malformed or of the wrong length."""
    try:
        vals = np.asarray([float(v) for v in text.replace(" ", "").split(",") if v != ""])
    except ValueError:
        raise InputError(name, f"expected comma-separated numbers, got {text!r}") from None
    if count is not None and vals.size != count:
        raise InputError(name, f"expected {count} numbers, got {vals.size}")
    if not np.all(np.isfinite(vals)):
        raise InputError(name, "values must be finite")
    return vals


def write_animation(args: argparse.Namespace, arm, rollout: Path, out: Path) -> Path | None:
    """`render.animate_file` of a saved rollout into `out` (unless --no-animation); one line."""
    if getattr(args, "no_animation", False):
        return None
    import time

    from sccm_jax.app import render

    start = time.perf_counter()
    res = render.animate_file(arm, rollout, out)
    how = res["backend"] + (" (no OpenGL: matplotlib fallback)" if res["fallback_reason"] else "")
    print(
        f"animation {res['path']}: {res['frames']} frames, {how}, "
        f"{time.perf_counter() - start:.1f} s"
    )
    return res["path"]


def _animation_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--no-animation", action="store_true", help="skip the GIF of the rollout (animation.gif)"
    )


def _phase(args: argparse.Namespace, label: str, *inputs):
    """A progress phase of this command: heartbeat lines, ETA from its last run with the same
    config, inputs and --quick (app.progress)."""
    from sccm_jax.app.progress import phase

    quick = "quick" if getattr(args, "quick", False) else "full"
    return phase(label, key=":".join([args.command, str(args.config), *map(str, inputs), quick]))


def out_dir(args: argparse.Namespace) -> Path:
    return Path(args.out) if args.out else Path("out") / args.command
