"""A real uvicorn on a free port: it answers, and schemathesis finds no 500 in the schema."""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import schemathesis
import uvicorn
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error

from server.api import create_app
from server.live import LiveSession
from server.settings import Settings
from sim.config import load_config


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class RunningServer:
    """uvicorn serving an app in a thread, on a free port of 127.0.0.1."""

    def __init__(self, app) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        config = uvicorn.Config(app, host="127.0.0.1", port=self.port, log_config=None)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> RunningServer:
        self.thread.start()
        end = time.monotonic() + 20
        while not self.server.started:
            assert time.monotonic() < end, "uvicorn did not start"
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(30)


def serve(tmp_path: Path, **changes) -> Iterator[RunningServer]:
    settings = Settings(db_path=tmp_path / "runs.sqlite3", shutdown_grace=1.0, **changes)
    session = LiveSession(
        load_config("swarmlab_default", {"sim.end_time": 20}), speed=math.inf, playing=False
    )
    session.start()
    with RunningServer(create_app(settings, live=session)) as running:
        yield running
    session.stop()


def test_real_uvicorn_answers(tmp_path):
    for running in serve(tmp_path):
        with httpx.Client(base_url=running.url, timeout=10) as client:
            assert client.get("/api/health").json()["status"] == "ok"
            body = {"preset": "open_sky", "overrides": {"sim.end_time": 0.5}}
            run = client.post("/api/runs", json=body).json()
            end = time.monotonic() + 60
            while client.get(f"/api/runs/{run['id']}").json()["status"] != "done":
                assert time.monotonic() < end
                time.sleep(0.05)
            assert client.get("/").status_code == 200


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory):
    # Small limits keep the runs that random bodies may start tiny.
    server = serve(
        tmp_path_factory.mktemp("schemathesis"),
        workers=1,
        max_agents=10,
        max_end_time=2.0,
        max_queued=5,
    )
    running = next(server)
    yield schemathesis.openapi.from_url(f"{running.url}/openapi.json")
    next(server, None)


def test_schemathesis_finds_no_server_error(api_schema):
    """A few dozen generated requests per operation (positive and negative), no 500."""
    failures = []
    for result in api_schema.get_all_operations():
        operation = result.ok()

        @given(case=operation.as_strategy())
        @settings(
            max_examples=25,
            deadline=None,
            derandomize=True,
            database=None,
            suppress_health_check=list(HealthCheck),
        )
        def check(case) -> None:
            case.call_and_validate(checks=[not_a_server_error])

        try:
            check()
        except Exception as err:
            failures.append(f"{operation.label}: {err}")
    assert not failures, "\n\n".join(failures)
