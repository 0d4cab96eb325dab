"""Compiled quadcopter swarm step: autopilot, forces, integration and battery fused per drone.

The same equations, in the same order, as the vectorised reference (``sim.quadcopter.model``,
``.autopilot``, ``.battery``): velocity autopilot version 2 (spec §12.2) with the PID of
§12.1 and the mixer of §12.4, forces and moments of §11.3 held over the step, ``n_substeps``
Bogacki–Shampine substeps with R and S frozen at the step start (§11.4, §26.1), battery
(§11.6). The results equal the reference to rounding (a few ulps per step).

The drone loop is serial: with numba's ``parallel=True`` the thread hand-off cost far more than
the work (about 12 ms per step at N = 64 on two cores, against 0.03 ms serial), and at
N = 1024 the serial kernel takes about 0.45 ms per step, a fraction of the swarm algorithm's
and the neighbour search's time. Division follows IEEE rules (numba's ``error_model="numpy"``),
so a degenerate state gives inf/NaN, which the simulation reports as a divergence.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numba
import numpy as np
import numpy.typing as npt

from sim.parallel import PARALLEL
from sim.quadcopter.gains import QuadGains, compute_gains
from sim.quadcopter.params import QuadcopterParams

Array = npt.NDArray[np.float64]

# Indices into the constants vector built by ``_constants``.
(
    _MASS,
    _GRAV,
    _RHO,
    _DRAG_AREA,
    _CK2,
    _L_ARM,
    _CD,
    _K_OMEGA,
    _C_PROP,
    _JY,
    _G1,
    _G2,
    _G3,
    _G4,
    _G5,
    _G6,
    _G7,
    _G8,
    _KP_VN,
    _KI_VN,
    _KP_VE,
    _KI_VE,
    _KP_VD,
    _KI_VD,
    _KP_PHI,
    _KD_PHI,
    _KP_THETA,
    _KD_THETA,
    _KP_PSI,
    _KD_PSI,
    _THETA_MAX,
    _PHI_MAX,
    _THRUST_MAX,
    _TORQUE_MAX,
    _DELTA_MAX,
    _TAU,
    _RATE_SWARMLAB,
    _N_SUB,
    _B_E0,
    _B_E1,
    _B_E2,
    _B_A,
    _B_B,
    _B_QF,
    _B_R,
    _B_BOARD,
    _B_P0,
    _B_P1,
    _B_P2,
    _B_P3,
    _B_P4,
    _N_CONST,
) = range(52)


def _constants_of(q: QuadcopterParams, g: QuadGains) -> Array:
    b = q.battery
    c = np.zeros(_N_CONST)
    values = {
        _MASS: q.mass,
        _GRAV: q.gravity,
        _RHO: q.rho,
        _DRAG_AREA: q.drag_area,
        _CK2: q.C_prop * q.k_omega**2,
        _L_ARM: q.l_arm,
        _CD: q.CD,
        _K_OMEGA: q.k_omega,
        _C_PROP: q.C_prop,
        _JY: q.J_y,
        _KP_VN: g.kp_vn,
        _KI_VN: g.ki_vn,
        _KP_VE: g.kp_ve,
        _KI_VE: g.ki_ve,
        _KP_VD: g.kp_vd,
        _KI_VD: g.ki_vd,
        _KP_PHI: g.kp_phi,
        _KD_PHI: g.kd_phi,
        _KP_THETA: g.kp_theta,
        _KD_THETA: g.kd_theta,
        _KP_PSI: g.kp_psi,
        _KD_PSI: g.kd_psi,
        _THETA_MAX: g.theta_max,
        _PHI_MAX: g.phi_max,
        _THRUST_MAX: q.thrust_max,
        _TORQUE_MAX: q.torque_max,
        _DELTA_MAX: q.delta_max,
        _TAU: q.tau_d,
        _RATE_SWARMLAB: 1.0 if q.rate_feedback == "swarmlab" else 0.0,
        _N_SUB: float(q.n_substeps),
        _B_E0: b.e0,
        _B_E1: b.e1,
        _B_E2: b.e2,
        _B_A: b.A,
        _B_B: b.B,
        _B_QF: b.Qf,
        _B_R: b.R,
        _B_BOARD: b.power_board,
        _B_P0: b.p0,
        _B_P1: b.p1,
        _B_P2: b.p2,
        _B_P3: b.p3,
        _B_P4: b.p4,
    }
    for index, value in values.items():
        c[index] = value
    c[_G1 : _G8 + 1] = g.gamma[1:9]
    return c


@lru_cache(maxsize=32)
def _constants(q: QuadcopterParams) -> Array:
    return _constants_of(q, compute_gains(q))


def quad_swarm_step(
    state: dict[str, Array],
    command: Array,
    vel_ned: Array,
    dt: float,
    q: QuadcopterParams,
) -> Array:
    """Advance every drone one step, updating the arrays of ``state`` in place.

    Args:
        state: contiguous float64 arrays ``pos`` (N, 3) NED [m] and the quadcopter extras of
            ``sim.dynamics.quadcopter`` (vel_body, attitude, rates, delta, attitude_command,
            thrust, pid_velocity, pid_attitude, battery_current, battery_charge,
            battery_voltage).
        command: (N, 3) NED velocity commands [m/s] (yaw command 0, as in the swarm).
        vel_ned: (N, 3) measured NED velocity R v_b at the step start [m/s].
        dt: step [s].

    Returns:
        The new NED velocity R(φ, θ, ψ) v_b (N, 3) [m/s].
    """
    vel_out = np.empty_like(vel_ned)
    _kernel(
        state["pos"],
        state["vel_body"],
        state["attitude"],
        state["rates"],
        state["delta"],
        state["attitude_command"],
        state["thrust"],
        state["pid_velocity"],
        state["pid_attitude"],
        state["battery_current"],
        state["battery_charge"],
        state["battery_voltage"],
        command,
        vel_ned,
        vel_out,
        dt,
        _constants(q),
    )
    return vel_out


@numba.njit(cache=True, inline="always", error_model="numpy")
def _pid(mem, i, j, y_c, y, dy, has_dy, kp, ki, kd, limit, ts, tau):
    """Scalar PID step of spec §12.1 on loop j of drone i (memory (N, 4, L))."""
    integ = mem[i, 0, j]
    diff = mem[i, 1, j]
    e_prev = mem[i, 2, j]
    yc_prev = mem[i, 3, j]
    err = y_c - y
    integ = integ + ts * (err + dy / 2) if has_dy else integ + (ts / 2) * (err + e_prev)
    if kd != 0:
        if has_dy:
            d_err = (y_c - yc_prev) - dy
            yc_prev = y_c
        else:
            d_err = err - e_prev
            e_prev = err
        diff = (2 * tau - ts) / (2 * tau + ts) * diff + 2 / (2 * tau + ts) * d_err
    u_unsat = kp * err + ki * integ + kd * diff
    u = min(max(u_unsat, -limit), limit)
    if ki != 0:
        integ = integ + ts / ki * (u - u_unsat)
    mem[i, 0, j] = integ
    mem[i, 1, j] = diff
    mem[i, 2, j] = e_prev
    mem[i, 3, j] = yc_prev
    return u


@numba.njit(cache=True, error_model="numpy", parallel=PARALLEL)
def _kernel(
    pos,
    vel_body,
    att,
    rates,
    delta,
    att_cmd,
    thrust,
    pid_v,
    pid_a,
    b_cur,
    b_charge,
    b_volt,
    command,
    vel_ned,
    vel_out,
    dt,
    c,
):
    n = pos.shape[0]
    n_sub = int(c[_N_SUB])
    h = dt / n_sub
    mass = c[_MASS]
    ck2 = c[_CK2]
    tau = c[_TAU]
    g1, g2, g3, g4 = c[_G1], c[_G2], c[_G3], c[_G4]
    g5, g6, g7, g8 = c[_G5], c[_G6], c[_G7], c[_G8]
    jy = c[_JY]
    for i in numba.prange(n):  # drones are independent (sim.parallel)
        phi, theta, psi = att[i, 0], att[i, 1], att[i, 2]
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        sp, cp = math.sin(psi), math.cos(psi)
        tt = math.tan(theta)
        r00 = ct * cp
        r01 = sf * st * cp - cf * sp
        r02 = cf * st * cp + sf * sp
        r10 = ct * sp
        r11 = sf * st * sp + cf * cp
        r12 = cf * st * sp - sf * cp
        r20 = -st
        r21 = sf * ct
        r22 = cf * ct
        s01, s02 = sf * tt, cf * tt
        s11, s12 = cf, -sf
        s21, s22 = sf / ct, cf / ct

        # Velocity autopilot (spec §12.2): outer PI loops, then PD torque loops, mixer.
        theta_c = _pid(
            pid_v, i, 0, command[i, 0], vel_ned[i, 0], 0.0, False,
            c[_KP_VN], c[_KI_VN], 0.0, c[_THETA_MAX], dt, tau,
        )  # fmt: skip
        phi_c = _pid(
            pid_v, i, 1, command[i, 1], vel_ned[i, 1], 0.0, False,
            c[_KP_VE], c[_KI_VE], 0.0, c[_PHI_MAX], dt, tau,
        )  # fmt: skip
        thr = _pid(
            pid_v, i, 2, command[i, 2], vel_ned[i, 2], 0.0, False,
            c[_KP_VD], c[_KI_VD], 0.0, c[_THRUST_MAX], dt, tau,
        )  # fmt: skip
        p0, q0, r0 = rates[i, 0], rates[i, 1], rates[i, 2]
        if c[_RATE_SWARMLAB] != 0:
            fb_p, fb_q, fb_r = p0 / 180 * math.pi, q0 / 180 * math.pi, r0 / 180 * math.pi
        else:
            fb_p, fb_q, fb_r = p0 * dt, q0 * dt, r0 * dt
        tq_phi = _pid(
            pid_a, i, 0, phi_c, phi, fb_p, True,
            c[_KP_PHI], 0.0, c[_KD_PHI], c[_TORQUE_MAX], dt, tau,
        )  # fmt: skip
        tq_theta = _pid(
            pid_a, i, 1, theta_c, theta, fb_q, True,
            c[_KP_THETA], 0.0, c[_KD_THETA], c[_TORQUE_MAX], dt, tau,
        )  # fmt: skip
        tq_psi = _pid(
            pid_a, i, 2, 0.0, psi, fb_r, True,
            c[_KP_PSI], 0.0, c[_KD_PSI], c[_TORQUE_MAX], dt, tau,
        )  # fmt: skip
        base = thr / (4 * c[_C_PROP])
        roll = tq_phi / (2 * c[_C_PROP] * c[_L_ARM])
        pitch = tq_theta / (2 * c[_C_PROP] * c[_L_ARM])
        yaw = tq_psi / (4 * c[_CD])
        w1 = base + pitch - yaw
        w2 = base - roll + yaw
        w3 = base - pitch - yaw
        w4 = base + roll + yaw
        d1 = min(max(math.sqrt(max(w1, 0.0)) / c[_K_OMEGA], 0.0), c[_DELTA_MAX])
        d2 = min(max(math.sqrt(max(w2, 0.0)) / c[_K_OMEGA], 0.0), c[_DELTA_MAX])
        d3 = min(max(math.sqrt(max(w3, 0.0)) / c[_K_OMEGA], 0.0), c[_DELTA_MAX])
        d4 = min(max(math.sqrt(max(w4, 0.0)) / c[_K_OMEGA], 0.0), c[_DELTA_MAX])
        delta[i, 0], delta[i, 1], delta[i, 2], delta[i, 3] = d1, d2, d3, d4
        att_cmd[i, 0], att_cmd[i, 1], att_cmd[i, 2] = phi_c, theta_c, 0.0
        thrust[i] = thr

        # Forces and moments, body frame (spec §11.3), zero wind.
        u, v, w = vel_body[i, 0], vel_body[i, 1], vel_body[i, 2]
        e1, e2, e3, e4 = d1**2, d2**2, d3**2, d4**2
        speed = math.sqrt(u * u + v * v + w * w)
        drag = -0.5 * c[_RHO] * c[_DRAG_AREA] * speed
        mg = mass * c[_GRAV]
        fx = drag * u - mg * st
        fy = drag * v + mg * ct * sf
        fz = drag * w + (mg * ct * cf - ck2 * (((e1 + e2) + e3) + e4))
        ml = c[_L_ARM] * ck2 * (e4 - e2)
        mm = c[_L_ARM] * ck2 * (e1 - e3)
        mn = c[_CD] * c[_K_OMEGA] ** 2 * (-e1 + e2 - e3 + e4)
        ax, ay, az = fx / mass, fy / mass, fz / mass

        # Bogacki–Shampine substeps with R and S frozen (spec §26.1).
        x0, x1, x2 = pos[i, 0], pos[i, 1], pos[i, 2]
        a0, a1, a2 = phi, theta, psi
        pr, qr, rr = p0, q0, r0
        for _ in range(n_sub):
            k1u = v * rr - w * qr + ax
            k1v = w * pr - u * rr + ay
            k1w = u * qr - v * pr + az
            k1p = g1 * pr * qr - g2 * qr * rr + g3 * ml + g4 * mn
            k1q = g5 * pr * rr - g6 * (pr**2 - rr**2) + mm / jy
            k1r = g7 * pr * qr - g1 * qr * rr + g4 * ml + g8 * mn
            u2, v2, w2 = u + 0.5 * h * k1u, v + 0.5 * h * k1v, w + 0.5 * h * k1w
            p2, q2, rb = pr + 0.5 * h * k1p, qr + 0.5 * h * k1q, rr + 0.5 * h * k1r
            k2u = v2 * rb - w2 * q2 + ax
            k2v = w2 * p2 - u2 * rb + ay
            k2w = u2 * q2 - v2 * p2 + az
            k2p = g1 * p2 * q2 - g2 * q2 * rb + g3 * ml + g4 * mn
            k2q = g5 * p2 * rb - g6 * (p2**2 - rb**2) + mm / jy
            k2r = g7 * p2 * q2 - g1 * q2 * rb + g4 * ml + g8 * mn
            u3, v3, w3 = u + 0.75 * h * k2u, v + 0.75 * h * k2v, w + 0.75 * h * k2w
            p3, q3, rc = pr + 0.75 * h * k2p, qr + 0.75 * h * k2q, rr + 0.75 * h * k2r
            k3u = v3 * rc - w3 * q3 + ax
            k3v = w3 * p3 - u3 * rc + ay
            k3w = u3 * q3 - v3 * p3 + az
            k3p = g1 * p3 * q3 - g2 * q3 * rc + g3 * ml + g4 * mn
            k3q = g5 * p3 * rc - g6 * (p3**2 - rc**2) + mm / jy
            k3r = g7 * p3 * q3 - g1 * q3 * rc + g4 * ml + g8 * mn
            mu = (2 / 9) * u + (1 / 3) * u2 + (4 / 9) * u3
            mv = (2 / 9) * v + (1 / 3) * v2 + (4 / 9) * v3
            mw = (2 / 9) * w + (1 / 3) * w2 + (4 / 9) * w3
            mp = (2 / 9) * pr + (1 / 3) * p2 + (4 / 9) * p3
            mq = (2 / 9) * qr + (1 / 3) * q2 + (4 / 9) * q3
            mr = (2 / 9) * rr + (1 / 3) * rb + (4 / 9) * rc
            x0 = x0 + h * (r00 * mu + r01 * mv + r02 * mw)
            x1 = x1 + h * (r10 * mu + r11 * mv + r12 * mw)
            x2 = x2 + h * (r20 * mu + r21 * mv + r22 * mw)
            a0 = a0 + h * (mp + s01 * mq + s02 * mr)
            a1 = a1 + h * (s11 * mq + s12 * mr)
            a2 = a2 + h * (s21 * mq + s22 * mr)
            u = u + h * ((2 / 9) * k1u + (1 / 3) * k2u + (4 / 9) * k3u)
            v = v + h * ((2 / 9) * k1v + (1 / 3) * k2v + (4 / 9) * k3v)
            w = w + h * ((2 / 9) * k1w + (1 / 3) * k2w + (4 / 9) * k3w)
            pr = pr + h * ((2 / 9) * k1p + (1 / 3) * k2p + (4 / 9) * k3p)
            qr = qr + h * ((2 / 9) * k1q + (1 / 3) * k2q + (4 / 9) * k3q)
            rr = rr + h * ((2 / 9) * k1r + (1 / 3) * k2r + (4 / 9) * k3r)
        pos[i, 0], pos[i, 1], pos[i, 2] = x0, x1, x2
        att[i, 0], att[i, 1], att[i, 2] = a0, a1, a2
        vel_body[i, 0], vel_body[i, 1], vel_body[i, 2] = u, v, w
        rates[i, 0], rates[i, 1], rates[i, 2] = pr, qr, rr

        # New NED velocity R(φ, θ, ψ) v_b.
        sf, cf = math.sin(a0), math.cos(a0)
        st, ct = math.sin(a1), math.cos(a1)
        sp, cp = math.sin(a2), math.cos(a2)
        vel_out[i, 0] = ct * cp * u + (sf * st * cp - cf * sp) * v + (cf * st * cp + sf * sp) * w
        vel_out[i, 1] = ct * sp * u + (sf * st * sp + cf * cp) * v + (cf * st * sp - sf * cp) * w
        vel_out[i, 2] = -st * u + sf * ct * v + cf * ct * w

        # Battery (spec §11.6).
        power = c[_B_BOARD]
        motors = 0.0
        for k in range(4):
            rpm = c[_K_OMEGA] * delta[i, k] * 30 / math.pi
            motors += c[_B_P0] * (
                c[_B_P1] * rpm**2 + c[_B_P2] * rpm**4 + c[_B_P3] * rpm**6 + c[_B_P4] * rpm**8
            )
        power = power + motors
        current = power / b_volt[i]
        total = 0.0
        for k in range(4):
            b_cur[i, k] = b_cur[i, k + 1]
            total += b_cur[i, k]
        b_cur[i, 4] = current
        mean = (total + current) / 5
        charge = b_charge[i] + mean * dt / 3600
        b_charge[i] = charge
        qf = c[_B_QF]
        b_volt[i] = (
            c[_B_E0]
            + c[_B_E1] * (charge / qf)
            + c[_B_E2] * (charge / qf) ** 2
            - c[_B_R] * mean
            - c[_B_A] * math.exp(-c[_B_B] * (qf - charge))
        )
