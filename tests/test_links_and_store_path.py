"""Where the run store lives by default, and the viewer link an exposed server hands out."""

from pathlib import Path

from fastapi.testclient import TestClient

from server.api import create_app
from server.settings import DB_FILE, Settings, data_folder
from server.store import RunStore
from sim.config import load_config
from sim.simulation import Simulation

TOKEN = "t0ken"


def test_the_data_folder_follows_the_platform():
    home = Path("/home/ada")
    assert data_folder({}, "linux", home) == home / ".local/share/swarmlab"
    assert data_folder({"XDG_DATA_HOME": "/data"}, "linux", home) == Path("/data/swarmlab")
    assert data_folder({"XDG_DATA_HOME": "rel"}, "linux", home) == home / ".local/share/swarmlab"
    assert data_folder({}, "darwin", home) == home / "Library/Application Support/swarmlab"
    local = {"LOCALAPPDATA": r"C:\Users\ada\AppData\Local"}
    assert data_folder(local, "win32", home) == Path(local["LOCALAPPDATA"]) / "swarmlab"


def test_the_store_defaults_to_the_data_folder_and_swarmlab_db_path_overrides_it(
    monkeypatch, tmp_path
):
    monkeypatch.delenv("SWARMLAB_DB_PATH", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr("sys.platform", "linux")
    assert Settings().db_path == tmp_path / "xdg" / "swarmlab" / DB_FILE
    RunStore(Settings().db_path).close()  # the folder is created with the store
    assert (tmp_path / "xdg" / "swarmlab" / DB_FILE).is_file()
    monkeypatch.setenv("SWARMLAB_DB_PATH", str(tmp_path / "mine.sqlite3"))
    assert Settings().db_path == tmp_path / "mine.sqlite3"


class FakeViewer:
    def __init__(self):
        self.opened = []

    def open_replay(self, replay):
        self.opened.append(replay)

    def stop(self):
        pass


def test_open_in_viewer_on_an_exposed_server_links_the_host_the_request_came_to(tmp_path):
    config = load_config("lesson_repulsion", {"swarm.nb_agents": 3, "sim.end_time": 0.3})
    store = RunStore(tmp_path / "runs.sqlite3")
    run_id = store.save_record(Simulation(config).run())
    store.close()
    settings = Settings(
        db_path=tmp_path / "runs.sqlite3", host="0.0.0.0", api_token=TOKEN, join_code="ABC234"
    )
    with TestClient(create_app(settings)) as client:
        client.app.state.viewer = viewer = FakeViewer()
        headers = {"Authorization": f"Bearer {TOKEN}", "Host": "192.168.1.20:8000"}
        answer = client.post(f"/api/runs/{run_id}/open-in-viewer", headers=headers)
        assert answer.status_code == 200, answer.text
        assert answer.json()["viewer_url"] == "http://192.168.1.20:8080/"
        assert viewer.opened[0].name == "Lesson: repulsion"  # the run by its title, not its id
        run = client.get(f"/api/runs/{run_id}", headers=headers).json()
        assert run["viewer_url"] == "http://192.168.1.20:8080/"
