"""Where a study's runs execute: worker processes on this machine (default) or Ray tasks.

An executor takes full configurations (plain data, seed included) and yields
``(index, result)`` pairs of :func:`server.studies.evaluate.run_one` as the runs finish, in
any order; studies put them back in order themselves, so the results never depend on which
worker finished first. :func:`make_executor` picks one: ``ray=None`` for local processes,
``ray="auto"`` or ``"HOST:PORT"`` for an existing Ray cluster (``server.studies.ray_backend``).

Local workers start with their executor, not at its first run: each imports the engine and
runs a tiny warm-up simulation (:data:`WARM_UP_SECONDS` of :data:`WARM_UP`, or of the
configuration it is given) that loads the compiled kernels, so that neither the import nor
the loading of the kernels falls in a study's first runs, and the start-up overlaps with what
the study does before them (opening its storage, asking its first trials). The warm-up leaves
nothing that a run reads: the results are those of cold workers. A worker ends by itself when
the process that started it goes (even by ``kill -9``): see :func:`watch_parent`.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import queue
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from server.studies.evaluate import run_one

log = logging.getLogger(__name__)

WARM_UP: dict[str, Any] = {"swarm": {"nb_agents": 10}}
"""The default warm-up: the engine's default configuration (the Vasarhelyi law on point
masses) with 10 agents."""

WARM_UP_SECONDS = 1.0
"""Simulated time of a warm-up run (at most the configuration's own)."""

WARM_UP_AGENTS = 25
"""Most agents of a warm-up run: the kernels are the same at any size, and a warm-up of a
study of a thousand agents stays short."""


class ClusterLost(RuntimeError):
    """The executor lost the machines that run the study (a Ray head that went away); what the
    study finished is saved, and running the same command again resumes it."""


class Executor(Protocol):
    """Runs configurations somewhere and reports each result as it comes."""

    workers: int
    """How many runs may execute at once."""

    def run(self, configs: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        """Yield ``(index into configs, result)`` as each run finishes."""
        ...

    def close(self) -> None:
        """Release the workers."""
        ...


def warm_up(config: Mapping[str, Any] | None = None) -> None:
    """Run ``config`` (default :data:`WARM_UP`) for :data:`WARM_UP_SECONDS` with at most
    :data:`WARM_UP_AGENTS` agents as a study runs it, which loads the kernels it uses; a
    warm-up that fails is logged and ignored (the study's own runs report their errors)."""
    data = dict(WARM_UP if config is None else config)
    sim = dict(data.get("sim", {}))
    sim["end_time"] = min(float(sim.get("end_time", WARM_UP_SECONDS)), WARM_UP_SECONDS)
    swarm = dict(data.get("swarm", {}))
    swarm["nb_agents"] = min(int(swarm.get("nb_agents", WARM_UP_AGENTS)), WARM_UP_AGENTS)
    data["sim"], data["swarm"] = sim, swarm
    try:
        run_one(data)
    except Exception:
        log.warning("warm-up run failed", exc_info=True)


PARENT_POLL_SECONDS = 0.5
"""How often a worker checks that the process that started it is still there."""


def watch_parent(parent_pid: int, poll: float = PARENT_POLL_SECONDS) -> threading.Thread:
    """A daemon thread that ends this process (``os._exit``) once its parent is no longer
    ``parent_pid`` (the parent died and the process was handed to another).

    Linux's parent-death signal (``prctl(PR_SET_PDEATHSIG)``) is not used: it fires when the
    *thread* that started the process ends, and a study's executor may be made by a thread
    that ends before the study does."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll)
        os._exit(1)

    thread = threading.Thread(target=watch, name="watch-parent", daemon=True)
    thread.start()
    return thread


def _init_worker(
    ready: Any, config: Mapping[str, Any] | None, parent_pid: int, plugins: Sequence[str]
) -> None:
    """A worker ends with its parent (:func:`watch_parent`), imports the study's ``plugins``
    (as ``swarmlab run --plugin`` does), runs one simulation at a time on one kernel thread
    (the study already keeps every core busy with one worker per core); it warms up, then
    says when it was ready."""
    from server.cli import load_plugins
    from sim.parallel import set_threads

    watch_parent(parent_pid)
    load_plugins(plugins)
    set_threads(1)
    warm_up(config)
    ready.put(time.time())


def _started() -> None:
    """Nothing: one per worker, submitted as the pool is made, starts every worker at once."""


class LocalExecutor:
    """A pool of ``workers`` processes (default: one per core), started once per study so
    that each loads the compiled kernels once. The workers start and warm up (on
    ``warm_up``, a full configuration as plain data, default :data:`WARM_UP`) as the executor
    is made; :meth:`wait_ready` says when they were ready. Each worker imports ``plugins``
    (plug-in files or modules, see :func:`server.cli.load_plugins`) first."""

    def __init__(
        self,
        workers: int | None = None,
        *,
        warm_up: Mapping[str, Any] | None = None,
        plugins: Sequence[str] = (),
    ) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.created = time.time()
        """When the executor was made (Unix time [s])."""
        context = multiprocessing.get_context("spawn")  # no fork of a threaded parent
        self._ready: Any = context.Queue()
        self._ready_at: list[float] = []
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(
                self._ready,
                None if warm_up is None else dict(warm_up),
                os.getpid(),
                list(plugins),
            ),
        )
        # The pool starts a process for each task submitted while none is idle: one task per
        # worker starts them all now rather than at the study's first runs.
        self._starts = [self._pool.submit(_started) for _ in range(self.workers)]

    def wait_ready(self, timeout: float | None = None) -> float:
        """Wait until every worker has started and warmed up; the seconds from the
        executor's creation until the last one was ready (the start-up of a study).

        Raises TimeoutError after ``timeout`` seconds, BrokenProcessPool if a worker died.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        while len(self._ready_at) < self.workers:
            try:
                self._ready_at.append(self._ready.get(timeout=0.1))
            except queue.Empty:
                if deadline is not None and time.monotonic() > deadline:
                    raise TimeoutError(f"the workers were not ready in {timeout} s") from None
                for start in self._starts:
                    if start.done():
                        start.result()  # raises if a worker died
                if all(start.done() for start in self._starts):  # a worker still warms up
                    self._starts.append(self._pool.submit(_started))  # raises once broken
        return max(self._ready_at) - self.created

    def run(self, configs: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        """Submit every config and yield results as they finish (see :class:`Executor`)."""
        pending: dict[Future[dict[str, Any]], int] = {
            self._pool.submit(run_one, config): i for i, config in enumerate(configs)
        }
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    yield pending.pop(future), future.result()
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        """Stop the worker processes (queued runs are dropped)."""
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._ready.close()


def make_executor(
    *,
    ray: str | None = None,
    workers: int | None = None,
    warm_up: Mapping[str, Any] | None = None,
    plugins: Sequence[str] = (),
) -> Executor:
    """Local worker processes (warmed up on ``warm_up``, see :class:`LocalExecutor`), or Ray
    tasks on the cluster at ``ray`` ("auto" or host:port); both import ``plugins`` first."""
    if ray is None:
        return LocalExecutor(workers, warm_up=warm_up, plugins=plugins)
    from server.studies.ray_backend import RayExecutor

    return RayExecutor(ray, plugins=plugins)
