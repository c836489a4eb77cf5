"""Arm TOML loader (configs/paper.toml): `load_arm`, `arm_from_dict` -> `model.arm.Arm`.

Values are read with the one config reader (`config.fields`); every error is a `ConfigError`
naming the file, the dotted key and the reason.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from sccm_jax.config.fields import is_int as _is_int
from sccm_jax.config.fields import number, read_toml
from sccm_jax.errors import ConfigError
from sccm_jax.model.arm import Arm

DEFAULT_CONFIG = "configs/paper.toml"


# section -> key -> required; values are checked where they are read below.
_SCHEMA: dict[str, dict[str, bool]] = {
    "structure": {
        "segments": True,
        "joints_per_segment": True,
        "cables_per_segment": True,
        "cable_end_segment": False,
    },
    "links": {
        "length_m": True,
        "mass_kg": True,
        "com_m": True,
        "inertia_kg_m2": True,
        "outer_diameter_m": True,
    },
    "discs": {
        "hole_radius_m": True,
        "disc_offset_m": True,
        "hole_angle_step_deg": False,
        "hole_angles_deg": False,
    },
    "driving_cables": {
        "youngs_modulus_pa": True,
        "area_m2": True,
        "free_length_m": True,
        "pretension_n": True,
        "slack_sharpness_n": True,
    },
    "linkage_cables": {
        "youngs_modulus_pa": True,
        "area_m2": True,
        "short_radius_m": True,
        "short_length_m": True,
        "long_radius_m": True,
        "long_length_m": True,
        "pretension_n": True,
        "damping_n_m_s_per_rad": True,
    },
    "friction": {
        "hole_mu": True,
        "sliding_velocity_scale_m_s": True,
    },
    "tool": {
        "mass_kg": True,
        "com_m": True,
        "inertia_kg_m2": True,
        "height_m": True,
    },
    "environment": {
        "gravity_m_s2": False,
    },
}
_TOP_LEVEL = {"name"}

# Upper bounds of magnitudes (inclusive), by the last part of the key. Far beyond any cable-driven
# continuum arm (the paper's: 0.1 m links, 0.7 kg tool, 30 N pretension, mu 0.31), they reject
# typos and unit slips (mm for m, 1e30) before they become overflowing or meaningless physics.
_BOUNDS = {
    "_m": (10.0, "10 m: a link, disc, hole or cable dimension of an arm"),
    "_kg": (1e3, "1000 kg per link or tool"),
    "_kg_m2": (1e3, "1000 kg m^2"),
    "_pa": (1e13, "1e13 Pa, ten times diamond's Young's modulus"),
    "_m2": (1e-2, "1e-2 m^2 of cable cross-section"),
    "_n": (1e5, "1e5 N of cable tension"),
    "_n_m_s_per_rad": (1e6, "1e6 N m s/rad of damping"),
    "hole_mu": (5.0, "5: a friction coefficient"),
    "_m_s": (10.0, "10 m/s of sliding-velocity scale"),
    "_m_s2": (100.0, "100 m/s^2 of gravity"),
}
# Counts: beyond these the (cables x joints) arrays and the compiled chain are not a real arm.
_COUNT_LIMITS = {
    "structure.segments": 64,
    "structure.joints_per_segment": 256,
    "structure.cables_per_segment": 32,
}


def _bound(key: str) -> tuple[float, str] | None:
    last = key.rsplit(".", 1)[-1]
    for suffix in ("hole_mu", "_n_m_s_per_rad", "_kg_m2", "_m_s2", "_m_s", "_m2", "_pa", "_kg"):
        if last.endswith(suffix):
            return _BOUNDS[suffix]
    for suffix in ("_n", "_m"):
        if last.endswith(suffix):
            return _BOUNDS[suffix]
    return None


def load_arm(path: str | Path = DEFAULT_CONFIG) -> Arm:
    """Read, validate and build an `Arm` from a TOML file. Raises `ConfigError` on bad input."""
    data, src = read_toml(path)
    return arm_from_dict(data, source=src)


def arm_from_dict(data: dict[str, Any], source: str = "<dict>") -> Arm:
    """Validate a parsed config mapping and build the `Arm` (see `configs/paper.toml`)."""
    _check_keys(data, source)
    st = data["structure"]
    n_seg = number(
        st["segments"],
        source,
        "structure.segments",
        above=0,
        integer=True,
        hi=_COUNT_LIMITS["structure.segments"],
    )
    v = _Validator(source, n_seg)
    jps = v.seg_counts(st["joints_per_segment"], "structure.joints_per_segment")
    cps = v.seg_counts(st["cables_per_segment"], "structure.cables_per_segment", allow_zero=True)
    default_end = [s for s in range(n_seg) for _ in range(cps[s])]
    end = st.get("cable_end_segment", default_end)
    key = "structure.cable_end_segment"
    if not isinstance(end, list) or not all(_is_int(e) for e in end):
        raise ConfigError(source, key, "must be a list of integers")
    if len(end) != sum(cps):
        raise ConfigError(source, key, f"has {len(end)} entries, expected {sum(cps)} cables")
    for e in end:
        if not 0 <= e < n_seg:
            raise ConfigError(
                source, key, f"cable routed to segment {e}, past the last ({n_seg - 1})"
            )
    if sum(cps) == 0:
        raise ConfigError(source, "structure.cables_per_segment", "the arm has no driving cable")

    lk, dc, dr, lc = data["links"], data["discs"], data["driving_cables"], data["linkage_cables"]
    seg_of_joint = np.repeat(np.arange(n_seg), jps)

    def per_joint(values: list) -> np.ndarray:
        return np.asarray(values, dtype=float)[seg_of_joint]

    length = per_joint(v.seg(lk["length_m"], "links.length_m", positive=True))
    mass = per_joint(v.seg(lk["mass_kg"], "links.mass_kg", positive=True))
    com = per_joint(v.seg(lk["com_m"], "links.com_m", positive=False))
    inertia = per_joint(v.seg_vec3(lk["inertia_kg_m2"], "links.inertia_kg_m2"))
    diameter = per_joint(v.seg(lk["outer_diameter_m"], "links.outer_diameter_m", positive=True))
    offset = per_joint(v.seg(dc["disc_offset_m"], "discs.disc_offset_m", positive=True))
    radius_seg = v.seg(dc["hole_radius_m"], "discs.hole_radius_m", positive=True)

    _check_geometry(source, v, lk, dc, lc, length, com, diameter, offset)

    # Hole angle of each cable: explicit per segment, or 2 pi k / w_s + s * step (assumed pattern).
    if "hole_angles_deg" in dc and "hole_angle_step_deg" in dc:
        raise ConfigError(
            source, "discs.hole_angle_step_deg", "conflicts with discs.hole_angles_deg: give one"
        )
    if "hole_angles_deg" in dc:
        key = "discs.hole_angles_deg"
        lists = dc["hole_angles_deg"]
        if not isinstance(lists, list) or len(lists) != n_seg:
            raise ConfigError(source, key, f"must be a list of {n_seg} per-segment lists")
        cable_angle = []
        for s, row in enumerate(lists):
            if not isinstance(row, list) or len(row) != cps[s]:
                raise ConfigError(source, key, f"segment {s} needs {cps[s]} angles")
            cable_angle += [math.radians(number(a, source, key)) for a in row]
        cable_angle = np.asarray(cable_angle)
        # explicit angles are listed per owning segment; reorder to the cable order of `end`
        if list(end) != default_end:
            raise ConfigError(source, key, "cannot be combined with a custom cable_end_segment")
    else:
        step = math.radians(
            number(dc.get("hole_angle_step_deg", 0.0), source, "discs.hole_angle_step_deg")
        )
        cable_angle = np.asarray(
            [2 * math.pi * k / cps[s] + s * step for s in range(n_seg) for k in range(cps[s])]
        )
    n_j, n_w = sum(jps), len(end)
    hole_angle = np.broadcast_to(cable_angle[:, None], (n_w, n_j))
    hole_radius = np.broadcast_to(per_joint(radius_seg)[None, :], (n_w, n_j))

    def cable_scalar(key: str, table: dict, name: str, positive: bool) -> np.ndarray:
        return np.full(n_w, v.scalar(table[key], name, positive=positive))

    lin_r = np.stack(
        [
            per_joint(v.seg(lc["short_radius_m"], "linkage_cables.short_radius_m", positive=True)),
            per_joint(v.seg(lc["long_radius_m"], "linkage_cables.long_radius_m", positive=True)),
        ],
        axis=1,
    )
    lin_l = np.stack(
        [
            per_joint(v.seg(lc["short_length_m"], "linkage_cables.short_length_m", positive=True)),
            per_joint(v.seg(lc["long_length_m"], "linkage_cables.long_length_m", positive=True)),
        ],
        axis=1,
    )
    fr, tl = data["friction"], data["tool"]
    gravity = data.get("environment", {}).get("gravity_m_s2", [0.0, 0.0, 0.0])
    gravity = v.vec3(gravity, "environment.gravity_m_s2", positive=False)

    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise ConfigError(source, "name", "must be a string")
    return Arm(
        name=name,
        joints_per_segment=tuple(jps),
        cable_segment=tuple(int(e) for e in end),
        link_length=f(length),
        link_mass=f(mass),
        link_com=f(com),
        link_inertia=f(inertia),
        link_diameter=f(diameter),
        disc_offset=f(offset),
        hole_radius=f(hole_radius),
        hole_angle=f(hole_angle),
        cable_modulus=f(
            cable_scalar("youngs_modulus_pa", dr, "driving_cables.youngs_modulus_pa", True)
        ),
        cable_area=f(cable_scalar("area_m2", dr, "driving_cables.area_m2", True)),
        cable_free_length=f(
            cable_scalar("free_length_m", dr, "driving_cables.free_length_m", False)
        ),
        cable_pretension=f(cable_scalar("pretension_n", dr, "driving_cables.pretension_n", False)),
        slack_sharpness=f(
            v.scalar(dr["slack_sharpness_n"], "driving_cables.slack_sharpness_n", True)
        ),
        linkage_modulus=f(
            v.scalar(lc["youngs_modulus_pa"], "linkage_cables.youngs_modulus_pa", True)
        ),
        linkage_area=f(v.scalar(lc["area_m2"], "linkage_cables.area_m2", True)),
        linkage_radius=f(lin_r),
        linkage_length=f(lin_l),
        linkage_pretension=f(v.scalar(lc["pretension_n"], "linkage_cables.pretension_n", False)),
        linkage_damping=f(
            v.scalar(lc["damping_n_m_s_per_rad"], "linkage_cables.damping_n_m_s_per_rad", False)
        ),
        hole_mu=f(v.scalar(fr["hole_mu"], "friction.hole_mu", False)),
        sliding_velocity_scale=f(
            v.scalar(fr["sliding_velocity_scale_m_s"], "friction.sliding_velocity_scale_m_s", True)
        ),
        tool_mass=f(v.scalar(tl["mass_kg"], "tool.mass_kg", True)),
        tool_com=f(v.scalar(tl["com_m"], "tool.com_m", False)),
        tool_inertia=f(v.vec3(tl["inertia_kg_m2"], "tool.inertia_kg_m2", positive=True)),
        tool_height=f(v.scalar(tl["height_m"], "tool.height_m", True)),
        gravity=f(gravity),
    )


def _check_geometry(source, v, lk, dc, lc, length, com, diameter, offset) -> None:
    """Physically impossible links: the centre of mass beyond the link (0 <= com <= length), a
    disc offset past the link's middle (two discs, one from each joint, share a link: 2 d <
    length), linkage cables outside the link (radius <= outer radius). Not checked: holes outside
    the link tube -- the paper's own arm has its 42 mm hole circle on discs wider than the
    40 mm tube (Table 2), and the config has no disc diameter to check against."""
    if np.any(com > length):
        j = int(np.argmax(com > length))
        raise ConfigError(
            source, "links.com_m", f"centre of mass {com[j]} m beyond the link ({length[j]} m)"
        )
    if np.any(2 * offset >= length):
        j = int(np.argmax(2 * offset >= length))
        raise ConfigError(
            source,
            "discs.disc_offset_m",
            f"{offset[j]} m: two discs must fit on a {length[j]} m link (2 d < length)",
        )
    for key in ("short_radius_m", "long_radius_m"):
        r = np.asarray(v.seg(lc[key], f"linkage_cables.{key}", positive=True))
        outer = np.asarray(v.seg(lk["outer_diameter_m"], "links.outer_diameter_m", True)) / 2
        if np.any(r > outer):
            raise ConfigError(
                source, f"linkage_cables.{key}", f"{r.max()} m is outside the link (radius {outer})"
            )


def _check_keys(data: dict[str, Any], source: str) -> None:
    for top, value in data.items():
        if top in _TOP_LEVEL:
            continue
        if top not in _SCHEMA:
            raise ConfigError(source, top, f"unknown section (known: {', '.join(_SCHEMA)})")
        if not isinstance(value, dict):
            raise ConfigError(source, top, "must be a table")
        for key in value:
            if key not in _SCHEMA[top]:
                raise ConfigError(source, f"{top}.{key}", "unknown key")
    for top, keys in _SCHEMA.items():
        for key, required in keys.items():
            if required and key not in data.get(top, {}):
                raise ConfigError(source, f"{top}.{key}", "missing required key")


@dataclasses.dataclass
class _Validator:
    source: str
    n_seg: int

    def scalar(self, x: Any, key: str, positive: bool) -> float:
        """A number > 0 (positive) or >= 0, within the key's `_BOUNDS`."""
        bound = _bound(key)
        value = number(x, self.source, key, **({"above": 0.0} if positive else {"lo": 0.0}))
        if bound is not None and value > bound[0]:
            raise ConfigError(self.source, key, f"{value:g} exceeds {bound[1]}")
        return value

    def vec3(self, x: Any, key: str, positive: bool) -> list[float]:
        if not isinstance(x, list) or len(x) != 3:
            raise ConfigError(self.source, key, "must be a list of 3 numbers")
        vals = [number(e, self.source, key) for e in x]
        bound = _bound(key)
        if bound is not None and max(abs(e) for e in vals) > bound[0]:
            raise ConfigError(self.source, key, f"{vals} exceeds {bound[1]}")
        if positive and min(vals) <= 0:
            raise ConfigError(self.source, key, f"entries must be positive, got {vals}")
        return vals

    def _per_segment(self, x: Any, key: str) -> list:
        if not isinstance(x, list):
            return [x] * self.n_seg
        if len(x) != self.n_seg:
            raise ConfigError(
                self.source, key, f"has {len(x)} entries but the arm has {self.n_seg} segments"
            )
        return x

    def seg(self, x: Any, key: str, positive: bool) -> list[float]:
        return [self.scalar(e, key, positive) for e in self._per_segment(x, key)]

    def seg_counts(self, x: Any, key: str, allow_zero: bool = False) -> list[int]:
        vals = self._per_segment(x, key)
        for e in vals:
            if not _is_int(e):
                raise ConfigError(self.source, key, f"entries must be integers, got {e!r}")
            if e < 0 or (e == 0 and not allow_zero):
                raise ConfigError(self.source, key, f"entries must be positive, got {e}")
            if e > _COUNT_LIMITS[key]:
                raise ConfigError(
                    self.source, key, f"entries must be <= {_COUNT_LIMITS[key]}, got {e}"
                )
        return vals

    def seg_vec3(self, x: Any, key: str) -> list[list[float]]:
        if isinstance(x, list) and len(x) == 3 and not isinstance(x[0], list):
            x = [x] * self.n_seg
        return [self.vec3(e, key, positive=True) for e in self._per_segment(x, key)]
