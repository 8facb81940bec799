"""Render a finished run (``RUN_DIR/team.xml`` + ``RUN_DIR/log.npz``) to an MP4, off-screen.

Rendering reads the log after the fact, so any run can be rendered (the paper plant's
included) and rendering never slows a simulation.  The frames are
:class:`quadsim.output.frames.RunRenderer`'s; the camera :mod:`quadsim.output.camera`'s.

GL: off-screen only (``MUJOCO_GL=egl`` by default, ``osmesa`` as a fallback rendered in a
child process; see :mod:`quadsim.output.video`).  Run as
``python -m quadsim.output.render ARGS_JSON``, this module is that child.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from quadsim.output import video
from quadsim.output.frames import RunRenderer
from quadsim.output.replay import RunLog
from quadsim.output.video import RenderBackendError
from quadsim.progress import progress_over
from quadsim.sim.team import load_team_xml

CHILD_BACKEND_ERROR = 4  # exit status of a child render whose GL failed


def render_run(
    run_dir: str | Path,
    out: str | Path | None = None,
    camera: str = "follow",
    width: int = 640,
    height: int = 480,
    fps: float = 30.0,
    progress: bool = True,
    quality: str = "fast",
) -> Path:
    """Render a finished run from its log to an H.264 MP4.

    Parameters
    ----------
    run_dir : directory holding ``team.xml`` and ``log.npz``
    out : MP4 path; default ``run_dir/video.mp4``.  Written whole or not at all.
    camera : ``follow``, ``wide`` or ``quad{i}`` (see :class:`RunRenderer`)
    width, height : frame size [pixels], even, within the model's offscreen buffer
    fps : video frame rate; ``floor(duration·fps) + 1`` frames
    progress : show a tqdm progress bar on stderr
    quality : ``fast`` or ``high`` (see :class:`RunRenderer`)

    Returns
    -------
    Path
        The MP4 written.

    Raises
    ------
    ValueError
        For a bad camera, quality, fps, frame size or log.
    RenderBackendError
        When no off-screen GL backend works (nothing is written).
    """
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "video.mp4"
    team = load_team_xml(run_dir / "team.xml")
    frames = RunRenderer(team, RunLog.load(run_dir / "log.npz", team.n_quads), camera, width, height, fps, quality)
    backend = video.select_backend()
    if backend != video.active_backend():
        args = dict(camera=camera, width=width, height=height, fps=fps, progress=progress, quality=quality)
        return _render_in_child(backend, {"run_dir": str(run_dir), "out": str(out), **args})
    with frames, video.atomic_video_writer(out, (height, width), fps) as writer:
        for k in progress_over(range(len(frames)), f"render {out.name}", "frame", progress):
            writer.add_image(frames.render(k))
    return out


def _render_in_child(backend: str, kwargs: dict) -> Path:
    """``render_run(**kwargs)`` in a child Python process whose GL backend is ``backend``."""
    proc = subprocess.run([sys.executable, "-m", "quadsim.output.render", json.dumps(kwargs)], env=video.backend_env(backend))
    failure = f"rendering with MUJOCO_GL={backend} in a child process failed (its error is printed above)"
    if proc.returncode == CHILD_BACKEND_ERROR:
        raise RenderBackendError(failure)
    if proc.returncode:
        raise RuntimeError(f"{failure}: exit code {proc.returncode}")
    return Path(kwargs["out"])


def _child_main(argv: list[str]) -> int:
    """Entry point of the child: ``render_run(**json.loads(argv[1]))``, ``CHILD_BACKEND_ERROR`` on a GL failure."""
    try:
        render_run(**json.loads(argv[1]))
    except RenderBackendError as err:
        print(f"error: {err}", file=sys.stderr)
        return CHILD_BACKEND_ERROR
    return 0


if __name__ == "__main__":
    sys.exit(_child_main(sys.argv))
