"""Monte-Carlo sensitivities: reverse (jax.grad) against forward (jax.jacfwd) mode, one sample.

    python benchmarks/sensitivity_modes.py [--full]

The sensitivity of `sccm montecarlo` is d(min clearance)/d(8 scalar parameters) of one slit
crossing (studies.montecarlo._sensitivity). Prints compile and run seconds of the value, the
forward-mode Jacobian (8 tangents) and the reverse-mode gradient of sample 0 of
configs/studies/slit_mc.toml (quick crossing unless --full), their agreement, and central
differences for two parameters.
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the full crossing (default: quick)")
    args = ap.parse_args(argv)
    arm = sj.load_arm("configs/paper.toml")
    study = dataclasses.replace(
        mc.load_study("configs/studies/slit_mc.toml", arm), quick=not args.full
    )
    setup = mc.prepare(study, arm)
    d = mc.draw(mc.distributions(study), arm, 0)

    def clearance(values):
        a = mc.perturbed_arm(arm, values, d)
        return mc.crossing_sample(a, setup.crossing, setup.settings).min_clearance

    out = {}
    for name, fn in (
        ("value", clearance),
        ("jacfwd", jax.jacfwd(clearance)),
        ("grad", jax.grad(clearance)),
    ):
        t0 = time.perf_counter()
        exe = jax.jit(fn).lower(d.values).compile()
        compile_s = time.perf_counter() - t0
        runs = []
        for _ in range(2):
            t0 = time.perf_counter()
            out[name] = np.asarray(jax.block_until_ready(exe(d.values)))
            runs.append(time.perf_counter() - t0)
        print(f"{name:7s} compile {compile_s:6.1f} s, run {min(runs):6.2f} s", flush=True)
    rel = np.abs(out["jacfwd"] - out["grad"]).max() / np.abs(out["grad"]).max()
    print(f"max |forward - reverse| / max |reverse| = {rel:.1e}")
    f = jax.jit(clearance)
    for i in (0, 5):
        h = 1e-4 * abs(float(d.values[i]))  # mu (0) and pretension (5) are nonzero
        e = jnp.zeros_like(d.values).at[i].set(h)
        fd = (float(f(d.values + e)) - float(f(d.values - e))) / (2 * h)
        name = mc.PARAMETERS[i]
        print(f"{name}: central difference {fd:.6e}, reverse {out['grad'][i]:.6e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
