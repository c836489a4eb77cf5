"""``python -m sccm_jax.cli``: run `sccm_jax.app.cli.main`."""

import sys

from sccm_jax.app.cli import main

if __name__ == "__main__":
    sys.exit(main())
