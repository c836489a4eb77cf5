"""MJCF export: the same arm as a MuJoCo model (the independent check of our kinematics and mass).

One body per link with its origin at the joint centre P_j. Each cross-axis joint is two hinges
on that body, listed x first (t2) then y (t1): MuJoCo composes a body's joints in order, giving
``R_j = R_(j-1) Rx(t2) Ry(t1)``. So qpos holds ``[t2_j, t1_j]`` per joint while theta holds
``[t1_j, t2_j]``; `theta_to_qpos` and `qpos_to_theta` convert. Disc holes are sites, driving cables
spatial tendons through them.

With ``springs=True`` the model is the frictionless, taut cable network (Eq. 29 and 31):

* driving cable y: tendon spring ``-k_y (L_y - L0_y)`` (k_y of Eq. 20, rest length L0_y giving
  the pretension at theta = 0) plus the motor ``motor<y>``, a fixed-gain actuator on the same
  tendon with force ``k_y l_m``, ctrl = the take-up l_m [m] of the plan (negative = reeled in).
  Together ``-k_y (L_y - L0_y - l_m)``, the tension of Eq. 32; setting ``data.ctrl`` to a
  rollout's motor plan replays it. Valid while the cable is taut: MuJoCo's spring also pushes;
* linkage pair (j, j + 1): fixed tendon ``t_j - t_(j+1)`` with stiffness k_c (Eq. 13-14) and
  damping C_c (Eq. 29), per direction.

The stiff cables make the model's highest natural frequency ~8.7e3 rad/s on the paper arm:
explicit-in-position integrators (MuJoCo's are all explicit in the springs) need
``h < 2 / omega_max`` (0.23 ms). `stable_timestep` measures omega_max on the exported model and
is the default step with springs (0.1 ms on the paper arm). Camera ``overview``, a light, and
with ``scene=True`` a skybox and a visual floor (no contacts, no mass: dynamics unchanged).
"""

from __future__ import annotations

import math

import numpy as np

from sccm_jax.model.arm import Arm, driving_cable_stiffness, linkage_stiffness

SAFETY = 0.5  # fraction of the explicit stability limit 2 / omega_max used by `stable_timestep`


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
    """Numbers as MJCF text at full float64 precision (shortest round-trip repr)."""
    return " ".join(repr(float(v)) for v in np.atleast_1d(np.asarray(x, dtype=float)))


def _scene(length: float, scene: bool) -> tuple[list[str], list[str]]:
    """(visual and asset lines, worldbody lines) for a straight arm of `length` along +z."""
    mid, dist = 0.5 * length, 2.4 * length
    head = [
        "  <visual>",
        '    <global offwidth="1280" offheight="720"/>',
        '    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5"/>',
        "  </visual>",
    ]
    world = [
        f'    <light name="key" directional="true" pos="{_f([0.5 * length, -length, 3 * length])}"'
        ' dir="-0.2 0.4 -1" diffuse="0.6 0.6 0.6"/>',
        f'    <camera name="overview" pos="{_f([0.0, -dist, mid])}" xyaxes="1 0 0 0 0 1"'
        ' fovy="45"/>',
    ]
    if scene:
        head += [
            "  <asset>",
            '    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.35 0.45 0.6"'
            ' rgb2="0.05 0.05 0.1" width="256" height="256"/>',
            '    <texture name="grid" type="2d" builtin="checker" rgb1="0.3 0.32 0.35"'
            ' rgb2="0.22 0.24 0.27" width="256" height="256"/>',
            '    <material name="grid" texture="grid" texrepeat="8 8"/>',
            "  </asset>",
        ]
        world.append(
            f'    <geom name="floor" type="plane" size="{_f([2 * length, 2 * length, 0.1])}"'
            ' pos="0 0 -0.02" material="grid" rgba="1 1 1 1"/>'
        )
    return head, world


def export_mjcf(
    arm: Arm,
    tool: bool = True,
    springs: bool = False,
    tendon_rest: np.ndarray | None = None,
    timestep: float | None = None,
    scene: bool = True,
) -> str:
    """MJCF XML text of the arm.

    tool: attach the tool body (fixed, after P_N). springs: the frictionless cable network of
    the module docstring, driving tendons at rest lengths `tendon_rest` (W,) [m] (default
    `pretensioned_rest_lengths`), with one motor actuator per driving cable. timestep [s]:
    default 1 ms without springs, `stable_timestep(arm)` with them. scene: skybox and a visual
    floor. Zero gravity unless the arm says otherwise; no contacts, limits or friction loss (no
    constraint rows).
    """
    if springs and tendon_rest is None:
        tendon_rest = pretensioned_rest_lengths(arm)
    if timestep is None:
        timestep = stable_timestep(arm, tool=tool) if springs else 1e-3
    if not (math.isfinite(timestep) and timestep > 0):
        raise ValueError(f"timestep must be a positive number of seconds, got {timestep}")
    n, w = arm.n_joints, arm.n_cables
    a = np.asarray(arm.link_length)
    mass, com = np.asarray(arm.link_mass), np.asarray(arm.link_com)
    inertia, diam = np.asarray(arm.link_inertia), np.asarray(arm.link_diameter)
    d = np.asarray(arm.disc_offset)
    r, b = np.asarray(arm.hole_radius), np.asarray(arm.hole_angle)
    mask = arm.crossing_mask

    def hole(y: int, j: int, z: float) -> str:
        return _f([r[y, j] * np.cos(b[y, j]), r[y, j] * np.sin(b[y, j]), z])

    head, world = _scene(float(a.sum()) + (float(arm.tool_height) if tool else 0.0), scene)
    lines = [
        f'<mujoco model="{arm.name}">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{_f(timestep)}" gravity="{_f(arm.gravity)}"'
        ' integrator="implicitfast">',
        '    <flag contact="disable"/>',
        "  </option>",
        *head,
        '  <default><geom contype="0" conaffinity="0" rgba="0.7 0.7 0.75 1"/>'
        '<site size="0.0015" rgba="0.9 0.2 0.1 1"/></default>',
        "  <worldbody>",
        *world,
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
            f'{ind}  <inertial pos="0 0 {_f(com[j])}" mass="{_f(mass[j])}"'
            f' diaginertia="{_f(inertia[j])}"/>'
        )
        lines.append(
            f'{ind}  <geom type="cylinder" size="{_f([diam[j] / 2, a[j] / 2 - d[j]])}"'
            f' pos="0 0 {_f(a[j] / 2)}"/>'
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
    lines.append(f'{ind}<site name="end" pos="0 0 {_f(a[-1])}" size="0.003"/>')
    if tool:
        h = float(arm.tool_height)
        lines.append(f'{ind}<body name="tool" pos="0 0 {_f(a[-1])}">')
        lines.append(
            f'{ind}  <inertial pos="0 0 {_f(arm.tool_com)}" mass="{_f(arm.tool_mass)}"'
            f' diaginertia="{_f(arm.tool_inertia)}"/>'
        )
        lines.append(
            f'{ind}  <geom type="box" size="{_f([h / 2] * 3)}" pos="0 0 {_f(h / 2)}"'
            ' rgba="0.9 0.7 0.2 1"/>'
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
            attrs = f' stiffness="{_f(k_drive[y])}" springlength="{_f(tendon_rest[y])}"'
        lines.append(f'    <spatial name="cable{y}" width="0.0008"{attrs}>')
        for j in range(int(arm.cable_last_joint[y]) + 1):
            lines.append(f'      <site site="c{y}_j{j}_p"/><site site="c{y}_j{j}_d"/>')
        lines.append("    </spatial>")
    if springs:
        k_link = np.asarray(linkage_stiffness(arm))
        damping = _f(arm.linkage_damping)
        for p, (j0, j1) in enumerate(arm.linkage_pairs):
            for axis, jname in ((0, "t1"), (1, "t2")):
                lines.append(
                    f'    <fixed name="linkage{p}_{jname}" stiffness="{_f(k_link[j0, axis])}"'
                    f' damping="{damping}" springlength="0"><joint joint="j{j0}_{jname}"'
                    f' coef="1"/><joint joint="j{j1}_{jname}" coef="-1"/></fixed>'
                )
    lines.append("  </tendon>")
    if springs:
        lines.append("  <actuator>")
        for y in range(w):
            lines.append(
                f'    <general name="motor{y}" tendon="cable{y}" gaintype="fixed"'
                f' gainprm="{_f(k_drive[y])}" biastype="none"/>'
            )
        lines.append("  </actuator>")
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

    model, data = load_mujoco(arm, tool=False, scene=False)
    mujoco.mj_forward(model, data)
    k = np.asarray(driving_cable_stiffness(arm))
    return data.ten_length.copy() - np.asarray(arm.cable_pretension) / k


def highest_frequency(model, data, qpos=None, ctrl=None, eps: float = 1e-7) -> float:
    """Largest natural frequency omega_max [rad/s] of a MuJoCo model linearized at `qpos`
    (default: the current one) with `ctrl`: ``max sqrt(eig(M^-1 K))``, K the finite-difference
    Jacobian of ``-(qfrc_passive + qfrc_actuator)`` in qpos (elastic and geometric stiffness)."""
    import mujoco

    qpos = data.qpos.copy() if qpos is None else np.asarray(qpos, dtype=float)
    if ctrl is not None:
        data.ctrl[:] = ctrl
    data.qvel[:] = 0.0

    def force(q):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        return data.qfrc_passive + data.qfrc_actuator

    f0 = force(qpos)
    stiffness = np.empty((model.nv, model.nv))
    for i in range(model.nv):
        dq = qpos.copy()
        dq[i] += eps
        stiffness[:, i] = -(force(dq) - f0) / eps
    force(qpos)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    w2 = np.linalg.eigvals(np.linalg.solve(mass, 0.5 * (stiffness + stiffness.T))).real
    return float(np.sqrt(max(w2.max(), 0.0)))


def stable_timestep(arm: Arm, tool: bool = True, safety: float = SAFETY) -> float:
    """Default step [s] of the exported spring model: ``safety * 2 / omega_max`` at theta = 0
    (`highest_frequency`), rounded down to 1, 2 or 5 x 10^k. The stability limit of MuJoCo's
    integrators on undamped springs is ``omega h < 2`` (semi-implicit Euler; implicitfast is
    implicit only in damping); the margin covers the stiffening of a bent, loaded arm."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(
        export_mjcf(arm, tool=tool, springs=True, timestep=1e-3, scene=False)
    )
    limit = safety * 2.0 / highest_frequency(model, mujoco.MjData(model))
    exponent = math.floor(math.log10(limit))
    mantissa = max(m for m in (1, 2, 5) if m * 10.0**exponent <= limit * (1 + 1e-12))
    return float(f"{mantissa}e{exponent}")
