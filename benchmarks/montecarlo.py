"""Monte-Carlo throughput of the slit-crossing study: samples per second.

Runs the study of configs/studies/slit_mc.toml (its distributions) on the scenario's full
crossing, first one chunk to compile, then `--samples` timed. Prints one line per run and a
JSON record (also written with --json). Examples::

    python benchmarks/montecarlo.py --samples 32 --batch 8 --chunk 32            # CPU
    python benchmarks/montecarlo.py --platform cuda --samples 1024 --batch 256 --chunk 1024
    python benchmarks/montecarlo.py --platform cuda --devices 2 --samples 2048 --batch 256

--devices N shards over the first N devices (default all); --quick uses the scenario's [quick]
horizon and time step; --time-step, --output-every, --integrator, --jacobian-every and
--velocity-scale override the scenario's integration and the arm's friction smoothing
(convergence checks; with --json and at most 64 samples the per-sample metrics are written too).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--samples", type=int, default=32)
    p.add_argument("--chunk", type=int, default=None, help="samples per call (default: samples)")
    p.add_argument("--batch", type=int, default=8, help="samples vmap-ed per device")
    p.add_argument("--platform", default=None, help="cpu or cuda (sets JAX_PLATFORMS)")
    p.add_argument("--devices", type=int, default=None, help="use the first N devices")
    p.add_argument("--config", default="configs/paper.toml")
    p.add_argument("--study", default="configs/studies/slit_mc.toml")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-step", type=float, default=None, help="override h [s]")
    p.add_argument("--output-every", type=int, default=None, help="override steps per sample")
    p.add_argument("--integrator", default=None, help="override the scenario's integrator")
    p.add_argument("--jacobian-every", type=int, default=None, help="override steps per Jacobian")
    p.add_argument(
        "--velocity-scale", type=float, default=None, help="override the friction smoothing v_s"
    )
    p.add_argument("--json", default=None, help="also write the record to this file")
    p.add_argument(
        "--no-warmup", action="store_true", help="skip the compile run (timing includes it)"
    )
    args = p.parse_args()
    if args.platform:
        os.environ["JAX_PLATFORMS"] = args.platform

    import dataclasses

    import jax
    import numpy as np

    import sccm_jax as sj
    from sccm_jax.app.io import versions
    from sccm_jax.batch import device_summary, sample_mesh
    from sccm_jax.studies import montecarlo as mc
    from sccm_jax.studies.slit import load_scenario

    arm = sj.load_arm(args.config)
    if args.velocity_scale is not None:
        arm = arm.replace(sliding_velocity_scale=jax.numpy.asarray(args.velocity_scale))
    study = mc.load_study(args.study, arm)
    scenario = load_scenario(study.scenario, quick=args.quick)
    changes = {
        "time_step": args.time_step,
        "output_every": args.output_every,
        "integrator": args.integrator,
        "jacobian_every": args.jacobian_every,
    }
    settings = dataclasses.replace(
        scenario.settings, **{k: v for k, v in changes.items() if v is not None}
    )
    scenario = dataclasses.replace(scenario, settings=settings)
    chunk = args.chunk or args.samples
    study = dataclasses.replace(
        study,
        samples=args.samples,
        chunk=chunk,
        batch=args.batch,
        seed=args.seed,
        quick=args.quick,
    )
    devices = jax.devices()[: args.devices] if args.devices else jax.devices()
    mesh = sample_mesh(devices)
    t0 = time.perf_counter()
    setup = mc.prepare(study, arm, scenario)
    t_plan = time.perf_counter() - t0
    steps = (setup.crossing.time.shape[0] - 1) * setup.settings.output_every
    t_first = None
    if not args.no_warmup:
        t0 = time.perf_counter()
        mc.run_samples(study, setup, min(chunk, args.samples), chunk, mesh)
        t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = mc.run_samples(study, setup, args.samples, chunk, mesh)
    t_run = time.perf_counter() - t0
    ok = res["failure"] == 0
    record = {
        "samples": args.samples,
        "chunk": chunk,
        "batch": args.batch,
        "quick": args.quick,
        "steps_per_sample": int(steps),
        "time_step_s": setup.settings.time_step,
        "integrator": setup.settings.integrator,
        "plan_seconds": t_plan,
        "first_chunk_seconds_with_compile": t_first,
        "seconds": t_run,
        "samples_per_second": args.samples / t_run,
        "sample_steps_per_second": args.samples * steps / t_run,
        "simulated": int(ok.sum()),
        "contacts": int((res["contact"].astype(bool) & ok).sum()),
        "mean_min_clearance_m": float(np.mean(res["min_clearance"][ok])) if ok.any() else None,
        "velocity_scale_m_s": float(arm.sliding_velocity_scale),
        "per_sample": {
            k: np.asarray(res[k]).tolist()
            for k in ("min_clearance", "amplitude", "max_deviation", "failure")
        }
        if args.samples <= 64
        else None,
        "devices": device_summary(mesh),
        "versions": versions(),
    }
    print(
        f"{record['devices']['platform']} x{record['devices']['device_count']}: "
        f"{args.samples} samples x {steps} steps in {t_run:.2f} s = "
        f"{record['samples_per_second']:.2f} samples/s "
        f"({record['sample_steps_per_second']:.3g} sample-steps/s; "
        f"{'compile included' if t_first is None else f'warm-up with compile {t_first:.1f} s'}; "
        f"batch {args.batch}, chunk {chunk})"
    )
    print(json.dumps({k: v for k, v in record.items() if k != "per_sample"}))
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sys.exit(main())
