"""`sccm` command line: argument parsing, output folders and summaries; the work is the library's.

Conventions of every command: ``--config`` (default configs/paper.toml), ``--out DIR`` (default
``out/<command>``) holding ``summary.json`` with the inputs and key numbers, exit code 0 only on
success, errors as one line unless ``--debug``. This module builds the parser and runs one
command (`main`); the commands themselves are registered by the modules of `app/commands/`.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from sccm_jax.app import commands, interrupt

# importing the command groups registers their commands, in this order (that of `sccm --help`)
from sccm_jax.app.commands import arm, dynamics, studies, utilities  # noqa: F401
from sccm_jax.config.arm import DEFAULT_CONFIG
from sccm_jax.errors import InputError, SccmError


def build_parser() -> argparse.ArgumentParser:
    from sccm_jax import __version__

    parser = argparse.ArgumentParser(
        prog="sccm", description="Differentiable simulator of cable-driven continuous manipulators"
    )
    parser.add_argument("--version", action="version", version=f"sccm_jax {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (add_args, _, help_text) in commands._COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument(
            "--config", default=DEFAULT_CONFIG, help=f"arm config TOML (default {DEFAULT_CONFIG})"
        )
        p.add_argument("--out", default=None, help=f"output folder (default out/{name})")
        p.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
        p.add_argument(
            "--no-cache",
            action="store_true",
            help="no persistent compilation cache (default: on, in $XDG_CACHE_HOME/sccm_jax/jax "
            "or ~/.cache/sccm_jax/jax; SCCM_NO_CACHE=1 also turns it off)",
        )
        p.add_argument(
            "--quiet", action="store_true", help="no progress lines (results and errors only)"
        )
        add_args(p)
    return parser


def _join_negative_values(argv: list[str]) -> list[str]:
    """'--opt -1,2' -> '--opt=-1,2': argparse would read a leading '-' as an option."""
    out: list[str] = []
    for tok in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and re.match(r"^-[\d.]", tok):
            out[-1] = f"{out[-1]}={tok}"
        else:
            out.append(tok)
    return out


def check_common_options(args: argparse.Namespace) -> None:
    """Options shared by several commands, checked before anything is loaded or computed:
    ``--out`` (not empty, not an existing file), ``--seed`` (0 .. 2**32 - 1, as in a study
    file), ``--samples`` (1 .. config.fields.SAMPLES_MAX)."""
    from sccm_jax.config.fields import SAMPLES_MAX, SEED_MAX

    out = getattr(args, "out", None)
    if out is not None:
        if not out.strip():
            raise InputError("--out", "must not be empty (leave it out for the default)")
        if Path(out).exists() and not Path(out).is_dir():
            raise InputError("--out", f"{out} exists and is not a folder")
    seed = getattr(args, "seed", None)
    if seed is not None and not 0 <= seed <= SEED_MAX:
        raise InputError("--seed", f"must be an integer in [0, 2**32 - 1], got {seed}")
    samples = getattr(args, "samples", None)
    if samples is not None and not 1 <= samples <= SAMPLES_MAX:
        raise InputError("--samples", f"must be in [1, {SAMPLES_MAX:g}], got {samples}")


def main(argv: list[str] | None = None) -> int:
    """Run one command; exit status 0 on success, 2 on bad input, 130 / 143 when interrupted
    by SIGINT / SIGTERM (sccm_jax/app/interrupt.py: immediate, complete files only)."""
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(_join_negative_values(argv))
    _, handler, _ = commands._COMMANDS[args.command]
    from sccm_jax.app import compile_cache, progress

    compile_cache.setup(no_cache=args.no_cache)
    progress.set_quiet(args.quiet)
    ours = interrupt.install(f"sccm {args.command}")
    try:
        check_common_options(args)
        import contextlib

        from sccm_jax.app import distributed, io

        # one folder per run, owned by process 0 (the others write nothing)
        writer = distributed.writes_output(args)
        folder = (
            io.run_folder(commands.out_dir(args), args.command)
            if writer
            else contextlib.nullcontext()
        )
        with folder:
            return handler(args)
    except (SccmError, OSError) as e:
        if args.debug:
            raise
        print(f"sccm {args.command}: error: {e}", file=sys.stderr)
        return 2
    finally:
        if ours:  # called in-process (tests): give the caller its handlers back
            interrupt.uninstall()


if __name__ == "__main__":
    sys.exit(main())
