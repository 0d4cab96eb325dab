"""The simulation loop: step order of spec §4.2, sampling, live parameter changes.

Each step reads one snapshot of all agents (Jacobi update): neighbours (§5), then the swarm
algorithm's velocity commands, then the dynamics. Collisions are counted on the state the step
starts from. Metrics and trajectories are sampled every ``sim.sample_period``.

With ``realism`` (an addition, off by default: see ``sim.realism``), the law acts on the
state as the drones sense and receive it, and commands may be held between updates; metrics
and collisions keep the true state.

With ``course.enabled`` (an addition, off by default: see ``sim.course``), the migration
direction the law reads is replaced each step by the course's direction for the positions the
step starts from; the configuration itself keeps the preset's ``u_ref``.

Time alignment: sample k holds the state after ``k * steps_per_sample`` steps at exactly that
time. SwarmLab runs ``end_time/dt + 1`` iterations and plots the state after k steps at
(k - 1) dt (quirk Q22); here a run of ``end_time`` takes ``end_time/dt`` steps and every sample
is plotted at its own time.
"""

from __future__ import annotations

import threading
import time as wallclock
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from sim.algorithms import AlgorithmInput, get_algorithm
from sim.config import Config, ConfigError, apply_overrides, live_keys, validate_config
from sim.connectivity import Lambda2Cache
from sim.course import Loop, course_direction, course_loop
from sim.dynamics import get_dynamics
from sim.initial import initial_positions
from sim.maps import world_of
from sim.metrics import METRIC_NAMES, sample_metrics
from sim.neighbours import NeighbourFinder, Neighbours, close_pairs
from sim.parallel import ThreadPolicy, one_blas_thread
from sim.realism.hook import RealismHook
from sim.realism.perception import Perception
from sim.record import RunRecord
from sim.state import SwarmState
from sim.timing import NoPartTimes, PartTimes
from sim.version import __version__
from sim.world import World, surface_distances

RUNAWAY_SPEED = 1.0e4
"""A speed above this [m/s] is taken as a diverging simulation."""

MAX_RECORD_BYTES = 4 * 1024**3
"""Largest trajectory record kept in memory (positions + velocities)."""


class SimulationDiverged(RuntimeError):
    """The state became non-finite or ran away; the message says where and when."""


@dataclass(frozen=True)
class Snapshot:
    """A copy of the live state for viewers and APIs (safe to read from another thread).

    Attributes:
        pos, vel: (N, 3) NED positions [m] and velocities [m/s].
        time: simulated time [s]; step: steps taken.
        neighbours: (N, k) neighbour indices of the last step (-1 padded).
        colliding: (N,) True for agents in an agent or obstacle collision at the last step.
        metrics: the latest sample of every series (empty before the first sample).
        config: the configuration in force.
        world: the obstacles (fixed for a run).
        colours: (N,) colour index 0..15 of each agent.
        extra: copies of the dynamics-specific state (e.g. attitude of quadcopters).
        perceived: what each drone knew at its last update with ``realism`` on (else None).
    """

    pos: npt.NDArray[np.float64]
    vel: npt.NDArray[np.float64]
    time: float
    step: int
    neighbours: npt.NDArray[np.int64]
    colliding: npt.NDArray[np.bool_]
    metrics: dict[str, float]
    config: Config
    world: World
    colours: npt.NDArray[np.int64]
    extra: dict[str, npt.NDArray[np.float64]]
    perceived: Perception | None = None


ProgressFn = Callable[[float, "Simulation"], None]


class Simulation:
    """A swarm simulation built from a :class:`~sim.config.Config`.

    Use ``step(n)`` to advance, ``snapshot()`` to read, ``set_params`` to change live
    parameters between steps (thread-safe), ``reset()`` to start over and ``run()`` to go to
    ``sim.end_time`` and get a :class:`~sim.record.RunRecord`.

    With ``time_parts``, ``part_times.seconds`` accumulates the wall time of each part of
    the step (:data:`sim.timing.STEP_PARTS`) since the last reset; otherwise no clock is read.
    """

    def __init__(self, config: Config, *, time_parts: bool = False) -> None:
        self._lock = threading.Lock()
        self._pending: Config | None = None
        self._time_parts = time_parts
        self.reset(config)

    # ---------------------------------------------------------------- construction

    def reset(self, config: Config | None = None) -> None:
        """Start over from t = 0 with ``config`` (default: the current one)."""
        with self._lock:
            if config is None:
                config = self._pending or self.config
            self._pending = None
        self.config = config
        swarm = config.swarm
        self.world: World = world_of(config)
        self._course: Loop | None = (
            course_loop(config.course, config.map) if config.course.enabled else None
        )
        pos0, self.colours = initial_positions(swarm, config.sim.seed)
        self._dynamics = get_dynamics(swarm.dynamics)
        self.state: SwarmState = self._dynamics.init(pos0, config)
        self._noise_rng = np.random.default_rng([config.sim.seed, 1])
        self._realism = RealismHook(swarm.nb_agents, config.sim.seed)
        self._prev_vel = self.state.vel.copy()
        self._lambda2 = Lambda2Cache()
        self.thread_policy = ThreadPolicy(swarm.nb_agents)  # kernel threads per step
        self._finder = NeighbourFinder(swarm.r, swarm.max_neig)
        self._neighbours = self._finder(self.state.pos)
        self._colliding = np.zeros(swarm.nb_agents, dtype=bool)
        self.totals = {
            "agent_collision_steps": 0.0,
            "obstacle_collision_steps": 0.0,
            "min_agent_distance": float("inf"),
            "min_obstacle_distance": float("inf"),
        }
        self._last_metrics: dict[str, float] = {}
        self._init_recorder()
        self._sample()
        self.part_times = PartTimes() if self._time_parts else NoPartTimes()
        self._finder.renew_seconds = 0.0  # the parts count from here, without the start
        self._lambda2.seconds = 0.0

    def _init_recorder(self) -> None:
        cfg = self.config.sim
        n_samples = cfg.n_steps // cfg.steps_per_sample + 1
        n = self.config.swarm.nb_agents
        if cfg.record_trajectory and n_samples * n * 48 > MAX_RECORD_BYTES:
            raise ConfigError(
                f"sim.sample_period: a trajectory of {n_samples} samples x {n} agents exceeds "
                f"{MAX_RECORD_BYTES // 1024**3} GiB; raise sim.sample_period or set "
                "sim.record_trajectory = false"
            )
        shape = (n_samples if cfg.record_trajectory else 0, n, 3)
        self._rec_time = np.full(n_samples, np.nan)
        self._rec_pos = np.zeros(shape)
        self._rec_vel = np.zeros(shape)
        self._rec_series = {name: np.full(n_samples, np.nan) for name in METRIC_NAMES}
        self._n_samples = 0

    # ---------------------------------------------------------------- live changes

    def set_params(self, changes: Mapping[str, Any]) -> Config:
        """Queue live changes (``{"swarm.v_ref": 4}``), applied before the next step.

        Only keys declared live (``sim.config.live_keys()``) are accepted; the rest need a
        new run (``reset`` with a new config). Raises ConfigError naming the bad field; the
        running configuration is then unchanged. Returns the configuration that will apply.
        """
        allowed = set(live_keys())
        for key in changes:
            if key not in allowed:
                raise ConfigError(f"{key}: cannot change during a run (needs a reset)")
        with self._lock:
            base = self._pending or self.config
            updated = validate_config(
                apply_overrides(base.model_dump(mode="python"), dict(changes))
            )
            self._pending = updated
        return updated

    def _apply_pending(self) -> None:
        with self._lock:
            if self._pending is None:
                return
            pending, self._pending = self._pending, None
        restart = {"nb_agents", "dynamics", "init_corner", "init_edge", "init_rng", "min_spacing"}
        for name in restart:
            if getattr(pending.swarm, name) != getattr(self.config.swarm, name):
                raise ConfigError(f"swarm.{name}: cannot change during a run")
        self.config = pending

    # ---------------------------------------------------------------- stepping

    def step(self, n: int = 1) -> SwarmState:
        """Advance ``n`` steps; raises SimulationDiverged on a non-finite or runaway state."""
        for _ in range(n):
            self._step_once()
        return self.state

    def _step_once(self) -> None:
        self.thread_policy.begin()
        clock = self.part_times
        clock.start()
        self._apply_pending()
        cfg = self.config
        swarm = cfg.swarm
        state = self.state
        self._finder.set_rule(swarm.r, swarm.max_neig)
        nbrs = self._finder(state.pos)
        self._neighbours = nbrs
        clock.mark("neighbours")
        self._count_collisions(state.pos, nbrs)
        clock.mark("collision counters")
        if self._course is not None:  # the endless course steers u_ref (sim.course, an addition)
            u_ref = course_direction(cfg.course, cfg.map, state.pos, self._course)
            swarm = swarm.model_copy(update={"u_ref": u_ref})
        spec = get_algorithm(swarm.algorithm)
        command = self._realism.command(
            cfg.realism,
            AlgorithmInput(
                pos=state.pos,
                vel=state.vel,
                neighbours=nbrs,
                world=self.world,
                swarm=swarm,
                params=cfg.algorithm_params(),
                quirks=cfg.quirks,
                dt=cfg.sim.dt,
                rng=self._noise_rng,
            ),
            spec.law,
            state.step,
        )
        clock.mark("law")
        self._check_finite(command, state)
        self._prev_vel = state.vel
        self.state = self._dynamics.step(state, command, cfg.sim.dt, cfg)
        clock.mark("dynamics")
        self._finder.advance(state.pos, self.state.pos)
        clock.mark("neighbour bounds")
        self.thread_policy.end()  # the samples' metrics are not timed: a step's time, alone
        if self.state.step % cfg.sim.steps_per_sample == 0:
            self._finder(self.state.pos)  # the next step's sets, which the sample reads
            clock.mark("neighbours")
            self._sample()
            clock.mark("metrics")

    def _check_finite(self, command: npt.NDArray[np.float64], state: SwarmState) -> None:
        top = largest_square_norm(command)
        if top <= RUNAWAY_SPEED**2:  # NaN compares False
            return
        speed = np.sqrt(np.einsum("ij,ij->i", command, command))
        bad = ~np.isfinite(speed) | (speed > RUNAWAY_SPEED)
        agent = int(np.argmax(bad))
        value = "not finite" if not np.isfinite(speed[agent]) else f"{speed[agent]:.3g} m/s"
        raise SimulationDiverged(
            f"command of agent {agent} is {value} at t = {state.time:.2f} s "
            f"({self.config.swarm.algorithm}); the simulation diverged"
        )

    def _count_collisions(self, pos: npt.NDArray[np.float64], nbrs: Neighbours) -> None:
        """Per-step counters of spec §6.7: neighbour pairs closer than 2 r_coll, agents within
        r_coll of an obstacle surface; and the nearest distances ever seen."""
        threshold = 2.0 * self.config.swarm.r_coll
        nearest = float(nbrs.nearest.min()) if nbrs.nearest.size else np.inf
        if nearest < threshold:
            pairs, colliding = close_pairs(nbrs, threshold)
            self.totals["agent_collision_steps"] += pairs
        else:  # no neighbour pair is that close (the common case): nothing to count
            colliding = np.zeros(pos.shape[0], np.bool_)
        self.totals["min_agent_distance"] = min(self.totals["min_agent_distance"], nearest)
        if self.world.n_obstacles:
            surface = surface_distances(self.world, pos)
            hit = surface < self.config.swarm.r_coll
            self.totals["obstacle_collision_steps"] += int(hit.sum())
            colliding |= hit.any(axis=1)
            self.totals["min_obstacle_distance"] = min(
                self.totals["min_obstacle_distance"], float(surface.min())
            )
        self._colliding = colliding

    def _sample(self) -> None:
        cfg = self.config
        state = self.state
        accel = (state.vel - self._prev_vel) / cfg.sim.dt
        self._finder.set_rule(cfg.swarm.r, cfg.swarm.max_neig)
        with one_blas_thread():  # see sim.parallel: spinning BLAS threads slow the kernels
            values = sample_metrics(
                state.pos,
                state.vel,
                accel,
                self.world,
                r=cfg.swarm.r,
                max_neig=cfg.swarm.max_neig,
                r_coll=cfg.swarm.r_coll,
                neighbourhood=cfg.quirks.metric_neighbourhood,
                lambda2_state=self._lambda2,
                neighbours=self._finder(state.pos),  # the next step's sets (the finder keeps them)
                nearest_and_close=self._finder.nearest_and_close(state.pos, 2.0 * cfg.swarm.r_coll),
            )
        self._last_metrics = values
        k = self._n_samples
        if k >= len(self._rec_time):
            return  # live runs may go past end_time; the record stops at its planned length
        self._rec_time[k] = state.time
        for name, value in values.items():
            self._rec_series[name][k] = value
        if len(self._rec_pos):
            self._rec_pos[k] = state.pos
            self._rec_vel[k] = state.vel
        self._n_samples = k + 1

    # ---------------------------------------------------------------- reading

    def step_part_seconds(self) -> dict[str, float]:
        """Wall time [s] of each part of the steps since the last reset (``time_parts``; zeros
        otherwise): the parts of :data:`sim.timing.STEP_PARTS`, with the candidate renewals
        taken out of "neighbours" and the λ2 solves out of "metrics"."""
        seconds = dict(self.part_times.seconds)
        timed = self._time_parts
        renewals = self._finder.renew_seconds if timed else 0.0
        solves = self._lambda2.seconds if timed else 0.0
        seconds["neighbours"] -= renewals
        seconds["metrics"] -= solves
        parts = {"neighbours": seconds.pop("neighbours"), "candidate renewals": renewals}
        parts.update(seconds)
        parts["lambda2"] = solves
        return parts

    def snapshot(self) -> Snapshot:
        """A consistent copy of the current state (call from the simulation's thread)."""
        state = self.state
        return Snapshot(
            pos=state.pos.copy(),
            vel=state.vel.copy(),
            time=state.time,
            step=state.step,
            neighbours=self._neighbours.idx.copy(),
            colliding=self._colliding.copy(),
            metrics=dict(self._last_metrics),
            config=self.config,
            world=self.world,
            colours=np.asarray(self.colours, dtype=np.int64),
            extra={name: value.copy() for name, value in state.extra.items()},
            perceived=self._realism.perception(),
        )

    def record(
        self,
        *,
        status: str = "done",
        wall_seconds: float = 0.0,
        copy: bool = True,
        config: dict[str, Any] | None = None,
    ) -> RunRecord:
        """The samples taken so far as a :class:`RunRecord`, of ``config`` (JSON; default: this
        simulation's configuration).

        Its arrays are copies, or with ``copy=False`` read-only views of the recorder's own
        arrays, cheap enough to take at every frame of a live session: a sample row is
        written once and never again, and a reset allocates new arrays, so the views stay
        true while the simulation goes on.
        """
        k = self._n_samples
        rows = min(k, len(self._rec_pos))
        take = np.copy if copy else _read_only
        return RunRecord(
            config=self.config.model_dump(mode="json") if config is None else config,
            time=take(self._rec_time[:k]),
            series={name: take(values[:k]) for name, values in self._rec_series.items()},
            pos=take(self._rec_pos[:rows]),
            vel=take(self._rec_vel[:rows]),
            colours=np.asarray(self.colours, dtype=np.int64),
            totals=dict(self.totals),
            status=status,
            steps=self.state.step,
            wall_seconds=wall_seconds,
            version=__version__,
        )

    def run(
        self,
        *,
        progress: ProgressFn | None = None,
        cancel: threading.Event | Callable[[], bool] | None = None,
        progress_every: float = 0.01,
    ) -> RunRecord:
        """Step to ``sim.end_time`` and return the record.

        Args:
            progress: called as ``progress(fraction_done, simulation)`` about every
                ``progress_every`` of the run and at the end.
            cancel: an Event (or a function returning True) that stops the run early; the
                record then has status "cancelled".
        """
        total = self.config.sim.n_steps
        every = max(1, int(total * progress_every))
        is_cancelled = (cancel.is_set if isinstance(cancel, threading.Event) else cancel) or (
            lambda: False
        )
        status = "done"
        start = wallclock.perf_counter()
        while self.state.step < total:
            if is_cancelled():
                status = "cancelled"
                break
            self._step_once()
            if progress is not None and self.state.step % every == 0:
                progress(self.state.step / total, self)
        wall = wallclock.perf_counter() - start
        if progress is not None and status == "done":
            progress(1.0, self)
        return self.record(status=status, wall_seconds=wall)


@numba.njit(cache=True)
def largest_square_norm(vectors: npt.NDArray[np.float64]) -> float:
    """max_i |v_i|² of (N, 3) vectors; NaN if any component is not finite (0 for N = 0)."""
    top = 0.0
    for i in range(vectors.shape[0]):
        square = vectors[i, 0] ** 2 + vectors[i, 1] ** 2 + vectors[i, 2] ** 2
        if not np.isfinite(square):
            return np.nan
        top = max(top, square)
    return top


def run_config(config: Config | Mapping[str, Any], **kwargs: Any) -> RunRecord:
    """Build a Simulation from ``config`` (a Config or plain data) and run it to the end."""
    if not isinstance(config, Config):
        config = validate_config(config)
    return Simulation(config).run(**kwargs)


def _read_only(view: npt.NDArray[Any]) -> npt.NDArray[Any]:
    view.flags.writeable = False
    return view
