import copy
import os
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest

import sccm_jax as sj

# No persistent compilation cache in the tests' `sccm` calls (in-process or child processes):
# they must not fill the user's cache folder (tests/test_compile_cache.py tests the cache).
os.environ.setdefault("SCCM_NO_CACHE", "1")
# the tests keep the user's cache folder (phase timings of app.progress) untouched
os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="sccm-tests-cache-")

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "sccm_jax" / "configs" / "paper.toml"


def paper_dict() -> dict:
    return tomllib.loads(PAPER.read_text())


def small_dict(segments: int = 2, joints: int = 2) -> dict:
    """A reduced arm: `segments` segments of `joints` joints, paper link data (for MJX tests)."""
    d = copy.deepcopy(paper_dict())
    d["name"] = f"small{segments}x{joints}"
    d["structure"] = {
        "segments": segments,
        "joints_per_segment": [joints] * segments,
        "cables_per_segment": [3] * segments,
    }
    for table in ("links", "discs", "linkage_cables"):
        for key, val in d[table].items():
            if isinstance(val, list) and len(val) == 5:
                d[table][key] = val[:segments]
    return d


@pytest.fixture(scope="session")
def paper_arm():
    return sj.load_arm(PAPER)


@pytest.fixture(scope="session")
def small_arm():
    return sj.arm_from_dict(small_dict(), source="small")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
