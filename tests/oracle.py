"""A slow, literal per-agent reading of spec §5–§7 and §10, to cross-check the engine.

Written as plainly as possible (loops over agents and neighbours, SwarmLab's order of
operations), sharing no code with ``sim`` except the initial positions and the map.
"""

from __future__ import annotations

import math

import numpy as np


def neighbours(pos, i, r, max_neig):
    d = [(math.dist(pos[i], pos[j]), j) for j in range(len(pos)) if j != i]
    d = [(dij, j) for dij, j in d if dij != 0 and dij < r]
    d.sort()
    return [j for _, j in d[:max_neig]]


def braking(r, a, p):
    if r <= 0:
        return 0.0
    if 0 < r * p < a / p:
        return r * p
    return math.sqrt(2 * a * r - a * a / (p * p))


def vasarhelyi_step(
    pos, vel, cyl, dt, *, r=150.0, nn=10, d_ref=25.0, v_ref=6.0, max_v=7.0, max_a=10.0
):
    p_rep, r0_fric, c_fric, v_fric, p_fric, a_fric = 0.03, 85.3, 0.05, 0.63, 3.2, 4.16
    r0_shill, v_shill, p_shill, a_shill = 0.3, 13.6, 3.55, 3.02
    out = np.zeros_like(pos)
    for i in range(len(pos)):
        v_rep = np.zeros(3)
        v_fr = np.zeros(3)
        for j in neighbours(pos, i, r, nn):
            dij = np.linalg.norm(pos[i] - pos[j])
            e_ji = (pos[i] - pos[j]) / dij
            if dij < d_ref:
                v_rep += p_rep * (d_ref - dij) * e_ji
            else:
                v_rep += p_rep * (dij - d_ref) * (-e_ji)
            v_ij = np.linalg.norm(vel[j] - vel[i])
            limit = max(braking(dij - r0_fric, a_fric, p_fric), v_fric)
            if v_ij > limit:
                v_fr += c_fric * (v_ij - limit) * (vel[i] - vel[j]) / v_ij
        v_obs = np.zeros(3)
        for c in cyl:
            rel = pos[i, :2] - c[:2]
            dist = np.linalg.norm(rel)
            d_surf = dist - c[2]
            v_s = v_shill * rel / dist
            v_is = np.linalg.norm(vel[i, :2] - v_s)
            limit = braking(d_surf - r0_shill, a_shill, p_shill)
            if v_is > limit:
                v_obs[:2] += (v_is - limit) * (v_s - vel[i, :2]) / v_is
        v = v_rep + v_fr + v_obs + v_ref * np.array([1.0, 0, 0])
        if np.linalg.norm(v) > max_v:
            v = v / np.linalg.norm(v) * max_v
        acc = (v - vel[i]) / dt
        if np.linalg.norm(acc) > max_a:
            v = vel[i] + acc / np.linalg.norm(acc) * max_a * dt
        out[i] = v
    return out


def olfati_step(pos_ned, vel_ned, cyl, dt, *, r=150.0, nn=10, d_ref=25.0, v_ref=6.0):
    a, b, delta, k, c_vm, r0, lam, c_pm_obs = 1.0, 5.0, 0.2, 2.0, 3.0, 10.0, 1.0, 5.0
    c = (b - a) / (2 * math.sqrt(a * b))
    flip = np.array([1.0, 1.0, -1.0])
    pos, vel = pos_ned * flip, vel_ned * flip

    def psi(z):
        return 0.5 * (
            (a + b) * (math.sqrt(1 + (z - d_ref + c) ** 2) - math.sqrt(1 + c * c))
            + (a - b) * (z - d_ref)
        )

    def dpsi(z):
        return 0.5 * ((a + b) * (z - d_ref + c) / math.sqrt(1 + (z - d_ref + c) ** 2) + (a - b))

    def rho(z):
        if z < delta * r:
            return 1.0
        if z < r:
            return (0.5 * (1 + math.cos(math.pi * (z / r - delta) / (1 - delta)))) ** k
        return 0.0

    def drho(s):
        if not delta < s < 1:
            return 0.0
        th = math.pi * (s - delta) / (1 - delta)
        return -(math.pi * k / (2**k * (1 - delta))) * (1 + math.cos(th)) ** (k - 1) * math.sin(th)

    def phi(z):
        return drho(z / r) * psi(z) / r + rho(z) * dpsi(z)

    u_ref = np.array([1.0, 0, 0])
    out = np.zeros_like(pos)
    for i in range(len(pos)):
        acc = np.zeros(3)
        for j in neighbours(pos, i, r, nn):
            dij = np.linalg.norm(pos[j] - pos[i])
            acc += phi(dij) * (pos[j] - pos[i]) / dij
        acc += c_vm * (v_ref * u_ref - vel[i])
        for cy in cyl:
            p2, v2, c2, radius = pos[i, :2], vel[i, :2], cy[:2], cy[2]
            d = np.linalg.norm(p2 - c2) - radius
            if d < r0:
                mu = radius / (radius + d)
                q_hat = mu * p2 + (1 - mu) * c2
                mu_dot = radius * (v2 @ (q_hat - p2) / d) / (radius + d) ** 2
                p_hat = mu * v2 - radius * (mu_dot / mu) * (q_hat - p2) / d
                g = c2 + lam * u_ref[:2]
                dg = np.linalg.norm(g - p2)
                a_obs = c_pm_obs * rho(d / r0) * (
                    phi(d - d_ref) * (q_hat - p2) / d + phi(dg - d_ref) * (g - p2) / dg
                ) + c_vm * (p_hat - v2)
                acc[:2] += a_obs
        out[i] = vel[i] + dt * acc
    return out * flip


def run(step, pos, vel, cyl, steps, dt=0.01):
    """Point-mass dynamics (spec §10) driven by ``step``; returns positions after each step."""
    pos = pos.copy()
    vel = vel.copy()
    history = []
    for _ in range(steps):
        vel = step(pos, vel, cyl, dt)
        pos = pos + dt * vel
        history.append(pos.copy())
    return np.array(history)
