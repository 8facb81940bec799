"""Render a finished run (``RUN_DIR/team.xml`` + ``RUN_DIR/log.npz``) to an MP4, off-screen.

Rendering reads the log after the fact, so any run can be rendered (the paper plant's
included) and rendering never slows a simulation.  At each video frame time the logged
state is interpolated (linearly; rotor effectiveness is held from its last sample), written
into the team model's ``qpos`` and drawn, with markers (leader, desired slots, trails),
faulty rotor discs in red, and the simulation time and fault events burned into the frame.

On-screen names follow the paper: quadrotors ``q1 … qN`` and rotors ``1 … 4``; the
``quad{i}`` camera chases quadrotor i, 1-based like every index a user types (``quad1`` chases ``q1``).

GL: off-screen only (``MUJOCO_GL=egl`` by default, ``osmesa`` as a fallback rendered in a
child process; see :mod:`quadsim.output.video`).  Run as ``python -m quadsim.render ARGS_JSON``,
this module is that child.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from quadsim.output import video
from quadsim.output.figures import QUAD_RGB  # noqa: E402
from quadsim.output.video import RenderBackendError
from quadsim.progress import progress_over  # noqa: E402
from quadsim.sim.rotations import euler_to_quat  # noqa: E402
from quadsim.sim.team import Team, load_team_xml  # noqa: E402

__all__ = ["RenderBackendError", "RunLog", "RunRenderer", "render_run", "CAMERA_CHOICES", "QUALITIES"]

CAMERA_CHOICES = "'follow', 'wide' or 'quad{i}' with 1 <= i <= N (quad1 chases quadrotor 1)"
QUALITIES = ("fast", "high")
TRAIL_SECONDS = 2.0
TRAIL_POINTS = 21  # opaque capsules between them: translucent ones cost a third of the frame rate on llvmpipe
FAULT_RGBA = np.array([0.9, 0.05, 0.05, 1.0], dtype=np.float32)
#: Fault events listed on a frame; more are summed up in one line.
MAX_FAULT_LINES = 4
#: Teams up to this size label every quadrotor; larger ones only the faulty ones.
MAX_LABELLED = 12
LEADER_RGBA = np.array([0.05, 0.05, 0.05, 0.45])
SLOT_ALPHA = 0.35
PALETTE = QUAD_RGB  # one colour per quadrotor, the figures' (red is kept for faulty rotors)
LOOKAT_TAU_S = 0.3  # smoothing time constants of the follow and chase cameras
DISTANCE_TAU_S = 1.0
FIT_MARGIN = 1.1  # a fitted camera leaves this much room around what it shows
MIN_FOLLOW_DISTANCE = 1.5  # [m]
CHASE_DISTANCE = 4.0  # [airframe radii]
CHASE_ELEVATION = -25.0  # [deg] steep enough for the floor to fill the frame
MARKER_DISTANCE = 5.0  # markers keep their size up to this camera distance [m], then grow
SLOT_RADIUS, LEADER_RADIUS, TRAIL_RADIUS = 0.06, 0.05, 0.008  # [m] at MARKER_DISTANCE
FAR_PLANE_MIN = 100.0  # [m] far enough for the floor to reach the top of most views
CHILD_BACKEND_ERROR = 4  # exit status of a child render whose GL failed
LOG_ARRAYS = ("t", "p", "euler", "p_ref", "leader", "effectiveness")


@dataclass(frozen=True)
class RunLog:
    """The logged arrays rendering reads (T samples, N quadrotors).

    Attributes
    ----------
    t : (T,) sample times [s], increasing
    p : (T, N, 3) positions [m]
    euler : (T, N, 3) ZYX Euler angles [rad]
    p_ref : (T, N, 3) desired slots (leader position plus offset) [m]
    leader : (T, 3) virtual leader position [m]
    effectiveness : (T, N, 4) rotor effectiveness in (0, 1], 1 = healthy
    """

    t: np.ndarray
    p: np.ndarray
    euler: np.ndarray
    p_ref: np.ndarray
    leader: np.ndarray
    effectiveness: np.ndarray

    @classmethod
    def load(cls, path: str | Path, n_quads: int) -> "RunLog":
        """Read and check ``log.npz`` against a team of ``n_quads``.

        Raises
        ------
        ValueError
            When an array is missing or has the wrong shape, or ``t`` does not increase.
        """
        with np.load(path) as npz:
            missing = [name for name in LOG_ARRAYS if name not in npz]
            if missing:
                raise ValueError(f"{path}: missing arrays {missing}")
            arrays = {name: np.asarray(npz[name], dtype=float) for name in LOG_ARRAYS}
        n_samples = arrays["t"].shape[0]
        expected = {
            "t": (n_samples,),
            "p": (n_samples, n_quads, 3),
            "euler": (n_samples, n_quads, 3),
            "p_ref": (n_samples, n_quads, 3),
            "leader": (n_samples, 6),
            "effectiveness": (n_samples, n_quads, 4),
        }
        for name, shape in expected.items():
            if arrays[name].shape != shape:
                raise ValueError(f"{path}: '{name}' has shape {arrays[name].shape}, expected {shape}")
        if n_samples < 2 or np.any(np.diff(arrays["t"]) <= 0):
            raise ValueError(f"{path}: 't' must hold at least 2 increasing sample times")
        arrays["leader"] = arrays["leader"][:, :3]
        return cls(**arrays)


def frame_times(t: np.ndarray, fps: float) -> np.ndarray:
    """Video frame times ``t0, t0 + 1/fps, …, ≤ t_end``: ``floor(duration·fps) + 1`` frames."""
    n_frames = math.floor((t[-1] - t[0]) * fps + 1e-9) + 1
    return t[0] + np.arange(n_frames) / fps


def interpolate(t: np.ndarray, x: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Samples ``x`` (T, …) taken at ``t``, linearly interpolated at ``times``, clamped to the ends."""
    i = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    w = np.clip((times - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0).reshape(-1, *([1] * (x.ndim - 1)))
    return x[i] * (1.0 - w) + x[i + 1] * w


def hold(t: np.ndarray, x: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Samples ``x`` (T, …) taken at ``t``, held from the last sample at or before ``times``."""
    return x[np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)]


def smooth(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """Zero-lag smoothing along axis 0: a first-order filter run forward, then backward."""
    a = 1.0 - math.exp(-dt / tau)
    y = np.array(x, dtype=float)
    for k in range(1, len(y)):
        y[k] = y[k - 1] + a * (y[k] - y[k - 1])
    for k in range(len(y) - 2, -1, -1):
        y[k] = y[k + 1] + a * (y[k] - y[k + 1])
    return y


@dataclass(frozen=True)
class CameraPath:
    """A free camera per video frame: ``lookat`` (F, 3) [m], ``distance``, ``azimuth``, ``elevation`` (F,) [m, deg]."""

    lookat: np.ndarray
    distance: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray


def chase_index(camera: str, n_quads: int) -> int | None:
    """Quadrotor index of a ``quad{i}`` camera, None for ``follow`` and ``wide``.

    Raises
    ------
    ValueError
        For any other name, naming the allowed values.
    """
    match = re.fullmatch(r"quad(\d+)", camera)
    if match and 1 <= int(match.group(1)) <= n_quads:  # 1-based, as everywhere a user types an index
        return int(match.group(1)) - 1
    if camera in ("follow", "wide"):
        return None
    raise ValueError(f"unknown camera {camera!r}: expected {CAMERA_CHOICES} (N = {n_quads})")


def airframe_radius(team: Team) -> float:
    """Radius [m] of a sphere around quadrotor 0's visible geoms, centred at its body origin."""
    model = team.model
    geoms = np.flatnonzero((model.body_rootid[model.geom_bodyid] == team.body_ids[0]) & (model.geom_group < 3))
    return float(np.max(np.linalg.norm(model.geom_pos[geoms], axis=1) + model.geom_rbound[geoms]))


def _view_basis(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, up, forward) unit vectors of a free camera looking along ``azimuth``, ``elevation`` [deg]."""
    az, el = math.radians(azimuth), math.radians(elevation)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    right = np.array([math.sin(az), -math.cos(az), 0.0])
    return right, np.cross(right, forward), forward


def fit_distance(offsets: np.ndarray, azimuth: float, elevation: float, fovy_deg: float, aspect: float, radius: float) -> np.ndarray:
    """Camera distance that keeps every point in view, with ``FIT_MARGIN``.

    Parameters
    ----------
    offsets : (..., M, 3) points relative to the camera's lookat [m]
    azimuth, elevation : view direction [deg]
    fovy_deg : vertical field of view [deg]
    aspect : width / height of the frame
    radius : each point stands for a ball of this radius [m]

    Returns
    -------
    np.ndarray
        (...) the smallest distance at which all M balls project inside the frame, times ``FIT_MARGIN``.
    """
    right, up, forward = _view_basis(azimuth, elevation)
    tan_v = math.tan(math.radians(fovy_deg) / 2.0)
    lateral = np.maximum((np.abs(offsets @ right) + radius) / (aspect * tan_v), (np.abs(offsets @ up) + radius) / tan_v)
    return FIT_MARGIN * np.max(lateral - offsets @ forward + radius, axis=-1)


def _arena_view(model: mujoco.MjModel) -> tuple[float, float]:
    """(azimuth, elevation) [deg] the arena's fixed ``wide`` camera looks along (else the model's default)."""
    try:
        camera = model.camera("wide")
    except KeyError:
        return float(model.vis.global_.azimuth), float(model.vis.global_.elevation)
    forward = -model.cam_mat0[camera.id].reshape(3, 3)[:, 2]
    return math.degrees(math.atan2(forward[1], forward[0])), math.degrees(math.asin(forward[2]))


def camera_path(camera: str, team: Team, dt: float, aspect: float, p: np.ndarray, yaw: np.ndarray, marks: np.ndarray) -> CameraPath:
    """The free camera of every frame for ``follow``, ``wide`` or ``quad{i}``.

    Parameters
    ----------
    camera : camera name (see :func:`chase_index`)
    team : the team (its model gives the field of view, the airframe its size)
    dt : time between frames [s]
    aspect : width / height of the frame
    p : (F, N, 3) quadrotor positions at the frames
    yaw : (F, N) unwrapped yaw angles at the frames [rad]
    marks : (F, M, 3) every other point to keep in view (slots, leader)
    """
    n_frames = len(p)
    fovy = float(team.model.vis.global_.fovy)
    radius = airframe_radius(team)
    i = chase_index(camera, team.n_quads)
    if i is not None:
        return CameraPath(
            lookat=p[:, i],
            distance=np.full(n_frames, CHASE_DISTANCE * radius),
            azimuth=np.degrees(smooth(yaw[:, i], dt, LOOKAT_TAU_S)),
            elevation=np.full(n_frames, CHASE_ELEVATION),
        )
    points = np.concatenate([p, marks], axis=1)
    if camera == "wide":
        # the arena's fixed view direction, following the team and framing all of it (quadrotors,
        # slots, leader) at every frame: a formation flying 30 m stays a team in the frame, not dots
        azimuth, elevation = _arena_view(team.model)
        centre = (points.min(axis=1) + points.max(axis=1)) / 2.0
        lookat = smooth(centre, dt, LOOKAT_TAU_S)
        fitted = fit_distance(points - lookat[:, None], azimuth, elevation, fovy, aspect, radius)
        distance = np.maximum(smooth(fitted, dt, DISTANCE_TAU_S), MIN_FOLLOW_DISTANCE)
    else:
        azimuth, elevation = float(team.model.vis.global_.azimuth), float(team.model.vis.global_.elevation)
        lookat = smooth(p.mean(axis=1), dt, LOOKAT_TAU_S)
        fitted = fit_distance(points - lookat[:, None], azimuth, elevation, fovy, aspect, radius)
        distance = np.maximum(smooth(fitted, dt, DISTANCE_TAU_S), MIN_FOLLOW_DISTANCE)
    return CameraPath(lookat, distance, np.full(n_frames, azimuth), np.full(n_frames, elevation))


def fault_onsets(t: np.ndarray, effectiveness: np.ndarray) -> list[tuple[float, int, int]]:
    """``(time, quad, rotor)`` of every rotor's first effectiveness below 1, in time order (0-based)."""
    faulty = effectiveness < 1.0
    first = faulty.argmax(axis=0)
    return sorted((float(t[first[i, k]]), int(i), int(k)) for i, k in zip(*np.nonzero(faulty.any(axis=0))))


def _check_size(model: mujoco.MjModel, width: int, height: int) -> None:
    """Even (H.264 yuv420p) and within the model's offscreen buffer, or ValueError."""
    if width <= 0 or height <= 0 or width % 2 or height % 2:
        raise ValueError(f"width and height must be positive even numbers (H.264, yuv420p), got {width}×{height}")
    buffer = (model.vis.global_.offwidth, model.vis.global_.offheight)
    if width > buffer[0] or height > buffer[1]:
        raise ValueError(
            f"{width}×{height} exceeds the model's offscreen buffer {buffer[0]}×{buffer[1]} "
            "(<visual><global offwidth=.. offheight=../> in models/arena.xml)"
        )


def _load_font(size: int) -> tuple[ImageFont.ImageFont | ImageFont.FreeTypeFont, str]:
    """DejaVu Sans Bold with a real arrow where installed, else Pillow's own font and '->'."""
    try:
        return ImageFont.truetype("DejaVuSans-Bold.ttf", size), "→"
    except OSError:
        return ImageFont.load_default(size), "->"


class _Overlay:
    """Text burned into frames with Pillow (mujoco.Renderer draws no text): white with a black outline."""

    def __init__(self, height: int):
        self.size = max(12, round(height / 30))
        self.font, self.arrow = _load_font(self.size)

    def draw(self, pixels: np.ndarray, lines: list[tuple], labels: list[tuple]) -> np.ndarray:
        """``pixels`` with ``lines`` (text, colour) top left and ``labels`` (text, pixel x y, colour) beside points."""
        image = Image.fromarray(pixels)
        draw = ImageDraw.Draw(image)
        style = dict(font=self.font, stroke_width=max(1, self.size // 8), stroke_fill=(0, 0, 0))
        margin = self.size // 2
        for j, (text, fill) in enumerate(lines):
            draw.text((margin, margin + j * round(1.3 * self.size)), text, fill=fill, **style)
        for text, (x, y), fill in labels:
            draw.text((x + self.size // 2, y - self.size // 2), text, fill=fill, anchor="lb", **style)
        return np.asarray(image)


class RunRenderer:
    """The frames of one run's video: interpolated state → qpos → scene + markers → pixels + text.

    Use as a context manager (it holds a GL context, in this process: its ``mujoco`` must
    have been imported with an off-screen ``MUJOCO_GL``); ``render(k)`` draws frame ``k``.
    Setting it up changes the team model in memory: rotor disc colours per frame and, for
    ``quality="fast"``, no multisampling; the far clipping plane grows to fit the camera.

    Parameters
    ----------
    team : the team the run flew (``load_team_xml(RUN_DIR/'team.xml')``)
    log : its log
    camera : ``follow`` (tracks the team centroid, zoom fitted to its spread, smoothed),
        ``wide`` (the arena camera's view direction, fitted to everything the whole run visits)
        or ``quad{i}`` (chase camera behind quadrotor i, 0-based)
    width, height : frame size [pixels], even, within the model's offscreen buffer
    fps : video frame rate [frames/s]
    quality : ``fast`` (no shadows, reflections or multisampling: several times faster on
        a software renderer) or ``high`` (the model's own visual settings)

    Raises
    ------
    ValueError
        For an unknown camera or quality, a non-positive fps, or a bad frame size.
    RenderBackendError
        On entering, when this process has no working off-screen GL.
    """

    def __init__(
        self,
        team: Team,
        log: RunLog,
        camera: str = "follow",
        width: int = 640,
        height: int = 480,
        fps: float = 30.0,
        quality: str = "fast",
    ):
        if quality not in QUALITIES:
            raise ValueError(f"unknown quality {quality!r}: expected one of {QUALITIES}")
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        chase_index(camera, team.n_quads)
        _check_size(team.model, width, height)
        self.team, self.log, self.width, self.height, self.quality = team, log, width, height, quality
        self.times = frame_times(log.t, fps)
        self._p = interpolate(log.t, log.p, self.times)
        euler = interpolate(log.t, np.unwrap(log.euler, axis=0), self.times)
        self._quat = euler_to_quat(euler)
        self._p_ref = interpolate(log.t, log.p_ref, self.times)
        self._leader = interpolate(log.t, log.leader, self.times)
        self._effectiveness = hold(log.t, log.effectiveness, self.times)
        self._onsets = fault_onsets(log.t, log.effectiveness)
        marks = np.concatenate([self._p_ref, self._leader[:, None]], axis=1)
        self.cameras = camera_path(camera, team, 1.0 / fps, width / height, self._p, euler[..., 2], marks)
        self._colours = PALETTE[np.arange(team.n_quads) % len(PALETTE)]
        self._healthy_rgba = team.model.geom_rgba[team.rotor_geom_ids].copy()
        self._data = mujoco.MjData(team.model)
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0  # sites are for physics, not for the eye
        self._overlay = _Overlay(height)
        self._renderer: mujoco.Renderer | None = None

    def __len__(self) -> int:
        return len(self.times)

    @property
    def n_markers(self) -> int:
        """User geoms added per frame: one slot per quadrotor, the leader, the trail segments."""
        return self.team.n_quads * TRAIL_POINTS + 1

    @property
    def data(self) -> mujoco.MjData:
        """The ``MjData`` of the last frame drawn (after ``mj_forward``)."""
        return self._data

    def __enter__(self) -> "RunRenderer":
        video.check_offscreen()
        model = self.team.model
        self._grow_far_plane()
        if self.quality == "fast":
            model.vis.quality.offsamples = 0
        try:
            self._renderer = mujoco.Renderer(model, self.height, self.width, max_geom=max(10_000, model.ngeom + self.n_markers))
        except Exception as err:  # a GL stack that fails here fails for every frame
            raise RenderBackendError(video.backend_error_message({video.active_backend(): f"{type(err).__name__}: {err}"})) from err
        if self.quality == "fast":
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return self

    def __exit__(self, *exc) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def _grow_far_plane(self) -> None:
        """Push the far clipping plane (a multiple of the model's extent) past what the camera sees."""
        model = self.team.model
        extent = np.ptp(np.concatenate([self._p, self._p_ref]).reshape(-1, 3), axis=0).max()
        reach = self.cameras.distance.max() + extent
        model.vis.map.zfar = max(model.vis.map.zfar, max(4.0 * reach, FAR_PLANE_MIN) / model.stat.extent)

    def _pose(self, k: int) -> None:
        """Frame ``k``'s state into ``qpos``, rotor colours from its effectiveness, then ``mj_forward``."""
        model, qpos = self.team.model, self.team.qpos_index
        self._data.qpos[qpos[:, :3]] = self._p[k]
        self._data.qpos[qpos[:, 3:]] = self._quat[k]
        faulty = self._effectiveness[k] < 1.0
        model.geom_rgba[self.team.rotor_geom_ids] = np.where(faulty[..., None], FAULT_RGBA, self._healthy_rgba)
        mujoco.mj_forward(model, self._data)

    def _aim(self, k: int) -> None:
        """Frame ``k``'s free camera."""
        self._camera.lookat[:] = self.cameras.lookat[k]
        self._camera.distance = self.cameras.distance[k]
        self._camera.azimuth = self.cameras.azimuth[k]
        self._camera.elevation = self.cameras.elevation[k]

    def _add_geom(self, kind: int, size: np.ndarray, pos: np.ndarray, rgba: np.ndarray) -> mujoco.MjvGeom:
        """Append a user geom to the scene (raises when the scene is full)."""
        scene = self._renderer.scene
        if scene.ngeom >= scene.maxgeom:
            raise RuntimeError(f"scene full: {scene.maxgeom} geoms")
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, kind, size, pos, np.eye(3).ravel(), rgba)
        scene.ngeom += 1
        return geom

    def _add_markers(self, k: int) -> None:
        """Frame ``k``'s leader, desired slots and trails (last ``TRAIL_SECONDS``) as user geoms."""
        scale = max(1.0, self.cameras.distance[k] / MARKER_DISTANCE)
        sphere = mujoco.mjtGeom.mjGEOM_SPHERE
        self._add_geom(sphere, np.full(3, LEADER_RADIUS * scale), self._leader[k], LEADER_RGBA)
        for p_ref, colour in zip(self._p_ref[k], self._colours):
            self._add_geom(sphere, np.full(3, SLOT_RADIUS * scale), p_ref, np.append(colour, SLOT_ALPHA))
        times = self.times[k] - np.linspace(TRAIL_SECONDS, 0.0, TRAIL_POINTS)
        trail = interpolate(self.log.t, self.log.p, times[times >= self.log.t[0]])
        for i, colour in enumerate(self._colours):
            for a, b in zip(trail[:-1, i], trail[1:, i]):
                geom = self._add_geom(sphere, np.zeros(3), a, np.append(colour, 1.0))
                mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, TRAIL_RADIUS * scale, a, b)
        # altitude cue: a thin line from each quadrotor down to the floor, and its foot
        for p, colour in zip(self._p[k], self._colours):
            foot = np.array([p[0], p[1], 0.0])
            if p[2] > 0.05:
                geom = self._add_geom(sphere, np.zeros(3), foot, np.append(colour, 0.5))
                mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.4 * TRAIL_RADIUS * scale, foot, p)
            self._add_geom(mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([2.5 * SLOT_RADIUS * scale, 0.002, 0]), foot, np.append(colour, 0.5))

    def render_scene(self, k: int) -> np.ndarray:
        """Frame ``k`` without text: (height, width, 3) uint8."""
        if self._renderer is None:
            raise RuntimeError("RunRenderer.render_scene needs an open renderer: use it in a `with` block")
        self._pose(k)
        self._aim(k)
        self._renderer.update_scene(self._data, self._camera, self._option)
        self._add_markers(k)
        return self._renderer.render()

    def render(self, k: int) -> np.ndarray:
        """Frame ``k`` with the time, fault events and quadrotor labels: (height, width, 3) uint8."""
        pixels = self.render_scene(k)
        lines = [(f"t = {self.times[k]:.2f} s", (255, 255, 255))]
        active = [(i, j) for _, i, j in self._onsets if self._effectiveness[k, i, j] < 1.0]
        for i, j in active[:MAX_FAULT_LINES]:
            percent = 100.0 * self._effectiveness[k, i, j]
            lines.append((f"FAULT q{i + 1} rotor {j + 1} {self._overlay.arrow} {percent:.0f} %", (255, 90, 90)))
        if len(active) > MAX_FAULT_LINES:
            lines.append((f"... and {len(active) - MAX_FAULT_LINES} more faulty rotors (red)", (255, 90, 90)))
        xy = self.project(self._p[k])
        # a large team labels only its faulty quadrotors: a hundred names would hide the grid
        named = range(self.team.n_quads) if self.team.n_quads <= MAX_LABELLED else sorted({i for i, _ in active})
        labels = [(f"q{i + 1}", xy[i], tuple(int(c) for c in 255 * self._colours[i])) for i in named if np.all(np.isfinite(xy[i]))]
        leader = self.project(self._leader[k][None])[0]
        if np.all(np.isfinite(leader)):
            labels.append(("leader", leader, (230, 230, 230)))
        if self.team.n_quads <= 6:  # the altitude, in numbers, where it fits
            lines.append((" ".join(f"q{i + 1} z={z:.1f} m" for i, z in enumerate(self._p[k][:, 2])), (200, 200, 200)))
        lines.append(("light spheres: slots, dark: leader", (170, 170, 170)))
        return self._overlay.draw(pixels, lines, labels)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (x right, y down) of world ``points`` (…, 3) in the last frame drawn.

        Points behind the camera or outside the frame come out as NaN.
        """
        scene = self._renderer.scene
        camera = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])  # mono: between the two eyes
        forward, up = np.asarray(camera.forward, float), np.asarray(camera.up, float)
        right = np.cross(forward, up)
        v = np.asarray(points, float) - np.asarray(camera.pos, float)
        depth = v @ forward
        near = camera.frustum_near
        half_height = (camera.frustum_top - camera.frustum_bottom) / 2.0
        half_width = camera.frustum_width or half_height * self.width / self.height
        with np.errstate(divide="ignore", invalid="ignore"):
            x = (near * (v @ right) / depth - camera.frustum_center) / half_width
            y = (near * (v @ up) / depth - (camera.frustum_top + camera.frustum_bottom) / 2.0) / half_height
        xy = np.stack([(x + 1.0) / 2.0 * self.width, (1.0 - y) / 2.0 * self.height], axis=-1)
        visible = (depth > near) & (np.abs(x) <= 1.0) & (np.abs(y) <= 1.0)
        return np.where(visible[..., None], xy, np.nan)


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
