"""Steps shared by the swarm algorithms: navigation term, noise and saturation (spec §6.6–6.7)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from sim.config import SwarmParams


def navigation_velocity(
    pos: npt.NDArray[np.float64], vel: npt.NDArray[np.float64], swarm: SwarmParams
) -> npt.NDArray[np.float64]:
    """(N, 3) navigation term of spec §6.6, NED [m/s].

    migration: v_ref u_ref; goal: v_ref (x_goal - p)/|x_goal - p| (0 at the goal);
    self_propulsion: v_ref v/|v| (0 at rest).
    """
    if swarm.mode == "migration":
        return np.broadcast_to(swarm.v_ref * np.asarray(swarm.u_ref), pos.shape).copy()
    direction = (np.asarray(swarm.x_goal) - pos) if swarm.mode == "goal" else vel
    norm = np.linalg.norm(direction, axis=1, keepdims=True)
    safe = np.where(norm > 0, norm, 1.0)
    return np.where(norm > 0, swarm.v_ref * direction / safe, 0.0)


def add_noise(
    cmd: npt.NDArray[np.float64], c_r: float, rng: np.random.Generator
) -> npt.NDArray[np.float64]:
    """cmd + c_r N(0, 1) per component (SwarmLab's optional ``c_r`` noise); cmd if c_r = 0."""
    if c_r <= 0:
        return cmd
    return cmd + c_r * rng.standard_normal(cmd.shape)


def saturate(
    cmd: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    max_v: float | None,
    max_a: float | None,
    dt: float,
) -> npt.NDArray[np.float64]:
    """Speed cap, then acceleration cap (spec §6.7), on (N, 3) velocity commands [m/s].

    Speed: a command faster than max_v is scaled to max_v. Acceleration: with
    a = (cmd - v)/dt, if |a| > max_a then cmd = v + dt max_a a/|a|. The acceleration cap runs
    last; it moves v toward the capped command, so the result exceeds max_v only if v did.
    ``None`` disables a cap. Returns a new array.
    """
    out = np.array(cmd, dtype=np.float64, order="C")
    _saturate_inplace(
        out,
        np.ascontiguousarray(vel, dtype=np.float64),
        np.inf if max_v is None else float(max_v),
        np.inf if max_a is None else float(max_a),
        float(dt),
    )
    return out


@numba.njit(cache=True)
def _saturate_inplace(
    cmd: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    max_v: float,
    max_a: float,
    dt: float,
) -> None:
    for i in range(cmd.shape[0]):
        speed = math.sqrt(cmd[i, 0] ** 2 + cmd[i, 1] ** 2 + cmd[i, 2] ** 2)
        if speed > max_v:
            for q in range(3):
                cmd[i, q] *= max_v / speed
        ax = (cmd[i, 0] - vel[i, 0]) / dt
        ay = (cmd[i, 1] - vel[i, 1]) / dt
        az = (cmd[i, 2] - vel[i, 2]) / dt
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm > max_a:
            cmd[i, 0] = vel[i, 0] + dt * max_a * ax / norm
            cmd[i, 1] = vel[i, 1] + dt * max_a * ay / norm
            cmd[i, 2] = vel[i, 2] + dt * max_a * az / norm
