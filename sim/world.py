"""The obstacles an algorithm and the metrics see, as arrays (spec §8.3).

Cylinders are vertical and infinitely tall; heights are kept for drawing only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class World:
    """Obstacles of a run, NED, metres.

    Attributes:
        cylinders: (M, 3) rows (north, east, radius).
        cylinder_heights: (M,) drawing heights [m].
        spheres: (S, 4) rows (north, east, down, radius); empty when spheres are off.
        arena: (3, 2) rows (low, high) per NED axis, or None when the arena is off.
    """

    cylinders: npt.NDArray[np.float64]
    cylinder_heights: npt.NDArray[np.float64]
    spheres: npt.NDArray[np.float64]
    arena: npt.NDArray[np.float64] | None

    @classmethod
    def empty(cls) -> World:
        """A world with no obstacle and no arena."""
        return cls(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 4)), None)

    @property
    def n_obstacles(self) -> int:
        """Number of cylinders and spheres."""
        return len(self.cylinders) + len(self.spheres)


def surface_distances(world: World, pos: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """(N, M + S) distance of each agent to each obstacle surface [m] (negative inside).

    Cylinders use the horizontal distance to the axis minus the radius, spheres the 3-D
    distance to the centre minus the radius.
    """
    cyl = world.cylinders
    sph = world.spheres
    d_cyl = np.hypot(pos[:, None, 0] - cyl[None, :, 0], pos[:, None, 1] - cyl[None, :, 1])
    d_cyl -= cyl[None, :, 2]
    d_sph = np.linalg.norm(pos[:, None, :] - sph[None, :, :3], axis=2) - sph[None, :, 3]
    return np.concatenate([d_cyl, d_sph], axis=1)
