"""The command-line entry of the experiments/ scripts (experiments/fig*.py): one study, its
paper-vs-model table printed."""

from __future__ import annotations

from pathlib import Path


def run_experiment(study, name: str, argv=None) -> dict:
    """Parse --config/--out/--quick, run one study, print its paper-vs-model table."""
    import argparse

    from sccm_jax.config.arm import DEFAULT_CONFIG, load_arm

    ap = argparse.ArgumentParser(description=(study.__doc__ or name).splitlines()[0])
    ap.add_argument("--config", default=DEFAULT_CONFIG, help="arm config TOML")
    ap.add_argument("--out", default=f"out/{name}", help=f"output folder (default out/{name})")
    ap.add_argument("--quick", action="store_true", help="coarser sweep")
    args = ap.parse_args(argv)
    res = study(load_arm(args.config), Path(args.out), args.quick)
    for row in res["rows"]:
        extra = [row[k] for k in ("difference", "cause") if row[k]]
        print(f"- {row['quantity']}: paper {row['paper']} | model {row['model']}", end="")
        print("".join(f" | {e}" for e in extra))
    for note in res["notes"]:
        print(note)
    print("figures: " + ", ".join(str(f) for f in res["figures"]))
    return res
