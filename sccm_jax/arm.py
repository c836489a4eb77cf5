"""The arm description: an immutable pytree `Arm` and its TOML loader.

Numeric values are pytree leaves (float64 arrays), so `jax.grad` and `jax.vmap` act on cable
moduli, areas, radii, masses, ...; counts and the cable routing are static metadata, so they
fix array shapes at trace time. Conventions follow `shared/spec/reference-model.md`:

* joint ``j`` (0 at the base) belongs to segment ``s(j)``; theta is ``[t1_0, t2_0, t1_1, ...]``;
* driving cable ``y`` belongs to segment ``cable_segment[y]``, crosses every joint of segments
  ``0 .. cable_segment[y]`` and is anchored at the distal end of that segment.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import ConfigError

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = "configs/paper.toml"


@dataclasses.dataclass(frozen=True)
class Arm:
    """A cable-driven continuous manipulator: S segments of rigid links, 2-DOF cross-axis joints.

    Shapes: N joints, W driving cables. Per-joint arrays are indexed by joint, per-crossing arrays
    by (cable, joint); entries for joints a cable does not cross are present but unused.
    """

    # --- static metadata (hashable; fixes shapes and routing) ---
    name: str
    joints_per_segment: tuple[int, ...]
    cable_segment: tuple[int, ...]  # (W,) segment whose distal end anchors cable y

    # --- links, per joint (N,): link j spans P_j -> P_(j+1) ---
    link_length: jax.Array  # a [m]
    link_mass: jax.Array  # [kg]
    link_com: jax.Array  # centre of mass along local +z from P_j [m]
    link_inertia: jax.Array  # (N, 3) principal inertia about the COM, link axes [kg m^2]
    link_diameter: jax.Array  # outer diameter [m]

    # --- discs and holes, per crossing (W, N) ---
    disc_offset: jax.Array  # (N,) d: disc distance before/after the joint centre [m]
    hole_radius: jax.Array  # (W, N) r [m]
    hole_angle: jax.Array  # (W, N) b, about local z from local x [rad]

    # --- driving cables ---
    cable_modulus: jax.Array  # (W,) E [Pa]
    cable_area: jax.Array  # (W,) A [m^2]
    cable_free_length: jax.Array  # (W,) L_drive, motor to base [m]
    cable_pretension: jax.Array  # (W,) tension at theta = 0 with zero motor take-up [N]
    slack_sharpness: jax.Array  # () width of the smooth zero clamp [N]

    # --- linkage cables (Eq. 11-16, 29), per joint (N, 2): [t1 pair, t2 pair] ---
    linkage_modulus: jax.Array  # () E [Pa]
    linkage_area: jax.Array  # () A [m^2]
    linkage_radius: jax.Array  # (N, 2) r_theta, r_phi [m]
    linkage_length: jax.Array  # (N, 2) l_c1, l_c2 [m]
    linkage_pretension: jax.Array  # () [N]
    linkage_damping: jax.Array  # () C_c per coupled pair [N m s/rad]

    # --- friction (Eq. 30) ---
    hole_mu: jax.Array  # ()
    sliding_velocity_scale: jax.Array  # () v_s of kappa = tanh(v / v_s) [m/s]

    # --- tool at the end (optional in the mass model) ---
    tool_mass: jax.Array  # () [kg]
    tool_com: jax.Array  # () beyond P_N along the last link axis [m]
    tool_inertia: jax.Array  # (3,) [kg m^2]
    tool_height: jax.Array  # () [m]

    gravity: jax.Array  # (3,) world gravity [m/s^2]

    # ---- derived static quantities ----
    @property
    def n_segments(self) -> int:
        return len(self.joints_per_segment)

    @property
    def n_joints(self) -> int:
        return sum(self.joints_per_segment)

    @property
    def n_cables(self) -> int:
        return len(self.cable_segment)

    @property
    def joint_segment(self) -> np.ndarray:
        """(N,) segment index of every joint."""
        return np.repeat(np.arange(self.n_segments), self.joints_per_segment)

    @property
    def segment_start(self) -> np.ndarray:
        """(S + 1,) index of the first joint of each segment, and N."""
        return np.concatenate([[0], np.cumsum(self.joints_per_segment)])

    @property
    def cable_last_joint(self) -> np.ndarray:
        """(W,) index of the last joint crossed by each cable."""
        return self.segment_start[np.asarray(self.cable_segment) + 1] - 1

    @property
    def crossing_mask(self) -> np.ndarray:
        """(W, N) bool: cable y crosses joint j."""
        return np.arange(self.n_joints)[None, :] <= self.cable_last_joint[:, None]

    @property
    def linkage_pairs(self) -> np.ndarray:
        """(P, 2) joint pairs (j, j + 1) of the same segment coupled by linkage cables."""
        j = np.arange(self.n_joints - 1)
        same = self.joint_segment[:-1] == self.joint_segment[1:]
        return np.stack([j[same], j[same] + 1], axis=1)

    def replace(self, **changes: Any) -> Arm:
        return dataclasses.replace(self, **changes)


_META = ("name", "joints_per_segment", "cable_segment")
jax.tree_util.register_dataclass(
    Arm,
    data_fields=[f.name for f in dataclasses.fields(Arm) if f.name not in _META],
    meta_fields=list(_META),
)


def driving_cable_stiffness(arm: Arm) -> jax.Array:
    """(W,) axial stiffness ``k_y = E A / (L_drive + sum of crossed link lengths)`` [N/m] (Eq. 20).

    The elastic length of cable y is its free run from the motor plus the links of segments
    0..s(y) it runs along (spec).
    """
    crossed = jnp.sum(jnp.where(arm.crossing_mask, arm.link_length[None, :], 0.0), axis=1)
    return arm.cable_modulus * arm.cable_area / (arm.cable_free_length + crossed)


def linkage_stiffness(arm: Arm) -> jax.Array:
    """(N, 2) joint-level linkage stiffness ``k_c = 2 E A r^2 / l`` (Eq. 13-14) [N m/rad].

    Column 0 couples t1 (short cables, r_theta, l_c1), column 1 couples t2 (long, r_phi, l_c2).
    """
    return 2 * arm.linkage_modulus * arm.linkage_area * arm.linkage_radius**2 / arm.linkage_length


# ------------------------------------------------------------------------------------------
# Loader
# ------------------------------------------------------------------------------------------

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


def resolve_path(path: str | Path) -> Path:
    """A path as given when it exists, else the packaged config of that name
    (`sccm_jax.resources.packaged_path`: ``paper``, ``configs/paper.toml``, ...), else relative
    to the repository root."""
    from sccm_jax.resources import packaged_path

    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    packaged = packaged_path(p)
    if packaged is not None:
        return packaged
    alt = REPO_ROOT / p
    return alt if alt.exists() else p


def read_toml(path: str | Path) -> tuple[dict, str]:
    """Parsed TOML file and its name for messages; `ConfigError` when missing or malformed."""
    p, src = resolve_path(path), str(path)
    if not p.exists():
        from sccm_jax.resources import packaged_configs

        names = ", ".join(n.removesuffix(".toml") for n in packaged_configs())
        raise ConfigError(src, "<file>", f"file not found (nor a packaged config: {names})")
    try:
        return tomllib.loads(p.read_text()), src
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(src, "<file>", f"not valid TOML: {e}") from None


def load_arm(path: str | Path = DEFAULT_CONFIG) -> Arm:
    """Read, validate and build an `Arm` from a TOML file. Raises `ConfigError` on bad input."""
    data, src = read_toml(path)
    return arm_from_dict(data, source=src)


def arm_from_dict(data: dict[str, Any], source: str = "<dict>") -> Arm:
    """Validate a parsed config mapping and build the `Arm` (see `configs/paper.toml`)."""
    _check_keys(data, source)
    st = data["structure"]
    n_seg = _count(st["segments"], source, "structure.segments")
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

    # Hole angle of each cable: explicit per segment, or 2 pi k / w_s + s * step (assumed pattern).
    if "hole_angles_deg" in dc:
        key = "discs.hole_angles_deg"
        lists = dc["hole_angles_deg"]
        if not isinstance(lists, list) or len(lists) != n_seg:
            raise ConfigError(source, key, f"must be a list of {n_seg} per-segment lists")
        cable_angle = []
        for s, row in enumerate(lists):
            if not isinstance(row, list) or len(row) != cps[s]:
                raise ConfigError(source, key, f"segment {s} needs {cps[s]} angles")
            cable_angle += [math.radians(_num(a, source, key)) for a in row]
        cable_angle = np.asarray(cable_angle)
        # explicit angles are listed per owning segment; reorder to the cable order of `end`
        if list(end) != default_end:
            raise ConfigError(source, key, "cannot be combined with a custom cable_end_segment")
    else:
        step = math.radians(
            _num(dc.get("hole_angle_step_deg", 0.0), source, "discs.hole_angle_step_deg")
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


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _num(x: Any, source: str, key: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise ConfigError(source, key, f"must be a number, got {type(x).__name__}")
    if not math.isfinite(x):
        raise ConfigError(source, key, "must be finite")
    return float(x)


def _count(x: Any, source: str, key: str) -> int:
    if not _is_int(x):
        raise ConfigError(source, key, f"must be an integer, got {type(x).__name__}")
    if x <= 0:
        raise ConfigError(source, key, f"must be positive, got {x}")
    return x


@dataclasses.dataclass
class _Validator:
    source: str
    n_seg: int

    def scalar(self, x: Any, key: str, positive: bool) -> float:
        val = _num(x, self.source, key)
        if positive and val <= 0:
            raise ConfigError(self.source, key, f"must be positive, got {val}")
        if not positive and val < 0:
            raise ConfigError(self.source, key, f"must be non-negative, got {val}")
        return val

    def vec3(self, x: Any, key: str, positive: bool) -> list[float]:
        if not isinstance(x, list) or len(x) != 3:
            raise ConfigError(self.source, key, "must be a list of 3 numbers")
        vals = [_num(e, self.source, key) for e in x]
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
        return vals

    def seg_vec3(self, x: Any, key: str) -> list[list[float]]:
        if isinstance(x, list) and len(x) == 3 and not isinstance(x[0], list):
            x = [x] * self.n_seg
        return [self.vec3(e, key, positive=True) for e in self._per_segment(x, key)]
