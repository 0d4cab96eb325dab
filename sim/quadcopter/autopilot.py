"""Quadcopter autopilots, vectorised over drones: PID (spec §12.1), velocity autopilot
(version 2, the swarm's, §12.2), attitude autopilot (version 1, §12.3) and mixer (§12.4).

PID memory is an array (..., 4, L) for L loops: rows integrator I, filtered derivative D,
previous error e_prev and previous command y_c,prev, all zero after a reset. SwarmLab resets
every loop at t = 0 (and on an altitude-state change, which never happens), so a memory
built once at the start is the whole reset logic.

Q11: SwarmLab feeds the body rates, already in rad/s, through a second π/180 before the
derivative term. ``rate_feedback="swarmlab"`` keeps it (the reference trajectories need it);
``"per_step"`` feeds ω T_s instead, the per-step change that matches the command difference.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from sim.quadcopter.gains import QuadGains
from sim.quadcopter.params import QuadcopterParams

Array = npt.NDArray[np.float64]
ArrayLike = Array | float

VELOCITY_LOOPS = ("vn_pitch", "ve_roll", "vd_thrust")
"""Columns of the velocity autopilot's outer memory: north→θ_c, east→φ_c, down→thrust."""

ATTITUDE_LOOPS = ("roll_torque", "pitch_torque", "yaw_torque")
"""Columns of the attitude (torque) loops' memory: φ, θ, ψ."""


def new_pid_memory(n_agents: int, n_loops: int = 3) -> Array:
    """A reset memory (n_agents, 4, n_loops): I, D, e_prev, y_c,prev all zero."""
    return np.zeros((n_agents, 4, n_loops))


def pid_step(
    memory: Array,
    y_c: Array,
    y: Array,
    dy: Array | None,
    *,
    kp: ArrayLike,
    ki: ArrayLike,
    kd: ArrayLike,
    limit: ArrayLike,
    ts: float,
    tau: float,
) -> tuple[Array, Array]:
    """One step of SwarmLab's discrete PID (spec §12.1) for every drone and loop.

    Args:
        memory: (..., 4, L) loop memory (I, D, e_prev, y_c,prev), see the module docstring.
        y_c, y: (..., L) command and measurement.
        dy: (..., L) measured rate, or None for SwarmLab's "no rate" (±Inf).
        kp, ki, kd, limit: gains and symmetric output limit, scalars or (L,) per loop.
        ts: sample time T_s [s]; tau: derivative-filter time constant [s].

    Returns:
        The saturated output (..., L) and the new memory.

    Steps: e = y_c − y; I += T_s (e + dy/2) with a rate (sic), else (T_s/2)(e + e_prev);
    where k_d ≠ 0, Δ = (y_c − y_c,prev) − dy (rate) or e − e_prev (no rate), updating the
    matching previous value, and D = (2τ − T_s)/(2τ + T_s) D + 2/(2τ + T_s) Δ;
    u = clip(k_p e + k_i I + k_d D, ±limit); where k_i ≠ 0, I += (T_s/k_i)(u − u_unsat).
    """
    integ, diff, e_prev, yc_prev = (memory[..., k, :] for k in range(4))
    kp, ki, kd, limit = (np.asarray(v, dtype=np.float64) for v in (kp, ki, kd, limit))
    err = y_c - y
    if dy is not None:
        integ = integ + ts * (err + dy / 2)
        delta_err = (y_c - yc_prev) - dy
        new_yc_prev = np.where(kd != 0, y_c, yc_prev)
        new_e_prev = e_prev
    else:
        integ = integ + (ts / 2) * (err + e_prev)
        delta_err = err - e_prev
        new_e_prev = np.where(kd != 0, err, e_prev)
        new_yc_prev = yc_prev
    filtered = (2 * tau - ts) / (2 * tau + ts) * diff + 2 / (2 * tau + ts) * delta_err
    diff = np.where(kd != 0, filtered, diff)
    u_unsat = kp * err + ki * integ + kd * diff
    u = np.clip(u_unsat, -limit, limit)
    safe_ki = np.where(ki != 0, ki, 1.0)
    integ = np.where(ki != 0, integ + ts / safe_ki * (u - u_unsat), integ)
    return u, np.stack([integ, diff, new_e_prev, new_yc_prev], axis=-2)


def mixer(thrust: Array, torque: Array, p: QuadcopterParams) -> Array:
    """Motor speeds δ (N, 4) in [0, δ_max] for thrust T (N,) [N] and torques (N, 3) [N m].

    ω1² = T/(4C) + τ_θ/(2Cl) − τ_ψ/(4CD); ω2² = T/(4C) − τ_φ/(2Cl) + τ_ψ/(4CD);
    ω3² = T/(4C) − τ_θ/(2Cl) − τ_ψ/(4CD); ω4² = T/(4C) + τ_φ/(2Cl) + τ_ψ/(4CD);
    δ_i = √max(ω_i², 0)/k_omega, clipped to [0, δ_max] (spec §12.4). Inverts the moment
    equations of §11.3 when no motor saturates.
    """
    base = thrust / (4 * p.C_prop)
    roll = torque[:, 0] / (2 * p.C_prop * p.l_arm)
    pitch = torque[:, 1] / (2 * p.C_prop * p.l_arm)
    yaw = torque[:, 2] / (4 * p.CD)
    omega_sq = np.stack(
        [base + pitch - yaw, base - roll + yaw, base - pitch - yaw, base + roll + yaw], axis=1
    )
    delta = np.sqrt(np.maximum(omega_sq, 0.0)) / p.k_omega
    return np.clip(delta, 0.0, p.delta_max)


def rate_feedback(rates: Array, mode: Literal["swarmlab", "per_step"], ts: float) -> Array:
    """The rate fed to the attitude loops' derivative: ω π/180 (SwarmLab, Q11) or ω T_s."""
    if mode == "swarmlab":
        return rates / 180 * np.pi
    return rates * ts


class AutopilotOutput(NamedTuple):
    """Motor speeds (N, 4), commanded attitude (N, 3) [rad], thrust (N,) [N], memories."""

    delta: Array
    attitude_command: Array
    thrust: Array
    outer_memory: Array
    attitude_memory: Array


def _torque_loops(
    attitude_command: Array,
    attitude: Array,
    rates: Array,
    memory: Array,
    g: QuadGains,
    p: QuadcopterParams,
    ts: float,
) -> tuple[Array, Array]:
    """Roll, pitch and yaw torque loops (PD with rate, limit ±torque_max)."""
    return pid_step(
        memory,
        attitude_command,
        attitude,
        rate_feedback(rates, p.rate_feedback, ts),
        kp=np.array([g.kp_phi, g.kp_theta, g.kp_psi]),
        ki=0.0,
        kd=np.array([g.kd_phi, g.kd_theta, g.kd_psi]),
        limit=p.torque_max,
        ts=ts,
        tau=p.tau_d,
    )


def velocity_autopilot(
    vel_command: Array,
    psi_command: ArrayLike,
    vel_ned: Array,
    attitude: Array,
    rates: Array,
    outer_memory: Array,
    attitude_memory: Array,
    g: QuadGains,
    p: QuadcopterParams,
    ts: float,
) -> AutopilotOutput:
    """SwarmLab's velocity autopilot (version 2, spec §12.2) for N drones.

    Args:
        vel_command: (N, 3) commanded NED velocity [m/s]; psi_command: yaw command [rad].
        vel_ned: (N, 3) measured NED velocity R v_b [m/s]; attitude (N, 3) [rad]; rates
            (N, 3) body rates [rad/s].
        outer_memory: (N, 4, 3) memory of the vn→θ_c, ve→φ_c, vd→T loops.
        attitude_memory: (N, 4, 3) memory of the roll, pitch, yaw torque loops.

    Loops: T = PI(v_d,c, v_d; limit thrust_max); φ_c = PI(v_e,c, v_e; ±φ_max);
    θ_c = PI(v_n,c, v_n; ±θ_max); torques = PD(attitude command, attitude, rate); then the
    mixer.
    """
    outer, outer_memory = pid_step(
        outer_memory,
        vel_command,
        vel_ned,
        None,
        kp=np.array([g.kp_vn, g.kp_ve, g.kp_vd]),
        ki=np.array([g.ki_vn, g.ki_ve, g.ki_vd]),
        kd=0.0,
        limit=np.array([g.theta_max, g.phi_max, p.thrust_max]),
        ts=ts,
        tau=p.tau_d,
    )
    psi_c = np.broadcast_to(np.asarray(psi_command, dtype=np.float64), outer[:, 0].shape)
    att_cmd = np.stack([outer[:, 1], outer[:, 0], psi_c], axis=1)
    torque, attitude_memory = _torque_loops(att_cmd, attitude, rates, attitude_memory, g, p, ts)
    thrust = outer[:, 2]
    return AutopilotOutput(mixer(thrust, torque, p), att_cmd, thrust, outer_memory, attitude_memory)


def attitude_autopilot(
    command: Array,
    altitude: Array,
    attitude: Array,
    rates: Array,
    altitude_memory: Array,
    attitude_memory: Array,
    g: QuadGains,
    p: QuadcopterParams,
    ts: float,
) -> AutopilotOutput:
    """SwarmLab's attitude autopilot (version 1, spec §12.3) for N drones.

    Args:
        command: (N, 4) commands (h_c [m], φ_c, θ_c, ψ_c [rad]).
        altitude: (N,) altitude h = −p_d [m]; attitude (N, 3) [rad]; rates (N, 3) [rad/s].
        altitude_memory: (N, 4, 1) memory of the altitude→thrust PID (no rate).
        attitude_memory: (N, 4, 3) memory of the torque loops.

    Thrust = PID(h_c, h; kp_h, ki_h, kd_h; limit thrust_max), then the torque loops on the
    commanded attitude and the mixer.
    """
    thrust, altitude_memory = pid_step(
        altitude_memory,
        command[:, :1],
        altitude[:, None],
        None,
        kp=g.kp_h,
        ki=g.ki_h,
        kd=g.kd_h,
        limit=p.thrust_max,
        ts=ts,
        tau=p.tau_d,
    )
    att_cmd = np.array(command[:, 1:4], dtype=np.float64)
    torque, attitude_memory = _torque_loops(att_cmd, attitude, rates, attitude_memory, g, p, ts)
    return AutopilotOutput(
        mixer(thrust[:, 0], torque, p), att_cmd, thrust[:, 0], altitude_memory, attitude_memory
    )
