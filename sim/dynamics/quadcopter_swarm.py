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

import numpy as np
import numpy.typing as npt

from sim.dynamics.registry import DynamicsConfig, DynamicsSpec, register_dynamics
from sim.state import SwarmState
from sim.vehicles.battery import new_battery
from sim.vehicles.pid import new_pid_memory
from sim.vehicles.quadcopter.gains import QuadGains, compute_gains
from sim.vehicles.quadcopter.kernel import quad_swarm_step
from sim.vehicles.quadcopter.params import QuadcopterParams

Array = npt.NDArray[np.float64]


@lru_cache(maxsize=32)
def gains_of(params: QuadcopterParams) -> QuadGains:
    """The gains of ``params`` (computed once per parameter set)."""
    return compute_gains(params)


def init_quadcopter(pos: Array, config: DynamicsConfig) -> SwarmState:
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


def step_quadcopter(
    state: SwarmState, command: Array, dt: float, config: DynamicsConfig
) -> SwarmState:
    """One step of every quadcopter for NED velocity commands ``command`` (N, 3) [m/s], by the
    compiled kernel (:mod:`sim.vehicles.quadcopter.kernel`) on copies of the state's arrays."""
    out = {name: np.array(value, dtype=np.float64) for name, value in state.extra.items()}
    out["pos"] = np.array(state.pos, dtype=np.float64)
    vel = quad_swarm_step(
        out,
        np.ascontiguousarray(command, dtype=np.float64),
        np.ascontiguousarray(state.vel, dtype=np.float64),
        dt,
        config.quadcopter,
    )
    return SwarmState(
        pos=out.pop("pos"), vel=vel, time=state.time + dt, step=state.step + 1, extra=out
    )


QUADCOPTER = register_dynamics(
    DynamicsSpec(
        name="quadcopter",
        init=init_quadcopter,
        step=step_quadcopter,
        description="Quadcopter: 12-state rigid body under SwarmLab's velocity autopilot",
    )
)
