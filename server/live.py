"""One live simulation shared by the viewer and the REST API, stepping in its own thread.

The simulation thread owns the :class:`~sim.simulation.Simulation`. It publishes a
:class:`LiveState` after every batch of steps and every command: the snapshot, the samples
recorded since the last reset (read-only views, no copy) and the controls, all from one
moment. Readers (:meth:`LiveSession.state`, ``snapshot``, ``status``, ``record``, ``config``)
take the latest published state and never wait for the simulation thread.

Controls (play, pause, step, speed, parameter changes, reset) are commands that the thread
runs between two batches (a batch lasts at most :data:`MAX_BATCH_WALL`); the caller waits
until its command ran, so that what it reads afterwards is true, and gets the command's error
(a refused parameter change or restart raises :class:`~sim.config.ConfigError` and changes
nothing; a command the thread cannot take because it is compiling a kernel raises
:class:`~server.compiling.EngineCompiling` after :data:`COMPILE_GRACE`). A restart builds
the new simulation in the caller's thread first and swaps it in only when that succeeded.

Pacing: ``speed`` simulated seconds per wall second (1 = real time, ``math.inf`` = as fast as
possible), measured from a reference point (wall time, simulated time) that play, a speed
change, a reset and a step request move to now; a stall of more than :data:`MAX_LAG` moves it
too (the session never races to catch up). ``step(n)`` runs its steps in batches like
playing does, as fast as possible. A diverging simulation pauses with the reason in
``status()["error"]``; reaching ``sim.end_time`` pauses with ``finished`` set.

Two swarms side by side (``compare.algorithm``, see ``sim.compare``): the session then holds
a second simulation of the same configuration with the other algorithm, built, reset, changed
and stepped together with the first (one step of each per step), published as
``LiveState.second`` (shown in its lane east of the first swarm: :class:`LaneSimulation`)
and ``second_record`` (its samples, those of the same configuration flown alone).
Everything else (status, pacing, the REST API's ``/api/live`` fields) is the first swarm's.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar, cast

from server.compiling import WATCH, EngineCompiling
from sim.config import Config, ConfigError, apply_overrides, validate_config
from sim.lanes import lane_offset, snapshot_in_lane
from sim.record import RunRecord
from sim.simulation import Simulation, SimulationDiverged, Snapshot

log = logging.getLogger(__name__)

MAX_BATCH_WALL = 1 / 60
"""Longest stretch of stepping between two publications and two command drains [s of wall
time] (a batch always takes at least one step)."""

MAX_LAG = 0.25
"""A session this far behind its pace [s of simulated time] drops the backlog and goes on at its
pace from now, instead of racing to catch up after a stall (a kernel compiling, a slow frame)."""

MAX_SPEED = 1000.0
"""Largest finite speed multiplier accepted (use math.inf for as fast as possible)."""

MAX_PENDING_STEPS = 1_000_000
"""Most steps requested with ``step(n)`` and not yet taken."""

COMMAND_TIMEOUT = 10.0
"""Longest wait for the simulation thread to take a command [s of wall time]; past it the
command is dropped and the caller gets TimeoutError."""

COMPILE_GRACE = 1.0
"""How long a control waits [s of wall time] for a simulation thread that is compiling a kernel
before it answers :class:`~server.compiling.EngineCompiling` (instead of waiting out
:data:`COMMAND_TIMEOUT`)."""

POLL = 0.1
"""How often a caller waiting for its command checks that the simulation thread lives [s]."""

T = TypeVar("T")


@dataclass(frozen=True)
class LiveState:
    """What readers see of the live simulation, all published at the same moment.

    Attributes:
        snapshot: the swarm; its ``config`` is the configuration in force (live changes
            included, also while paused).
        record: the samples since the last reset (read-only views of the simulation's arrays;
            ``config`` is the configuration in force, ``status`` "done" once finished).
        playing: stepping in real time (times ``speed``); speed: simulated s per wall s.
        rtf: measured wall time per simulated time of the last batch.
        error: why the simulation paused (divergence), or None.
        finished: ``sim.end_time`` reached.
        generation: incremented by every reset and restart.
        second, second_record: the second swarm's snapshot and samples when comparing two
            algorithms (``compare.algorithm``), else None.
    """

    snapshot: Snapshot
    record: RunRecord
    playing: bool
    speed: float
    rtf: float
    error: str | None
    finished: bool
    generation: int
    second: Snapshot | None = None
    second_record: RunRecord | None = None

    def status(self) -> dict[str, Any]:
        """Playing, time, step, end time, speed, real-time factor, error, finished,
        generation and number of agents."""
        snap = self.snapshot
        return {
            "playing": self.playing,
            "time": snap.time,
            "step": snap.step,
            "end_time": snap.config.sim.end_time,
            "speed": self.speed,
            "rtf": self.rtf,
            "error": self.error,
            "finished": self.finished,
            "generation": self.generation,
            "nb_agents": snap.config.swarm.nb_agents,
            "compare": snap.config.compare.algorithm,
        }


class _Command(Generic[T]):
    """A function for the simulation thread, and its outcome for the caller who waits."""

    def __init__(self, fn: Callable[[], T]) -> None:
        self._fn = fn
        self._lock = threading.Lock()
        self._state = "queued"  # then "running" or "cancelled"
        self.done = threading.Event()
        self._result: T | None = None
        self._error: Exception | None = None

    def run(self) -> None:
        """Run the function (unless cancelled), keeping its result or its error."""
        with self._lock:
            if self._state != "queued":
                return
            self._state = "running"
        try:
            self._result = self._fn()
        except Exception as err:  # handed to the caller, who re-raises it
            self._error = err
        finally:
            self.done.set()

    def cancel(self) -> bool:
        """Drop the command if it has not started; whether it was dropped."""
        with self._lock:
            if self._state != "queued":
                return False
            self._state = "cancelled"
            return True

    def outcome(self) -> T:
        """The function's result, or its error raised again (call once ``done``)."""
        if self._error is not None:
            raise self._error
        return cast(T, self._result)


class LiveSession:
    """A live simulation: thread-safe controls and the latest published state.

    Args:
        config: the starting configuration.
        speed: simulated seconds per wall second (``math.inf``: as fast as possible).
        playing: start stepping at once.
        clock: the wall clock of pacing and batches [s] (tests inject a fake one).
    """

    def __init__(
        self,
        config: Config,
        *,
        speed: float = 1.0,
        playing: bool = True,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self._lock = threading.Lock()  # guards the command list
        self._work = threading.RLock()  # held by whoever steps or runs commands
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._commands: list[_Command[Any]] = []
        self._listeners: list[Callable[[str], None]] = []
        self._clock = clock
        self._sim = Simulation(config)
        self._second = second_simulation(config)
        self._config = config
        self._config_data = config.model_dump(mode="json")
        self._second_data = _json_of(self._second)
        self._playing = playing
        self._speed = self._check_speed(speed)
        self._steps_left = 0
        self._error: str | None = None
        self._finished = False
        self._rtf = float("nan")
        self._generation = 0
        self._wall_origin = 0.0
        self._sim_origin = 0.0
        self._driven = False  # advance() has paced from its first call
        self._thread: threading.Thread | None = None
        self._state: LiveState
        self._publish()

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Start the simulation thread (idempotent)."""
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="swarm-sim", daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the simulation thread and wait for it [s]."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def on_event(self, listener: Callable[[str], None]) -> None:
        """Call ``listener(message)`` on notable events (divergence, end, reset)."""
        self._listeners.append(listener)

    # ------------------------------------------------------------------ controls

    def play(self) -> None:
        """Resume stepping (clears a previous error; a finished run stays finished)."""
        self._call(self._do_play)

    def pause(self) -> None:
        """Stop stepping, requested steps included; the state is kept."""
        self._call(self._do_pause)

    def step(self, n: int = 1) -> None:
        """Request ``n`` more steps, taken at once in batches (meant for a paused simulation);
        returns when the request is accepted. A pause or a reset drops the steps not taken."""
        if not 1 <= n <= MAX_PENDING_STEPS:
            raise ValueError(f"step: n must be between 1 and {MAX_PENDING_STEPS:,}")
        self._call(lambda: self._do_step(n))

    def set_speed(self, speed: float) -> None:
        """Simulated seconds per wall second (``math.inf``: as fast as possible)."""
        value = self._check_speed(speed)
        self._call(lambda: self._do_set_speed(value))

    def set_params(self, changes: Mapping[str, Any]) -> Config:
        """Apply live changes before the next step (ConfigError names a refused field and
        changes nothing). Returns the configuration now in force."""
        return self._call(lambda: self._do_set_params(changes))

    def reset(self, config: Config | None = None) -> None:
        """Start over from t = 0, with ``config`` if given (any field may change).

        The new simulation is built first, in the caller's thread: ConfigError (for instance
        agents that cannot be placed) leaves the running one untouched.
        """
        config = self.config if config is None else config
        built = Simulation(config)
        second = second_simulation(config)
        self._call(lambda: self._do_swap(built, second))

    def restart_with(self, changes: Mapping[str, Any]) -> Config:
        """Restart with ``changes`` to any field (N, dynamics, map, seed...); ConfigError if
        they are invalid or the swarm cannot be built (nothing changes then)."""
        config = validate_config(apply_overrides(self.config.model_dump(mode="python"), changes))
        self.reset(config)
        return config

    # ------------------------------------------------------------------ reading

    def state(self) -> LiveState:
        """The latest published state (never waits for the simulation thread)."""
        return self._state

    @property
    def config(self) -> Config:
        """The configuration of the running swarm (live changes included)."""
        return self._state.snapshot.config

    def snapshot(self) -> Snapshot:
        """The latest published swarm (a copy; safe from any thread)."""
        return self._state.snapshot

    def status(self) -> dict[str, Any]:
        """Playing, time, speed, measured real-time factor, error, finished, generation."""
        return self._state.status()

    def record(self) -> RunRecord:
        """The samples since the last reset, as last published (never waits)."""
        return self._state.record

    # ------------------------------------------------------------------ commands

    def _call(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` in the simulation thread between two batches and return its result (or
        raise its error); in the caller's thread when no simulation thread runs."""
        command = _Command(fn)
        if threading.current_thread() is self._thread:  # a listener of the simulation thread
            command.run()
            return command.outcome()
        with self._lock:
            self._commands.append(command)
        self._wake.set()
        sent = time.monotonic()
        while not command.done.is_set():
            waited = time.monotonic() - sent
            if not self._running():
                self._serve_here()
            elif waited > COMPILE_GRACE and self._compiling() and command.cancel():
                raise EngineCompiling()
            elif waited > COMMAND_TIMEOUT and command.cancel():
                raise TimeoutError(
                    f"the live simulation did not take the command in {COMMAND_TIMEOUT:g} s"
                )
            command.done.wait(POLL)
        return command.outcome()

    def _compiling(self) -> bool:
        """Whether the simulation thread is compiling a kernel now."""
        return self._thread is not None and WATCH.compiling(self._thread.ident)

    def _running(self) -> bool:
        return self._thread is not None and self._thread.is_alive() and not self._stop.is_set()

    def advance(self, max_wall: float = MAX_BATCH_WALL, max_lag: float = MAX_LAG) -> bool:
        """Run the queued commands and one batch of steps in the caller's thread, as the
        simulation thread would: for a driver that steps many sessions in one thread
        (``server.viewer.sandbox``) instead of :meth:`start`. The batch lasts at most
        ``max_wall`` [s of wall time]; a session more than ``max_lag`` simulated seconds
        behind its pace drops the backlog (it slows down instead of racing to catch up).
        Returns whether it stepped.

        Raises:
            RuntimeError: the session runs its own thread.
        """
        if self._running():
            raise RuntimeError("advance: this session steps in its own thread")
        with self._work:
            if not self._driven:
                self._driven = True
                self._pace_from_now()
            self._run_commands()
            if self._steps_left:
                self._step_batch()
                return True
            if not self._playing or self._finished:
                return False
            return self._play_batch(max_wall, max_lag)

    def _serve_here(self) -> None:
        """Without a simulation thread: the queued commands and requested steps, now."""
        with self._work:
            self._run_commands()
            while self._steps_left:
                self._step_batch()

    def _run_commands(self) -> None:
        with self._lock:
            commands, self._commands = self._commands, []
        for command in commands:
            command.run()
        if commands:
            self._publish()

    def _do_play(self) -> None:
        self._error = None
        if not self._finished:
            self._playing = True
        self._pace_from_now()

    def _do_pause(self) -> None:
        self._playing = False
        self._steps_left = 0

    def _do_step(self, n: int) -> None:
        self._steps_left = min(self._steps_left + n, MAX_PENDING_STEPS)

    def _do_set_speed(self, speed: float) -> None:
        self._speed = speed
        self._pace_from_now()

    def _do_set_params(self, changes: Mapping[str, Any]) -> Config:
        config = self._sim.set_params(changes)
        if self._second is not None:  # the same changes: the first accepted them
            self._second.set_params(changes)
        self._set_config(config)
        return self._config

    def _do_swap(self, built: Simulation, second: Simulation | None) -> None:
        self._sim = built
        self._second = second
        self._set_config(built.config)
        self._steps_left = 0
        self._error = None
        self._finished = False
        self._generation += 1
        self._pace_from_now()
        self._emit("reset")

    def _set_config(self, config: Config) -> None:
        self._config = config
        self._config_data = config.model_dump(mode="json")
        self._second_data = _json_of(self._second)

    # ------------------------------------------------------------------ the thread

    def _loop(self) -> None:
        self._pace_from_now()
        while not self._stop.is_set():
            with self._work:
                self._run_commands()
                if self._steps_left:
                    self._step_batch()
                    continue
                playing = self._playing and not self._finished
                if playing and self._play_batch():
                    continue
            self._wait(self._idle_wait() if playing else 0.05)

    def _wait(self, seconds: float) -> None:
        """Sleep up to ``seconds`` of wall time, or until a command arrives."""
        self._wake.wait(seconds)
        self._wake.clear()

    def _idle_wait(self) -> float:
        """Wall time until the next step is due when playing [s] (at most 10 ms)."""
        return min(self._sim.config.sim.dt / max(self._speed, 1e-9), 0.01)

    def _lag(self) -> float:
        """How far the simulation is behind its pace [s of simulated time]."""
        if not math.isfinite(self._speed):
            return 0.0
        target = self._sim_origin + (self._clock() - self._wall_origin) * self._speed
        return target - self._sim.state.time

    def _pace_from_now(self) -> None:
        """Measure pacing from now: wall and simulated origins."""
        self._wall_origin = self._clock()
        self._sim_origin = self._sim.state.time

    def _step_due(self, dt: float) -> bool:
        """Whether playing at ``speed`` wants another step of ``dt`` [s] now."""
        if not math.isfinite(self._speed):
            return True
        target = self._sim_origin + (self._clock() - self._wall_origin) * self._speed
        return self._sim.state.time + dt <= target + 1e-12

    def _play_batch(self, max_wall: float = MAX_BATCH_WALL, max_lag: float = MAX_LAG) -> bool:
        """Step as pacing wants for at most ``max_wall`` [s], after dropping a backlog of more
        than ``max_lag`` [s simulated]; publish what changed; whether it stepped."""
        if self._lag() > max_lag:
            self._pace_from_now()
        dt = self._sim.config.sim.dt
        start = self._clock()
        steps = 0
        halted = False
        while self._clock() - start < max_wall and self._step_due(dt):
            if not self._take_step():
                halted = True
                break
            steps += 1
        if steps:
            self._rtf = (self._clock() - start) / (steps * dt)
        if steps or halted:
            self._publish()
        return steps > 0

    def _step_batch(self) -> None:
        """Take requested steps for at most MAX_BATCH_WALL (one at least); publish."""
        dt = self._sim.config.sim.dt
        start = self._clock()
        steps = 0
        while self._steps_left and (steps == 0 or self._clock() - start < MAX_BATCH_WALL):
            self._steps_left -= 1
            if not self._take_step():
                break
            steps += 1
        if steps:
            self._rtf = (self._clock() - start) / (steps * dt)
        self._pace_from_now()
        self._publish()

    def _take_step(self) -> bool:
        """One step; False (paused, requested steps dropped) at the end of the run or on
        divergence."""
        if self._sim.state.step >= self._sim.config.sim.n_steps:
            self._finished = True
            self._halt("finished: reached sim.end_time")
            return False
        try:
            self._sim.step()
            if self._second is not None:
                self._step_second(self._second)
        except (SimulationDiverged, ConfigError) as err:
            self._error = str(err)
            self._halt(f"paused: {err}")
            return False
        return True

    @staticmethod
    def _step_second(second: Simulation) -> None:
        """One step of the second swarm; its errors say which swarm failed."""
        try:
            second.step()
        except SimulationDiverged as err:
            raise SimulationDiverged(f"the {second.config.swarm.algorithm} swarm: {err}") from err

    def _halt(self, message: str) -> None:
        self._playing = False
        self._steps_left = 0
        self._emit(message)

    def _publish(self) -> None:
        """Make the current state what readers see."""
        finished = self._finished
        status = "done" if finished else "cancelled"
        second = self._second
        self._state = LiveState(
            snapshot=dataclasses.replace(self._sim.snapshot(), config=self._config),
            record=self._sim.record(status=status, copy=False, config=self._config_data),
            playing=self._playing,
            speed=self._speed,
            rtf=self._rtf,
            error=self._error,
            finished=finished,
            generation=self._generation,
            second=None if second is None else second.snapshot(),
            second_record=None
            if second is None
            else second.record(status=status, copy=False, config=self._second_data or {}),
        )

    def _emit(self, message: str) -> None:
        log.info("live simulation: %s", message)
        for listener in list(self._listeners):
            try:
                listener(message)
            except Exception:  # a broken listener must not stop the simulation
                log.exception("live-simulation listener failed")

    @staticmethod
    def _check_speed(speed: float) -> float:
        if not (speed == math.inf or (math.isfinite(speed) and 0 < speed <= MAX_SPEED)):
            raise ValueError(f"speed: must be in (0, {MAX_SPEED:g}] or inf, got {speed}")
        return float(speed)


class LaneSimulation(Simulation):
    """The second swarm's simulation (``sim.compare``): it flies in its own coordinates, as
    its configuration flown alone would, and its snapshots show it in its lane, ``east``
    [m] east of the first swarm (:func:`sim.lanes.snapshot_in_lane`)."""

    @property
    def east(self) -> float:
        """How far east of the first swarm it is shown [m] (:func:`sim.lanes.lane_offset`)."""
        return lane_offset(self.config.map, self.world)

    def snapshot(self) -> Snapshot:
        """The current state, shown in the lane (positions and world moved east)."""
        return snapshot_in_lane(super().snapshot(), self.east)


def second_simulation(config: Config) -> LaneSimulation | None:
    """The simulation of the swarm compared with ``config``'s (``compare.algorithm``), in
    its lane, or None when there is none to compare."""
    second = config.second_swarm()
    return None if second is None else LaneSimulation(second)


def _json_of(simulation: Simulation | None) -> dict[str, Any] | None:
    return None if simulation is None else simulation.config.model_dump(mode="json")
