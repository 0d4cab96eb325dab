"""Steps shared by the swarm algorithms: navigation term, noise and saturation (spec §6.6–6.7)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from sim.algorithms.registry import AlgorithmInput, SwarmView


NAVIGATION_MODES = ("migration", "goal", "self_propulsion")
"""``swarm.mode`` values, by their code in the kernels (0, 1, 2)."""


def navigation_velocity(
    pos: npt.NDArray[np.float64], vel: npt.NDArray[np.float64], swarm: SwarmView
) -> npt.NDArray[np.float64]:
    """(N, 3) navigation term of spec §6.6, NED [m/s].

    migration: v_ref u_ref; goal: v_ref (x_goal - p)/|x_goal - p| (0 at the goal);
    self_propulsion: v_ref v/|v| (0 at rest).
    """
    out = np.zeros(pos.shape)
    mode, u_ref, x_goal = navigation_args(swarm)
    _add_navigation(out, np.asarray(pos, np.float64), np.asarray(vel, np.float64), mode,
                    float(swarm.v_ref), u_ref, x_goal)  # fmt: skip
    return out


def navigation_args(
    swarm: SwarmView,
) -> tuple[int, npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(mode code, u_ref, x_goal) of ``add_navigation_row`` (x_goal zeros if unset)."""
    x_goal = np.zeros(3) if swarm.x_goal is None else np.asarray(swarm.x_goal, dtype=np.float64)
    return NAVIGATION_MODES.index(swarm.mode), np.asarray(swarm.u_ref, dtype=np.float64), x_goal


@numba.njit(cache=True)
def _add_navigation(
    out: npt.NDArray[np.float64],
    pos: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    mode: int,
    v_ref: float,
    u_ref: npt.NDArray[np.float64],
    x_goal: npt.NDArray[np.float64],
) -> None:
    for i in range(out.shape[0]):
        add_navigation_row(out, i, pos, vel, mode, v_ref, u_ref, x_goal)


@numba.njit(cache=True, inline="always")
def add_navigation_row(
    out: npt.NDArray[np.float64],
    i: int,
    pos: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    mode: int,
    v_ref: float,
    u_ref: npt.NDArray[np.float64],
    x_goal: npt.NDArray[np.float64],
) -> None:
    """Add agent i's navigation term (see ``navigation_velocity``; ``mode`` a code of
    ``NAVIGATION_MODES``) to out[i]."""
    if mode == 0:
        for q in range(3):
            out[i, q] += v_ref * u_ref[q]
        return
    dx = x_goal[0] - pos[i, 0] if mode == 1 else vel[i, 0]
    dy = x_goal[1] - pos[i, 1] if mode == 1 else vel[i, 1]
    dz = x_goal[2] - pos[i, 2] if mode == 1 else vel[i, 2]
    norm = math.sqrt(dx * dx + dy * dy + dz * dz)
    if norm > 0:
        out[i, 0] += v_ref * dx / norm
        out[i, 1] += v_ref * dy / norm
        out[i, 2] += v_ref * dz / norm


NO_ARENA = np.zeros((3, 2))
"""The arena argument of the command kernels when there is none (read only)."""

NO_ROWS = np.zeros((0, 0), np.int64)
"""``received_states`` without realism: no rows (read only)."""
NO_TABLE = np.zeros((0, 6))
"""``received_states`` without realism: an empty table (read only)."""


def received_states(
    inp: AlgorithmInput,
) -> tuple[bool, npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """(received, rows, table): the neighbours' states as each agent knows them.

    With ``realism`` perceiving (``sim.realism``), what agent i received from neighbour m is
    row rows[i, m] of the (M, 6) ``table`` (NED position [m], velocity [m/s]; delayed, with
    the sender's GPS error), ``rows`` aligned with ``inp.neighbours.idx``, and
    ``inp.pos``/``inp.vel`` are the agents' own sensed states; the kernels read the table
    instead of ``pos[j]``. Otherwise (False, ``NO_ROWS``, ``NO_TABLE``).
    """
    rows = getattr(inp.neighbours, "rows", None)
    table = getattr(inp.neighbours, "table", None)
    if rows is None or table is None:
        return False, NO_ROWS, NO_TABLE
    return True, rows, table


@numba.njit(cache=True, inline="always")
def neighbour_state(
    i: int,
    m: int,
    pos: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    nbr_idx: npt.NDArray[np.int64],
    received: bool,
    nbr_rows: npt.NDArray[np.int64],
    table: npt.NDArray[np.float64],
    table_up: bool,
) -> tuple[float, float, float, float, float, float]:
    """(p_j, v_j) of agent i's neighbour m, j = nbr_idx[i, m], as six floats: with
    ``received`` (see ``received_states``) what i received, row nbr_rows[i, m] of ``table``,
    with its z components negated when ``table_up`` (the table is NED, ``pos`` and ``vel``
    (north, east, up)); else pos[j] and vel[j]."""
    if received:
        row = nbr_rows[i, m]
        if table_up:
            return (
                table[row, 0], table[row, 1], -table[row, 2],
                table[row, 3], table[row, 4], -table[row, 5],
            )  # fmt: skip
        return (
            table[row, 0], table[row, 1], table[row, 2],
            table[row, 3], table[row, 4], table[row, 5],
        )  # fmt: skip
    j = nbr_idx[i, m]
    return pos[j, 0], pos[j, 1], pos[j, 2], vel[j, 0], vel[j, 1], vel[j, 2]


NO_NOISE = np.zeros((0, 3))
"""``noise`` when c_r = 0: an empty (0, 3) array, which the command kernels skip (read only)."""


def noise(shape: tuple[int, ...], c_r: float, rng: np.random.Generator) -> npt.NDArray[np.float64]:
    """SwarmLab's optional velocity noise: c_r N(0, 1) per component, of ``shape`` (N, 3)
    [m/s], added to the command before the caps; ``NO_NOISE`` if c_r = 0 (no draw)."""
    if c_r <= 0:
        return NO_NOISE
    return c_r * rng.standard_normal(shape)


def add_noise(
    cmd: npt.NDArray[np.float64], c_r: float, rng: np.random.Generator
) -> npt.NDArray[np.float64]:
    """cmd + ``noise`` (a new array); cmd itself if c_r = 0."""
    if c_r <= 0:
        return cmd
    return cmd + noise(cmd.shape, c_r, rng)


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
        saturate_row(cmd, vel, i, max_v, max_a, dt)


@numba.njit(cache=True, inline="always")
def saturate_row(
    cmd: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    i: int,
    max_v: float,
    max_a: float,
    dt: float,
) -> None:
    """``saturate`` of row i of cmd (N, 3), in place (``inf`` disables a cap)."""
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
