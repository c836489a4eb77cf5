"""Formatting of the `sccm reproduce` report (`app/report.py` runs the studies and writes it).

The verdict of a report row against the paper (`row_verdict`), the tables of the arm and of its
assumed values, and the two writers of the report's block document: Markdown (figures linked)
and self-contained HTML (figures embedded). Pure functions of the report data; no study runs here.
"""

from __future__ import annotations

import base64
import html
import os
import re
from pathlib import Path

from sccm_jax.config.fields import resolve_path


def assumed_values(config: str) -> list[tuple[str, str]]:
    """(key = value, comment) for every config line whose comment says 'assumed' or 'numerical'
    (values the paper does not state, and numerical choices such as smoothing widths)."""
    rows, section = [], ""
    for line in resolve_path(config).read_text().splitlines():
        s = line.strip()
        if s.startswith("[") and s.endswith("]"):
            section = s[1:-1]
        elif "=" in s and "#" in s and re.search(r"\b(assumed|numerical)\b", s.split("#", 1)[1]):
            code, comment = s.split("#", 1)
            rows.append((f"{section}.{code.strip()}", comment.strip()))
    return rows


def arm_summary(arm) -> list[tuple[str, str]]:
    """(quantity, value) of the arm the report ran on; per-segment values base to tip."""
    import numpy as np

    from sccm_jax.model.arm import driving_cable_stiffness, linkage_stiffness

    first = arm.segment_start[:-1]  # first joint of every segment

    def seg(values, scale=1.0, fmt="{:g}") -> str:
        return ", ".join(fmt.format(scale * float(v)) for v in np.asarray(values)[first])

    cables = np.bincount(np.asarray(arm.cable_segment), minlength=arm.n_segments)
    k_y, k_c = np.asarray(driving_cable_stiffness(arm)), np.asarray(linkage_stiffness(arm))
    return [
        ("name", arm.name),
        ("segments x joints per segment", f"{arm.n_segments} x {list(arm.joints_per_segment)}"),
        ("driving cables per segment (anchored there)", ", ".join(map(str, cables))),
        ("link length per segment [mm]", seg(arm.link_length, 1e3)),
        ("link mass per segment [g]", seg(arm.link_mass, 1e3)),
        ("hole-circle radius per segment [mm]", seg(arm.hole_radius[0], 1e3)),
        ("disc offset d per segment [mm]", seg(arm.disc_offset, 1e3)),
        (
            "driving cables: E [GPa], A [mm^2], free length [m], pretension [N]",
            f"{float(arm.cable_modulus[0]) / 1e9:g}, {float(arm.cable_area[0]) * 1e6:g}, "
            f"{float(arm.cable_free_length[0]):g}, {float(arm.cable_pretension[0]):g}",
        ),
        (
            "driving-cable axial stiffness k_y [kN/m], min - max",
            f"{k_y.min() / 1e3:.4g} - {k_y.max() / 1e3:.4g}",
        ),
        (
            "linkage stiffness k_c1, k_c2 per segment [N m/rad]",
            "; ".join(f"{k_c[j, 0]:.4g}, {k_c[j, 1]:.4g}" for j in first),
        ),
        (
            "linkage pretension [N], damping [N m s/rad]",
            f"{float(arm.linkage_pretension):g}, {float(arm.linkage_damping):g}",
        ),
        ("hole friction mu", f"{float(arm.hole_mu):g}"),
        ("tool mass [kg]", f"{float(arm.tool_mass):g}"),
        ("gravity [m/s^2]", ", ".join(f"{float(g):g}" for g in np.asarray(arm.gravity))),
    ]


def _fmt(v) -> str:
    return "" if v is None else str(v)


_AGREE = ("within", "agree", "none", "same", "reproduced", "match")


_NO_PAPER = ("", "-", "not reported", "not stated", "n/a")


def row_verdict(row: dict, rel: float = 0.1) -> str:
    """'match', 'differ' or 'n/a' for a report row.

    n/a: the paper gives no number, or the row states no difference. match: the difference says
    so (within, agrees, ...), or is a ratio ``xR`` with ``|R - 1| <= rel``, or a signed difference
    within `rel` of the paper's number. Anything else (a ratio further off, "opposite
    direction", "buckled", "exceeds", ...) differs."""
    paper_value = str(row.get("paper") if row.get("paper") is not None else "").strip().lower()
    diff = str(row.get("difference") if row.get("difference") is not None else "").strip()
    if paper_value in _NO_PAPER or paper_value.startswith("not ") or not diff:
        return "n/a"
    low = diff.lower()
    if low.startswith(_AGREE):
        return "match"
    ratio = re.fullmatch(r"x\s*([0-9.eE+-]+)", low)
    if ratio:
        return "match" if abs(float(ratio.group(1)) - 1.0) <= rel else "differ"
    numbers = re.findall(r"[-+]?\d*\.?\d+(?:[eE][-+]?\d+)?", paper_value)
    try:
        value = float(low)
    except ValueError:
        return "differ"
    if not numbers:
        return "differ"
    return "match" if abs(value) <= rel * abs(float(numbers[0])) else "differ"


def _md_text(text: str) -> str:
    """Text (config names, descriptions, comments) as literal Markdown: no raw HTML, no links or
    emphasis sneaking in from a config (report.html escapes the same text with html.escape)."""
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return re.sub(r"([\\`*_\[\]])", r"\\\1", text)


def _md_cell(v) -> str:
    return _md_text(_fmt(v)).replace("|", "\\|").replace("\n", " ")


def _fence(code: str) -> str:
    """A backtick fence longer than any backtick run in `code` (it cannot be closed early)."""
    longest = max((len(m) for m in re.findall(r"`+", code)), default=0)
    return "`" * max(3, longest + 1)


def _markdown(doc: list[tuple], out_dir: Path) -> str:
    lines: list[str] = []
    for block in doc:
        kind = block[0]
        if kind == "h":
            lines += ["#" * block[1] + " " + _md_text(block[2]).replace("\n", " "), ""]
        elif kind == "p":
            lines += [_md_text(block[1]), ""]
        elif kind == "code":
            fence = _fence(block[1])
            lines += [fence, block[1].rstrip(), fence, ""]
        elif kind == "img":
            rel = Path(os.path.relpath(block[1], out_dir)).as_posix()
            lines += [f"![{rel}]({rel})", ""]
        else:
            _, header, rows = block
            lines.append("| " + " | ".join(header) + " |")
            lines.append("| " + " | ".join("---" for _ in header) + " |")
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            lines.append("")
    return "\n".join(lines)


def _html(doc: list[tuple]) -> str:
    """Self-contained HTML (figures embedded as base64 PNG): viewable offline."""
    esc = html.escape
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>sccm_jax report</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:"
        "collapse}td,th{border:1px solid #999;padding:3px 6px;vertical-align:top}"
        "img{max-width:100%}pre{background:#f4f4f4;padding:6px;overflow-x:auto}</style>",
        "</head><body>",
    ]
    for block in doc:
        kind = block[0]
        if kind == "h":
            parts.append(f"<h{block[1]}>{esc(block[2])}</h{block[1]}>")
        elif kind == "p":
            parts.append(f"<p>{esc(block[1])}</p>")
        elif kind == "code":
            parts.append(f"<pre>{esc(block[1])}</pre>")
        elif kind == "img":
            data = base64.b64encode(block[1].read_bytes()).decode()
            mime = "image/gif" if block[1].suffix.lower() == ".gif" else "image/png"
            parts.append(f"<p><img src='data:{mime};base64,{data}' alt='{esc(block[1].name)}'></p>")
        else:
            _, header, rows = block
            parts.append("<table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>")
            parts += [
                "<tr>" + "".join(f"<td>{esc(_fmt(c))}</td>" for c in row) + "</tr>" for row in rows
            ]
            parts.append("</table>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
