"""A run's status is read on the event loop: it answers while every thread of the server's
pool is taken (by heavy reads, exports, live controls waiting for the simulation)."""

from __future__ import annotations

import threading
from typing import Any

import anyio.to_thread
from fastapi.testclient import TestClient

from server.api import create_app
from server.api import flood_bench as bench
from server.settings import Settings
from tests.helpers import wait_for


def test_a_run_is_read_while_every_pool_thread_is_taken(tmp_path):
    db_path = tmp_path / "runs.sqlite3"
    [run_id] = bench.fill_store(db_path, 1)
    release = threading.Event()
    with TestClient(create_app(Settings(db_path=db_path))) as client:
        pool = client.portal.call(anyio.to_thread.current_default_thread_limiter)
        tokens = pool.total_tokens
        client.portal.call(setattr, pool, "total_tokens", 1)
        client.portal.start_task_soon(anyio.to_thread.run_sync, release.wait, 60.0)
        answer: dict[str, Any] = {}
        getter = threading.Thread(
            target=lambda: answer.update(run=client.get(f"/api/runs/{run_id}"))
        )
        try:
            assert wait_for(lambda: client.portal.call(lambda: pool.borrowed_tokens) == 1)
            getter.start()
            getter.join(30.0)
            assert not getter.is_alive(), "GET /api/runs/{id} waited for a pool thread"
            assert answer["run"].status_code == 200 and answer["run"].json()["id"] == run_id
        finally:
            release.set()
            getter.join(30.0)
            client.portal.call(setattr, pool, "total_tokens", tokens)
