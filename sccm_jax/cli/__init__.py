"""``python -m sccm_jax.cli`` (see `__main__`): the command line lives in `sccm_jax.app.cli`.

A package rather than a ``cli.py`` module so that git's rename detection maps the old
``sccm_jax/cli.py`` onto ``sccm_jax/app/cli.py`` when other branches merge this layout.
"""

from sccm_jax.app.cli import main

__all__ = ["main"]
