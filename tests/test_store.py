"""The SQLite run store: schema version, round trips, recovery and listing."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from server.store import SCHEMA_VERSION, NewRun, RunResult, RunStore, StoreError
from sim.config import load_config
from sim.simulation import Simulation


@pytest.fixture
def store(tmp_path):
    runs = RunStore(tmp_path / "sub" / "runs.sqlite3")
    yield runs
    runs.close()


def config(**overrides):
    return load_config("open_sky", {"sim.end_time": 0.5, "swarm.nb_agents": 3, **overrides})


def test_a_new_file_gets_the_current_schema_in_wal_mode(store):
    assert store.schema_version == SCHEMA_VERSION
    conn = sqlite3.connect(store.path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()


def test_a_newer_schema_is_refused(tmp_path):
    path = tmp_path / "future.sqlite3"
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()
    with pytest.raises(StoreError, match="newer"):
        RunStore(path)


def test_reopening_keeps_data_and_version(tmp_path):
    path = tmp_path / "runs.sqlite3"
    first = RunStore(path)
    first.create(NewRun("a", config().model_dump(mode="json")))
    first.close()
    second = RunStore(path)
    assert second.get("a")["status"] == "queued" and second.schema_version == SCHEMA_VERSION
    second.close()


def test_results_round_trip_to_a_record(store):
    record = Simulation(config()).run()
    store.create(NewRun("r", record.config, preset="open_sky", overrides={"sim.end_time": 0.5}))
    store.mark_running("r")
    store.finish("r", RunResult.from_record(record))
    run = store.get("r")
    assert run["status"] == "done" and run["progress"] == 1.0 and run["steps"] == 50
    assert run["overrides"] == {"sim.end_time": 0.5}
    assert run["summary"]["order"]["mean"] == pytest.approx(record.summary()["order"]["mean"])
    back = store.load_record("r")
    np.testing.assert_array_equal(back.pos, record.pos)
    np.testing.assert_array_equal(back.series["speed_mean"], record.series["speed_mean"])
    np.testing.assert_array_equal(back.time, record.time)
    assert back.totals["agent_collision_steps"] == record.totals["agent_collision_steps"]
    assert store.delete("r") and store.series("r") is None and store.trajectory("r") is None
    with pytest.raises(KeyError):
        store.load_record("r")


def test_running_runs_are_marked_interrupted(store):
    data = config().model_dump(mode="json")
    store.create(NewRun("x", data, status="running"))
    store.create(NewRun("y", data))
    assert store.mark_interrupted("server stopped") == 1
    assert store.get("x")["status"] == "interrupted" and store.get("x")["error"] == "server stopped"
    assert store.ids_with_status("queued") == ["y"]
    assert store.counts() == {"interrupted": 1, "queued": 1}


def test_thousands_of_runs_page_newest_first(store):
    data = config().model_dump(mode="json")
    for k in range(2000):
        store.create(NewRun(f"{k:05d}", data, status="done" if k % 4 else "failed"))
    rows, total = store.list(limit=50, offset=100)
    assert total == 2000 and [r["id"] for r in rows[:2]] == ["01899", "01898"]
    rows, total = store.list(status="failed", limit=10)
    assert total == 500 and all(r["status"] == "failed" for r in rows)
    plan = " ".join(
        str(tuple(row))
        for row in store._conn().execute(
            "EXPLAIN QUERY PLAN SELECT id FROM runs WHERE status = 'done' "
            "ORDER BY created_at DESC LIMIT 10"
        )
    )
    assert "runs_by_status" in plan
