"""Point-mass dynamics (spec §10): the velocity becomes the command, then an Euler step.

v(t + dt) = v_cmd;  p(t + dt) = p(t) + dt v(t + dt)  (semi-implicit Euler, NED).

With ``realism.inertia_tau`` = τ > 0 (an addition, off by default) the velocity follows the
command through a first-order lag instead, robotsim's relaxation of the velocity controller
(``Tau_PID_XY``, src/robotmodel.c ``RealCoptForceLaw``) integrated exactly over the step:

v(t + dt) = v(t) + (1 − e^(−dt/τ)) (v_cmd − v(t)),

so that a step of the command is followed as 1 − e^(−t/τ).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from sim.dynamics.registry import DynamicsConfig, DynamicsSpec, register_dynamics
from sim.state import SwarmState


def init_point_mass(pos: npt.NDArray[np.float64], config: DynamicsConfig) -> SwarmState:
    """Agents at ``pos`` (N, 3), at rest (SwarmLab's initial velocities are zero, spec §9)."""
    return SwarmState(pos=np.array(pos, dtype=np.float64), vel=np.zeros_like(pos, dtype=float))


def step_point_mass(
    state: SwarmState, command: npt.NDArray[np.float64], dt: float, config: DynamicsConfig
) -> SwarmState:
    """One step: velocity := command (N, 3) [m/s] (or toward it, ``realism.inertia_tau``);
    position += dt velocity."""
    command = np.ascontiguousarray(command, dtype=np.float64)
    pos = np.ascontiguousarray(state.pos, dtype=np.float64)
    tau = config.realism.inertia_tau
    if tau > 0:
        vel_now = np.ascontiguousarray(state.vel, dtype=np.float64)
        pos, vel = _lag_step(pos, vel_now, command, dt, -math.expm1(-dt / tau))
    else:
        pos, vel = _euler_step(pos, command, dt)
    step = state.step + 1
    return SwarmState(pos=pos, vel=vel, time=step * dt, step=step)


@numba.njit(cache=True)
def _euler_step(
    pos: npt.NDArray[np.float64], command: npt.NDArray[np.float64], dt: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """New (positions, velocities) (N, 3): v = command, p + dt v (one pass, new arrays)."""
    new_pos = np.empty_like(pos)
    vel = np.empty_like(command)
    for i in range(pos.shape[0]):
        for q in range(3):
            vel[i, q] = command[i, q]
            new_pos[i, q] = pos[i, q] + dt * command[i, q]
    return new_pos, vel


@numba.njit(cache=True)
def _lag_step(
    pos: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    command: npt.NDArray[np.float64],
    dt: float,
    gain: float,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """New (positions, velocities) (N, 3): v + gain (command − v), p + dt v (new arrays)."""
    new_pos = np.empty_like(pos)
    new_vel = np.empty_like(vel)
    for i in range(pos.shape[0]):
        for q in range(3):
            new_vel[i, q] = vel[i, q] + gain * (command[i, q] - vel[i, q])
            new_pos[i, q] = pos[i, q] + dt * new_vel[i, q]
    return new_pos, new_vel


POINT_MASS = register_dynamics(
    DynamicsSpec(
        name="point_mass",
        init=init_point_mass,
        step=step_point_mass,
        description="Point mass: velocity follows the command at once (SwarmLab's fast mode)",
    )
)
