"""The free camera of every video frame: ``follow`` (the team's centroid, zoom fitted to its
spread), ``wide`` (the arena camera's view direction, fitted to everything) or ``quad{i}``
(a chase camera behind quadrotor i, 1-based like every index a user types), smoothed in time.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import mujoco
import numpy as np

from quadsim.sim.team import Team

CAMERA_CHOICES = "'follow', 'wide' or 'quad{i}' with 1 <= i <= N (quad1 chases quadrotor 1)"
LOOKAT_TAU_S = 0.3  # smoothing time constants of the follow and chase cameras
DISTANCE_TAU_S = 1.0
FIT_MARGIN = 1.1  # a fitted camera leaves this much room around what it shows
MIN_FOLLOW_DISTANCE = 1.5  # [m]
CHASE_DISTANCE = 4.0  # [airframe radii]
CHASE_ELEVATION = -25.0  # [deg] steep enough for the floor to fill the frame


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
