"""The run manager: a bounded queue of runs executed by worker processes.

The engine is CPU-bound, so each run executes in one of ``settings.workers`` long-lived worker
processes (``multiprocessing`` with the *spawn* start method, safe next to threads). One
dispatcher thread per worker takes the oldest queued run, sends its config down a pipe, relays
progress messages, and stores the result the worker sends back (series and trajectory are
compressed in the worker, so the serving process stays light).

Faults: a worker that dies (killed, out of memory) marks its run ``failed`` and is replaced; a
diverging simulation ends ``failed`` with the engine's reason and keeps its samples up to the
divergence. Cancelling sets the worker's cancel event; the engine stops between two steps.

Limits: a run past ``settings.max_run_wall_seconds`` of wall time is stopped by its worker
between two steps and ends ``failed`` with its samples so far; a worker still busy
``WALL_GRACE_SECONDS`` later (stuck in one step or in its set-up) is killed. A result that would
take the store past its quota (:class:`~server.store.StoreFull`) is stored as a ``failed`` run
without series or trajectory, with the reason. Before that, a run is refused at submission
(StoreFull, 507) unless an upper bound on its results (:func:`estimate_result_bytes`) fits the
quota beside the stored results and the bounds of the runs already queued or running, which
stay reserved until each run ends: runs are not computed for nothing.

A store that cannot be written (a full disk: :class:`~server.store.StoreWriteError`) stops
nothing for good: a dispatcher that cannot mark a run running puts it back at the head of the
queue and tries again every ``store_retry`` seconds; one that cannot store a result tries
again after ``store_retry`` seconds, and from then on, when the result still cannot be
written, stores the run ``failed`` with the store's error and no series or trajectory (a
small write may fit where the result does not); while the store takes no write at all, it
keeps trying, so queued runs start and the running one ends once the store can be written
again. While the queue is empty, dispatcher 0 checks every ``store_retry`` seconds whether a
store that failed a write takes one again (:meth:`~server.store.RunStore.check_writable`).
A dispatcher logs any other error, fails its run if it can, and goes on: it never ends
before :meth:`RunManager.close`.

Shutdown: running runs are asked to stop, get ``settings.shutdown_grace`` seconds, and end
``interrupted`` (with their samples so far); queued runs stay queued in the store and start
again with the next server. At start-up, runs the store still lists as ``running`` (the
previous server died) are marked ``interrupted``.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from multiprocessing.synchronize import Event
from typing import Any

from server.settings import Settings
from server.store import (
    NewRun,
    RunResult,
    RunStore,
    StoreFull,
    StoreWriteError,
    new_run_id,
    result_bytes_bound,
)
from sim.config import Config, ConfigError, validate_config
from sim.parallel import auto_threads
from sim.simulation import Simulation, SimulationDiverged

log = logging.getLogger(__name__)

WORKER_NICENESS = 10
"""Scheduling priority lowered for the worker processes (Unix niceness added)."""

POLL_SECONDS = 0.2
"""How often a dispatcher checks that its worker is alive while waiting for messages."""

WALL_GRACE_SECONDS = 30.0
"""Time a worker gets to stop a run past its wall-time limit before it is killed [s]."""

STORE_RETRY_SECONDS = 5.0
"""Wait before a dispatcher tries again a write that the store could not make [s]."""


class QueueFull(RuntimeError):
    """The queue holds ``max_queued`` runs; ``retry_after`` is a wait estimate [s]."""

    def __init__(self, retry_after: int) -> None:
        super().__init__(f"the run queue is full; retry in about {retry_after} s")
        self.retry_after = retry_after


def check_limits(config: Config, settings: Settings) -> None:
    """Raise :class:`ConfigError` (one ``field.path: reason`` line each) past a server limit."""
    problems = []
    n = config.swarm.nb_agents
    if n > settings.max_agents:
        problems.append(
            f"swarm.nb_agents: {n} agents exceed this server's limit of {settings.max_agents} "
            "(SWARMLAB_MAX_AGENTS)"
        )
    if config.sim.end_time > settings.max_end_time:
        problems.append(
            f"sim.end_time: {config.sim.end_time:g} s exceeds this server's limit of "
            f"{settings.max_end_time:g} s (SWARMLAB_MAX_END_TIME)"
        )
    steps = config.sim.n_steps
    if steps > settings.max_steps:
        problems.append(
            f"sim.dt: {steps} steps (sim.end_time {config.sim.end_time:g} s / sim.dt "
            f"{config.sim.dt:g} s) exceed this server's limit of {settings.max_steps} steps "
            "per run (SWARMLAB_MAX_STEPS); raise sim.dt or shorten sim.end_time"
        )
    samples = steps // config.sim.steps_per_sample + 1
    if samples > settings.max_samples:
        problems.append(
            f"sim.sample_period: {samples} samples exceed this server's limit of "
            f"{settings.max_samples} (SWARMLAB_MAX_SAMPLES); raise sim.sample_period"
        )
    elif config.sim.record_trajectory and samples * n > settings.max_trajectory_points:
        problems.append(
            f"sim.record_trajectory: {samples} samples x {n} agents exceed this server's "
            f"limit of {settings.max_trajectory_points} agent-samples "
            "(SWARMLAB_MAX_TRAJECTORY_POINTS); raise sim.sample_period or set it false"
        )
    if problems:
        raise ConfigError("\n".join(problems))


def estimate_result_bytes(config: Config) -> int:
    """Upper bound on what a run of ``config`` leaves in the store [bytes]: its series of
    every sample, and a trajectory of every sample when ``sim.record_trajectory`` is on
    (:func:`~server.store.result_bytes_bound`)."""
    samples = config.sim.n_steps // config.sim.steps_per_sample + 1
    frames = samples if config.sim.record_trajectory else 0
    return result_bytes_bound(samples, config.swarm.nb_agents, frames)


RESERVATION_SUBJECT = (
    "this run (an upper bound on its results from its agents, samples and trajectory)"
)
"""Who needs the room, in the message of a submission refused for the quota."""


# ---------------------------------------------------------------------------- worker side


def worker_threads(workers: int) -> int:
    """The most kernel threads of a worker: every core. Each worker's thread policy
    (sim.parallel) times its steps on one thread and on all of them and keeps the faster, so
    that a run alone on the machine has every core and runs side by side settle on one
    thread each (``workers`` busy workers slow each other's threads down, and the policy sees
    it)."""
    return max(1, os.cpu_count() or 1)


def wall_time_reason(limit: float) -> str:
    """Why a run stopped at its wall-time limit of ``limit`` seconds."""
    return f"stopped after {limit:g} s of wall time (SWARMLAB_MAX_RUN_WALL_SECONDS)"


def _worker_main(conn: Connection, cancel: Event, threads: int, max_wall_seconds: float) -> None:
    """Body of a worker process: run the configs received on ``conn`` until ``None``, each on
    ``threads`` kernel threads and for at most ``max_wall_seconds`` of wall time."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    os.nice(WORKER_NICENESS)  # the serving process answers first when the cores are busy
    auto_threads(threads)  # the thread policy, up to ``threads`` (sim.parallel)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        run_id, config_data = task
        result = execute_run(conn, run_id, config_data, cancel, max_wall_seconds=max_wall_seconds)
        conn.send(("result", run_id, result))


def execute_run(
    conn: Connection | None,
    run_id: str,
    config_data: Mapping[str, Any],
    cancel: Event,
    *,
    max_wall_seconds: float = math.inf,
    clock: Callable[[], float] = time.monotonic,
) -> RunResult:
    """Run one config to its end (or to a cancel) and pack the result; never raises.

    Past ``max_wall_seconds`` on ``clock`` [s], counted from the call (set-up included), the
    run stops between two steps and ends ``failed`` with its samples so far.
    """
    deadline = clock() + max_wall_seconds
    out_of_time = False

    def stop() -> bool:
        nonlocal out_of_time
        out_of_time = clock() > deadline
        return out_of_time or cancel.is_set()

    try:
        simulation = Simulation(validate_config(config_data))
    except Exception as err:
        return RunResult.failure(f"{type(err).__name__}: {err}")

    def progress(fraction: float, _: Simulation) -> None:
        if conn is not None:
            conn.send(("progress", run_id, fraction))

    start = time.perf_counter()
    try:
        record = simulation.run(progress=progress, cancel=stop)
    except SimulationDiverged as err:
        record = simulation.record(status="failed", wall_seconds=time.perf_counter() - start)
        return RunResult.from_record(record, status="failed", error=str(err))
    except Exception as err:
        return RunResult.failure(f"{type(err).__name__}: {err}")
    if out_of_time:
        return RunResult.from_record(
            record, status="failed", error=wall_time_reason(max_wall_seconds)
        )
    return RunResult.from_record(record)


# ---------------------------------------------------------------------------- server side


@dataclass
class _Slot:
    """One worker process and the run it is busy with."""

    index: int
    cancel: Event
    process: BaseProcess | None = None
    conn: Connection | None = None
    run_id: str | None = None
    interrupt: bool = False


class RunManager:
    """Queue, workers and bookkeeping of REST runs.

    Args:
        store: where runs and results live.
        settings: ``workers``, ``max_queued``, ``max_run_wall_seconds`` and ``shutdown_grace``
            are read.
        wall_grace: seconds a worker gets, past a run's wall-time limit, before it is killed.
        store_retry: seconds between two tries of a write the store could not make
            (default: STORE_RETRY_SECONDS).
    """

    def __init__(
        self,
        store: RunStore,
        settings: Settings,
        *,
        wall_grace: float = WALL_GRACE_SECONDS,
        store_retry: float | None = None,
    ) -> None:
        self.store = store
        self.settings = settings
        self.wall_grace = wall_grace
        self.store_retry = STORE_RETRY_SECONDS if store_retry is None else store_retry
        self._ctx = mp.get_context("spawn")
        self._cond = threading.Condition()
        self._queue: deque[str] = deque()
        self._reserved = 0  # queue slots taken by submissions writing their row
        self._room: dict[str, int] = {}  # store bytes held for each queued or running run
        self._progress: dict[str, float] = {}
        self._durations: deque[float] = deque(maxlen=32)
        self._slots = [_Slot(i, self._ctx.Event()) for i in range(settings.workers)]
        self._threads: list[threading.Thread] = []
        self._closing = False
        self._closed_at = math.inf

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Recover the store's state and start the dispatchers (workers spawn on demand)."""
        interrupted = self.store.mark_interrupted("the server stopped while the run was running")
        with self._cond:
            for run_id in self.store.ids_with_status("queued"):
                self._queue.append(run_id)
                self._room[run_id] = self._stored_estimate(run_id)
        log.info(
            "run manager started",
            extra={
                "workers": len(self._slots),
                "requeued": len(self._queue),
                "interrupted": interrupted,
            },
        )
        for slot in self._slots:
            thread = threading.Thread(
                target=self._dispatch, args=(slot,), name=f"run-dispatch-{slot.index}", daemon=True
            )
            thread.start()
            self._threads.append(thread)

    def close(self) -> None:
        """Interrupt running runs (after the grace period), stop the workers, keep the queue."""
        with self._cond:
            self._closing = True
            self._closed_at = time.monotonic()
            for slot in self._slots:
                if slot.run_id is not None:
                    slot.interrupt = True
                    slot.cancel.set()
            self._cond.notify_all()
        for thread in self._threads:
            thread.join(self.settings.shutdown_grace + 5.0)
        for slot in self._slots:
            self._stop_worker(slot)

    # ------------------------------------------------------------------ requests

    def submit(
        self,
        config: Config,
        *,
        preset: str | None = None,
        overrides: Mapping[str, Any] | None = None,
    ) -> str:
        """Queue a run; return its id.

        Raises :class:`QueueFull` when the queue is full, :class:`StoreFull` when an upper
        bound on the run's results does not fit the store's quota beside the stored results
        and those held for the runs queued or running, :class:`StoreWriteError` when the store
        cannot be written.
        """
        run_id = new_run_id()
        needed = estimate_result_bytes(config)
        with self._cond:
            self.store.ensure_room(
                needed, reserved=sum(self._room.values()), what=RESERVATION_SUBJECT
            )
            if len(self._queue) + self._reserved >= self.settings.max_queued or self._closing:
                raise QueueFull(self.retry_after())
            self._reserved += 1  # a queue slot, held while the row is written without the lock
            self._room[run_id] = needed
        row = NewRun(
            run_id, config.model_dump(mode="json"), preset=preset, overrides=dict(overrides or {})
        )
        try:
            self.store.create(row)
        except BaseException:
            with self._cond:
                self._reserved -= 1
                self._room.pop(run_id, None)
            raise
        with self._cond:
            self._reserved -= 1
            self._queue.append(run_id)
            self._cond.notify()
        log.info("run queued", extra={"run_id": run_id, "queued": len(self._queue)})
        return run_id

    def _stored_estimate(self, run_id: str) -> int:
        """The bound of :func:`estimate_result_bytes` for a stored run (0 when its config no
        longer validates: it will fail without results)."""
        run = self.store.get(run_id)
        try:
            return estimate_result_bytes(validate_config(run["config"])) if run else 0
        except ConfigError:
            return 0

    def cancel(self, run_id: str) -> str | None:
        """Cancel a queued or running run: ``"cancelled"`` (it was queued), ``"cancelling"``
        (the worker is told to stop) or None (the run is not active here)."""
        with self._cond:
            if run_id in self._queue:  # stored first: a failed write leaves it queued
                self.store.set_status(run_id, "cancelled", "cancelled before it started")
                self._queue.remove(run_id)
                self._room.pop(run_id, None)
                return "cancelled"
            for slot in self._slots:
                if slot.run_id == run_id:
                    slot.cancel.set()
                    return "cancelling"
        return None

    def progress(self, run_id: str) -> float | None:
        """Fraction done of a running run (None if it is not running here)."""
        return self._progress.get(run_id)

    def retry_after(self) -> int:
        """Seconds until a queue slot is likely to free up (1 to 3600)."""
        mean = sum(self._durations) / len(self._durations) if self._durations else 5.0
        return int(min(3600, max(1, math.ceil(mean / len(self._slots)))))

    def stats(self) -> dict[str, int]:
        """Queued runs, running runs, live worker processes, live dispatcher threads."""
        with self._cond:
            return {
                "queued": len(self._queue),
                "running": sum(s.run_id is not None for s in self._slots),
                "workers_alive": sum(
                    s.process is not None and s.process.is_alive() for s in self._slots
                ),
                "workers": len(self._slots),
                "dispatchers_alive": sum(thread.is_alive() for thread in self._threads),
            }

    def worker_pid(self, run_id: str) -> int | None:
        """Process id of the worker running ``run_id`` (None if none)."""
        with self._cond:
            for slot in self._slots:
                if slot.run_id == run_id and slot.process is not None:
                    return slot.process.pid
        return None

    # ------------------------------------------------------------------ dispatching

    def _dispatch(self, slot: _Slot) -> None:
        """Body of a dispatcher thread: run the queue's runs on ``slot`` until close."""
        while (run_id := self._next_run(slot)) is not None:
            try:
                self._execute(slot, run_id)
            except Exception as err:  # a pipe or the store failed: record it, keep serving
                log.exception("dispatcher error", extra={"run_id": run_id})
                self._fail_if_possible(run_id, f"server error: {err}")
                self._stop_worker(slot)
            finally:
                with self._cond:
                    slot.run_id = None
                    if run_id not in self._queue:  # ended, not put back
                        self._room.pop(run_id, None)
                self._progress.pop(run_id, None)

    def _next_run(self, slot: _Slot) -> str | None:
        """Wait for a queued run and give it to ``slot`` (None once closing). While waiting,
        dispatcher 0 wakes every ``store_retry`` seconds to check whether a store that failed
        a write takes writes again."""
        watcher = slot.index == 0
        while True:
            with self._cond:
                if not self._queue and not self._closing:
                    self._cond.wait(self.store_retry if watcher else None)
                probe = watcher and self.store.write_error is not None
                if self._closing:
                    return None
                if self._queue:
                    run_id = self._queue.popleft()
                    slot.run_id, slot.interrupt = run_id, False
                    slot.cancel.clear()
                    return run_id
            if probe:
                self.store.check_writable()

    def _fail_if_possible(self, run_id: str, reason: str) -> None:
        """Mark a run failed; a store that cannot take it is logged (the run is then marked
        interrupted at the next start)."""
        try:
            self.store.set_status(run_id, "failed", reason)
        except Exception:
            log.exception("could not mark the run failed", extra={"run_id": run_id})

    def _wait_for_store(self) -> bool:
        """Wait ``store_retry`` seconds before writing again; False when closing."""
        with self._cond:
            return not self._cond.wait_for(lambda: self._closing, self.store_retry)

    def _execute(self, slot: _Slot, run_id: str) -> None:
        run = self.store.get(run_id)
        if run is None or run["status"] != "queued":
            return  # deleted or cancelled while queued
        self._ensure_worker(slot)
        assert slot.conn is not None
        try:
            self.store.mark_running(run_id)
        except StoreWriteError:
            log.warning("run not started: the store cannot be written", extra={"run_id": run_id})
            with self._cond:
                self._queue.appendleft(run_id)  # still queued in the store too
            self._wait_for_store()
            return
        self._progress[run_id] = 0.0
        log.info("run started", extra={"run_id": run_id, "worker": slot.index})
        started = time.monotonic()
        slot.conn.send((run_id, run["config"]))
        result = self._await_result(slot, run_id, started)
        if slot.interrupt:
            result.status, result.error = "interrupted", "the server shut down during the run"
        result = self._store_result(run_id, result)
        self._durations.append(time.monotonic() - started)
        log.info(
            "run ended",
            extra={
                "run_id": run_id,
                "status": result.status,
                "error": result.error,
                "wall_seconds": round(result.wall_seconds, 3),
            },
        )

    def _store_result(self, run_id: str, result: RunResult) -> RunResult:
        """Store a result and return what was stored, trying again while the store cannot be
        written: the result itself twice, ``store_retry`` seconds apart, then on every try
        the run ``failed`` with the store's error and no data when the result still does not
        fit. Gives up at close (the run is marked interrupted at the next start)."""
        tries = 0
        while True:
            try:
                return self._finish(run_id, result)
            except StoreWriteError as err:
                tries += 1
                log.warning("result not stored", extra={"run_id": run_id, "tries": tries})
                failed = replace(
                    result,
                    status="failed",
                    error=f"the run's results could not be stored: {err}",
                    series_blob=None,
                    trajectory_blob=None,
                )
                if tries > 1:
                    try:
                        self.store.finish(run_id, failed)
                        return failed
                    except StoreWriteError:
                        pass
                if not self._wait_for_store():
                    return failed

    def _finish(self, run_id: str, result: RunResult) -> RunResult:
        """Store a result and return it; one past the store's quota is stored as a ``failed``
        run without series or trajectory, and that is returned."""
        try:
            self.store.finish(run_id, result)
        except StoreFull as err:
            result = replace(
                result, status="failed", error=str(err), series_blob=None, trajectory_blob=None
            )
            self.store.finish(run_id, result)
        return result

    def _await_result(self, slot: _Slot, run_id: str, started: float) -> RunResult:
        """The worker's result for ``run_id``, sent at ``started`` (``time.monotonic()``), or a
        failure when the worker dies, outlives the wall-time limit or the server shuts down."""
        assert slot.conn is not None and slot.process is not None
        kill_at = started + self.settings.max_run_wall_seconds + self.wall_grace
        while True:
            if self._closing and time.monotonic() - self._closed_at > self.settings.shutdown_grace:
                self._stop_worker(slot, kill=True)
                return RunResult.failure("the server shut down during the run")
            if time.monotonic() > kill_at:
                self._stop_worker(slot, kill=True)
                log.warning("worker killed past the wall-time limit", extra={"run_id": run_id})
                reason = wall_time_reason(self.settings.max_run_wall_seconds)
                return RunResult.failure(f"{reason}; the worker did not stop and was killed")
            try:
                message = slot.conn.recv() if slot.conn.poll(POLL_SECONDS) else None
                pipe_open = True
            except (EOFError, OSError):
                message, pipe_open = None, False
            if message is not None:
                kind, message_id, payload = message
                if message_id != run_id:
                    continue
                if kind == "progress":
                    self._progress[run_id] = float(payload)
                    continue
                return payload
            if not pipe_open or not slot.process.is_alive():
                slot.process.join(1.0)
                code = slot.process.exitcode
                self._stop_worker(slot)
                log.warning("worker died", extra={"run_id": run_id, "exit_code": code})
                return RunResult.failure(f"the worker process died (exit code {code})")

    def _ensure_worker(self, slot: _Slot) -> None:
        if slot.process is not None and slot.process.is_alive():
            return
        self._stop_worker(slot)
        parent, child = self._ctx.Pipe()
        process = self._ctx.Process(
            target=_worker_main,
            args=(
                child,
                slot.cancel,
                worker_threads(len(self._slots)),
                self.settings.max_run_wall_seconds,
            ),
            name=f"swarmlab-worker-{slot.index}",
            daemon=True,
        )
        process.start()
        child.close()
        slot.process, slot.conn = process, parent

    def _stop_worker(self, slot: _Slot, *, kill: bool = False) -> None:
        process, conn = slot.process, slot.conn
        slot.process = slot.conn = None
        if process is None:
            return
        if conn is not None:
            try:
                if not kill and process.is_alive():
                    conn.send(None)
            except OSError:
                pass
            conn.close()
        process.join(0 if kill else 2.0)
        if process.is_alive():
            process.kill()
            process.join(2.0)
