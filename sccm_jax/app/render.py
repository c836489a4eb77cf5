"""Animations of a rollout (GIF or MP4) and its replay in the MuJoCo viewer.

App layer (it writes files): the arm is the exported MJCF (`model.mjcf.export_mjcf`: camera,
light, floor), posed frame by frame from theta(t) with MuJoCo C's kinematics. Two renderers:

* ``"mujoco"``: MuJoCo's offscreen OpenGL renderer (`mujoco.Renderer`). It needs a headless GL:
  ``MUJOCO_GL=egl`` (libEGL, set by ``import sccm_jax`` when there is no display) or ``osmesa``;
* ``"matplotlib"``: a 3-D line drawing of the same link frames (links as thick segments at
  their diameters, the tool, the slit plates), used when no GL context can be made.

``backend="auto"`` tries MuJoCo first and falls back. GIF is written with Pillow (a dependency
of matplotlib); MP4 only where an ``ffmpeg`` executable exists. Slit plates (a
`model.clearance.Slit`) are drawn as boxes: the slit's plates are unbounded across the slit,
drawn `plate_width` wide.
"""

from __future__ import annotations

import io as _bytes_io
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from sccm_jax.errors import InputError
from sccm_jax.model.arm import Arm

BACKENDS = ("auto", "mujoco", "matplotlib")
PLATE_RGBA = (0.35, 0.55, 0.85, 0.6)


def plate_boxes(slit, width: float = 0.3) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The slit's [lower, upper] plates as boxes ``(centre (3,), rotation (3, 3), half sizes
    (3,))`` [m]; box axes: slit axis, across the slit (axis x normal), normal."""
    origin, axis, normal = (
        np.asarray(v, dtype=float) for v in (slit.origin, slit.axis, slit.normal)
    )
    gap, depth, thick = float(slit.gap), float(slit.depth), float(slit.thickness)
    across = np.cross(normal, axis)
    rot = np.stack([axis, across, normal], axis=1)
    half = np.array([depth / 2, width / 2, thick / 2])
    mid = origin + axis * depth / 2
    return [
        (mid - normal * thick / 2, rot, half),
        (mid + normal * (gap + thick / 2), rot, half),
    ]


def scene_model(arm: Arm, slit=None, tool: bool = True, plate_width: float = 0.3):
    """The exported arm (scene on, no springs) with the slit plates added through `mujoco.MjSpec`
    (visual only: no contacts, no mass). Returns ``(MjModel, MjData)``."""
    import mujoco

    from sccm_jax.model.mjcf import export_mjcf

    spec = mujoco.MjSpec.from_string(export_mjcf(arm, tool=tool, scene=True))
    if slit is not None:
        for k, (centre, rot, half) in enumerate(plate_boxes(slit, plate_width)):
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, rot.reshape(-1))
            spec.worldbody.add_geom(
                name=f"plate{k}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=half,
                pos=centre,
                quat=quat,
                rgba=PLATE_RGBA,
                contype=0,
                conaffinity=0,
            )
    model = spec.compile()
    # software GL (llvmpipe) spends most of a frame on multisampling and the shadow map:
    # 0.33 instead of 2.1 s per 480 x 360 frame on the 2-core development machine
    model.vis.quality.offsamples = 0
    model.vis.quality.shadowsize = 0
    return model, mujoco.MjData(model)


def frame_times(time: np.ndarray, fps: float, speed: float, max_frames: int | None) -> np.ndarray:
    """Frame times [s] of the animation: ``fps`` frames per wall second at `speed` x real time,
    at most `max_frames` (then spread over the whole rollout)."""
    t0, t1 = float(time[0]), float(time[-1])
    count = max(int(np.floor((t1 - t0) * fps / speed + 1e-9)) + 1, 1)
    if max_frames is not None and count > max_frames:
        count = max_frames
    return np.linspace(t0, t1, count) if count > 1 else np.array([t0])


def _posed(model, data, arm: Arm, theta_rows: np.ndarray):
    """Yield data posed at every theta row (MuJoCo kinematics only)."""
    import mujoco

    from sccm_jax.model.mjcf import theta_to_qpos

    for row in theta_rows:
        data.qpos[:] = theta_to_qpos(arm, row)
        mujoco.mj_kinematics(model, data)
        yield data


def _points(model, data, arm: Arm) -> np.ndarray:
    """(N + 1, 3) joint centres P_0..P_N of the posed data [m]."""
    ids = [model.body(f"link{j}").id for j in range(arm.n_joints)]
    return np.vstack([data.xpos[ids], data.site("end").xpos[None]])


def _bounds(model, data, arm: Arm, rows: np.ndarray, slit, plate_width: float):
    pts = np.vstack([_points(model, d, arm) for d in _posed(model, data, arm, rows)])
    if slit is not None:
        for centre, rot, half in plate_boxes(slit, plate_width):
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            pts = np.vstack([pts, centre + (corners * half) @ rot.T])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return 0.5 * (lo + hi), float(np.max(hi - lo)) + 0.1


def _mujoco_frames(model, data, arm, rows, width, height, centre, extent):
    import mujoco

    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = centre
        camera.distance = 1.5 * extent
        camera.azimuth, camera.elevation = 90.0, -20.0  # plates seen from above the slit
        frames = []
        for posed in _posed(model, data, arm, rows):
            renderer.update_scene(posed, camera=camera)
            frames.append(renderer.render().copy())
        return frames
    finally:
        renderer.close()


def _matplotlib_frames(
    model, data, arm, rows, times, width, height, centre, extent, slit, plate_width
):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    dpi = 100
    fig = plt.figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    fig.subplots_adjust(left=0, right=1, bottom=0, top=1)
    half = 0.5 * extent
    for i, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(centre[i] - half, centre[i] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=15, azim=-90)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    if slit is not None:
        faces = []
        for c, rot, h in plate_boxes(slit, plate_width):
            for s in (-1, 1):  # the two large faces of each plate
                quad = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
                faces.append(
                    [c + rot @ (np.array([u * h[0], v * h[1], s * h[2]])) for u, v in quad]
                )
        ax.add_collection3d(Poly3DCollection(faces, facecolor=PLATE_RGBA, edgecolor="0.3"))
    # links: one segment each, line width from the link diameter (points at this zoom)
    scale = 0.9 * width / extent * 72 / dpi
    widths = np.clip(np.asarray(arm.link_diameter) * scale, 1.0, 12.0)
    colours = plt.cm.viridis(np.asarray(arm.joint_segment) / max(arm.n_segments - 1, 1))
    lines = [
        ax.plot([], [], [], lw=w, color=c, solid_capstyle="round")[0]
        for w, c in zip(widths, colours, strict=True)
    ]
    (tool,) = ax.plot([], [], [], "s", color=(0.9, 0.7, 0.2), markersize=8)
    label = ax.text2D(0.02, 0.95, "", transform=ax.transAxes)
    frames = []
    for k, posed in enumerate(_posed(model, data, arm, rows)):
        pts = _points(model, posed, arm)
        for j, line in enumerate(lines):
            line.set_data_3d(pts[j : j + 2, 0], pts[j : j + 2, 1], pts[j : j + 2, 2])
        if model.nbody > arm.n_joints + 1:  # the tool body
            t = posed.xpos[model.body("tool").id] + posed.xmat[model.body("tool").id].reshape(3, 3)[
                :, 2
            ] * 0.5 * float(arm.tool_height)
            tool.set_data_3d([t[0]], [t[1]], [t[2]])
        label.set_text(f"t = {times[k]:.2f} s")
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    return frames


def _mujoco_gl_ready() -> None:
    """Pick a headless GL for MuJoCo when the user chose none and there is no display."""
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def encode(frames: list[np.ndarray], fmt: str, fps: float) -> bytes:
    """GIF (Pillow) or MP4 (ffmpeg, H.264) bytes of RGB frames (H, W, 3) uint8."""
    if fmt == "gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        buf = _bytes_io.BytesIO()
        images[0].save(
            buf,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=max(int(round(1000 / fps)), 20),
            loop=0,
        )
        return buf.getvalue()
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise InputError("animation", "MP4 needs an ffmpeg executable on PATH; write a .gif")
    h, w = frames[0].shape[:2]
    cmd = [ffmpeg, "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24"]
    cmd += ["-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-", "-an", "-vcodec", "libx264"]
    cmd += ["-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-f", "mp4", "-"]
    done = subprocess.run(cmd, input=b"".join(f.tobytes() for f in frames), capture_output=True)
    if done.returncode != 0:
        raise RuntimeError(f"ffmpeg failed: {done.stderr.decode(errors='replace').strip()}")
    return done.stdout


def render_rollout(
    arm: Arm,
    time,
    theta,
    path,
    slit=None,
    fps: float = 15.0,
    speed: float = 1.0,
    width: int = 480,
    height: int = 360,
    max_frames: int | None = 300,
    backend: str = "auto",
    tool: bool = True,
    plate_width: float = 0.3,
) -> dict:
    """Write an animation of the rollout ``theta(t)`` to `path` (.gif or .mp4).

    time: (T,) [s] increasing; theta: (T, 2N) [rad]; slit: optional `Slit` whose plates are drawn.
    Frames at `fps` per second of animation showing `speed` s of rollout each second, at most
    `max_frames` (spread over the rollout), theta linearly interpolated between samples.
    Returns ``{"path", "frames", "width", "height", "backend", "fallback_reason"}``.
    """
    from sccm_jax.app import io

    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in ("gif", "mp4"):
        raise InputError("path", f"animation must end in .gif or .mp4, got {path.name!r}")
    if backend not in BACKENDS:
        raise InputError("backend", f"must be one of {', '.join(BACKENDS)}, got {backend!r}")
    time, theta = np.asarray(time, dtype=float), np.asarray(theta, dtype=float)
    if time.ndim != 1 or theta.shape != (time.size, 2 * arm.n_joints) or time.size == 0:
        raise InputError(
            "theta",
            f"expected time (T,) and theta (T, {2 * arm.n_joints}), got "
            f"{time.shape} and {theta.shape}",
        )
    if np.any(np.diff(time) <= 0) or not np.all(np.isfinite(theta)):
        raise InputError("time", "must increase, with finite theta at every sample")
    if not (fps > 0 and speed > 0 and width >= 16 and height >= 16):
        raise InputError("fps", "fps and speed must be positive, width and height >= 16 pixels")
    times = frame_times(time, fps, speed, max_frames)
    rows = np.stack([np.interp(times, time, col) for col in theta.T], axis=1)
    model, data = scene_model(arm, slit, tool=tool, plate_width=plate_width)
    centre, extent = _bounds(model, data, arm, rows, slit, plate_width)
    reason = None
    frames = None
    if backend in ("auto", "mujoco"):
        _mujoco_gl_ready()
        width, height = (
            min(width, model.vis.global_.offwidth),
            min(height, model.vis.global_.offheight),
        )
        try:
            frames = _mujoco_frames(model, data, arm, rows, width, height, centre, extent)
            used = "mujoco"
        except Exception as e:  # no GL context: EGL / OSMesa missing
            if backend == "mujoco":
                raise InputError(
                    "backend", f"MuJoCo's renderer needs EGL or OSMesa (MUJOCO_GL): {e}"
                ) from None
            reason = f"{type(e).__name__}: {e}"
    if frames is None:
        frames = _matplotlib_frames(
            model, data, arm, rows, times, width, height, centre, extent, slit, plate_width
        )
        used = "matplotlib"
    io.write_bytes(path, encode(frames, fmt, fps))
    h, w = frames[0].shape[:2]
    return {
        "path": path,
        "frames": len(frames),
        "width": w,
        "height": h,
        "backend": used,
        "fallback_reason": reason,
    }


def load_rollout(path) -> dict:
    """time, theta and (when saved) the slit of a rollout file (``trajectory.npz`` of
    `sccm simulate`, ``series.npz`` of `sccm slit`): keys time, theta, slit (or None)."""
    from sccm_jax.model.clearance import make_slit

    path = Path(path)
    if not path.exists():
        raise InputError(str(path), "file not found")
    with np.load(path, allow_pickle=False) as z:
        if "time" not in z or "theta" not in z:
            raise InputError(str(path), f"no 'time' and 'theta' arrays (has {', '.join(z.files)})")
        out = {"time": z["time"], "theta": z["theta"], "slit": None}
        keys = [f"slit_{f}" for f in ("origin", "axis", "normal", "gap", "depth", "thickness")]
        if all(k in z for k in keys):
            out["slit"] = make_slit(*(z[k] for k in keys[:3]), *(float(z[k]) for k in keys[3:]))
    return out


def animate_file(
    arm: Arm, rollout_path, out_path, fps: float = 12.0, max_frames: int = 72, **kwargs
) -> dict:
    """Animation of a saved rollout (`load_rollout`) at `fps`: in real time when that takes at
    most `max_frames` frames, else played faster to fit them; `render_rollout` keyword args."""
    rollout = load_rollout(rollout_path)
    t = rollout["time"]
    speed = max(float(t[-1] - t[0]) * fps / (max_frames - 1), 1.0)
    kwargs = {"width": 400, "height": 300} | kwargs
    return render_rollout(
        arm,
        t,
        rollout["theta"],
        out_path,
        slit=rollout["slit"],
        fps=fps,
        speed=speed,
        max_frames=max_frames,
        **kwargs,
    )


def replay(path, arm: Arm | None = None, speed: float = 1.0, loop: bool = False) -> None:
    """Replay a saved rollout (`load_rollout`) in the MuJoCo passive viewer, in real time x
    `speed`. Needs a display (and ``mjpython`` on macOS); InputError when there is none."""
    import time as wall

    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) and os.name != "nt":
        raise InputError(
            "display",
            "the MuJoCo viewer needs a display (DISPLAY / WAYLAND_DISPLAY unset); write an "
            "animation instead (sccm_jax.render.render_rollout)",
        )
    import mujoco
    import mujoco.viewer

    import sccm_jax as sj
    from sccm_jax.model.mjcf import theta_to_qpos

    rollout = load_rollout(path)
    arm = sj.load_arm() if arm is None else arm
    model, data = scene_model(arm, rollout["slit"])
    t, theta = rollout["time"], rollout["theta"]
    with mujoco.viewer.launch_passive(model, data) as viewer:
        while viewer.is_running():
            start = wall.perf_counter()
            for k in range(t.size):
                if not viewer.is_running():
                    return
                data.qpos[:] = theta_to_qpos(arm, theta[k])
                mujoco.mj_kinematics(model, data)
                viewer.sync()
                lag = (t[k] - t[0]) / speed - (wall.perf_counter() - start)
                if lag > 0:
                    wall.sleep(lag)
            if not loop:
                return
