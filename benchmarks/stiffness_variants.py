"""K_e variants interleaved over the same samples, best of 7, CPU and wall seconds (printed).

    python benchmarks/stiffness_variants.py [--batch 2048] [--chunks 128,512,2048]

Each repeat runs every (variant, chunk) once, so a load change on a shared machine hits all
variants alike; the process CPU time is printed next to the wall time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import sccm_jax as sj  # noqa: E402
from benchmarks import stiffness as sb  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=2048)
    ap.add_argument("--chunks", default="128,512,2048")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--variants", default="structured-lapack,structured-unrolled,dense")
    args = ap.parse_args(argv)
    arm = sj.load_arm("configs/paper.toml")
    th, te = sb.samples(arm, args.batch)
    fns = {}
    for name in args.variants.split(","):
        for chunk in (int(c) for c in args.chunks.split(",")):
            f = jax.jit(jax.vmap(sb.VARIANTS[name], in_axes=(None, 0, 0)))
            jax.block_until_ready(f(arm, th[:chunk], te[:chunk]))
            fns[name, chunk] = f
    best = dict.fromkeys(fns, (np.inf, np.inf))
    for _ in range(args.repeats):
        for (name, chunk), f in fns.items():
            c0, w0 = time.process_time(), time.perf_counter()
            out = [
                f(arm, th[i : i + chunk], te[i : i + chunk]) for i in range(0, args.batch, chunk)
            ]
            jax.block_until_ready(out)
            c, w = time.process_time() - c0, time.perf_counter() - w0
            best[name, chunk] = (min(best[name, chunk][0], c), min(best[name, chunk][1], w))
    for (name, chunk), (c, w) in best.items():
        print(
            f"{name:22s} chunk {chunk:5d}: CPU {1e6 * c / args.batch:7.1f} us/sample, "
            f"wall {1e6 * w / args.batch:7.1f} us/sample"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
