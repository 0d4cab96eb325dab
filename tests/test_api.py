"""The REST API through FastAPI's TestClient: every endpoint and every error case."""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.api import create_app
from server.live import LiveSession
from server.settings import Settings
from sim.config import load_config
from sim.metrics import METRIC_NAMES

SHORT = {"preset": "paper_vasarhelyi", "overrides": {"sim.end_time": 1, "swarm.nb_agents": 5}}
LONG = {
    "preset": "paper_vasarhelyi",
    "overrides": {"sim.end_time": 600, "swarm.nb_agents": 50, "sim.record_trajectory": False},
}


def make_settings(tmp_path: Path, **changes: Any) -> Settings:
    return Settings(db_path=tmp_path / "runs.sqlite3", shutdown_grace=2.0, **changes)


def wait_for(client: TestClient, run_id: str, statuses: tuple[str, ...], timeout: float = 60):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        run = client.get(f"/api/runs/{run_id}").json()
        if run["status"] in statuses:
            return run
        time.sleep(0.05)
    raise AssertionError(f"run {run_id} still {run['status']} after {timeout} s")


def post(client: TestClient, body: Any, **kwargs: Any):
    raw = body if isinstance(body, bytes) else json.dumps(body).encode()
    return client.post(
        "/api/runs", content=raw, headers={"content-type": "application/json"}, **kwargs
    )


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as test_client:
        yield test_client


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A client with one finished short run (shared by the read-only tests)."""
    settings = make_settings(tmp_path_factory.mktemp("finished"))
    with TestClient(create_app(settings)) as test_client:
        run_id = post(test_client, SHORT).json()["id"]
        wait_for(test_client, run_id, ("done",))
        yield test_client, run_id


# ------------------------------------------------------------------------------ runs


def test_post_queues_and_the_run_finishes(client):
    response = post(client, SHORT)
    assert response.status_code == 202
    body = response.json()
    assert body["status"] == "queued" and body["url"].endswith(f"/api/runs/{body['id']}")
    assert response.headers["location"] == body["url"]
    run = wait_for(client, body["id"], ("done",))
    assert run["progress"] == 1.0
    assert run["config"]["swarm"]["nb_agents"] == 5 and run["seed"] == 5
    assert run["preset"] == "paper_vasarhelyi"
    assert run["overrides"] == SHORT["overrides"]
    assert run["version"] and run["steps"] == 100 and run["sim_seconds"] == pytest.approx(1.0)
    assert run["real_time_factor"] > 0 and run["wall_seconds"] > 0
    assert set(run["summary"]) == set(METRIC_NAMES)
    assert 0 < run["summary"]["order"]["mean"] <= 1
    assert run["viewer_url"] == "http://127.0.0.1:8080/"
    assert run["finished_at"] >= run["started_at"] >= run["created_at"]


def test_run_from_a_full_config_with_overrides(client):
    config = load_config("open_sky", {"sim.end_time": 0.5, "swarm.nb_agents": 3})
    body = {"config": config.model_dump(mode="json"), "overrides": {"sim.seed": 9}}
    run_id = post(client, body).json()["id"]
    run = wait_for(client, run_id, ("done",))
    assert run["seed"] == 9 and run["nb_agents"] == 3 and run["preset"] is None


def test_metrics_are_columnar_with_choice_window_and_thinning(finished):
    client, run_id = finished
    full = client.get(f"/api/runs/{run_id}/metrics").json()
    assert list(full) == ["time", *METRIC_NAMES]
    assert len(full["time"]) == 11 and full["time"][0] == 0.0
    assert full["order"][0] is None  # agents at rest: order undefined, NaN sent as null
    some = client.get(
        f"/api/runs/{run_id}/metrics",
        params={"series": ["order,speed_mean"], "t_min": 0.25, "t_max": 0.75},
    ).json()
    assert list(some) == ["time", "order", "speed_mean"]
    assert some["time"] == pytest.approx([0.3, 0.4, 0.5, 0.6, 0.7])
    repeated = client.get(
        f"/api/runs/{run_id}/metrics", params=[("series", "order"), ("series", "union")]
    ).json()
    assert list(repeated) == ["time", "order", "union"]
    thin = client.get(f"/api/runs/{run_id}/metrics", params={"max_points": 4}).json()
    assert len(thin["time"]) <= 4 and thin["time"][0] == 0.0 and thin["time"][-1] == 1.0


def test_trajectory_with_down_sampling(finished):
    client, run_id = finished
    full = client.get(f"/api/runs/{run_id}/trajectory").json()
    assert np.asarray(full["pos"]).shape == (11, 5, 3)
    assert np.asarray(full["vel"]).shape == (11, 5, 3) and len(full["colours"]) == 5
    thin = client.get(f"/api/runs/{run_id}/trajectory", params={"max_frames": 3}).json()
    assert len(thin["time"]) == 3 and thin["time"][-1] == 1.0
    assert np.asarray(thin["pos"]).shape == (3, 5, 3)


def test_export_gives_the_files_of_run_out(finished, tmp_path):
    client, run_id = finished
    csv = client.get(f"/api/runs/{run_id}/export", params={"format": "csv"})
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    assert csv.text.splitlines()[0] == ",".join(["time", *METRIC_NAMES])
    assert len(csv.text.splitlines()) == 12
    assert "metrics.csv" in csv.headers["content-disposition"]
    npz = client.get(f"/api/runs/{run_id}/export", params={"format": "npz"})
    with np.load(io.BytesIO(npz.content)) as data:
        assert data["pos"].shape == (11, 5, 3) and set(data.files) >= {"time", "vel", "colours"}
    meta = client.get(f"/api/runs/{run_id}/export", params={"format": "json"}).json()
    assert meta["seed"] == 5 and meta["status"] == "done" and meta["steps"] == 100


def test_list_filters_and_pages(client):
    store = client.app.state.store
    from server.store import NewRun

    for k in range(30):
        preset = "open_sky" if k % 3 == 0 else "paper_vasarhelyi"
        algorithm = "olfati_saber" if k % 2 else "vasarhelyi"
        config = load_config(preset, {"swarm.algorithm": algorithm}).model_dump(mode="json")
        store.create(NewRun(f"run{k:02d}", config, preset=preset, status="done"))
    page = client.get("/api/runs", params={"limit": 10, "offset": 5}).json()
    assert page["total"] == 30 and page["limit"] == 10 and page["offset"] == 5
    assert [item["id"] for item in page["items"]] == [f"run{k:02d}" for k in range(24, 14, -1)]
    assert client.get("/api/runs", params={"preset": "open_sky"}).json()["total"] == 10
    assert client.get("/api/runs", params={"algorithm": "olfati_saber"}).json()["total"] == 15
    assert client.get("/api/runs", params={"status": "failed"}).json()["total"] == 0
    both = client.get("/api/runs", params={"preset": "open_sky", "algorithm": "vasarhelyi"})
    assert both.json()["total"] == 5


def test_cancel_a_running_run_then_delete_it(client):
    run_id = post(client, LONG).json()["id"]
    wait_for(client, run_id, ("running",))
    assert client.get(f"/api/runs/{run_id}/metrics").status_code == 409
    response = client.delete(f"/api/runs/{run_id}")
    assert response.status_code == 202 and response.json()["status"] == "cancelling"
    run = wait_for(client, run_id, ("cancelled",), timeout=20)
    assert run["steps"] < 60_000
    assert client.get(f"/api/runs/{run_id}/metrics").status_code == 200  # samples so far
    assert client.delete(f"/api/runs/{run_id}").status_code == 204
    assert client.get(f"/api/runs/{run_id}").status_code == 404


def test_cancel_a_queued_run_and_a_full_queue_answers_429(tmp_path):
    with TestClient(create_app(make_settings(tmp_path, workers=1, max_queued=1))) as client:
        first = post(client, LONG).json()["id"]
        wait_for(client, first, ("running",))
        second = post(client, SHORT).json()["id"]
        full = post(client, SHORT)
        assert full.status_code == 429 and int(full.headers["retry-after"]) >= 1
        assert "full" in full.json()["detail"]
        response = client.delete(f"/api/runs/{second}")
        assert response.status_code == 200 and response.json()["status"] == "cancelled"
        assert client.get(f"/api/runs/{second}").json()["status"] == "cancelled"
        assert post(client, SHORT).status_code == 202
        client.delete(f"/api/runs/{first}")
        wait_for(client, first, ("cancelled",), timeout=20)


def test_a_diverging_run_fails_with_the_reason(client):
    body = {
        "preset": "open_sky",
        "overrides": {
            "swarm.algorithm": "olfati_saber",
            "olfati_saber.a": 1e9,
            "olfati_saber.b": 1e9,
            "swarm.nb_agents": 5,
            "sim.end_time": 5,
        },
    }
    run = wait_for(client, post(client, body).json()["id"], ("failed",))
    assert "diverged" in run["error"]
    assert client.get(f"/api/runs/{run['id']}/metrics").status_code == 200


def test_a_dead_worker_fails_its_run_and_the_server_keeps_serving(client):
    import os
    import signal

    run_id = post(client, LONG).json()["id"]
    wait_for(client, run_id, ("running",))
    manager = client.app.state.manager
    pid = manager.worker_pid(run_id)
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    run = wait_for(client, run_id, ("failed",), timeout=20)
    assert "worker process died" in run["error"]
    assert client.get("/api/health").status_code == 200
    wait_for(client, post(client, SHORT).json()["id"], ("done",))


def test_restarting_on_the_same_database_finds_the_runs(tmp_path):
    settings = make_settings(tmp_path, workers=1)
    with TestClient(create_app(settings)) as client:
        done = post(client, SHORT).json()["id"]
        wait_for(client, done, ("done",))
        running = post(client, LONG).json()["id"]
        wait_for(client, running, ("running",))
        queued = post(client, SHORT).json()["id"]
    from server.store import NewRun, RunStore

    crashed = RunStore(settings.db_path)  # a run left 'running' by a server that died
    config = load_config("open_sky").model_dump(mode="json")
    crashed.create(NewRun("crashed", config, status="running"))
    crashed.close()
    with TestClient(create_app(settings)) as client:
        assert client.get(f"/api/runs/{done}").json()["status"] == "done"
        assert len(client.get(f"/api/runs/{done}/metrics").json()["time"]) == 11
        interrupted = client.get(f"/api/runs/{running}").json()
        assert interrupted["status"] == "interrupted" and "shut down" in interrupted["error"]
        assert client.get("/api/runs/crashed").json()["status"] == "interrupted"
        wait_for(client, queued, ("done",))  # the queue survives a restart
        assert client.get("/api/runs").json()["total"] == 4


# ------------------------------------------------------------------------------ bad input

BAD_BODIES = [
    (b'{"preset": "paper_vasarhelyi"', "", "malformed JSON"),
    (b'{"preset": "no_such_preset"}', "preset", "unknown preset"),
    (b'{"overrides": {"sim.end_time": NaN}}', "", "NaN"),
    (b'{"overrides": {"sim.end_time": Infinity}}', "", "Infinity"),
    (b'{"overrides": {"swarm.nb_agents": 1000000000}}', "overrides.swarm.nb_agents", "50000"),
    (b'{"config": {"swarm": {"nb_agents": 1000000000}}}', "config.swarm.nb_agents", "50000"),
    (b'{"overrides": {"sim.end_time": -1}}', "overrides.sim.end_time", "greater than 0"),
    (b'{"overrides": {"sim.no_such_key": 1}}', "overrides.sim.no_such_key", "unknown key"),
    (b'{"overrides": {"swarm.nb_agents": 5000}}', "overrides.swarm.nb_agents", "limit"),
    (b'{"overrides": {"sim.end_time": 7200}}', "overrides.sim.end_time", "limit"),
    (
        b'{"overrides": {"sim.end_time": 3600, "sim.sample_period": 0.01}}',
        "overrides.sim.sample_period",
        "limit",
    ),
    (b'{"config": {"swarm": {"algorithm": "nope"}}}', "config.swarm.algorithm", "unknown"),
    (b'{"preset": "open_sky", "config": {}}', "", "either preset or config"),
    (b'{"surprise": 1}', "surprise", "Extra inputs"),
    (b'{"overrides": [1, 2]}', "overrides", "dictionary"),
    (b"[]", "", "dictionary"),
]


@pytest.mark.parametrize(("body", "field", "reason"), BAD_BODIES)
def test_bad_bodies_are_422_with_field_and_reason(client, body, field, reason):
    response = post(client, body)
    assert response.status_code == 422, response.text
    details = response.json()["detail"]
    assert any(d["field"] == field and reason in d["msg"] for d in details), details
    assert client.get("/api/runs").json()["total"] == 0


@pytest.mark.parametrize(
    ("path", "params", "field"),
    [
        ("/api/runs", {"limit": 0}, "limit"),
        ("/api/runs", {"limit": 10_000}, "limit"),
        ("/api/runs", {"offset": -1}, "offset"),
        ("/api/runs", {"status": "sleeping"}, "status"),
        ("/api/runs/x/metrics", {"series": "order,bogus"}, "series"),
        ("/api/runs/x/metrics", {"t_min": 2, "t_max": 1}, "t_max"),
        ("/api/runs/x/metrics", {"t_min": "nan"}, "t_min"),
        ("/api/runs/x/metrics", {"max_points": 1}, "max_points"),
        ("/api/runs/x/trajectory", {"max_frames": 0}, "max_frames"),
        ("/api/runs/x/export", {"format": "xlsx"}, "format"),
    ],
)
def test_bad_queries_are_422(client, path, params, field):
    response = client.get(path, params=params)
    assert response.status_code == 422, response.text
    assert [d["field"] for d in response.json()["detail"]] == [field]


@pytest.mark.parametrize(
    "path",
    [
        "/api/runs/nope",
        "/api/runs/nope/metrics",
        "/api/runs/nope/trajectory",
        "/api/runs/nope/export",
        "/api/presets/nope",
    ],
)
def test_unknown_things_are_404(client, path):
    assert client.get(path).status_code == 404
    assert client.delete("/api/runs/nope").status_code == 404


# ------------------------------------------------------------------------------ presets, health


def test_presets(client):
    presets = client.get("/api/presets").json()
    names = [p["name"] for p in presets]
    assert "paper_vasarhelyi" in names and "classroom" in names
    one = client.get("/api/presets/paper_vasarhelyi").json()
    assert one["nb_agents"] == 25 and one["data"]["swarm"]["nb_agents"] == 25
    assert one["config"]["sim"]["end_time"] == 100.0 and one["title"]


def test_health_and_docs(client):
    health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["schema_version"] >= 1
    assert health["workers"] == 2 and health["live"] is False
    assert client.get("/docs").status_code == 200
    schema = client.get("/openapi.json").json()
    assert {"/api/runs", "/api/runs/{run_id}/metrics", "/api/live/params"} <= set(schema["paths"])


def test_dashboard_is_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "SwarmLab runs" in page.text
    assert client.get("/app.js").status_code == 200 and client.get("/charts.js").status_code == 200


# ------------------------------------------------------------------------------ security


def test_token_guards_mutating_requests(tmp_path):
    # on loopback with a token, anyone else is audience: reads of published runs only
    with TestClient(create_app(make_settings(tmp_path, api_token="s3cret"))) as client:
        assert post(client, SHORT).status_code == 403
        wrong = client.post("/api/runs", json=SHORT, headers={"Authorization": "Bearer nope"})
        assert wrong.status_code == 403 and "wrong token" in wrong.json()["detail"]
        good = client.post("/api/runs", json=SHORT, headers={"Authorization": "Bearer s3cret"})
        assert good.status_code == 202
        assert client.get("/api/runs").status_code == 200
        assert client.delete(f"/api/runs/{good.json()['id']}").status_code == 403


def test_body_size_is_limited(tmp_path):
    with TestClient(create_app(make_settings(tmp_path, max_body_bytes=2048))) as client:
        big = {"preset": "open_sky", "overrides": {f"k{i}": "x" * 40 for i in range(100)}}
        response = post(client, big)
        assert response.status_code == 413
        assert post(client, SHORT).status_code == 202


def test_cors_is_off_unless_configured(tmp_path):
    preflight = {"Origin": "http://elsewhere", "Access-Control-Request-Method": "POST"}
    with TestClient(create_app(make_settings(tmp_path))) as client:
        response = client.options("/api/runs", headers=preflight)
        assert "access-control-allow-origin" not in response.headers
    settings = make_settings(tmp_path, cors_origins=["http://elsewhere"])
    with TestClient(create_app(settings)) as client:
        response = client.options("/api/runs", headers=preflight)
        assert response.headers["access-control-allow-origin"] == "http://elsewhere"


def test_settings_come_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SWARMLAB_MAX_AGENTS", "7")
    monkeypatch.setenv("SWARMLAB_DB_PATH", str(tmp_path / "env.sqlite3"))
    monkeypatch.setenv("SWARMLAB_API_TOKEN", "")
    settings = Settings()
    assert settings.max_agents == 7 and settings.db_path == tmp_path / "env.sqlite3"
    assert settings.api_token is None and settings.host == "127.0.0.1"


# ------------------------------------------------------------------------------ live


@pytest.fixture
def live_client(tmp_path):
    session = LiveSession(
        load_config("swarmlab_default", {"sim.end_time": 30}), speed=math.inf, playing=False
    )
    session.start()
    with TestClient(create_app(make_settings(tmp_path, max_agents=20), live=session)) as client:
        yield client
    session.stop()


def wait_until(predicate, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_live_read_and_control(live_client):
    client = live_client
    state = client.get("/api/live").json()
    assert state["playing"] is False and state["speed"] is None  # inf speed sent as null
    assert state["config"]["swarm"]["nb_agents"] == 5 and "order" in state["metrics"]
    assert client.post("/api/live/step", params={"n": 20}).status_code == 200
    assert wait_until(lambda: client.get("/api/live").json()["step"] == 20)
    agents = client.get("/api/live/agents").json()
    assert np.asarray(agents["pos"]).shape == (5, 3) and len(agents["colliding"]) == 5
    series = client.get("/api/live/metrics", params={"series": "order"}).json()
    assert list(series) == ["time", "order"] and len(series["time"]) == 3
    assert client.post("/api/live/play").status_code == 200
    assert wait_until(lambda: client.get("/api/live").json()["step"] > 50)
    assert client.post("/api/live/pause").status_code == 200
    assert wait_until(lambda: not client.get("/api/live").json()["playing"])
    client.post("/api/live/reset")
    assert wait_until(lambda: client.get("/api/live").json()["generation"] == 1)
    assert client.post("/api/live/step", params={"n": 0}).status_code == 422


def test_live_parameters_and_restart(live_client):
    client = live_client
    response = client.patch("/api/live/params", json={"changes": {"swarm.v_ref": 3.5}})
    assert response.status_code == 200 and response.json()["config"]["swarm"]["v_ref"] == 3.5
    bad = client.patch("/api/live/params", json={"changes": {"swarm.v_ref": -1}}).json()
    assert bad["detail"][0]["field"] == "changes.swarm.v_ref"
    frozen = client.patch("/api/live/params", json={"changes": {"swarm.nb_agents": 9}})
    assert frozen.status_code == 422 and "needs a reset" in frozen.json()["detail"][0]["msg"]
    nan = client.patch(
        "/api/live/params",
        content=b'{"changes": {"swarm.v_ref": NaN}}',
        headers={"content-type": "application/json"},
    )
    assert nan.status_code == 422
    restart = client.post("/api/live/restart", json={"overrides": {"swarm.nb_agents": 7}})
    assert restart.status_code == 200
    assert wait_until(lambda: client.get("/api/live").json()["nb_agents"] == 7)
    too_many = client.post("/api/live/restart", json={"overrides": {"swarm.nb_agents": 50}})
    assert too_many.json()["detail"][0]["field"] == "overrides.swarm.nb_agents"


def test_live_run_saved_as_a_run(live_client):
    client = live_client
    client.post("/api/live/step", params={"n": 30})
    assert wait_until(lambda: client.get("/api/live").json()["step"] == 30)
    saved = client.post("/api/live/save")
    assert saved.status_code == 201
    run = client.get(f"/api/runs/{saved.json()['id']}").json()
    assert run["status"] == "done" and run["source"] == "live" and run["steps"] == 30
    metrics = client.get(f"/api/runs/{run['id']}/metrics", params={"series": "order"}).json()
    assert len(metrics["time"]) == 4


def test_live_endpoints_without_a_live_simulation_are_404(client):
    assert client.get("/api/live").status_code == 404
    assert client.post("/api/live/play").status_code == 404


def test_analysis_data_of_a_run(client):
    run_id = post(client, SHORT).json()["id"]
    wait_for(client, run_id, ("done",))
    data = client.get(f"/api/runs/{run_id}/analysis", params={"max_points": 50}).json()
    assert data["references"]["d_ref"] == 25 and data["references"]["collision_distance"] == 1
    assert len(data["trajectories"]) == 5 and len(data["cylinders"]) == 14
    assert data["series"]["order"][0] is None  # at rest at t = 0: undefined, sent as null
    assert client.get("/api/runs/nope/analysis").status_code == 404
    assert client.get(f"/api/runs/{run_id}/analysis?max_points=1").status_code == 422


@pytest.mark.parametrize("max_points", [3, 7, 2000])
def test_analysis_reads_only_the_frames_it_keeps_and_equals_the_whole_record(
    client, max_points, monkeypatch
):
    from server.figures import analysis_data

    run_id = post(client, SHORT).json()["id"]
    wait_for(client, run_id, ("done",))
    store = client.app.state.store
    record = store.load_record(run_id)
    whole = json.loads(json.dumps(analysis_data(record, max_points=max_points)))

    def whole_trajectory(run_id):
        raise AssertionError("the analysis loaded the whole trajectory")

    monkeypatch.setattr(store, "trajectory", whole_trajectory)
    served = client.get(f"/api/runs/{run_id}/analysis", params={"max_points": max_points}).json()
    assert served == whole
    kept = {3: [0, 4, 8], 7: [0, 2, 4, 6, 8, 10], 2000: list(range(11))}[max_points]
    assert len(record.time) == 11 and len(served["trajectories"][0]) == len(kept)
    assert served["trajectories"][0][-1] == np.round(record.pos[kept[-1], 0, 1::-1], 3).tolist()


def test_open_in_viewer(client):
    run_id = post(client, SHORT).json()["id"]
    wait_for(client, run_id, ("done",))
    response = client.post(f"/api/runs/{run_id}/open-in-viewer")
    assert response.status_code == 409 and "no 3D viewer" in response.json()["detail"]

    class FakeViewer:
        def __init__(self):
            self.opened = []

        def open_replay(self, replay):
            self.opened.append(replay)

        def stop(self):  # the API's shutdown stops its viewer
            pass

    client.app.state.viewer = viewer = FakeViewer()
    response = client.post(f"/api/runs/{run_id}/open-in-viewer")
    assert response.status_code == 200
    assert response.json()["viewer_url"] == "http://127.0.0.1:8080/"
    assert viewer.opened[0].pos.shape == (11, 5, 3)
    assert client.post("/api/runs/nope/open-in-viewer").status_code == 404
