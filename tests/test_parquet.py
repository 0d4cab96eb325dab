"""``swarmlab run --out DIR --parquet``: metrics and trajectory as Parquet, read back by pandas."""

from __future__ import annotations

import builtins

import numpy as np
import pandas as pd
import pytest

from server.cli import main
from server.export import read_run_folder
from server.parquet import write_parquet
from sim.config import ConfigError
from sim.metrics import METRIC_NAMES


def test_run_writes_parquet_files_that_pandas_reads_back(tmp_path, capsys):
    out = tmp_path / "run"
    overrides = ["--set", "sim.end_time=1", "--set", "swarm.nb_agents=6"]
    assert main(["run", "paper_olfati_saber", *overrides, "--out", str(out), "--parquet"]) == 0
    assert f"wrote {out / 'trajectory.parquet'}" in capsys.readouterr().out
    record = read_run_folder(out)

    metrics = pd.read_parquet(out / "metrics.parquet")
    assert list(metrics.columns) == ["time", *METRIC_NAMES]
    np.testing.assert_array_equal(metrics["time"].to_numpy(), record.time)
    for name in METRIC_NAMES:  # NaN stays NaN (the CSV's empty cells)
        np.testing.assert_array_equal(metrics[name].to_numpy(), record.series[name])

    trajectory = pd.read_parquet(out / "trajectory.parquet")
    assert list(trajectory.columns) == ["time", "agent", "x", "y", "z", "vx", "vy", "vz"]
    assert len(trajectory) == 11 * 6
    drone_3 = trajectory[trajectory["agent"] == 3]
    np.testing.assert_array_equal(drone_3["time"].to_numpy(), record.time)
    np.testing.assert_array_equal(drone_3[["x", "y", "z"]].to_numpy(), record.pos[:, 3])
    np.testing.assert_array_equal(drone_3[["vx", "vy", "vz"]].to_numpy(), record.vel[:, 3])


def test_parquet_without_a_folder_is_refused(capsys):
    assert main(["run", "paper_olfati_saber", "--parquet"]) == 2
    assert "--out" in capsys.readouterr().err


def test_parquet_without_pyarrow_says_how_to_install_it(tmp_path, monkeypatch):
    real_import = builtins.__import__

    def no_pyarrow(name, *args, **kwargs):
        if name.startswith("pyarrow"):
            raise ImportError("No module named 'pyarrow'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    with pytest.raises(ConfigError, match=r"swarmlab-py\[parquet\]"):
        write_parquet(None, tmp_path)  # type: ignore[arg-type]
