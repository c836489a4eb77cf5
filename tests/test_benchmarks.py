"""benchmarks.run: the orchestrator records what it measured and what it could not (no speed is
asserted), and a killed case leaves a NOT MEASURED row instead of a gap."""

from __future__ import annotations

import json

import pytest

from benchmarks import run


def _row(workload, variant, batch, rate, **kw):
    r = {
        "workload": workload,
        "variant": variant,
        "batch": batch,
        "precision": "float64",
        "compile_s": 1.0,
        "rate": rate,
        "unit": "sim s/s",
        "wall_s": 1.0,
        "peak_mb": 10.0,
        "notes": "",
    }
    r.update(kw)
    return r


def test_ratios_against_targets():
    rows = [
        _row("cartesian_stiffness", "chunk 65536", 65536, 2.0e6, unit="samples/s"),
        _row("trajectory, friction", "unroll 1", 1024, 1024 * 20.0 / 40.0),
        _row("frictionless rollout", "MuJoCo C DISCRETE h = 2 ms, 16 threads", 1024, 100.0),
        _row("frictionless rollout", "sccm_jax implicit Euler 2 ms, unroll 1", 4096, 700.0),
    ]
    lines = run.ratios(rows)
    assert any("2e+06 samples/s" in line and "2.00x" in line for line in lines)
    assert any("40.0 s wall" in line for line in lines)
    assert any("= 7x" in line for line in lines)


def test_case_that_fails_leaves_a_row(tmp_path):
    logged = []
    env = dict(run.os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(run.ROOT))
    case = {"workload": "no_such_workload"}
    rows = run.run_case(60.0, case, env, logged.append)
    assert len(rows) == 1 and rows[0]["rate"] is None
    assert rows[0]["notes"].startswith("NOT MEASURED: exit 1")
    assert logged == rows
    assert "| no_such_workload |" in run.table(rows)


def test_stopped_rollouts_are_named_with_their_pretension_cause_and_time():
    import numpy as np

    from benchmarks.workloads import stopped_note

    failed = [(3, 4, 1.318), (7, 2, 19.5)]
    note = stopped_note(failed, np.linspace(25.0, 35.0, 8))
    assert note.startswith("stopped: #3 (29.2857 N) Newton did not converge at 1.318 s, #7 (35")
    assert "at 19.500 s" in note and "more" not in note
    assert stopped_note(failed * 5, None, listed=8).endswith(" and 2 more")


# compiles the full-size K_e kernel (the benchmark itself); test_case_that_fails_leaves_a_row
# covers the harness
@pytest.mark.slow
def test_kernel_case_measures_and_writes(tmp_path):
    env = dict(run.os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=str(run.ROOT))
    case = {
        "workload": "kernel",
        "kernel": "cartesian_stiffness",
        "dtype": "float32",
        "batches": [2],
        "chunk": 2,
        "repeats": 1,
    }
    rows = run.run_case(120.0, case, env, lambda r: None)
    assert [r["batch"] for r in rows] == [2]
    r = rows[0]
    assert r["rate"] > 0 and r["compile_s"] > 0 and r["device"].startswith("cpu")
    assert "float32 error vs float64: max" in r["notes"]
    err = float(r["notes"].split("max ")[1].split(",")[0])
    assert err < 1e-3  # float32 K_e within 0.1 % of float64 on the sampled configurations
    json.dumps(rows)  # rows are plain JSON


def test_cases_by_slice_or_by_indices_in_order():
    suite = [(1, {"workload": name}) for name in "abcde"]
    assert [c["workload"] for _, c in run.pick_cases(suite, "3:")] == ["d", "e"]
    assert [c["workload"] for _, c in run.pick_cases(suite, "4,0")] == ["e", "a"]
    with pytest.raises(IndexError, match="case 5 is not in the suite"):
        run.pick_cases(suite, "1,5")


def test_trace_summary_sums_device_kernels_by_name_and_family(tmp_path):
    """`benchmarks.trace.summarize` of a Perfetto trace: only the device process counts, kernels
    summed by name and by family (the name without its number), the busy share of the span."""
    import gzip

    from benchmarks import trace

    def kernel(name, ts, dur, pid=1):
        return {"ph": "X", "pid": pid, "tid": 7, "ts": ts, "dur": dur, "name": name}

    events = [
        {"ph": "M", "pid": 1, "name": "process_name", "args": {"name": "/device:GPU:0"}},
        {"ph": "M", "pid": 9, "name": "process_name", "args": {"name": "/host:CPU"}},
        kernel("loop_fusion_3", 0.0, 10.0),
        kernel("loop_fusion_4", 20.0, 30.0),
        kernel("getrf_panel", 50.0, 40.0),
        kernel("loop_fusion_3", 100.0, 10.0),
        kernel("PjitFunction(step)", 0.0, 500.0, pid=9),  # host: not a kernel
    ]
    folder = tmp_path / "plugins" / "profile" / "run"
    folder.mkdir(parents=True)
    with gzip.open(folder / "perfetto_trace.json.gz", "wt") as f:
        json.dump({"traceEvents": events}, f)
    out = trace.summarize(str(tmp_path))
    assert out["kernels"] == 4 and out["busy_us"] == 90.0 and out["span_us"] == 110.0
    assert out["busy_share"] == pytest.approx(90.0 / 110.0)
    names = {r["name"]: (r["count"], r["total_us"]) for r in out["by_name"]}
    expected = {"loop_fusion_3": (2, 20.0), "loop_fusion_4": (1, 30.0), "getrf_panel": (1, 40.0)}
    assert names == expected
    families = {r["name"]: r["count"] for r in out["by_family"]}
    assert families == {"loop_fusion": 3, "getrf_panel": 1}
    assert "4 kernels" in trace.render(out)
    with pytest.raises(FileNotFoundError, match="no perfetto_trace"):
        trace.summarize(str(tmp_path / "plugins" / "profile" / "run" / "none"))
