"""The evolving state of a swarm: a struct of arrays, a drone is an index."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True)
class SwarmState:
    """State of all agents at one instant.

    Attributes:
        pos: (N, 3) positions, NED [m].
        vel: (N, 3) velocities, NED [m/s].
        time: simulated time [s].
        step: number of steps taken since the start.
        extra: dynamics-specific arrays (attitude, body rates, autopilot memory), by name.
    """

    pos: npt.NDArray[np.float64]
    vel: npt.NDArray[np.float64]
    time: float = 0.0
    step: int = 0
    extra: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)

    @property
    def n_agents(self) -> int:
        """Number of agents."""
        return self.pos.shape[0]
