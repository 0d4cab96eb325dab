"""What the viewer draws: frames from the live session or from a stored run (a replay).

A :class:`Frame` is one instant of a swarm in the engine's NED frame. A :class:`Replay` holds a
finished run (a ``swarmlab run --out`` folder or a :class:`~sim.record.RunRecord`) and rebuilds
frames from its samples, recomputing neighbours and collisions with the engine's own rules.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from server.export import read_run_folder
from server.viewer.frames import euler_to_quaternion
from sim.config import Config, ConfigError, validate_config
from sim.maps import world_of
from sim.neighbours import select_neighbours
from sim.realism.perception import Perception
from sim.record import RunRecord
from sim.simulation import Snapshot
from sim.world import World, surface_distances

FloatArray = npt.NDArray[np.float64]


class StoredRuns(Protocol):
    """What the viewer needs of a run store (``server.store.RunStore`` has it): load a run
    to replay and name it, save the live run."""

    def load_record(self, run_id: str) -> RunRecord:
        """The record of run ``run_id``; raises KeyError when there is none."""
        ...

    def save_record(self, record: RunRecord) -> str:
        """Store ``record`` and return its run id."""
        ...

    def get(self, run_id: str) -> dict[str, Any] | None:
        """The stored row of run ``run_id`` (its ``title``, ``preset``, ``overrides``...), or
        None."""
        ...


@dataclass(frozen=True)
class Frame:
    """One instant to draw, NED.

    Attributes:
        pos, vel: (N, 3) positions [m] and velocities [m/s].
        time: simulated time [s].
        neighbours: (N, k) neighbour indices (-1 padded).
        colliding: (N,) agents in an agent or obstacle collision.
        attitude: (N, 4) body-to-NED quaternions (w first) for rigid bodies, else None.
        config: the configuration of the run; world: its obstacles.
        colour_indices: (N,) SwarmLab colour index of each agent.
        scene_key: changes whenever the scene must be rebuilt (new run, new replay).
        perceived: what each drone knew at its last update with realism on (live), else None.
        groups: (N,) index into ``group_names`` of each drone's swarm when two swarms fly side
            by side (``sim.compare``), else None; group_names: their algorithms.
    """

    pos: FloatArray
    vel: FloatArray
    time: float
    neighbours: npt.NDArray[np.int64]
    colliding: npt.NDArray[np.bool_]
    attitude: FloatArray | None
    config: Config
    world: World
    colour_indices: npt.NDArray[np.int64]
    scene_key: tuple[str, int]
    perceived: Perception | None = None
    groups: npt.NDArray[np.int64] | None = None
    group_names: tuple[str, ...] = ()

    @property
    def first_swarm_size(self) -> int:
        """Drones of the first swarm (all of them without a comparison)."""
        return len(self.pos) if self.groups is None else int(np.count_nonzero(self.groups == 0))


def live_frame(snapshot: Snapshot, generation: int, second: Snapshot | None = None) -> Frame:
    """The frame of a live snapshot; rigid bodies' ``extra["attitude"]`` (roll, pitch, yaw)
    becomes the attitude quaternion. With ``second`` (two swarms side by side) the frame holds
    both swarms, the first's drones first, grouped by algorithm."""
    frame = _one_swarm_frame(snapshot, generation)
    return frame if second is None else _side_by_side(frame, _one_swarm_frame(second, generation))


def _one_swarm_frame(snapshot: Snapshot, generation: int) -> Frame:
    euler = snapshot.extra.get("attitude")
    return Frame(
        pos=snapshot.pos,
        vel=snapshot.vel,
        time=snapshot.time,
        neighbours=snapshot.neighbours,
        colliding=snapshot.colliding,
        attitude=None if euler is None else euler_to_quaternion(euler),
        config=snapshot.config,
        world=snapshot.world,
        colour_indices=snapshot.colours,
        scene_key=("live", generation),
        perceived=snapshot.perceived,
    )


def _side_by_side(first: Frame, second: Frame) -> Frame:
    """One frame of two swarms of one world: drones concatenated (the second's neighbour
    indices shifted past the first's drones), attitudes kept only when both have them."""
    n = len(first.pos)
    width = max(first.neighbours.shape[1], second.neighbours.shape[1])
    shifted = np.where(second.neighbours >= 0, second.neighbours + n, -1)
    attitude = None
    if first.attitude is not None and second.attitude is not None:
        attitude = np.vstack([first.attitude, second.attitude])
    return Frame(
        pos=np.vstack([first.pos, second.pos]),
        vel=np.vstack([first.vel, second.vel]),
        time=first.time,
        neighbours=np.vstack([_pad(first.neighbours, width), _pad(shifted, width)]),
        colliding=np.concatenate([first.colliding, second.colliding]),
        attitude=attitude,
        config=first.config,
        world=first.world,
        colour_indices=np.concatenate([first.colour_indices, second.colour_indices]),
        scene_key=first.scene_key,
        perceived=first.perceived,
        groups=np.repeat(np.arange(2, dtype=np.int64), [n, len(second.pos)]),
        group_names=(first.config.swarm.algorithm, second.config.swarm.algorithm),
    )


def _pad(neighbours: npt.NDArray[np.int64], width: int) -> npt.NDArray[np.int64]:
    """(N, k) neighbour indices padded with -1 to (N, width)."""
    extra = width - neighbours.shape[1]
    return np.pad(neighbours, ((0, 0), (0, extra)), constant_values=-1) if extra else neighbours


class Timeline:
    """Samples at increasing times ``time`` (T,) [s], played back by the viewer."""

    time: FloatArray

    @property
    def n_frames(self) -> int:
        """Number of samples."""
        return len(self.time)

    def index_at(self, t: float) -> int:
        """The last sample at or before time ``t`` [s]."""
        return int(np.clip(np.searchsorted(self.time, t, side="right") - 1, 0, self.n_frames - 1))


class Replay(Timeline):
    """A stored run that the viewer plays back, sample by sample.

    Attributes:
        name: shown in the GUI; config: the run's configuration; world: its obstacles.
        time: (T,) sample times [s]; pos, vel: (T, N, 3) NED; colours: (N,) colour indices.
        series: metric series by name, each (T,).
    """

    _counter = 0

    def __init__(self, record: RunRecord, name: str) -> None:
        if record.pos.shape[0] == 0:
            raise ConfigError(
                f"{name}: the run has no trajectory (it ran with sim.record_trajectory = false)"
            )
        self.name = name
        self.config = validate_config(record.config)
        self.world = world_of(self.config)
        self.time = np.asarray(record.time, dtype=np.float64)[: record.pos.shape[0]]
        self.pos = np.asarray(record.pos, dtype=np.float64)
        self.vel = np.asarray(record.vel, dtype=np.float64)
        self.colours = np.asarray(record.colours, dtype=np.int64)
        self.series = {k: np.asarray(v, dtype=np.float64) for k, v in record.series.items()}
        self.record = record
        Replay._counter += 1
        self._key = ("replay", Replay._counter)

    @classmethod
    def from_folder(cls, folder: str | Path) -> Replay:
        """Read a ``swarmlab run --out`` folder (config.json, metrics.csv, trajectory.npz)."""
        path = Path(folder).expanduser()
        return cls(read_run_folder(path), path.name)

    def frame(self, k: int) -> Frame:
        """Sample ``k`` as a frame, with neighbours and collisions recomputed."""
        swarm = self.config.swarm
        pos = self.pos[k]
        nbrs = select_neighbours(pos, swarm.r, swarm.max_neig)
        colliding = nbrs.nearest < 2.0 * swarm.r_coll
        if self.world.n_obstacles:
            colliding |= (surface_distances(self.world, pos) < swarm.r_coll).any(axis=1)
        return Frame(
            pos=pos,
            vel=self.vel[k],
            time=float(self.time[k]),
            neighbours=nbrs.idx,
            colliding=colliding,
            attitude=None,
            config=self.config,
            world=self.world,
            colour_indices=self.colours,
            scene_key=self._key,
        )
