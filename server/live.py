"""One live simulation shared by the viewer and the REST API, stepping in its own thread.

The simulation thread owns the :class:`~sim.simulation.Simulation`. Other threads (GUI
callbacks, HTTP handlers) only queue commands (play, pause, step, reset, parameter changes)
and read the latest published :class:`~sim.simulation.Snapshot`; nobody blocks the stepping.
Pacing: ``speed`` simulated seconds per wall second (1 = real time, ``math.inf`` = as fast as
possible). A diverging simulation pauses with the reason in ``status()["error"]``; reaching
``sim.end_time`` pauses with ``finished`` set.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from sim.config import Config, ConfigError, apply_overrides, validate_config
from sim.record import RunRecord
from sim.simulation import Simulation, SimulationDiverged, Snapshot

log = logging.getLogger(__name__)

MAX_BATCH_WALL = 1 / 60
"""Longest stretch of stepping between two published snapshots [s of wall time]."""

MAX_SPEED = 1000.0
"""Largest finite speed multiplier accepted (use math.inf for as fast as possible)."""


class LiveSession:
    """A live simulation: thread-safe controls and the latest snapshot.

    Args:
        config: the starting configuration.
        speed: simulated seconds per wall second (``math.inf``: as fast as possible).
        playing: start stepping at once.
    """

    def __init__(self, config: Config, *, speed: float = 1.0, playing: bool = True) -> None:
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._commands: list[Callable[[], None]] = []
        self._listeners: list[Callable[[str], None]] = []
        self._sim = Simulation(config)
        self._snapshot = self._sim.snapshot()
        self._playing = playing
        self._speed = self._check_speed(speed)
        self._error: str | None = None
        self._finished = False
        self._rtf = float("nan")
        self._generation = 0
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Start the simulation thread (idempotent)."""
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="swarm-sim", daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the simulation thread and wait for it."""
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
        self._queue(self._do_play)

    def pause(self) -> None:
        """Stop stepping; the state is kept."""
        self._queue(lambda: setattr(self, "_playing", False))

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps now (meant for a paused simulation)."""
        if not 1 <= n <= 1_000_000:
            raise ValueError("step: n must be between 1 and 1,000,000")
        self._queue(lambda: self._advance(n) or self._publish())

    def set_speed(self, speed: float) -> None:
        """Simulated seconds per wall second (``math.inf``: as fast as possible)."""
        value = self._check_speed(speed)
        self._queue(lambda: setattr(self, "_speed", value))

    def set_params(self, changes: Mapping[str, Any]) -> Config:
        """Validate live changes now (ConfigError names the field) and apply them between steps.

        Returns the configuration that will be in force.
        """
        return self._sim.set_params(changes)

    def reset(self, config: Config | None = None) -> None:
        """Start over from t = 0, with ``config`` if given (any field may change)."""
        self._queue(lambda: self._do_reset(config))

    def restart_with(self, changes: Mapping[str, Any]) -> Config:
        """Validate ``changes`` to any field (N, dynamics, map, seed...) and restart with them."""
        config = validate_config(apply_overrides(self.config.model_dump(mode="python"), changes))
        self.reset(config)
        return config

    # ------------------------------------------------------------------ reading

    @property
    def config(self) -> Config:
        """The configuration in force (or queued to be)."""
        return self._snapshot.config

    def snapshot(self) -> Snapshot:
        """The latest published state (a copy; safe from any thread)."""
        with self._lock:
            return self._snapshot

    def status(self) -> dict[str, Any]:
        """Playing, time, speed, measured real-time factor, error, finished, generation."""
        with self._lock:
            snap = self._snapshot
            return {
                "playing": self._playing,
                "time": snap.time,
                "step": snap.step,
                "end_time": snap.config.sim.end_time,
                "speed": self._speed,
                "rtf": self._rtf,
                "error": self._error,
                "finished": self._finished,
                "generation": self._generation,
                "nb_agents": snap.config.swarm.nb_agents,
            }

    def record(self) -> RunRecord:
        """The samples of the current run so far (taken between two steps)."""
        result: list[RunRecord] = []
        done = threading.Event()

        def take() -> None:
            result.append(self._sim.record(status="done" if self._finished else "cancelled"))
            done.set()

        if self._thread is None or not self._thread.is_alive():
            take()
        else:
            self._queue(take)
            if not done.wait(10.0):
                raise TimeoutError("the simulation thread did not answer")
        return result[0]

    # ------------------------------------------------------------------ the thread

    def _queue(self, command: Callable[[], None]) -> None:
        with self._lock:
            self._commands.append(command)
        self._wake.set()
        if self._thread is None or not self._thread.is_alive():
            self._run_commands()

    def _run_commands(self) -> None:
        with self._lock:
            commands, self._commands = self._commands, []
        for command in commands:
            try:
                command()
            except (ConfigError, ValueError) as err:
                self._emit(f"command refused: {err}")

    def _loop(self) -> None:
        wall_origin = time.perf_counter()
        sim_origin = self._sim.state.time
        last_speed = self._speed
        while not self._stop.is_set():
            self._run_commands()
            if not self._playing or self._finished:
                self._wake.wait(0.05)
                self._wake.clear()
                wall_origin, sim_origin = time.perf_counter(), self._sim.state.time
                continue
            if self._speed != last_speed:
                wall_origin, sim_origin, last_speed = (
                    time.perf_counter(),
                    self._sim.state.time,
                    self._speed,
                )
            self._run_batch(wall_origin, sim_origin)

    def _run_batch(self, wall_origin: float, sim_origin: float) -> None:
        dt = self._sim.config.sim.dt
        start = time.perf_counter()
        steps = 0
        while time.perf_counter() - start < MAX_BATCH_WALL:
            if math.isfinite(self._speed):
                target = sim_origin + (time.perf_counter() - wall_origin) * self._speed
                if self._sim.state.time + dt > target + 1e-12:
                    break
            if not self._advance(1):
                break
            steps += 1
        elapsed = time.perf_counter() - start
        if steps:
            self._rtf = elapsed / (steps * dt)
            self._publish()
        else:
            self._wake.wait(min(dt / max(self._speed, 1e-9), 0.01))
            self._wake.clear()

    def _advance(self, n: int) -> bool:
        """Step n times; False (and paused) on divergence or at the end of the run."""
        try:
            for _ in range(n):
                if self._sim.state.step >= self._sim.config.sim.n_steps:
                    self._finished = True
                    self._playing = False
                    self._emit("finished: reached sim.end_time")
                    break
                self._sim.step()
        except SimulationDiverged as err:
            self._error = str(err)
            self._playing = False
            self._emit(f"paused: {err}")
        except ConfigError as err:
            self._error = str(err)
            self._playing = False
            self._emit(f"paused: {err}")
        return self._playing

    def _publish(self) -> None:
        snap = self._sim.snapshot()
        with self._lock:
            self._snapshot = snap

    def _do_play(self) -> None:
        self._error = None
        if not self._finished:
            self._playing = True

    def _do_reset(self, config: Config | None) -> None:
        self._sim.reset(config)
        self._error = None
        self._finished = False
        self._generation += 1
        self._publish()
        self._emit("reset")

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
