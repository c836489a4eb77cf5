"""Where the wall time of one `sccm montecarlo` command goes: imports, plan, compilation, runs,
figures and files.

    python benchmarks/montecarlo_phases.py [--json FILE] -- montecarlo --study \\
        sccm_jax/configs/studies/slit_mc.toml --samples 8 --out /tmp/mc8

Runs the command line after ``--`` through `sccm_jax.app.cli.main` in this process (the same
code as ``python -m sccm_jax.cli``, the compilation cache included: SCCM_NO_CACHE=1 or
--no-cache for a cold run) and listens to jax's monitoring events: tracing, lowering to MLIR
and the backend compile (a persistent-cache hit is a short "compile" that reads the file) of
every jit-ed program. Prints the programs that took longest, the cache hits and the split of the
command's wall time (the study's own `seconds` from summary.json, minus the compilation inside
each phase), with the process's CPU seconds and the load average before and after (the machine
is shared).
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

T_START = time.perf_counter()
EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
    "/jax/core/compile/backend_compile_duration": "compile",
}


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _union(intervals) -> float:
    """Length of the union of (start, end) intervals (nested jit traces overlap their caller's)."""
    total, reach = 0.0, -float("inf")
    for s, e in sorted(intervals):
        if e > reach:
            total += e - max(s, reach)
            reach = e
    return total


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    json_path = None
    if argv[:1] == ["--json"]:
        json_path, argv = argv[1], argv[2:]
    if argv[:1] == ["--"]:
        argv = argv[1:]
    out = Path(argv[argv.index("--out") + 1]) if "--out" in argv else None
    load0 = os.getloadavg()

    import jax  # noqa: F401  (import time is part of the start-up)
    from jax._src import monitoring

    spans: list[tuple[str, str, float, float]] = []  # (kind, function, start, end) perf_counter
    hits = defaultdict(float)
    offset = time.time() - time.perf_counter()

    def on_span(event, start, end, **kw):
        if event in EVENTS:
            spans.append((EVENTS[event], kw.get("fun_name", "?"), start - offset, end - offset))

    def on_duration(event, duration, **kw):
        if event == "/jax/compilation_cache/compile_time_saved_sec":
            hits["saved_s"] += duration
            hits["hits"] += 1

    monitoring.register_event_time_span_listener(on_span)
    monitoring.register_event_duration_secs_listener(on_duration)

    from sccm_jax.app.cli import main as cli_main
    from sccm_jax.studies import montecarlo as mc

    phases: list[tuple[str, float, float]] = []  # (name, start, end) perf_counter

    def timed(name, fn):
        def wrapper(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                phases.append((name, t0, time.perf_counter()))

        return wrapper

    # the command's stages (looked up at call time by `cmd_montecarlo` / `MonteCarloRun`)
    mc.prepare = timed("plan (prepare)", mc.prepare)
    mc.run_samples = timed("samples", mc.run_samples)
    mc.run_sensitivities = timed("sensitivities", mc.run_sensitivities)
    mc.MonteCarloRun.figures = timed("figures and files", mc.MonteCarloRun.figures)

    t_main, cpu_main = time.perf_counter(), _cpu()
    rc = cli_main(argv)
    t_end, cpu_end = time.perf_counter(), _cpu()
    seconds = {}
    if out is not None and (out / "summary.json").exists():
        summary = json.loads((out / "summary.json").read_text())
        seconds = summary.get("results", {}).get("seconds", {})

    per_kind = {k: _union([(s, e) for kk, _, s, e in spans if kk == k]) for k in EVENTS.values()}
    per_fun = defaultdict(float)
    for kind, fun, s, e in spans:
        per_fun[(kind, fun)] += e - s
    compile_total = _union([(s, e) for _, _, s, e in spans])
    # the largest program (the sample or sensitivity pass): its compilation counts apart
    top = sorted(per_fun.items(), key=lambda kv: -kv[1])[:8]
    record = {
        "argv": argv,
        "rc": rc,
        "wall_s": {
            "imports": t_main - T_START,
            "command": t_end - t_main,
            "total": t_end - T_START,
        },
        "cpu_s": {"command": cpu_end - cpu_main, "total": cpu_end},
        "study_seconds": seconds,
        "compilation_s": dict(per_kind) | {"all": compile_total},
        "largest_programs_s": [{"kind": k, "fun": f, "s": s} for (k, f), s in top],
        "cache": dict(hits),
        "loadavg_before": load0,
        "loadavg_after": os.getloadavg(),
    }
    split = {}
    for name, s0, e0 in phases:
        comp = _union([(s, min(e, e0)) for _, _, s, e in spans if s0 <= s < e0])
        split[name] = {"wall_s": e0 - s0, "compilation_s": comp, "rest_s": e0 - s0 - comp}
    covered = sum(e - s for _, s, e in phases)
    split["other (arm, study, summary)"] = {"wall_s": t_end - t_main - covered}
    record["phases"] = split
    print(json.dumps(record, indent=1))
    if json_path:
        Path(json_path).write_text(json.dumps(record, indent=1))
    return rc


if __name__ == "__main__":
    sys.exit(main())
