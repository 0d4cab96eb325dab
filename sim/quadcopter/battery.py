"""Battery of the quadcopter (and fixed wing), vectorised over drones (spec §11.6).

Per step, after the motion: rpm_i = k_omega δ_i · 30/π; P = Σ_i P(rpm_i) + P_board with
P(rpm) = p0 (p1 rpm² + p2 rpm⁴ + p3 rpm⁶ + p4 rpm⁸); the current I = P/V (V of the previous
step) enters a 5-sample FIFO (initially zeros) whose mean Ī is used; Q += Ī dt/3600 [Ah];
V = e0 + e1 (Q/Qf) + e2 (Q/Qf)² − R Ī − A exp(−B (Qf − Q)). Hover draws about 3.51 W per
motor.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from sim.quadcopter.params import BatteryParams

Array = npt.NDArray[np.float64]

FIFO_LENGTH = 5
"""Samples of the current's moving average."""


class BatteryState(NamedTuple):
    """current (N, 5) FIFO [A] (newest last), charge Q (N,) consumed [Ah], voltage V (N,) [V]."""

    current: Array
    charge: Array
    voltage: Array


def new_battery(n_agents: int, b: BatteryParams) -> BatteryState:
    """Fresh batteries: empty FIFO, Q = Q0, V = V0."""
    return BatteryState(
        np.zeros((n_agents, FIFO_LENGTH)), np.full(n_agents, b.Q0), np.full(n_agents, b.V0)
    )


def motor_power(rpm: Array, b: BatteryParams) -> Array:
    """Electric power of one motor [W] at ``rpm`` (any shape) [rev/min]."""
    return b.p0 * (b.p1 * rpm**2 + b.p2 * rpm**4 + b.p3 * rpm**6 + b.p4 * rpm**8)


def battery_step(
    state: BatteryState, delta: Array, k_omega: float, dt: float, b: BatteryParams
) -> BatteryState:
    """One step for motor speeds ``delta`` (N, 4) (normalised, ω = k_omega δ)."""
    rpm = k_omega * delta * 30 / np.pi
    power = b.power_board + motor_power(rpm, b).sum(axis=1)
    current = np.concatenate([state.current[:, 1:], (power / state.voltage)[:, None]], axis=1)
    mean = current.mean(axis=1)
    charge = state.charge + mean * dt / 3600
    voltage = (
        b.e0
        + b.e1 * (charge / b.Qf)
        + b.e2 * (charge / b.Qf) ** 2
        - b.R * mean
        - b.A * np.exp(-b.B * (b.Qf - charge))
    )
    return BatteryState(current, charge, voltage)
