"""Convergence of the refined slit-crossing plan in its numerical knobs (issue 15): spline knots,
Adam steps, learning rate, and the rollout's time step h (the nominal plan replayed at h / 2 and
h / 4). `sccm_jax.studies.refinement_convergence`; the table is in docs/studies.md.

    python experiments/refinement_convergence.py [--config configs/paper.toml] [--quick]
        [--out DIR] [--only LABEL ...] [--friction-law regularized|stick_slip]
        [--integrator generalized_alpha]

Writes DIR/convergence.json (rewritten after every row) and DIR/plans.npz (the nominal
plans: open loop, feedforward, refined; a Monte-Carlo study's plan_file); prints one line per row.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from sccm_jax.app import compile_cache, io
from sccm_jax.config.arm import DEFAULT_CONFIG, load_arm
from sccm_jax.config.slit import load_scenario
from sccm_jax.studies.refinement_convergence import DEFAULT_VARIANTS, convergence_study


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=DEFAULT_CONFIG)
    parser.add_argument("--scenario", default="configs/scenarios/slit_crossing.toml")
    parser.add_argument("--quick", action="store_true", help="the scenario's [quick] crossing")
    parser.add_argument("--out", default="out/refinement_convergence")
    parser.add_argument("--only", nargs="*", default=None, help="variant labels to run")
    parser.add_argument("--friction-law", default=None, help="override the scenario's law")
    parser.add_argument(
        "--integrator", default=None, help="override the scenario's (stick_slip: generalized_alpha)"
    )
    args = parser.parse_args()
    compile_cache.setup(no_cache=False)  # the CLI's cache: shared with `sccm montecarlo` runs
    arm = load_arm(args.config)
    scenario = load_scenario(args.scenario, quick=args.quick)
    changes = {"friction_law": args.friction_law, "integrator": args.integrator}
    changes = {k: v for k, v in changes.items() if v is not None}
    if changes:
        settings = dataclasses.replace(scenario.settings, **changes)
        scenario = dataclasses.replace(scenario, settings=settings)
    variants = DEFAULT_VARIANTS
    if args.only:
        variants = tuple(v for v in variants if v.label in args.only)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, t0 = [], time.perf_counter()
    header = {"config": args.config, "scenario": scenario.source, "quick": args.quick}

    def on_row(row: dict) -> None:
        rows.append(row)
        io.write_json(out / "convergence.json", header | {"rows": rows})
        at = row["at_h"]
        finer = "".join(
            f"; h/{f}: {1e3 * r['max_deviation_m']:.3f} mm, {1e3 * r['min_clearance_m']:+.3f} mm"
            for f, r in row.get("at_h_over", {}).items()
        )
        print(
            f"{row['label']}: max deviation {1e3 * at['max_deviation_m']:.3f} mm, smallest "
            f"clearance {1e3 * at['min_clearance_m']:+.3f} mm{finer} "
            f"({row['wall_seconds']:.0f} s, {time.perf_counter() - t0:.0f} s total)",
            flush=True,
        )

    def on_plans(plans: dict) -> None:
        io.write_npz(out / "plans.npz", **plans)
        print(f"{out / 'plans.npz'} ({time.perf_counter() - t0:.0f} s)", flush=True)

    result = convergence_study(arm, scenario, variants, on_row=on_row, on_plans=on_plans)
    header |= {k: result[k] for k in ("friction_law", "integrator", "time_step_s")}
    io.write_json(out / "convergence.json", header | {"rows": rows})


if __name__ == "__main__":
    main()
