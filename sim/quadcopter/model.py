"""The quadcopter rigid body, vectorised over drones (spec §11.3, §11.4, §26.1).

State of N drones: position p (N, 3) NED [m], body velocity v_b = (u, v, w) (N, 3) body FRD
[m/s], Euler angles (φ, θ, ψ) (N, 3) 3-2-1 [rad], body rates ω = (p, q, r) (N, 3) [rad/s].

One step of ``dt``: forces and moments are computed once from the state at the step start and
the motor speeds δ, then held; the ODE is integrated with ``n_substeps`` fixed
Bogacki–Shampine 3(2) substeps of dt/n (third-order solution propagated), which reproduces
SwarmLab's ode23 calls (10 accepted substeps of dt/10 per step, spec §26.1). Inside the step
the rotation matrix R and the Euler-rate matrix S use the attitude frozen at the step start;
the body-velocity and rate equations use the current substep state.

Because R and S are frozen and the forces held, the right-hand side depends only on (v_b, ω);
position and attitude are integrated with the same Bogacki–Shampine weights from the stage
values of R v_b and S ω, which is the same arithmetic as integrating all 12 states at once.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt

from sim.quadcopter.params import QuadcopterParams

Array = npt.NDArray[np.float64]


class RigidBodyParams(Protocol):
    """What :func:`integrate_step` reads (the quadcopter's and the fixed wing's parameters)."""

    @property
    def mass(self) -> float: ...
    @property
    def J_y(self) -> float: ...
    @property
    def n_substeps(self) -> int: ...


class RigidBodyState(NamedTuple):
    """The 12 states of N quadcopters (each (N, 3)), see the module docstring."""

    pos: Array
    vel_body: Array
    attitude: Array
    rates: Array


def rotation_body_to_ned(attitude: Array) -> Array:
    """(N, 3, 3) rotation R(φ, θ, ψ) taking body FRD vectors to NED (ZYX Euler angles)."""
    sf, cf = np.sin(attitude[:, 0]), np.cos(attitude[:, 0])
    st, ct = np.sin(attitude[:, 1]), np.cos(attitude[:, 1])
    sp, cp = np.sin(attitude[:, 2]), np.cos(attitude[:, 2])
    rot = np.empty((attitude.shape[0], 3, 3))
    rot[:, 0, 0] = ct * cp
    rot[:, 0, 1] = sf * st * cp - cf * sp
    rot[:, 0, 2] = cf * st * cp + sf * sp
    rot[:, 1, 0] = ct * sp
    rot[:, 1, 1] = sf * st * sp + cf * cp
    rot[:, 1, 2] = cf * st * sp - sf * cp
    rot[:, 2, 0] = -st
    rot[:, 2, 1] = sf * ct
    rot[:, 2, 2] = cf * ct
    return rot


def euler_rate_matrix(attitude: Array) -> Array:
    """(N, 3, 3) matrix S(φ, θ) with (φ̇, θ̇, ψ̇) = S (p, q, r) (spec §11.4)."""
    sf, cf = np.sin(attitude[:, 0]), np.cos(attitude[:, 0])
    ct, tt = np.cos(attitude[:, 1]), np.tan(attitude[:, 1])
    s = np.zeros((attitude.shape[0], 3, 3))
    s[:, 0, 0] = 1.0
    s[:, 0, 1] = sf * tt
    s[:, 0, 2] = cf * tt
    s[:, 1, 1] = cf
    s[:, 1, 2] = -sf
    s[:, 2, 1] = sf / ct
    s[:, 2, 2] = cf / ct
    return s


def body_to_ned(attitude: Array, vel_body: Array) -> Array:
    """(N, 3) NED velocity R(φ, θ, ψ) v_b [m/s] (the swarm velocity, spec §3)."""
    return np.einsum("nij,nj->ni", rotation_body_to_ned(attitude), vel_body)


def forces_moments(
    vel_body: Array,
    attitude: Array,
    delta: Array,
    p: QuadcopterParams,
    *,
    wind_body: Array | None = None,
) -> tuple[Array, Array]:
    """Body-frame forces (N, 3) [N] and moments (l, m, n) (N, 3) [N m] (spec §11.3).

    Gravity m g (−sθ, cθ sφ, cθ cφ); thrust (0, 0, −C k² Σ δ_i²); quadratic drag
    −½ ρ Va A v_a with the air-relative velocity v_a = v_b − w_b (``wind_body`` (N, 3), default
    zero as in the swarm examples); roll l C k² (δ4² − δ2²), pitch l C k² (δ1² − δ3²), yaw
    CD k² (−δ1² + δ2² − δ3² + δ4²). ``delta`` (N, 4) are the normalised motor speeds.
    """
    va = vel_body if wind_body is None else vel_body - wind_body
    phi, theta = attitude[:, 0], attitude[:, 1]
    d2 = delta**2
    ck2 = p.C_prop * p.k_omega**2
    speed = np.sqrt(np.einsum("ij,ij->i", va, va))
    force = -0.5 * p.rho * p.drag_area * speed[:, None] * va
    force[:, 0] -= p.mass * p.gravity * np.sin(theta)
    force[:, 1] += p.mass * p.gravity * np.cos(theta) * np.sin(phi)
    force[:, 2] += p.mass * p.gravity * np.cos(theta) * np.cos(phi) - ck2 * d2.sum(axis=1)
    moment = np.stack(
        [
            p.l_arm * ck2 * (d2[:, 3] - d2[:, 1]),
            p.l_arm * ck2 * (d2[:, 0] - d2[:, 2]),
            p.CD * p.k_omega**2 * (-d2[:, 0] + d2[:, 1] - d2[:, 2] + d2[:, 3]),
        ],
        axis=1,
    )
    return force, moment


def body_dynamics(
    vel_body: Array,
    rates: Array,
    accel: Array,
    moment: Array,
    gamma: tuple[float, ...],
    j_y: float,
) -> tuple[Array, Array]:
    """Time derivatives of v_b and ω (spec §11.4), each (N, 3).

    v̇_b = v_b × ω + f/m (u̇ = r v − q w + f_x/m, ...); ṗ = Γ1 p q − Γ2 q r + Γ3 l + Γ4 n;
    q̇ = Γ5 p r − Γ6 (p² − r²) + m/J_y; ṙ = Γ7 p q − Γ1 q r + Γ4 l + Γ8 n.
    ``accel`` is f/m (N, 3) [m/s²], ``gamma`` holds Γ0..Γ8.
    """
    pr, qr, rr = rates[:, 0], rates[:, 1], rates[:, 2]
    l_, m_, n_ = moment[:, 0], moment[:, 1], moment[:, 2]
    u, v, w = vel_body[:, 0], vel_body[:, 1], vel_body[:, 2]
    dv = np.stack([v * rr - w * qr, w * pr - u * rr, u * qr - v * pr], axis=1) + accel
    dw = np.stack(
        [
            gamma[1] * pr * qr - gamma[2] * qr * rr + gamma[3] * l_ + gamma[4] * n_,
            gamma[5] * pr * rr - gamma[6] * (pr**2 - rr**2) + m_ / j_y,
            gamma[7] * pr * qr - gamma[1] * qr * rr + gamma[4] * l_ + gamma[8] * n_,
        ],
        axis=1,
    )
    return dv, dw


def integrate_step(
    x: RigidBodyState,
    force: Array,
    moment: Array,
    dt: float,
    p: RigidBodyParams,
    gamma: tuple[float, ...],
) -> RigidBodyState:
    """Advance the rigid bodies over ``dt`` with forces and moments held (spec §26.1).

    ``p.n_substeps`` Bogacki–Shampine substeps of h = dt/n: k1 = f(x), k2 = f(x + h/2 k1),
    k3 = f(x + 3h/4 k2), x⁺ = x + h (2/9 k1 + 1/3 k2 + 4/9 k3). The next k1 is f(x⁺), as in
    ode23's first-same-as-last step; its error estimate is not needed with fixed substeps.
    """
    rot = rotation_body_to_ned(x.attitude)
    ang = euler_rate_matrix(x.attitude)
    accel = force / p.mass
    h = dt / p.n_substeps
    pos, v, att, w = x
    for _ in range(p.n_substeps):
        k1 = body_dynamics(v, w, accel, moment, gamma, p.J_y)
        v2, w2 = v + 0.5 * h * k1[0], w + 0.5 * h * k1[1]
        k2 = body_dynamics(v2, w2, accel, moment, gamma, p.J_y)
        v3, w3 = v + 0.75 * h * k2[0], w + 0.75 * h * k2[1]
        k3 = body_dynamics(v3, w3, accel, moment, gamma, p.J_y)
        vel_mix = (2 / 9) * v + (1 / 3) * v2 + (4 / 9) * v3
        rate_mix = (2 / 9) * w + (1 / 3) * w2 + (4 / 9) * w3
        pos = pos + h * np.einsum("nij,nj->ni", rot, vel_mix)
        att = att + h * np.einsum("nij,nj->ni", ang, rate_mix)
        v = v + h * ((2 / 9) * k1[0] + (1 / 3) * k2[0] + (4 / 9) * k3[0])
        w = w + h * ((2 / 9) * k1[1] + (1 / 3) * k2[1] + (4 / 9) * k3[1])
    return RigidBodyState(pos, v, att, w)
