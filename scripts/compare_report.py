"""Compare two ``sccm reproduce`` report.json files number by number.

    python scripts/compare_report.py BEFORE/report.json AFTER/report.json [--rtol 0] [--atol 0]

Every leaf of the two JSON trees is compared at the same path. Numbers are compared as numbers;
strings are split into the numbers they contain (each compared as a number) and the text between
them (compared exactly). Not compared: the wall-clock fields (``seconds``, ``expected``), the
wall-clock times quoted in notes (`WALL_CLOCK`) and the output folder at the start of figure
paths. A field present only in AFTER (a new key, e.g. a row's ``key``) is listed as ADDED and
is not a difference; a field only in BEFORE is. Prints one line per difference and a count;
exits 1 when any number or text differs or a field is removed.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
SKIPPED_KEYS = {"seconds", "expected"}
# a file the report lists (a figure): only <study folder>/<file> is compared, not the output root
OUTPUT_FILE = re.compile(r"^\S*/([^/\s]+/[^/\s]+\.\w+)$")
# wall-clock times quoted in the notes (they change from run to run; not model numbers)
WALL_CLOCK = re.compile(
    r"\d+(?:\.\d+)? s wall|steps in \d+(?:\.\d+)? s\b|random samples; \d+(?:\.\d+)? s\)"
)


def _split(text: str) -> tuple[list[float], list[str]]:
    return [float(x) for x in NUMBER.findall(text)], NUMBER.split(text)


def _close(a: float, b: float, rtol: float, atol: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True
    return abs(a - b) <= atol + rtol * abs(b)


def compare(before, after, root_before: str, root_after: str, rtol: float, atol: float):
    """Yield (path, what, before, after) for each difference; also counts compared numbers."""
    stats = {"numbers": 0}

    def walk(a, b, path):
        if isinstance(a, dict) and isinstance(b, dict):
            for key in sorted(set(a) | set(b)):
                if key in SKIPPED_KEYS:
                    continue
                if key not in b:
                    yield path + "/" + key, "removed", a[key], "<absent>"
                    continue
                if key not in a:
                    yield path + "/" + key, "added", "<absent>", b[key]
                    continue
                yield from walk(a[key], b[key], path + "/" + key)
        elif isinstance(a, list) and isinstance(b, list):
            if len(a) != len(b):
                yield path, "length", len(a), len(b)
            for i, (x, y) in enumerate(zip(a, b, strict=False)):
                yield from walk(x, y, f"{path}[{i}]")
        elif isinstance(a, bool) or isinstance(b, bool) or a is None or b is None:
            if a != b:
                yield path, "value", a, b
        elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
            stats["numbers"] += 1
            if not _close(float(a), float(b), rtol, atol):
                yield path, "number", a, b
        elif isinstance(a, str) and isinstance(b, str):
            a_s = WALL_CLOCK.sub(
                "<wall>", OUTPUT_FILE.sub(r"<out>/\1", a.replace(root_before, "<out>"))
            )
            b_s = WALL_CLOCK.sub(
                "<wall>", OUTPUT_FILE.sub(r"<out>/\1", b.replace(root_after, "<out>"))
            )
            (na, ta), (nb, tb) = _split(a_s), _split(b_s)
            if ta != tb or len(na) != len(nb):
                yield path, "text", a, b
                return
            for x, y in zip(na, nb, strict=True):
                stats["numbers"] += 1
                if not _close(x, y, rtol, atol):
                    yield path, "number", a, b
                    return
        elif a != b:
            yield path, "type", a, b

    return walk(before, after, ""), stats


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("before", type=Path)
    p.add_argument("after", type=Path)
    p.add_argument("--rtol", type=float, default=0.0, help="relative tolerance (default 0: exact)")
    p.add_argument("--atol", type=float, default=0.0, help="absolute tolerance (default 0: exact)")
    args = p.parse_args(argv)
    before, after = (json.loads(f.read_text()) for f in (args.before, args.after))
    diffs, stats = compare(
        before, after, str(args.before.parent), str(args.after.parent), args.rtol, args.atol
    )
    n = added = 0
    for path, what, a, b in diffs:
        if what == "added":
            added += 1
            print(f"ADDED {path}: {b!r}")
            continue
        n += 1
        print(f"DIFF {what} {path}: {a!r} -> {b!r}")
    studies = len(after.get("studies", {}))
    print(
        f"{args.before} vs {args.after}: {stats['numbers']} numbers in {studies} studies compared, "
        f"{n} differences, {added} fields added "
        f"(rtol={args.rtol}, atol={args.atol}; skipped: {sorted(SKIPPED_KEYS)})"
    )
    return 1 if n else 0


if __name__ == "__main__":
    sys.exit(main())
