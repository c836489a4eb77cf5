"""Capstan hysteresis experiment (paper Eq. 30): a quasi-static bend-and-return cycle of the arm
driven by its motors, with mu = 0 and with the configured hole friction (paper: 0.309).

    python experiments/capstan_hysteresis.py [--config configs/paper.toml] [--out DIR] [--quick]

Writes DIR/hysteresis.png (bending angle and its lag against take-up, anchor-end against
motor-end tension), DIR/hysteresis.json (every step) and DIR/summary.json (key numbers). The
same study runs in ``sccm reproduce`` (entry "capstan_hysteresis").
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from sccm_jax.app.io import write_summary
from sccm_jax.config.arm import DEFAULT_CONFIG, load_arm
from sccm_jax.studies.hysteresis import reproduce


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=DEFAULT_CONFIG)
    parser.add_argument("--out", default="out/capstan_hysteresis")
    parser.add_argument("--quick", action="store_true", help="first segment only, 16 steps")
    args = parser.parse_args()
    t0 = time.perf_counter()
    result = reproduce(load_arm(args.config), Path(args.out), args.quick)
    seconds = time.perf_counter() - t0
    inputs = {"config": args.config, "quick": args.quick}
    write_summary(
        Path(args.out), "capstan_hysteresis", inputs, result["summary"] | {"seconds": seconds}
    )
    for key, value in result["summary"].items():
        print(key, value)
    print(f"{args.out}: {', '.join(str(f) for f in result['figures'])} ({seconds:.0f} s)")


if __name__ == "__main__":
    main()
