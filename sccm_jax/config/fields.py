"""The one config reader: TOML files and typed reads of their tables.

Every loader (arm, scenario, slit scenario, sweep, identification problem, tuning and
Monte-Carlo studies) reads its file with `read_toml` and its values with `Fields` (or, for a bare
value inside a list, `number`), so every error is one `ConfigError` naming the file, the dotted
key and the reason.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from sccm_jax.errors import ConfigError

REPO_ROOT = Path(__file__).resolve().parents[2]


def resolve_path(path: str | Path) -> Path:
    """A path as given when it exists, else the packaged config of that name
    (`config.resources.packaged_path`: ``paper``, ``configs/paper.toml``, ...), else relative
    to the repository root."""
    from sccm_jax.config.resources import packaged_path

    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    packaged = packaged_path(p)
    if packaged is not None:
        return packaged
    alt = REPO_ROOT / p
    return alt if alt.exists() else p


def read_toml(path: str | Path) -> tuple[dict, str]:
    """Parsed TOML file and its name for messages; `ConfigError` when missing, not a readable
    file, not UTF-8 text, nested too deep or malformed."""
    p, src = resolve_path(path), str(path)
    if not p.exists():
        raise ConfigError(src, "<file>", "file not found")
    if not p.is_file():
        raise ConfigError(src, "<file>", "is not a file (a directory?)")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        reason = f"not UTF-8 text (byte {e.start}): a binary file?"
        raise ConfigError(src, "<file>", reason) from None
    except OSError as e:
        raise ConfigError(src, "<file>", f"cannot be read: {e.strerror or e}") from None
    try:
        return tomllib.loads(text), src
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(src, "<file>", f"not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError(src, "<file>", "arrays or tables nested too deep") from None


def is_int(x: Any) -> bool:
    """An integer that is not a bool (TOML ``true`` is not a count)."""
    return isinstance(x, int) and not isinstance(x, bool)


# Largest magnitude of any integer a config may hold: beyond it a count would exhaust memory and
# a float conversion would overflow; every real count is bounded far below (e.g. segments).
INT_LIMIT = 2**53
SEED_MAX = 2**32 - 1  # jax.random.PRNGKey takes an unsigned 32-bit seed
# Most Monte-Carlo samples a study may ask for: 1e7 (days of CPU at the measured 10-100 samples/s;
# the Wilson interval is then +-3e-4): a larger count is a typo, not a study.
SAMPLES_MAX = 10**7


def number(
    x: Any, source: str, key: str, lo=None, above=None, integer: bool = False, hi=None
) -> float | int:
    """A finite number (an integer when `integer`); `lo`: inclusive, `above`: exclusive lower
    bound, `hi`: inclusive upper bound."""
    ok = is_int(x) if integer else (isinstance(x, int | float) and not isinstance(x, bool))
    if ok and is_int(x) and abs(x) > INT_LIMIT:
        digits = len(str(abs(x)))
        raise ConfigError(source, key, f"is out of range (|value| > 2**53: {digits} digits)")
    if not ok or not math.isfinite(x):
        raise ConfigError(source, key, f"must be a finite {'integer' if integer else 'number'}")
    if lo is not None and x < lo:
        raise ConfigError(source, key, f"must be >= {lo}, got {x}")
    if above is not None and x <= above:
        raise ConfigError(source, key, f"must be > {above}, got {x}")
    if hi is not None and x > hi:
        raise ConfigError(source, key, f"must be <= {hi:g}, got {x:g}")
    return int(x) if integer else float(x)


def seed(x: Any, source: str, key: str = "seed") -> int:
    """A random seed: an integer in [0, 2**32 - 1] (checked before any computation)."""
    return int(number(x, source, key, lo=0, hi=SEED_MAX, integer=True))


class Fields:
    """Typed reads of one TOML table; every error is a ConfigError naming file and key.

    data: the table; source: the file (for messages); prefix: the table's dotted key;
    known: the keys it may hold (None: any).
    """

    def __init__(self, data: dict, source: str, prefix: str = "", known: set[str] | None = None):
        if not isinstance(data, dict):
            raise ConfigError(source, prefix or "<file>", "must be a table")
        self.data, self.source, self.prefix = data, source, prefix
        for key in data:
            if known is not None and key not in known:
                raise ConfigError(source, self.key(key), f"unknown key (known: {sorted(known)})")

    def key(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, reason: str) -> ConfigError:
        return ConfigError(self.source, self.key(key), reason)

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default=None):
        """The raw value; `default` None makes the key required."""
        if key not in self.data:
            if default is None:
                raise self.error(key, "missing required key")
            return default
        return self.data[key]

    def number(self, key, default=None, lo=None, above=None, integer=False, hi=None) -> float:
        """A finite number; `lo`: inclusive lower bound, `above`: exclusive lower bound, `hi`:
        inclusive upper bound."""
        return number(self.get(key, default), self.source, self.key(key), lo, above, integer, hi)

    def array(self, key, shape: tuple, default=None) -> np.ndarray:
        x = self.get(key, default)
        try:
            arr = np.asarray(x, dtype=float)
        except (TypeError, ValueError, OverflowError, RecursionError):
            raise self.error(key, f"must be numbers of shape {shape}") from None
        if arr.shape != tuple(shape) or not np.all(np.isfinite(arr)):
            raise self.error(key, f"must be finite numbers of shape {shape}, got {arr.shape}")
        return arr

    def string(self, key, default=None, choices=None) -> str:
        x = self.get(key, default)
        if not isinstance(x, str) or (choices is not None and x not in choices):
            raise self.error(key, f"must be one of {list(choices)}" if choices else "a string")
        return x

    def boolean(self, key, default=None) -> bool:
        x = self.get(key, default)
        if not isinstance(x, bool):
            raise self.error(key, "must be true or false")
        return x

    def table(self, key, known: set[str] | None = None, required: bool = False) -> Fields:
        if required and key not in self.data:
            raise self.error(key, "missing required table")
        return Fields(self.data.get(key, {}), self.source, self.key(key), known)
