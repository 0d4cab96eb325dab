"""The 3D scene: ground, obstacles at true size, arena, drones as one batched mesh, wakes,
neighbour links, the migration arrow and the selected drone.

Only the frame loop's thread writes to these handles (one writer). Positions arrive in NED and
are converted here, once, with ``frames.ned_to_viewer``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import viser

from server.viewer import meshes
from server.viewer.colours import ColourMode, agent_colours, drone_colours
from server.viewer.frames import heading_quaternions, ned_quaternion_to_viewer, ned_to_viewer
from server.viewer.source import Frame
from server.viewer.trails import TrailBuffer
from sim.world import World

FloatArray = npt.NDArray[np.float64]

OBSTACLE_COLOUR = (150, 160, 175)
LINK_COLOUR = (120, 120, 120)
TRAIL_WALL_PERIOD = 0.2
"""Shortest wall time between two wake updates sent to the browsers [s]."""
DEFAULT_FAR = 1000.0
"""viser's far clipping distance of the camera [m], enough for swarm scenes."""


@dataclass
class SceneOptions:
    """What the GUI chose; read by the frame loop at every frame.

    Attributes:
        colour_mode: per-agent palette or speed map; collisions_red: colliding drones in red.
        trails, trail_length: wakes on, and their length [s of simulated time].
        links: neighbour links on; migration: the migration arrow on.
        follow: the cameras follow the swarm's centroid; selected: highlighted drone index.
        marker_size: drawn drone size [m] (drones are oversized to be seen, as in SwarmLab).
    """

    colour_mode: ColourMode = "per agent"
    collisions_red: bool = True
    trails: bool = True
    trail_length: float = 10.0
    links: bool = False
    migration: bool = True
    follow: bool = False
    selected: int = 0
    marker_size: float = 4.0


def add_ground(server: viser.ViserServer, centre_ne: npt.ArrayLike, size: float) -> None:
    """A ground grid ``size`` [m] wide centred on ``centre_ne`` (north, east) [m]."""
    north, east = (float(c) for c in np.asarray(centre_ne)[:2])
    server.scene.add_grid(
        "/ground",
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


class SwarmScene:
    """The scene of one run on ``server``; ``build`` for a new run, ``update`` every frame."""

    def __init__(self, server: viser.ViserServer) -> None:
        self._server = server
        self._drones: viser.BatchedMeshHandle | None = None
        self._trails = TrailBuffer(10.0)
        self._trail_handle: viser.LineSegmentsHandle | None = None
        self._links: viser.LineSegmentsHandle | None = None
        self._arrow: viser.ArrowsHandle | None = None
        self._selected: viser.IcosphereHandle | None = None
        self._label: viser.LabelHandle | None = None
        self._palette = np.zeros((0, 3), dtype=np.uint8)
        self._last_trail_send = 0.0
        self._rigid = False
        self.n_agents = 0

    @property
    def drones(self) -> viser.BatchedMeshHandle | None:
        """The batched drone mesh (None before the first build)."""
        return self._drones

    # ---------------------------------------------------------------- building

    def build(self, frame: Frame) -> None:
        """Replace the whole scene for a new run (new N, map or replay)."""
        world = frame.world
        scene = self._server.scene
        scene.reset()
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        self._palette = agent_colours(frame.colour_indices)
        self.n_agents = len(frame.pos)
        self._trails.clear()
        self._add_ground(frame, world)
        self._add_obstacles(world)
        self._rigid = frame.attitude is not None
        vertices, faces = meshes.quadcopter() if self._rigid else meshes.dart()
        pos = ned_to_viewer(frame.pos)
        self._drones = scene.add_batched_meshes_simple(
            "/drones",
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
            "/selected", radius=1.0, color=(255, 200, 0), wireframe=True, subdivisions=1
        )
        self._label = scene.add_label("/selected/label", "", font_screen_scale=0.8)
        centre = pos.mean(axis=0)
        extent = float(np.ptp(pos, axis=0).max()) if len(pos) > 1 else 10.0
        look_at_from_south(self._server, centre, max(extent * 2.5, 80.0))

    def _add_ground(self, frame: Frame, world: World) -> None:
        cfg = frame.config.map
        if len(world.cylinders):
            low = np.array(cfg.bl_corner)
            size = cfg.width
            centre_ne = low + size / 2
        else:
            ne = frame.pos[:, :2]
            centre_ne = ne.mean(axis=0)
            size = max(float(np.ptp(ne, axis=0).max()) * 4, 200.0)
        if world.arena is not None:
            size = max(size, float(np.ptp(world.arena[:2], axis=1).max()))
        add_ground(self._server, centre_ne, size)
        if world.arena is not None:
            low, high = world.arena[:, 0], world.arena[:, 1]
            centre = ned_to_viewer((low + high) / 2)
            dims = np.abs(ned_to_viewer(high - low))
            self._server.scene.add_box(
                "/arena",
                color=(80, 130, 200),
                dimensions=tuple(dims),
                wireframe=True,
                position=tuple(centre),
            )

    def _add_obstacles(self, world: World) -> None:
        scene = self._server.scene
        if len(world.cylinders):
            add_buildings(scene, "/obstacles/cylinders", world.cylinders, world.cylinder_heights)
        if len(world.spheres):
            sph = world.spheres
            vertices, faces = meshes.unit_sphere()
            scene.add_batched_meshes_simple(
                "/obstacles/spheres",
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
        if wall_time - self._last_trail_send < TRAIL_WALL_PERIOD:
            return
        self._last_trail_send = wall_time
        segments = self._trails.segments()
        per_drone = max(self._trails.n_points - 1, 0)
        colours = np.repeat(self._palette, per_drone, axis=0)[:, None, :].repeat(2, axis=1)
        if self._trail_handle is None:
            self._trail_handle = self._server.scene.add_line_segments(
                "/trails", segments, colours, thickness=1.5, thickness_units="screen"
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
                "/links", segments, LINK_COLOUR, thickness=1.0, thickness_units="screen"
            )
        else:
            self._links.points = segments
            self._links.visible = True

    def _update_arrow(self, frame: Frame, pos: FloatArray, options: SceneOptions) -> None:
        swarm = frame.config.swarm
        centre = pos.mean(axis=0)
        if swarm.mode == "migration":
            direction = ned_to_viewer(swarm.u_ref)
        elif swarm.mode == "goal" and swarm.x_goal is not None:
            direction = ned_to_viewer(swarm.x_goal) - centre
        else:
            direction = np.zeros(3)
        norm = float(np.linalg.norm(direction))
        visible = options.migration and norm > 1e-9
        if not visible:
            if self._arrow is not None:
                self._arrow.visible = False
            return
        length = max(swarm.d_ref, 10.0)
        start = centre + np.array([0.0, 0.0, 2.0 * options.marker_size])
        points = np.stack([start, start + direction / norm * length])[None]
        if self._arrow is None:
            self._arrow = self._server.scene.add_arrows(
                "/migration",
                points,
                (40, 160, 60),
                shaft_radius=0.25,
                head_radius=0.9,
                head_length=2.5,
            )
        else:
            self._arrow.points = points
            self._arrow.visible = True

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

    def follow(self, frame: Frame) -> None:
        """Move every browser's camera with the swarm's centroid, keeping its view offset."""
        centre = ned_to_viewer(frame.pos).mean(axis=0)
        for client in self._server.get_clients().values():
            camera = client.camera
            offset = np.asarray(camera.position) - np.asarray(camera.look_at)
            camera.position = tuple(centre + offset)  # moves look_at along: set it after
            camera.look_at = tuple(centre)
