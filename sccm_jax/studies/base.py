"""What every study is: the `Study` protocol, its result and its typed paper rows.

A study is a config plus a batched computation over `sim/` and `model/`. The report runner
(`app.report.reproduce`) owns the timing, the progress lines and the report files; a study
computes, draws its figures into the folder it is given and returns a `StudyResult`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, Protocol, TypedDict, runtime_checkable

from sccm_jax.model.arm import Arm

ROW_KEYS = ("quantity", "paper", "model", "difference", "cause")


class PaperRow(NamedTuple):
    """One number set against the paper (a row of the report).

    key: a ``KEY_*`` constant of `studies.paper` when the row fills a number the paper reports
    (the report checks it by key), "" otherwise; quantity: label with unit; paper / model: the
    two values as printed; difference: model against paper; cause: why they differ.
    """

    key: str
    quantity: str
    paper: Any
    model: Any
    difference: str = ""
    cause: str = ""

    def as_dict(self) -> dict:
        """The row as the report stores it (``key`` only when set)."""
        row = {k: getattr(self, k) for k in ROW_KEYS}
        return row | {"key": self.key} if self.key else row


def paper_row(quantity, paper, model, difference="", cause="", key: str = "") -> dict:
    """`PaperRow(...).as_dict()`: the one constructor of report rows."""
    return PaperRow(key, quantity, paper, model, difference, cause).as_dict()


class StudyResult(TypedDict, total=False):
    """What a study returns to the report runner.

    rows: `PaperRow.as_dict()` rows (required); figures: paths of the figures it drew (each
    must exist and be non-empty); notes: lines of prose for the report; further keys are the
    study's own numbers (kept in report.json).
    """

    rows: list[dict]
    figures: list[Path]
    notes: list[str]


@runtime_checkable
class Study(Protocol):
    """A study of the report: a name (its output folder), a title and its computation."""

    name: str
    title: str

    def reproduce(self, arm: Arm, out_dir: Path, quick: bool) -> StudyResult: ...


class PaperStudy(NamedTuple):
    """A `Study` made of a function ``run(arm, out_dir, quick) -> StudyResult``."""

    name: str
    title: str
    run: Callable[[Arm, Path, bool], StudyResult]

    def reproduce(self, arm: Arm, out_dir: Path, quick: bool) -> StudyResult:
        return self.run(arm, out_dir, quick)


@runtime_checkable
class CommandStudy(Protocol):
    """A study run by a command (`sccm identify`, `sccm tune`, ...): its inputs, its computation
    and what is kept of it. The runner (`app.runner.run_command`) times `run`, calls `figures`
    (the study's figures and data files in `out_dir`), writes ``<out>/summary.json`` from
    `inputs` and `summarize` (given the raw result and the wall time of `run` [s]) and returns
    a `CommandResult`; a study never writes summary.json.
    """

    command: str

    def inputs(self) -> dict: ...

    def run(self) -> Any: ...

    def summarize(self, raw: Any, seconds: float) -> dict: ...

    def figures(self, raw: Any, out_dir: Path) -> list[str]: ...

    def lines(self, numbers: dict) -> list[str]: ...


class CommandResult(NamedTuple):
    """What the runner hands back: the summary's numbers (``files`` included), the files the
    study wrote, the lines the command prints, the wall time of `run` [s] and the raw result."""

    command: str
    numbers: dict
    files: list[str]
    lines: list[str]
    seconds: float
    raw: Any = None


# Text of a command's printed lines (`CommandStudy.lines`)


def failure_text(failure: str) -> str:
    """'no failure' or 'FAILED: <reason>' (a rollout's failure field is "none" or the reason)."""
    return "no failure" if failure in ("none", "", None) else f"FAILED: {failure}"


def number_text(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def describe(values: dict) -> str:
    """One line of `key value` pairs for people: underscores to spaces, lists joined, yes/no."""
    parts = []
    for key, v in values.items():
        if isinstance(v, bool):
            text = "yes" if v else "no"
        elif isinstance(v, dict):
            text = ", ".join(f"{k} {_describe_value(x)}" for k, x in v.items())
        else:
            text = _describe_value(v)
        parts.append(f"{key.replace('_', ' ')}: {text}")
    return "; ".join(parts)


def _describe_value(v) -> str:
    if isinstance(v, list | tuple):
        return "none" if not v else "[" + ", ".join(number_text(x) for x in v) + "]"
    return number_text(v)
