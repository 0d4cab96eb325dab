"""Writing a run record to a folder: config.json, metrics.csv, trajectory.npz.

- ``config.json``: the fully resolved configuration, with ``seed``, ``version``, ``status``,
  ``steps``, ``wall_seconds`` and run-wide ``totals`` beside it.
- ``metrics.csv``: one row per sample; ``time`` [s] first, then one column per series of
  ``sim.metrics.METRIC_NAMES`` (empty cell for NaN).
- ``trajectory.npz``: ``time (T,)`` [s], ``pos (T, N, 3)`` [m] and ``vel (T, N, 3)`` [m/s],
  NED, and ``colours (N,)``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from sim.config import ConfigError
from sim.mission import MissionRecord
from sim.record import RunRecord


def run_metadata(record: RunRecord | MissionRecord) -> dict[str, Any]:
    """The content of config.json (``totals`` only for swarm runs)."""
    meta: dict[str, Any] = {
        "config": record.config,
        "seed": record.config["sim"]["seed"],
        "version": record.version,
        "status": record.status,
        "steps": record.steps,
        "sim_seconds": record.sim_seconds,
        "wall_seconds": record.wall_seconds,
    }
    if isinstance(record, RunRecord):
        meta["totals"] = {k: (v if math.isfinite(v) else None) for k, v in record.totals.items()}
    return meta


def write_metrics_csv(record: RunRecord, path: Path) -> None:
    """metrics.csv: a ``time`` column, then one column per series."""
    names = list(record.series)
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time", *names])
        for k, t in enumerate(record.time):
            row = [_cell(t)] + [_cell(record.series[name][k]) for name in names]
            writer.writerow(row)


def _cell(value: float) -> str:
    return repr(float(value)) if math.isfinite(value) else ""


def read_metrics_csv(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The ``time`` column and the series of a metrics.csv (empty cells are NaN)."""
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if not rows or not rows[0] or rows[0][0] != "time":
        raise ValueError(f"{path.name}: expected a header starting with 'time'")
    header = rows[0]
    values = np.array([[float(c) if c else math.nan for c in row] for row in rows[1:]])
    values = values.reshape(len(rows) - 1, len(header))
    return values[:, 0], {name: values[:, k] for k, name in enumerate(header) if k}


def read_run_folder(folder: Path) -> RunRecord:
    """A RunRecord from a ``swarmlab run --out`` folder; ConfigError if it is not one."""
    path = Path(folder).expanduser()
    try:
        meta = json.loads((path / "config.json").read_text("utf-8"))
        with np.load(path / "trajectory.npz") as npz:
            arrays = {key: npz[key] for key in ("time", "pos", "vel", "colours")}
        time, series = read_metrics_csv(path / "metrics.csv")
        totals = {k: (math.inf if v is None else float(v)) for k, v in meta["totals"].items()}
        return RunRecord(
            config=meta["config"],
            time=time,
            series=series,
            pos=arrays["pos"],
            vel=arrays["vel"],
            colours=arrays["colours"].astype(np.int64),
            totals=totals,
            status=str(meta["status"]),
            steps=int(meta["steps"]),
            wall_seconds=float(meta["wall_seconds"]),
            version=str(meta["version"]),
        )
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"{path}: not a run folder ({err})") from None


def write_run_folder(record: RunRecord, out_dir: Path) -> list[Path]:
    """Write the three files into ``out_dir`` (created if needed); return their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    config_path = out_dir / "config.json"
    config_path.write_text(json.dumps(run_metadata(record), indent=2), encoding="utf-8")
    csv_path = out_dir / "metrics.csv"
    write_metrics_csv(record, csv_path)
    npz_path = out_dir / "trajectory.npz"
    np.savez_compressed(
        npz_path, time=record.time, pos=record.pos, vel=record.vel, colours=record.colours
    )
    return [config_path, csv_path, npz_path]
