"""Persistent JAX compilation cache for command-line runs.

On by default for `sccm`: compiled XLA programs are stored in the user cache folder,
``$XDG_CACHE_HOME/sccm_jax/jax`` (``~/.cache/sccm_jax/jax`` when XDG_CACHE_HOME is unset), so a
second run of the same command skips most compilation (docs/performance.md has the measured
first and second runs). Off with ``--no-cache`` or the environment variable ``SCCM_NO_CACHE=1``.
The library itself never turns it on: `import sccm_jax` leaves JAX's settings alone.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_OFF = "SCCM_NO_CACHE"
# programs that compile faster than this are not worth a disk entry [s] (JAX's default is 1 s;
# the CLI's many 0.2-1 s compiles add up, see docs/performance.md)
MIN_COMPILE_SECONDS = 0.2


def cache_dir() -> Path:
    """The cache folder: ``$XDG_CACHE_HOME/sccm_jax/jax`` or ``~/.cache/sccm_jax/jax``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "sccm_jax" / "jax"


def disabled_by_env() -> bool:
    return os.environ.get(ENV_OFF, "").strip().lower() not in ("", "0", "false", "no")


def enable_compilation_cache(
    enabled: bool = True, min_compile_seconds: float = MIN_COMPILE_SECONDS
) -> Path | None:
    """Point JAX's persistent compilation cache at `cache_dir` (created); returns the folder, or
    None when `enabled` is False, SCCM_NO_CACHE is set, or the folder cannot be created.
    Programs compiling in less than `min_compile_seconds` are not stored."""
    if not enabled or disabled_by_env():
        return None
    import jax

    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache rather than fail
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_compile_seconds)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
