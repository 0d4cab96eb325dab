"""Olfati-Saber's flocking algorithm as coded in SwarmLab (spec §7). Output: v + dt a.

Positions and velocities are turned to (north, east, up) first, as SwarmLab does. For agent i
the acceleration a sums, each with its equations in its function's docstring:

- position matching with the lattice potential (§7.1, §7.2) and, with migration off, velocity
  matching (§7.3; SwarmLab's linear-indexing bug Q3 on request): :func:`_neighbour_terms`,
  on the pair gain φ = d/dz[ρ ψ] of :func:`pair_gain`;
- the arena's sinusoidal push (§7.4): :func:`_arena_terms`;
- obstacles as beta-agents and gamma points (§7.5, quirk Q10 kept: it shapes the paper's
  results): :func:`_beta_agent`;
- migration a_vm = c_vm (v_ref u_ref − v_i) (§7.3), in :func:`velocity_command`.

v_cmd = v + dt a; noise; caps only with ``quirks.olfati_saturation`` (SwarmLab never caps,
Q1). Distances are Euclidean throughout (no sigma-norm).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from sim._params import FrozenModel, param
from sim.algorithms.common import (
    NO_ARENA,
    neighbour_state,
    noise,
    received_states,
    saturate_row,
)
from sim.algorithms.registry import AlgorithmInput, register_algorithm
from sim.parallel import PARALLEL

UP = np.array([1.0, 1.0, -1.0])
"""Multiplying a NED vector by UP gives (north, east, up) and back."""

ARENA_WIDTH = 1.5
"""Width d_arena of the arena walls' ramp [m] (spec §20.2)."""
ARENA_PUSH = 10.0
"""Push c_arena of the arena walls [m/s²] (spec §20.2)."""


class OlfatiSaberParams(FrozenModel):
    """Gains of Olfati-Saber's algorithm (spec §20.4); d_ref and r come from the swarm."""

    c_vm: float = param(
        3.0,
        "Velocity matching / migration gain",
        title="Velocity matching gain",
        unit="1/s",
        ge=0,
        live=True,
    )
    a: float = param(
        1.0, "Attraction asymptote a", title="Attraction strength", unit="m/s^2", gt=0, live=True
    )
    b: float = param(
        5.0, "Repulsion asymptote b", title="Repulsion strength", unit="m/s^2", gt=0, live=True
    )
    delta: float = param(
        0.2,
        "Bump function: start of the decay, fraction of r",
        title="Start of the neighbour fade",
        gt=0,
        lt=1,
        live=True,
    )
    k: float = param(
        2.0,
        "Bump function exponent",
        title="Steepness of the neighbour fade",
        gt=0,
        le=10,
        live=True,
    )
    r0: float = param(
        10.0,
        "Obstacle interaction range from the surface",
        title="Obstacle range",
        unit="m",
        gt=0,
        live=True,
    )
    lambda_: float = param(
        1.0,
        "Offset of the gamma point from an obstacle centre",
        title="Obstacle aim offset",
        unit="m",
        ge=0,
        live=True,
    )
    c_pm_obs: float = param(
        5.0, "Obstacle position gain", title="Obstacle position gain", ge=0, live=True
    )
    c_vm_obs: float | None = param(
        None,
        "Obstacle velocity gain (None: c_vm)",
        title="Obstacle velocity gain",
        toggle="Own obstacle velocity gain",
        unit="1/s",
        ge=0,
        live=True,
    )


@numba.njit(cache=True)
def sigmoid_offset(a: float, b: float) -> float:
    """c = (b - a)/(2 sqrt(a b)) of spec §7.1, the shift that puts psi's zero at d_ref [m]."""
    return (b - a) / (2.0 * math.sqrt(a * b))


@numba.njit(cache=True)
def psi(z: float, a: float, b: float, d_ref: float) -> float:
    """Potential psi(z) of spec §7.1 [m²/s²]; psi(d_ref) = 0."""
    return _psi(z, a, b, d_ref, sigmoid_offset(a, b))


@numba.njit(cache=True)
def psi_prime(z: float, a: float, b: float, d_ref: float) -> float:
    """Action function psi'(z) of spec §7.1 [m/s²]: 0 at d_ref, -> a far, -> -b near."""
    return _psi_prime(z, a, b, d_ref, sigmoid_offset(a, b))


@numba.njit(cache=True, inline="always")
def _psi(z: float, a: float, b: float, d_ref: float, c: float) -> float:
    """psi(z) given c = sigmoid_offset(a, b)."""
    s = z - d_ref + c
    return 0.5 * (
        (a + b) * (math.sqrt(1.0 + s * s) - math.sqrt(1.0 + c * c)) + (a - b) * (z - d_ref)
    )


@numba.njit(cache=True, inline="always")
def _psi_prime(z: float, a: float, b: float, d_ref: float, c: float) -> float:
    """psi'(z) given c = sigmoid_offset(a, b)."""
    s = z - d_ref + c
    return 0.5 * ((a + b) * s / math.sqrt(1.0 + s * s) + (a - b))


@numba.njit(cache=True)
def bump(s: float, delta: float, k: float) -> float:
    """Bump rho on the normalised argument s = z/r: 1 below delta, smooth to 0 at 1 (§7.1)."""
    if s < delta:
        return 1.0
    if s < 1.0:
        return (0.5 * (1.0 + math.cos(math.pi * (s - delta) / (1.0 - delta)))) ** k
    return 0.0


@numba.njit(cache=True)
def bump_slope(s: float, delta: float, k: float) -> float:
    """d rho / d s inside (delta, 1), 0 elsewhere (§7.1)."""
    if s <= delta or s >= 1.0:
        return 0.0
    theta = math.pi * (s - delta) / (1.0 - delta)
    return (
        -(math.pi * k / (2.0**k * (1.0 - delta)))
        * (1.0 + math.cos(theta)) ** (k - 1.0)
        * math.sin(theta)
    )


@numba.njit(cache=True)
def pair_gain(
    z: float, a: float, b: float, d_ref: float, r: float, delta: float, k: float
) -> float:
    """phi(z) = rho'(z/r) psi(z)/r + rho(z/r) psi'(z) = d/dz[rho psi] [m/s²] (§7.1).

    Where the bump is flat (z/r <= delta: rho = 1, rho' = 0; z/r >= 1: both 0) the product
    with psi, which is finite, is skipped: same value, a third of the cost.
    """
    return _pair_gain(z, a, b, d_ref, r, delta, k, sigmoid_offset(a, b))


@numba.njit(cache=True, inline="always")
def _pair_gain(
    z: float, a: float, b: float, d_ref: float, r: float, delta: float, k: float, c: float
) -> float:
    """phi(z) given c = sigmoid_offset(a, b) (the kernel computes c once per step)."""
    s = z / r
    if s <= delta:
        return _psi_prime(z, a, b, d_ref, c)
    if s >= 1.0:
        return 0.0
    slope_term = bump_slope(s, delta, k) * _psi(z, a, b, d_ref, c) / r
    return slope_term + bump(s, delta, k) * _psi_prime(z, a, b, d_ref, c)


@numba.njit(cache=True)
def _beta_agent(
    acc: npt.NDArray[np.float64],
    p: npt.NDArray[np.float64],
    v: npt.NDArray[np.float64],
    centre: npt.NDArray[np.float64],
    radius: float,
    u_ref: npt.NDArray[np.float64],
    dim: int,
    r0: float,
    lam: float,
    c_pm_obs: float,
    c_vm_obs: float,
    a: float,
    b: float,
    d_ref: float,
    r: float,
    delta: float,
    k: float,
) -> None:
    """Add one obstacle's beta-agent and gamma-point terms to acc on ``dim`` axes (§7.5).

    With c the obstacle's centre, R its radius, d = |p − c| − R the distance to its surface
    (nothing beyond r0), μ = R/(R + d), the beta-agent at q̂ = μ p + (1 − μ) c moving at
    p̂ = μ v − R (μ̇/μ) (q̂ − p)/d, and the gamma point γ = c + λ u_ref at d_γ = |γ − p|:

        acc += c_pm_obs ρ(d/r0/r) [φ(d − d_ref) (q̂ − p)/d + φ(d_γ − d_ref) (γ − p)/d_γ]
               + c_vm_obs (p̂ − v)

    (SwarmLab's bump argument d/r0 against δ r and its shift by d_ref, quirk Q10).
    """
    dc = 0.0
    for q in range(dim):
        dc += (p[q] - centre[q]) ** 2
    dc = math.sqrt(dc)
    d = dc - radius
    if d >= r0 or d == 0.0 or dc == 0.0:
        return
    mu = radius / (radius + d)
    q_hat = np.empty(dim)
    v_dot = 0.0
    for q in range(dim):
        q_hat[q] = mu * p[q] + (1.0 - mu) * centre[q] - p[q]  # q_hat - p
        v_dot += v[q] * q_hat[q]
    mu_dot = radius * (v_dot / d) / (radius + d) ** 2
    dg = 0.0
    for q in range(dim):
        dg += (centre[q] + lam * u_ref[q] - p[q]) ** 2
    dg = math.sqrt(dg)
    # SwarmLab evaluates the bump on d/r0 against delta * r, which is always 1 (Q10)
    weight = c_pm_obs * bump(d / r0 / r, delta, k)
    g_q = pair_gain(d - d_ref, a, b, d_ref, r, delta, k) / d
    g_g = pair_gain(dg - d_ref, a, b, d_ref, r, delta, k) / dg if dg > 0.0 else 0.0
    for q in range(dim):
        p_hat = mu * v[q] - radius * (mu_dot / mu) * q_hat[q] / d
        gp = centre[q] + lam * u_ref[q] - p[q]
        acc[q] += weight * (g_q * q_hat[q] + g_g * gp) + c_vm_obs * (p_hat - v[q])


@numba.njit(cache=True, parallel=PARALLEL)
def velocity_command(
    pos_ned: npt.NDArray[np.float64],
    vel_ned: npt.NDArray[np.float64],
    nbr_idx: npt.NDArray[np.int64],
    nbr_dist: npt.NDArray[np.float64],
    nbr_count: npt.NDArray[np.int64],
    received: bool,
    nbr_rows: npt.NDArray[np.int64],
    table: npt.NDArray[np.float64],
    cylinders: npt.NDArray[np.float64],
    spheres_ned: npt.NDArray[np.float64],
    arena_ned: npt.NDArray[np.float64],
    use_arena: bool,
    arena_swarmlab_ramp: bool,
    z_up_geometry: bool,
    u_ref_ned: npt.NDArray[np.float64],
    velocity_matching: int,
    migration: bool,
    v_ref: float,
    a: float,
    b: float,
    d_ref: float,
    r: float,
    delta: float,
    k: float,
    c_vm: float,
    r0: float,
    lam: float,
    c_pm_obs: float,
    c_vm_obs: float,
    dt: float,
    noise: npt.NDArray[np.float64],
    max_v: float,
    max_a: float,
) -> npt.NDArray[np.float64]:
    """(N, 3) velocity commands, NED [m/s]: v + dt a in (north, east, up), back to NED, plus
    ``noise`` ((N, 3), or (0, 3) for none), then the caps (``inf``: none).

    a = a_pm + a_vm(neighbours) + a_wall + a_obs [m/s²], plus c_vm (v_ref u_ref - v) with
    ``migration``. Inputs are NED; they are turned to (north, east, up), and so are the
    spheres (S, 4) and the arena (3, 2, rows (low, high) per axis) unless ``z_up_geometry``
    (SwarmLab reads them as 'up' already, quirk Q9). ``velocity_matching``: 0 none (migration
    supplies the navigation term), 1 c_vm sum_j (v_j - v_i), 2 SwarmLab's linear-indexing
    variant (Q3): c_vm times element j (column-major) of the 3 x N matrix V - v_i, added to
    all axes. ``nbr_dist`` holds |p_j - p_i| of the neighbour sets (``Neighbours.dist``, not
    recomputed). With ``received``, neighbour m of i is row nbr_rows[i, m] of ``table`` ((M, 6)
    NED states, ``common.received_states``). Agents run in parallel (sim.parallel).
    """
    n = pos_ned.shape[0]
    pos = np.empty((n, 3))
    vel = np.empty((n, 3))
    for i in numba.prange(n):
        for q in range(3):
            pos[i, q] = pos_ned[i, q] * UP[q]
            vel[i, q] = vel_ned[i, q] * UP[q]
    u_ref = u_ref_ned * UP
    spheres, arena = _geometry_up(spheres_ned, arena_ned, z_up_geometry)
    noisy, offset = noise.shape[0] > 0, sigmoid_offset(a, b)
    cmd = np.empty((n, 3))
    out = np.zeros((n, 3))  # the acceleration, (north, east, up)
    for i in numba.prange(n):
        _neighbour_terms(
            out, i, pos, vel, nbr_idx, nbr_dist, nbr_count, received, nbr_rows, table,
            velocity_matching, a, b, d_ref, r, delta, k, offset, c_vm,
        )  # fmt: skip
        if use_arena:
            _arena_terms(out, i, pos, arena, arena_swarmlab_ramp)
        _obstacle_terms(
            out, i, pos, vel, spheres, cylinders, u_ref, r0, lam, c_pm_obs, c_vm_obs, a, b,
            d_ref, r, delta, k,
        )  # fmt: skip
        for q in range(3):
            acc_q = out[i, q]
            if migration:
                acc_q += c_vm * (v_ref * u_ref[q] - vel[i, q])
            cmd[i, q] = (vel[i, q] + dt * acc_q) * UP[q]
            if noisy:
                cmd[i, q] += noise[i, q]
        saturate_row(cmd, vel_ned, i, max_v, max_a, dt)
    return cmd


@numba.njit(cache=True)
def _geometry_up(
    spheres_ned: npt.NDArray[np.float64], arena_ned: npt.NDArray[np.float64], z_up: bool
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Copies of the spheres (S, 4) and the arena (3, 2) in (north, east, up); with ``z_up``
    (quirk Q9: SwarmLab reads them as 'up' already) unchanged."""
    spheres = spheres_ned.copy()
    arena = arena_ned.copy()
    if not z_up:
        spheres[:, 2] *= -1.0
        arena[2, 0] = -arena_ned[2, 1]
        arena[2, 1] = -arena_ned[2, 0]
    return spheres, arena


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
    velocity_matching: int,
    a: float,
    b: float,
    d_ref: float,
    r: float,
    delta: float,
    k: float,
    offset: float,
    c_vm: float,
) -> None:
    """out[i] = a_pm (+ velocity matching) of agent i over its neighbours j (spec §7.2, §7.3):

        a_pm = Σ_j φ(d_ij) (p_j − p_i)/d_ij,   φ = d/dz[ρ(z/r) ψ(z)] (``pair_gain``),
        matching (``velocity_matching`` 1): c_vm Σ_j (v_j − v_i);
        SwarmLab's variant (2, quirk Q3): c_vm Σ_j (element j, column-major, of the 3 x N
        matrix V − v_i) on every axis.

    ``offset`` is ``sigmoid_offset(a, b)``; one sum over the neighbours, in that order. With
    ``received``, p_j and v_j are row nbr_rows[i, m] of ``table`` turned to (north, east, up)
    (the Q3 variant still reads row j // 3 of ``vel``).
    """
    xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
    ox = 0.0
    oy = 0.0
    oz = 0.0
    for m in range(nbr_count[i]):
        j = nbr_idx[i, m]
        # a received row is NED: table_up turns it to (north, east, up), as pos and vel are
        px, py, pz, wx, wy, wz = neighbour_state(
            i, m, pos, vel, nbr_idx, received, nbr_rows, table, True
        )
        dx = px - xi
        dy = py - yi
        dz = pz - zi
        d = nbr_dist[i, m]
        g = _pair_gain(d, a, b, d_ref, r, delta, k, offset) / d
        ox += g * dx
        oy += g * dy
        oz += g * dz
        if velocity_matching == 1:
            ox += c_vm * (wx - vel[i, 0])
            oy += c_vm * (wy - vel[i, 1])
            oz += c_vm * (wz - vel[i, 2])
        elif velocity_matching == 2:
            scalar = vel[j // 3, j % 3] - vel[i, j % 3]
            ox += c_vm * scalar
            oy += c_vm * scalar
            oz += c_vm * scalar
    out[i, 0] = ox
    out[i, 1] = oy
    out[i, 2] = oz


@numba.njit(cache=True, inline="always")
def _arena_terms(
    out: npt.NDArray[np.float64],
    i: int,
    pos: npt.NDArray[np.float64],
    arena: npt.NDArray[np.float64],
    arena_swarmlab_ramp: bool,
) -> None:
    """Add the arena push of agent i to out[i] (spec §7.4), per axis with walls [low, high]
    and c = ``ARENA_PUSH``, w = ``ARENA_WIDTH``:

        +c below low;  +c/2 (sin(π/w (x − low) + π/2) + 1) within w above low (SwarmLab's
        ramp uses x + low, ``arena_swarmlab_ramp``);  −c/2 (sin(π/w (x − high − w) − π/2) + 1)
        within w below high;  −c above high.
    """
    w = ARENA_WIDTH
    for q in range(3):
        x = pos[i, q]
        low = arena[q, 0]
        high = arena[q, 1]
        if x < low:
            out[i, q] += ARENA_PUSH
        elif low < x < low + w:
            shift = x + low if arena_swarmlab_ramp else x - low
            out[i, q] += ARENA_PUSH * 0.5 * (math.sin(math.pi / w * shift + math.pi / 2) + 1)
        if high - w < x < high:
            out[i, q] -= (
                ARENA_PUSH * 0.5 * (math.sin(math.pi / w * (x - high - w) - math.pi / 2) + 1)
            )
        elif x > high:
            out[i, q] -= ARENA_PUSH


@numba.njit(cache=True, inline="always")
def _obstacle_terms(
    out: npt.NDArray[np.float64],
    i: int,
    pos: npt.NDArray[np.float64],
    vel: npt.NDArray[np.float64],
    spheres: npt.NDArray[np.float64],
    cylinders: npt.NDArray[np.float64],
    u_ref: npt.NDArray[np.float64],
    r0: float,
    lam: float,
    c_pm_obs: float,
    c_vm_obs: float,
    a: float,
    b: float,
    d_ref: float,
    r: float,
    delta: float,
    k: float,
) -> None:
    """Add the beta-agent and gamma-point terms of every sphere (3-D) and cylinder
    (horizontal; a row (north, east, radius) gives the centre's first two axes) to out[i]
    (spec §7.5, :func:`_beta_agent`)."""
    for s in range(spheres.shape[0]):
        _beta_agent(
            out[i], pos[i], vel[i], spheres[s, :3], spheres[s, 3], u_ref, 3, r0, lam, c_pm_obs,
            c_vm_obs, a, b, d_ref, r, delta, k,
        )  # fmt: skip
    for c in range(cylinders.shape[0]):
        _beta_agent(
            out[i], pos[i], vel[i], cylinders[c], cylinders[c, 2], u_ref, 2, r0, lam, c_pm_obs,
            c_vm_obs, a, b, d_ref, r, delta, k,
        )  # fmt: skip


@register_algorithm(
    "olfati_saber",
    params_model=OlfatiSaberParams,
    section="olfati_saber",
    modes=("migration", "self_propulsion"),
    description="Olfati-Saber 2006 as coded in SwarmLab: lattice potential, beta-agents",
)
def olfati_saber(inp: AlgorithmInput) -> npt.NDArray[np.float64]:
    """Velocity commands (N, 3) [m/s], NED, of SwarmLab's Olfati-Saber algorithm (spec §7).

    Mode 'self_propulsion' means no migration: agents match their neighbours' velocities.
    """
    p: OlfatiSaberParams = inp.params
    swarm = inp.swarm
    world = inp.world
    migration = swarm.mode == "migration"
    matching = 0 if migration else (2 if inp.quirks.olfati_velocity_matching == "swarmlab" else 1)
    capped = inp.quirks.olfati_saturation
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
        inp.quirks.olfati_arena_ramp == "swarmlab",
        inp.quirks.olfati_z_up_geometry,
        np.asarray(swarm.u_ref, dtype=np.float64),
        matching,
        migration,
        swarm.v_ref,
        p.a,
        p.b,
        swarm.d_ref,
        math.inf if swarm.r is None else swarm.r,
        p.delta,
        p.k,
        p.c_vm,
        p.r0,
        p.lambda_,
        p.c_pm_obs,
        p.c_vm if p.c_vm_obs is None else p.c_vm_obs,
        inp.dt,
        noise(inp.vel.shape, swarm.c_r, inp.rng),
        math.inf if not capped or swarm.max_v is None else swarm.max_v,
        math.inf if not capped or swarm.max_a is None else swarm.max_a,
    )
