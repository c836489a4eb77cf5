"""`sccm reproduce`: run every study of the paper; write the report to out/reproduce/ (--out).

Each study is a `studies.base.Study` (here a `PaperStudy` around a function
``reproduce(arm, out_dir, quick) -> StudyResult``, imported directly); a row is a
`studies.base.PaperRow` (``quantity, paper, model, difference, cause`` and, for a number the
paper reports, a ``key`` of `studies.paper`). A failed study is recorded in the report and the
others still run. This runner owns the timing, the progress lines and the report files (written
atomically); each study writes its figures under ``<out>/<study name>/``. The verdicts, the arm
tables and the Markdown / HTML writers: `app/report_format.py`.
"""

from __future__ import annotations

import functools
import time
import traceback
from pathlib import Path

from sccm_jax.app import io, progress
from sccm_jax.app.report_format import (  # _md_cell: re-exported (tests)
    _fmt,
    _html,
    _markdown,
    _md_cell,  # noqa: F401
    arm_summary,
    assumed_values,
    row_verdict,
)
from sccm_jax.config.arm import DEFAULT_CONFIG, load_arm
from sccm_jax.config.fields import resolve_path
from sccm_jax.studies import (
    hysteresis,
    identify,
    kinematics,
    paper,
    slit,
    stiffness_paper,
    trajectory,
)
from sccm_jax.studies.base import ROW_KEYS, PaperStudy


def _slit_on_paper_scale(arm, out_dir: Path, quick: bool):
    """The slit study with its scenario scaled from the paper arm (read here, in the app)."""
    return slit.reproduce(arm, out_dir, quick, reference=load_arm(DEFAULT_CONFIG))


# the studies of the report, in report order (name: output folder and report.json key)
STUDIES: dict[str, PaperStudy] = {
    s.name: s
    for s in (
        PaperStudy(
            "kinematics",
            "Kinematics of the paper configuration (Sec. 2, Eq. 33)",
            kinematics.reproduce,
        ),
        PaperStudy(
            "fig7",
            "End stiffness at the Eq. 33 configuration (Sec. 5.1, Eq. 35, Fig. 7)",
            stiffness_paper.fig7,
        ),
        PaperStudy(
            "fig8_table3",
            "Stiffness factor against driving tension (Sec. 5.2, Fig. 8, Table 3)",
            stiffness_paper.fig8_table3,
        ),
        PaperStudy(
            "fig9",
            "Natural frequencies against driving tension (Sec. 5.3, Eq. 36, Fig. 9)",
            stiffness_paper.fig9,
        ),
        PaperStudy(
            "capstan_hysteresis",
            "Capstan friction hysteresis of a bend-and-return cycle (Sec. 4.1, Eq. 30)",
            hysteresis.reproduce,
        ),
        PaperStudy(
            "trajectory",
            "Task-trajectory dynamics: cable lengths, joint angles, tensions "
            "(Sec. 5.4, Fig. 12-21)",
            functools.partial(trajectory.reproduce, progress=io.print_progress),
        ),
        PaperStudy(
            "slit_crossing",
            "Slit crossing: end trajectory against the safety lines (Sec. 5.5, Fig. 22-23)",
            _slit_on_paper_scale,
        ),
        PaperStudy(
            "identify",
            "Identification of the unstated values against Eq. 35, Table 3 and Fig. 9 "
            "(sccm identify)",
            identify.reproduce,
        ),
    )
}


def paper_numbers() -> list[tuple[str, tuple[str, ...], str]]:
    """Every number the paper reports: (what, studies that report it, row key).

    A row fills the number when its ``key`` (a ``KEY_*`` constant of `studies.paper`, set by the
    study through `studies.base.PaperRow`) matches; `missing_rows` lists those no study filled.
    """
    k = paper.END_STIFFNESS_EQ35
    rows = [
        (
            f"Eq. 35: K_e[{i + 1},{i + 1}] = {k[i, i]:g}",
            ("fig7",),
            paper.KEY_EQ35_DIAGONAL.format(i=i + 1),
        )
        for i in range(6)
    ]
    rows += [
        (
            f"Table 3: sigma({f:g} N) / sigma(0 N) > {r:g}",
            ("fig8_table3",),
            paper.KEY_TABLE3_RATIO.format(tension=f),
        )
        for f, r in paper.STIFFNESS_FACTOR_RATIO_TABLE3.items()
    ]
    rows += [
        (
            f"Fig. 9: first-order frequency {v:g} Hz at {f:g} N",
            ("fig9",),
            paper.KEY_FIG9_FIRST_FREQUENCY.format(tension=f),
        )
        for f, v in paper.FIRST_FREQUENCY_FIG9_HZ.items()
    ]
    traj, slit_ = ("trajectory",), ("slit_crossing",)
    rows += [
        (
            f"Fig. 12: driving-cable length change < {paper.TRAJECTORY_CABLE_CHANGE_MAX_MM:g} mm",
            traj,
            paper.KEY_FIG12_CABLE_CHANGE,
        ),
        (
            f"Fig. 16-18: driving-tension peak about {paper.TRAJECTORY_DRIVING_PEAK_N:g} N",
            traj,
            paper.KEY_FIG16_DRIVING_PEAK,
        ),
        (
            "Fig. 16-18: driving tension mostly below "
            f"{paper.TRAJECTORY_DRIVING_MOSTLY_BELOW_N:g} N",
            traj,
            paper.KEY_FIG16_DRIVING_MOSTLY_BELOW,
        ),
        (
            f"Fig. 19-21: linkage tension < {paper.TRAJECTORY_LINKAGE_MAX_N:g} N",
            traj,
            paper.KEY_FIG19_LINKAGE_PEAK,
        ),
        (
            f"Fig. 13-15: joint jitter at about {paper.TRAJECTORY_JUMP_TIME_S:g} s",
            traj,
            paper.KEY_FIG13_JOINT_JITTER,
        ),
        (
            f"Fig. 23: slit tolerance {paper.SLIT_TOLERANCE_MM:g} mm",
            slit_,
            paper.KEY_FIG23_TOLERANCE,
        ),
        (
            f"Fig. 23: oscillation amplitude {paper.SLIT_AMPLITUDE_MM:g} mm after the slit entry",
            slit_,
            paper.KEY_FIG23_AMPLITUDE,
        ),
        (
            "Sec. 4.1: capstan friction mu = 0.309 and its hysteresis",
            ("capstan_hysteresis",),
            paper.KEY_SEC41_FRICTION,
        ),
    ]
    return rows


def missing_rows(results: dict) -> list[str]:
    """The paper numbers (`paper_numbers`) of the studies run that no row with a model value
    fills (a failed study fills none)."""
    missing = []
    for what, studies, key in paper_numbers():
        ran = [n for n in studies if n in results]
        rows = [r for n in ran for r in results[n]["rows"]]
        if ran and not any(r.get("key") == key and _fmt(r.get("model")) != "" for r in rows):
            missing.append(f"{what} (study {', '.join(ran)})")
    return missing


# Measured wall time of the whole report on configs/paper.toml, 2-core development CPU shared
# with other jobs (docs/performance.md); remeasure when a study changes.
EXPECTED_MINUTES = {"quick": 1.5, "full": 2.0}  # docs/performance.md, with headroom for load


def _expected(quick: bool) -> str:
    minutes = EXPECTED_MINUTES["quick" if quick else "full"]
    return f"about {minutes:g} min for the paper arm on a 2-core CPU"


def reproduce(
    config: str, out_dir: Path, quick: bool = False, only: list[str] | None = None
) -> dict:
    """Run the studies (all, or those named in `only`) and write the report; returns its data.

    ``report["ok"]``: every study ran; ``report["missing"]``: paper numbers (`paper_numbers`) of
    the studies run that no row fills; ``report["complete"]``: ok and nothing missing.
    """
    from sccm_jax.errors import InputError

    unknown = [n for n in (only or []) if n not in STUDIES]
    if unknown:
        raise InputError("--only", f"unknown studies {unknown}; known: {', '.join(STUDIES)}")
    arm = load_arm(config)
    out_dir = Path(out_dir)
    names = [n for n in STUDIES if not only or n in only]
    mode = "quick" if quick else "full"
    print(f"sccm reproduce ({mode} mode, expected: {_expected(quick)})", flush=True)
    results, t_all = {}, time.perf_counter()
    keys = {n: f"reproduce:{resolve_path(config)}:{n}:{mode}" for n in names}
    for i, name in enumerate(names, 1):
        study = STUDIES[name]
        last = [progress.last_duration(keys[n]) for n in names[i - 1 :]]
        left = (
            f", ETA {progress.format_seconds(sum(last))} for the rest (last run)"
            if all(t is not None for t in last)
            else ""
        )
        progress.emit(f"[{i}/{len(names)}] {name}: {study.title}{left}")
        t0 = time.perf_counter()
        try:
            with progress.phase(name, key=keys[name]):
                res = _checked(study.reproduce(arm, out_dir / name, quick))
                res["figures"] += _animations(arm, out_dir / name)
            res["status"] = "ok"
        except Exception as e:  # a failed study is reported, the others still run
            res = {
                "status": "failed",
                "error": f"{type(e).__name__}: {e}",
                "rows": [],
                "figures": [],
            }
            res["traceback"] = traceback.format_exc()
        res["seconds"] = time.perf_counter() - t0
        results[name] = res
    missing = missing_rows(results)
    ok = all(r["status"] == "ok" for r in results.values())
    report = {
        "config": str(resolve_path(config)),
        "quick": quick,
        "expected": _expected(quick),
        "seconds": time.perf_counter() - t_all,
        "studies": results,
        "ok": ok,
        "missing": missing,
        "complete": ok and not missing,
        "versions": io.versions(),
    }
    doc = _document(report, arm)
    io.write_text(out_dir / "report.md", _markdown(doc, out_dir))
    io.write_text(out_dir / "report.html", _html(doc))
    io.write_json(
        out_dir / "report.json",
        {k: v for k, v in report.items() if k != "studies"}
        | {
            "studies": {
                n: {k: v for k, v in r.items() if k != "traceback"} for n, r in results.items()
            }
        },
    )
    print(
        f"report: {out_dir / 'report.md'} and {out_dir / 'report.html'} ({report['seconds']:.0f} s)"
    )
    if missing:
        print(f"paper numbers without a model row: {len(missing)} (listed in the report)")
    return report


def _animations(arm, study_dir: Path) -> list[Path]:
    """An animation of the rollout a study saved (trajectory.npz, series.npz), if any."""
    from sccm_jax.app import render

    for name in ("trajectory.npz", "series.npz"):
        if (study_dir / name).exists():
            return [render.animate_file(arm, study_dir / name, study_dir / "animation.gif")["path"]]
    return []


def _checked(res) -> dict:
    """A study's result with its rows and figures checked (TypeError / FileNotFoundError)."""
    if not isinstance(res, dict) or not isinstance(res.get("rows"), list):
        raise TypeError("a study must return a dict with a list of rows")
    for row in res["rows"]:
        if not isinstance(row, dict) or "quantity" not in row:
            raise TypeError(f"a row must be a dict with a 'quantity', got {row!r}")
    res.setdefault("figures", [])
    for fig in res["figures"]:
        if not Path(fig).is_file() or Path(fig).stat().st_size == 0:
            raise FileNotFoundError(f"figure {fig} is missing or empty")
    return res


# ------------------------------------------------------------------------------------------
# The document: blocks, rendered by app/report_format (Markdown and HTML)
# ------------------------------------------------------------------------------------------


def summary_table(report: dict) -> list[tuple]:
    """Per study: its title, rows matching the paper, rows differing, and why (the first
    differing row with its stated cause)."""
    table = []
    for name, res in report["studies"].items():
        title = STUDIES[name].title
        if res["status"] != "ok":
            table.append((title, "-", "-", f"STUDY FAILED: {res['error']}"))
            continue
        verdicts = [(row_verdict(r), r) for r in res["rows"]]
        match = sum(v == "match" for v, _ in verdicts)
        differ = [r for v, r in verdicts if v == "differ"]
        why = "" if differ else ("all compared numbers agree" if match else "no paper number")
        for r in differ:
            cause = str(r.get("cause") or "").strip()
            if cause and cause != "as above":
                why = f"{r['quantity']}: paper {r['paper']}, model {r['model']}. {cause}"
                break
        table.append((title, match, len(differ), why))
    return table


def _summary(report: dict) -> list[tuple]:
    """The report's first screen: the verdict, per study, in a few lines."""
    table = summary_table(report)
    match = sum(r[1] for r in table if isinstance(r[1], int))
    differ = sum(r[2] for r in table if isinstance(r[2], int))
    failed = [r[0] for r in table if r[1] == "-"]
    text = (
        f"Of the paper's numbers that the model reproduces ({match + differ} compared), {match} "
        f"match (within 10 % or as stated) and {differ} differ; "
        + (f"{len(failed)} studies FAILED. " if failed else "every study ran. ")
        + "Kinematics, the cable network and the rigid chain agree with MuJoCo C to round-off "
        "(tests); the differences come from values the paper does not state (assumed, listed "
        "below) and from the exact cable-length Hessian, with which tension softens the arm "
        "where the paper reports stiffening (see each study's cause)."
    )
    return [
        ("h", 2, "Summary"),
        ("p", text),
        ("table", ("study", "match", "differ", "why (first difference and its cause)"), table),
    ]


def _document(report: dict, arm) -> list[tuple]:
    """The report as blocks: ("h", level, text), ("p", text), ("table", header, rows),
    ("code", text), ("img", path). Summary first, then each study (its rows, figures and
    animation), then the arm, the assumed values and the paper numbers without a row."""
    mode = "quick" if report["quick"] else "full"
    doc: list[tuple] = [
        ("h", 1, "sccm_jax: reproduction of the SCCM stiffness and dynamics paper"),
        (
            "p",
            f"Config {report['config']}; {mode} mode (expected: {report['expected']}); ran in "
            f"{report['seconds']:.0f} s. Versions: "
            + ", ".join(f"{k} {v}" for k, v in report["versions"].items())
            + ".",
        ),
        *_summary(report),
    ]
    for name, res in report["studies"].items():
        doc += [
            ("h", 2, STUDIES[name].title),
            ("p", f"Study {name}: {res['status']} ({res['seconds']:.1f} s)."),
        ]
        if res["status"] != "ok":
            doc.append(("code", res.get("traceback", res["error"])))
        if res["rows"]:
            rows = [(*(_fmt(r.get(k)) for k in ROW_KEYS), row_verdict(r)) for r in res["rows"]]
            doc.append(("table", (*ROW_KEYS, "verdict"), rows))
        doc += [("p", note) for note in res.get("notes", [])]
        doc += [("img", Path(fig)) for fig in res["figures"]]
    doc += [
        ("h", 2, "The arm"),
        ("table", ("quantity", "value"), arm_summary(arm)),
        ("h", 2, "Assumed values and numerical choices (the paper does not state them)"),
        ("table", ("key = value", "note"), assumed_values(report["config"])),
        ("h", 2, "Paper numbers without a model row"),
    ]
    if report["missing"]:
        doc.append(("table", ("paper number (study)",), [(m,) for m in report["missing"]]))
    else:
        doc.append(("p", "None: every number the paper reports (of the studies run) has a row."))
    return doc
