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
