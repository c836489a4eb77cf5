"""Packaged configuration files (``sccm_jax/configs``): find, list and copy them.

The arm, scenario and study TOML files ship inside the package and are read through
`importlib.resources`, so a wheel installed anywhere finds them. A config argument is a path
(used when it exists) or a packaged name: ``paper``, ``paper.toml``, ``scenarios/slit_crossing``,
``slit_crossing``, or the repository-style ``configs/studies/slit_mc.toml``.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

PACKAGE_DIR = "configs"


def packaged_root() -> Path:
    """The folder of the packaged configs (a real folder: the package is installed unzipped)."""
    return Path(str(importlib.resources.files("sccm_jax") / PACKAGE_DIR))


def packaged_configs() -> list[str]:
    """Names of every packaged TOML file, relative to the configs folder, sorted."""
    root = packaged_root()
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*.toml"))


def packaged_path(name: str | Path) -> Path | None:
    """The packaged file a name refers to (module docstring), or None."""
    text = Path(name).as_posix()
    if text.startswith(f"{PACKAGE_DIR}/"):
        text = text[len(PACKAGE_DIR) + 1 :]
    if not text or text.startswith("/") or ".." in Path(text).parts:
        return None
    root = packaged_root()
    for candidate in (text, f"{text}.toml"):
        if (root / candidate).is_file():
            return root / candidate
    stem = Path(text).name if Path(text).suffix == ".toml" else f"{Path(text).name}.toml"
    if "/" not in text:
        matches = sorted(root.rglob(stem))
        if len(matches) == 1:
            return matches[0]
    return None


def description(name: str) -> str:
    """One line about a packaged file: its ``description`` key, else its first comment line."""
    import tomllib

    path = packaged_path(name)
    if path is None:
        return ""
    text = path.read_text()
    try:
        desc = tomllib.loads(text).get("description")
    except tomllib.TOMLDecodeError:
        desc = None
    if isinstance(desc, str) and desc:
        return desc
    lead = []  # else the opening comment block, joined, to its first sentence
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        lead.append(line.lstrip("# ").strip())
    first = " ".join(lead).split(". ")[0].strip()
    return first if len(first) <= 110 else first[:107] + "..."
