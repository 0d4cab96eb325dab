"""A replayed stored run is named as the dashboard names it: title and changed settings."""

from server.live import LiveSession
from server.run_names import run_name, setting
from server.store import NewRun, RunResult, RunStore
from server.viewer import Viewer
from sim.config import load_config
from sim.simulation import Simulation


def test_a_run_is_named_by_its_title_or_preset_and_its_settings_in_words():
    run = {"title": "Lesson: repulsion", "overrides": {"swarm.d_ref": 20, "sim.end_time": 30.5}}
    assert run_name(run, "x") == "Lesson: repulsion · Reference distance 20 m, Duration 30.5 s"
    assert run_name({"title": "", "preset": "open_sky"}, "x") == "Open sky"
    assert run_name({}, "09db78df") == "09db78df"
    assert setting("swarm.algorithm", "olfati_saber") == "Flocking algorithm Olfati-Saber"
    assert setting("sim.record_trajectory", False) == "Record trajectories off"


def test_the_replay_of_a_stored_run_is_named_in_words(tmp_path):
    overrides = {"swarm.nb_agents": 3, "sim.end_time": 0.5, "map.enabled": False}
    config = load_config("lesson_repulsion", overrides)
    store = RunStore(tmp_path / "runs.sqlite3")
    record = Simulation(config).run()
    store.create(NewRun("r1", record.config, preset="lesson_repulsion", overrides=overrides))
    store.mark_running("r1")
    store.finish("r1", RunResult.from_record(record))
    session = LiveSession(load_config(None, {"swarm.nb_agents": 3, "map.enabled": False}))
    viewer = Viewer(session, port=0, store=store)
    viewer.start()
    try:
        viewer.open_run("r1")
        assert viewer.replay is not None
        assert viewer.replay.name.startswith("Lesson: repulsion · Number of drones 3, ")
        assert "r1" not in viewer.replay.name
        assert viewer.replay.name in viewer.gui.replay_status.content
    finally:
        viewer.stop()
        store.close()
