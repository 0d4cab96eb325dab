"""A run's metrics and trajectory as Parquet files, for pandas, polars or DuckDB.

``swarmlab run PRESET --out DIR --parquet`` writes, beside the CSV and npz files:

- ``metrics.parquet``: one row per sample; ``time`` [s], then one float64 column per series of
  ``sim.metrics.METRIC_NAMES`` (NaN where a series is undefined).
- ``trajectory.parquet``: long format, one row per kept frame and drone: ``time`` [s],
  ``agent`` (index), ``x, y, z`` [m] and ``vx, vy, vz`` [m/s] in the NED world frame
  (altitude = -z).

Both read back with ``pandas.read_parquet``. Needs the ``parquet`` extra (pyarrow).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sim.config import ConfigError
from sim.record import RunRecord

AXES = ("x", "y", "z")


def _pyarrow() -> tuple[Any, Any]:
    """pyarrow and pyarrow.parquet, or a ConfigError saying how to install them."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise ConfigError(
            "--parquet needs pyarrow: pip install 'swarmlab-py[parquet]' (or pip install pyarrow)"
        ) from None
    return pyarrow, pyarrow.parquet


def metrics_table(record: RunRecord) -> Any:
    """The metric series as a pyarrow Table: ``time`` then one column per series."""
    pa, _ = _pyarrow()
    columns = {"time": np.asarray(record.time, dtype=np.float64)}
    columns.update({name: np.asarray(v, dtype=np.float64) for name, v in record.series.items()})
    return pa.table(columns)


def trajectory_table(record: RunRecord) -> Any:
    """The trajectory in long format: a row per (frame, drone)."""
    pa, _ = _pyarrow()
    frames, agents = record.pos.shape[:2]  # no frames when trajectories are off
    columns: dict[str, np.ndarray] = {
        "time": np.repeat(np.asarray(record.time[:frames], dtype=np.float64), agents),
        "agent": np.tile(np.arange(agents, dtype=np.int32), frames),
    }
    columns.update({axis: record.pos[:, :, k].reshape(-1) for k, axis in enumerate(AXES)})
    columns.update({f"v{axis}": record.vel[:, :, k].reshape(-1) for k, axis in enumerate(AXES)})
    return pa.table(columns)


def write_parquet(record: RunRecord, out_dir: Path) -> list[Path]:
    """Write metrics.parquet and trajectory.parquet into ``out_dir``; return their paths."""
    _, parquet = _pyarrow()
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "metrics.parquet", out_dir / "trajectory.parquet"]
    for table, path in zip((metrics_table(record), trajectory_table(record)), paths, strict=True):
        parquet.write_table(table, path)
    return paths
