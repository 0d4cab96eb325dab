"""Point-mass dynamics (spec §10): the velocity becomes the command, then an Euler step.

v(t + dt) = v_cmd;  p(t + dt) = p(t) + dt v(t + dt)  (semi-implicit Euler, NED).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sim.dynamics.registry import DynamicsSpec, register_dynamics
from sim.state import SwarmState

if TYPE_CHECKING:
    from sim.config import Config


def init_point_mass(pos: npt.NDArray[np.float64], config: Config) -> SwarmState:
    """Agents at ``pos`` (N, 3), at rest (SwarmLab's initial velocities are zero, spec §9)."""
    return SwarmState(pos=np.array(pos, dtype=np.float64), vel=np.zeros_like(pos, dtype=float))


def step_point_mass(
    state: SwarmState, command: npt.NDArray[np.float64], dt: float, config: Config
) -> SwarmState:
    """One step: velocity := command (N, 3) [m/s]; position += dt velocity."""
    vel = np.array(command, dtype=np.float64)
    step = state.step + 1
    return SwarmState(pos=state.pos + dt * vel, vel=vel, time=step * dt, step=step)


POINT_MASS = register_dynamics(
    DynamicsSpec(
        name="point_mass",
        init=init_point_mass,
        step=step_point_mass,
        description="Point mass: velocity follows the command at once (SwarmLab's fast mode)",
    )
)
