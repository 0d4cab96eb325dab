"""The REST API's explicit limits: each is a 4xx naming it, never a 500 and never a hang.

Numbers (sim.dt, integers past their bound), steps per run, wall time per run, trajectory
response size, streamed exports, the store's quota and streamed request bodies.
"""

from __future__ import annotations

import io
import json
import math
import multiprocessing as mp
import os
import re
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import numpy.typing as npt
import pytest
from fastapi.testclient import TestClient

import server.runs
import sim
from server.api import create_app
from server.api.columnar import frames_within, trajectory_json_bytes
from server.api.columnar import window as time_window
from server.export import write_run_folder
from server.live import LiveSession
from server.runs import RunManager, _Slot, check_limits, execute_run
from server.settings import Settings
from server.store import NewRun, RunResult, RunStore, StoreFull, new_run_id
from sim.config import INT64_MAX, MAX_AGENTS, ConfigError, load_config, preset_names
from sim.metrics import METRIC_NAMES
from sim.mission import load_mission
from sim.record import RunRecord
from tests.helpers import wait_for
from tests.test_api_server import RunningServer, free_port

SHORT = {"preset": "paper_vasarhelyi", "overrides": {"sim.end_time": 1, "swarm.nb_agents": 5}}
LONG = {
    "preset": "paper_vasarhelyi",
    "overrides": {"sim.end_time": 600, "swarm.nb_agents": 50, "sim.record_trajectory": False},
}
WALL_REASON = "stopped after 0.5 s of wall time (SWARMLAB_MAX_RUN_WALL_SECONDS)"


def make_settings(tmp_path: Path, **changes: Any) -> Settings:
    return Settings(db_path=tmp_path / "runs.sqlite3", shutdown_grace=2.0, **changes)


def run_status(client: TestClient, run_id: str, statuses: tuple[str, ...]) -> dict[str, Any]:
    """The run once its status is one of ``statuses`` (polled, 120 s at most)."""
    seen: dict[str, Any] = {}

    def reached() -> bool:
        seen.update(client.get(f"/api/runs/{run_id}").json())
        return seen["status"] in statuses

    assert wait_for(reached, timeout=120), f"run {run_id} still {seen.get('status')}"
    return seen


def only_error(response: httpx.Response) -> dict[str, Any]:
    """The single entry of a 422's detail."""
    assert response.status_code == 422, response.text
    (entry,) = response.json()["detail"]
    return entry


def synthetic_record(frames: int, agents: int, seed: int = 0) -> RunRecord:
    """A record of ``frames`` samples of ``agents`` agents with full-precision random values."""
    rng = np.random.default_rng(seed)
    config = load_config(None, {"swarm.nb_agents": agents}).model_dump(mode="json")
    time_ = np.arange(frames) * 0.1
    return RunRecord(
        config=config,
        time=time_,
        series={name: rng.standard_normal(frames) for name in METRIC_NAMES},
        pos=rng.standard_normal((frames, agents, 3)) * 1e3,
        vel=rng.standard_normal((frames, agents, 3)),
        colours=rng.integers(0, 16, agents),
        totals={"agent_collision_steps": 0.0},
        steps=max(0, (frames - 1) * 10),
        wall_seconds=1.0,
        version=sim.__version__,
    )


def store_result(store: RunStore, config: dict[str, Any], result: RunResult) -> str:
    """Insert a finished run with ``result``; return its id."""
    run_id = new_run_id()
    store.create(NewRun(run_id, config, status="running"))
    store.finish(run_id, result)
    return run_id


def store_record(store: RunStore, record: RunRecord) -> str:
    return store_result(store, record.config, RunResult.from_record(record))


def raw_result(size: int) -> RunResult:
    """A result whose (unreadable) blobs take ``size`` bytes: enough for quota arithmetic."""
    result = RunResult.failure("")
    result.status, result.series_blob, result.trajectory_blob = "done", os.urandom(size), b""
    return result


def default_config() -> dict[str, Any]:
    return load_config(None).model_dump(mode="json")


# ------------------------------------------------------------------------------ numbers


@pytest.mark.parametrize("dt", [5e-324, 1e-310, 1e-300, 1e-7])
def test_a_subnormal_or_absurd_dt_is_a_422_naming_sim_dt(tmp_path, dt):
    with TestClient(create_app(make_settings(tmp_path))) as client:
        body = {"preset": "paper_vasarhelyi", "overrides": {"sim.dt": dt}}
        entry = only_error(client.post("/api/runs", json=body))
        assert entry["loc"] == ["body", "overrides", "sim.dt"]
        assert "greater than or equal to 0.000001" in entry["msg"]
        entry = only_error(client.post("/api/runs", json={"config": {"sim": {"dt": dt}}}))
        assert entry["loc"] == ["body", "config", "sim", "dt"]


@pytest.mark.parametrize(
    ("body", "status"),
    [
        ({"preset": "quad_collective_flight", "overrides": {"quadcopter.J_xz": 1e308}}, 422),
        ({"config": {"quadcopter": {"omega_n_vd": 1e200}}}, 202),
    ],
)
def test_a_quadcopter_constant_whose_square_overflows_is_no_500(tmp_path, body, status):
    # J_xz² and omega_n_vd² are inf (x * x), not an OverflowError (x**2) in the validator
    with TestClient(create_app(make_settings(tmp_path))) as client:
        assert client.post("/api/runs", json=body).status_code == status


@pytest.mark.parametrize("dt", [5e-324, 1e-310, 1e-300, 1e-7, 0.0, -1e-6])
def test_counting_steps_never_overflows(dt):
    with pytest.raises(ConfigError, match=r"^sim\.dt: "):
        load_config(None, {"sim.dt": dt})
    with pytest.raises(ConfigError, match=r"sim\.dt: "):
        load_mission("mission_controller", {"sim.dt": dt})


def test_a_microsecond_step_stays_valid():
    config = load_config(None, {"sim.dt": 1e-6})
    assert config.sim.n_steps == 120_000_000 and config.sim.steps_per_sample == 100_000


def integer_queries(document: dict[str, Any]) -> list[tuple[str, str, str, int | None]]:
    """(method, path, name, maximum) of every integer query parameter of an OpenAPI document."""
    found = []
    for path, methods in document["paths"].items():
        for method, operation in methods.items():
            for parameter in operation.get("parameters", []):
                schema = parameter.get("schema", {})
                if any(o.get("type") == "integer" for o in schema.get("anyOf", [schema])):
                    maximum = next(
                        (o["maximum"] for o in schema.get("anyOf", [schema]) if "maximum" in o),
                        None,
                    )
                    found.append((method, path, parameter["name"], maximum))
    return found


@pytest.fixture
def live_client(tmp_path, live_session):
    with TestClient(create_app(make_settings(tmp_path), live=live_session)) as client:
        yield client


def test_every_integer_query_takes_its_maximum_and_refuses_one_more(live_client):
    queries = integer_queries(live_client.app.openapi())
    assert {("get", "/api/runs", "limit"), ("post", "/api/live/step", "n")} <= {
        (method, path, name) for method, path, name, _ in queries
    }
    for method, path, name, maximum in queries:
        assert maximum is not None and maximum <= INT64_MAX, (path, name)
        url = re.sub(r"\{\w+\}", "no-such-run", path)
        at_bound = live_client.request(method, url, params={name: maximum})
        assert at_bound.status_code != 422, (path, name, at_bound.text)
        entry = only_error(live_client.request(method, url, params={name: maximum + 1}))
        assert entry["loc"] == ["query", name], (path, entry)


def test_a_live_integer_past_its_bound_is_a_422_and_the_value_in_force_stays(live_client):
    huge = {"changes": {"swarm.max_neig": 2**64}}
    entry = only_error(live_client.patch("/api/live/params", json=huge))
    assert entry["field"] == "changes.swarm.max_neig" and f"{MAX_AGENTS}" in entry["msg"]
    assert live_client.get("/api/live").json()["config"]["swarm"]["max_neig"] == 10
    largest = {"changes": {"swarm.max_neig": MAX_AGENTS}}
    answer = live_client.patch("/api/live/params", json=largest)
    assert answer.status_code == 200, answer.text
    assert answer.json()["config"]["swarm"]["max_neig"] == MAX_AGENTS
    restart = {"overrides": {"swarm.max_neig": 10**30}}
    entry = only_error(live_client.post("/api/live/restart", json=restart))
    assert entry["field"] == "overrides.swarm.max_neig"


def test_a_run_with_an_integer_past_its_bound_is_a_422_and_stores_nothing(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as client:
        body = {"preset": "classroom", "overrides": {"sim.seed": 2**32}}
        entry = only_error(client.post("/api/runs", json=body))
        assert entry["loc"] == ["body", "overrides", "sim.seed"]
        body = {"config": {"swarm": {"max_neig": 2**63}}}
        entry = only_error(client.post("/api/runs", json=body))
        assert entry["loc"] == ["body", "config", "swarm", "max_neig"]
        assert client.get("/api/runs").json()["total"] == 0


def post_raw(client: TestClient, path: str, body: bytes, method: str = "POST") -> httpx.Response:
    """``body`` sent as written (a literal such as ``1e309`` kept)."""
    return client.request(method, path, content=body, headers={"content-type": "application/json"})


def test_a_number_that_overflows_to_infinity_is_a_422_and_stores_nothing(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as client:
        body = b'{"preset": "classroom", "overrides": {"sim.end_time": 0.5, "swarm.r_coll": 1e309}}'
        entry = only_error(post_raw(client, "/api/runs", body))
        assert entry["loc"] == ["body", "overrides", "swarm.r_coll"]
        assert entry["msg"] == "Input should be a finite number"
        body = b'{"config": {"map": {"cylinders": [[0, 0, -1e309]]}}}'
        entry = only_error(post_raw(client, "/api/runs", body))
        assert entry["field"] == "config.map.cylinders.0.2"
        assert client.get("/api/runs").json()["total"] == 0


def test_a_live_number_that_overflows_to_infinity_is_a_422(live_client):
    body = b'{"changes": {"swarm.r_coll": 1e309}}'
    entry = only_error(post_raw(live_client, "/api/live/params", body, method="PATCH"))
    assert entry["field"] == "changes.swarm.r_coll" and "finite" in entry["msg"]
    assert live_client.get("/api/live").json()["config"]["swarm"]["r_coll"] == 0.5
    body = b'{"overrides": {"sim.sample_period": 1e309}}'
    entry = only_error(post_raw(live_client, "/api/live/restart", body))
    assert entry["field"] == "overrides.sim.sample_period"


# ------------------------------------------------------------------------------ steps


def test_an_hour_of_microsecond_steps_is_refused_naming_the_steps_limit(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as client:
        body = {"preset": "paper_vasarhelyi", "overrides": {"sim.dt": 1e-6, "sim.end_time": 3600}}
        entry = only_error(client.post("/api/runs", json=body))
    assert entry["loc"] == ["body", "overrides", "sim.dt"]
    assert "3600000000 steps" in entry["msg"] and "limit of 1000000" in entry["msg"]
    assert "SWARMLAB_MAX_STEPS" in entry["msg"]


def test_the_default_limits_allow_every_shipped_preset(tmp_path):
    settings = make_settings(tmp_path, max_agents=MAX_AGENTS)  # scaling_1024 is past 1000
    for name in preset_names("swarm"):
        check_limits(load_config(name), settings)


def test_the_steps_limit_is_inclusive(tmp_path):
    config = load_config("paper_vasarhelyi")  # 100 s of 0.01 s: 10,000 steps
    check_limits(config, make_settings(tmp_path, max_steps=10_000))
    with pytest.raises(ConfigError, match=r"^sim\.dt: 10000 steps .*SWARMLAB_MAX_STEPS"):
        check_limits(config, make_settings(tmp_path, max_steps=9_999))


# ------------------------------------------------------------------------------ wall time


class TickingClock:
    """A clock that advances one second at each reading."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        self.now += 1.0
        return self.now


def test_a_worker_stops_a_run_at_its_wall_time_limit_on_its_clock():
    config = load_config(None, {"sim.end_time": 10}).model_dump(mode="json")
    cancel = threading.Event()
    # the start reads 1 s (deadline 11 s); steps 1..10 read 2..11 s, the 11th check 12 s
    result = execute_run(None, "r", config, cancel, max_wall_seconds=10.0, clock=TickingClock())
    assert result.status == "failed"
    assert result.error == "stopped after 10 s of wall time (SWARMLAB_MAX_RUN_WALL_SECONDS)"
    assert result.steps == 10
    with np.load(io.BytesIO(result.series_blob)) as series:
        assert series["time"].tolist() == pytest.approx([0.0, 0.1])


def test_a_run_past_its_wall_time_fails_with_its_samples_so_far(tmp_path):
    settings = make_settings(tmp_path, workers=1, max_run_wall_seconds=0.5)
    with TestClient(create_app(settings)) as client:
        run_id = client.post("/api/runs", json=LONG).json()["id"]
        run = run_status(client, run_id, ("done", "failed"))
        assert run["status"] == "failed" and run["error"] == WALL_REASON
        assert run["sim_seconds"] < 600
        metrics = client.get(f"/api/runs/{run_id}/metrics", params={"series": "order"})
        assert metrics.status_code == 200 and len(metrics.json()["time"]) >= 1


def test_a_worker_that_does_not_stop_is_killed(tmp_path):
    settings = make_settings(tmp_path, workers=1, max_run_wall_seconds=0.5)
    manager = RunManager(RunStore(settings.db_path), settings, wall_grace=0.0)
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    stuck = ctx.Process(target=time.sleep, args=(600,), daemon=True)  # never answers
    stuck.start()
    slot = _Slot(0, ctx.Event(), process=stuck, conn=parent)
    result = manager._await_result(slot, "r", time.monotonic())
    child.close()
    assert result.status == "failed" and result.error == (
        f"{WALL_REASON}; the worker did not stop and was killed"
    )
    assert slot.process is None and not stuck.is_alive()


# ------------------------------------------------------------------------------ trajectory


@pytest.fixture(scope="module")
def wide(tmp_path_factory):
    """A client (1 MB response limit) and a stored run of 50 frames x 1000 agents."""
    settings = make_settings(tmp_path_factory.mktemp("wide"), max_response_bytes=1_000_000)
    record = synthetic_record(50, 1000)
    run_id = store_record(RunStore(settings.db_path), record)
    # module-scoped: before conftest's per-test "testserver" host, so a loopback one
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        yield client, run_id, record


def test_a_trajectory_past_the_response_limit_is_413_naming_max_frames(wide):
    client, run_id, _ = wide
    fit = frames_within(1_000_000, 1000)
    response = client.get(f"/api/runs/{run_id}/trajectory")
    assert response.status_code == 413
    detail = response.json()["detail"]
    assert f"max_frames={fit} or fewer" in detail and "SWARMLAB_MAX_RESPONSE_BYTES" in detail
    assert f"/api/runs/{run_id}/export?format=npz" in detail
    too_many = client.get(f"/api/runs/{run_id}/trajectory", params={"max_frames": fit + 1})
    assert too_many.status_code == 413


def test_the_largest_max_frames_that_fits_is_served_from_the_stream(wide):
    client, run_id, record = wide
    fit = frames_within(1_000_000, 1000)
    response = client.get(f"/api/runs/{run_id}/trajectory", params={"max_frames": fit})
    assert response.status_code == 200 and len(response.content) <= 1_000_000
    data = response.json()
    index = time_window(record.time, max_points=fit)
    assert len(index) == fit and index[-1] == 49
    assert np.array_equal(np.asarray(data["pos"]), record.pos[index])
    assert np.array_equal(np.asarray(data["vel"]), record.vel[index])
    assert data["time"] == record.time[index].tolist()
    assert data["colours"] == record.colours.tolist()
    window = client.get(
        f"/api/runs/{run_id}/trajectory", params={"t_min": 1.0, "t_max": 1.35}
    ).json()
    assert np.array_equal(np.asarray(window["pos"]), record.pos[10:14])


def test_the_size_estimate_bounds_the_longest_numbers():
    frames, agents = 3, 4
    worst = np.full((frames, agents, 3), -1.2345678901234567e-300)
    worst[0, 0] = np.nan  # null
    body = {
        "time": [-1.2345678901234567e-300] * frames,
        "pos": np.where(np.isfinite(worst), worst, None).tolist(),
        "vel": worst[::-1].tolist(),
        "colours": [-(2**63)] * agents,
    }
    size = len(json.dumps(body, separators=(",", ":")))
    assert size <= trajectory_json_bytes(frames, agents)
    assert frames_within(trajectory_json_bytes(frames, agents), agents) == frames


@pytest.mark.parametrize("order", ["C", "F"])
def test_stored_frames_read_as_a_stream_equal_the_array(tmp_path, order):
    store = RunStore(tmp_path / "runs.sqlite3")
    record = synthetic_record(12, 7)
    record.pos = np.asarray(record.pos, order=order)
    run_id = store_record(store, record)
    with store.open_trajectory(run_id) as trajectory:
        assert (trajectory.frames, trajectory.agents) == (12, 7)
        for index in ([], [0], [11], [0, 1, 2], [3, 7, 11], list(range(12))):
            selected = np.asarray(index, dtype=np.intp)
            assert np.array_equal(trajectory.frames_of("pos", selected), record.pos[selected])
            assert np.array_equal(trajectory.frames_of("vel", selected), record.vel[selected])
    assert store.open_trajectory("nope") is None


def test_a_run_without_frames_has_an_empty_trajectory(tmp_path):
    store = RunStore(tmp_path / "runs.sqlite3")
    record = synthetic_record(5, 3)
    record.pos, record.vel = np.zeros((0, 3, 3)), np.zeros((0, 3, 3))
    with store.open_trajectory(store_record(store, record)) as trajectory:
        assert (trajectory.frames, trajectory.agents) == (0, 3)
        assert trajectory.frames_of("pos", np.arange(0)).shape == (0, 3, 3)


# ------------------------------------------------------------------------------ export


def test_the_npz_export_is_the_stored_blob_with_the_arrays_of_run_out(wide, tmp_path):
    client, run_id, record = wide
    response = client.get(f"/api/runs/{run_id}/export", params={"format": "npz"})
    assert response.status_code == 200
    with client.app.state.store.open_trajectory_file(run_id) as stored:
        assert response.content == stored.read()
        assert response.headers["content-length"] == str(stored.size)
    write_run_folder(record, tmp_path)
    with (
        np.load(io.BytesIO(response.content)) as served,
        np.load(tmp_path / "trajectory.npz") as out,
    ):
        assert served.files == out.files == ["time", "pos", "vel", "colours"]
        for name in out.files:
            assert np.array_equal(served[name], out[name])


def test_csv_and_json_exports_read_no_frames(wide):
    client, run_id, _ = wide
    csv = client.get(f"/api/runs/{run_id}/export", params={"format": "csv"})
    assert csv.status_code == 200 and len(csv.text.splitlines()) == 51
    meta = client.get(f"/api/runs/{run_id}/export", params={"format": "json"}).json()
    assert meta["steps"] == 490 and meta["config"]["swarm"]["nb_agents"] == 1000
    assert client.get("/api/runs/nope/export", params={"format": "npz"}).status_code == 404


def npz_blob(level: int, **arrays: npt.NDArray[Any]) -> bytes:
    """An npz like np.savez_compressed's, at zlib ``level`` (1: fast)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=level) as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, array)
    return buffer.getvalue()


def peak_rss_bytes(pid: int) -> int:
    """VmHWM of a process [bytes]."""
    status = Path(f"/proc/{pid}/status").read_text()
    line = next(line for line in status.splitlines() if line.startswith("VmHWM:"))
    return int(line.split()[1]) * 1024


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_a_large_run_is_served_and_exported_in_little_memory(tmp_path):
    frames, agents = 4991, 1000
    rng = np.random.default_rng(1)
    arrays = {
        "time": np.arange(frames) * 0.1,
        "pos": rng.standard_normal((frames, agents, 3)) * 1e3,
        "vel": rng.standard_normal((frames, agents, 3)),
        "colours": rng.integers(0, 16, agents),
    }
    series = {"time": arrays["time"], **{name: np.zeros(frames) for name in METRIC_NAMES}}
    result = RunResult.failure("")
    result.status, result.steps = "done", (frames - 1) * 10
    result.series_blob = npz_blob(1, **series)
    result.trajectory_blob = npz_blob(1, **arrays)
    db = tmp_path / "runs.sqlite3"
    config = load_config(None, {"swarm.nb_agents": agents}).model_dump(mode="json")
    run_id = store_result(RunStore(db), config, result)
    del result
    port = free_port()
    env = {**os.environ, "SWARMLAB_DB_PATH": str(db), "SWARMLAB_WORKERS": "1"}
    command = [sys.executable, "-m", "uvicorn", "server.api:create_app", "--factory"]
    command += ["--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"]
    server = subprocess.Popen(command, env=env)
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=120) as client:

            def up() -> bool:
                try:
                    return client.get("/api/health").status_code == 200
                except httpx.TransportError:
                    return False

            assert wait_for(up, timeout=60), "the server did not start"
            whole = client.get(f"/api/runs/{run_id}/trajectory")
            assert whole.status_code == 413 and "max_frames=" in whole.json()["detail"]
            fit = frames_within(Settings().max_response_bytes, agents)
            thinned = client.get(f"/api/runs/{run_id}/trajectory", params={"max_frames": fit})
            assert thinned.status_code == 200
            index = time_window(arrays["time"], max_points=fit)
            assert np.array_equal(np.asarray(thinned.json()["pos"]), arrays["pos"][index])
            del thinned
            path = tmp_path / "export.npz"
            with client.stream("GET", f"/api/runs/{run_id}/export?format=npz") as export:
                assert export.status_code == 200
                with path.open("wb") as out:
                    for chunk in export.iter_bytes():
                        out.write(chunk)
            peak = peak_rss_bytes(server.pid)
        with np.load(path) as served:
            for name, array in arrays.items():
                assert np.array_equal(served[name], array), name
        assert peak < 1.5e9, f"the server peaked at {peak / 1e9:.2f} GB"
    finally:
        server.terminate()
        server.wait(30)


# ------------------------------------------------------------------------------ quota


def test_a_result_past_the_quota_is_refused_and_nothing_is_stored(tmp_path):
    store = RunStore(tmp_path / "runs.sqlite3", max_bytes=10_000)
    first = store_result(store, default_config(), raw_result(6_000))
    second = new_run_id()
    store.create(NewRun(second, default_config(), status="running"))
    with pytest.raises(StoreFull) as refused:
        store.finish(second, raw_result(6_000))
    message = str(refused.value)
    assert "6,000 bytes of its 10,000 byte quota (SWARMLAB_MAX_STORE_BYTES)" in message
    assert "needs 6,000 more" in message
    assert f"delete runs with DELETE /api/runs/{{id}}; largest: {first}" in message
    assert store.get(second)["status"] == "running" and store.results_bytes() == 6_000
    store.finish(second, RunResult.failure("no room"))  # no blobs: always fits
    store.finish(first, raw_result(9_000))  # replacing its own results
    assert store.results_bytes() == 9_000
    assert store.largest_runs() == [first]


def test_a_save_past_the_quota_leaves_no_run(tmp_path):
    store = RunStore(tmp_path / "runs.sqlite3", max_bytes=1_000)
    with pytest.raises(StoreFull):
        store.save_record(synthetic_record(5, 4))
    assert store.list()[1] == 0


def full_store_settings(tmp_path: Path, used: int) -> tuple[Settings, str]:
    """Settings with a 1,000,000-byte quota, over a store already holding ``used`` bytes."""
    settings = make_settings(tmp_path, workers=1, max_store_bytes=1_000_000)
    run_id = store_result(RunStore(settings.db_path), default_config(), raw_result(used))
    return settings, run_id


def test_post_is_507_while_the_store_is_full(tmp_path):
    settings, big = full_store_settings(tmp_path, 1_000_000)
    with TestClient(create_app(settings)) as client:
        response = client.post("/api/runs", json=SHORT)
        assert response.status_code == 507
        detail = response.json()["detail"]
        assert "1,000,000 bytes of its 1,000,000 byte quota" in detail
        assert f"DELETE /api/runs/{{id}}; largest: {big}" in detail
        assert client.delete(f"/api/runs/{big}").status_code == 204
        assert client.post("/api/runs", json=SHORT).status_code == 202


def test_a_run_finishing_past_the_quota_fails_without_data(tmp_path, monkeypatch):
    settings, _ = full_store_settings(tmp_path, 999_000)
    monkeypatch.setattr(server.runs, "estimate_result_bytes", lambda config: 1)  # too low
    with TestClient(create_app(settings)) as client:
        run_id = client.post("/api/runs", json=SHORT).json()["id"]
        run = run_status(client, run_id, ("done", "failed"))
        assert run["status"] == "failed" and "the run store is full" in run["error"]
        assert client.get(f"/api/runs/{run_id}/metrics").status_code == 404
        assert client.get("/api/health").json()["status"] == "ok"


@pytest.fixture
def live_session():
    session = LiveSession(
        load_config("swarmlab_default", {"sim.end_time": 30}), speed=math.inf, playing=False
    )
    session.start()
    yield session
    session.stop()


def test_the_live_api_keeps_the_limits(tmp_path, live_session):
    settings, big = full_store_settings(tmp_path, 1_000_000)
    with TestClient(create_app(settings, live=live_session)) as client:
        saved = client.post("/api/live/save")
        assert saved.status_code == 507 and f"largest: {big}" in saved.json()["detail"]
        body = {"overrides": {"sim.dt": 1e-6, "sim.end_time": 3600}}
        entry = only_error(client.post("/api/live/restart", json=body))
        assert entry["field"] == "overrides.sim.dt" and "SWARMLAB_MAX_STEPS" in entry["msg"]


# ------------------------------------------------------------------------------ body


def fifty_megabytes() -> Any:
    for _ in range(50):
        yield b"x" * 1_000_000


def test_a_chunked_body_past_the_limit_is_413(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as client:
        response = client.post(
            "/api/runs", content=fifty_megabytes(), headers={"content-type": "application/json"}
        )
    assert response.status_code == 413
    assert response.json()["detail"] == "request body larger than 1000000 bytes"


def test_a_chunked_body_past_the_limit_is_413_on_uvicorn(tmp_path):
    sent = []

    def body() -> Any:
        for chunk in fifty_megabytes():
            sent.append(len(chunk))
            yield chunk

    app = create_app(make_settings(tmp_path))
    with RunningServer(app) as running, httpx.Client(base_url=running.url, timeout=30) as client:
        request = client.build_request(
            "POST", "/api/runs", content=body(), headers={"content-type": "application/json"}
        )
        assert "content-length" not in request.headers
        assert request.headers["transfer-encoding"] == "chunked"
        response = client.send(request)
    assert response.status_code == 413
    assert response.json()["detail"] == "request body larger than 1000000 bytes"
    assert sum(sent) < 50_000_000  # the server stopped reading


def nested_lists(depth: int) -> bytes:
    return b"[" * depth + b"]" * depth


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        (b"[" * 100_000, "nests deeper than 64 levels"),
        (b'{"preset": "classroom", "title": "caf\xe9"}', "not UTF-8 text: invalid"),
    ],
    ids=["nested-100000", "latin-1"],
)
def test_a_body_that_is_no_json_text_is_a_422_naming_the_body(tmp_path, body, reason):
    with TestClient(create_app(make_settings(tmp_path))) as client:
        for method, path in (("POST", "/api/runs"), ("PATCH", "/api/live/params")):
            entry = only_error(post_raw(client, path, body, method=method))
            assert entry["loc"] == ["body"] and entry["field"] == "", entry
            assert reason in entry["msg"], entry
        assert client.get("/api/health").status_code == 200


def test_a_body_nested_to_the_limit_is_read_and_one_more_level_is_refused(tmp_path):
    with TestClient(create_app(make_settings(tmp_path))) as client:
        at_limit = b'{"overrides": {"title": ' + nested_lists(62) + b"}}"  # 2 + 62 levels
        entry = only_error(post_raw(client, "/api/runs", at_limit))
        assert entry["loc"] == ["body", "overrides", "title"]  # read: a list is no title
        past = b'{"overrides": {"title": ' + nested_lists(63) + b"}}"
        assert only_error(post_raw(client, "/api/runs", past))["loc"] == ["body"]


def test_a_deeply_nested_body_is_a_422_on_uvicorn(tmp_path):
    app = create_app(make_settings(tmp_path))
    with RunningServer(app) as running, httpx.Client(base_url=running.url, timeout=30) as client:
        body = b'{"overrides": {"title": ' + b"[" * 900_000 + b"}}"
        response = client.post(
            "/api/runs", content=body, headers={"content-type": "application/json"}
        )
        assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["body"]
        assert client.get("/api/health").status_code == 200
