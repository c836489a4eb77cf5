"""Animations of a rollout (matplotlib fallback, MuJoCo offscreen where GL works) and replay."""

import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image, ImageSequence

import sccm_jax as sj
from sccm_jax.app import render
from sccm_jax.errors import InputError
from sccm_jax.model.clearance import make_slit


def bending_rollout(arm, samples=11, seconds=1.0):
    """time (T,), theta (T, 2N): every segment bends from 0 to 20 deg about y."""
    time = np.linspace(0.0, seconds, samples)
    seg = np.zeros((arm.n_segments, 2))
    seg[:, 0] = np.deg2rad(20.0)
    theta = np.stack([np.asarray(sj.joint_angles(arm, jnp.asarray(seg * s))) for s in time])
    return time, theta


def slit_beside(arm):
    """A slit beside the straight arm's tip (plates in view)."""
    top = float(np.sum(arm.link_length))
    return make_slit([0.05, 0.0, 0.8 * top], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.047, 0.2, 0.005)


def read_gif(path):
    with Image.open(path) as im:
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
        return frames, im.size


def test_matplotlib_fallback_writes_the_frames(small_arm, tmp_path):
    time, theta = bending_rollout(small_arm)
    out = render.render_rollout(
        small_arm,
        time,
        theta,
        tmp_path / "a.gif",
        slit=slit_beside(small_arm),
        fps=5,
        width=160,
        height=120,
        backend="matplotlib",
    )
    frames, size = read_gif(tmp_path / "a.gif")
    assert out["backend"] == "matplotlib" and out["frames"] == 6 == len(frames)  # 1 s at 5 fps
    assert size == (160, 120) and frames[0].shape == (120, 160, 3)
    for f in frames:
        assert f.std() > 5  # not blank: the arm, axes and plates on a white background
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 50  # the arm moved
    plain = render.render_rollout(
        small_arm,
        time[:2],
        theta[:2],
        tmp_path / "b.gif",
        fps=10,
        width=160,
        height=120,
        backend="matplotlib",
    )
    assert plain["frames"] == 2
    without, _ = read_gif(tmp_path / "b.gif")

    def plate_pixels(f):  # light blue of the translucent plates on white (the arm: viridis ends)
        r, b = f[..., 0].astype(int), f[..., 2].astype(int)
        return int(np.sum((b > r + 40) & (b > 150)))

    assert plate_pixels(frames[0]) > 100 and plate_pixels(without[0]) == 0


def test_auto_backend_uses_mujoco_where_gl_works(small_arm, tmp_path):
    time, theta = bending_rollout(small_arm, samples=3)
    out = render.render_rollout(
        small_arm,
        time,
        theta,
        tmp_path / "m.gif",
        slit=slit_beside(small_arm),
        fps=2,
        width=96,
        height=64,
    )
    frames, size = read_gif(tmp_path / "m.gif")
    assert len(frames) == out["frames"] == 3 and size == (96, 64)
    assert all(f.std() > 5 for f in frames)
    if out["backend"] == "matplotlib":
        assert out["fallback_reason"]  # says why MuJoCo's renderer was not used
        pytest.skip(f"no GL for MuJoCo here: {out['fallback_reason']}")
    assert out["fallback_reason"] is None


def test_max_frames_spreads_over_the_rollout():
    t = render.frame_times(np.array([0.0, 10.0]), fps=30, speed=1.0, max_frames=12)
    assert t.size == 12 and t[0] == 0.0 and t[-1] == 10.0
    assert render.frame_times(np.array([0.0, 1.0]), fps=10, speed=2.0, max_frames=None).size == 6


def test_mp4_needs_ffmpeg(small_arm, tmp_path, monkeypatch):
    time, theta = bending_rollout(small_arm, samples=2)
    monkeypatch.setattr(render.shutil, "which", lambda name: None)
    with pytest.raises(InputError, match="ffmpeg"):
        render.render_rollout(
            small_arm,
            time,
            theta,
            tmp_path / "a.mp4",
            fps=1,
            width=32,
            height=32,
            backend="matplotlib",
        )
    assert not (tmp_path / "a.mp4").exists()  # no partial file


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"path": "a.png"}, "path"),
        ({"theta": np.zeros((3, 5))}, "theta"),
        ({"time": np.array([0.0, 0.0, 1.0])}, "time"),
        ({"backend": "vtk"}, "backend"),
    ],
)
def test_bad_inputs_are_named(small_arm, tmp_path, kwargs, name):
    time, theta = bending_rollout(small_arm, samples=3)
    args = {"time": time, "theta": theta, "path": tmp_path / "a.gif"} | kwargs
    with pytest.raises(InputError) as err:
        render.render_rollout(small_arm, **args)
    assert err.value.name == name


def test_load_rollout_reads_the_slit_and_replay_needs_a_display(small_arm, tmp_path, monkeypatch):
    time, theta = bending_rollout(small_arm, samples=3)
    slit = slit_beside(small_arm)
    np.savez(
        tmp_path / "r.npz",
        time=time,
        theta=theta,
        **{f"slit_{k}": np.asarray(getattr(slit, k)) for k in ("origin", "axis", "normal")},
        slit_gap=slit.gap,
        slit_depth=slit.depth,
        slit_thickness=slit.thickness,
    )
    got = render.load_rollout(tmp_path / "r.npz")
    np.testing.assert_array_equal(got["theta"], theta)
    np.testing.assert_allclose(got["slit"].origin, slit.origin)
    assert float(got["slit"].gap) == 0.047
    with pytest.raises(InputError, match="not found"):
        render.load_rollout(tmp_path / "missing.npz")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(InputError, match="display"):
        render.replay(tmp_path / "r.npz", arm=small_arm)
