"""Shared by the examples: a reduced copy of the packaged paper arm (fast on a laptop CPU)."""

import copy
import tomllib

import sccm_jax as sj
from sccm_jax.config.fields import resolve_path


def reduced_arm(segments: int = 2, joints: int = 3) -> sj.Arm:
    """The paper arm's first `segments` segments with `joints` joints each (paper link data)."""
    data = tomllib.loads(resolve_path("paper").read_text())
    data = copy.deepcopy(data)
    data["name"] = f"paper_{segments}x{joints}"
    data["structure"] = {
        "segments": segments,
        "joints_per_segment": [joints] * segments,
        "cables_per_segment": [3] * segments,
    }
    for table in data.values():
        if isinstance(table, dict):
            for key, val in table.items():
                if isinstance(val, list) and len(val) == 5:  # per-segment lists
                    table[key] = val[:segments]
    return sj.arm_from_dict(data, source=f"reduced paper arm ({segments} x {joints})")
