"""Where a traced program's device time goes: a summary of a JAX profiler trace.

`capture(directory, fn, *args)` runs ``fn(*args)`` under `jax.profiler.trace` with a
Perfetto trace (the JSON that jaxlib writes itself, no TensorBoard needed); `summarize(path)`
reads the ``perfetto_trace.json.gz`` under it and sums the complete ('X') events of the device
processes (names holding "/device:") by kernel name: count, total and mean duration [us], the
share of the device's busy time, and the busy share of the traced span (a low one means the
card waits for launches or for the host).

    python -m benchmarks.trace DIRECTORY [--top 30]
"""

from __future__ import annotations

import argparse
import glob
import gzip
import json
import os
import re
from collections import defaultdict


def capture(directory: str, fn, *args):
    """``fn(*args)`` traced into `directory` (its result returned, blocked until ready)."""
    import jax

    with jax.profiler.trace(directory, create_perfetto_trace=True):
        return jax.block_until_ready(fn(*args))


def trace_file(directory: str) -> str:
    """The newest ``perfetto_trace.json.gz`` under `directory`."""
    found = glob.glob(os.path.join(directory, "**", "perfetto_trace.json.gz"), recursive=True)
    if not found:
        raise FileNotFoundError(f"{directory}: no perfetto_trace.json.gz under it")
    return max(found, key=os.path.getmtime)


def _family(name: str) -> str:
    """A kernel's family: the fusion kind without its number, or the library routine."""
    return re.sub(r"[._]?\d+$", "", name) or name


def summarize(directory: str, top: int = 30) -> dict:
    """Device time of the trace under `directory` by kernel name and by family."""
    with gzip.open(trace_file(directory), "rt") as f:
        events = json.load(f)["traceEvents"]
    names = {
        e["pid"]: e["args"]["name"]
        for e in events
        if e.get("ph") == "M" and e.get("name") == "process_name"
    }
    device = {p for p, n in names.items() if "/device:" in n}
    kernels = [e for e in events if e.get("ph") == "X" and e.get("pid") in device]
    if not kernels:
        return {"device_processes": sorted(names.values()), "kernels": 0}
    begin = min(e["ts"] for e in kernels)
    end = max(e["ts"] + e.get("dur", 0.0) for e in kernels)
    by_name, by_family = defaultdict(lambda: [0, 0.0]), defaultdict(lambda: [0, 0.0])
    for e in kernels:
        for table, key in ((by_name, e["name"]), (by_family, _family(e["name"]))):
            table[key][0] += 1
            table[key][1] += e.get("dur", 0.0)
    busy = sum(v[1] for v in by_name.values())

    def rows(table):
        ranked = sorted(table.items(), key=lambda kv: -kv[1][1])[:top]
        return [
            {"name": k, "count": n, "total_us": t, "mean_us": t / n, "share": t / busy}
            for k, (n, t) in ranked
        ]

    return {
        "device_processes": sorted(names[p] for p in device),
        "kernels": len(kernels),
        "span_us": end - begin,
        "busy_us": busy,
        "busy_share": busy / (end - begin) if end > begin else 0.0,
        "mean_kernel_us": busy / len(kernels),
        "by_family": rows(by_family),
        "by_name": rows(by_name),
    }


def render(summary: dict) -> str:
    """The summary as text: totals, then the families and the names, largest first."""
    if not summary.get("kernels"):
        return f"no device kernels (processes: {summary.get('device_processes')})"
    lines = [
        f"{summary['kernels']} kernels, busy {summary['busy_us'] / 1e3:.1f} ms of a "
        f"{summary['span_us'] / 1e3:.1f} ms span ({100 * summary['busy_share']:.0f} %), "
        f"mean kernel {summary['mean_kernel_us']:.1f} us"
    ]
    for title in ("by_family", "by_name"):
        lines.append(f"{title}: count, total ms, mean us, share")
        for r in summary[title]:
            lines.append(
                f"  {r['name'][:70]:70s} {r['count']:8d} {r['total_us'] / 1e3:9.2f} "
                f"{r['mean_us']:8.1f} {100 * r['share']:5.1f} %"
            )
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directory")
    parser.add_argument("--top", type=int, default=30)
    args = parser.parse_args(argv)
    print(render(summarize(args.directory, args.top)))


if __name__ == "__main__":
    main()
