"""`sccm reproduce` (sccm_jax.app.report): the quick report on a reduced arm, failure handling, the
check for paper numbers no study filled, and the assumed values of the paper config."""

import base64
import dataclasses
import html
import json
import re
from pathlib import Path

import pytest
import tomli_w
from conftest import PAPER, small_dict

from sccm_jax.app import report
from sccm_jax.app.cli import main
from sccm_jax.studies import paper
from sccm_jax.studies.base import PaperStudy, paper_row


def _on_implicit_euler(load):
    """A scenario loader whose scenarios integrate with the implicit Euler (and the
    regularized friction law, the one it takes)."""

    def loader(path):
        sc = load(path)
        settings = dataclasses.replace(
            sc.settings, integrator="linear_implicit_euler", friction_law="regularized"
        )
        return dataclasses.replace(sc, settings=settings)

    return loader


def test_quick_report_on_a_reduced_arm(tmp_path, monkeypatch):
    """Every study runs on a reduced arm and fills every paper row, with its figures.

    The reduced arm keeps the 5 segments but has 2 joints each (10 instead of 30): a 2-segment
    constant-curvature arm has 4 DOF, fewer than the 5 constraints of the slit approach (end
    point and end axis on the line), so the slit study cannot run on it.

    Not a test of the integrator: the trajectory study runs on the implicit Euler and the
    regularized law, the cheaper scheme (the shipped scenario names generalized_alpha and the
    sticking law, whose rollout compiles ~1.8x longer and runs several times longer;
    docs/dynamics.md "Defaults").
    """
    from sccm_jax.studies import trajectory

    monkeypatch.setattr(trajectory, "load_scenario", _on_implicit_euler(trajectory.load_scenario))
    cfg, out = tmp_path / "small.toml", tmp_path / "out"
    cfg.write_text(tomli_w.dumps(small_dict(5, 2)))
    rc = main(["reproduce", "--quick", "--config", str(cfg), "--out", str(out)])
    data = json.loads((out / "report.json").read_text())
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    assert set(data["studies"]) == set(report.STUDIES)
    failed = {n: s["error"] for n, s in data["studies"].items() if s["status"] != "ok"}
    assert not failed, f"studies failed on the reduced arm: {failed}"
    assert data["missing"] == [], data["missing"]
    assert rc == 0 and data["complete"]
    figures = [Path(f) for s in data["studies"].values() for f in s["figures"]]
    assert figures
    embedded = re.findall(r"data:image/(?:png|gif);base64,([A-Za-z0-9+/=]+)", page)
    assert len(embedded) == len(figures)
    for fig, data64 in zip(figures, embedded, strict=True):
        assert fig.stat().st_size > 0
        assert base64.b64decode(data64) == fig.read_bytes()  # viewable offline
        assert f"]({fig.relative_to(out).as_posix()})" in md
    # the rollouts of the trajectory and slit studies are animated and embedded
    gifs = {f.parent.name for f in figures if f.suffix == ".gif"}
    assert gifs == {"trajectory", "slit_crossing"}
    assert page.index("<h2>Summary</h2>") < page.index("<h2>The arm</h2>")
    for name, study in data["studies"].items():
        assert study["rows"], f"{name} has no rows"
        for row in study["rows"]:
            q = str(row["quantity"])
            assert report._md_cell(q) in md and html.escape(q) in page, q


def _fake_study(arm, out_dir, quick):
    import matplotlib.pyplot as plt

    from sccm_jax.app.io import save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, quick])
    path = save_figure(fig, Path(out_dir) / "fake.png")
    row = paper_row("slit tolerance | width [mm]", 6.0, "6.0", key=paper.KEY_FIG23_TOLERANCE)
    return {"rows": [row], "figures": [path], "notes": ["a note"]}


def _broken_study(arm, out_dir, quick):
    raise RuntimeError("boom at step 3")


def _no_figure_study(arm, out_dir, quick):
    return {"rows": [{"quantity": "x", "model": 1}], "figures": [Path(out_dir) / "none.png"]}


def test_failed_study_is_reported_and_others_run(tmp_path, monkeypatch, capsys):
    studies = {
        s.name: s
        for s in (
            PaperStudy("broken", "Broken", _broken_study),
            PaperStudy("slit_crossing", "Fake slit", _fake_study),
            PaperStudy("no_figure", "No figure", _no_figure_study),
        )
    }
    monkeypatch.setattr(report, "STUDIES", studies)
    rep = report.reproduce(str(PAPER), tmp_path, quick=True)
    progress = capsys.readouterr().err
    assert "[1/3] broken" in progress and "[3/3] no_figure" in progress
    st = rep["studies"]
    assert st["broken"]["status"] == "failed" and "boom at step 3" in st["broken"]["error"]
    assert st["slit_crossing"]["status"] == "ok"
    assert st["no_figure"]["status"] == "failed" and "none.png" in st["no_figure"]["error"]
    assert not rep["ok"] and not rep["complete"]
    # the fake slit study fills the tolerance row but not the oscillation amplitude
    assert [m for m in rep["missing"] if "slit" in m] == [
        "Fig. 23: oscillation amplitude 3.8 mm after the slit entry (study slit_crossing)"
    ]
    md = (tmp_path / "report.md").read_text()
    assert f"quick mode (expected: {report._expected(True)})" in md
    assert "| segments x joints per segment | 5 x \\[6, 6, 6, 6, 6\\] |" in md  # the arm
    assert "| discs.disc\\_offset\\_m = 0.006 | assumed: disc-to-joint-centre" in md
    assert "boom at step 3" in md and "Traceback" in md
    assert "slit tolerance \\| width" in md  # a '|' in a cell does not break the table
    assert "oscillation amplitude 3.8 mm" in md.split("## Paper numbers without a model row")[1]
    assert "a note" in (tmp_path / "report.html").read_text()
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporary files


@pytest.mark.parametrize(
    "row, verdict",
    [
        ({"paper": "304.3", "model": "17.5", "difference": "x0.06"}, "differ"),
        ({"paper": "17.8", "model": "19.7", "difference": "x1.05"}, "match"),
        ({"paper": "< 100", "model": "8.1", "difference": "within"}, "match"),
        ({"paper": "about 70", "model": "38.4", "difference": "-31.6"}, "differ"),
        ({"paper": 6.0, "model": 6.0, "difference": 0.0}, "match"),
        ({"paper": "x100", "model": "x0.755", "difference": "opposite direction"}, "differ"),
        ({"paper": "not reported", "model": "8.06", "difference": ""}, "n/a"),
        ({"paper": "0.172", "model": "-4.01", "difference": "buckled"}, "differ"),
    ],
)
def test_row_verdict(row, verdict):
    assert report.row_verdict(row) == verdict


def test_summary_counts_and_says_why():
    rows = [
        {"quantity": "k", "paper": "304.3", "model": "17.5", "difference": "x0.06", "cause": "d"},
        {"quantity": "f", "paper": "17.8", "model": "19.7", "difference": "x1.05", "cause": ""},
    ]
    rep = {
        "studies": {
            "fig7": {"status": "ok", "rows": rows},
            "fig9": {"status": "failed", "error": "boom", "rows": []},
        }
    }
    (title7, match, differ, why), failed = report.summary_table(rep)
    assert (match, differ) == (1, 1) and why == "k: paper 304.3, model 17.5. d"
    assert failed[1] == "-" and "STUDY FAILED: boom" in failed[3]


def test_every_paper_number_has_a_row_key():
    numbers = report.paper_numbers()
    # Eq. 35 diagonal (6), Table 3 (3), Fig. 9 (3), trajectory (5), slit (2), capstan (1)
    assert len(numbers) == 20
    assert {s for _, studies, _ in numbers for s in studies} <= set(report.STUDIES)


def test_assumed_values_of_the_paper_config():
    keys = [k for k, _ in report.assumed_values(str(PAPER))]
    for key in (
        "discs.disc_offset_m",
        "driving_cables.area_m2",
        "driving_cables.free_length_m",
        "driving_cables.pretension_n",
        "linkage_cables.pretension_n",
        "linkage_cables.damping_n_m_s_per_rad",
    ):
        assert any(k.startswith(key) for k in keys), key


def test_unknown_study_is_an_input_error(tmp_path):
    assert main(["reproduce", "--only", "nope", "--out", str(tmp_path)]) == 2


def test_markdown_escapes_config_text(tmp_path):
    """Config text (names, descriptions, comments) cannot inject HTML, links or formatting into
    report.md, nor close a code block early (issue 17; report.html uses html.escape)."""
    from sccm_jax.app.report import _markdown

    md = _markdown(
        [
            ("h", 2, "arm <img src=x onerror=alert(1)>"),
            ("p", "<script>alert(1)</script> [link](http://x) *bold*"),
            ("table", ["key", "comment"], [["a|b", "<b>assumed</b>"]]),
            ("code", "x = 1\n```\n# not code any more"),
        ],
        tmp_path,
    )
    assert "<script>" not in md and "<img" not in md and "<b>" not in md
    assert "&lt;script&gt;" in md and "\\[link\\]" in md and "\\*bold\\*" in md
    assert "a\\|b" in md
    assert "````\nx = 1\n```\n# not code any more\n````" in md
