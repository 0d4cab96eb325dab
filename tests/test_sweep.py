"""swarmlab sweep (and tune) from the command line: the table, the figure, worker processes,
and bad specs that name the field."""

from __future__ import annotations

import csv
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sim
from server.cli import SUMMARY_SERIES, main
from server.studies.evaluate import run_one
from server.studies.spec import SpecError, SweepSpec, parse_spec
from server.studies.sweep import run_sweep
from sim.config import load_config
from tests.study_helpers import TINY, InlineExecutor

SWEEP = """
base = "paper_vasarhelyi"
overrides = {{ "sim.end_time" = 2.0, "swarm.nb_agents" = 5 }}
seeds = [1, 2]
metric = "{metric}"
[grid]
"vasarhelyi.p_rep" = [0.01, 0.1]
"swarm.d_ref" = [15, 25]
"""


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def test_sweep_writes_one_row_per_run_and_a_figure(tmp_path, capsys):
    spec_file = tmp_path / "sweep.toml"
    spec_file.write_text(SWEEP.format(metric="order.mean"))
    out = tmp_path / "out"
    assert main(["sweep", str(spec_file), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    rows = _rows(out / "results.csv")
    assert len(rows) == 2 * 2 * 2  # p_rep x d_ref x seeds
    assert [(r["vasarhelyi.p_rep"], r["swarm.d_ref"], r["seed"]) for r in rows[:3]] == [
        ("0.01", "15", "1"),
        ("0.01", "15", "2"),
        ("0.01", "25", "1"),
    ]
    for name in SUMMARY_SERIES:
        assert {f"{name}_min", f"{name}_mean", f"{name}_final"} <= set(rows[0])
    assert {"agent_collision_steps", "min_agent_distance", "vasarhelyi2018", "where"} <= set(
        rows[0]
    )
    assert all(r["where"].rpartition(":")[2].isdigit() for r in rows)  # host:pid of a worker
    # a row is the run of that configuration and seed, as swarmlab run makes it
    row = rows[5]
    config = load_config(
        "paper_vasarhelyi",
        {
            **TINY,
            "vasarhelyi.p_rep": float(row["vasarhelyi.p_rep"]),
            "swarm.d_ref": int(row["swarm.d_ref"]),
            "sim.seed": int(row["seed"]),
        },
    )
    direct = run_one(config.model_dump(mode="json"))
    assert float(row["order_mean"]) == direct["summary"]["order"]["mean"]
    assert float(row["dist_nn_min_min"]) == direct["summary"]["dist_nn_min"]["min"]
    png = (out / "sweep.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert json.loads((out / "sweep.json").read_text())["spec"]["seeds"] == [1, 2]
    assert "wrote" in capsys.readouterr().out


def test_points_list_the_configurations():
    spec = parse_spec(
        {
            "base": "paper_vasarhelyi",
            "points": [{"swarm.d_ref": 10}, {"swarm.d_ref": 20, "vasarhelyi.p_rep": 0.1}],
        },
        kind="sweep",
    )
    assert isinstance(spec, SweepSpec)
    assert spec.swept_keys() == ["swarm.d_ref", "vasarhelyi.p_rep"]
    assert spec.configurations()[1] == {"swarm.d_ref": 20, "vasarhelyi.p_rep": 0.1}


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"grid": {"swarm.nb_agent": [5]}}, 'grid."swarm.nb_agent": unknown key'),
        ({"grid": {"swarm.d_ref": [10, -1]}}, 'grid."swarm.d_ref"'),
        ({"grid": {"swarm.d_ref": []}}, 'grid."swarm.d_ref"'),
        ({"points": [{"swarm.d_ref": 5}, {"vasarhelyi.p_rp": 1}]}, 'points.1."vasarhelyi.p_rp"'),
        ({"grid": {"swarm.d_ref": [5]}, "metric": "order.median"}, "metric"),
        ({"grid": {"swarm.d_ref": [5]}, "seeds": [1, 1]}, "seeds"),
        ({}, "exactly one of grid"),
    ],
)
def test_a_bad_sweep_names_the_field(data, field):
    with pytest.raises(SpecError) as err:
        parse_spec({"base": "paper_vasarhelyi", **data}, kind="sweep")
    assert field in str(err.value)


def test_the_command_reports_a_bad_spec_file(tmp_path, capsys):
    spec_file = tmp_path / "bad.toml"
    spec_file.write_text(SWEEP.format(metric="order.avg"))
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "o")]) == 2
    assert "metric" in capsys.readouterr().err
    spec_file.write_text("base = [")
    assert main(["tune", str(spec_file), "--out", str(tmp_path / "o")]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_tune_command_runs_on_worker_processes(tmp_path, capsys):
    spec_file = tmp_path / "tune.toml"
    spec_file.write_text(
        """
base = "paper_vasarhelyi"
overrides = { "sim.end_time" = 2.0, "swarm.nb_agents" = 5 }
objective = { weights = { "order.mean" = 1.0, "totals.agent_collision_steps" = -0.01 } }
seeds = [1, 2]
trials = 4
sampler = "tpe"
batch = 2
[params]
"swarm.d_ref" = [8.0, 40.0]
"""
    )
    out = tmp_path / "out"
    assert main(["tune", str(spec_file), "--out", str(out), "--quiet"]) == 0
    rows = _rows(out / "trials.csv")
    assert [r["trial"] for r in rows] == ["0", "1", "2", "3"]
    assert float(rows[0]["swarm.d_ref"]) == load_config("paper_vasarhelyi").swarm.d_ref
    printed = capsys.readouterr().out
    assert "trial 0 (base)" in printed and "best: trial" in printed
    load_config(out / "best.toml")  # a preset swarmlab run accepts


def _sweep_spec(**changes) -> SweepSpec:
    data = {
        "base": "paper_vasarhelyi",
        "overrides": dict(TINY),
        "seeds": [1, 2],
        "grid": {"swarm.d_ref": [15, 25, 35]},
        **changes,
    }
    spec = parse_spec(data, kind="sweep")
    assert isinstance(spec, SweepSpec)
    return spec


def _measured(path: Path) -> list[list[str]]:
    """results.csv without what depends on the moment (wall time, worker)."""
    rows = list(csv.reader(path.read_text().splitlines()))
    keep = [i for i, name in enumerate(rows[0]) if name not in ("wall_seconds", "where")]
    return [[row[i] for i in keep] for row in rows]


def test_an_interrupted_sweep_keeps_its_rows_and_resumes_to_the_same_file(tmp_path):
    spec = _sweep_spec()
    run_sweep(spec, tmp_path / "clean", InlineExecutor())
    out = tmp_path / "resumed"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, out, InlineExecutor(fail_after=4))
    written = _rows(out / "results.csv")
    assert len(written) == 4  # each row written as its run finished
    with (out / "results.csv").open("a") as handle:
        handle.write("2,35,1,done,0.5")  # a row cut short by the interruption
    resumed = InlineExecutor()
    run_sweep(spec, out, resumed)
    assert resumed.runs == 6 - 4
    assert _measured(out / "results.csv") == _measured(tmp_path / "clean" / "results.csv")
    assert (out / "sweep.png").exists()
    again = InlineExecutor()
    run_sweep(spec, out, again)
    assert again.runs == 0


def test_a_sweep_folder_refuses_another_spec_saying_what_differs(tmp_path):
    run_sweep(_sweep_spec(seeds=[1]), tmp_path, InlineExecutor())
    with pytest.raises(SpecError, match="grid differs"):
        run_sweep(_sweep_spec(seeds=[1], grid={"swarm.d_ref": [15]}), tmp_path, InlineExecutor())


ROOT = Path(__file__).resolve().parents[1]
BOIDS = ROOT / "docs" / "examples" / "boids.py"
PLUGIN_SWEEP = """
base = "open_sky"
overrides = { "sim.end_time" = 1, "swarm.nb_agents" = 5, "swarm.algorithm" = "boids" }
seeds = [1]
[grid]
"plugins.boids.cohesion" = [0.01, 0.05]
"""


def test_a_plugin_algorithm_is_swept_and_tuned_on_worker_processes(tmp_path):
    spec_file = tmp_path / "sweep.toml"
    spec_file.write_text(PLUGIN_SWEEP)
    out = tmp_path / "sweep"
    argv = ["sweep", str(spec_file), "--out", str(out), "--workers", "2", "--quiet"]
    assert main([*argv, "--plugin", str(BOIDS)]) == 0
    rows = _rows(out / "results.csv")
    assert [r["status"] for r in rows] == ["done", "done"]
    assert rows[0]["order_mean"] != rows[1]["order_mean"]  # the cohesion changes the flock
    assert all(r["where"].rpartition(":")[2] != str(os.getpid()) for r in rows)  # in workers
    tune_file = tmp_path / "tune.toml"
    tune_file.write_text(
        PLUGIN_SWEEP.split("[grid]")[0]
        + 'trials = 2\nbatch = 1\n[params]\n"plugins.boids.cohesion" = [0.01, 0.05]\n'
    )
    tune = ["tune", str(tune_file), "--out", str(tmp_path / "tune"), "--workers", "1"]
    assert main([*tune, "--quiet", "--plugin", str(BOIDS)]) == 0
    assert [r["state"] for r in _rows(tmp_path / "tune" / "trials.csv")] == ["complete"] * 2


def test_a_mission_preset_as_a_base_names_the_base():
    with pytest.raises(SpecError) as err:
        parse_spec({"base": "mission_planner", "grid": {"swarm.d_ref": [10]}}, kind="sweep")
    assert str(err.value).startswith("base: mission_planner is a single-drone mission")


def test_the_figure_is_drawn_after_every_row_is_written(tmp_path, capsys):
    seen: list[tuple[int, bool]] = []

    def drawing() -> None:
        seen.append((len(_rows(tmp_path / "results.csv")), (tmp_path / "sweep.png").exists()))

    run_sweep(
        _sweep_spec(seeds=[1], grid={"swarm.d_ref": [15, 25]}),
        tmp_path,
        InlineExecutor(),
        drawing=drawing,
    )
    assert seen == [(2, False)]
    spec_file = tmp_path / "sweep.toml"
    spec_file.write_text(SWEEP.format(metric="order.mean"))
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "cli"), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert err.index("100%") < err.index(f"sweep: drawing {tmp_path / 'cli' / 'sweep.png'}")


def test_provenance_records_the_software_and_the_moment(monkeypatch):
    from datetime import UTC, datetime

    from server import provenance as where_from

    record = where_from.provenance(datetime(2025, 3, 1, 12, 30, tzinfo=UTC))
    assert record["started"] == "2025-03-01T12:30:00Z"
    assert record["swarmlab"] == sim.__version__
    assert set(record["packages"]) >= {"numpy", "numba", "scipy", "pydantic", "optuna"}
    assert record["packages"]["numpy"] == np.__version__
    assert record["engine_threads"] >= 1 and record["python"] == platform.python_version()
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    if head.returncode == 0:
        assert record["git"]["commit"] == head.stdout.strip()
        assert isinstance(record["git"]["dirty"], bool)
    monkeypatch.setenv("PATH", "")  # no git at all
    assert where_from.provenance()["git"] is None


def test_provenance_imports_nothing_of_the_server():
    code = "import sys, server.provenance; print(sorted(m for m in sys.modules if 'server' in m))"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert done.stdout.strip() == "['server', 'server.provenance']", done.stderr


def test_a_sweep_writes_its_provenance_and_each_resumption(tmp_path):
    spec = _sweep_spec(seeds=[1], grid={"swarm.d_ref": [15]})
    run_sweep(spec, tmp_path, InlineExecutor())
    run_sweep(spec, tmp_path, InlineExecutor())
    record = json.loads((tmp_path / "provenance.json").read_text())
    assert record["swarmlab"] == sim.__version__ and record["workers"] == 1
    assert len(record["resumed"]) == 1
