"""GET /api/labels: the configuration in the viewer's words, for the dashboard, to anyone."""

from fastapi.testclient import TestClient

from server.api import create_app
from server.labels import key_labels
from server.settings import Settings
from server.viewer.controls import field_label
from sim.config import SwarmParams


def test_the_labels_are_the_models_titles_and_the_viewers_words(tmp_path):
    settings = Settings(db_path=tmp_path / "runs.sqlite3", api_token="t0ken", audience="nobody")
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        assert client.get("/api/runs").status_code == 401  # no credential...
        answer = client.get("/api/labels")  # ...and still the words
    assert answer.status_code == 200
    body = answer.json()
    assert body["keys"]["swarm.v_ref"] == {"title": "Reference speed", "unit": "m/s"}
    assert body["keys"]["swarm.max_a"] == {"title": "Acceleration limit", "unit": "m/s²"}
    assert body["keys"]["sim.end_time"]["title"] == "Duration"
    assert body["words"]["olfati_saber"] == "Olfati-Saber"
    assert len(body["keys"]) == len(key_labels())
    v_ref = body["keys"]["swarm.v_ref"]
    assert field_label(SwarmParams, "v_ref") == f"{v_ref['title']} [{v_ref['unit']}]"  # one name
