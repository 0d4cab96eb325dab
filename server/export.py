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

from sim.record import RunRecord


def run_metadata(record: RunRecord) -> dict[str, Any]:
    """The content of config.json."""
    return {
        "config": record.config,
        "seed": record.config["sim"]["seed"],
        "version": record.version,
        "status": record.status,
        "steps": record.steps,
        "sim_seconds": record.sim_seconds,
        "wall_seconds": record.wall_seconds,
        "totals": {k: (v if math.isfinite(v) else None) for k, v in record.totals.items()},
    }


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
