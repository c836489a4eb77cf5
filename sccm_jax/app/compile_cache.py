"""Persistent JAX compilation cache of the `sccm` commands (jax's own cache on disk).

Every command compiles the same XLA programs run after run (the K_e kernel, the equilibrium
solve, the rollout scan, ...). jax can store the compiled executables on disk
(``jax_compilation_cache_dir``) and load them instead of compiling again; the key covers the
program, the jax / jaxlib version, the backend, the devices and the XLA flags, so a change of any
of them compiles afresh. `sccm` turns the cache on for every command, in the user cache folder

    ``$XDG_CACHE_HOME/sccm_jax/jax`` (``~/.cache/sccm_jax/jax`` when XDG_CACHE_HOME is unset),

and leaves it off with ``--no-cache`` or the environment variable ``SCCM_NO_CACHE=1``. Every
program that takes at least `MIN_COMPILE_SECONDS` to compile is stored (jax's default threshold
is 1 s; most of a command's start-up is many programs of 0.1-1 s each). Nothing evicts entries
(jax's size limit needs the `filelock` package): delete the folder to empty it. Numbers of first
and second runs: docs/performance.md.

With the cache, the traced programs of the batched studies are kept too, next to it in
``.../sccm_jax/programs`` (`app.program_store`: a second run skips their tracing as well).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from pathlib import Path

import jax

ENV_DISABLE = "SCCM_NO_CACHE"
MIN_COMPILE_SECONDS = 0.0  # store every compiled program (docs/performance.md: measured)


def cache_dir(env: Mapping[str, str] | None = None) -> Path:
    """The cache folder: ``$XDG_CACHE_HOME/sccm_jax/jax``, else ``~/.cache/sccm_jax/jax``."""
    env = os.environ if env is None else env
    base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sccm_jax" / "jax"


def programs_dir(env: Mapping[str, str] | None = None) -> Path:
    """The folder of the stored programs (`app.program_store`), beside `cache_dir`."""
    return cache_dir(env).parent / "programs"


def disabled_by_env(env: Mapping[str, str] | None = None) -> bool:
    """True when ``SCCM_NO_CACHE`` is set to anything but '', '0', 'false' or 'no'."""
    env = os.environ if env is None else env
    return env.get(ENV_DISABLE, "").strip().lower() not in ("", "0", "false", "no")


def enable(path: Path | str | None = None) -> Path:
    """Point jax's persistent compilation cache at `path` (default `cache_dir()`), creating it.

    Call before the first compilation; programs compiled earlier in the process are not stored.
    """
    path = Path(cache_dir() if path is None else path).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path


def setup(no_cache: bool = False) -> Path | None:
    """The `sccm` commands' policy: `enable` the cache (and the program store) unless
    `no_cache` or ``SCCM_NO_CACHE``; returns the cache folder in use (None: off). A folder
    that cannot be created leaves the cache off with a warning (the command still runs)."""
    from sccm_jax import batch
    from sccm_jax.app.program_store import ProgramStore

    batch.set_program_store(None)
    if no_cache or disabled_by_env():
        return None
    try:
        path = enable()
    except OSError as e:
        warnings.warn(f"compilation cache off: {e}", stacklevel=2)
        return None
    batch.set_program_store(ProgramStore(programs_dir()))
    return path
