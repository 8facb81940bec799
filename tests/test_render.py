"""Rendering a run from its log: decoded frames, projected pixels, red faulty rotors, GL failures.

Headless (EGL through Mesa on the CPU).  Videos are decoded with imageio-ffmpeg's reader:
``mediapy.read_video`` passes ``-vsync``, an option the ffmpeg that imageio-ffmpeg ships
(9.x) does not have.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import imageio_ffmpeg  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from quadsim.output import render, replay, video  # noqa: E402
from quadsim.output.frames import RunRenderer  # noqa: E402
from quadsim.output.render import render_run  # noqa: E402
from quadsim.output.replay import RunLog  # noqa: E402
from quadsim.output.video import RenderBackendError  # noqa: E402
from quadsim.sim.team import build_team, load_team_xml  # noqa: E402

AIRFRAME = Path(__file__).resolve().parent.parent / "models" / "paper_quad" / "paper_quad.xml"
RATE = 100.0  # log samples per second
DURATION = 2.0
FAULT_TIME = 1.0
W, H = 320, 240


@pytest.fixture(scope="module")
def team_xml() -> dict[int, str]:
    """Composed team MJCF by team size (composition is the slow part of building a team)."""
    return {n: build_team(AIRFRAME, n).xml for n in (2, 3)}


def write_run(run_dir: Path, xml: str, p: np.ndarray, p_ref: np.ndarray, leader: np.ndarray, fault=None) -> Path:
    """A run directory with quadrotors hovering at ``p`` (N, 3), level, yaw 0, for ``DURATION``.

    ``fault`` = (quad, rotor, effectiveness): that rotor drops from ``FAULT_TIME`` on.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "team.xml").write_text(xml)
    t = np.arange(round(DURATION * RATE) + 1) / RATE
    n = len(p)
    effectiveness = np.ones((len(t), n, 4))
    if fault is not None:
        quad, rotor, value = fault
        effectiveness[t >= FAULT_TIME, quad, rotor] = value
    np.savez(
        run_dir / "log.npz",
        t=t,
        p=np.broadcast_to(p, (len(t), n, 3)),
        euler=np.zeros((len(t), n, 3)),
        p_ref=np.broadcast_to(p_ref, (len(t), n, 3)),
        leader=np.broadcast_to(np.concatenate([leader, np.zeros(3)]), (len(t), 6)),
        effectiveness=effectiveness,
    )
    return run_dir


def read_video(path: Path) -> np.ndarray:
    """All frames of an MP4, (F, H, W, 3) uint8."""
    frames = imageio_ffmpeg.read_frames(str(path))
    width, height = next(frames)["size"]
    return np.stack([np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in frames])


def frame_renderer(run_dir: Path, camera: str, fps: float) -> RunRenderer:
    """The renderer ``render_run`` builds for these arguments (for the camera's projection)."""
    team = load_team_xml(run_dir / "team.xml")
    return RunRenderer(team, RunLog.load(run_dir / "log.npz", team.n_quads), camera, W, H, fps)


def patch(frame: np.ndarray, xy: np.ndarray, half: int = 2) -> np.ndarray:
    """Mean colour of the (2 half + 1)² pixels around pixel ``xy`` (x right, y down)."""
    x, y = np.round(xy).astype(int)
    return frame[y - half : y + half + 1, x - half : x + half + 1].reshape(-1, 3).mean(axis=0)


def hover_run(tmp_path: Path, team_xml, name: str, p0, fault=None) -> Path:
    """Two quadrotors: q1 at ``p0``, q2 at the origin 1 m up; slots and leader out of the way."""
    p = np.array([p0, [0.0, 0.0, 1.0]])
    p_ref = p + [0.0, 0.0, 0.6]
    return write_run(tmp_path / name, team_xml[2], p, p_ref, np.array([1.5, -1.5, 1.0]), fault)


def test_run_renders_to_an_mp4_of_the_expected_frames(tmp_path, team_xml):
    p = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.2], [0.0, 1.0, 0.8]])
    run = write_run(tmp_path / "run", team_xml[3], p, p, p.mean(axis=0), fault=(1, 0, 0.1))
    out = render_run(run, camera="follow", width=W, height=H, fps=30, progress=False)
    assert out == run / "video.mp4"
    frames = read_video(out)
    assert abs(len(frames) - (30 * DURATION + 1)) <= 1
    assert frames.shape[1:] == (H, W, 3)
    assert frames.std() > 10  # not a blank picture
    assert sorted(f.name for f in run.iterdir()) == ["log.npz", "team.xml", "video.mp4"]


def test_quadrotor_shows_where_the_camera_projects_it(tmp_path, team_xml):
    """q1 in front of q2's chase camera changes the pixels at its projection, and only there."""
    fps, k = 10, 10
    present = hover_run(tmp_path, team_xml, "present", [1.5, 0.8, 1.0])
    away = hover_run(tmp_path, team_xml, "away", [-30.0, 0.0, 1.0])  # behind the camera
    with frame_renderer(present, "quad2", fps) as frames:
        frames.render_scene(k)
        q1_xy, q2_xy = frames.project(frames.data.xpos[frames.team.body_ids])
    np.testing.assert_allclose(q2_xy, [W / 2, H / 2], atol=1.0)  # the chase camera looks at q2
    assert 10 < q1_xy[0] < W - 10 and 10 < q1_xy[1] < H - 10
    with_q1 = read_video(render_run(present, camera="quad2", width=W, height=H, fps=fps, progress=False))[k]
    without = read_video(render_run(away, camera="quad2", width=W, height=H, fps=fps, progress=False))[k]
    assert np.abs(patch(with_q1, q1_xy) - patch(without, q1_xy)).mean() > 30
    assert np.abs(patch(with_q1, q2_xy) - patch(without, q2_xy)).mean() < 8


def test_faulty_rotor_disc_turns_red_from_the_fault_time(tmp_path, team_xml):
    fps, before, after = 10, 5, 15  # frames at 0.5 s and 1.5 s; the fault is at 1.0 s
    run = hover_run(tmp_path, team_xml, "fault", [2.0, -1.0, 1.0], fault=(0, 0, 0.1))
    frames = read_video(render_run(run, camera="quad1", width=W, height=H, fps=fps, progress=False))
    with frame_renderer(run, "quad1", fps) as renderer:
        renderer.render_scene(after)
        faulty_xy, healthy_xy = renderer.project(renderer.data.geom_xpos[renderer.team.rotor_geom_ids[0, [0, 2]]])

    def redness(frame, xy):
        r, g, b = patch(frame, xy)
        return r - max(g, b), r

    excess, red = redness(frames[after], faulty_xy)
    assert excess > 80 and red > 150
    assert redness(frames[before], faulty_xy)[0] < 30
    assert redness(frames[after], healthy_xy)[0] < 30


@pytest.mark.parametrize("failure", ["probe", "renderer"])
def test_broken_gl_raises_backend_error_and_writes_nothing(tmp_path, team_xml, monkeypatch, failure):
    run = hover_run(tmp_path, team_xml, "run", [1.0, 0.0, 1.0])
    if failure == "probe":  # neither EGL here nor OSMesa in a child works
        monkeypatch.setattr(video, "_probe_here", lambda: "simulated: no EGL display")
        monkeypatch.setattr(video, "_probe_child", lambda backend: f"simulated: no {backend}")
    else:  # the probe passes, then the real renderer cannot be created

        def broken_renderer(*args, **kwargs):
            raise RuntimeError("simulated: eglCreateContext failed")

        monkeypatch.setattr(video, "_probe_here", lambda: None)
        monkeypatch.setattr(mujoco, "Renderer", broken_renderer)
    with pytest.raises(RenderBackendError, match="simulated") as err:
        render_run(run, width=W, height=H, progress=False)
    assert "libegl1" in str(err.value) and "libosmesa6" in str(err.value)
    assert sorted(f.name for f in run.iterdir()) == ["log.npz", "team.xml"]


def test_failure_mid_video_keeps_the_old_file_and_leaves_no_partial_one(tmp_path, team_xml, monkeypatch):
    run = hover_run(tmp_path, team_xml, "run", [1.0, 0.0, 1.0])
    (run / "video.mp4").write_bytes(b"an earlier video")
    original = RunRenderer.render

    def failing_render(self, k):
        if k == 3:
            raise KeyboardInterrupt  # what a user's Ctrl-C looks like
        return original(self, k)

    monkeypatch.setattr(RunRenderer, "render", failing_render)
    with pytest.raises(KeyboardInterrupt):
        render_run(run, width=W, height=H, progress=False)
    assert (run / "video.mp4").read_bytes() == b"an earlier video"
    assert sorted(f.name for f in run.iterdir()) == ["log.npz", "team.xml", "video.mp4"]


def test_without_an_offscreen_backend_in_process_a_child_renders(tmp_path, team_xml, monkeypatch):
    """A process whose mujoco was imported with GLFW renders in a child with ``MUJOCO_GL=egl``."""
    run = hover_run(tmp_path, team_xml, "run", [1.0, 0.0, 1.0])
    monkeypatch.setattr(video, "active_backend", lambda: "glfw")
    out = render_run(run, out=tmp_path / "child.mp4", camera="wide", width=W, height=H, fps=10, progress=False)
    frames = read_video(out)
    assert frames.shape == (21, H, W, 3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(camera="top"), "follow.*wide.*quad"),
        (dict(camera="quad0"), "follow.*wide.*quad"),  # 1-based: there is no quadrotor 0
        (dict(width=321), "even"),
        (dict(width=3840, height=2160), "offscreen buffer"),
        (dict(fps=0), "fps"),
        (dict(quality="ultra"), "quality"),
    ],
)
def test_bad_arguments_are_value_errors_before_any_gl(tmp_path, team_xml, monkeypatch, kwargs, message):
    run = hover_run(tmp_path, team_xml, "run", [1.0, 0.0, 1.0])
    monkeypatch.setattr(video, "select_backend", lambda: pytest.fail("GL touched"))
    with pytest.raises(ValueError, match=message):
        render_run(run, progress=False, **{"width": W, "height": H, **kwargs})
    assert not (run / "video.mp4").exists()


def test_frame_times_cover_the_run_at_the_frame_rate():
    times = replay.frame_times(np.linspace(0.5, 2.5, 401), 30)
    assert len(times) == 61 and times[0] == 0.5 and times[-1] <= 2.5
    np.testing.assert_allclose(np.diff(times), 1 / 30)


def test_child_reports_a_gl_failure_with_its_own_exit_status(monkeypatch, capsys):
    def no_gl(**kwargs):
        raise RenderBackendError("simulated: no GL in the child")

    monkeypatch.setattr(render, "render_run", no_gl)
    assert render._child_main(["quadsim.output.render", "{}"]) == render.CHILD_BACKEND_ERROR
    assert "simulated: no GL in the child" in capsys.readouterr().err
