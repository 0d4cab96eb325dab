"""The SQLite run store: schema version, round trips, recovery, listing, the lifetime of its
connections and the stored results' byte total."""

from __future__ import annotations

import os
import sqlite3
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from server.store import (
    MIGRATIONS,
    SCHEMA_VERSION,
    NewRun,
    RunResult,
    RunStore,
    StoreError,
)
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


def test_a_newer_schema_is_refused_leaving_no_connection(tmp_path):
    path = tmp_path / "future.sqlite3"
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    conn.close()
    with pytest.raises(StoreError, match="newer"):
        RunStore(path)
    assert files_open_on(path) == []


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


# ------------------------------------------------------------------ connections


def files_open_on(path: Path) -> list[str]:
    """The files of this process open on the database ``path`` (with its -wal and -shm)."""
    fds = Path("/proc/self/fd")
    if not fds.is_dir():
        pytest.skip("needs /proc/self/fd")
    found = []
    for fd in fds.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile (the listing's own descriptor)
            continue
        if target.startswith(str(path.resolve())):
            found.append(target)
    return found


def is_closed(conn: sqlite3.Connection) -> bool:
    try:
        conn.execute("SELECT 1")
    except sqlite3.ProgrammingError:
        return True
    return False


def stored_run(store: RunStore) -> str:
    record = Simulation(config()).run()
    return store.save_record(record)


def test_close_closes_every_connection_the_store_opened(store):
    run_id = stored_run(store)
    conns = [store._conn()]
    finished = threading.Thread(target=lambda: conns.append(store._conn()))
    finished.start()
    finished.join()
    with ThreadPoolExecutor(3) as pool:  # live threads, each with its connection
        conns += pool.map(lambda _: store._conn(), range(3))
        file = store.open_trajectory_file(run_id)
        assert file is not None and files_open_on(store.path)
        store.close()
        assert store.open_connections == 0
        assert all(is_closed(conn) for conn in [*conns, file._conn])
        assert files_open_on(store.path) == []
        with pytest.raises(ValueError, match="closed"):
            file.read(10)
        with pytest.raises(StoreError, match="closed"):
            pool.submit(store.counts).result()
    with pytest.raises(StoreError, match="the run store is closed"):
        store.get(run_id)
    with pytest.raises(StoreError, match="closed"):
        store.open_trajectory_file(run_id)
    store.close()  # again: nothing to do


def test_a_thread_connection_does_not_outlive_close(store):
    opened, resume = threading.Event(), threading.Event()
    seen: list[object] = []

    def hold() -> None:
        seen.append(store._conn())
        opened.set()
        resume.wait()
        try:
            store.counts()
        except StoreError as err:
            seen.append(err)

    thread = threading.Thread(target=hold)
    thread.start()
    assert opened.wait(30)
    store.close()
    assert is_closed(seen[0])  # while its thread still runs
    resume.set()
    thread.join()
    assert isinstance(seen[1], StoreError)  # and it is not reopened


def test_a_thread_connection_is_closed_when_its_thread_ends(store):
    def use() -> sqlite3.Connection:
        store.counts()
        return store._conn()

    def in_a_thread() -> sqlite3.Connection:
        with ThreadPoolExecutor(1) as pool:
            return pool.submit(use).result()  # leaving the block joins the thread

    assert store.open_connections == 1  # this thread's, opened to migrate
    assert is_closed(in_a_thread()) and store.open_connections == 1
    after_one = len(files_open_on(store.path))
    assert all(is_closed(in_a_thread()) for _ in range(20))
    assert store.open_connections == 1 and len(files_open_on(store.path)) <= after_one


# ------------------------------------------------------------------ byte total


def blob_sum(path: Path) -> int:
    """The stored blobs' total as SQL sums it, on a connection of its own."""
    conn = sqlite3.connect(path)
    try:
        return conn.execute(
            "SELECT (SELECT COALESCE(SUM(length(data)), 0) FROM series) "
            "+ (SELECT COALESCE(SUM(length(data)), 0) FROM trajectories)"
        ).fetchone()[0]
    finally:
        conn.close()


def blobs(series: int | None, trajectory: int | None) -> RunResult:
    """A done result with blobs of these sizes (None: no blob)."""
    result = RunResult.failure("")
    result.status = "done"
    result.series_blob = None if series is None else os.urandom(series)
    result.trajectory_blob = None if trajectory is None else os.urandom(trajectory)
    return result


def test_the_byte_total_follows_inserts_replacements_and_deletes(store):
    data = config().model_dump(mode="json")
    for run_id in "abc":
        store.create(NewRun(run_id, data, status="running"))
    other = RunStore(store.path)  # a second writer of the file, as another process is
    steps = [
        lambda: store.finish("a", blobs(100, 2_000)),
        lambda: store.finish("b", blobs(50, None)),
        lambda: store.finish("a", blobs(300, 10)),  # replaces both
        lambda: store.finish("b", blobs(None, 700)),  # keeps its series
        lambda: other.finish("c", blobs(1, 1)),
        lambda: store.delete("a"),  # the cascade deletes its blobs
        lambda: other.delete("nope"),
        lambda: store._conn().execute("DELETE FROM trajectories WHERE run_id = 'b'"),
        lambda: stored_run(other),
    ]
    for k, step in enumerate(steps):
        step()
        total = blob_sum(store.path)
        assert store.results_bytes() == other.results_bytes() == total, f"after step {k}"
    assert store.results_bytes(excluding="b") == total - 50
    assert store.results_bytes(excluding="nope") == total
    other.close()


def test_the_quota_check_reads_the_total_not_the_blobs(tmp_path):
    store = RunStore(tmp_path / "runs.sqlite3", max_bytes=10**9)
    stored_run(store)
    tables: set[str] = set()

    def note(action: int, table: str | None, *_: object) -> int:
        if action == sqlite3.SQLITE_READ and table:
            tables.add(table)
        return sqlite3.SQLITE_OK

    store._conn().set_authorizer(note)
    store.ensure_room()
    assert tables == {"results_size"}
    store.close()


def old_database(path: Path, sizes: dict[str, tuple[int, int]]) -> int:
    """A file of schema version 1 (before the byte total) holding runs with blobs of these
    (series, trajectory) sizes; returns their total."""
    conn = sqlite3.connect(path, isolation_level=None)
    conn.execute("PRAGMA journal_mode = WAL")  # as that version left its files
    conn.executescript(MIGRATIONS[0])
    conn.execute("PRAGMA user_version = 1")
    for run_id, (series, trajectory) in sizes.items():
        conn.execute(
            "INSERT INTO runs (id, created_at, status, algorithm, dynamics, nb_agents, "
            "end_time, seed, config) VALUES (?, 0, 'done', 'vasarhelyi', 'point_mass', 3, 1, "
            "0, '{}')",
            (run_id,),
        )
        conn.execute("INSERT INTO series VALUES (?, ?)", (run_id, os.urandom(series)))
        conn.execute("INSERT INTO trajectories VALUES (?, ?)", (run_id, os.urandom(trajectory)))
    conn.close()
    return sum(sum(pair) for pair in sizes.values())


def test_an_old_database_gets_its_byte_total_on_open(tmp_path):
    path = tmp_path / "old.sqlite3"
    total = old_database(path, {"a": (100, 1_000), "b": (20, 300)})
    store = RunStore(path)
    assert store.schema_version == SCHEMA_VERSION
    assert store.results_bytes() == total == blob_sum(path)
    store.delete("a")
    store.close()
    again = RunStore(path)  # reopening keeps the counter, and it is still exact
    assert again.results_bytes() == 320 == blob_sum(path)
    again.close()


def test_stores_opening_an_old_database_at_once_migrate_it_once(tmp_path):
    path = tmp_path / "old.sqlite3"
    total = old_database(path, {"a": (10, 20), "b": (30, 40)})
    start = threading.Barrier(4)

    def open_store(_: int) -> RunStore:
        start.wait()
        return RunStore(path)

    with ThreadPoolExecutor(4) as pool:
        stores = list(pool.map(open_store, range(4)))
    assert [s.results_bytes() for s in stores] == [total] * 4 == [blob_sum(path)] * 4
    for opened in stores:
        opened.close()
