"""Latency of listing and reading runs with 1000 runs stored while two runs execute.

    python tests/load/api_latency.py [--runs 1000] [--requests 500]

Starts uvicorn on a free port with a fresh database, stores ``--runs`` finished runs, starts
two long runs (both workers busy), then times sequential GETs with one keep-alive client and
prints p50 / p99 / max per endpoint in milliseconds.
"""

from __future__ import annotations

import argparse
import random
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

import httpx
import uvicorn

from server.api import create_app
from server.settings import Settings
from sim.config import load_config
from sim.simulation import Simulation

LONG = {
    "preset": "paper_vasarhelyi",
    "overrides": {"sim.end_time": 3600, "swarm.nb_agents": 100, "sim.record_trajectory": False},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--requests", type=int, default=500)
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="swarmlab-load-"))
    settings = Settings(db_path=folder / "runs.sqlite3", shutdown_grace=1.0)
    app = create_app(settings)
    record = Simulation(load_config("paper_vasarhelyi", {"sim.end_time": 10})).run()
    ids = [app.state.store.save_record(record, source="live") for _ in range(args.runs)]
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", access_log=False)
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as client:
        busy = [client.post("/api/runs", json=LONG).json()["id"] for _ in range(2)]
        while client.get("/api/health").json()["running"] < 2:
            time.sleep(0.1)
        endpoints = {
            "GET /api/runs?limit=50": lambda: "/api/runs?limit=50",
            "GET /api/runs?limit=50&offset=900": lambda: "/api/runs?limit=50&offset=900",
            "GET /api/runs?status=done": lambda: "/api/runs?status=done",
            "GET /api/runs/{id}": lambda: f"/api/runs/{random.choice(ids)}",
            "GET /api/runs/{id}/metrics?series=order": lambda: (
                f"/api/runs/{random.choice(ids)}/metrics?series=order,speed_mean"
            ),
        }
        print(f"{args.runs} runs stored, 2 runs executing; {args.requests} requests each")
        print(f"{'endpoint':<42}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}")
        for name, path in endpoints.items():
            times = []
            for _ in range(args.requests):
                start = time.perf_counter()
                response = client.get(path())
                times.append((time.perf_counter() - start) * 1000)
                response.raise_for_status()
            times.sort()
            p99 = times[min(len(times) - 1, int(0.99 * len(times)))]
            print(f"{name:<42}{statistics.median(times):>9.2f}{p99:>9.2f}{times[-1]:>9.2f}")
        health = client.get("/api/health").json()
        print(f"still running during the measurement: {health['running']} runs")
        for run_id in busy:
            client.delete(f"/api/runs/{run_id}")
    server.should_exit = True
    thread.join(30)


if __name__ == "__main__":
    main()
