"""The API under pressure: reads that grow with a run are bounded in size and in number; a
store that cannot be written (a full disk) stops nothing for good; a run whose results cannot
fit the store's quota is refused before it is computed."""

from __future__ import annotations

import math
import re
import sqlite3
import threading
from typing import Any

import pytest
from fastapi.testclient import TestClient

import server.runs
from server.api import create_app
from server.api.limits import HeavyReads, largest_fitting, metrics_json_bytes
from server.live import LiveSession
from server.runs import estimate_result_bytes, execute_run
from server.settings import Settings
from server.store import (
    NewRun,
    RunResult,
    RunStore,
    StoredTrajectory,
    StoreWriteError,
    new_run_id,
)
from sim.config import load_config
from sim.metrics import METRIC_NAMES
from tests.helpers import wait_for
from tests.test_api_limits import (
    SHORT,
    default_config,
    make_settings,
    raw_result,
    run_status,
    store_record,
    store_result,
    synthetic_record,
)

LIMIT = 20_000
"""Response limit of the small-run tests [bytes]."""


def fitting_value(detail: str, parameter: str) -> int:
    """The value a 413's detail says fits: ``<parameter> ≤ <value> fits``."""
    match = re.search(rf"{parameter} ≤ (\d+) fits", detail)
    assert match, detail
    return int(match.group(1))


@pytest.fixture
def small_run(tmp_path):
    """A client with a 20 kB response limit and a stored run of 50 samples x 10 agents."""
    settings = make_settings(tmp_path, max_response_bytes=LIMIT)
    run_id = store_record(RunStore(settings.db_path), synthetic_record(50, 10))
    with TestClient(create_app(settings)) as client:
        yield client, run_id


# ------------------------------------------------------------------------- response limit


def test_an_analysis_past_the_response_limit_is_413_naming_the_max_points_that_fits(small_run):
    client, run_id = small_run
    refused = client.get(f"/api/runs/{run_id}/analysis", params={"max_points": 2000})
    assert refused.status_code == 413
    detail = refused.json()["detail"]
    assert "SWARMLAB_MAX_RESPONSE_BYTES" in detail and "export?format=npz" in detail
    fit = fitting_value(detail, "max_points")
    served = client.get(f"/api/runs/{run_id}/analysis", params={"max_points": fit})
    assert served.status_code == 200 and len(served.content) <= LIMIT
    assert len(served.json()["time"]) <= fit
    too_many = client.get(f"/api/runs/{run_id}/analysis", params={"max_points": fit + 1})
    assert too_many.status_code == 413
    unasked = client.get(f"/api/runs/{run_id}/analysis")  # the default shrinks to what fits
    assert unasked.status_code == 200 and unasked.json() == served.json()


def test_metrics_past_the_response_limit_are_413_naming_the_max_points_that_fits(small_run):
    client, run_id = small_run
    refused = client.get(f"/api/runs/{run_id}/metrics")
    assert refused.status_code == 413
    detail = refused.json()["detail"]
    assert "SWARMLAB_MAX_RESPONSE_BYTES" in detail and "export?format=csv" in detail
    fit = fitting_value(detail, "max_points")
    served = client.get(f"/api/runs/{run_id}/metrics", params={"max_points": fit})
    assert served.status_code == 200 and len(served.content) <= LIMIT
    assert len(served.json()["time"]) <= fit
    one_series = client.get(f"/api/runs/{run_id}/metrics", params={"series": "order"})
    assert one_series.status_code == 200  # fewer series fit whole


def test_the_metrics_bound_holds_for_the_longest_numbers(tmp_path):
    settings = make_settings(tmp_path)
    record = synthetic_record(40, 3)
    for name in METRIC_NAMES:
        record.series[name][:] = -1.2345678901234567e-300
    record.time[:] = -1.2345678901234567e-300
    run_id = store_record(RunStore(settings.db_path), record)
    with TestClient(create_app(settings)) as client:
        body = client.get(f"/api/runs/{run_id}/metrics").content
    assert len(body) <= metrics_json_bytes(40, len(METRIC_NAMES))


def test_the_largest_fitting_value_is_found_by_bisection():
    assert largest_fitting(lambda n: 10 * n, 95, 2, 1000) == 9
    assert largest_fitting(lambda n: 10 * n, 10_000, 2, 1000) == 1000
    assert largest_fitting(lambda n: 10 * n, 19, 2, 1000) is None


# ------------------------------------------------------------------------- heavy reads


class BlockedFrames:
    """Makes every read of stored frames wait until :meth:`release` (30 s at most)."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.entered = threading.Event()
        self.released = threading.Event()
        original = StoredTrajectory.frames_of

        def frames_of(trajectory: StoredTrajectory, *args: Any) -> Any:
            self.entered.set()
            assert self.released.wait(30), "the test never released the read"
            return original(trajectory, *args)

        monkeypatch.setattr(StoredTrajectory, "frames_of", frames_of)

    def release(self) -> None:
        self.released.set()


def test_heavy_reads_past_the_bound_are_429_with_retry_after(tmp_path, monkeypatch):
    settings = make_settings(tmp_path, max_heavy_reads=1, heavy_read_bytes=0)
    run_id = store_record(RunStore(settings.db_path), synthetic_record(20, 4))
    blocked = BlockedFrames(monkeypatch)
    with TestClient(create_app(settings)) as client:
        first: dict[str, Any] = {}
        reader = threading.Thread(
            target=lambda: first.update(
                response=client.get(f"/api/runs/{run_id}/trajectory", params={"max_frames": 5})
            )
        )
        reader.start()
        try:
            assert blocked.entered.wait(30), "the first read never started"
            for path in ("analysis", "metrics", "export?format=csv"):
                busy = client.get(f"/api/runs/{run_id}/{path}")
                assert busy.status_code == 429, path
                assert int(busy.headers["Retry-After"]) >= 1
                assert "SWARMLAB_MAX_HEAVY_READS" in busy.json()["detail"]
            assert client.get(f"/api/runs/{run_id}").status_code == 200  # not a heavy read
            assert client.get("/api/health").status_code == 200
        finally:
            blocked.release()
            reader.join(30)
        assert first["response"].status_code == 200
        assert client.get(f"/api/runs/{run_id}/analysis").status_code == 200  # slot freed


def test_small_reads_take_no_slot():
    reads = HeavyReads(1, threshold=1000)
    with reads.hold(1000, "a small read"), reads.hold(1000, "another"):
        assert reads.busy == 0
    with reads.hold(1001, "a large read"):
        assert reads.busy == 1
    assert reads.busy == 0


# ------------------------------------------------------------------------- a full disk


WRITES = ("INSERT", "UPDATE", "DELETE", "COMMIT")


class DiskFull:
    """While :attr:`on`, the writes of every store's connections that ``fails(sql)`` picks
    raise SQLite's "disk I/O error" after rolling back the transaction in progress, as SQLite
    does when a COMMIT cannot write its journal. Records the threads that saw a failure."""

    def __init__(
        self, monkeypatch: pytest.MonkeyPatch, fails: Any = None, *, on: bool = False
    ) -> None:
        self.on = on
        self.fails = fails or (lambda sql: sql.lstrip().upper().startswith(WRITES))
        self.threads: list[str] = []
        original = RunStore._connect
        monkeypatch.setattr(RunStore, "_connect", lambda store: _Faulty(original(store), self))

    def hit(self, conn: sqlite3.Connection, sql: str) -> None:
        if self.on and self.fails(sql):
            if conn.in_transaction:
                conn.execute("ROLLBACK")
            self.threads.append(threading.current_thread().name)
            raise sqlite3.OperationalError("disk I/O error")


class _Faulty:
    """A connection whose ``execute`` passes through :meth:`DiskFull.hit` first."""

    def __init__(self, conn: sqlite3.Connection, fault: DiskFull) -> None:
        self._conn, self._fault = conn, fault

    def execute(self, sql: str, *args: Any) -> sqlite3.Cursor:
        self._fault.hit(self._conn, sql)
        return self._conn.execute(sql, *args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._conn, name)


def test_a_failed_commit_raises_the_write_error_not_the_rollback_s(tmp_path, monkeypatch):
    fault = DiskFull(monkeypatch, lambda sql: sql.strip() == "COMMIT")
    store = RunStore(tmp_path / "runs.sqlite3")
    run_id = new_run_id()
    store.create(NewRun(run_id, default_config(), status="running"))
    fault.on = True
    with pytest.raises(StoreWriteError) as failed:
        store.finish(run_id, RunResult.from_record(synthetic_record(5, 3)))
    message = str(failed.value)
    assert str(tmp_path / "runs.sqlite3") in message
    assert f"storing the results of run {run_id} failed with 'disk I/O error'" in message
    assert "rollback" not in message
    assert store.write_error == message and not store.check_writable()
    assert store.get(run_id)["status"] == "running" and store.series(run_id) is None
    fault.on = False
    assert store.check_writable() and store.write_error is None


@pytest.fixture
def quick_retries(monkeypatch):
    """Dispatchers try a failed store write again after 20 ms."""
    monkeypatch.setattr(server.runs, "STORE_RETRY_SECONDS", 0.02)


def test_runs_wait_out_a_full_disk_and_complete_after_it(tmp_path, monkeypatch, quick_retries):
    fault = DiskFull(monkeypatch)
    settings = make_settings(tmp_path, workers=1)
    with TestClient(create_app(settings)) as client:
        ids = [client.post("/api/runs", json=SHORT).json()["id"] for _ in range(3)]
        fault.on = True
        refused = client.post("/api/runs", json=SHORT)
        assert refused.status_code == 507
        detail = refused.json()["detail"]
        assert f"the run store {settings.db_path} cannot be written: queueing run" in detail
        assert "disk I/O error" in detail
        health = client.get("/api/health").json()
        assert health["status"] == "degraded" and "disk I/O error" in health["store_error"]
        assert wait_for(lambda: any(t.startswith("run-dispatch") for t in fault.threads), 120)
        assert wait_for(lambda: fault.threads.count("run-dispatch-0") >= 3, 30)  # retrying
        assert client.get("/api/health").json()["dispatchers_alive"] == 1
        fault.on = False
        for run_id in ids:
            assert run_status(client, run_id, ("done", "failed"))["status"] == "done"
        assert wait_for(lambda: client.get("/api/health").json()["status"] == "ok")
        health = client.get("/api/health").json()
        assert health["store_error"] is None and health["dispatchers_alive"] == 1
        assert client.post("/api/runs", json=SHORT).status_code == 202


def test_a_result_that_cannot_be_written_fails_the_run_with_the_store_s_error(
    tmp_path, monkeypatch, quick_retries
):
    results = ("INSERT INTO series", "INSERT INTO trajectories")
    DiskFull(monkeypatch, lambda sql: sql.lstrip().startswith(results), on=True)
    with TestClient(create_app(make_settings(tmp_path, workers=1))) as client:
        run_id = client.post("/api/runs", json=SHORT).json()["id"]
        run = run_status(client, run_id, ("done", "failed"))
        assert run["status"] == "failed"
        assert run["error"].startswith("the run's results could not be stored: the run store")
        assert "disk I/O error" in run["error"]
        assert client.get(f"/api/runs/{run_id}/metrics").status_code == 404
        assert client.get("/api/health").json()["status"] == "ok"  # the last write succeeded


# ------------------------------------------------------------------------- the quota


CALIBRATION_RUNS = [
    ("paper_vasarhelyi", {"swarm.nb_agents": 1, "sim.end_time": 1}),
    ("paper_vasarhelyi", {"swarm.nb_agents": 5, "sim.end_time": 1}),
    ("paper_vasarhelyi", {"swarm.nb_agents": 20, "sim.end_time": 10}),
    (
        "paper_vasarhelyi",
        {"swarm.nb_agents": 20, "sim.end_time": 10, "sim.record_trajectory": False},
    ),
    ("paper_olfati_saber", {"swarm.nb_agents": 50, "sim.end_time": 5}),
    (
        "paper_olfati_saber",
        {"swarm.nb_agents": 5, "sim.end_time": 30, "sim.record_trajectory": False},
    ),
]


@pytest.mark.parametrize(("preset", "overrides"), CALIBRATION_RUNS)
def test_the_estimate_of_a_run_s_results_bounds_them_within_twice(preset, overrides):
    config = load_config(preset, overrides)
    result = execute_run(None, "calibration", config.model_dump(mode="json"), threading.Event())
    assert result.status == "done", result.error
    estimate = estimate_result_bytes(config)
    assert result.blob_bytes <= estimate <= 2 * result.blob_bytes


def test_a_run_that_cannot_fit_the_quota_is_refused_before_it_is_computed(tmp_path):
    settings = make_settings(tmp_path, workers=1, max_store_bytes=1_000_000)
    small = load_config("paper_vasarhelyi", SHORT["overrides"])
    too_big = {
        "preset": "paper_vasarhelyi",
        "overrides": {"sim.end_time": 10, "swarm.nb_agents": 20},
    }
    room = 1_000_000 - estimate_result_bytes(small) - 10_000
    stored = store_result(RunStore(settings.db_path), default_config(), raw_result(room))
    with TestClient(create_app(settings)) as client:
        refused = client.post("/api/runs", json=too_big)
        assert refused.status_code == 507
        detail = refused.json()["detail"]
        assert f"its results take {room:,} bytes of its 1,000,000 byte quota" in detail
        needed = estimate_result_bytes(load_config(too_big["preset"], too_big["overrides"]))
        assert f"needs {needed:,} more, free {room + needed - 1_000_000:,} bytes or more" in detail
        assert f"DELETE /api/runs/{{id}}; largest: {stored}" in detail
        assert client.get("/api/runs").json()["total"] == 1  # nothing queued
        assert client.get("/api/health").json()["workers_alive"] == 0  # nothing computed
        first = client.post("/api/runs", json=SHORT)
        assert first.status_code == 202
        held = client.post("/api/runs", json=SHORT)  # the first one's room is held
        assert held.status_code == 507
        assert "more are held for the runs queued or running" in held.json()["detail"]
        run = run_status(client, first.json()["id"], ("done", "failed"))
        assert run["status"] == "done"
        assert RunStore(settings.db_path).results_bytes() <= 1_000_000


def test_a_run_larger_than_the_whole_quota_is_told_so(tmp_path):
    settings = make_settings(tmp_path, max_store_bytes=1_000_000)
    huge = {
        "preset": "paper_vasarhelyi",
        "overrides": {"sim.end_time": 600, "swarm.nb_agents": 100},
    }
    with TestClient(create_app(settings)) as client:
        refused = client.post("/api/runs", json=huge)
    assert refused.status_code == 507
    assert "more than the whole quota: shorten it, raise sim.sample_period" in refused.text


def test_the_live_metrics_past_the_response_limit_are_413_naming_the_max_points_that_fits(
    tmp_path,
):
    config = load_config("swarmlab_default", {"sim.end_time": 5, "swarm.nb_agents": 3})
    live = LiveSession(config, speed=math.inf, playing=False)
    live.step(500)  # no thread: the steps are taken at once, 51 samples
    settings = Settings(db_path=tmp_path / "runs.sqlite3", max_response_bytes=10_000)
    with TestClient(create_app(settings, live=live)) as client:
        refused = client.get("/api/live/metrics")
        assert refused.status_code == 413
        fit = fitting_value(refused.json()["detail"], "max_points")
        served = client.get("/api/live/metrics", params={"max_points": fit})
        assert served.status_code == 200 and len(served.content) <= 10_000
