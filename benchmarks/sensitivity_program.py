"""Trace, lowering, compile and run time of the Monte-Carlo sensitivity program (printed).

    python benchmarks/sensitivity_program.py [--samples 2] [--full] [--save grads.npy]

The program is `studies.montecarlo_run._sensitivities` (the value rollouts of a group of
samples, then reverse mode up to each one's smallest clearance) of the slit_mc study, on the
quick crossing unless --full, for samples 0 .. n - 1 as one vmap: ``jax.jit(...).trace``,
``.lower()``, ``.compile()`` and two calls, each timed; no compilation cache. --save writes
the (n, 8) sensitivities, to compare two code versions (run each in its own process; the
machine is shared, so compare runs made back to back, in both orders).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import sccm_jax as sj  # noqa: E402
from sccm_jax.studies import montecarlo as mc  # noqa: E402
from sccm_jax.studies import montecarlo_run as mr  # noqa: E402
from sccm_jax.studies.montecarlo_sampling import distributions  # noqa: E402
from sccm_jax.studies.slit import load_scenario  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2)
    ap.add_argument("--full", action="store_true", help="the full crossing (default: quick)")
    ap.add_argument("--save", default="", help="write the sensitivities (n, 8) to this .npy")
    args = ap.parse_args(argv)
    arm = sj.load_arm("configs/paper.toml")
    quick = not args.full
    study = mc.load_study("sccm_jax/configs/studies/slit_mc.toml", arm)
    study = dataclasses.replace(study, quick=quick)
    setup = mr.prepare(study, arm, load_scenario(study.scenario, quick=quick))
    data = (distributions(study), setup.arm, setup.crossing)
    indices = jnp.arange(args.samples)
    fn = jax.jit(lambda data, indices: mr._sensitivities(setup.settings, data, indices))
    print(f"{sj.__file__}, {args.samples} samples, {'quick' if quick else 'full'} crossing")
    start = time.perf_counter()
    traced = fn.trace(data, indices)
    t_trace = time.perf_counter()
    lowered = traced.lower()
    t_lower = time.perf_counter()
    exe = lowered.compile()
    t_compile = time.perf_counter()
    print(
        f"trace {t_trace - start:.1f} s, lower {t_lower - t_trace:.1f} s, "
        f"compile {t_compile - t_lower:.1f} s",
        flush=True,
    )
    for call in ("first", "second"):
        begin = time.perf_counter()
        out = jax.block_until_ready(exe(data, indices))
        print(f"{call} call {time.perf_counter() - begin:.1f} s", flush=True)
    if args.save:
        np.save(args.save, np.asarray(out[2]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
