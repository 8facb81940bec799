"""Off-screen OpenGL backend selection and all-or-nothing MP4 writing.

Rendering is off-screen only: never a window, never a display.  Importing this module
sets nothing: the command line sets ``MUJOCO_GL=egl`` on Linux before it imports MuJoCo,
and only for the commands that render (Mesa's EGL also works on machines without a
GPU); ``osmesa`` is the fallback.

The ``mujoco`` package binds its GL backend once, at its first import, and PyOpenGL
binds its platform likewise, so a process cannot switch from EGL to OSMesa after the
fact.  :func:`select_backend` therefore probes by really creating a small renderer:
first in this process (when its backend is an off-screen one), then each other
off-screen backend in a child Python process with ``MUJOCO_GL`` and
``PYOPENGL_PLATFORM`` set to it.  A caller that gets a backend other than
:func:`active_backend` renders in such a child (``quadsim.output.render`` does).  Choosing
``MUJOCO_GL=osmesa`` up front makes OSMesa the in-process backend and skips the child.
"""

from __future__ import annotations

import contextlib  # noqa: E402
import os
import subprocess  # noqa: E402
import sys  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from pathlib import Path  # noqa: E402

import imageio_ffmpeg  # noqa: E402
import mediapy  # noqa: E402
import mujoco  # noqa: E402

from quadsim.atomic import atomic_path  # noqa: E402

OFFSCREEN_BACKENDS = ("egl", "osmesa")
INSTALL_HINT = (
    "install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) "
    "or OSMesa (Debian/Ubuntu: apt-get install libosmesa6; used by itself when EGL fails)"
)
X264_CRF = 20  # constant quality (lower: better, bigger)
X264_ARGS = "-preset veryfast"  # about twice the speed of x264's default preset here
_PROBE_XML = "<mujoco/>"
_PROBE_SCRIPT = f"import mujoco\nr = mujoco.Renderer(mujoco.MjModel.from_xml_string({_PROBE_XML!r}), 16, 16)\nr.render()\nr.close()\n"
_PROBE_TIMEOUT_S = 120


class RenderBackendError(RuntimeError):
    """No off-screen OpenGL backend works here, so nothing can be rendered."""


def active_backend() -> str:
    """The GL backend the ``mujoco`` package of this process was imported with.

    Returns
    -------
    str
        ``"egl"``, ``"osmesa"``, ``"glfw"``, … (the module its ``GLContext`` comes from);
        a backend whose import failed reports the name of MuJoCo's placeholder module.
    """
    context = getattr(mujoco, "GLContext", None)
    return getattr(context, "__module__", "none").rsplit(".", 1)[-1]


def check_offscreen() -> None:
    """Refuse a non-off-screen backend in this process (GLFW would open a window or need a display).

    Raises
    ------
    RenderBackendError
        When this process's ``mujoco`` was imported without ``MUJOCO_GL=egl`` or ``osmesa``.
    """
    active = active_backend()
    if active not in OFFSCREEN_BACKENDS:
        raise RenderBackendError(
            f"this process's mujoco was imported with GL backend {active!r}, not an off-screen one: set "
            "MUJOCO_GL=egl (or osmesa) before anything imports mujoco, or use quadsim.output.render.render_run, "
            "which then renders in a child process"
        )


def backend_env(backend: str) -> dict[str, str]:
    """The environment of a child process that renders with ``backend``."""
    return {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}


def _probe_here() -> str | None:
    """Create and use a 16×16 renderer in this process; the error text, or None if it works."""
    try:
        with mujoco.Renderer(mujoco.MjModel.from_xml_string(_PROBE_XML), 16, 16) as renderer:
            renderer.render()
    except Exception as err:  # any failure of the GL stack means "does not work"
        return f"{type(err).__name__}: {err}"
    return None


def _probe_child(backend: str) -> str | None:
    """Create and use a 16×16 renderer in a child with ``MUJOCO_GL=backend``; error text or None."""
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE_SCRIPT],
            env=backend_env(backend),
            capture_output=True,
            text=True,
            timeout=_PROBE_TIMEOUT_S,
        )
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"{type(err).__name__}: {err}"
    if proc.returncode == 0:
        return None
    lines = proc.stderr.strip().splitlines()
    return lines[-1] if lines else f"exit code {proc.returncode}"


def select_backend() -> str:
    """The off-screen GL backend to render with, found by creating a small renderer.

    Returns
    -------
    str
        :func:`active_backend` when it is off-screen and works in this process;
        otherwise the first of ``OFFSCREEN_BACKENDS`` that works in a child process
        (render in a child with :func:`backend_env` of it).

    Raises
    ------
    RenderBackendError
        When no off-screen backend works; the message says what to install.
    """
    errors = {}
    active = active_backend()
    if active in OFFSCREEN_BACKENDS:
        error = _probe_here()
        if error is None:
            return active
        errors[active] = error
    for backend in OFFSCREEN_BACKENDS:
        if backend not in errors:
            error = _probe_child(backend)
            if error is None:
                return backend
            errors[backend] = error
    raise RenderBackendError(backend_error_message(errors))


def backend_error_message(errors: dict[str, str]) -> str:
    """The one message of a :class:`RenderBackendError`: what failed and what to install."""
    tried = "; ".join(f"MUJOCO_GL={name}: {error}" for name, error in errors.items())
    return f"no off-screen OpenGL backend works ({tried}). To render videos, {INSTALL_HINT}."


@contextlib.contextmanager
def atomic_video_writer(out: str | Path, shape: tuple[int, int], fps: float) -> Iterator[mediapy.VideoWriter]:
    """An H.264/yuv420p MP4 writer whose file appears whole at ``out`` or not at all.

    Frames stream to ffmpeg (the one imageio-ffmpeg ships; x264 at ``X264_CRF`` with
    ``X264_ARGS``) into a temporary file beside ``out`` (:func:`quadsim.atomic.atomic_path`),
    which replaces ``out`` when the block ends without error and is deleted otherwise
    (Ctrl-C included); an earlier file at ``out`` survives a failure untouched.

    Parameters
    ----------
    out : path of the MP4 file (its directory is created if missing)
    shape : (height, width) of every frame, both even
    fps : frame rate of the video

    Yields
    ------
    mediapy.VideoWriter
        Call ``add_image(frame)`` with ``(height, width, 3)`` uint8 frames.
    """
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    with (
        atomic_path(out, suffix=".mp4") as tmp,
        mediapy.VideoWriter(
            tmp, shape=shape, fps=fps, codec="h264", encoded_format="yuv420p", crf=X264_CRF, ffmpeg_args=X264_ARGS
        ) as writer,
    ):
        yield writer
