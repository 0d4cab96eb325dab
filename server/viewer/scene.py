"""The 3D scene: ground, obstacles at true size, arena, drones as one batched mesh, wakes,
neighbour links, the migration arrow and the selected drone.

Only the frame loop's thread writes to these handles (one writer). Positions arrive in NED and
are converted here, once, with ``frames.ned_to_viewer``.

"Follow the swarm" (:class:`FollowCamera`, on by default) frames the whole swarm in each
browser from behind and above, smoothly, swinging round the swarm or looking down more
steeply where a trunk would stand between the camera and the swarm (:func:`sight_blocked`,
:func:`clear_view`); a browser whose user moves the camera keeps it until Follow is ticked
again. The framing itself is a pure function (:func:`follow_pose`).

Two swarms side by side (``sim.compare``) stand in two lanes: the scene draws the second
swarm's copy of the ground, obstacles and course :func:`~sim.lanes.lane_offset` east.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
import viser

import server.viewer.meshes as meshes
from server.viewer.colours import (
    ColourMode,
    agent_colours,
    algorithm_colour,
    drone_colours,
    group_colours,
)
from server.viewer.controls import option_word
from server.viewer.frames import heading_quaternions, ned_quaternion_to_viewer, ned_to_viewer
from server.viewer.rates import PRESENTER, StreamRates
from server.viewer.source import Frame
from server.viewer.trails import TrailBuffer
from sim.config import Config
from sim.course import Loop, course_direction, course_loop
from sim.lanes import east_of, lane_offset, world_in_lane
from sim.world import World

FloatArray = npt.NDArray[np.float64]

OBSTACLE_COLOUR = (150, 160, 175)
LINK_COLOUR = (120, 120, 120)
TRAIL_WALL_PERIOD = PRESENTER.trail_period
"""Shortest wall time between two wake updates sent to the presenter's browsers [s]."""
DEFAULT_FAR = 1000.0
"""viser's far clipping distance of the camera [m], enough for swarm scenes."""
COURSE_COLOUR = (60, 170, 90)

FOLLOW_PITCH = math.radians(32.0)
"""How far below the horizon the following camera looks [rad]: from behind and above, with the
ground and the trees ahead in view."""
FOLLOW_MARGIN = 0.2
"""Share of each half of the viewport kept free between the outermost drone and the edge."""
FOLLOW_MIN_DISTANCE = 100.0
"""Closest the following camera comes to the swarm's centroid [m], so that a tight swarm is
still seen among its trees."""
FOLLOW_HEADING_TAU = 4.0
"""Time constant [s of wall time] with which the camera swings round behind a turning swarm."""
FOLLOW_ZOOM_IN_TAU = 3.0
"""Time constant [s of wall time] of zooming in as the swarm contracts (zooming out is
immediate, so that no drone ever leaves the view)."""
FOLLOW_MAX_PITCH = math.radians(80.0)
"""Steepest the following camera looks down [rad] to see past the trunks (nearly from above,
where the tree tops hide nothing)."""
FOLLOW_PITCH_STEP = math.radians(4.0)
"""Steps [rad] in which steeper views are tried for a clear line of sight."""
FOLLOW_MAX_YAW = math.radians(40.0)
"""Farthest the following camera swings round the swarm [rad], either way from behind it, to
see past the trunks."""
FOLLOW_YAW_STEP = math.radians(10.0)
"""Steps [rad] in which views swung round the swarm are tried for a clear line of sight."""
FOLLOW_PITCH_RATE = math.radians(20.0)
"""Fastest the camera rises toward a clear view [rad per s of wall time]."""
FOLLOW_YAW_RATE = math.radians(15.0)
"""Fastest the camera swings round the swarm toward a clear view [rad per s of wall time]."""
FOLLOW_PITCH_TAU = 3.0
"""Time constant [s of wall time] of the camera coming back down toward FOLLOW_PITCH once the
lower views are clear."""
FOLLOW_VIEW_TAU = 0.5
"""Time constant [s of wall time] with which the camera closes the last of the gap to the view
it heads for (below the largest rates)."""
FOLLOW_VIEW_EASE = 0.3
"""Time constant [s of wall time] with which the camera's swing and rise take up a new rate, so
that it starts and stops turning smoothly."""
FOLLOW_SIGHT_CLEARANCE = 4.0
"""How far [m] a line of sight is kept from a trunk's bark and above its top, so that the
camera starts rising before the trunk itself gets in the way."""
FOLLOW_AMONG_SHARE = 0.5
"""Share of the radius within which a trunk stands among the drones (:func:`sights_of`) that
the camera leaves out when choosing its view, so that it moves clear of a trunk the swarm
leaves behind before the trunk counts as standing in front of it."""
FOLLOW_ECHO_TOLERANCE = 0.05
"""Largest gap [m] between a browser's reported camera position and one the server sent for it
to be taken as the echo of the server's own move (beyond: the user moved the camera)."""
FOLLOW_ECHO_MEMORY = 900
"""Camera positions remembered per browser (30 s of frames at 30 Hz), so that a slow browser
reporting an old one is not taken for a user's move."""
FALLBACK_ASPECT = 16 / 9
CONTROL_PANEL_PX = 345.0
"""Width [px] at the right of a browser's view that viser's control panel covers (320 px and
its 15 px gap, and a little air); the follow frames the swarm left of it."""

GHOST_COLOUR = (230, 0, 230)
"""The selected drone's view with realism on (magenta points: its sensed position and what it
received from its neighbours)."""
GHOST_SIZE = 1.2
"""Diameter of a ghost point [m]."""


class SceneHost(Protocol):
    """Where a scene is drawn: a viser server (every browser) or one browser of it
    (``server.viewer.sandbox.OneBrowser``)."""

    @property
    def scene(self) -> viser.SceneApi:
        """The scene API to draw with."""
        ...

    @property
    def initial_camera(self) -> viser.InitialCameraConfig:
        """The camera new browsers open with."""
        ...

    def get_clients(self) -> dict[int, viser.ClientHandle]:
        """The browsers that see this scene, by client id."""
        ...


@dataclass
class SceneOptions:
    """What the GUI chose; read by the frame loop at every frame.

    Attributes:
        colour_mode: per-agent palette or speed map; collisions_red: colliding drones in red.
        trails, trail_length: wakes on, and their length [s of simulated time].
        links: neighbour links on; migration: the migration arrow on.
        follow: the cameras follow the swarm (framed whole from behind and above, see
            :class:`FollowCamera`); a browser whose user moves its camera leaves the follow
            until it is ticked again. selected: highlighted drone index.
        marker_size: drawn drone size [m] (drones are oversized to be seen, as in SwarmLab).
    """

    colour_mode: ColourMode = "per agent"
    collisions_red: bool = True
    trails: bool = True
    trail_length: float = 10.0
    links: bool = False
    migration: bool = True
    follow: bool = True
    selected: int = 0
    marker_size: float = 4.0


def add_ground(
    server: SceneHost, centre_ne: npt.ArrayLike, size: float, name: str = "/ground"
) -> None:
    """A ground grid ``size`` [m] wide centred on ``centre_ne`` (north, east) [m]."""
    north, east = (float(c) for c in np.asarray(centre_ne)[:2])
    server.scene.add_grid(
        name,
        width=size,
        height=size,
        cell_size=size / 30,
        section_size=size / 6,
        position=(east, north, 0.0),
        infinite_grid=False,
        fade_distance=size * 3,
    )


def add_buildings(
    scene: viser.SceneApi,
    name: str,
    footprints: FloatArray,
    heights: FloatArray,
    *,
    shape: str = "cylinder",
) -> None:
    """Buildings standing on the ground as one batched mesh.

    Args:
        footprints: (M, 3) north, east [m] and radius (cylinders) or half-width (boxes) [m].
        heights: (M,) heights [m]; shape: "cylinder" or "box".
    """
    vertices, faces = meshes.unit_box() if shape == "box" else meshes.unit_cylinder()
    n = len(footprints)
    scene.add_batched_meshes_simple(
        name,
        vertices,
        faces,
        batched_wxyzs=np.tile([1.0, 0, 0, 0], (n, 1)),
        batched_positions=np.stack([footprints[:, 1], footprints[:, 0], np.zeros(n)], axis=1),
        batched_scales=np.stack([footprints[:, 2], footprints[:, 2], heights], axis=1),
        batched_colors=OBSTACLE_COLOUR,
        opacity=0.75,
        lod="off",
        flat_shading=False,
        cast_shadow=False,
        receive_shadow=False,
    )


def look_at_from_south(server: viser.ViserServer, centre: FloatArray, distance: float) -> None:
    """Set the camera of new browsers to look at ``centre`` (viewer frame) from the south."""
    view = np.array([-0.2, -0.6, 1.0]) / np.linalg.norm([-0.2, -0.6, 1.0])
    server.initial_camera.look_at = tuple(centre)
    server.initial_camera.position = tuple(centre + distance * view)
    server.initial_camera.up = (0.0, 0.0, 1.0)


def point_cameras(server: viser.ViserServer) -> None:
    """Move every connected browser's camera to the camera of new browsers."""
    camera = server.initial_camera
    for client in server.get_clients().values():
        client.camera.far = camera.far
        client.camera.position = camera.position  # moves look_at along: set it after
        client.camera.look_at = camera.look_at


# ------------------------------------------------------------------------------------------
# Following the swarm: framing (pure functions) and the per-browser camera


def view_forward(heading: npt.ArrayLike, pitch: float = FOLLOW_PITCH) -> FloatArray:
    """Unit viewing direction (viewer frame: x east, y north, z up) of a camera looking along
    the horizontal ``heading`` (any length, z ignored) and ``pitch`` [rad] below the horizon."""
    h = np.asarray(heading, dtype=np.float64)[:2]
    norm = float(np.hypot(h[0], h[1]))
    h = h / norm if norm > 1e-12 else np.array([0.0, 1.0])
    return np.array([h[0] * math.cos(pitch), h[1] * math.cos(pitch), -math.sin(pitch)])


def camera_axes(forward: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(right, up, forward) unit axes of a camera looking along ``forward`` with the world's z
    up (``forward`` must not be vertical)."""
    f = np.asarray(forward, dtype=np.float64)
    f = f / np.linalg.norm(f)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return right, np.cross(right, f), f


def fit_distance(
    points: npt.ArrayLike,
    target: npt.ArrayLike,
    forward: npt.ArrayLike,
    *,
    fov: float,
    aspect: float,
    margin: float = FOLLOW_MARGIN,
    reserve_right: float = 0.0,
) -> float:
    """Smallest distance [m] from ``target`` of a camera looking along ``forward`` from which
    every one of ``points`` (N, 3) projects inside the viewport shrunk by ``margin``.

    ``fov`` is the vertical field of view [rad], ``aspect`` width / height, ``reserve_right``
    the share of the viewport's width, on the right, to keep clear (where the control panel
    floats; 0: none). The usable window spans image x from -1 to x1 = 1 - 2 reserve_right
    (centre x0, half-width h) and y from -1 to 1, each shrunk by ``margin``: w = (1 - margin) h.
    The camera sits at ``target - D forward`` shifted along its right axis so that the target
    shows at x0 (:func:`follow_pose`). A point at (x, y, z) in the camera's (right, up, forward)
    axes relative to the target then shows at x-coordinate (x + x0 D tx) / ((z + D) tx) with
    tx = aspect tan(fov / 2); inside when D >= |x - x0 z tx| / (w tx) - z, and likewise
    D >= |y| / ((1 - margin) tan(fov / 2)) - z; and D >= 1 - z keeps every point 1 m in front.
    The largest of these bounds is the answer: exact and vectorised.
    """
    right, up, f = camera_axes(forward)
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(target, np.float64)
    x0, half = _window(reserve_right)
    tan_y = math.tan(fov / 2.0)
    tan_x = tan_y * aspect
    depth = rel @ f
    across = np.abs(rel @ right - x0 * depth * tan_x) / ((1.0 - margin) * half * tan_x)
    lateral = np.maximum(across, np.abs(rel @ up) / ((1.0 - margin) * tan_y))
    need = np.maximum(lateral, 1.0) - depth
    return float(need.max(initial=0.0))


def _window(reserve_right: float) -> tuple[float, float]:
    """(centre, half-width) in image x of the viewport left of ``reserve_right``."""
    right_edge = 1.0 - 2.0 * min(max(reserve_right, 0.0), 0.45)
    return (right_edge - 1.0) / 2.0, (right_edge + 1.0) / 2.0


def follow_pose(
    points: npt.ArrayLike,
    heading: npt.ArrayLike,
    *,
    fov: float,
    aspect: float,
    pitch: float = FOLLOW_PITCH,
    margin: float = FOLLOW_MARGIN,
    min_distance: float = FOLLOW_MIN_DISTANCE,
    reserve_right: float = 0.0,
    distance: float | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(position, look_at) in the viewer's frame of a camera that frames every drone of
    ``points`` (N, 3, viewer frame) from behind and above.

    The camera looks along ``heading`` (horizontal, the swarm's direction of travel),
    ``pitch`` below the horizon, at the drones' centroid, from the :func:`fit_distance` that
    keeps every drone inside the viewport with ``margin`` (``fov`` vertical [rad], ``aspect``
    width / height) and clear of the ``reserve_right`` share of it, never closer than
    ``min_distance`` [m] (so a tight swarm is seen among its trees, with the ground grid
    below). ``distance`` [m], if given, replaces that distance (it must not be shorter). With
    a reserve the centroid shows left of centre, and ``look_at`` is the point straight ahead
    at that distance, beside it.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    target = pts.mean(axis=0)
    forward = view_forward(heading, pitch)
    if distance is None:
        fit = fit_distance(
            pts, target, forward, fov=fov, aspect=aspect, margin=margin, reserve_right=reserve_right
        )
        distance = max(fit, min_distance)
    right, _, _ = camera_axes(forward)
    x0, _ = _window(reserve_right)
    shift = -x0 * distance * math.tan(fov / 2.0) * aspect  # the target shows at x0
    position = target - distance * forward + shift * right
    return position, position + distance * forward


def project(
    points: npt.ArrayLike,
    position: npt.ArrayLike,
    look_at: npt.ArrayLike,
    *,
    fov: float,
    aspect: float,
) -> FloatArray:
    """(N, 2) normalised image coordinates of ``points`` (N, 3) seen by a pinhole camera at
    ``position`` looking at ``look_at`` with the world's z up: (-1, -1) to (1, 1) spans the
    viewport, x to the right, y up; points behind the camera give NaN."""
    right, up, f = camera_axes(np.asarray(look_at, np.float64) - np.asarray(position, np.float64))
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 3) - np.asarray(position, np.float64)
    depth = rel @ f
    tan_y = math.tan(fov / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = np.stack([(rel @ right) / (depth * tan_y * aspect), (rel @ up) / (depth * tan_y)], 1)
    xy[depth <= 0] = np.nan
    return xy


def sight_blocked(
    eye: npt.ArrayLike,
    targets: npt.ArrayLike,
    trunks: FloatArray,
    *,
    clearance: float = 0.0,
) -> bool:
    """Whether a trunk stands between ``eye`` and any of ``targets``, viewer frame.

    ``targets`` (K, 4): rows (x, y, z, among) [m]: a point no trunk may hide (a swarm's
    centroid) and the radius round it within which a trunk stands among the drones rather
    than in front of them (:func:`sights_of`); such trunks, and one the point is inside (a
    swarm split round it), are not counted. ``trunks`` (M, 4): rows (x east, y north, radius,
    height) [m] of vertical cylinders standing on the ground. Each is widened by
    ``clearance`` [m] and raised by as much, but never so far that it swallows the target (it
    then stops 1 m short of it).
    """
    a = np.asarray(eye, dtype=np.float64)
    for row in np.asarray(targets, dtype=np.float64).reshape(-1, 4):
        if _segment_hits(a, row[:3], row[3], trunks, clearance):
            return True
    return False


def _segment_hits(
    a: FloatArray, b: FloatArray, among: float, trunks: FloatArray, clearance: float
) -> bool:
    """Whether the segment from ``a`` to ``b`` passes through a (widened) trunk farther than
    ``among`` [m] from ``b``: the part of it within the trunk's radius (a quadratic in the
    segment's parameter s in [0, 1]) and the part below its top overlap."""
    if not len(trunks):
        return False
    centre, bark, height = trunks[:, :2], trunks[:, 2], trunks[:, 3] + clearance
    to_target = np.hypot(*(b[:2] - centre).T)
    radius = np.minimum(bark + clearance, np.maximum(to_target - 1.0, bark))
    d = b[:2] - a[:2]
    f = a[:2] - centre
    qa = float(d @ d)
    qc = np.einsum("ij,ij->i", f, f) - radius**2
    if qa < 1e-12:  # a vertical line of sight
        low, high = np.where(qc <= 0.0, 0.0, 1.0), np.where(qc <= 0.0, 1.0, 0.0)
    else:
        qb = 2.0 * (f @ d)
        root = np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
        inside = qb * qb - 4.0 * qa * qc >= 0.0
        low = np.where(inside, np.maximum((-qb - root) / (2.0 * qa), 0.0), 1.0)
        high = np.where(inside, np.minimum((-qb + root) / (2.0 * qa), 1.0), 0.0)
    rise = b[2] - a[2]
    if abs(rise) < 1e-12:
        below = a[2] <= height
        low, high = np.where(below, low, 1.0), np.where(below, high, 0.0)
    else:
        top = (height - a[2]) / rise  # s at which the line crosses the trunk's top
        if rise < 0.0:
            low = np.maximum(low, top)
        else:
            high = np.minimum(high, top)
    counted = to_target > np.maximum(bark, among)
    return bool(np.any(counted & (low <= high)))


View = tuple[float, float]
"""A following camera's (yaw, pitch) [rad]: how far it has swung round the swarm from behind it
(positive: anticlockwise seen from above) and how far below the horizon it looks."""


def clear_view(
    current: View, clear: Callable[[float, float], bool], aim: View | None = None
) -> View:
    """The view the following camera heads for from ``current``, with ``clear(yaw, pitch)``
    telling whether a view has a clear line of sight to the swarm.

    Views are tried in steps of :data:`FOLLOW_YAW_STEP` up to :data:`FOLLOW_MAX_YAW` either way
    and of :data:`FOLLOW_PITCH_STEP` from :data:`FOLLOW_PITCH` up to :data:`FOLLOW_MAX_PITCH`.
    ``aim`` (the view it was heading for) while that is clear and not reached; else, when
    ``current`` is clear, one step back toward the view from behind at :data:`FOLLOW_PITCH`
    (lower first, then less swung) if that step is clear; else the clear view nearest
    ``current`` (steeper before lower, at equal steps); else the steepest from behind.
    """
    yaw, pitch = current
    if aim is not None and not _reached(current, aim) and clear(*aim):
        return aim
    if clear(yaw, pitch):
        return _settle(current, clear)
    yaws = FOLLOW_YAW_STEP * np.arange(
        -_steps(FOLLOW_MAX_YAW, FOLLOW_YAW_STEP), _steps(FOLLOW_MAX_YAW, FOLLOW_YAW_STEP) + 1
    )
    pitches = FOLLOW_PITCH + FOLLOW_PITCH_STEP * np.arange(
        _steps(FOLLOW_MAX_PITCH - FOLLOW_PITCH, FOLLOW_PITCH_STEP) + 1
    )
    views = [(float(y), float(p)) for y in yaws for p in pitches]

    def cost(view: View) -> tuple[float, float]:
        steps = abs(view[0] - yaw) / FOLLOW_YAW_STEP + abs(view[1] - pitch) / FOLLOW_PITCH_STEP
        return (round(steps, 6), -view[1])

    return next((v for v in sorted(views, key=cost) if clear(*v)), (0.0, FOLLOW_MAX_PITCH))


def _settle(current: View, clear: Callable[[float, float], bool]) -> View:
    """One step from the clear ``current`` back toward the view from behind at
    :data:`FOLLOW_PITCH`: lower if that is clear, else less swung if that is; else stay."""
    yaw, pitch = current
    if pitch > FOLLOW_PITCH + 1e-9:
        lower = max(pitch - FOLLOW_PITCH_STEP, FOLLOW_PITCH)
        if clear(yaw, lower):
            return (yaw, lower)
    if abs(yaw) > 1e-9:
        back = yaw - math.copysign(min(FOLLOW_YAW_STEP, abs(yaw)), yaw)
        if clear(back, pitch):
            return (back, pitch)
    return current


def _reached(current: View, aim: View) -> bool:
    return abs(current[0] - aim[0]) < math.radians(0.5) and abs(current[1] - aim[1]) < math.radians(
        0.5
    )


def _steps(span: float, step: float) -> int:
    return round(span / step)


def ease_view(current: View, rate: View, aim: View, dt: float) -> tuple[View, View]:
    """(view, rate) of a camera at ``current`` turning at ``rate`` [rad/s], ``dt`` [s] on,
    heading for ``aim``: it wants to close the gap with time constant :data:`FOLLOW_VIEW_TAU`,
    swinging at most at :data:`FOLLOW_YAW_RATE` and rising at most at
    :data:`FOLLOW_PITCH_RATE` (coming down with :data:`FOLLOW_PITCH_TAU`), and its rate takes
    that wish with time constant :data:`FOLLOW_VIEW_EASE`, so that it starts and stops
    smoothly."""
    dt = max(dt, 0.0)
    swing = float(
        np.clip((aim[0] - current[0]) / FOLLOW_VIEW_TAU, -FOLLOW_YAW_RATE, FOLLOW_YAW_RATE)
    )
    gap = aim[1] - current[1]
    rise = min(gap / FOLLOW_VIEW_TAU, FOLLOW_PITCH_RATE) if gap > 0 else gap / FOLLOW_PITCH_TAU
    blend = 1.0 - math.exp(-dt / FOLLOW_VIEW_EASE)
    new_rate = (rate[0] + blend * (swing - rate[0]), rate[1] + blend * (rise - rate[1]))
    return (current[0] + new_rate[0] * dt, current[1] + new_rate[1] * dt), new_rate


def turned(heading: FloatArray, yaw: float) -> FloatArray:
    """The horizontal ``heading`` (2,) turned by ``yaw`` [rad] anticlockwise seen from above
    (the camera, behind it, swings the other way round the swarm)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * heading[0] - s * heading[1], s * heading[0] + c * heading[1]])


def smooth_heading(
    previous: FloatArray | None,
    velocities: FloatArray,
    dt: float,
    tau: float = FOLLOW_HEADING_TAU,
    *,
    at_rest: npt.ArrayLike = (0.0, 1.0),
) -> FloatArray:
    """The camera's heading (unit, horizontal, viewer frame) eased toward the swarm's mean
    horizontal velocity with time constant ``tau`` [s] over ``dt`` [s], slowed in proportion
    to how little the drones agree (|mean velocity| / mean speed), so that a milling crowd does
    not swing the view round; kept when the swarm hovers (mean horizontal speed below
    0.2 m/s), ``at_rest`` (default north) at the start."""
    horizontal = np.asarray(velocities, dtype=np.float64).reshape(-1, 3)[:, :2]
    mean = horizontal.mean(axis=0)
    speed = float(np.hypot(mean[0], mean[1]))
    if previous is None:
        if speed > 0.2:
            return mean / speed
        rest = np.asarray(at_rest, dtype=np.float64)[:2]
        norm = float(np.hypot(rest[0], rest[1]))
        return rest / norm if norm > 1e-9 else np.array([0.0, 1.0])
    if speed <= 0.2:
        return previous
    agreement = speed / max(float(np.hypot(horizontal[:, 0], horizontal[:, 1]).mean()), 1e-12)
    blend = 1.0 - math.exp(-max(dt, 0.0) * min(agreement, 1.0) / tau)
    h = previous + blend * (mean / speed - previous)
    norm = float(np.hypot(h[0], h[1]))
    if norm < 1e-6:  # a swarm turning right round: keep swinging the way it was facing
        return previous
    return h / norm


class _BrowserCamera:
    """One browser's following state: the positions the server sent it, whether it has echoed
    one back (``armed``), whether its user took the camera over, and its framing distance."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.sent: collections.deque[FloatArray] = collections.deque(maxlen=FOLLOW_ECHO_MEMORY)
        self.armed = False
        self.taken = False
        self.distance: float | None = None
        self.view: View = (0.0, FOLLOW_PITCH)
        self.rate: View = (0.0, 0.0)
        self.aim: View | None = None

    def record(self, position: FloatArray) -> None:
        with self.lock:
            self.sent.append(position.copy())

    def reported(self, position: npt.ArrayLike) -> None:
        """A camera message from the browser: the echo of a sent position, or the user's move."""
        p = np.asarray(position, dtype=np.float64)
        with self.lock:
            sent = np.array(self.sent).reshape(-1, 3)
        echo = bool(np.any(np.abs(sent - p).max(axis=1) <= FOLLOW_ECHO_TOLERANCE))
        if echo:
            self.armed = True
        elif self.armed:  # a pose the server did not send: the user moved the camera
            self.taken = True

    def release(self) -> None:
        """Follow again; watch for the user only after the next echo of a server move."""
        with self.lock:
            self.sent.clear()
        self.armed = False
        self.taken = False


class FollowCamera:
    """Moves each browser's camera to frame the whole swarm from behind and above, smoothly.

    Every frame: the heading swings toward the swarm's mean horizontal velocity (time constant
    :data:`FOLLOW_HEADING_TAU`); each browser's distance is the :func:`fit_distance` for its
    own field of view and aspect, at once when the swarm spreads and eased in (time constant
    :data:`FOLLOW_ZOOM_IN_TAU`) when it contracts; the camera looks at the centroid, which a
    flock moves smoothly. Every drone stays inside each browser's viewport.

    Trunks (:meth:`set_trunks`): the camera looks from behind, :data:`FOLLOW_PITCH` down,
    while nothing stands between it and the swarm's centroid (each swarm's, with two side by
    side; :func:`sight_blocked`). When a trunk (kept :data:`FOLLOW_SIGHT_CLEARANCE` away)
    would, it heads for the nearest clear view (:func:`clear_view`), swung round the swarm
    or looking down more steeply, turning smoothly (:func:`ease_view`), and settles back a
    step at a time once the views nearer the one from behind are clear again.

    Take-over: viser reports each browser's camera (``client.camera.on_update``). A reported
    position that is none of the recent ones the server sent (within
    :data:`FOLLOW_ECHO_TOLERANCE`) means the user moved the camera: that browser is left alone
    (:meth:`taken`) until :meth:`release` (Follow ticked again).

    The cameras move at most every ``period`` [s of wall time] (0: every call): moving one
    browser's camera costs the server about a millisecond, so a class of thirty is moved less
    often than the presenter's browser.
    """

    def __init__(self, server: SceneHost, period: float = 0.0) -> None:
        self._server = server
        self._period = period
        self._last_move = -math.inf
        self._browsers: dict[int, _BrowserCamera] = {}
        self._lock = threading.Lock()
        self.heading: FloatArray | None = None
        self._last_wall: float | None = None
        self._trunks = np.zeros((0, 4))
        self.elsewhere: set[int] = set()
        """Browsers (client ids) that look at another scene (a student's own swarm): left
        alone, and followed again after :meth:`release`."""

    @property
    def last_move(self) -> float:
        """Wall time [s] the cameras were last moved (-inf: never)."""
        return self._last_move

    def set_trunks(self, trunks: FloatArray) -> None:
        """The trunks that must not stand between a camera and the swarm: (M, 4) rows (x east,
        y north, radius, height) [m], viewer frame (:func:`trunks_of`)."""
        self._trunks = np.asarray(trunks, dtype=np.float64).reshape(-1, 4)

    def reset(self) -> None:
        """A new run: forget the heading; browsers keep their take-over state but re-arm."""
        self.heading = None
        self._last_wall = None
        with self._lock:
            browsers = list(self._browsers.values())
        for browser in browsers:
            with browser.lock:
                browser.sent.clear()
            browser.armed = False
            browser.distance = None
            browser.view, browser.rate, browser.aim = (0.0, FOLLOW_PITCH), (0.0, 0.0), None

    def release(self, client_id: int | None = None) -> None:
        """Give the camera back to the follow: one browser's, or every browser's."""
        with self._lock:
            browsers = [
                b for cid, b in self._browsers.items() if client_id is None or cid == client_id
            ]
        for browser in browsers:
            browser.release()

    def taken(self, client_id: int) -> bool:
        """Whether that browser's user has taken its camera over."""
        with self._lock:
            browser = self._browsers.get(client_id)
        return browser is not None and browser.taken

    def _browser(self, client: viser.ClientHandle) -> _BrowserCamera:
        with self._lock:
            browser = self._browsers.get(client.client_id)
            if browser is not None:
                return browser
            browser = self._browsers[client.client_id] = _BrowserCamera()

        async def on_camera(camera: viser.CameraHandle) -> None:
            browser.reported(camera.position)

        client.camera.on_update(on_camera)
        return browser

    def update(
        self,
        pos: FloatArray,
        vel: FloatArray,
        wall_time: float | None = None,
        *,
        at_rest: npt.ArrayLike = (0.0, 1.0),
        sights: npt.ArrayLike | None = None,
    ) -> None:
        """Move every following browser's camera for drones at ``pos`` with velocities ``vel``
        ((N, 3), viewer frame) at ``wall_time`` [s] (default: now); ``at_rest``: the heading
        to start from while the swarm is at rest (viewer frame); ``sights`` (K, 4): what no
        trunk may hide (:func:`sights_of`; default: the drones' centroid)."""
        now = time.perf_counter() if wall_time is None else wall_time
        dt = 0.0 if self._last_wall is None else max(now - self._last_wall, 0.0)
        self._last_wall = now
        self.heading = smooth_heading(self.heading, vel, dt, at_rest=at_rest)
        if now - self._last_move < self._period:
            return
        dt = now - self._last_move if math.isfinite(self._last_move) else dt
        self._last_move = now
        targets = sights_of(pos) if sights is None else np.asarray(sights, np.float64)
        clients = self._server.get_clients()
        with self._lock:
            for gone in set(self._browsers) - set(clients):
                del self._browsers[gone]
        for client in clients.values():
            if client.client_id in self.elsewhere:
                continue
            browser = self._browser(client)
            if browser.taken:
                continue
            self._move(client.camera, browser, pos, targets, dt)

    def _move(
        self,
        camera: viser.CameraHandle,
        browser: _BrowserCamera,
        pos: FloatArray,
        targets: FloatArray,
        dt: float,
    ) -> None:
        """Frame ``pos`` in one browser's ``camera``, clear of the trunks toward ``targets``,
        ``dt`` [s] after its last move."""
        assert self.heading is not None
        fov, aspect, reserve = _field_of_view(camera)
        target = pos.mean(axis=0)
        planned = targets * [1.0, 1.0, 1.0, FOLLOW_AMONG_SHARE]  # trunks count a little early

        def fit(view: View) -> float:
            forward = view_forward(turned(self.heading, view[0]), view[1])
            need = fit_distance(pos, target, forward, fov=fov, aspect=aspect, reserve_right=reserve)
            return max(need, FOLLOW_MIN_DISTANCE)

        def pose(view: View, distance: float) -> tuple[FloatArray, FloatArray]:
            return follow_pose(
                pos,
                turned(self.heading, view[0]),
                fov=fov,
                aspect=aspect,
                pitch=view[1],
                reserve_right=reserve,
                distance=distance,
            )

        def clear(yaw: float, pitch: float) -> bool:
            need = fit((yaw, pitch))
            eye, _ = pose((yaw, pitch), max(need, browser.distance or need))
            return not sight_blocked(eye, planned, self._trunks, clearance=FOLLOW_SIGHT_CLEARANCE)

        if len(self._trunks):
            browser.aim = clear_view(browser.view, clear, browser.aim)
            if browser.distance is None:  # the first framing jumps there anyway
                browser.view = browser.aim
            browser.view, browser.rate = ease_view(browser.view, browser.rate, browser.aim, dt)
        need = fit(browser.view)
        if browser.distance is None or need >= browser.distance:
            browser.distance = need
        else:
            browser.distance += (1.0 - math.exp(-dt / FOLLOW_ZOOM_IN_TAU)) * (
                need - browser.distance
            )
        position, look_at = pose(browser.view, browser.distance)
        browser.record(position)
        camera.position = tuple(position)  # moves look_at along: set it after
        camera.look_at = tuple(look_at)


def trunks_of(world: World) -> FloatArray:
    """(M, 4) rows (x east, y north, radius, drawn height) [m] of ``world``'s cylinders in the
    viewer's frame, for :meth:`FollowCamera.set_trunks`."""
    cylinders = world.cylinders
    return np.column_stack(
        [cylinders[:, 1], cylinders[:, 0], cylinders[:, 2], world.cylinder_heights]
    ).reshape(-1, 4)


def _field_of_view(camera: viser.CameraHandle) -> tuple[float, float, float]:
    """(vertical fov [rad], aspect, share of the width under the control panel) of a browser's
    camera, with fallbacks before it has reported them."""
    try:
        fov, aspect = float(camera.fov), float(camera.aspect)
        width = float(getattr(camera, "image_width", 0) or 0)
    except (AssertionError, ZeroDivisionError):
        return math.radians(75.0), FALLBACK_ASPECT, 0.0
    if not (0.05 < fov < 3.0):
        fov = math.radians(75.0)
    if not (math.isfinite(aspect) and aspect > 0.05):
        aspect = FALLBACK_ASPECT
    # viser's "medium" panel is 320 px wide, 15 px from the right edge; on narrow screens it
    # covers the scene anyway (or is folded away), so no room is kept for it there
    reserve = CONTROL_PANEL_PX / width if width >= 3 * CONTROL_PANEL_PX else 0.0
    return fov, aspect, reserve


def migration_direction(
    config: Config, pos_ned: FloatArray, loop: Loop | None = None
) -> FloatArray:
    """The migration direction (NED) the swarm's law reads at ``pos_ned``: the course's when
    the endless course is on (``sim.course``), else ``swarm.u_ref``."""
    if config.course.enabled and config.swarm.mode == "migration":
        return np.asarray(course_direction(config.course, config.map, pos_ned, loop))
    return np.asarray(config.swarm.u_ref, dtype=np.float64)


def lanes_of(frame: Frame) -> tuple[float, ...]:
    """How far east [m] each swarm's lane stands: (0,) for one swarm; with two side by side
    (``sim.compare``) the second's copy of the world stands :func:`~sim.lanes.lane_offset`
    east of the first's."""
    if frame.groups is None:
        return (0.0,)
    return (0.0, lane_offset(frame.config.map, frame.world))


def sights_of(pos: FloatArray, groups: npt.NDArray[np.int64] | None = None) -> FloatArray:
    """(K, 4) rows (x, y, z, among) of each swarm among ``pos`` (N, 3, viewer frame; one
    swarm, or one per group): its centroid, which no trunk may hide from the camera, and the
    mean horizontal distance [m] of its drones from it, within which a trunk stands among
    the drones (:func:`sight_blocked`)."""
    members = [pos] if groups is None else [pos[groups == k] for k in np.unique(groups)]
    rows = []
    for swarm in members:
        centre = swarm.mean(axis=0)
        among = float(np.hypot(*(swarm[:, :2] - centre[:2]).T).mean())
        rows.append([*centre, among])
    return np.array(rows)


def _lane_suffix(lane: int) -> str:
    """The scene-node suffix of a lane's ground, obstacles and course ("" for the first)."""
    return "" if lane == 0 else f"_lane{lane}"


class SwarmScene:
    """The scene of one run on ``server``; ``build`` for a new run, ``update`` every frame.

    Args:
        server: where to draw (a viser server, or one browser of it).
        root: the scene-tree node every node of this scene hangs under ("": the root), so
            that one browser can hide it (``server.viewer.sandbox``).
        rates: how often wakes are sent and from how many points.
    """

    def __init__(
        self, server: SceneHost, *, root: str = "", rates: StreamRates = PRESENTER
    ) -> None:
        self._server = server
        self._root = root
        self._rates = rates
        self._drones: viser.BatchedMeshHandle | None = None
        self._trails = TrailBuffer(10.0)
        self._trail_handle: viser.LineSegmentsHandle | None = None
        self._links: viser.LineSegmentsHandle | None = None
        self._arrow: viser.ArrowsHandle | None = None
        self._selected: viser.IcosphereHandle | None = None
        self._ghosts: viser.PointCloudHandle | None = None
        self._label: viser.LabelHandle | None = None
        self._swarm_labels: list[viser.LabelHandle] = []
        self._palette = np.zeros((0, 3), dtype=np.uint8)
        self._last_trail_send = 0.0
        self._rigid = False
        self._course: Loop | None = None
        self._lanes: tuple[float, ...] = (0.0,)
        self._follow_paused = False
        self._wall_time: float | None = None
        self.camera = FollowCamera(server, rates.camera_period)
        self.n_agents = 0

    @property
    def drones(self) -> viser.BatchedMeshHandle | None:
        """The batched drone mesh (None before the first build)."""
        return self._drones

    @property
    def ghosts(self) -> viser.PointCloudHandle | None:
        """The selected drone's view with realism on (None before the first build)."""
        return self._ghosts

    @property
    def swarm_labels(self) -> list[viser.LabelHandle]:
        """Each swarm's label (two swarms side by side; none for one swarm)."""
        return self._swarm_labels

    # ---------------------------------------------------------------- building

    def build(self, frame: Frame) -> None:
        """Replace the whole scene for a new run (new N, map or replay)."""
        world = frame.world
        scene = self._server.scene
        scene.reset()
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        if self._root:
            scene.add_frame(self._root, show_axes=False)
        if frame.groups is None:
            self._palette = agent_colours(frame.colour_indices)
        else:
            self._palette = group_colours(frame.groups, frame.group_names)
        self.n_agents = len(frame.pos)
        self._trails.clear()
        self._lanes = lanes_of(frame)
        trunks = []
        for k, east in enumerate(self._lanes):
            lane_world = world if k == 0 else world_in_lane(world, east)
            self._add_ground(frame, lane_world, east, k)
            self._add_obstacles(lane_world, k)
            trunks.append(trunks_of(lane_world))
        self.camera.set_trunks(np.vstack(trunks))
        self._add_course(frame.config)
        self._rigid = frame.attitude is not None
        vertices, faces = meshes.quadcopter() if self._rigid else meshes.dart()
        pos = ned_to_viewer(frame.pos)
        self._drones = scene.add_batched_meshes_simple(
            self._root + "/drones",
            vertices,
            faces,
            batched_wxyzs=self._orientations(frame),
            batched_positions=pos,
            batched_colors=self._palette,
            batched_scales=np.full(len(pos), SceneOptions.marker_size),
            lod="off",
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )
        self._trail_handle = None
        self._links = None
        self._arrow = None
        self._selected = scene.add_icosphere(
            self._root + "/selected",
            radius=1.0,
            color=(255, 200, 0),
            wireframe=True,
            subdivisions=1,
        )
        self._label = scene.add_label(self._root + "/selected/label", "", font_screen_scale=0.8)
        self._swarm_labels = [
            scene.add_label(
                f"{self._root}/swarm_labels/{k}",
                f"{option_word(name)} ({algorithm_colour(name, k)[1]})",
                font_screen_scale=1.2,
                anchor="bottom-center",
            )
            for k, name in enumerate(frame.group_names)
        ]
        self._ghosts = scene.add_point_cloud(
            self._root + "/ghosts",
            points=np.zeros((1, 3), dtype=np.float32),
            colors=GHOST_COLOUR,
            point_size=GHOST_SIZE,
            point_shape="circle",
            precision="float32",
            visible=False,
        )
        self.camera.reset()
        self._set_initial_camera(pos, ned_to_viewer(frame.vel), frame)

    def _set_initial_camera(self, pos: FloatArray, vel: FloatArray, frame: Frame) -> None:
        """New browsers open on the follow framing (from behind the direction of travel, or of
        migration for a swarm at rest)."""
        camera = self._server.initial_camera
        heading = vel[:, :2].mean(axis=0) if len(vel) else np.zeros(2)
        if float(np.hypot(*heading)) < 0.2:
            heading = ned_to_viewer(self._migration(frame)[0])
        position, look_at = follow_pose(pos, heading, fov=camera.fov, aspect=FALLBACK_ASPECT)
        camera.look_at = tuple(look_at)
        camera.position = tuple(position)
        camera.up = (0.0, 0.0, 1.0)

    def _add_course(self, config: Config) -> None:
        """The endless course's loop (``sim.course``), drawn on the ground of every lane."""
        self._course = None
        if not (config.course.enabled and config.swarm.mode == "migration"):
            return
        self._course = course_loop(config.course, config.map)
        line = self._course.polyline(5.0)
        ground = np.stack([line[:, 1], line[:, 0], np.full(len(line), 0.3)], axis=1)
        segments = np.stack([ground[:-1], ground[1:]], axis=1)
        for k, east in enumerate(self._lanes):
            self._server.scene.add_line_segments(
                self._root + "/course" + _lane_suffix(k),
                segments + np.array([east, 0.0, 0.0]),
                COURSE_COLOUR,
                thickness=2.0,
                thickness_units="screen",
            )

    def _migration(self, frame: Frame) -> list[FloatArray]:
        """The migration direction (NED) each swarm's law reads, the first swarm's first (the
        second swarm's law reads it where it flies, west of its lane)."""
        if frame.groups is None:
            return [migration_direction(frame.config, frame.pos, self._course)]
        return [
            migration_direction(
                frame.config, east_of(frame.pos[frame.groups == k], -east), self._course
            )
            for k, east in enumerate(self._lanes)
        ]

    def _add_ground(self, frame: Frame, world: World, east: float = 0.0, lane: int = 0) -> None:
        """The ground grid (and arena) of one lane: ``world`` already moved ``east`` [m]."""
        cfg = frame.config.map
        if len(world.cylinders) or frame.config.course.enabled:  # the course loops in the map
            low = np.array(cfg.bl_corner) + [0.0, east]
            size = cfg.width
            centre_ne = low + size / 2
        else:
            ne = frame.pos[:, :2] if frame.groups is None else frame.pos[frame.groups == lane, :2]
            centre_ne = ne.mean(axis=0)
            size = max(float(np.ptp(ne, axis=0).max()) * 4, 200.0)
        if world.arena is not None:
            size = max(size, float(np.ptp(world.arena[:2], axis=1).max()))
        add_ground(self._server, centre_ne, size, self._root + "/ground" + _lane_suffix(lane))
        if world.arena is not None:
            low, high = world.arena[:, 0], world.arena[:, 1]
            centre = ned_to_viewer((low + high) / 2)
            dims = np.abs(ned_to_viewer(high - low))
            self._server.scene.add_box(
                self._root + "/arena" + _lane_suffix(lane),
                color=(80, 130, 200),
                dimensions=tuple(dims),
                wireframe=True,
                position=tuple(centre),
            )

    def _add_obstacles(self, world: World, lane: int = 0) -> None:
        scene = self._server.scene
        node = self._root + "/obstacles" + _lane_suffix(lane)
        if len(world.cylinders):
            add_buildings(scene, node + "/cylinders", world.cylinders, world.cylinder_heights)
        if len(world.spheres):
            sph = world.spheres
            vertices, faces = meshes.unit_sphere()
            scene.add_batched_meshes_simple(
                node + "/spheres",
                vertices,
                faces,
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(sph), 1)),
                batched_positions=ned_to_viewer(sph[:, :3]),
                batched_scales=sph[:, 3],
                batched_colors=(200, 150, 150),
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
            )

    # ---------------------------------------------------------------- every frame

    def _orientations(self, frame: Frame) -> FloatArray:
        if frame.attitude is not None:
            return ned_quaternion_to_viewer(frame.attitude)
        return heading_quaternions(ned_to_viewer(frame.vel))

    def update(self, frame: Frame, options: SceneOptions, wall_time: float) -> None:
        """Send this frame: call inside ``server.atomic()`` from the frame loop only."""
        assert self._drones is not None
        self._wall_time = wall_time
        if not options.follow:
            self._follow_paused = True
        pos = ned_to_viewer(frame.pos)
        speed = np.linalg.norm(frame.vel, axis=1)
        swarm = frame.config.swarm
        top_speed = swarm.max_v or max(swarm.v_ref * 1.5, 1.0)
        colours = drone_colours(
            options.colour_mode,
            self._palette,
            speed,
            top_speed,
            frame.colliding if options.collisions_red else None,
        )
        self._drones.batched_positions = pos
        self._drones.batched_wxyzs = self._orientations(frame)
        self._drones.batched_colors = colours
        scales = np.full(len(pos), options.marker_size)
        if 0 <= options.selected < len(pos):
            scales[options.selected] *= 1.5
        self._drones.batched_scales = scales  # per instance: a node scale would move them too
        self._update_trails(frame.time, pos, options, wall_time)
        self._update_links(pos, frame.neighbours, options.links)
        self._update_arrow(frame, pos, options)
        self._update_selected(pos, speed, frame, options)
        self._update_swarm_labels(pos, frame, options)

    def _update_trails(
        self, time: float, pos: FloatArray, options: SceneOptions, wall_time: float
    ) -> None:
        if options.trail_length != self._trails.length:
            self._trails.length = options.trail_length
            self._trails.clear()
        self._trails.add(time, pos)
        if not options.trails:
            if self._trail_handle is not None:
                self._trail_handle.visible = False
            return
        if wall_time - self._last_trail_send < self._rates.trail_period:
            return
        self._last_trail_send = wall_time
        stride = self._rates.trail_stride
        segments = self._trails.segments(stride)
        per_drone = max(self._trails.drawn_points(stride) - 1, 0)
        colours = np.repeat(self._palette, per_drone, axis=0)[:, None, :].repeat(2, axis=1)
        if self._trail_handle is None:
            self._trail_handle = self._server.scene.add_line_segments(
                self._root + "/trails", segments, colours, thickness=1.5, thickness_units="screen"
            )
        else:
            self._trail_handle.points = segments
            self._trail_handle.colors = colours
            self._trail_handle.visible = True

    def _update_links(self, pos: FloatArray, neighbours: npt.NDArray[np.int64], show: bool) -> None:
        if not show:
            if self._links is not None:
                self._links.visible = False
            return
        i, j = np.nonzero(neighbours >= 0)
        segments = np.stack([pos[i], pos[neighbours[i, j]]], axis=1)
        if self._links is None:
            self._links = self._server.scene.add_line_segments(
                self._root + "/links",
                segments,
                LINK_COLOUR,
                thickness=1.0,
                thickness_units="screen",
            )
        else:
            self._links.points = segments
            self._links.visible = True

    def _update_arrow(self, frame: Frame, pos: FloatArray, options: SceneOptions) -> None:
        """The migration arrow (or the way to the goal) above each swarm's centroid."""
        swarm = frame.config.swarm
        length = max(swarm.d_ref, 10.0)
        lift = np.array([0.0, 0.0, 2.0 * options.marker_size])
        arrows = []
        for centre, direction in self._headings(frame, pos):
            norm = float(np.linalg.norm(direction))
            if norm > 1e-9:
                arrows.append([centre + lift, centre + lift + direction / norm * length])
        if not (options.migration and arrows):
            if self._arrow is not None:
                self._arrow.visible = False
            return
        points = np.array(arrows)
        if self._arrow is None or len(self._arrow.points) != len(points):
            self._arrow = self._server.scene.add_arrows(
                self._root + "/migration",
                points,
                (40, 160, 60),
                shaft_radius=0.25,
                head_radius=0.9,
                head_length=2.5,
            )
        else:
            self._arrow.points = points
            self._arrow.visible = True

    def _headings(self, frame: Frame, pos: FloatArray) -> list[tuple[FloatArray, FloatArray]]:
        """(centroid, direction of the law's migration or goal) of each swarm, viewer frame."""
        swarm = frame.config.swarm
        lanes = range(len(self._lanes))
        groups = [slice(None)] if frame.groups is None else [frame.groups == k for k in lanes]
        headings = []
        for members, east, direction in zip(
            groups, self._lanes, self._migration(frame), strict=True
        ):
            centre = pos[members].mean(axis=0)
            if swarm.mode == "goal" and swarm.x_goal is not None:
                direction = ned_to_viewer(east_of(np.asarray(swarm.x_goal), east)) - centre
            elif swarm.mode == "migration":
                direction = ned_to_viewer(direction)
            else:
                direction = np.zeros(3)
            headings.append((centre, direction))
        return headings

    def _update_selected(
        self, pos: FloatArray, speed: FloatArray, frame: Frame, options: SceneOptions
    ) -> None:
        assert self._selected is not None and self._label is not None
        i = options.selected
        if not 0 <= i < len(pos):
            self._selected.visible = False
            return
        self._selected.visible = True
        self._selected.position = tuple(pos[i])
        self._selected.scale = 1.2 * options.marker_size
        altitude = -frame.pos[i, 2]
        self._label.text = f"drone {i}: {speed[i]:.1f} m/s, {altitude:.1f} m"
        self._update_ghosts(i, frame)

    def _update_swarm_labels(self, pos: FloatArray, frame: Frame, options: SceneOptions) -> None:
        """Each swarm's algorithm, written above its centroid (two swarms side by side)."""
        if frame.groups is None:
            return
        lift = np.array([0.0, 0.0, 4.0 * options.marker_size + 3.0])
        for k, label in enumerate(self._swarm_labels):
            members = pos[frame.groups == k]
            if len(members):
                top = members.max(axis=0)
                label.position = tuple(np.append(members.mean(axis=0)[:2], top[2]) + lift)

    def _update_ghosts(self, i: int, frame: Frame) -> None:
        """Drone ``i``'s view with realism on: where it believes it is and where it believes
        its neighbours are (sensed and received positions), as ghost points; hidden when the
        drone perceives the true state."""
        assert self._ghosts is not None
        if frame.perceived is None or i >= frame.first_swarm_size:
            self._ghosts.visible = False
            return
        own, seen = frame.perceived.of(i)
        self._ghosts.points = ned_to_viewer(np.vstack([own, seen])).astype(np.float32)
        self._ghosts.visible = True

    def follow(self, frame: Frame) -> None:
        """Frame the whole swarm in every following browser (see :class:`FollowCamera`).

        Called by the frame loop after ``update`` while "Follow the swarm" is ticked. The first
        call after frames drawn with ``options.follow`` off (the box ticked again) gives the
        camera back to the browsers whose users had taken it over.
        """
        if self._follow_paused:
            self._follow_paused = False
            self.camera.release()
        at_rest = None
        if self.camera.heading is None:
            at_rest = ned_to_viewer(self._migration(frame)[0])
        pos = ned_to_viewer(frame.pos)
        self.camera.update(
            pos,
            ned_to_viewer(frame.vel),
            self._wall_time,
            at_rest=(0.0, 1.0) if at_rest is None else at_rest,
            sights=sights_of(pos, frame.groups),
        )

