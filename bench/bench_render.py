"""Rendering speed: a synthetic 3-quadrotor run rendered at 640×480 and 1280×720.

For each size it prints frames per second of the whole ``render_run`` (rendering and
H.264 encoding, ffmpeg running beside the renderer) and of rendering alone, where a
frame's time goes (the GL scene with its markers, the Pillow text overlay, x264 encoding
alone), and rendering alone at ``quality="high"`` (shadows, reflections, 4× multisampling:
what the default ``fast`` quality leaves out).  Whole runs are timed as the best of a few
repeats, stages as per-frame medians, since other work on a shared machine slows some of
them; the load average is printed.

Run: ``MUJOCO_GL=egl .venv/bin/python bench/bench_render.py``
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from common import machine  # noqa: E402

from quadsim.output import video  # noqa: E402
from quadsim.output.frames import RunRenderer  # noqa: E402
from quadsim.output.render import render_run  # noqa: E402
from quadsim.output.replay import RunLog  # noqa: E402
from quadsim.sim.team import Team, build_team, load_team_xml  # noqa: E402

AIRFRAME = Path(__file__).resolve().parent.parent / "models" / "paper_quad" / "paper_quad.xml"
SIZES = ((640, 480), (1280, 720))
N_QUADS, DURATION, LOG_RATE, FPS = 3, 4.0, 200.0, 30
ENCODE_FRAMES = 40  # frames held in memory to time the encoder alone
TARGET_FPS = 30.0  # at 640×480
REPEATS = 3


def synthetic_run(run_dir: Path) -> Path:
    """A formation of ``N_QUADS`` on a circle behind a leader, rotor 1 of q1 at 10 % from half time."""
    team = build_team(AIRFRAME, N_QUADS)
    (run_dir / "team.xml").write_text(team.xml)
    t = np.arange(round(DURATION * LOG_RATE) + 1) / LOG_RATE
    w = 0.5  # leader's angular rate on a 2 m circle [rad/s]
    c, s, zero = np.cos(w * t), np.sin(w * t), np.zeros_like(t)
    leader = np.stack([2 * c, 2 * s, zero + 1.5, -2 * w * s, 2 * w * c, zero], axis=-1)
    angle = 2 * np.pi * np.arange(N_QUADS) / N_QUADS
    offset = 0.8 * np.stack([np.cos(angle), np.sin(angle), 0 * angle], -1)
    p_ref = leader[:, None, :3] + offset
    euler = np.zeros((len(t), N_QUADS, 3))
    euler[..., 0] = 0.1 * np.sin(2 * t)[:, None]
    euler[..., 2] = (w * t + np.pi / 2)[:, None]
    effectiveness = np.ones((len(t), N_QUADS, 4))
    effectiveness[t >= DURATION / 2, 0, 0] = 0.1
    np.savez(
        run_dir / "log.npz",
        t=t,
        p=p_ref + 0.05 * np.sin(3 * t)[:, None, None],
        euler=euler,
        p_ref=p_ref,
        leader=leader,
        effectiveness=effectiveness,
    )
    return run_dir


def gl_renderer(model: mujoco.MjModel) -> str:
    """The OpenGL renderer string (e.g. Mesa llvmpipe: software rendering on the CPU)."""
    with mujoco.Renderer(model, 16, 16):
        from OpenGL import GL  # the context is current here

        return GL.glGetString(GL.GL_RENDERER).decode()


def best_seconds(fn, repeats: int = REPEATS) -> float:
    """Fastest wall-clock time of ``repeats`` calls of ``fn()`` (the least disturbed by other load)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def seconds(fn, k: int) -> float:
    """Wall-clock time of ``fn(k)``."""
    start = time.perf_counter()
    fn(k)
    return time.perf_counter() - start


def encode(frames: list[np.ndarray], path: Path) -> None:
    """Encode ``frames`` to an MP4 (returns when ffmpeg has finished the file)."""
    with video.atomic_video_writer(path, frames[0].shape[:2], FPS) as writer:
        for frame in frames:
            writer.add_image(frame)


def bench_size(run_dir: Path, team: Team, log: RunLog, width: int, height: int) -> str:
    """One table row: each stage's speed at ``width``×``height``.

    The stages are timed frame by frame, interleaved, and summarised by their medians,
    which a burst of other work on the machine does not move.
    """
    whole_s = best_seconds(lambda: render_run(run_dir, out=run_dir / "video.mp4", width=width, height=height, fps=FPS, progress=False))
    with RunRenderer(team, log, "follow", width, height, FPS) as frames:
        n = len(frames)
        frames.render(0)  # the first frame compiles llvmpipe's shaders
        stages = np.array([(seconds(frames.render_scene, k), seconds(frames.render, k)) for k in range(n)])
        held = [frames.render(k) for k in range(ENCODE_FRAMES)]
    encode_s = best_seconds(lambda: encode(held, run_dir / "encode.mp4")) / ENCODE_FRAMES
    with RunRenderer(load_team_xml(run_dir / "team.xml"), log, "follow", width, height, FPS, "high") as frames:
        frames.render(0)
        high = np.array([seconds(frames.render, k) for k in range(0, n, 4)])
    scene_s, render_s = np.median(stages, axis=0)
    overlay_s = np.median(stages[:, 1] - stages[:, 0])
    return (
        f"{width:>5}×{height:<4} {n:>6} {n / whole_s:>14.1f} {1 / render_s:>12.1f} {1e3 * scene_s:>9.1f} "
        f"{1e3 * overlay_s:>8.1f} {1e3 * encode_s:>7.1f} {1 / np.median(high):>13.1f}"
    )


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = synthetic_run(Path(tmp))
        team = load_team_xml(run_dir / "team.xml")
        log = RunLog.load(run_dir / "log.npz", team.n_quads)
        print(f"machine: {machine()}")
        print(f"OpenGL: {gl_renderer(team.model)} (MUJOCO_GL={video.active_backend()})")
        print(f"run: {N_QUADS} quadrotors, {DURATION:g} s, camera 'follow', {FPS} frames/s video\n")
        print(f"{'size':>10} {'frames':>6} {'render+encode':>14} {'render only':>12} {'GL scene':>9} ", end="")
        print(f"{'overlay':>8} {'encode':>7} {'high quality':>13}")
        print(f"{'':>17} {'[frames/s]':>14} {'[frames/s]':>12} {'[ms]':>9} {'[ms]':>8} {'[ms]':>7} {'[frames/s]':>13}")
        for width, height in SIZES:
            print(bench_size(run_dir, team, log, width, height))
        print(f"\ntarget: ≥ {TARGET_FPS:g} frames/s render+encode at 640×480")


if __name__ == "__main__":
    main()
