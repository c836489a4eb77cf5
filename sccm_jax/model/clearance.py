"""Clearance between the arm and a slit (paper Sec. 5.5, Fig. 22-23): geometry and contact.

The slit is the gap between two parallel plates (the stacked sailboards). Slit frame: origin on
the lower surface at the mouth, unit ``axis`` along the slit into it (X of Fig. 23), unit
``normal`` from the lower to the upper surface (Y of Fig. 23); the plates are unbounded along
``axis x normal``. In slit coordinates ``(x, y)`` the lower plate is the rectangle
``[0, depth] x [-thickness, 0]`` and the upper plate ``[0, depth] x [gap, gap + thickness]``.

Bodies (all pure jnp, jit/vmap/grad compatible, SI units): link j is the capsule of radius
``link_diameter_j / 2`` around the segment P_j -> P_(j+1); the tool is a sphere of diameter
``tool_height`` centred at the tool centre ``P_N + tool_com z_N`` (assumed shape: it gives the
tool the same 35 mm extent across the slit at any tilt, as Fig. 23 draws it). The plates being
unbounded along the third slit axis, the 3-D distance between a body and a plate is the 2-D
distance of their projections on the slit plane. Clearance = signed distance minus radius:
positive = free, negative = penetration depth (the minimum translation distance).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from sccm_jax.errors import InputError
from sccm_jax.model.arm import Arm
from sccm_jax.model.kinematics import link_frames


@dataclasses.dataclass(frozen=True)
class Slit:
    """Geometry of the slit [m]: frame (origin, axis, normal), gap, depth, plate thickness."""

    origin: jax.Array  # (3,) lower surface at the mouth, world
    axis: jax.Array  # (3,) unit, along the slit into it
    normal: jax.Array  # (3,) unit, lower -> upper surface, orthogonal to axis
    gap: jax.Array  # () distance between the surfaces (47 mm in the paper)
    depth: jax.Array  # () length of the plates along the axis
    thickness: jax.Array  # () plate thickness (only matters at the mouth's corners)


jax.tree_util.register_dataclass(
    Slit, data_fields=[f.name for f in dataclasses.fields(Slit)], meta_fields=[]
)


def make_slit(origin, axis, normal, gap, depth, thickness) -> Slit:
    """A validated `Slit`; `normal` is orthogonalized against `axis`. InputError on bad values."""
    origin, axis, normal = (np.asarray(v, dtype=float) for v in (origin, axis, normal))
    for name, v in (("origin", origin), ("axis", axis), ("normal", normal)):
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise InputError(f"slit.{name}", "must be 3 finite numbers")
    if np.linalg.norm(axis) == 0:
        raise InputError("slit.axis", "must be a non-zero vector")
    axis = axis / np.linalg.norm(axis)
    normal = normal - (normal @ axis) * axis
    if np.linalg.norm(normal) < 1e-9:
        raise InputError("slit.normal", "must not be parallel to the slit axis")
    normal = normal / np.linalg.norm(normal)
    for name, v in (("gap", gap), ("depth", depth), ("thickness", thickness)):
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"slit.{name}", f"must be a positive length [m], got {v}")
    f = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    return Slit(f(origin), f(axis), f(normal), f(gap), f(depth), f(thickness))


def slit_coordinates(slit: Slit, points: jax.Array) -> jax.Array:
    """(..., 3) world points -> (..., 2) slit coordinates (x along the slit, y above the lower
    surface) [m]."""
    rel = points - slit.origin
    return jnp.stack([rel @ slit.axis, rel @ slit.normal], axis=-1)


def plates(slit: Slit) -> tuple[jax.Array, jax.Array]:
    """Lower corners (2, 2) and upper corners (2, 2) of the [lower, upper] plate rectangles."""
    zero = jnp.zeros_like(slit.gap)
    lo = jnp.array([[zero, -slit.thickness], [zero, slit.gap]])
    hi = jnp.array([[slit.depth, zero], [slit.depth, slit.gap + slit.thickness]])
    return lo, hi


# ------------------------------------------------------------------------------------------
# 2-D signed distance between a segment and a rectangle
# ------------------------------------------------------------------------------------------


def _norm(v: jax.Array) -> jax.Array:
    """Euclidean norm over the last axis with a finite gradient at 0."""
    sq = jnp.sum(v * v, axis=-1)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _point_box_distance(p: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """Unsigned distance from point p (2,) to the rectangle [lo, hi] (0 inside)."""
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return _norm(jnp.maximum(jnp.abs(p - centre) - half, 0.0))


def _point_segment_distance(p: jax.Array, a: jax.Array, b: jax.Array) -> jax.Array:
    ab = b - a
    sq = ab @ ab
    t = jnp.clip((p - a) @ ab / jnp.where(sq > 0, sq, 1.0), 0.0, 1.0)  # 0 for a point
    return _norm(p - (a + t * ab))


def segment_box_distance(a: jax.Array, b: jax.Array, lo: jax.Array, hi: jax.Array) -> jax.Array:
    """Signed distance [m] between the segment a-b (2,) and the rectangle [lo, hi] (2,).

    Apart: the exact distance, the smallest of endpoint-to-rectangle and corner-to-segment
    distances. Overlapping: minus the penetration depth, the smallest overlap of the projections
    on the separating-axis candidates (the rectangle's axes and the segment's normal), exact for
    convex polygons. A zero-length segment is a point.
    """
    corners = jnp.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    apart = jnp.minimum(
        jnp.minimum(_point_box_distance(a, lo, hi), _point_box_distance(b, lo, hi)),
        jnp.min(jax.vmap(lambda c: _point_segment_distance(c, a, b))(corners)),
    )
    ab = b - a
    length = _norm(ab)
    perp = jnp.array([-ab[1], ab[0]]) / jnp.where(length > 0, length, 1.0)
    seg_normal = jnp.where(length > 0, perp, jnp.array([1.0, 0.0]))  # any axis for a point
    axes = jnp.stack([jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0]), seg_normal])

    def overlap(u):  # shortest translation along u that separates the projections
        seg = jnp.stack([a @ u, b @ u])
        box = corners @ u
        return jnp.minimum(box.max() - seg.min(), seg.max() - box.min())

    overlaps = jax.vmap(overlap)(axes)
    return jnp.where(jnp.all(overlaps > 0), -jnp.min(overlaps), apart)


# ------------------------------------------------------------------------------------------
# Bodies of the arm and their clearances
# ------------------------------------------------------------------------------------------


def body_names(arm: Arm) -> list[str]:
    """Names of the N + 1 bodies in clearance order: links, then the tool (numbered from 1)."""
    seg = arm.joint_segment
    return [f"link {j + 1} (segment {seg[j] + 1})" for j in range(arm.n_joints)] + ["tool"]


def body_capsules(arm: Arm, theta: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Capsules of the N links and the tool: starts (N + 1, 3), ends (N + 1, 3), radii (N + 1,).

    Link j: P_j -> P_(j+1), radius link_diameter_j / 2. Tool: the point P_N + tool_com z_N
    (a sphere), radius tool_height / 2 (module docstring) [m].
    """
    pos, rot = link_frames(arm, theta)
    centre = tool_centre(arm, pos[-1], rot[-1])
    starts = jnp.concatenate([pos[:-1], centre[None]])
    ends = jnp.concatenate([pos[1:], centre[None]])
    radii = jnp.concatenate([0.5 * arm.link_diameter, 0.5 * arm.tool_height[None]])
    return starts, ends, radii


def tool_centre(arm: Arm, end_position: jax.Array, end_rotation: jax.Array) -> jax.Array:
    """Tool centre ``P_N + tool_com * z_N`` (3,) [m] (the tool's centre of mass)."""
    return end_position + arm.tool_com * end_rotation[:, 2]


def body_clearances(arm: Arm, slit: Slit, theta: jax.Array) -> jax.Array:
    """(N + 1, 2) clearance of every body to the [lower, upper] plate at theta [m].

    Signed distance of the capsule axis to the plate minus the capsule radius (module
    docstring): negative where the body penetrates the plate.
    """
    starts, ends, radii = body_capsules(arm, theta)
    a, b = slit_coordinates(slit, starts), slit_coordinates(slit, ends)
    lo, hi = plates(slit)

    def per_body(pa, pb):
        return jax.vmap(lambda plo, phi: segment_box_distance(pa, pb, plo, phi))(lo, hi)

    return jax.vmap(per_body)(a, b) - radii[:, None]


def trajectory_clearances(arm: Arm, slit: Slit, thetas: jax.Array) -> jax.Array:
    """(T, N + 1, 2) `body_clearances` along a trajectory of joint angles (T, 2N) [m]."""
    return jax.vmap(lambda th: body_clearances(arm, slit, th))(thetas)


def contact_report(time: np.ndarray, clearances: np.ndarray, names: list[str]) -> dict:
    """Where and when the arm touches the slit, from clearances (T, B, 2) along `time` (T,).

    Returns the smallest clearance and where it occurs, and the first contact (clearance <= 0):
    its time, body and surface, or None when the arm never touches. The first contact is the
    first sample at or after the true touching instant, so it is late by less than a sample.
    """
    c = np.asarray(clearances)
    t = np.asarray(time)
    k, b, s = np.unravel_index(int(np.argmin(c)), c.shape)
    surfaces = ("lower", "upper")
    out = {
        "smallest_clearance_m": float(c[k, b, s]),
        "smallest_clearance_time_s": float(t[k]),
        "smallest_clearance_body": names[b],
        "smallest_clearance_surface": surfaces[s],
        "contact": bool(c[k, b, s] <= 0),
        "first_contact": None,
    }
    touching = c <= 0
    if touching.any():
        k = int(np.argmax(touching.any(axis=(1, 2))))
        b, s = np.argwhere(touching[k])[np.argmin(c[k][touching[k]])]
        out["first_contact"] = {
            "time_s": float(t[k]),
            "body": names[b],
            "surface": surfaces[s],
            "penetration_m": float(-c[k, b, s]),
            "bodies_touching": sorted({names[i] for i in np.argwhere(touching.any(axis=2))[:, 1]}),
        }
    return out
