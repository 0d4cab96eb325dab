"""The run manager under load: 50 runs submitted at once all finish, none lost."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

from fastapi.testclient import TestClient

from server.api import create_app
from server.settings import Settings

SHORT = {"preset": "paper_vasarhelyi", "overrides": {"sim.end_time": 1, "swarm.nb_agents": 5}}


def test_fifty_runs_at_once_all_finish(tmp_path):
    settings = Settings(db_path=tmp_path / "runs.sqlite3")
    with TestClient(create_app(settings)) as client:
        with ThreadPoolExecutor(10) as pool:
            responses = list(pool.map(lambda _: client.post("/api/runs", json=SHORT), range(50)))
        assert [r.status_code for r in responses] == [202] * 50
        ids = {r.json()["id"] for r in responses}
        assert len(ids) == 50
        end = time.monotonic() + 90
        while time.monotonic() < end:
            page = client.get("/api/runs", params={"status": "done", "limit": 500}).json()
            if page["total"] == 50:
                break
            time.sleep(0.2)
        assert {item["id"] for item in page["items"]} == ids
        assert client.get("/api/runs").json()["total"] == 50
        health = client.get("/api/health").json()
        assert health["queued"] == 0 and health["running"] == 0
