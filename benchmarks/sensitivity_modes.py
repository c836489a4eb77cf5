"""Monte-Carlo sensitivities: which derivative mode, at which cost (compile and run apart).

    python benchmarks/sensitivity_modes.py [--full] [--samples 8] [--modes value,grad]

The sensitivity of `sccm montecarlo` is d(min clearance)/d(8 scalar parameters) of one slit
crossing (studies.montecarlo_run._sensitivity), vmap-ed over the first `--samples` samples of
configs/studies/slit_mc.toml (quick crossing unless --full), as `sccm montecarlo` runs them.
Modes (each compiled with `jit(...).lower(...).compile()`, then run `--repeats` times):

* ``value``: the smallest clearance only (what the sample phase computes per sample);
* ``grad`` / ``jacfwd``: reverse / forward mode, exact derivative of the computed rollout
  (through the force Jacobians K, D of the implicit step: second derivatives of the forces).

Commit 3cede33 also had ``grad_frozen`` / ``jacfwd_frozen`` (K and D held constant): cheaper,
but up to 100 % off under stiff friction (docs/performance.md), so withdrawn.

Prints wall and CPU seconds (CPU: this process, every thread; the machine is shared, so the CPU
time is the steadier figure) of each compile and run, the agreement of every mode with the
first derivative mode and, with --fd, central differences of the value for two parameters.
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

MODES = ("value", "grad", "jacfwd")


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the full crossing (default: quick)")
    ap.add_argument("--samples", type=int, default=1, help="samples vmap-ed together")
    ap.add_argument("--modes", default="value,jacfwd,grad", help=f"comma list of {MODES}")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--fd", action="store_true", help="central differences of sample 0")
    args = ap.parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    if bad := set(modes) - set(MODES):
        ap.error(f"unknown modes {sorted(bad)}")
    arm = sj.load_arm("configs/paper.toml")
    study = dataclasses.replace(
        mc.load_study("configs/studies/slit_mc.toml", arm), quick=not args.full
    )
    setup = mc.prepare(study, arm)
    dist = mc.distributions(study)
    index = jnp.arange(args.samples)
    draws = jax.vmap(lambda i: mc.draw(dist, arm, i))(index)

    def clearance_fn(settings):
        def clearance(values, d):
            a = mc.perturbed_arm(arm, values, d)
            return mc.crossing_sample(a, setup.crossing, settings).min_clearance

        return clearance

    exact = clearance_fn(setup.settings)
    fns = {"value": exact, "grad": jax.grad(exact), "jacfwd": jax.jacfwd(exact)}
    print(
        f"{'full' if args.full else 'quick'} crossing, {args.samples} samples vmap-ed, "
        f"{setup.crossing.time.shape[0] - 1} output samples x {setup.settings.output_every} steps",
        flush=True,
    )
    out = {}
    for name in modes:
        batched = jax.jit(jax.vmap(fns[name]))
        exe, cw, cc = _timed(lambda: batched.lower(draws.values, draws).compile())  # noqa: B023
        runs = []
        for _ in range(args.repeats):
            res, rw, rc = _timed(
                lambda: np.asarray(jax.block_until_ready(exe(draws.values, draws)))  # noqa: B023
            )
            runs.append((rw, rc))
        out[name] = res
        rw, rc = min(runs)
        print(
            f"{name:14s} compile {cw:7.1f} s wall {cc:7.1f} s CPU | run {rw:7.2f} s wall "
            f"{rc:7.2f} s CPU ({rw / args.samples:.2f} s wall per sample)",
            flush=True,
        )
    derivs = [m for m in modes if m != "value"]
    if derivs:
        ref = out[derivs[0]]
        for m in derivs[1:]:
            rel = np.abs(out[m] - ref).max(axis=1) / np.abs(ref).max(axis=1)
            per_param = np.abs(out[m] - ref) / np.maximum(np.abs(ref), 1e-300)
            print(
                f"max over samples of max |{m} - {derivs[0]}| / max |{derivs[0]}| = "
                f"{rel.max():.1e}; largest relative change of one entry {per_param.max():.1e}"
            )
        for m in derivs:
            print(f"{m} sample 0: {np.array2string(out[m][0], precision=6)}")
    if args.fd:
        d0 = jax.tree.map(lambda x: x[0], draws)
        f = jax.jit(exact)
        for i in (0, 5):
            h = 1e-4 * abs(float(d0.values[i]))  # mu (0) and pretension (5) are nonzero
            e = jnp.zeros_like(d0.values).at[i].set(h)
            fd = (float(f(d0.values + e, d0)) - float(f(d0.values - e, d0))) / (2 * h)
            row = ", ".join(f"{m} {out[m][0][i]:.6e}" for m in derivs)
            print(f"{mc.PARAMETERS[i]}: central difference {fd:.6e}; {row}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
