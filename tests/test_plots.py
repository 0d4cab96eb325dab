"""Analysis plots, the Fig. 7 comparison and the Fig. 8 benchmark plot."""

import json

import pytest

from server.cli import main
from server.export import write_run_folder
from server.figures import analysis_data, plot_analysis, plot_comparison
from server.studies.report import plot_tuned
from sim import ConfigError, Simulation, load_config


@pytest.fixture(scope="module")
def records():
    return {
        name: Simulation(load_config(f"paper_{name}", {"sim.end_time": 3})).run()
        for name in ("vasarhelyi", "olfati_saber")
    }


def is_png(path):
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000


def test_analysis_plots_of_a_run(records, tmp_path):
    paths = plot_analysis(records["vasarhelyi"], tmp_path)
    assert sorted(p.name for p in paths) == [
        "accel.png",
        "distances.png",
        "metrics.png",
        "obstacles.png",
        "speed.png",
        "trajectories.png",
    ]
    assert all(is_png(p) for p in paths)


def test_analysis_data_is_json_with_references(records):
    data = analysis_data(records["olfati_saber"])
    text = json.dumps(data, allow_nan=False)  # NaN became null
    assert '"order": [null' in text  # at rest at t = 0
    assert data["references"]["d_ref"] == 25 and data["references"]["collision_distance"] == 1
    assert len(data["trajectories"]) == 25 and len(data["cylinders"]) == 14


def test_comparison_figure(records, tmp_path):
    path = plot_comparison(records["olfati_saber"], records["vasarhelyi"], tmp_path / "f7.png")
    assert is_png(path)


def test_tuning_report_figure(records, tmp_path):
    path = plot_tuned(records["vasarhelyi"], records["vasarhelyi"], tmp_path / "tuned.png")
    assert is_png(path)


def test_comparison_needs_trajectories(tmp_path):
    bare = Simulation(
        load_config("swarmlab_default", {"sim.end_time": 1, "sim.record_trajectory": False})
    ).run()
    with pytest.raises(ConfigError, match="trajectories"):
        plot_comparison(bare, bare, tmp_path / "x.png")


def test_cli_plot_compare_and_bench_plot(records, tmp_path, capsys):
    folder = tmp_path / "run"
    write_run_folder(records["vasarhelyi"], folder)
    assert main(["plot", str(folder), "--out", str(tmp_path / "plots"), "--json"]) == 0
    assert (tmp_path / "plots" / "analysis.json").exists()
    assert main(["plot", str(folder), "--json"]) == 0  # by default, into the run folder
    assert (folder / "plots" / "analysis.json").exists()
    assert main(["compare", str(folder), "swarmlab_default", "--out", str(tmp_path / "c.png")]) == 0
    assert is_png(tmp_path / "c.png")
    out = tmp_path / "bench.png"
    assert main(["bench", "--agents", "2,4", "--duration", "0.1", "--plot", str(out)]) == 0
    assert is_png(out)
    lines = out.with_suffix(".csv").read_text().splitlines()
    assert lines[0].startswith("# ") and "cores" in lines[0]
    assert lines[1].startswith("algorithm,dynamics,agents") and len(lines) == 6
    parts = ["bench", "--agents", "2", "--duration", "0.1", "--parts", "--plot", str(out)]
    assert main(parts) == 0  # the parts as columns of seconds
    header = out.with_suffix(".csv").read_text().splitlines()[1].split(",")
    assert "parts" not in header and "part: law" in header and "part: lambda2" in header


def test_plot_a_run_of_the_store(records, tmp_path, monkeypatch):
    from server.store import RunStore

    db = tmp_path / "runs.sqlite3"
    store = RunStore(db)
    run_id = store.save_record(records["olfati_saber"])
    store.close()
    monkeypatch.setenv("SWARMLAB_DB_PATH", str(db))
    assert main(["plot", run_id, "--out", str(tmp_path / "p")]) == 0
    assert is_png(tmp_path / "p" / "speed.png")
    assert main(["plot", "no-such-run-or-preset"]) == 2
