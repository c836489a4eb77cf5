"""One benchmark table for the CPU or a GPU (printed and saved; speed is never asserted).

    python -m benchmarks.run --device gpu                 # the full GPU suite (about 20 min)
    python -m benchmarks.run --device cpu --suite quick   # small sizes: a smoke run (~3 min)
    python -m benchmarks.run --device gpu --only kernel,trajectory --budget 600

Every case of the suite runs in its own child process (fresh JAX: its own compile, its own
peak-memory figure, its own time limit), workloads from `benchmarks.workloads`. Rows are
appended to ``<out>/rows.jsonl`` as they are measured, so a run cut short keeps what it
measured; at the end ``<out>/benchmark.json`` (versions, device, rows) and
``<out>/benchmark.md`` (the table, the ratios, the targets of issue 8) are written and the
table is printed. The parent process never imports JAX (it would take GPU memory).

Columns: workload, variant, batch, precision, compile [s] (trace + lower + compile), rate
(samples, simulated seconds or calls per wall second of the compiled program), wall [s] of
the timed run, peak device memory [MiB] (GPU allocator peak; CPU: peak resident set of the
child), notes (divergences, errors, float32 error, time-limit stops).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Each case: (time limit [s], {"workload": name, ...workload arguments}).
GPU_SUITE = [  # in priority order: a run cut short keeps the first rows
    (120, {"workload": "kernel", "kernel": "cartesian_stiffness",
           "batches": [1, 1024, 65536, 1048576], "chunk": 65536}),
    (200, {"workload": "trajectory", "batches": [1, 1024], "seconds": 20.0, "chunk_seconds": 1.0}),
    (200, {"workload": "trajectory", "batches": [1024], "seconds": 20.0, "chunk_seconds": 1.0,
           "integrator": "generalized_alpha"}),
    (90, {"workload": "mujoco_c", "batches": [1024],
          "integrators": [["DISCRETE", 2e-3, 2.0], ["IMPLICITFAST", 2e-4, 0.2]]}),
    (120, {"workload": "frictionless", "batches": [1024, 4096], "seconds": 2.0,
           "chunk_seconds": 1.0}),
    (100, {"workload": "profile", "batch": 1024}),
    (300, {"workload": "montecarlo", "samples": 1024, "batch": 1024, "chunk": 1024}),
    (90, {"workload": "mjx_rollout", "links": 10, "batches": [1], "steps": 100}),
    (100, {"workload": "mjx_rollout", "links": 20, "batches": [1], "steps": 100}),
    (130, {"workload": "mjx_rollout", "links": 30, "batches": [1], "steps": 100}),
    (60, {"workload": "mujoco_c", "batches": [16], "threads": 1,
          "integrators": [["DISCRETE", 2e-3, 2.0]]}),
    (90, {"workload": "kernel", "kernel": "cartesian_stiffness", "dtype": "float32",
          "batches": [1024, 65536, 1048576], "chunk": 65536}),
    (90, {"workload": "kernel", "kernel": "natural_frequencies",
          "batches": [1, 1024, 16384], "chunk": 16384}),
    (100, {"workload": "frictionless", "batches": [4096], "seconds": 2.0, "chunk_seconds": 1.0,
           "unroll": [5]}),
    (90, {"workload": "kernel", "kernel": "cartesian_stiffness",
          "batches": [1048576], "chunk": 131072}),
    (240, {"workload": "trajectory", "batches": [4096], "seconds": 20.0, "chunk_seconds": 1.0}),
    (240, {"workload": "mjx_rollout", "links": 10, "batches": [64], "steps": 100}),
    # the sticking law (issue 14), first 2 s of the paper trajectory: cases 17:
    (200, {"workload": "trajectory", "batches": [1024], "seconds": 2.0, "chunk_seconds": 0.5,
           "integrator": "generalized_alpha", "friction_law": "stick_slip",
           "newton_max_iter": 60}),
    (200, {"workload": "trajectory", "batches": [1024], "seconds": 2.0, "chunk_seconds": 0.5,
           "integrator": "generalized_alpha", "friction_law": "stick_slip",
           "newton_max_iter": 60, "time_step_ms": 4.0}),
    # case 19: case 17 with rollouts that do not wait for each other (sim.asynchronous)
    (200, {"workload": "trajectory", "batches": [1024], "seconds": 2.0, "chunk_seconds": 0.5,
           "integrator": "generalized_alpha", "friction_law": "stick_slip",
           "newton_max_iter": 60, "asynchronous": True}),
    # cases 20, 21: the asynchronous driver over the whole 20 s, and at batch 4096
    (320, {"workload": "trajectory", "batches": [1024], "seconds": 20.0, "chunk_seconds": 1.0,
           "integrator": "generalized_alpha", "friction_law": "stick_slip",
           "newton_max_iter": 60, "asynchronous": True}),
    (200, {"workload": "trajectory", "batches": [4096], "seconds": 2.0, "chunk_seconds": 0.5,
           "integrator": "generalized_alpha", "friction_law": "stick_slip",
           "newton_max_iter": 60, "asynchronous": True}),
    # case 22: case 19 refactoring once 3/4 of the rollouts wait (default 1/2)
    (200, {"workload": "trajectory", "batches": [1024], "seconds": 2.0, "chunk_seconds": 0.5,
           "integrator": "generalized_alpha", "friction_law": "stick_slip",
           "newton_max_iter": 60, "asynchronous": True, "wait": 0.75}),
    # case 23: where case 19's device time goes (docs/performance.md section 12): chunks of
    # 0.1 s with their tick and round counts, one traced ($OUT/trace), the parts timed alone
    (200, {"workload": "async_profile", "batch": 1024, "seconds": 1.2, "chunk_seconds": 0.1,
           "trace": True, "trace_chunk": 5}),
    # case 24: case 20 (1024 x 20 s, asynchronous) in one chunk
    (200, {"workload": "trajectory", "batches": [1024], "seconds": 20.0, "chunk_seconds": 20.0,
           "integrator": "generalized_alpha", "friction_law": "stick_slip",
           "newton_max_iter": 60, "asynchronous": True}),
]  # fmt: skip

QUICK_SUITE = [
    (120, {"workload": "kernel", "kernel": "cartesian_stiffness", "batches": [1, 256],
           "chunk": 256, "repeats": 2}),
    (120, {"workload": "kernel", "kernel": "cartesian_stiffness", "dtype": "float32",
           "batches": [256], "chunk": 256, "repeats": 2}),
    (90, {"workload": "kernel", "kernel": "natural_frequencies", "batches": [16], "chunk": 16,
          "repeats": 2}),
    (150, {"workload": "trajectory", "batches": [1], "seconds": 0.2, "chunk_seconds": 0.1}),
    (60, {"workload": "mujoco_c", "batches": [8], "integrators": [["DISCRETE", 2e-3, 0.2]]}),
    (120, {"workload": "frictionless", "batches": [8], "seconds": 0.2, "chunk_seconds": 0.1,
           "unroll": [1, 5]}),
    (120, {"workload": "mjx_rollout", "links": 5, "batches": [1, 4], "steps": 10}),
    (120, {"workload": "profile", "batch": 8}),
    (200, {"workload": "montecarlo", "samples": 2, "batch": 2, "chunk": 2, "quick": True}),
]  # fmt: skip

# K_e methods side by side (issue 18): the default (structured, LAPACK / cuSOLVER small
# factors), structured with unrolled jnp factors, and the dense 2N x 2N Cholesky reference.
_KE = {"workload": "kernel", "batches": [1, 1024, 65536, 1048576], "chunk": 65536}
KERNEL_SUITE = [
    (110, {**_KE, "kernel": "cartesian_stiffness"}),
    (110, {**_KE, "kernel": "cartesian_stiffness, dense"}),
    (110, {**_KE, "kernel": "cartesian_stiffness, structured-unrolled"}),
    (90, {**_KE, "kernel": "cartesian_stiffness", "batches": [1048576], "chunk": 262144}),
]

SUITES = {"gpu": GPU_SUITE, "quick": QUICK_SUITE, "cpu": QUICK_SUITE, "kernels": KERNEL_SUITE}

TARGETS = (
    "issue 8 targets (one H100): >= 1e6 cartesian_stiffness evaluations/s in float64; "
    "1024 rollouts of the 20 s paper trajectory with friction in <= 60 s; "
    ">= 5x the MuJoCo C rollout throughput of the machine's CPU on the frictionless arm"
)


def versions() -> dict:
    out = {"python": platform.python_version()}
    for name in ("jax", "jaxlib", "jax-cuda13-plugin", "jax-cuda12-plugin", "mujoco",
                 "mujoco-mjx", "numpy"):  # fmt: skip
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def host() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    out = {"cpu": cpu, "cores": os.cpu_count()}
    try:
        smi = subprocess.run(
            ["nvidia-smi", "--query-gpu=name,memory.total,driver_version", "--format=csv,noheader"],
            capture_output=True,
            text=True,
            timeout=20,
        )
        if smi.returncode == 0:
            out["gpus"] = [g.strip() for g in smi.stdout.strip().splitlines()]
    except (OSError, subprocess.TimeoutExpired):
        pass
    return out


# ------------------------------------------------------------------------------------------
# Child: run one case, print rows
# ------------------------------------------------------------------------------------------


def child(case: dict) -> int:
    sys.path.insert(0, str(ROOT))
    os.chdir(ROOT)
    import jax

    import sccm_jax  # noqa: F401  (float64, OPENBLAS_NUM_THREADS)
    from benchmarks.workloads import WORKLOADS

    dev = jax.devices()[0]
    device = f"{dev.platform} {dev.device_kind}"
    for r in WORKLOADS[case["workload"]](case):
        r["device"] = device
        print("ROW " + json.dumps(r), flush=True)
    return 0


# ------------------------------------------------------------------------------------------
# Parent: run the suite, collect, write, print
# ------------------------------------------------------------------------------------------


def run_case(limit: float, case: dict, env: dict, log) -> list[dict]:
    case = dict(case, time_limit_s=max(limit - 20.0, 10.0))
    cmd = [sys.executable, "-m", "benchmarks.run", "--child", json.dumps(case)]
    start = time.perf_counter()
    rows: list[dict] = []
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    tail: list[str] = []
    try:
        import selectors

        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        while True:
            left = limit - (time.perf_counter() - start)
            if left <= 0:
                raise subprocess.TimeoutExpired(cmd, limit)
            if not sel.select(timeout=min(left, 5.0)):
                continue
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("ROW "):
                r = json.loads(line[4:])
                r["case"] = case["workload"]
                rows.append(r)
                log(r)
            else:
                tail = (tail + [line.rstrip()])[-15:]
        proc.wait(timeout=30)
        if proc.returncode != 0:
            rows.append(failed_row(case, f"exit {proc.returncode}: " + " | ".join(tail[-3:])))
            log(rows[-1])
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        rows.append(failed_row(case, f"time limit {limit:.0f} s reached (killed)"))
        log(rows[-1])
    return rows


def failed_row(case: dict, why: str) -> dict:
    label = {k: v for k, v in case.items() if k not in ("workload", "time_limit_s")}
    return {
        "workload": case["workload"],
        "variant": json.dumps(label),
        "batch": None,
        "precision": case.get("dtype", "float64"),
        "compile_s": None,
        "rate": None,
        "unit": "",
        "wall_s": None,
        "peak_mb": None,
        "notes": "NOT MEASURED: " + why,
        "case": case["workload"],
    }


def _num(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def table(rows: list[dict]) -> str:
    head = "| workload | variant | batch | precision | compile [s] | rate | unit | wall [s] "
    head += "| peak [MiB] | notes |\n|---|---|---|---|---|---|---|---|---|---|\n"
    body = "".join(
        f"| {r['workload']} | {r['variant']} | {_num(r['batch'], 'd')} | {r['precision']} "
        f"| {_num(r['compile_s'], '.1f')} | {_num(r['rate'], '.4g')} | {r['unit']} "
        f"| {_num(r['wall_s'], '.3g')} | {_num(r['peak_mb'], '.0f')} | {r['notes']} |\n"
        for r in rows
    )
    return head + body


def ratios(rows: list[dict]) -> list[str]:
    """Ratios of rates measured in this run (same machine), and the targets."""
    out = []
    measured = [r for r in rows if r["rate"]]
    k_e = [r for r in measured if r["workload"] == "cartesian_stiffness"]
    for prec in ("float64", "float32"):
        best = max((r for r in k_e if r["precision"] == prec), key=lambda r: r["rate"], default=0)
        if best:
            out.append(
                f"cartesian_stiffness {prec}: best {best['rate']:.3g} samples/s "
                f"(batch {best['batch']}, {best['variant']}); targets (float64) 1e6/s "
                f"(issue 8): {best['rate'] / 1e6:.2f}x, 1e7/s (issue 18): {best['rate'] / 1e7:.2f}x"
            )
    for r in (r for r in k_e if r["precision"] == "float64"):
        for other in measured:
            if other["workload"].startswith("cartesian_stiffness, ") and (
                other["batch"],
                other["precision"],
            ) == (r["batch"], "float64"):
                out.append(
                    f"cartesian_stiffness (structured, {r['variant']}) / {other['workload']} "
                    f"({other['variant']}), batch {r['batch']}: {r['rate'] / other['rate']:.3g}x"
                )
    for r in measured:
        if r["workload"] == "trajectory, friction" and r["batch"] == 1024:
            wall = 1024 * 20.0 / r["rate"]
            out.append(
                f"trajectory 1024 x 20 s ({r['variant']}): {wall:.1f} s wall (target <= 60 s)"
            )
    mj = {
        r["batch"]: r
        for r in measured
        if r["workload"] == "frictionless rollout" and r["variant"].startswith("MuJoCo C DISCRETE")
    }
    ref = max(mj.values(), key=lambda r: r["rate"], default=None)
    if ref:
        for r in measured:
            if r["workload"] == "frictionless rollout" and not r["variant"].startswith("MuJoCo"):
                out.append(
                    f"frictionless, batch {r['batch']}: {r['variant']} / {ref['variant']} "
                    f"(batch {ref['batch']}) = {r['rate'] / ref['rate']:.3g}x (target >= 5x)"
                )
    depth = sorted(
        (r for r in measured if r["workload"] == "mjx depth"), key=lambda r: r["variant"]
    )
    if depth:
        per_step = ", ".join(f"{r['variant'].split(', ')[-1]}: {r['notes'].split(';')[0]}"
                             for r in depth)  # fmt: skip
        out.append(f"MJX depth check (batch 1): {per_step}")
    return out


def report(rows: list[dict], header: dict, device_flag: str) -> str:
    """The markdown page: command, versions, host, the table, the ratios and the targets."""
    device = next((r["device"] for r in rows if r.get("device")), device_flag)
    md = f"# Benchmark table ({device})\n\n`{header['command']}`, {header['started']}\n\n"
    md += f"Versions: {json.dumps(header['versions'])}\n\nHost: {json.dumps(header['host'])}\n\n"
    md += table(rows) + "\n" + "".join(f"- {line}\n" for line in ratios(rows))
    return md + f"- {TARGETS}\n"


def pick_cases(suite: list, cases: str) -> list:
    """The cases of `suite` that `cases` names: a slice "first:last" or indices "19,17" (run in
    that order)."""
    if ":" in cases:
        first, _, last = cases.partition(":")
        return suite[int(first) if first else None : int(last) if last else None]
    picked = []
    for index in (int(i) for i in cases.split(",")):
        if not 0 <= index < len(suite):
            raise IndexError(f"case {index} is not in the suite (0 to {len(suite) - 1})")
        picked.append(suite[index])
    return picked


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", choices=("cpu", "gpu"), default="cpu")
    ap.add_argument("--suite", choices=sorted(SUITES), default=None,
                    help="case list (default: gpu on --device gpu, quick on cpu)")  # fmt: skip
    ap.add_argument("--only", default="", help="comma-separated workload names to keep")
    ap.add_argument("--budget", type=float, default=3600.0, help="total seconds for the suite")
    ap.add_argument("--out", default=None, help="output folder (default out/bench-<device>)")
    ap.add_argument("--cases", default=":",
                    help="a slice of the suite (0:5, 5:) or indices in order (19,17)")  # fmt: skip
    ap.add_argument(
        "--render", nargs="*", default=None, help="only write the table from these rows.jsonl files"
    )
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(json.loads(args.child))
    if args.render is not None:
        rows = [json.loads(line) for f in args.render for line in Path(f).read_text().splitlines()]
        saved = Path(args.render[0]).parent / "header.json"  # written next to the rows, if any
        header = json.loads(saved.read_text()) if saved.exists() else {}
        header = {"versions": {}, "host": {}, "started": "", **header}
        header["command"] = (
            f"{header.get('command', '')} (rendered from {len(args.render)} file(s))"
        )
        md = report(rows, header, args.device)
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            (Path(args.out) / "benchmark.md").write_text(md)
        print(md)
        return 0

    suite = SUITES[args.suite or ("gpu" if args.device == "gpu" else "quick")]
    only = {w for w in args.only.split(",") if w}
    unknown = only - {c["workload"] for _, c in GPU_SUITE + QUICK_SUITE}
    if unknown:
        ap.error(f"--only: unknown workload(s) {sorted(unknown)}")
    try:
        suite = pick_cases(suite, args.cases)
    except (ValueError, IndexError) as err:
        ap.error(f"--cases {args.cases!r}: {err}")
    suite = [(t, c) for t, c in suite if not only or c["workload"] in only]
    out = Path(args.out or ROOT / "out" / f"bench-{args.device}")
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, JAX_PLATFORMS="cuda" if args.device == "gpu" else "cpu")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONUNBUFFERED"] = "1"
    header = {
        "versions": versions(),
        "host": host(),
        "device_flag": args.device,
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": " ".join(sys.argv),
    }
    print(json.dumps(header), flush=True)
    log_path = out / "rows.jsonl"
    log_path.write_text("")

    def log(r: dict) -> None:
        with log_path.open("a") as fh:
            fh.write(json.dumps(r) + "\n")
        print(
            f"  {r['workload']:22s} {r['variant'][:48]:48s} batch {_num(r['batch'], 'd'):>8s}"
            f" {r['precision']}: {_num(r['rate'], '.4g')} {r['unit']}, compile "
            f"{_num(r['compile_s'], '.1f')} s  {r['notes'][:90]}",
            flush=True,
        )

    rows: list[dict] = []
    start = time.perf_counter()
    timed_out: set[str] = set()  # workloads whose case measured nothing: later (larger) skip
    for limit, case in suite:
        left = args.budget - (time.perf_counter() - start)
        if left < 30 or case["workload"] in timed_out:
            why = "suite budget spent" if left < 30 else "an earlier, smaller case timed out"
            rows.append(failed_row(case, why))
            log(rows[-1])
            continue
        print(f"[{time.perf_counter() - start:6.0f} s] {json.dumps(case)}", flush=True)
        got = run_case(min(limit, left), case, env, log)
        if case["workload"] == "mjx_rollout" and not any(r["rate"] for r in got):
            timed_out.add(case["workload"])  # not even batch 1 came: deeper chains won't
        rows += got
    md = report(rows, header, args.device)
    (out / "benchmark.json").write_text(json.dumps({**header, "rows": rows}, indent=1) + "\n")
    (out / "benchmark.md").write_text(md)
    print("\n" + md, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
