"""Read latency of the REST API under load: ``python -m server.api.flood_bench``.

Starts a real server on 127.0.0.1 and free ports, with a temporary SQLite file: by default the
whole ``swarmlab serve`` (``--target serve``: the live session of the classroom preset, its 3D
viewer and the API in one process, as a user runs it), or the API alone (``--target api``:
uvicorn serving ``server.api:create_app``, no live session). It optionally fills the store
with ``--stored`` finished runs, keeps ``--running`` long REST runs executing in the worker
processes, and measures:

- ``GET /api/runs/{id}`` and ``GET /api/runs`` alone (the stored runs and the running ones);
- ``GET /api/runs/{id}`` while ``--posts`` ``POST /api/runs`` arrive ``--concurrency`` at a
  time, and the latency of those POSTs;
- with a live session, ``GET /api/runs/{id}`` while ``--live-posts`` ``POST
  /api/live/step?n=10000`` arrive ``--live-concurrency`` at a time and until the session has
  taken the steps of the ones the server accepted (200), and the latency of those.

The GETs are timed one at a time in a process of their own, so that the flood's clients never
hold the reader's interpreter. It prints one row per scenario: requests, median and 99th
percentile latency [ms], then the status codes of each flood. All traffic stays on 127.0.0.1;
every loop is bounded in count and in time.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import multiprocessing
import os
import queue
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from server.store import NewRun, RunResult, RunStore, new_run_id
from sim.config import load_config
from sim.metrics import METRIC_NAMES
from sim.record import RunRecord

HOST = "127.0.0.1"

LONG_RUN = {
    "preset": "paper_vasarhelyi",
    "overrides": {"sim.end_time": 3600, "swarm.nb_agents": 50, "sim.record_trajectory": False},
}
"""A run that keeps a worker busy for longer than the benchmark."""

SHORT_RUN = {"preset": "paper_vasarhelyi", "overrides": {"sim.end_time": 1, "swarm.nb_agents": 5}}
"""The body of the flood's POSTs (queued behind the long runs, so they never execute)."""

LIVE_STEPS = 10_000
"""Steps each request of the live flood asks for: the most one request may."""

LIVE_STEP = f"/api/live/step?n={LIVE_STEPS}"
"""The request of the live flood."""

LIVE_PRESET = "classroom"
"""The live preset of ``--target serve`` (``swarmlab serve``'s default)."""

START_TIMEOUT = 180.0
"""Longest wait for the server to answer (``swarmlab serve`` loads its kernels first), for the
long runs to start and for the reader process to connect [s]."""

REQUEST_TIMEOUT = 60.0
"""Longest wait for one response [s]."""


@dataclass
class Row:
    """One scenario's latencies [s] (failed requests are counted, not timed)."""

    scenario: str
    latencies: list[float]
    failures: int = 0


@dataclass
class Flood:
    """One flood's answers: the latencies of the accepted ones and the count of each code."""

    row: Row
    codes: Counter[str] = field(default_factory=Counter)


# ---------------------------------------------------------------------------- arguments


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line (see ``--help``)."""
    parser = argparse.ArgumentParser(
        prog="python -m server.api.flood_bench",
        description="Latency of GET /api/runs/{id} on a real server while runs execute, "
        "with many stored runs, under a flood of POST /api/runs and one of live steps.",
    )
    parser.add_argument(
        "--target",
        choices=("serve", "api"),
        default="serve",
        help="serve: the whole 'swarmlab serve' (live session, viewer, API); api: the API "
        "alone, without a live session (serve)",
    )
    parser.add_argument("--stored", type=int, default=0, help="finished runs stored first (0)")
    parser.add_argument("--posts", type=int, default=300, help="POST /api/runs of the flood (300)")
    parser.add_argument("--concurrency", type=int, default=50, help="POSTs in flight (50)")
    parser.add_argument(
        "--live-posts",
        type=int,
        default=200,
        help="POST /api/live/step?n=10000 of the live flood, 0 for none; serve only (200)",
    )
    parser.add_argument(
        "--live-concurrency", type=int, default=200, help="live steps in flight (200)"
    )
    parser.add_argument("--running", type=int, default=2, help="long runs executing (2)")
    parser.add_argument(
        "--reads", type=int, default=500, help="most GETs per scenario, one at a time (500)"
    )
    parser.add_argument(
        "--max-seconds", type=float, default=120.0, help="longest time per scenario [s] (120)"
    )
    args = parser.parse_args(argv)
    for name in ("stored", "posts", "running", "live_posts"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')} must be >= 0")
    for name in ("concurrency", "live_concurrency", "reads"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if not args.max_seconds > 0:
        parser.error("--max-seconds must be > 0")
    if args.target == "api" and args.live_posts:
        args.live_posts = 0  # the API alone has no live session
    return args


# ---------------------------------------------------------------------------- the server


def free_port() -> int:
    """A TCP port of 127.0.0.1 free right now."""
    with socket.socket() as sock:
        sock.bind((HOST, 0))
        return int(sock.getsockname()[1])


def fill_store(db_path: Path, n: int) -> list[str]:
    """Store ``n`` finished runs (5 agents, 1 s, synthetic samples); return their ids."""
    config = load_config("paper_vasarhelyi", {"sim.end_time": 1, "swarm.nb_agents": 5})
    samples = 11
    rng = np.random.default_rng(0)
    record = RunRecord(
        config=config.model_dump(mode="json"),
        time=np.linspace(0.0, 1.0, samples),
        series={name: rng.random(samples) for name in METRIC_NAMES},
        pos=rng.random((samples, 5, 3)),
        vel=rng.random((samples, 5, 3)),
        colours=np.arange(5),
        steps=config.sim.n_steps,
        wall_seconds=0.1,
    )
    result = RunResult.from_record(record)
    store = RunStore(db_path)
    ids = []
    try:
        for _ in range(n):
            run_id = new_run_id()
            store.create(NewRun(run_id, record.config, preset="paper_vasarhelyi"))
            store.finish(run_id, result)
            ids.append(run_id)
    finally:
        store.close()
    return ids


def api_command(port: int) -> list[str]:
    """uvicorn serving ``server.api:create_app`` alone on ``port``."""
    return [
        sys.executable,
        "-m",
        "uvicorn",
        "server.api:create_app",
        "--factory",
        "--host",
        HOST,
        "--port",
        str(port),
        "--log-level",
        "warning",
        "--no-access-log",
        "--timeout-keep-alive",
        "60",  # the clients' idle connections stay usable for the whole benchmark
    ]


def serve_command(port: int) -> list[str]:
    """``swarmlab serve`` of the classroom preset, its API on ``port``, its viewer on a free
    port."""
    return [
        sys.executable,
        "-m",
        "server.cli",
        "serve",
        LIVE_PRESET,
        "--host",
        HOST,
        "--api-port",
        str(port),
        "--viewer-port",
        str(free_port()),
    ]


class BenchServer:
    """The server under test in a subprocess on 127.0.0.1 (``swarmlab serve`` or the API).

    Args:
        db_path: the SQLite file of the run store (the server's log goes next to it).
        max_queued: the server's queue length (SWARMLAB_MAX_QUEUED).
        target: "serve" (the whole ``swarmlab serve``) or "api" (the API alone).
    """

    def __init__(self, db_path: Path, *, max_queued: int, target: str = "serve") -> None:
        self.log_path = db_path.with_suffix(".log")
        self.port = free_port()
        self.url = f"http://{HOST}:{self.port}"
        self._command = serve_command(self.port) if target == "serve" else api_command(self.port)
        self._env = {
            **os.environ,
            "SWARMLAB_DB_PATH": str(db_path),
            "SWARMLAB_MAX_QUEUED": str(max_queued),
            "SWARMLAB_SHUTDOWN_GRACE": "1",
            "SWARMLAB_LOG_LEVEL": "warning",
        }
        self._process: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> BenchServer:
        with self.log_path.open("wb") as log:
            self._process = subprocess.Popen(self._command, env=self._env, stdout=log, stderr=log)
        if not wait_until(self._answers, START_TIMEOUT):
            self.__exit__()
            raise RuntimeError(f"the server did not answer on {self.url} in {START_TIMEOUT:g} s")
        return self

    def log_tail(self, lines: int = 20) -> str:
        """The last ``lines`` lines the server wrote."""
        text = self.log_path.read_text(errors="replace") if self.log_path.exists() else ""
        return "\n".join(text.splitlines()[-lines:])

    def _answers(self) -> bool:
        assert self._process is not None
        if self._process.poll() is not None:
            raise RuntimeError(
                f"the server exited with code {self._process.returncode}:\n{self.log_tail()}"
            )
        try:
            return httpx.get(f"{self.url}/api/health", timeout=2.0).status_code == 200
        except httpx.TransportError:
            return False

    def __exit__(self, *exc: object) -> None:
        process, self._process = self._process, None
        if process is None:
            return
        process.terminate()  # SIGTERM: the server shuts down, interrupting the runs
        try:
            process.wait(30.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10.0)


def wait_until(predicate: Callable[[], bool], timeout: float, poll: float = 0.1) -> bool:
    """Poll ``predicate()`` until it is true (True) or ``timeout`` [s] passes (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(poll)
    return False


def start_long_runs(client: httpx.Client, n: int) -> list[str]:
    """Submit ``n`` long runs and wait until every one is executing (some progress); return
    their ids."""
    ids = []
    for _ in range(n):
        response = client.post("/api/runs", json=LONG_RUN)
        response.raise_for_status()
        ids.append(response.json()["id"])

    def all_running() -> bool:
        runs = [client.get(f"/api/runs/{i}").json() for i in ids]
        return all(run["status"] == "running" and run["progress"] > 0 for run in runs)

    if not wait_until(all_running, START_TIMEOUT, poll=0.25):
        raise RuntimeError(f"the {n} long runs did not all start in {START_TIMEOUT:g} s")
    return ids


# ---------------------------------------------------------------------------- the reader


def time_gets(
    client: httpx.Client,
    paths: Sequence[str],
    *,
    count: int,
    deadline: float,
    until: Any = None,
) -> Row:
    """GET ``paths`` in turn, one at a time, ``count`` times at most, until ``deadline``
    (``time.monotonic()``) or ``until`` (an event) is set; the latencies [s]."""
    row = Row("", [])
    for k in range(count):
        if time.monotonic() > deadline or (until is not None and until.is_set()):
            break
        start = time.perf_counter()
        try:
            ok = client.get(paths[k % len(paths)]).status_code == 200
        except httpx.HTTPError:
            ok = False
        if ok:
            row.latencies.append(time.perf_counter() - start)
        else:
            row.failures += 1
    return row


def _reader_main(
    url: str, paths: list[str], count: int, max_seconds: float, events: Any, results: Any
) -> None:
    """The reader process: connect, say ready, wait for go, time the GETs until stop; put the
    row in ``results``."""
    ready, go, stop = events
    with httpx.Client(base_url=url, timeout=REQUEST_TIMEOUT) as client:
        client.get(paths[0])  # the connection is open before the timing starts
        ready.set()
        go.wait(START_TIMEOUT)
        deadline = time.monotonic() + max_seconds
        results.put(time_gets(client, paths, count=count, deadline=deadline, until=stop))


class Reader:
    """GETs of ``paths`` timed one at a time in a process of their own (spawned): ``go()``
    starts them, ``row()`` waits for their latencies (``stop()`` ends them early)."""

    def __init__(self, url: str, paths: Sequence[str], *, count: int, max_seconds: float) -> None:
        context = multiprocessing.get_context("spawn")
        self._events = (context.Event(), context.Event(), context.Event())
        self._results = context.Queue()
        self._wait = max_seconds + REQUEST_TIMEOUT + 30.0
        self._process = context.Process(
            target=_reader_main,
            args=(url, list(paths), count, max_seconds, self._events, self._results),
            name="bench-reader",
            daemon=True,
        )

    def __enter__(self) -> Reader:
        self._process.start()
        if not wait_until(self._ready, START_TIMEOUT):
            self.__exit__()
            raise RuntimeError(f"the reader process did not connect in {START_TIMEOUT:g} s")
        return self

    def _ready(self) -> bool:
        if not self._process.is_alive() and not self._events[0].is_set():
            raise RuntimeError(f"the reader process exited with code {self._process.exitcode}")
        return self._events[0].is_set()

    def go(self) -> None:
        """Start timing."""
        self._events[1].set()

    def stop(self) -> None:
        """End the GETs after the one in progress."""
        self._events[2].set()

    def row(self) -> Row:
        """The latencies, once the GETs have ended."""
        try:
            return self._results.get(timeout=self._wait)
        except queue.Empty:
            raise RuntimeError(f"the reader process gave no result in {self._wait:g} s") from None

    def __exit__(self, *exc: object) -> None:
        self.stop()
        self._events[1].set()
        self._process.join(10.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(10.0)


def timed_reads(url: str, paths: Sequence[str], args: argparse.Namespace) -> Row:
    """GETs of ``paths`` with nothing else arriving."""
    with Reader(url, paths, count=args.reads, max_seconds=args.max_seconds) as reader:
        reader.go()
        return reader.row()


# ---------------------------------------------------------------------------- the floods


async def _flood(
    url: str, path: str, body: Any, *, count: int, concurrency: int, deadline: float, ok: int
) -> Flood:
    """``count`` POSTs of ``body`` to ``path``, ``concurrency`` in flight, until ``deadline``:
    the latencies [s] of the ones answered ``ok`` and the count of each status code."""
    flood = Flood(Row("", []))
    semaphore = asyncio.Semaphore(concurrency)
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)

    async def one(client: httpx.AsyncClient) -> None:
        async with semaphore:
            if time.monotonic() > deadline:
                flood.codes["skipped"] += 1
                return
            start = time.perf_counter()
            try:
                code = str((await client.post(path, json=body)).status_code)
            except httpx.HTTPError as err:
                code = type(err).__name__
            flood.codes[code] += 1
            if code == str(ok):
                flood.row.latencies.append(time.perf_counter() - start)
            else:
                flood.row.failures += 1

    async with httpx.AsyncClient(base_url=url, timeout=REQUEST_TIMEOUT, limits=limits) as client:
        await asyncio.gather(*(one(client) for _ in range(count)))
    return flood


def reads_during(
    url: str, read_path: str, args: argparse.Namespace, flood: Callable[[float], Flood]
) -> tuple[Row, Flood]:
    """``flood(deadline)`` in this process, and GETs of ``read_path`` from the reader process
    while it lasts."""
    with Reader(url, [read_path], count=args.reads, max_seconds=args.max_seconds) as reader:
        reader.go()
        try:
            answers = flood(time.monotonic() + args.max_seconds)
        finally:
            reader.stop()
        return reader.row(), answers


def runs_flood(url: str, args: argparse.Namespace) -> Callable[[float], Flood]:
    """The flood of ``POST /api/runs``: ``--posts``, ``--concurrency`` in flight."""
    return lambda deadline: asyncio.run(
        _flood(
            url,
            "/api/runs",
            SHORT_RUN,
            count=args.posts,
            concurrency=args.concurrency,
            deadline=deadline,
            ok=202,
        )
    )


def live_flood(url: str, args: argparse.Namespace) -> Callable[[float], Flood]:
    """The flood of ``POST /api/live/step?n=10000``: ``--live-posts``, ``--live-concurrency``
    in flight; it lasts until the live session has taken the steps the server accepted (or
    the deadline), since those run after the answers."""

    def flood(deadline: float) -> Flood:
        with httpx.Client(base_url=url, timeout=REQUEST_TIMEOUT) as client:
            first = live_step(client)
            answers = asyncio.run(
                _flood(
                    url,
                    LIVE_STEP,
                    None,
                    count=args.live_posts,
                    concurrency=args.live_concurrency,
                    deadline=deadline,
                    ok=200,
                )
            )
            target = first + LIVE_STEPS * len(answers.row.latencies)
            wait_until(lambda: live_step(client) >= target, deadline - time.monotonic(), 0.25)
        return answers

    return flood


def live_step(client: httpx.Client) -> int:
    """The live session's step count now."""
    response = client.get("/api/live")
    response.raise_for_status()
    return int(response.json()["step"])


def floods_of(args: argparse.Namespace) -> list[tuple[str, str, Callable[..., Any]]]:
    """The floods to run: the requests, how many and how many at once, and the flood."""
    floods: list[tuple[str, str, Callable[..., Any]]] = [
        ("POST /api/runs", f"{args.posts} x {args.concurrency}", runs_flood)
    ]
    if args.live_posts:
        how_many = f"{args.live_posts} x {args.live_concurrency}"
        floods.append((f"POST {LIVE_STEP}", how_many, live_flood))
    return floods


def run_bench(args: argparse.Namespace) -> tuple[list[Row], dict[str, Counter[str]]]:
    """Every scenario on a fresh server; the rows and each flood's status codes."""
    with tempfile.TemporaryDirectory(prefix="swarmlab-bench-") as tmp:
        db_path = Path(tmp) / "runs.sqlite3"
        stored = fill_store(db_path, args.stored)
        max_queued = args.posts + args.running + 10
        with (
            BenchServer(db_path, max_queued=max_queued, target=args.target) as server,
            httpx.Client(base_url=server.url, timeout=REQUEST_TIMEOUT) as client,
        ):
            running = start_long_runs(client, args.running)
            ids = running + stored or [new_run_id()]  # an unknown id answers 404
            context = f"{args.target}, {args.stored} stored, {args.running} running"
            reads = []
            for name, paths in (
                ("GET /api/runs/{id}", [f"/api/runs/{i}" for i in ids]),
                ("GET /api/runs", ["/api/runs"]),
            ):
                row = timed_reads(server.url, paths, args)
                row.scenario = f"{name} ({context})"
                reads.append(row)
            rows, codes = list(reads), {}
            for what, how_many, flood_of in floods_of(args):
                read, flood = reads_during(
                    server.url, f"/api/runs/{ids[0]}", args, flood_of(server.url, args)
                )
                read.scenario = f"GET /api/runs/{{id}} ({context}, during {what} {how_many})"
                flood.row.scenario = f"{what} ({how_many}, accepted)"
                rows += [read, flood.row]
                reads.append(read)
                codes[what] = flood.codes
            if any(row.failures for row in reads):
                print(f"failed reads; the server's log ends:\n{server.log_tail()}", file=sys.stderr)
    return rows, codes


# ---------------------------------------------------------------------------- the table


def percentile_ms(latencies: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0-100) of ``latencies`` [s], in ms (NaN when empty)."""
    return float(np.percentile(latencies, q)) * 1000.0 if latencies else math.nan


def format_table(rows: Sequence[Row]) -> str:
    """The rows as a Markdown table: scenario, requests (failed ones too), p50 and p99 [ms]."""
    lines = ["| scenario | requests | p50 ms | p99 ms |", "|---|---:|---:|---:|"]
    for row in rows:
        requests = f"{len(row.latencies)}" + (f" (+{row.failures} failed)" if row.failures else "")
        p50, p99 = percentile_ms(row.latencies, 50), percentile_ms(row.latencies, 99)
        lines.append(f"| {row.scenario} | {requests} | {p50:.1f} | {p99:.1f} |")
    return "\n".join(lines)


def format_codes(codes: dict[str, Counter[str]]) -> list[str]:
    """One line per flood: its requests and the count of each status code."""
    return [
        f"{what} status codes: " + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items()))
        for what, counts in codes.items()
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print its table (and each flood's status codes)."""
    args = parse_args(argv)
    rows, codes = run_bench(args)
    print(format_table(rows))
    print("\n".join(format_codes(codes)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
