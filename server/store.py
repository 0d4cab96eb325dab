"""The run store: one SQLite file (standard library, WAL) holding every run and its results.

Tables (schema version in ``PRAGMA user_version``; ``MIGRATIONS[k]`` upgrades k -> k + 1):

- ``runs``: one row per run: status, timings, the resolved config (JSON), the preset and
  overrides it came from, the summary of each metric and the run-wide totals (JSON).
- ``series``: the metric time series of a run, one compressed npz blob (``time`` and one
  array per series of ``sim.metrics.METRIC_NAMES``).
- ``trajectories``: positions, velocities and colours, one compressed npz blob laid out as
  ``trajectory.npz`` of ``swarmlab run --out`` (the same arrays; only the zip's timestamps
  differ), so an export streams it as it is (:meth:`RunStore.open_trajectory_file`).
- ``results_size``: one row, the total size of the ``series`` and ``trajectories`` blobs
  [bytes], kept by triggers on those tables, so in the transaction of every insert, update
  and delete (the cascade of a deleted run included), whichever process writes. A blob is
  replaced by an update (an upsert): ``INSERT OR REPLACE`` would delete the old row without
  firing the delete trigger (SQLite fires it only with ``recursive_triggers``).

Each thread gets its own connection, so readers never wait for the writer (WAL); see
:class:`RunStore` for their lifetime. Listing uses indexes on creation time, status, algorithm
and preset, with limit/offset pagination.

Large trajectories are read without loading them whole: a blob is opened as a file
(``sqlite3.Connection.blobopen``) and :class:`StoredTrajectory` decompresses its frames as a
stream, keeping only the frames asked for.

Quota: with ``max_bytes``, a result that would take the series and trajectory blobs past it is
refused with :class:`StoreFull`; the check reads ``results_size``, not the blobs. Before a run
is computed, :meth:`RunStore.ensure_room` checks its :func:`result_bytes_bound` against the
room left by the stored results and by those reserved for the runs already queued or running.

Write failures: a write that SQLite cannot make (a full disk, a file past its size limit, a
read-only file) raises :class:`StoreWriteError`, naming the file and what failed; the store
keeps the last one in :attr:`RunStore.write_error` until a write succeeds again. A failed
COMMIT's rollback never hides its error (SQLite may have rolled back on its own).
"""

from __future__ import annotations

import io
import json
import logging
import math
import sqlite3
import threading
import time
import uuid
import weakref
import zipfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt

import sim
from sim.metrics import METRIC_NAMES
from sim.record import RunRecord

log = logging.getLogger(__name__)

STATUSES = ("queued", "running", "done", "failed", "cancelled", "interrupted")
"""Every status a run can have; the last four are final."""

FINAL_STATUSES = frozenset(("done", "failed", "cancelled", "interrupted"))

RESULT_TABLES = ("series", "trajectories")
"""The tables of result blobs, counted by ``results_size`` and the quota."""


def _size_triggers(table: str) -> str:
    """Triggers adding each change of ``table``'s blob sizes to ``results_size``."""
    changes = {
        "INSERT": "+ length(NEW.data)",
        "UPDATE OF data": "+ length(NEW.data) - length(OLD.data)",
        "DELETE": "- length(OLD.data)",
    }
    return "".join(
        f"CREATE TRIGGER {table}_size_{event.split()[0].lower()} AFTER {event} ON {table}\n"
        f"BEGIN UPDATE results_size SET bytes = bytes {change}; END;\n"
        for event, change in changes.items()
    )


MIGRATIONS: tuple[str, ...] = (
    """
    CREATE TABLE runs (
        id TEXT PRIMARY KEY,
        created_at REAL NOT NULL,
        started_at REAL,
        finished_at REAL,
        status TEXT NOT NULL,
        source TEXT NOT NULL DEFAULT 'rest',
        preset TEXT,
        title TEXT NOT NULL DEFAULT '',
        algorithm TEXT NOT NULL,
        dynamics TEXT NOT NULL,
        nb_agents INTEGER NOT NULL,
        end_time REAL NOT NULL,
        seed INTEGER NOT NULL,
        progress REAL NOT NULL DEFAULT 0,
        error TEXT,
        version TEXT,
        steps INTEGER,
        sim_seconds REAL,
        wall_seconds REAL,
        config TEXT NOT NULL,
        overrides TEXT NOT NULL DEFAULT '{}',
        summary TEXT,
        totals TEXT
    );
    CREATE INDEX runs_by_created ON runs (created_at DESC);
    CREATE INDEX runs_by_status ON runs (status, created_at DESC);
    CREATE INDEX runs_by_algorithm ON runs (algorithm, created_at DESC);
    CREATE INDEX runs_by_preset ON runs (preset, created_at DESC);
    CREATE TABLE series (
        run_id TEXT PRIMARY KEY REFERENCES runs (id) ON DELETE CASCADE,
        data BLOB NOT NULL
    );
    CREATE TABLE trajectories (
        run_id TEXT PRIMARY KEY REFERENCES runs (id) ON DELETE CASCADE,
        data BLOB NOT NULL
    );
    """,
    # the blobs' total, computed once from what a version-1 file holds, then kept by triggers
    """
    CREATE TABLE results_size (
        id INTEGER PRIMARY KEY CHECK (id = 1),
        bytes INTEGER NOT NULL
    );
    INSERT INTO results_size (id, bytes) VALUES (1,
        (SELECT COALESCE(SUM(length(data)), 0) FROM series)
        + (SELECT COALESCE(SUM(length(data)), 0) FROM trajectories));
    """
    + "".join(_size_triggers(table) for table in RESULT_TABLES),
)
"""Schema scripts; the database's ``user_version`` counts those already applied."""

SCHEMA_VERSION = len(MIGRATIONS)

LIST_COLUMNS = (
    "id, created_at, started_at, finished_at, status, source, preset, title, algorithm, "
    "dynamics, nb_agents, end_time, seed, progress, error, wall_seconds, sim_seconds, overrides"
)


READ_BUFFER_BYTES = 1 << 20
"""Buffer of a blob opened as a file, and chunk of a streamed export [bytes]."""

LARGEST_LISTED = 3
"""Runs named, largest first, in the message of :class:`StoreFull`."""

NPZ_MEMBER_BYTES = 256
"""Bound on what one array adds to a compressed npz beside its data: its zip entries (local
and central, zip64 fields, names up to 40 characters) and its .npy header [bytes]."""

DEFLATE_EXPANSION = 1.001
"""Bound on deflate's output over its input for data that does not compress (stored blocks
of 64 KiB cost 5 bytes each)."""


class StoreError(RuntimeError):
    """The database cannot be used (for instance, its schema is newer than this code)."""


class StoreWriteError(StoreError):
    """The store's file cannot be written: its disk is full, it is past a file size limit, it
    is read-only... The message names the file, what failed and SQLite's error."""

    def __init__(self, path: Path, action: str, cause: sqlite3.Error) -> None:
        self.path, self.action, self.cause = path, action, cause
        super().__init__(
            f"the run store {path} cannot be written: {action} failed with '{cause}' (is its "
            "disk full, or the file past a size limit?); runs wait and go on once it can be "
            "written again"
        )


WRITE_FAILURES = ("SQLITE_IOERR", "SQLITE_FULL", "SQLITE_READONLY", "SQLITE_CANTOPEN")
"""SQLite error codes (``sqlite_errorname``, prefixes) of a file that cannot be written."""

WRITE_FAILURE_MESSAGES = (
    "disk i/o error",
    "database or disk is full",
    "readonly database",
    "unable to open database file",
)
"""The messages of the same errors (when the error carries no code)."""


def is_write_failure(err: BaseException) -> bool:
    """Whether ``err`` says the database file cannot be written (not a busy lock, not a bug)."""
    if not isinstance(err, sqlite3.OperationalError):
        return False
    name = getattr(err, "sqlite_errorname", None) or ""
    return name.startswith(WRITE_FAILURES) or any(
        message in str(err).lower() for message in WRITE_FAILURE_MESSAGES
    )


@contextmanager
def transaction(conn: sqlite3.Connection) -> Iterator[None]:
    """``BEGIN IMMEDIATE`` ... ``COMMIT``, rolled back on an error, which is re-raised as it
    was: SQLite may have rolled back already (a failed COMMIT on a full disk), and a rollback
    that fails is only noted on the error."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield
        conn.execute("COMMIT")
    except BaseException as err:
        if conn.in_transaction:
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error as rollback_error:
                err.add_note(f"the rollback failed too: {rollback_error}")
        raise


class StoreFull(RuntimeError):
    """A result would take the store's results past its quota.

    The message gives the quota, the current size, the size asked for and the largest runs to
    delete.
    """

    def __init__(
        self,
        used: int,
        needed: int,
        quota: int,
        largest: list[str],
        *,
        reserved: int = 0,
        what: str = "this",
    ) -> None:
        self.used, self.needed, self.quota, self.reserved = used, needed, quota, reserved
        self.to_free = used + reserved + needed - quota
        """Bytes of results to delete before this fits [bytes]."""
        held = f", {reserved:,} more are held for the runs queued or running," if reserved else ""
        if needed > quota:
            fix = (
                "more than the whole quota: shorten it, raise sim.sample_period or set "
                "sim.record_trajectory false"
            )
        else:
            fix = f"free {self.to_free:,} bytes or more"
        super().__init__(
            f"the run store is full: its results take {used:,} bytes of its {quota:,} byte "
            f"quota (SWARMLAB_MAX_STORE_BYTES){held} and {what} needs {needed:,} more, {fix}; "
            f"delete runs with DELETE /api/runs/{{id}}; largest: {', '.join(largest) or 'none'}"
        )


@dataclass
class RunResult:
    """What a finished run leaves in the store (produced in the worker process).

    ``series_blob`` and ``trajectory_blob`` are compressed npz files (see the module docstring).
    """

    status: str
    error: str | None
    steps: int
    sim_seconds: float
    wall_seconds: float
    version: str
    summary: dict[str, dict[str, float | None]]
    totals: dict[str, float | None]
    series_blob: bytes | None = None
    trajectory_blob: bytes | None = None

    @classmethod
    def failure(cls, error: str) -> RunResult:
        """A run that failed before producing any sample."""
        return cls("failed", error, 0, 0.0, 0.0, sim.__version__, {}, {})

    @classmethod
    def from_record(
        cls, record: RunRecord, *, status: str | None = None, error: str | None = None
    ) -> RunResult:
        """Pack a :class:`RunRecord` (``status`` defaults to the record's)."""
        return cls(
            status=status or record.status,
            error=error,
            steps=record.steps,
            sim_seconds=record.sim_seconds,
            wall_seconds=record.wall_seconds,
            version=record.version,
            summary={name: _finite_dict(row) for name, row in record.summary().items()},
            totals=_finite_dict(record.totals),
            series_blob=_npz(time=record.time, **record.series),
            trajectory_blob=_npz(
                time=record.time, pos=record.pos, vel=record.vel, colours=record.colours
            ),
        )

    @property
    def blob_bytes(self) -> int:
        """Size of the series and trajectory blobs [bytes]."""
        return sum(len(blob) for blob in (self.series_blob, self.trajectory_blob) if blob)


@dataclass
class NewRun:
    """A run about to be queued."""

    id: str
    config: dict[str, Any]
    preset: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    source: str = "rest"
    status: str = "queued"


class BlobFile(io.RawIOBase):
    """One stored blob as a read-only, seekable file, on a connection of its own holding a read
    snapshot (WAL): the blob stays readable while other threads write or delete the run.

    Closing the file closes the connection. It may be read from any thread, one at a time; the
    store may close it from another (:meth:`RunStore.close`), and a read after that is a
    ValueError.
    """

    def __init__(self, conn: sqlite3.Connection, blob: sqlite3.Blob) -> None:
        super().__init__()
        self._conn = conn
        self._blob = blob
        self._lock = threading.Lock()  # closing a blob while it is read is a use after free
        self.size = len(blob)
        """Length of the blob [bytes]."""

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        with self._open_blob() as blob:
            data = blob.read(len(buffer))
        buffer[: len(data)] = data
        return len(data)

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        with self._open_blob() as blob:
            blob.seek(offset, whence)
            return blob.tell()

    def tell(self) -> int:
        with self._open_blob() as blob:
            return blob.tell()

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self._blob.close()
                self._conn.close()
            super().close()

    @contextmanager
    def _open_blob(self) -> Iterator[sqlite3.Blob]:
        """The blob, held against a close from another thread; ValueError once closed."""
        with self._lock:
            if self.closed:
                raise ValueError("I/O operation on a closed blob file")
            yield self._blob


class StoredTrajectory:
    """A stored trajectory npz read lazily: ``time`` and ``colours`` whole, frames of ``pos``
    and ``vel`` on demand (:meth:`frames_of`). A context manager; closing closes the blob.

    Attributes:
        time: (T,) sample times [s]; ``time[:frames]`` are those of the recorded frames.
        colours: (N,) colour index of each agent.
        frames: number of recorded frames (0 when trajectories were off).
        agents: number of agents N.
    """

    def __init__(self, file: BlobFile) -> None:
        self._file = file
        self._zip = zipfile.ZipFile(io.BufferedReader(file, READ_BUFFER_BYTES))
        self.time = self._whole("time")
        self.colours = self._whole("colours")
        with self._zip.open("pos.npy") as member:
            shape = _npy_header(member)[0]
        self.frames, self.agents = int(shape[0]), int(shape[1])

    def _whole(self, name: str) -> npt.NDArray[Any]:
        with self._zip.open(f"{name}.npy") as member:
            return np.lib.format.read_array(member)

    def frames_of(self, name: str, index: npt.NDArray[np.intp]) -> npt.NDArray[Any]:
        """Frames ``index`` (ascending) of ``pos`` or ``vel``: (len(index), N, 3).

        The member is decompressed once, front to back, one frame [N x 3 x 8 bytes] in memory
        at a time beside the result.
        """
        with self._zip.open(f"{name}.npy") as member:
            shape, fortran_order, dtype = _npy_header(member)
            if fortran_order:  # not written by this store: load it whole
                member.seek(0)
                return np.lib.format.read_array(member)[index]
            start = member.tell()
            frame_shape = tuple(shape[1:])
            frame_bytes = dtype.itemsize * math.prod(frame_shape)
            out = np.empty((len(index), *frame_shape), dtype)
            for k, frame in enumerate(index):
                member.seek(start + int(frame) * frame_bytes)
                out[k] = np.frombuffer(member.read(frame_bytes), dtype).reshape(frame_shape)
            return out

    def close(self) -> None:
        """Close the zip and the blob."""
        self._zip.close()
        self._file.close()

    def __enter__(self) -> StoredTrajectory:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class _ThreadConnection:
    """One thread's connection, closed by whichever comes first: :meth:`close`, or the holder
    being collected (its thread ended, dropping its thread-local data, or the store went)."""

    __slots__ = ("__weakref__", "close", "conn")

    def __init__(self, conn: sqlite3.Connection) -> None:
        self.conn = conn
        self.close = weakref.finalize(self, conn.close)  # runs once, however it is reached


class RunStore:
    """Runs in one SQLite file; safe to use from many threads.

    Connections: each thread opens its own on first use (thread-local), and each open
    trajectory file (:meth:`open_trajectory_file`) one more. Their lifetime is bounded:

    - a thread's connection is closed when the thread ends: its thread-local holder is then
      collected and a finalizer closes it, so the threads of a pool that come and go leave no
      connection behind (a store dropped unclosed closes its connections the same way);
    - :meth:`close` closes every connection still open, those of live threads and of open
      trajectory files too; the store tracks them weakly, so the ended threads' drop out.
      Call it once the threads using the store are done with it.

    A closed store refuses further use with :class:`StoreError` (it never reopens).

    Args:
        path: the database file (created with its folder if missing).
        max_bytes: quota of the results (series and trajectory blobs) [bytes]; None: none.
    """

    def __init__(self, path: Path | str, *, max_bytes: int | None = None) -> None:
        self.path = Path(path)
        self.max_bytes = max_bytes
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._open: weakref.WeakSet[_ThreadConnection | BlobFile] = weakref.WeakSet()
        self._lock = threading.Lock()  # guards _open and _closed
        self._closed = False
        self._write_error: str | None = None
        try:
            self._migrate()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ connections

    def _connect(self) -> sqlite3.Connection:
        conn = sqlite3.connect(
            self.path, timeout=30.0, isolation_level=None, check_same_thread=False
        )
        conn.row_factory = sqlite3.Row
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute("PRAGMA synchronous = NORMAL")
        return conn

    def _conn(self) -> sqlite3.Connection:
        """This thread's connection (opened on first use); StoreError once closed."""
        self._refuse_if_closed()
        holder = getattr(self._local, "holder", None)
        if holder is None:
            holder = _ThreadConnection(self._connect())
            self._track(holder)
            self._local.holder = holder
        return holder.conn

    def _track(self, owner: _ThreadConnection | BlobFile) -> None:
        """Register the owner of a new connection for :meth:`close`; if the store closed
        meanwhile, close it and raise StoreError."""
        with self._lock:
            if not self._closed:
                self._open.add(owner)
                return
        owner.close()
        self._refuse_if_closed()

    def _refuse_if_closed(self) -> None:
        if self._closed:
            raise StoreError(f"{self.path}: the run store is closed")

    @property
    def open_connections(self) -> int:
        """Number of connections open now (threads' and trajectory files')."""
        with self._lock:
            return len(self._open)

    def close(self) -> None:
        """Close every connection; the store refuses any use afterwards. Idempotent."""
        with self._lock:
            self._closed = True
            owners = list(self._open)
            self._open.clear()
        for owner in owners:
            owner.close()

    def _migrate(self) -> None:
        conn = self._conn()
        conn.execute("PRAGMA journal_mode = WAL")
        if self._checked_version(conn) == SCHEMA_VERSION:
            return
        with transaction(conn):  # immediate: one process migrates; the others find it done
            for version in range(self._checked_version(conn) + 1, SCHEMA_VERSION + 1):
                for statement in _statements(MIGRATIONS[version - 1]):
                    conn.execute(statement)
                conn.execute(f"PRAGMA user_version = {version}")

    def _checked_version(self, conn: sqlite3.Connection) -> int:
        """The file's schema version; StoreError when it is newer than this code's."""
        current = int(conn.execute("PRAGMA user_version").fetchone()[0])
        if current > SCHEMA_VERSION:
            raise StoreError(
                f"{self.path}: schema version {current} is newer than this version of "
                f"swarmlab supports ({SCHEMA_VERSION}); upgrade swarmlab"
            )
        return current

    @property
    def schema_version(self) -> int:
        """The schema version of the open database."""
        return int(self._conn().execute("PRAGMA user_version").fetchone()[0])

    # ------------------------------------------------------------------ writing

    @property
    def write_error(self) -> str | None:
        """The message of the last :class:`StoreWriteError` (None once a write succeeded
        since)."""
        return self._write_error

    @contextmanager
    def _writing(self, action: str) -> Iterator[sqlite3.Connection]:
        """This thread's connection for a write described by ``action`` ("queueing run x"):
        a failure to write the file becomes :class:`StoreWriteError` and is kept in
        :attr:`write_error`; a success clears it."""
        try:
            yield self._conn()
        except sqlite3.OperationalError as err:
            if not is_write_failure(err):
                raise
            failure = StoreWriteError(self.path, action, err)
            self._write_error = str(failure)
            log.error("store write failed", extra={"path": str(self.path), "action": action})
            raise failure from err
        self._write_error = None

    def check_writable(self) -> bool:
        """Write the quota's row unchanged (one page) to learn whether the file takes writes
        again; clears :attr:`write_error` when it does."""
        try:
            with self._writing("a test write"), transaction(self._conn()):
                self._conn().execute("UPDATE results_size SET bytes = bytes")
        except StoreWriteError:
            return False
        return True

    def create(self, run: NewRun) -> None:
        """Insert a new run (status ``queued`` unless given)."""
        cfg = run.config
        row = (
            run.id,
            time.time(),
            run.status,
            run.source,
            run.preset,
            cfg.get("title", ""),
            cfg["swarm"]["algorithm"],
            cfg["swarm"]["dynamics"],
            cfg["swarm"]["nb_agents"],
            cfg["sim"]["end_time"],
            cfg["sim"]["seed"],
            json.dumps(cfg),
            json.dumps(run.overrides),
        )
        with self._writing(f"queueing run {run.id}") as conn:
            conn.execute(
                "INSERT INTO runs (id, created_at, status, source, preset, title, algorithm, "
                "dynamics, nb_agents, end_time, seed, config, overrides) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                row,
            )

    def mark_running(self, run_id: str) -> None:
        """A worker took the run."""
        with self._writing(f"starting run {run_id}") as conn:
            conn.execute(
                "UPDATE runs SET status = 'running', started_at = ? WHERE id = ?",
                (time.time(), run_id),
            )

    def set_status(self, run_id: str, status: str, error: str | None = None) -> None:
        """Set a status (and reason); final statuses also set the finish time."""
        finished = time.time() if status in FINAL_STATUSES else None
        with self._writing(f"setting run {run_id} {status}") as conn:
            conn.execute(
                "UPDATE runs SET status = ?, error = ?, finished_at = COALESCE(?, finished_at) "
                "WHERE id = ?",
                (status, error, finished, run_id),
            )

    def finish(self, run_id: str, result: RunResult) -> None:
        """Store the results of a run and its final status, atomically.

        Raises :class:`StoreFull` (and stores nothing) when the result's blobs would take the
        store past its quota, :class:`StoreWriteError` (storing nothing) when the file cannot
        be written.
        """
        with self._writing(f"storing the results of run {run_id}") as conn, transaction(conn):
            if result.blob_bytes:
                self._check_quota(conn, result.blob_bytes, replacing=run_id)
            conn.execute(
                "UPDATE runs SET status = ?, error = ?, finished_at = ?, "
                "progress = COALESCE(?, progress), "
                "version = ?, steps = ?, sim_seconds = ?, wall_seconds = ?, summary = ?, "
                "totals = ? WHERE id = ?",
                (
                    result.status,
                    result.error,
                    time.time(),
                    1.0 if result.status == "done" else None,
                    result.version,
                    result.steps,
                    result.sim_seconds,
                    result.wall_seconds,
                    json.dumps(result.summary),
                    json.dumps(result.totals),
                    run_id,
                ),
            )
            for table, blob in zip(
                RESULT_TABLES, (result.series_blob, result.trajectory_blob), strict=True
            ):
                if blob is not None:  # an upsert: an update fires the size trigger, see above
                    conn.execute(
                        f"INSERT INTO {table} (run_id, data) VALUES (?, ?) "
                        "ON CONFLICT (run_id) DO UPDATE SET data = excluded.data",
                        (run_id, blob),
                    )

    def ensure_room(self, needed: int = 1, *, reserved: int = 0, what: str = "this") -> None:
        """Raise :class:`StoreFull` unless ``needed`` more bytes of results fit in the quota
        beside those stored and ``reserved`` more [bytes]; ``what`` needs them (the message's
        subject)."""
        self._check_quota(self._conn(), needed, reserved=reserved, what=what)

    def _check_quota(
        self,
        conn: sqlite3.Connection,
        needed: int,
        *,
        replacing: str | None = None,
        reserved: int = 0,
        what: str = "this",
    ) -> None:
        """Raise :class:`StoreFull` if ``needed`` bytes more (the blobs of run ``replacing``
        not counted, ``reserved`` bytes counted) pass the quota."""
        if self.max_bytes is None:
            return
        used = self.results_bytes(conn, excluding=replacing)
        if used + reserved + needed > self.max_bytes:
            largest = self.largest_runs(conn)
            raise StoreFull(used, needed, self.max_bytes, largest, reserved=reserved, what=what)

    def results_bytes(
        self, conn: sqlite3.Connection | None = None, *, excluding: str | None = None
    ) -> int:
        """Total size of the stored series and trajectory blobs [bytes], without run
        ``excluding``'s: the ``results_size`` row, less one run's blobs, found by key."""
        conn = conn or self._conn()
        total = int(conn.execute("SELECT bytes FROM results_size").fetchone()[0])
        return total - (_run_bytes(conn, excluding) if excluding is not None else 0)

    def largest_runs(
        self, conn: sqlite3.Connection | None = None, limit: int = LARGEST_LISTED
    ) -> list[str]:
        """Ids of the ``limit`` runs with the largest results, largest first."""
        rows = (
            (conn or self._conn())
            .execute(
                "SELECT run_id FROM (SELECT run_id, length(data) AS size FROM series "
                "UNION ALL SELECT run_id, length(data) FROM trajectories) "
                "GROUP BY run_id ORDER BY SUM(size) DESC LIMIT ?",
                (limit,),
            )
            .fetchall()
        )
        return [row[0] for row in rows]

    def delete(self, run_id: str) -> bool:
        """Delete a run and its results; False if there was none."""
        with self._writing(f"deleting run {run_id}") as conn:
            cursor = conn.execute("DELETE FROM runs WHERE id = ?", (run_id,))
        return cursor.rowcount > 0

    def mark_interrupted(self, reason: str) -> int:
        """Mark every ``running`` run ``interrupted`` (at start-up); return how many."""
        with self._writing("marking the running runs interrupted") as conn:
            cursor = conn.execute(
                "UPDATE runs SET status = 'interrupted', error = ?, finished_at = ? "
                "WHERE status = 'running'",
                (reason, time.time()),
            )
        return cursor.rowcount

    # ------------------------------------------------------------------ reading

    def get(self, run_id: str) -> dict[str, Any] | None:
        """Every column of one run (JSON columns decoded), or None."""
        row = self._conn().execute("SELECT * FROM runs WHERE id = ?", (run_id,)).fetchone()
        if row is None:
            return None
        run = dict(row)
        for key in ("config", "overrides", "summary", "totals"):
            run[key] = json.loads(run[key]) if run[key] is not None else None
        return run

    def list(
        self,
        *,
        status: str | None = None,
        algorithm: str | None = None,
        preset: str | None = None,
        limit: int = 50,
        offset: int = 0,
    ) -> tuple[list[dict[str, Any]], int]:
        """One page of runs, newest first, and the number of runs matching the filters."""
        clauses, params = [], []
        for column, value in (("status", status), ("algorithm", algorithm), ("preset", preset)):
            if value is not None:
                clauses.append(f"{column} = ?")
                params.append(value)
        where = f"WHERE {' AND '.join(clauses)}" if clauses else ""
        conn = self._conn()
        total = conn.execute(f"SELECT COUNT(*) FROM runs {where}", params).fetchone()[0]
        rows = conn.execute(
            f"SELECT {LIST_COLUMNS} FROM runs {where} "
            "ORDER BY created_at DESC, rowid DESC LIMIT ? OFFSET ?",
            [*params, limit, offset],
        ).fetchall()
        runs = [dict(row) for row in rows]
        for run in runs:
            run["overrides"] = json.loads(run["overrides"] or "{}")
        return runs, int(total)

    def ids_with_status(self, status: str) -> list[str]:
        """Ids of the runs with ``status``, oldest first."""
        rows = (
            self._conn()
            .execute("SELECT id FROM runs WHERE status = ? ORDER BY created_at, rowid", (status,))
            .fetchall()
        )
        return [row[0] for row in rows]

    def counts(self) -> dict[str, int]:
        """Number of runs per status."""
        rows = self._conn().execute("SELECT status, COUNT(*) FROM runs GROUP BY status")
        return {status: int(n) for status, n in rows}

    def series(self, run_id: str) -> dict[str, npt.NDArray[np.float64]] | None:
        """``time`` and every metric series of a run, or None when it has no results yet."""
        return self._blob("series", run_id)

    def trajectory(self, run_id: str) -> dict[str, npt.NDArray[Any]] | None:
        """``time``, ``pos`` (T, N, 3), ``vel`` (T, N, 3) and ``colours`` (N,), or None."""
        return self._blob("trajectories", run_id)

    def open_trajectory_file(self, run_id: str) -> BlobFile | None:
        """The stored trajectory npz of a run as a file (close it; :meth:`close` does too),
        or None."""
        self._refuse_if_closed()
        conn = self._connect()
        try:
            conn.execute("BEGIN")  # one read snapshot for the look-up and every read
            row = conn.execute(
                "SELECT rowid FROM trajectories WHERE run_id = ?", (run_id,)
            ).fetchone()
            if row is None:
                conn.close()
                return None
            file = BlobFile(conn, conn.blobopen("trajectories", "data", row[0], readonly=True))
        except BaseException:
            conn.close()
            raise
        self._track(file)
        return file

    def open_trajectory(self, run_id: str) -> StoredTrajectory | None:
        """The stored trajectory of a run, read lazily (close it), or None."""
        file = self.open_trajectory_file(run_id)
        if file is None:
            return None
        try:
            return StoredTrajectory(file)
        except BaseException:
            file.close()
            raise

    def _blob(self, table: str, run_id: str) -> dict[str, npt.NDArray[Any]] | None:
        row = (
            self._conn().execute(f"SELECT data FROM {table} WHERE run_id = ?", (run_id,)).fetchone()
        )
        if row is None:
            return None
        with np.load(io.BytesIO(row[0])) as data:
            return {name: data[name] for name in data.files}

    def load_record(self, run_id: str, *, with_trajectory: bool = True) -> RunRecord:
        """The run rebuilt as a :class:`RunRecord`; KeyError when it has no results.

        ``with_trajectory=False`` leaves ``pos`` and ``vel`` empty, (0, N, 3), and reads none
        of their frames.
        """
        run = self.get(run_id)
        series = self.series(run_id)
        trajectory = self.trajectory(run_id) if with_trajectory else self._no_frames(run_id)
        if run is None or series is None or trajectory is None:
            raise KeyError(f"no run {run_id!r} with results")
        time_ = series.pop("time")
        totals = {k: (math.nan if v is None else v) for k, v in (run["totals"] or {}).items()}
        return RunRecord(
            config=run["config"],
            time=time_,
            series=series,
            pos=trajectory["pos"],
            vel=trajectory["vel"],
            colours=trajectory["colours"],
            totals=totals,
            status=run["status"],
            steps=run["steps"] or 0,
            wall_seconds=run["wall_seconds"] or 0.0,
            version=run["version"] or "",
        )

    def _no_frames(self, run_id: str) -> dict[str, npt.NDArray[Any]] | None:
        """A run's colours with empty ``pos`` and ``vel`` (0, N, 3), or None."""
        trajectory = self.open_trajectory(run_id)
        if trajectory is None:
            return None
        with trajectory:
            empty = np.zeros((0, trajectory.agents, 3))
            return {"colours": trajectory.colours, "pos": empty, "vel": empty.copy()}

    def save_record(self, record: RunRecord, *, source: str = "live") -> str:
        """Store a record made outside the run manager (the live simulation) as a ``done``
        run; return its id. Raises :class:`StoreFull` past the quota and
        :class:`StoreWriteError` when the file cannot be written, storing nothing (a row left
        when even its deletion fails is marked interrupted at the next start)."""
        run_id = new_run_id()
        result = RunResult.from_record(record, status="done")
        self.create(NewRun(run_id, record.config, source=source, status="running"))
        try:
            self.finish(run_id, result)
        except (StoreFull, StoreWriteError):
            with suppress(StoreWriteError):
                self.delete(run_id)
            raise
        return run_id


def _run_bytes(conn: sqlite3.Connection, run_id: str) -> int:
    """Size of one run's series and trajectory blobs [bytes], looked up by key."""
    row = conn.execute(
        "SELECT (SELECT COALESCE(SUM(length(data)), 0) FROM series WHERE run_id = ?1) "
        "+ (SELECT COALESCE(SUM(length(data)), 0) FROM trajectories WHERE run_id = ?1)",
        (run_id,),
    ).fetchone()
    return int(row[0])


def _statements(script: str) -> Iterator[str]:
    """The statements of an SQL script, one by one (a trigger's body stays whole), to run
    them inside a transaction: ``executescript`` would commit it first."""
    pending = ""
    for line in script.splitlines(keepends=True):
        pending += line
        if sqlite3.complete_statement(pending):
            yield pending.strip()
            pending = ""
    if pending.strip():
        raise ValueError(f"incomplete SQL statement: {pending.strip()!r}")


def npz_bytes_bound(*member_bytes: int) -> int:
    """Upper bound on a compressed npz of arrays of ``member_bytes`` raw bytes each [bytes],
    whatever their values (data that does not compress, plus each member's headers)."""
    return sum(NPZ_MEMBER_BYTES + math.ceil(size * DEFLATE_EXPANSION) for size in member_bytes)


def result_bytes_bound(samples: int, agents: int, frames: int) -> int:
    """Upper bound on the blobs a run leaves in the store [bytes], from its shape: ``samples``
    of ``time`` and of every metric series, and a trajectory of ``frames`` (0 when not kept)
    of ``agents`` positions and velocities, with their colours (float64 and int64 values)."""
    series = npz_bytes_bound(*[8 * samples] * (1 + len(METRIC_NAMES)))
    frame = 8 * 3 * agents
    trajectory = npz_bytes_bound(8 * samples, frame * frames, frame * frames, 8 * agents)
    return series + trajectory


def new_run_id() -> str:
    """A fresh run id (32 hex digits)."""
    return uuid.uuid4().hex


def _npy_header(stream: Any) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    """Read the header of a .npy stream: shape, Fortran order, dtype; the stream is left at
    the first byte of data."""
    major, _ = np.lib.format.read_magic(stream)
    if major == 1:
        return np.lib.format.read_array_header_1_0(stream)
    return np.lib.format.read_array_header_2_0(stream)


def _npz(**arrays: npt.NDArray[Any]) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def _finite_dict(values: Mapping[str, float]) -> dict[str, float | None]:
    return {k: (float(v) if math.isfinite(v) else None) for k, v in values.items()}
