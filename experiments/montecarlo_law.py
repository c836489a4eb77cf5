"""Monte-Carlo P(contact) of the slit crossing under another friction law / integrator, sample by
sample (issue 14 item 4): the samples of `sccm montecarlo` (same draws: sample i depends on
(seed, i) only), each crossing run unbatched, one compiled program for all (the sample's arm
is data).

    python experiments/montecarlo_law.py [--study configs/studies/slit_mc.toml] [--quick]
        [--samples 8] [--seed 0] [--integrator generalized_alpha] [--friction-law stick_slip]
        [--time-step-ms 2] [--presliding-length 0] [--out out/montecarlo_law.json]

Why not `sccm montecarlo` itself: it `vmap`s the samples (`batch.map_samples`, even at
--batch 1), and under vmap generalized-alpha's `lax.cond` refactor branch (force Jacobian +
LU, ~10 times a Newton evaluation) becomes a select that runs at every Newton iteration
(docs/dynamics.md). Unbatched, the stick_slip crossing costs what one `sccm slit` costs.
Prints one line per sample as it finishes and the P(contact) with its 95 % Wilson interval;
writes the per-sample numbers to --out (JSON, rewritten after every sample).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.config.arm import DEFAULT_CONFIG, load_arm
from sccm_jax.sim.rollout import FAILURES
from sccm_jax.studies.montecarlo import wilson_interval
from sccm_jax.studies.montecarlo_run import _sample, prepare
from sccm_jax.studies.montecarlo_sampling import distributions
from sccm_jax.studies.montecarlo_study import PARAMETERS, load_study


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=DEFAULT_CONFIG)
    parser.add_argument("--study", default="configs/studies/slit_mc.toml")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--first", type=int, default=0, help="first sample index")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--integrator", default="generalized_alpha")
    parser.add_argument("--friction-law", default="stick_slip")
    parser.add_argument("--time-step-ms", type=float, default=2.0)
    parser.add_argument("--presliding-length", type=float, default=0.0)
    parser.add_argument("--out", default="out/montecarlo_law.json")
    args = parser.parse_args()

    arm = load_arm(args.config)
    study = dataclasses.replace(load_study(args.study, arm), quick=args.quick)
    if args.seed is not None:
        study = dataclasses.replace(study, seed=args.seed)
    setup = prepare(study, arm)
    base = setup.settings
    h = args.time_step_ms * 1e-3
    every = int(round(base.output_dt / h))
    if abs(every * h - base.output_dt) > 1e-12:
        raise SystemExit(f"--time-step-ms {args.time_step_ms}: not a divisor of the output step")
    settings = dataclasses.replace(
        base,
        integrator=args.integrator,
        friction_law=args.friction_law,
        time_step=h,
        output_every=every,
        jacobian_every=every * (5 if args.integrator == "generalized_alpha" else 1),
        presliding_length=args.presliding_length,
    )
    data = (distributions(study), setup.arm, setup.crossing)
    run = jax.jit(_sample, static_argnums=0)
    print(
        f"{study.name} ({'quick' if study.quick else 'full'}), seed {study.seed}, "
        f"samples {args.first}..{args.first + args.samples - 1}: {settings.integrator}, "
        f"{settings.friction_law}, h = {args.time_step_ms:g} ms, "
        f"presliding length {settings.presliding_length:g} m",
        flush=True,
    )
    rows = []
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for i in range(args.first, args.first + args.samples):
        t0 = time.perf_counter()
        values, m = jax.tree.map(np.asarray, run(settings, data, jnp.asarray(i, jnp.int32)))
        row = {
            "sample": i,
            **{p: float(values[k]) for k, p in enumerate(PARAMETERS[:6])},
            "contact": bool(m.contact),
            "first_contact_time_s": float(m.first_contact_time),
            "min_clearance_mm": 1e3 * float(m.min_clearance),
            "max_deviation_mm": 1e3 * float(m.max_deviation),
            "amplitude_mm": 1e3 * float(m.amplitude),
            "failure": FAILURES[int(m.failure)],
            "failure_time_s": float(m.failure_time),
            "seconds": time.perf_counter() - t0,
        }
        rows.append(row)
        print(
            f"sample {i}: mu {row['hole_mu']:.3f}, pretension {row['pretension']:.1f} N: "
            f"contact {row['contact']} at {row['first_contact_time_s']:.3f} s, smallest "
            f"clearance {row['min_clearance_mm']:.3f} mm, max deviation "
            f"{row['max_deviation_mm']:.3f} mm, failure {row['failure']} "
            f"({row['seconds']:.0f} s)",
            flush=True,
        )
        ok = [r for r in rows if r["failure"] == "none"]
        hits = sum(r["contact"] for r in ok)
        lo, hi = wilson_interval(hits, len(ok))
        summary = {
            "study": args.study,
            "quick": study.quick,
            "seed": study.seed,
            "settings": dataclasses.asdict(settings),
            "simulated": len(ok),
            "failed": len(rows) - len(ok),
            "contacts": hits,
            "p_contact": hits / len(ok) if ok else None,
            "wilson95": [lo, hi],
            "samples": rows,
        }
        out.write_text(json.dumps(summary, indent=1))
    print(
        f"P(contact) = {hits}/{len(ok)} (Wilson 95 % [{lo:.3f}, {hi:.3f}]), "
        f"{len(rows) - len(ok)} failed; {out}",
        flush=True,
    )


if __name__ == "__main__":
    main()
