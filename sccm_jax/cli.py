"""``python -m sccm_jax.cli``: the command line lives in `sccm_jax.app.cli`."""

from sccm_jax.app.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
