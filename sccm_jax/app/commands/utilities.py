"""`sccm configs` and `sccm replay`: the packaged config files, and saved rollouts."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sccm_jax.app.commands import command
from sccm_jax.errors import InputError

# ------------------------------------------------------------------------------------------
# sccm configs, sccm replay
# ------------------------------------------------------------------------------------------


def _configs_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", nargs="?", help="a packaged config to print or copy, e.g. paper")
    p.add_argument("--copy", metavar="DEST", help="copy NAME to DEST (a file or a folder) to edit")
    p.add_argument("--force", action="store_true", help="overwrite DEST if it exists")


@command("configs", "list the packaged config files; print or copy one out to edit", _configs_args)
def cmd_configs(args: argparse.Namespace) -> int:
    from sccm_jax.app import io
    from sccm_jax.config import resources

    if args.name is None:
        if args.copy:
            raise InputError("--copy", "name the config to copy: sccm configs NAME --copy DEST")
        print(f"packaged configs (in {resources.packaged_root()}):")
        for name in resources.packaged_configs():
            print(f"  {name.removesuffix('.toml'):32s} {resources.description(name)}")
        print(
            "pass a name or a path to --config (arms), --scenario or --study; "
            "copy one out to edit: sccm configs NAME --copy DEST"
        )
        return 0
    src = resources.packaged_path(args.name)
    if src is None:
        raise InputError("name", f"no packaged config {args.name!r} (sccm configs lists them)")
    if not args.copy:
        sys.stdout.write(src.read_text())
        return 0
    dest = Path(args.copy)
    if dest.is_dir():
        dest = dest / src.name
    if dest.exists() and not args.force:
        raise InputError("--copy", f"{dest} exists (--force overwrites it)")
    io.write_text(dest, src.read_text())
    print(
        f"copied {args.name} to {dest}: edit it, then pass --config {dest} (or --study/--scenario)"
    )
    return 0


def _replay_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="a saved rollout: trajectory.npz (simulate) or series.npz (slit)")
    p.add_argument("--speed", type=float, default=1.0, help="playback speed (x real time)")
    p.add_argument("--loop", action="store_true", help="play again until the window is closed")
    p.add_argument(
        "--animation", metavar="FILE", help="write a .gif or .mp4 instead of opening the viewer"
    )


@command(
    "replay", "replay a saved rollout in the MuJoCo viewer (or write an animation)", _replay_args
)
def cmd_replay(args: argparse.Namespace) -> int:
    import sccm_jax as sj
    from sccm_jax.app import render

    arm = sj.load_arm(args.config)
    if args.speed <= 0:
        raise InputError("--speed", f"must be positive, got {args.speed}")
    if args.animation:
        rollout = render.load_rollout(args.file)
        res = render.render_rollout(
            arm,
            rollout["time"],
            rollout["theta"],
            args.animation,
            slit=rollout["slit"],
            speed=args.speed,
        )
        print(
            f"wrote {res['path']}: {res['frames']} frames, {res['width']} x {res['height']} "
            f"({res['backend']} renderer)"
        )
        return 0
    render.replay(args.file, arm, speed=args.speed, loop=args.loop)
    return 0
