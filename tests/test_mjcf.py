"""Independent check with MuJoCo C on the exported MJCF: frames, holes and tendon lengths."""

import jax.numpy as jnp
import mujoco
import numpy as np

import sccm_jax as sj
from sccm_jax.model import mjcf


def test_mujoco_frames_and_tendons_match(paper_arm, rng):
    model, data = mjcf.load_mujoco(paper_arm, tool=True)
    ref = mujoco.MjData(model)
    mujoco.mj_forward(model, ref)
    assert model.nq == 60 and model.ntendon == 15
    for _ in range(5):
        theta = rng.uniform(-0.25, 0.25, 60)
        data.qpos[:] = mjcf.theta_to_qpos(paper_arm, theta)
        mujoco.mj_forward(model, data)
        pos, rot = sj.link_frames(paper_arm, jnp.asarray(theta))
        for j in range(30):
            b = model.body(f"link{j}").id
            np.testing.assert_allclose(data.xpos[b], pos[j], atol=1e-12)
            np.testing.assert_allclose(data.xmat[b].reshape(3, 3), rot[j], atol=1e-12)
        np.testing.assert_allclose(data.site("end").xpos, pos[-1], atol=1e-12)
        # tendon length includes the fixed in-link pieces: compare changes from theta = 0
        ours = sj.cable_lengths(paper_arm, jnp.asarray(theta)) - sj.cable_lengths(
            paper_arm, jnp.zeros(60)
        )
        np.testing.assert_allclose(data.ten_length - ref.ten_length, ours, atol=1e-12)
        # each hole site: distal hole of joint j at P_j + R_j [r cos b, r sin b, d]
        r, b, d = np.asarray(paper_arm.hole_radius), np.asarray(paper_arm.hole_angle), 0.006
        for y, j in [(0, 0), (7, 11), (14, 29)]:
            local = np.array([r[y, j] * np.cos(b[y, j]), r[y, j] * np.sin(b[y, j]), d])
            np.testing.assert_allclose(
                data.site(f"c{y}_j{j}_d").xpos, pos[j] + rot[j] @ local, atol=1e-12
            )


def test_qpos_permutation_roundtrip(paper_arm, rng):
    theta = rng.normal(size=60)
    np.testing.assert_array_equal(
        mjcf.qpos_to_theta(paper_arm, mjcf.theta_to_qpos(paper_arm, theta)), theta
    )
    q = mjcf.theta_to_qpos(paper_arm, theta)
    assert q[0] == theta[1] and q[1] == theta[0]  # qpos holds [t2, t1] per joint


def test_spring_tendons_hold_pretension_at_zero(paper_arm):
    rest = mjcf.pretensioned_rest_lengths(paper_arm)
    model, data = mjcf.load_mujoco(paper_arm, tool=False, springs=True, tendon_rest=rest)
    mujoco.mj_forward(model, data)
    k = np.asarray(sj.model.arm.driving_cable_stiffness(paper_arm))
    tension = -k * (rest - data.ten_length[:15])  # spring force magnitude k (L - L_rest)
    np.testing.assert_allclose(tension, 30.0, rtol=1e-9)
    assert model.ntendon == 15 + 2 * 25


# ------------------------------------------------------------------------------------------
# Motors, scene, precision, stable step (issue 16)
# ------------------------------------------------------------------------------------------


def _warnings(data) -> dict:
    return {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(data.warning) if w.number}


def test_springs_default_step_runs_one_second_without_warnings(paper_arm, rng):
    """The exported spring model at its own default step: 1 s of MuJoCo C from a perturbed rest,
    no warning, and the total energy (kinetic + tendon springs; linkage damping on) never grows
    beyond the O(h) wobble of the semi-implicit scheme. The old 1 ms default blows up."""
    model, data = mjcf.load_mujoco(paper_arm, springs=True)
    h = model.opt.timestep
    omega = mjcf.highest_frequency(model, data)
    assert 8e3 < omega < 1e4  # the stiff driving cables: ~8.7e3 rad/s on the paper arm
    assert h * omega < 2 * mjcf.SAFETY + 1e-12  # inside the explicit limit, with the margin
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    theta0 = rng.uniform(-1e-3, 1e-3, 60)
    mujoco.mj_resetData(model, data)
    data.qpos[:] = mjcf.theta_to_qpos(paper_arm, theta0)
    mujoco.mj_forward(model, data)
    e0 = data.energy.sum()
    energy = []
    for _ in range(int(round(1.0 / h))):
        mujoco.mj_step(model, data)
        energy.append(data.energy.sum())
    assert data.time > 0.999 and not _warnings(data)
    rest = mujoco.MjData(model)
    mujoco.mj_forward(model, rest)
    vibration = e0 - rest.energy.sum()  # energy above the straight rest state
    assert vibration > 0 and np.max(energy) - e0 < 0.05 * vibration
    assert np.all(np.isfinite(data.qpos)) and np.abs(data.qpos).max() < 0.01

    model.opt.timestep = 1e-3  # the step that `export-mjcf --springs` used to write
    mujoco.mj_resetData(model, data)
    data.qpos[:] = mjcf.theta_to_qpos(paper_arm, theta0)
    for _ in range(100):
        mujoco.mj_step(model, data)
    assert "mjWARN_BADQACC" in _warnings(data)


def test_motor_actuators_give_the_cable_forces_of_the_take_up(small_arm, rng):
    """ctrl = motor take-up l_m: spring + motor forces equal our frictionless cable forces
    (Eq. 32: tension k (l - l0 - l_m)) while every cable is taut."""
    arm = small_arm.replace(hole_mu=jnp.zeros(()), linkage_damping=jnp.zeros(()))
    model, data = mjcf.load_mujoco(arm, tool=False, springs=True)
    assert model.nu == arm.n_cables and model.actuator("motor0").trntype == 3  # on a tendon
    theta = rng.normal(0.0, 1e-3, 2 * arm.n_joints)
    motor = rng.normal(0.0, 2e-5, arm.n_cables)
    data.qpos[:] = mjcf.theta_to_qpos(arm, theta)
    data.ctrl[:] = motor
    mujoco.mj_forward(model, data)
    state = sj.cable_state(arm, jnp.asarray(theta), None, jnp.asarray(motor))
    assert not state.driving_slack.any() and not state.linkage_slack.any()
    ours = np.asarray(sj.cable_forces(arm, jnp.asarray(theta), None, jnp.asarray(motor)))
    mj = mjcf.qpos_to_theta(arm, data.qfrc_passive + data.qfrc_actuator)
    np.testing.assert_allclose(mj, ours, rtol=1e-9, atol=1e-10)
    assert np.abs(mjcf.qpos_to_theta(arm, data.qfrc_actuator)).max() > 1e-3  # motors act


def test_export_writes_full_precision_and_a_scene(paper_arm):
    """Numbers round-trip exactly (repr), the camera and light are there, and the scene (floor,
    skybox) changes nothing in the dynamics: same mass matrix and bias forces."""
    import re

    arm = paper_arm.replace(link_mass=paper_arm.link_mass * (1 + 1e-13))
    xml = mjcf.export_mjcf(arm)
    m = re.search(r'<inertial pos="0 0 ([^"]+)" mass="([^"]+)"', xml)
    assert float(m.group(2)) == float(arm.link_mass[0])  # 1e-13 survives: full precision
    with_scene, _ = mjcf.load_mujoco(paper_arm, springs=True, scene=True)
    bare, _ = mjcf.load_mujoco(paper_arm, springs=True, scene=False)
    assert with_scene.ncam == 1 and with_scene.nlight >= 1 and with_scene.geom("floor")
    theta = np.linspace(-0.2, 0.2, 60)
    out = []
    for model in (with_scene, bare):
        data = mujoco.MjData(model)
        data.qpos[:] = mjcf.theta_to_qpos(paper_arm, theta)
        data.qvel[:] = 0.1
        mujoco.mj_forward(model, data)
        out.append(data.qacc.copy())
    np.testing.assert_array_equal(out[0], out[1])
