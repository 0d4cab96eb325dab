"""Reynolds' boids (1987) as a swarm algorithm plug-in.

Each agent steers by three rules over its neighbours: separation (move away from neighbours
closer than ``separation_radius``), alignment (match their mean velocity) and cohesion (move
toward their centre), plus the swarm's navigation term (migration, goal or self-propulsion).
The command is v + dt a, capped by max_v and max_a.
"""

import numpy as np
import numpy.typing as npt

from sim.algorithms import (
    AlgorithmInput,
    FrozenModel,
    navigation_velocity,
    param,
    register_algorithm,
    saturate,
)


class BoidsParams(FrozenModel):
    """Gains of the three rules."""

    separation: float = param(2.0, "Separation gain", unit="1/s", ge=0, live=True)
    separation_radius: float = param(8.0, "Separation acts below this", unit="m", gt=0, live=True)
    alignment: float = param(1.0, "Alignment gain", unit="1/s", ge=0, live=True)
    cohesion: float = param(0.05, "Cohesion gain", unit="1/s^2", ge=0, live=True)
    navigation: float = param(
        1.0, "Gain toward the navigation velocity", unit="1/s", ge=0, live=True
    )


@register_algorithm(
    "boids",
    params_model=BoidsParams,
    description="Reynolds' boids: separation, alignment, cohesion",
)
def boids(inp: AlgorithmInput) -> npt.NDArray[np.float64]:
    """Velocity commands (N, 3) [m/s], NED."""
    p: BoidsParams = inp.params
    nbrs = inp.neighbours
    mask = nbrs.mask[:, :, None]  # (N, k, 1)
    safe_idx = np.where(nbrs.mask, nbrs.idx, 0)  # padding points at agent 0, masked
    offset = inp.pos[safe_idx] - inp.pos[:, None, :]  # (N, k, 3) from i to each j
    count = np.maximum(nbrs.count, 1)[:, None]  # (N, 1)

    close = mask & (nbrs.dist[:, :, None] < p.separation_radius)
    dist = np.where(close, nbrs.dist[:, :, None], 1.0)
    separation = -np.sum(np.where(close, offset / dist**2, 0.0), axis=1)
    mean_vel = np.sum(np.where(mask, inp.vel[safe_idx], 0.0), axis=1) / count
    alignment = np.where(nbrs.count[:, None] > 0, mean_vel - inp.vel, 0.0)
    cohesion = np.sum(np.where(mask, offset, 0.0), axis=1) / count

    navigation = navigation_velocity(inp.pos, inp.vel, inp.swarm) - inp.vel
    acc = (
        p.separation * separation
        + p.alignment * alignment
        + p.cohesion * cohesion
        + p.navigation * navigation
    )
    return saturate(inp.vel + inp.dt * acc, inp.vel, inp.swarm.max_v, inp.swarm.max_a, inp.dt)
