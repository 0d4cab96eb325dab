"""The second swarm's lane: where two swarms flown side by side (``sim.compare``) are shown.

The second swarm flies its own copy of the world (forest, course, arena), and the scene stands
that copy :func:`lane_offset` metres east of the original: the map square's east-west extent
plus :data:`LANE_GAP` of bare ground, so that the two worlds lie side by side without
overlapping and the two swarms never fly through each other. The second simulation runs in its
own coordinates, exactly as the same configuration flown alone (its metrics, samples and
trajectory are that run's, bit for bit); only what it shows (its snapshots:
:func:`snapshot_in_lane`) is moved east by the offset.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from sim.config import MapParams
from sim.simulation import Snapshot
from sim.world import World

LANE_GAP = 50.0
"""Bare ground [m] between the east edge of the first swarm's world and the west edge of the
second swarm's copy of it."""


def lane_offset(map_params: MapParams, world: World) -> float:
    """How far east [m] the second swarm's lane stands from the first's: the east-west extent
    of the world (the map square, or its obstacles and arena where they reach beyond it) plus
    :data:`LANE_GAP`. For the classroom's 600 m forest: 650 m."""
    west, east = map_params.bl_corner[1], map_params.bl_corner[1] + map_params.width
    cylinders, spheres = world.cylinders, world.spheres
    edges = [
        cylinders[:, 1] - cylinders[:, 2],
        cylinders[:, 1] + cylinders[:, 2],
        spheres[:, 1] - spheres[:, 3],
        spheres[:, 1] + spheres[:, 3],
    ]
    if world.arena is not None:
        edges.append(world.arena[1])
    reach = np.concatenate([np.asarray([west, east], dtype=np.float64), *edges])
    return float(reach.max() - reach.min()) + LANE_GAP


def east_of(points: npt.NDArray[np.float64], east: float) -> npt.NDArray[np.float64]:
    """NED ``points`` (..., 3) moved ``east`` [m] east (NaN stays NaN)."""
    return points + np.array([0.0, east, 0.0])


def world_in_lane(world: World, east: float) -> World:
    """``world`` moved ``east`` [m] east: the same obstacles relative to one another."""
    cylinders = world.cylinders.copy()
    cylinders[:, 1] += east
    spheres = world.spheres.copy()
    spheres[:, 1] += east
    arena = None if world.arena is None else world.arena.copy()
    if arena is not None:
        arena[1] += east
    return dataclasses.replace(world, cylinders=cylinders, spheres=spheres, arena=arena)


def snapshot_in_lane(snapshot: Snapshot, east: float) -> Snapshot:
    """``snapshot`` as shown in a lane ``east`` [m] east: positions, perceived positions and
    world moved; velocities, metrics and everything else as they are."""
    perceived = snapshot.perceived
    if perceived is not None:
        perceived = dataclasses.replace(
            perceived, own=east_of(perceived.own, east), seen=east_of(perceived.seen, east)
        )
    return dataclasses.replace(
        snapshot,
        pos=east_of(snapshot.pos, east),
        world=world_in_lane(snapshot.world, east),
        perceived=perceived,
    )
