"""The swarmlab command: run with exports, presets, bench, errors."""

import csv
import json
import types

import numpy as np
import pytest

from server.cli import main
from sim.metrics import METRIC_NAMES


def test_run_writes_the_three_files(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        [
            "run",
            "paper_olfati_saber",
            "--set",
            "sim.end_time=1",
            "--set",
            "swarm.nb_agents=6",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "olfati_saber / point_mass: 6 agents" in printed and "order" in printed
    meta = json.loads((out / "config.json").read_text())
    assert meta["config"]["swarm"]["nb_agents"] == 6 and meta["seed"] == 5
    assert meta["version"] and meta["status"] == "done" and meta["steps"] == 100
    with (out / "metrics.csv").open() as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["time", *METRIC_NAMES]
    assert len(rows) == 12 and rows[-1][0] == "1.0" and rows[5][0] == "0.4"  # header + 11
    data = np.load(out / "trajectory.npz")
    assert data["pos"].shape == (11, 6, 3) and data["vel"].shape == (11, 6, 3)
    assert data["time"].shape == (11,)
    origin = json.loads((out / "provenance.json").read_text())  # where the run came from
    assert origin["swarmlab"] == meta["version"] and origin["packages"]["numba"]
    assert origin["started"].endswith("Z") and origin["engine_threads"] >= 1


def test_bad_override_names_the_field(capsys):
    assert main(["run", "paper_vasarhelyi", "--set", "swarm.nb_agents=-4"]) == 2
    err = capsys.readouterr().err
    assert "swarm.nb_agents" in err


def test_unknown_preset_lists_the_known_ones(capsys):
    assert main(["run", "no_such_preset"]) == 2
    assert "paper_vasarhelyi" in capsys.readouterr().err


def test_presets_listing(capsys):
    assert main(["presets"]) == 0
    listing = capsys.readouterr().out
    assert "paper_olfati_saber" in listing and "classroom" in listing
    assert main(["presets", "classroom"]) == 0
    assert json.loads(capsys.readouterr().out)["swarm"]["nb_agents"] == 40


def test_bench_json_rows(capsys):
    assert main(["bench", "--agents", "2,8", "--duration", "0.2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 4
    keys = {"algorithm", "dynamics", "agents", "steps", "sim_seconds", "wall_seconds", "rtf"}
    for row in rows:
        assert keys <= set(row)
        assert row["steps"] == 20 and row["rtf"] == pytest.approx(
            row["wall_seconds"] / row["sim_seconds"]
        )
    assert {(r["algorithm"], r["agents"]) for r in rows} == {
        ("vasarhelyi", 2),
        ("vasarhelyi", 8),
        ("olfati_saber", 2),
        ("olfati_saber", 8),
    }


def test_bench_threads_are_reported_and_given_back(capsys):
    from sim.parallel import threads

    before = threads()
    assert main(["bench", "--agents", "200", "--duration", "0.1", "--threads", "1", "--json"]) == 0
    assert [row["threads"] for row in json.loads(capsys.readouterr().out)] == [1, 1]
    assert threads() == before


def test_bench_parts_account_for_the_wall_time(capsys):
    args = ["bench", "--agents", "300", "--duration", "1.1", "--algorithm", "vasarhelyi"]
    assert main([*args, "--parts", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    parts = row["parts"]
    assert set(parts) == {
        "neighbours",
        "candidate renewals",
        "collision counters",
        "law",
        "dynamics",
        "neighbour bounds",
        "metrics",
        "lambda2",
    }
    assert all(seconds >= 0 for seconds in parts.values())
    assert parts["law"] > 0 and parts["lambda2"] > 0  # two samples at 300 agents: LOBPCG
    assert sum(parts.values()) <= row["wall_seconds"]  # parts of the timed steps, no more
    assert main([*args, "--parts"]) == 0
    out = capsys.readouterr().out
    assert "share of wall time" in out and "renewals" in out
    assert main(args + ["--json"]) == 0
    assert "parts" not in json.loads(capsys.readouterr().out)[0]


def test_bench_rejects_bad_options(capsys):
    assert main(["bench", "--agents", "two"]) == 2
    assert "--agents" in capsys.readouterr().err
    assert main(["bench", "--threads", "0"]) == 2
    assert "--threads" in capsys.readouterr().err
    assert main(["bench", "--algorithm", "flocky"]) == 2
    assert "--algorithm" in capsys.readouterr().err
    assert main(["bench", "--repeat", "0"]) == 2
    assert "--repeat" in capsys.readouterr().err


def test_bench_repeat_keeps_the_fastest_run(monkeypatch):
    from server import engine_bench as bench

    readings = iter([0.0, 0.06, 1.0, 1.01, 2.0, 2.03])  # three timed runs: 60, 10, 30 ms
    monkeypatch.setattr(bench, "time", types.SimpleNamespace(perf_counter=lambda: next(readings)))
    made = []

    class Kept(bench.Simulation):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            if kwargs.get("time_parts"):  # the timed runs (the warm-up times no part)
                made.append(self)

    monkeypatch.setattr(bench, "Simulation", Kept)
    row = bench.bench_row("vasarhelyi", "point_mass", 8, 0.2, repeat=3, parts=True)
    assert row["wall_seconds"] == pytest.approx(0.01)
    assert row["parts"] == made[1].step_part_seconds()  # the parts of that same run


def test_run_folder_reads_back(tmp_path):
    from server.export import read_run_folder, write_run_folder
    from sim import Simulation, load_config

    record = Simulation(load_config("swarmlab_default", {"sim.end_time": 1})).run()
    write_run_folder(record, tmp_path / "r")
    again = read_run_folder(tmp_path / "r")
    np.testing.assert_array_equal(again.pos, record.pos)
    np.testing.assert_array_equal(again.time, record.time)
    for name, values in record.series.items():
        np.testing.assert_array_equal(again.series[name], values)
    assert again.config == record.config and again.totals == record.totals
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "config.json").write_text("{not json")
    with pytest.raises(Exception, match="not a run folder"):
        read_run_folder(tmp_path / "bad")
