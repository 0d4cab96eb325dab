"""Vasarhelyi's flocking algorithm as coded in SwarmLab (spec §6). Output: desired velocity.

For agent i with neighbours j (spec §5), all in NED, the velocity sums, each with its
equations in its function's docstring:

- repulsion/attraction (§6.2: a linear spring on both sides of r0_rep; SwarmLab adds the
  attraction to Vasarhelyi et al. 2018) and friction (§6.3; the sign is SwarmLab's,
  anti-alignment, quirk Q2; ``quirks.friction = "alignment"`` uses v_j − v_i):
  :func:`_neighbour_terms`;
- arena walls (§6.4) and obstacles (§6.5) through shill agents: :func:`_shill_terms`;
- the navigation term (§6.6), optional noise, then the speed and acceleration caps (§6.7).

D(r, a, p) is the braking curve of §6.1 (:func:`braking_curve`). At r = 0 SwarmLab evaluates
sqrt(−a²/p²) (quirk Q7); here D(0) = 0, as in the original paper.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from sim._params import FrozenModel, param
from sim.algorithms.common import (
    NO_ARENA,
    add_navigation_row,
    navigation_args,
    neighbour_state,
    noise,
    received_states,
    saturate_row,
)
from sim.algorithms.registry import AlgorithmInput, register_algorithm
from sim.parallel import PARALLEL, chunk_range, n_chunks


class VasarhelyiParams(FrozenModel):
    """Gains of Vasarhelyi's algorithm (spec §20.3)."""

    r0_rep: float | None = param(
        None,
        "Spring rest length of repulsion/attraction (None: swarm.d_ref)",
        title="Spring rest length",
        toggle="Own spring length",
        unit="m",
        gt=0,
        live=True,
    )
    p_rep: float = param(
        0.03,
        "Repulsion/attraction gain",
        title="Repulsion gain",
        unit="1/s",
        ge=0,
        le=10,
        live=True,
    )
    r0_fric: float = param(
        85.3,
        "Friction: distance of zero slack",
        title="Friction distance",
        unit="m",
        ge=0,
        live=True,
    )
    c_fric: float = param(
        0.05, "Friction gain C_fric", title="Friction gain", ge=0, le=10, live=True
    )
    v_fric: float = param(
        0.63, "Friction: velocity slack", title="Friction slack speed", unit="m/s", ge=0, live=True
    )
    p_fric: float = param(
        3.2,
        "Friction: braking-curve gain",
        title="Friction braking gain",
        unit="1/s",
        gt=0,
        live=True,
    )
    a_fric: float = param(
        4.16,
        "Friction: braking-curve acceleration",
        title="Friction braking acceleration",
        unit="m/s^2",
        gt=0,
        live=True,
    )
    r0_shill: float = param(
        0.3,
        "Shill agents: distance of zero slack",
        title="Obstacle margin",
        unit="m",
        ge=0,
        live=True,
    )
    v_shill: float = param(
        13.6, "Shill agents: speed", title="Obstacle avoidance speed", unit="m/s", ge=0, live=True
    )
    p_shill: float = param(
        3.55,
        "Shill agents: braking-curve gain",
        title="Obstacle braking gain",
        unit="1/s",
        gt=0,
        live=True,
    )
    a_shill: float = param(
        3.02,
        "Shill agents: braking-curve acceleration",
        title="Obstacle braking acceleration",
        unit="m/s^2",
        gt=0,
        live=True,
    )


@numba.njit(cache=True)
def braking_curve(r: float, a: float, p: float) -> float:
    """Ideal braking curve D(r, a, p) [m/s] (spec §6.1): 0 for r <= 0, r p on the linear part
    (r p < a/p), sqrt(2 a r - a²/p²) beyond."""
    if r <= 0.0:
        return 0.0
    if r * p < a / p:
        return r * p
    return math.sqrt(2.0 * a * r - a * a / (p * p))


@numba.njit(cache=True)
def _shill(
    out: npt.NDArray[np.float64],
    i: int,
    vel_i: npt.NDArray[np.float64],
    shill_vel: npt.NDArray[np.float64],
    dim: int,
    dist: float,
    r0_shill: float,
    a_shill: float,
    p_shill: float,
) -> None:
    """Add one shill agent's term to out[i] on the first ``dim`` axes (spec §6.4–6.5)."""
    v_is = 0.0
    for k in range(dim):
        v_is += (vel_i[k] - shill_vel[k]) ** 2
    v_is = math.sqrt(v_is)
    limit = braking_curve(dist - r0_shill, a_shill, p_shill)
    if v_is > limit:
        gain = (v_is - limit) / v_is
        for k in range(dim):
            out[i, k] += gain * (shill_vel[k] - vel_i[k])


@numba.njit(cache=True, parallel=PARALLEL)
def velocity_command(
    pos: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    nbr_idx: npt.NDArray[np.int64],
    nbr_dist: npt.NDArray[np.float64],
    nbr_count: npt.NDArray[np.int64],
    received: bool,
    nbr_rows: npt.NDArray[np.int64],
    table: npt.NDArray[np.float64],
    cylinders: npt.NDArray[np.float64],
    spheres: npt.NDArray[np.float64],
    arena: npt.NDArray[np.float64],
    use_arena: bool,
    r0_rep: float,
    p_rep: float,
    r0_fric: float,
    c_fric: float,
    v_fric: float,
    p_fric: float,
    a_fric: float,
    r0_shill: float,
    v_shill: float,
    p_shill: float,
    a_shill: float,
    friction_sign: float,
    mode: int,
    v_ref: float,
    u_ref: npt.NDArray[np.float64],
    x_goal: npt.NDArray[np.float64],
    noise: npt.NDArray[np.float64],
    max_v: float,
    max_a: float,
    dt: float,
) -> npt.NDArray[np.float64]:
    """(N, 3) velocity commands, NED [m/s]: v_rep + v_fric + v_wall + v_obs of spec §6.2–6.5,
    plus the navigation term (``mode`` a code of ``NAVIGATION_MODES``) and ``noise`` ((N, 3),
    or (0, 3) for none), then the caps (``inf``: none).

    ``friction_sign`` is +1 for SwarmLab's (v_i - v_j) direction and -1 for (v_j - v_i).
    ``nbr_dist`` holds d_ij = |p_j - p_i| of the neighbour sets (``Neighbours.dist``, not
    recomputed). With ``received``, what i received from neighbour m is row nbr_rows[i, m] of
    ``table`` ((M, 6), position and velocity; ``common.received_states``), not pos[j], vel[j].
    Chunks of agents run in parallel (sim.parallel).
    """
    n = pos.shape[0]
    out = np.zeros((n, 3))
    chunks = n_chunks(n)
    for chunk in numba.prange(chunks):  # agents are independent; one scratch per chunk
        shill_vel = np.empty(3)
        start, stop = chunk_range(n, chunks, chunk)
        for i in range(start, stop):
            _neighbour_terms(
                out, i, pos, vel, nbr_idx, nbr_dist, nbr_count, received, nbr_rows, table,
                r0_rep, p_rep, r0_fric, c_fric, v_fric, p_fric, a_fric, friction_sign,
            )  # fmt: skip
            _shill_terms(
                out, i, pos, vel, shill_vel, cylinders, spheres, arena, use_arena, r0_shill,
                v_shill, p_shill, a_shill,
            )  # fmt: skip
            add_navigation_row(out, i, pos, vel, mode, v_ref, u_ref, x_goal)
            if noise.shape[0] > 0:
                for q in range(3):
                    out[i, q] += noise[i, q]
            saturate_row(out, vel, i, max_v, max_a, dt)
    return out


@numba.njit(cache=True, inline="always")
def _neighbour_terms(
    out: npt.NDArray[np.float64],
    i: int,
    pos: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    nbr_idx: npt.NDArray[np.int64],
    nbr_dist: npt.NDArray[np.float64],
    nbr_count: npt.NDArray[np.int64],
    received: bool,
    nbr_rows: npt.NDArray[np.int64],
    table: npt.NDArray[np.float64],
    r0_rep: float,
    p_rep: float,
    r0_fric: float,
    c_fric: float,
    v_fric: float,
    p_fric: float,
    a_fric: float,
    friction_sign: float,
) -> None:
    """out[i] = v_rep + v_fric of agent i over its neighbours j (spec §6.2, §6.3):

        v_rep = Σ_j p_rep (d_ij − r0_rep) (p_j − p_i)/d_ij,
        v_fric = Σ_j s C_fric (v_ij − t_ij) (v_i − v_j)/v_ij  where v_ij > t_ij,

    with v_ij = |v_i − v_j|, t_ij = max(D(d_ij − r0_fric, a_fric, p_fric), v_fric) and s the
    ``friction_sign``; one sum over the neighbours, in that order, per axis. With
    ``received``, p_j and v_j are row nbr_rows[i, m] of ``table`` (see ``velocity_command``).
    """
    xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
    vxi, vyi, vzi = vel[i, 0], vel[i, 1], vel[i, 2]
    ox = 0.0
    oy = 0.0
    oz = 0.0
    for m in range(nbr_count[i]):
        px, py, pz, wx, wy, wz = neighbour_state(
            i, m, pos, vel, nbr_idx, received, nbr_rows, table, False
        )
        dx = px - xi
        dy = py - yi
        dz = pz - zi
        d = nbr_dist[i, m]
        g = p_rep * (d - r0_rep) / d
        ox += g * dx
        oy += g * dy
        oz += g * dz
        ux = vxi - wx
        uy = vyi - wy
        uz = vzi - wz
        v_ij = math.sqrt(ux * ux + uy * uy + uz * uz)
        limit = max(braking_curve(d - r0_fric, a_fric, p_fric), v_fric)
        g = friction_sign * c_fric * (v_ij - limit) / v_ij if v_ij > limit else 0.0
        ox += g * ux
        oy += g * uy
        oz += g * uz
    out[i, 0] = ox
    out[i, 1] = oy
    out[i, 2] = oz


@numba.njit(cache=True, inline="always")
def _shill_terms(
    out: npt.NDArray[np.float64],
    i: int,
    pos: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    shill_vel: npt.NDArray[np.float64],
    cylinders: npt.NDArray[np.float64],
    spheres: npt.NDArray[np.float64],
    arena: npt.NDArray[np.float64],
    use_arena: bool,
    r0_shill: float,
    v_shill: float,
    p_shill: float,
    a_shill: float,
) -> None:
    """Add v_wall + v_obs of agent i to out[i] (spec §6.4, §6.5): a shill agent per arena wall
    (moving inwards along the axis) and per sphere or cylinder (moving away from its centre,
    horizontally for a cylinder) at speed v_shill, each adding

        (v_s − v_i) (v_is − t_is)/v_is  where v_is = |v_i − v_s| > t_is = D(d_is − r0_shill,
        a_shill, p_shill),

    d_is the distance to the wall or to the obstacle's surface; ``shill_vel`` is scratch (3,).
    """
    if use_arena:
        for k in range(3):
            for side in range(2):
                shill_vel[:] = 0.0
                shill_vel[k] = v_shill if side == 0 else -v_shill
                dist = abs(pos[i, k] - arena[k, side])
                _shill(out, i, vel[i], shill_vel, 3, dist, r0_shill, a_shill, p_shill)
    for s in range(spheres.shape[0]):
        ex = pos[i, 0] - spheres[s, 0]
        ey = pos[i, 1] - spheres[s, 1]
        ez = pos[i, 2] - spheres[s, 2]
        dc = math.sqrt(ex * ex + ey * ey + ez * ez)
        if dc == 0.0:
            continue
        shill_vel[0] = v_shill * ex / dc
        shill_vel[1] = v_shill * ey / dc
        shill_vel[2] = v_shill * ez / dc
        _shill(out, i, vel[i], shill_vel, 3, dc - spheres[s, 3], r0_shill, a_shill, p_shill)
    for c in range(cylinders.shape[0]):
        ex = pos[i, 0] - cylinders[c, 0]
        ey = pos[i, 1] - cylinders[c, 1]
        dc = math.sqrt(ex * ex + ey * ey)
        if dc == 0.0:
            continue
        shill_vel[0] = v_shill * ex / dc
        shill_vel[1] = v_shill * ey / dc
        shill_vel[2] = 0.0
        _shill(out, i, vel[i], shill_vel, 2, dc - cylinders[c, 2], r0_shill, a_shill, p_shill)


@register_algorithm(
    "vasarhelyi",
    params_model=VasarhelyiParams,
    section="vasarhelyi",
    description="Vasarhelyi et al. 2018 as coded in SwarmLab: springs, friction, shill agents",
)
def vasarhelyi(inp: AlgorithmInput) -> npt.NDArray[np.float64]:
    """Velocity commands (N, 3) [m/s], NED, of SwarmLab's Vasarhelyi algorithm (spec §6)."""
    p: VasarhelyiParams = inp.params
    swarm = inp.swarm
    world = inp.world
    mode, u_ref, x_goal = navigation_args(swarm)
    received, nbr_rows, table = received_states(inp)
    return velocity_command(
        inp.pos,
        inp.vel,
        inp.neighbours.idx,
        inp.neighbours.dist,
        inp.neighbours.count,
        received,
        nbr_rows,
        table,
        world.cylinders,
        world.spheres,
        NO_ARENA if world.arena is None else world.arena,
        world.arena is not None,
        swarm.d_ref if p.r0_rep is None else p.r0_rep,
        p.p_rep,
        p.r0_fric,
        p.c_fric,
        p.v_fric,
        p.p_fric,
        p.a_fric,
        p.r0_shill,
        p.v_shill,
        p.p_shill,
        p.a_shill,
        1.0 if inp.quirks.friction == "anti_alignment" else -1.0,
        mode,
        swarm.v_ref,
        u_ref,
        x_goal,
        noise(inp.vel.shape, swarm.c_r, inp.rng),
        math.inf if swarm.max_v is None else swarm.max_v,
        math.inf if swarm.max_a is None else swarm.max_a,
        inp.dt,
    )
