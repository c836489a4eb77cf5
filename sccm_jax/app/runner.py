"""The one runner of every command's study: timing, figures and ``<out>/summary.json``."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from sccm_jax.app import io
from sccm_jax.batch import is_writer
from sccm_jax.studies.base import CommandResult, CommandStudy


def run_command(
    study: CommandStudy, out_dir: Path, extras: Callable[[Path], list] | None = None
) -> CommandResult:
    """Run `study` (`studies.base.CommandStudy`), have it draw its figures and write its data
    files into `out_dir`, and write ``out_dir/summary.json`` (command, inputs, numbers with
    ``files``, versions). Several processes (`jax.distributed`): every process runs and
    summarizes, process 0 (`batch.is_writer`) alone writes. extras(out_dir): files the app adds
    after the study's (an animation), listed with them."""
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    raw = study.run()
    seconds = time.perf_counter() - t0
    numbers = study.summarize(raw, seconds)
    files: list[str] = []
    if is_writer():  # several processes: every one holds the results, one writes
        files = [str(f) for f in study.figures(raw, out_dir)]
        files += [str(f) for f in (extras(out_dir) if extras is not None else [])]
        numbers["files"] = files
        io.write_summary(out_dir, study.command, study.inputs(), numbers)
    return CommandResult(study.command, numbers, files, study.lines(numbers), seconds, raw)


def print_result(result: CommandResult, out_dir: Path) -> None:
    """The command's lines, then where its files went (process 0 only: the others print
    nothing)."""
    if not is_writer():
        return
    for line in result.lines:
        print(line)
    print(f"wrote {', '.join(result.files)} and summary.json to {out_dir}")
