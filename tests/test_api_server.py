"""A real uvicorn on a free port: it answers, and its OpenAPI document tells the truth.

Schemathesis runs every check it has (``case.call_and_validate()`` with no ``checks``: the
checks of its configuration, all enabled by default) on a server with a token, as the
presenter (every operation) and as the audience (the published ones), then follows the links
between operations (the stateful checks). Each operation gets the examples, coverage and
fuzzing phases with a few examples, derandomized: a failure is reproducible, and any failed
check fails the test.
"""

from __future__ import annotations

import math
import socket
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import schemathesis
import uvicorn
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from schemathesis.config import SchemathesisConfig

from server.api import create_app
from server.live import LiveSession
from server.settings import Settings
from sim.config import load_config

TOKEN = "presenter-secret"
JOIN_CODE = "K7QX2M"
MAX_EXAMPLES = 10
"""Fuzzed cases per operation and mode (the coverage phase adds its own, deterministic)."""

SEMANTIC_INPUT = [
    "POST /api/runs",
    "POST /api/live/restart",
    "PATCH /api/live/params",
    "GET /api/runs/{run_id}/metrics",
    "POST /api/studies",
]
"""Operations whose input has constraints that JSON Schema cannot state, each documented in
the schema: fields that must fit together (a sample period that is a whole number of steps of
dt, t_min <= t_max), a run within the server's limits, a swarm that can be built. A
schema-valid request may get a 422 naming the field there, so positive_data_acceptance accepts
422 for these (and keeps refusing 400, 405, 415...): a study names ranges (low < high) and
preset bases that JSON Schema cannot check either."""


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


def serve(tmp_path: Path, *, guarded: bool = False) -> Iterator[RunningServer]:
    db_path = tmp_path / "runs.sqlite3"
    if guarded:
        settings = guarded_settings(db_path)
    else:
        settings = Settings(db_path=db_path, shutdown_grace=1.0)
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


# ------------------------------------------------------------------------------ schemathesis


def guarded_settings(db_path: Path) -> Settings:
    """A server with a token and an audience by join code; small limits keep the runs that
    random bodies may start tiny."""
    return Settings(
        db_path=db_path,
        shutdown_grace=1.0,
        api_token=TOKEN,
        audience="code",
        join_code=JOIN_CODE,
        workers=1,
        max_agents=10,
        max_end_time=2.0,
        max_queued=5,
    )


def openapi_document(settings: Settings) -> dict[str, Any]:
    """The OpenAPI document of an app with ``settings`` (no server, no lifespan)."""
    app = create_app(settings)
    try:
        return app.openapi()
    finally:
        app.state.store.close()


def schemathesis_config(auth: dict[str, dict[str, str]]) -> SchemathesisConfig:
    """Every check, a few derandomized examples per operation, ``auth`` per security scheme."""
    return SchemathesisConfig.from_dict(
        {
            "suppress-health-check": ["all"],
            "generation": {
                "max-examples": MAX_EXAMPLES,
                "deterministic": True,
                "database": "none",
            },
            "auth": {"openapi": auth},
            "operations": [
                {
                    "include-name": SEMANTIC_INPUT,
                    "checks": {
                        "positive_data_acceptance": {
                            "expected-statuses": [
                                *("2xx", "3xx", "401", "403", "404"),
                                *("409", "422", "429", "5xx"),
                            ]
                        }
                    },
                }
            ],
        }
    )


def published_operations(document: dict[str, Any]) -> list[str]:
    """The operations that the schema lets the audience call (its join code's cookie)."""
    return [
        f"{method.upper()} {path}"
        for path, methods in document["paths"].items()
        for method, operation in methods.items()
        if {"joinCookie": []} in operation.get("security", [])
    ]


# Schemathesis generates the tests at collection from the document, the same as the
# server's (test_the_server_serves_the_document_under_test checks it); the requests go to the
# server of the fixture. (schemathesis.pytest.from_fixture would load it from the server, but
# 4.32 fails under pytest 9: it reads Function._nodeid, which pytest 9 no longer has.)
with tempfile.TemporaryDirectory(prefix="swarmlab-openapi-") as _folder:
    DOCUMENT = openapi_document(guarded_settings(Path(_folder) / "runs.sqlite3"))

presenter = schemathesis.openapi.from_dict(
    DOCUMENT, config=schemathesis_config({"presenterToken": {"bearer": TOKEN}})
)
PUBLISHED = published_operations(DOCUMENT)
audience = schemathesis.openapi.from_dict(
    DOCUMENT, config=schemathesis_config({"joinCookie": {"api_key": JOIN_CODE}})
).exclude(lambda ctx: ctx.operation.label not in PUBLISHED)
# (exclude, not include: schemathesis 4.32 ORs an include with the "operations" entries of
# the configuration, which would keep every operation)


@pytest.fixture(scope="module")
def guarded_server(tmp_path_factory):
    server = serve(tmp_path_factory.mktemp("schemathesis"), guarded=True)
    yield next(server)
    next(server, None)


def test_the_server_serves_the_document_under_test(guarded_server):
    presenter = {"Authorization": f"Bearer {TOKEN}"}
    assert httpx.get(f"{guarded_server.url}/openapi.json", headers=presenter).json() == DOCUMENT
    labels = {operation.ok().label for operation in audience.get_all_operations()}
    assert labels == set(PUBLISHED)
    assert labels == {
        "GET /api/runs",
        "GET /api/runs/{run_id}",
        "GET /api/runs/{run_id}/metrics",
        "GET /api/live",
    }


@presenter.parametrize()
def test_every_operation_keeps_its_schema_for_the_presenter(case, guarded_server):
    case.call_and_validate(base_url=guarded_server.url)


@audience.parametrize()
def test_every_published_operation_keeps_its_schema_for_the_audience(case, guarded_server):
    case.call_and_validate(base_url=guarded_server.url)


def test_the_links_between_operations_hold(guarded_server):
    """Schemathesis' stateful phase: responses feed the next requests (a run's id to its
    metrics...), with the checks that need a history (use after free, resource availability).

    DELETE stays out: on a queued or running run it cancels and keeps the run (200, 202; a
    second DELETE removes it), which the use-after-free check reads as a deletion."""
    base = presenter.exclude(method="DELETE").as_state_machine()

    class Machine(base):  # type: ignore[misc, valid-type]
        def get_call_kwargs(self, case):
            return {"base_url": guarded_server.url}

    Machine.run(
        settings=settings(
            max_examples=25,
            stateful_step_count=6,
            deadline=None,
            derandomize=True,
            database=None,
            suppress_health_check=list(HealthCheck),
        )
    )


# ------------------------------------------------------------------------------ the document


def openapi_of(tmp_path: Path, **changes) -> dict[str, Any]:
    """The OpenAPI document of a server with ``changes``, read as its presenter."""
    settings = Settings(db_path=tmp_path / "runs.sqlite3", workers=1, **changes)
    token = changes.get("api_token")
    presenter = {"Authorization": f"Bearer {token}"} if token else {}
    with TestClient(create_app(settings)) as client:
        return client.get("/openapi.json", headers=presenter).json()


def test_a_loopback_server_without_a_token_asks_for_no_credential(tmp_path):
    document = openapi_of(tmp_path)
    assert "securitySchemes" not in document.get("components", {})
    for methods in document["paths"].values():
        for operation in methods.values():
            assert "security" not in operation
            assert "401" not in operation["responses"]


def test_a_token_is_required_except_on_published_endpoints_anyone_may_read(tmp_path):
    document = openapi_of(tmp_path, api_token=TOKEN, audience="anyone")
    presenter = [{"presenterToken": []}, {"presenterCookie": []}]
    assert document["paths"]["/api/runs"]["post"]["security"] == presenter
    assert document["paths"]["/api/runs"]["get"]["security"] == [{}, *presenter]
    assert "security" not in document["paths"]["/api/health"]["get"]
    refusal = document["paths"]["/api/runs"]["post"]["responses"]["403"]
    assert refusal["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorBody")


def test_shutdown_stops_the_viewer_while_the_store_is_open(tmp_path):
    app = create_app(Settings(db_path=tmp_path / "runs.sqlite3", workers=1))
    counts_at_stop: list[dict[str, int]] = []

    class Viewer:  # what the lifespan asks of swarmlab serve's viewer
        def stop(self) -> None:
            counts_at_stop.append(app.state.store.counts())  # a closed store would raise

    app.state.viewer = Viewer()
    with TestClient(app):
        pass
    assert len(counts_at_stop) == 1
    assert app.state.store.open_connections == 0  # then the store closed
