"""MJCF export: the same arm as a MuJoCo model (the independent check of our kinematics and mass).

One body per link with its origin at the joint centre P_j. Each cross-axis joint is two hinges
on that body, listed x first (t2) then y (t1): MuJoCo composes a body's joints in order, giving
``R_j = R_(j-1) Rx(t2) Ry(t1)``. So qpos holds ``[t2_j, t1_j]`` per joint while theta holds
``[t1_j, t2_j]``; `theta_to_qpos` and `qpos_to_theta` convert. Disc holes are sites, driving cables
spatial tendons through them; with ``springs=True`` the tendons carry the driving-cable springs
and fixed tendons the linkage springs (frictionless cable network, Eq. 29 and 31).
"""

from __future__ import annotations

import numpy as np

from sccm_jax.model.arm import Arm, driving_cable_stiffness, linkage_stiffness


def qpos_index(arm: Arm) -> np.ndarray:
    """(2N,) qpos address of every theta entry: theta[i] = qpos[qpos_index[i]]."""
    idx = np.arange(2 * arm.n_joints).reshape(-1, 2)
    return idx[:, ::-1].reshape(-1)


def theta_to_qpos(arm: Arm, theta) -> np.ndarray:
    q = np.empty(2 * arm.n_joints)
    q[qpos_index(arm)] = np.asarray(theta)
    return q


def qpos_to_theta(arm: Arm, qpos) -> np.ndarray:
    return np.asarray(qpos)[qpos_index(arm)]


def _f(x) -> str:
    return " ".join(f"{float(v):.10g}" for v in np.atleast_1d(np.asarray(x, dtype=float)))


def export_mjcf(
    arm: Arm,
    tool: bool = True,
    springs: bool = False,
    tendon_rest: np.ndarray | None = None,
    timestep: float = 1e-3,
) -> str:
    """MJCF XML text of the arm.

    tool: attach the tool body (fixed, after P_N). springs: give driving-cable tendons their
    axial stiffness k_y with rest length `tendon_rest` (W,) [m] and add linkage fixed tendons
    ``t_j - t_(j+1)`` with stiffness k_c (Eq. 13-14). Zero gravity unless the arm says otherwise;
    no contacts, limits or friction loss (no constraint rows).
    """
    n, w = arm.n_joints, arm.n_cables
    a = np.asarray(arm.link_length)
    mass, com = np.asarray(arm.link_mass), np.asarray(arm.link_com)
    inertia, diam = np.asarray(arm.link_inertia), np.asarray(arm.link_diameter)
    d = np.asarray(arm.disc_offset)
    r, b = np.asarray(arm.hole_radius), np.asarray(arm.hole_angle)
    mask = arm.crossing_mask

    def hole(y: int, j: int, z: float) -> str:
        return _f([r[y, j] * np.cos(b[y, j]), r[y, j] * np.sin(b[y, j]), z])

    lines = [
        f'<mujoco model="{arm.name}">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{timestep:g}" gravity="{_f(arm.gravity)}" integrator="implicitfast">',
        '    <flag contact="disable"/>',
        "  </option>",
        '  <default><geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>'
        '<site size="0.0015" rgba="0.9 0.2 0.1 1"/></default>',
        "  <worldbody>",
        '    <light pos="0 -1 3" dir="0 0.3 -1"/>',
        '    <geom name="base" type="cylinder" size="0.03 0.005" pos="0 0 -0.012"'
        ' rgba="0.3 0.3 0.3 1"/>',
    ]
    # base-side holes (proximal discs of joint 0) sit on the world body
    for y in range(w):
        lines.append(f'    <site name="c{y}_j0_p" pos="{hole(y, 0, -d[0])}"/>')
    depth = 2
    for j in range(n):
        ind = "  " * depth
        pos = "0 0 0" if j == 0 else _f([0.0, 0.0, a[j - 1]])
        lines.append(f'{ind}<body name="link{j}" pos="{pos}">')
        lines.append(f'{ind}  <joint name="j{j}_t2" type="hinge" axis="1 0 0"/>')
        lines.append(f'{ind}  <joint name="j{j}_t1" type="hinge" axis="0 1 0"/>')
        lines.append(
            f'{ind}  <inertial pos="0 0 {com[j]:.10g}" mass="{mass[j]:.10g}"'
            f' diaginertia="{_f(inertia[j])}"/>'
        )
        lines.append(
            f'{ind}  <geom type="cylinder" size="{diam[j] / 2:.6g} {a[j] / 2 - d[j]:.6g}"'
            f' pos="0 0 {a[j] / 2:.6g}"/>'
        )
        for y in range(w):
            if mask[y, j]:
                lines.append(f'{ind}  <site name="c{y}_j{j}_d" pos="{hole(y, j, d[j])}"/>')
            if j + 1 < n and mask[y, j + 1]:
                lines.append(
                    f'{ind}  <site name="c{y}_j{j + 1}_p" pos="{hole(y, j + 1, a[j] - d[j + 1])}"/>'
                )
        depth += 1
    ind = "  " * depth
    lines.append(f'{ind}<site name="end" pos="0 0 {a[-1]:.10g}" size="0.003"/>')
    if tool:
        h = float(arm.tool_height)
        lines.append(f'{ind}<body name="tool" pos="0 0 {a[-1]:.10g}">')
        lines.append(
            f'{ind}  <inertial pos="0 0 {float(arm.tool_com):.10g}"'
            f' mass="{float(arm.tool_mass):.10g}"'
            f' diaginertia="{_f(arm.tool_inertia)}"/>'
        )
        lines.append(
            f'{ind}  <geom type="box" size="{h / 2:.6g} {h / 2:.6g} {h / 2:.6g}"'
            f' pos="0 0 {h / 2:.6g}" rgba="0.9 0.7 0.2 1"/>'
        )
        lines.append(f"{ind}</body>")
    for k in range(n - 1, -1, -1):
        lines.append("  " * (2 + k) + "</body>")
    lines.append("  </worldbody>")

    lines.append("  <tendon>")
    k_drive = np.asarray(driving_cable_stiffness(arm))
    for y in range(w):
        attrs = ""
        if springs:
            if tendon_rest is None:
                raise ValueError("springs=True needs tendon_rest (W,) rest lengths of the tendons")
            attrs = f' stiffness="{k_drive[y]:.10g}" springlength="{float(tendon_rest[y]):.12g}"'
        lines.append(f'    <spatial name="cable{y}" width="0.0008"{attrs}>')
        for j in range(int(arm.cable_last_joint[y]) + 1):
            lines.append(f'      <site site="c{y}_j{j}_p"/><site site="c{y}_j{j}_d"/>')
        lines.append("    </spatial>")
    if springs:
        k_link = np.asarray(linkage_stiffness(arm))
        for p, (j0, j1) in enumerate(arm.linkage_pairs):
            for axis, jname in ((0, "t1"), (1, "t2")):
                lines.append(
                    f'    <fixed name="linkage{p}_{jname}" stiffness="{k_link[j0, axis]:.10g}"'
                    f' springlength="0"><joint joint="j{j0}_{jname}" coef="1"/>'
                    f'<joint joint="j{j1}_{jname}" coef="-1"/></fixed>'
                )
    lines.append("  </tendon>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def load_mujoco(arm: Arm, **kwargs):
    """Compile the exported MJCF with MuJoCo C: returns ``(mujoco.MjModel, mujoco.MjData)``."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(export_mjcf(arm, **kwargs))
    return model, mujoco.MjData(model)


def pretensioned_rest_lengths(arm: Arm) -> np.ndarray:
    """(W,) tendon rest lengths giving each driving cable its pretension at theta = 0 [m]."""
    import mujoco

    model, data = load_mujoco(arm, tool=False)
    mujoco.mj_forward(model, data)
    k = np.asarray(driving_cable_stiffness(arm))
    return data.ten_length.copy() - np.asarray(arm.cable_pretension) / k
