"""`sccm reproduce`: run every study of the paper and write out/report.md and out/report.html.

Each study is a function ``reproduce(arm, out_dir, quick) -> {"rows": [...], "figures": [...]}``;
a row is one number the paper reports (``quantity, paper, model, difference, cause``). A failed
study is recorded in the report and the others still run. Files are written atomically.
"""

from __future__ import annotations

import base64
import html
import importlib
import time
import traceback
from pathlib import Path

from sccm_jax import io
from sccm_jax.arm import load_arm, resolve_path

# name -> (title, "module:function"), in report order
STUDIES: dict[str, tuple[str, str]] = {
    "kinematics": (
        "Kinematics of the paper configuration (Sec. 2, Eq. 33)",
        "sccm_jax.studies.kinematics:reproduce",
    ),
    "fig7": (
        "End stiffness at the Eq. 33 configuration (Sec. 5.1, Eq. 35, Fig. 7)",
        "sccm_jax.studies.stiffness_paper:fig7",
    ),
    "fig8_table3": (
        "Stiffness factor against driving tension (Sec. 5.2, Fig. 8, Table 3)",
        "sccm_jax.studies.stiffness_paper:fig8_table3",
    ),
    "fig9": (
        "Natural frequencies against driving tension (Sec. 5.3, Eq. 36, Fig. 9)",
        "sccm_jax.studies.stiffness_paper:fig9",
    ),
    "capstan_hysteresis": (
        "Capstan friction hysteresis of a bend-and-return cycle (Sec. 4.1, Eq. 30)",
        "sccm_jax.studies.hysteresis:reproduce",
    ),
    "trajectory": (
        "Task-trajectory dynamics: cable lengths, joint angles, tensions (Sec. 5.4, Fig. 12-21)",
        "sccm_jax.studies.trajectory:reproduce",
    ),
    "slit_crossing": (
        "Slit crossing: end trajectory against the safety lines (Sec. 5.5, Fig. 22-23)",
        "sccm_jax.studies.slit:reproduce",
    ),
}

ROW_KEYS = ("quantity", "paper", "model", "difference", "cause")


def _load(target: str):
    module, func = target.split(":")
    return getattr(importlib.import_module(module), func)


def reproduce(
    config: str, out_dir: Path, quick: bool = False, only: list[str] | None = None
) -> dict:
    """Run the studies (all, or those named in `only`) and write the report; returns its data."""
    from sccm_jax.errors import InputError

    unknown = [n for n in (only or []) if n not in STUDIES]
    if unknown:
        raise InputError("--only", f"unknown studies {unknown}; known: {', '.join(STUDIES)}")
    arm = load_arm(config)
    out_dir = Path(out_dir)
    names = [n for n in STUDIES if not only or n in only]
    results, t_all = {}, time.perf_counter()
    for i, name in enumerate(names, 1):
        title, target = STUDIES[name]
        print(f"[{i}/{len(names)}] {name}: {title} ...", flush=True)
        t0 = time.perf_counter()
        try:
            res = _load(target)(arm, out_dir / name, quick)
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
        print(f"      {res['status']} in {res['seconds']:.1f} s", flush=True)
        results[name] = res
    report = {
        "config": str(resolve_path(config)),
        "quick": quick,
        "seconds": time.perf_counter() - t_all,
        "studies": results,
        "ok": all(r["status"] == "ok" for r in results.values()),
        "versions": io.versions(),
    }
    io.write_text(out_dir / "report.md", _markdown(report, arm, out_dir))
    io.write_text(out_dir / "report.html", _html(report, arm, out_dir))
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
    return report


def assumed_values(config: str) -> list[tuple[str, str]]:
    """(key = value, comment) for every config line whose comment says 'assumed'."""
    rows, section = [], ""
    for line in resolve_path(config).read_text().splitlines():
        s = line.strip()
        if s.startswith("[") and s.endswith("]"):
            section = s[1:-1]
        elif "=" in s and "#" in s and "assumed" in s.split("#", 1)[1]:
            code, comment = s.split("#", 1)
            rows.append((f"{section}.{code.strip()}", comment.strip()))
    return rows


def _fmt(v) -> str:
    return "" if v is None else str(v)


def _markdown(report: dict, arm, out_dir: Path) -> str:
    lines = [
        "# sccm_jax: reproduction of the SCCM stiffness and dynamics paper",
        "",
        f"Config `{report['config']}` ({arm.n_segments} segments, {arm.n_joints} joints, "
        f"{arm.n_cables} driving cables); {'quick' if report['quick'] else 'full'} mode; "
        f"{report['seconds']:.0f} s. Versions: "
        + ", ".join(f"{k} {v}" for k, v in report["versions"].items()),
        "",
        "## Assumed values (the paper does not state them)",
        "",
        "| key = value | note |",
        "| --- | --- |",
    ]
    lines += [f"| `{k}` | {c} |" for k, c in assumed_values(report["config"])]
    lines += ["", "## Paper against model", "", "| study | " + " | ".join(ROW_KEYS) + " |"]
    lines += ["| --- " * (len(ROW_KEYS) + 1) + "|"]
    for name, res in report["studies"].items():
        if res["status"] != "ok":
            lines.append(
                f"| {name} | **study failed**: {res['error']} |" + " |" * (len(ROW_KEYS) - 1)
            )
        for row in res["rows"]:
            lines.append(f"| {name} | " + " | ".join(_fmt(row.get(k)) for k in ROW_KEYS) + " |")
    for name, res in report["studies"].items():
        title = STUDIES[name][0]
        lines += ["", f"## {title}", "", f"Status: {res['status']} ({res['seconds']:.1f} s)."]
        if res["status"] != "ok":
            lines += ["", "```", res.get("traceback", res["error"]), "```"]
        for note in res.get("notes", []):
            lines += ["", note]
        for fig in res["figures"]:
            rel = Path(fig).relative_to(out_dir)
            lines += ["", f"![{rel}]({rel.as_posix()})"]
    return "\n".join(lines) + "\n"


def _html(report: dict, arm, out_dir: Path) -> str:
    """Self-contained HTML: the markdown's content with figures embedded as base64."""
    esc = html.escape
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>sccm_jax report</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:"
        "collapse}td,th{border:1px solid #999;padding:3px 6px}img{max-width:100%}</style>",
        "</head><body><h1>sccm_jax: reproduction of the SCCM stiffness and dynamics paper</h1>",
        f"<p>Config <code>{esc(report['config'])}</code>, {arm.n_joints} joints, "
        f"{'quick' if report['quick'] else 'full'} mode, {report['seconds']:.0f} s.</p>",
        "<h2>Assumed values</h2><table><tr><th>key = value</th><th>note</th></tr>",
    ]
    parts += [
        f"<tr><td><code>{esc(k)}</code></td><td>{esc(c)}</td></tr>"
        for k, c in assumed_values(report["config"])
    ]
    parts += ["</table><h2>Paper against model</h2><table><tr><th>study</th>"]
    parts += [f"<th>{k}</th>" for k in ROW_KEYS] + ["</tr>"]
    for name, res in report["studies"].items():
        if res["status"] != "ok":
            parts.append(
                f"<tr><td>{esc(name)}</td><td colspan=5><b>study failed</b>: "
                f"{esc(res['error'])}</td></tr>"
            )
        for row in res["rows"]:
            cells = "".join(f"<td>{esc(_fmt(row.get(k)))}</td>" for k in ROW_KEYS)
            parts.append(f"<tr><td>{esc(name)}</td>{cells}</tr>")
    parts.append("</table>")
    for name, res in report["studies"].items():
        parts.append(f"<h2>{esc(STUDIES[name][0])}</h2><p>Status: {res['status']}</p>")
        for note in res.get("notes", []):
            parts.append(f"<p>{esc(note)}</p>")
        for fig in res["figures"]:
            data = base64.b64encode(Path(fig).read_bytes()).decode()
            parts.append(
                f"<p><img src='data:image/png;base64,{data}' alt='{esc(Path(fig).name)}'></p>"
            )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
