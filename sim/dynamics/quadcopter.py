"""Quadcopter dynamics for swarms (spec §11, §12.2): the swarm's velocity command drives
SwarmLab's velocity autopilot, whose motor speeds drive the 12-state rigid body.

One step (spec §11.5, perfect state estimate, zero wind as in the swarm examples): the
autopilot turns the command [ψ_c = 0, v_n, v_e, v_d] into motor speeds δ; forces and
moments are computed from the state at the step start and held while the rigid body is
integrated over dt (10 Bogacki–Shampine substeps, spec §26.1); then the battery is updated.

``SwarmState.vel`` is the NED velocity R(φ, θ, ψ) v_b, which the swarm algorithms and the
metrics read, and it is recorded at every sample like a point mass's (SwarmLab loses the
quadcopter velocity history, Q4). ``SwarmState.extra`` holds, per drone:

- ``vel_body`` (N, 3) body FRD velocity (u, v, w) [m/s];
- ``attitude`` (N, 3) Euler angles (φ, θ, ψ) [rad]; ``rates`` (N, 3) body rates (p, q, r)
  [rad/s];
- ``delta`` (N, 4) normalised motor speeds of the last step; ``attitude_command`` (N, 3)
  commanded (φ_c, θ_c, ψ_c) [rad]; ``thrust`` (N,) commanded thrust [N];
- ``pid_velocity`` (N, 4, 3) and ``pid_attitude`` (N, 4, 3) PID memories (integrator,
  derivative, previous error, previous command) of the vn/ve/vd and roll/pitch/yaw loops;
- ``battery_current`` (N, 5) current FIFO [A], ``battery_charge`` (N,) consumed charge [Ah],
  ``battery_voltage`` (N,) [V].

Start (Q19, ``quadcopter.start``): ``"hover"`` (default) sets the vertical-speed integrator
to m g / ki_vd, so the thrust at t = 0 is the hover thrust and a swarm at rest stays at its
altitude; the motors show the hover δ. ``"swarmlab"`` starts every loop at zero as SwarmLab
does: zero thrust at t = 0, and the swarm first sinks (about 50 m in 10 s, spec §26.5).
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sim.dynamics.registry import DynamicsSpec, register_dynamics
from sim.quadcopter.autopilot import new_pid_memory, velocity_autopilot
from sim.quadcopter.battery import BatteryState, battery_step, new_battery
from sim.quadcopter.gains import QuadGains, compute_gains
from sim.quadcopter.kernel import quad_swarm_step
from sim.quadcopter.model import RigidBodyState, body_to_ned, forces_moments, integrate_step
from sim.quadcopter.params import QuadcopterParams
from sim.state import SwarmState

if TYPE_CHECKING:
    from sim.config import Config

Array = npt.NDArray[np.float64]


@lru_cache(maxsize=32)
def gains_of(params: QuadcopterParams) -> QuadGains:
    """The gains of ``params`` (computed once per parameter set)."""
    return compute_gains(params)


def init_quadcopter(pos: Array, config: Config) -> SwarmState:
    """Quadcopters at ``pos`` (N, 3) NED [m], level, at rest, PID loops reset (spec §12.2).

    With ``quadcopter.start = "hover"`` the vertical-speed integrator holds the hover thrust.
    """
    q = config.quadcopter
    g = gains_of(q)
    n = len(pos)
    pid_velocity = new_pid_memory(n)
    delta = np.zeros((n, 4))
    thrust = np.zeros(n)
    if q.start == "hover":
        pid_velocity[:, 0, 2] = q.mass * q.gravity / g.ki_vd
        delta[:] = g.delta_hover
        thrust[:] = q.mass * q.gravity
    battery = new_battery(n, q.battery)
    zeros = np.zeros((n, 3))
    return SwarmState(
        pos=np.array(pos, dtype=np.float64),
        vel=zeros.copy(),
        extra={
            "vel_body": zeros.copy(),
            "attitude": zeros.copy(),
            "rates": zeros.copy(),
            "delta": delta,
            "attitude_command": zeros.copy(),
            "thrust": thrust,
            "pid_velocity": pid_velocity,
            "pid_attitude": new_pid_memory(n),
            "battery_current": battery.current,
            "battery_charge": battery.charge,
            "battery_voltage": battery.voltage,
        },
    )


def step_quadcopter(state: SwarmState, command: Array, dt: float, config: Config) -> SwarmState:
    """One step of every quadcopter for NED velocity commands ``command`` (N, 3) [m/s]."""
    q = config.quadcopter
    step = _step_numba if q.backend == "numba" else _step_numpy
    extra, vel = step(state, np.ascontiguousarray(command, dtype=np.float64), dt, q)
    return SwarmState(
        pos=extra.pop("pos"), vel=vel, time=state.time + dt, step=state.step + 1, extra=extra
    )


def _step_numpy(
    state: SwarmState, command: Array, dt: float, q: QuadcopterParams
) -> tuple[dict[str, Array], Array]:
    """The vectorised reference: autopilot, forces, integration, battery (spec §11.5)."""
    g = gains_of(q)
    x = state.extra
    ap = velocity_autopilot(
        command,
        0.0,
        state.vel,
        x["attitude"],
        x["rates"],
        x["pid_velocity"],
        x["pid_attitude"],
        g,
        q,
        dt,
    )
    force, moment = forces_moments(x["vel_body"], x["attitude"], ap.delta, q)
    body = integrate_step(
        RigidBodyState(state.pos, x["vel_body"], x["attitude"], x["rates"]),
        force,
        moment,
        dt,
        q,
        g.gamma,
    )
    battery = battery_step(
        BatteryState(x["battery_current"], x["battery_charge"], x["battery_voltage"]),
        ap.delta,
        q.k_omega,
        dt,
        q.battery,
    )
    extra = {
        "pos": body.pos,
        "vel_body": body.vel_body,
        "attitude": body.attitude,
        "rates": body.rates,
        "delta": ap.delta,
        "attitude_command": ap.attitude_command,
        "thrust": ap.thrust,
        "pid_velocity": ap.outer_memory,
        "pid_attitude": ap.attitude_memory,
        "battery_current": battery.current,
        "battery_charge": battery.charge,
        "battery_voltage": battery.voltage,
    }
    return extra, body_to_ned(body.attitude, body.vel_body)


def _step_numba(
    state: SwarmState, command: Array, dt: float, q: QuadcopterParams
) -> tuple[dict[str, Array], Array]:
    """The compiled kernel: the same arithmetic, fused per drone (see sim.quadcopter.kernel)."""
    out = {name: np.array(value, dtype=np.float64) for name, value in state.extra.items()}
    out["pos"] = np.array(state.pos, dtype=np.float64)
    vel = quad_swarm_step(out, command, np.ascontiguousarray(state.vel, dtype=np.float64), dt, q)
    return out, vel


QUADCOPTER = register_dynamics(
    DynamicsSpec(
        name="quadcopter",
        init=init_quadcopter,
        step=step_quadcopter,
        description="Quadcopter: 12-state rigid body under SwarmLab's velocity autopilot",
    )
)
