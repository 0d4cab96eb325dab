"""/api/studies: a tuning study over REST runs to its end, 422s name the field, only the
presenter may use it, DELETE removes it, its best configuration flies live or as a stored run."""

from __future__ import annotations

import json
import shutil
import socket
import threading
import time

import pytest
import uvicorn
from fastapi.testclient import TestClient

from server.api import create_app
from server.live import LiveSession
from server.settings import Settings
from server.studies.manager import StudyManager
from server.studies.spec import TuneSpec
from server.studies.tune import run_tune
from sim.config import load_config
from tests.helpers import CHROMIUM, launch_chromium
from tests.study_helpers import TINY, InlineExecutor, tune_data

TOKEN = "presenter-token"
CODE = "J01N42"


def _wait(client: TestClient, url: str, states: tuple[str, ...], **kwargs) -> dict:
    end = time.monotonic() + 120
    while True:
        body = client.get(url, **kwargs).json()
        if body["state"] in states:
            return body
        assert time.monotonic() < end, body
        time.sleep(0.2)


def _wait_run(client: TestClient, url: str) -> dict:
    end = time.monotonic() + 120
    while True:
        run = client.get(url).json()
        if run["status"] not in ("queued", "running"):
            return run
        assert time.monotonic() < end, run
        time.sleep(0.2)


class FakeViewer:
    """Stands for the 3D viewer: keeps the replays it is asked to open."""

    def __init__(self) -> None:
        self.opened: list = []

    def open_replay(self, replay) -> None:
        self.opened.append(replay)

    def stop(self) -> None:
        """The API's shutdown stops its viewer."""


def test_a_study_runs_over_rest_to_its_end(tmp_path):
    settings = Settings(db_path=tmp_path / "runs.sqlite3", workers=1)
    with TestClient(create_app(settings)) as client:
        answer = client.post("/api/studies", json=tune_data(trials=4, batch=2))
        assert answer.status_code == 202, answer.text
        url = answer.headers["Location"]
        assert answer.json()["url"] == url
        study = _wait(client, url, ("done", "failed"))
        assert study["state"] == "done", study["error"]
        assert study["trials_done"] == study["trials_total"] == 4
        assert [t["trial"] for t in study["trials"]] == [0, 1, 2, 3]
        assert study["trials"][0]["params"]["swarm.d_ref"] == 25.0  # trial 0: the base
        best = max(study["trials"], key=lambda t: t["values"]["fitness"])
        assert study["best"]["trial"] == best["trial"]
        assert study["best_value"] == best["values"]["fitness"]
        assert study["best_preset"]["swarm"]["d_ref"] == best["params"]["swarm.d_ref"]
        assert set(study["importance"]) <= set(study["spec"]["params"])
        # the server's warmed-up worker processes give the trials of the study in-process
        inline = run_tune(
            TuneSpec.model_validate(study["spec"]), tmp_path / "inline", InlineExecutor()
        )
        assert [(t["params"], t["values"]) for t in study["trials"]] == [
            (t.params, {"fitness": t.values[0]}) for t in inline.trials
        ]
        listed = client.get("/api/studies").json()["items"]
        assert [item["id"] for item in listed] == [answer.json()["id"]]
        folder = tmp_path / "runs-studies" / answer.json()["id"]
        assert (folder / "trials.csv").exists() and (folder / "best.toml").exists()
        assert client.delete(url).status_code == 204
        assert client.get(url).status_code == 404
        assert not folder.exists()
        assert client.delete(url).status_code == 404


def test_the_best_configuration_replaces_the_live_session(tmp_path):
    settings = Settings(db_path=tmp_path / "runs.sqlite3", workers=1)
    live = LiveSession(load_config("classroom", {"sim.end_time": 30}), speed=5.0)
    live.start()
    try:
        with TestClient(create_app(settings, live=live)) as client:
            answer = client.post("/api/studies", json=tune_data(trials=3, batch=3))
            apply = f"{answer.headers['Location']}/apply"
            study = _wait(client, answer.headers["Location"], ("done", "failed"))
            assert study["state"] == "done", study["error"]
            applied = client.post(apply)
            assert applied.status_code == 200, applied.text
            assert applied.json()["trial"] == study["best"]["trial"]
            config = live.config
            assert config.swarm.nb_agents == 5  # the base with the study's overrides
            assert config.swarm.d_ref == study["best"]["params"]["swarm.d_ref"]
            assert config.vasarhelyi.p_rep == study["best"]["params"]["vasarhelyi.p_rep"]
            assert config.sim.end_time == 2.0  # the study's overrides too
            assert live.status()["generation"] == 1 and applied.json()["viewer_url"]
            assert client.post("/api/studies/nope/apply").status_code == 404
    finally:
        live.stop()


def test_applying_a_study_needs_a_finished_trial_and_a_live_session(tmp_path):
    settings = Settings(db_path=tmp_path / "runs.sqlite3", workers=1)
    with TestClient(create_app(settings)) as client:
        answer = client.post("/api/studies", json=tune_data(trials=3, batch=3))
        refused = client.post(f"{answer.headers['Location']}/apply")
        assert refused.status_code == 404 and "live" in refused.text  # no live session here
        _wait(client, answer.headers["Location"], ("done", "failed"))


def test_the_best_configuration_runs_as_a_stored_run(tmp_path):
    settings = Settings(db_path=tmp_path / "runs.sqlite3", workers=1)
    app = create_app(settings)
    gate = threading.Event()  # the study starts its trials once the gate opens

    def executors() -> InlineExecutor:
        gate.wait()
        return InlineExecutor()

    app.state.studies = StudyManager(tmp_path / "studies", executors)
    with TestClient(app) as client:
        try:
            answer = client.post("/api/studies", json=tune_data(trials=3, batch=3))
            url, study_id = answer.headers["Location"], answer.json()["id"]
            refused = client.post(f"{url}/best-run")
            assert refused.status_code == 409 and "no finished trial" in refused.text
        finally:
            gate.set()
        study = _wait(client, url, ("done", "failed"))
        assert study["state"] == "done", study["error"]
        best = study["best"]

        started = client.post(f"{url}/best-run")
        assert started.status_code == 202, started.text
        body = started.json()
        assert body["status"] == "queued" and body["trial"] == best["trial"]
        assert started.headers["Location"] == body["url"]
        title = f"Paper use case: Vasarhelyi in the forest · best of study {study_id}, trial "
        assert body["title"] == f"{title}{best['trial']}"
        assert body["page_url"] == f"http://testserver/#/runs/{body['id']}"
        assert body["open_in_viewer_url"] == f"{body['url']}/open-in-viewer"

        run = _wait_run(client, body["url"])
        assert run["status"] == "done", run["error"]
        assert run["title"] == body["title"] and run["preset"] == "paper_vasarhelyi"
        config = run["config"]
        assert config["title"] == body["title"]
        assert config["swarm"]["d_ref"] == best["params"]["swarm.d_ref"]
        assert config["vasarhelyi"]["p_rep"] == best["params"]["vasarhelyi.p_rep"]
        assert config["vasarhelyi"]["c_fric"] == best["params"]["vasarhelyi.c_fric"]
        assert config["swarm"]["nb_agents"] == 5 and config["sim"]["end_time"] == 2.0
        assert config["sim"]["seed"] == load_config("paper_vasarhelyi").sim.seed  # the base's
        assert run["overrides"] == {**TINY, **best["params"]}  # what differs from the preset
        again = load_config(run["preset"], {**run["overrides"], "title": run["title"]})
        assert again.model_dump(mode="json") == config

        opened = client.post(body["open_in_viewer_url"])
        assert opened.status_code == 409 and "no 3D viewer" in opened.text
        client.app.state.viewer = viewer = FakeViewer()
        opened = client.post(body["open_in_viewer_url"])
        assert opened.status_code == 200 and opened.json()["viewer_url"] == body["viewer_url"]
        assert viewer.opened[0].pos.shape[1] == 5

        assert client.post("/api/studies/nope/best-run").status_code == 404
        client.app.state.settings = settings.model_copy(update={"max_agents": 4})
        too_big = client.post(f"{url}/best-run")
        assert too_big.status_code == 422 and "agents" in too_big.text


def test_a_best_run_title_fits_the_runs_title(tmp_path):
    from server.api.studies import TITLE_LENGTH, best_title

    assert best_title("Base", "abc", 7) == "Base · best of study abc, trial 7"
    long = best_title("x" * 300, "abc", 7)
    assert len(long) == TITLE_LENGTH and long.endswith("… · best of study abc, trial 7")


def test_a_bad_study_is_a_422_naming_the_field(tmp_path):
    settings = Settings(db_path=tmp_path / "runs.sqlite3", max_agents=10)
    with TestClient(create_app(settings)) as client:
        cases = [
            (tune_data(trials=0), ["body", "trials"]),
            (tune_data(params={"swarm.d_ref": [40.0, 8.0]}), ["body", "params", "swarm.d_ref"]),
            (tune_data(params={"swarm.nb_agent": [1, 5]}), ["body", "params", "swarm.nb_agent"]),
            (tune_data(objective="order.avg"), ["body", "objective"]),
            (tune_data(params={"swarm.nb_agents": [2, 50]}), ["body", "params"]),  # > 10 agents
        ]
        for body, loc in cases:
            answer = client.post("/api/studies", json=body)
            assert answer.status_code == 422, body
            detail = answer.json()["detail"]
            assert any(entry["loc"][: len(loc)] == loc for entry in detail), detail
        assert client.get("/api/studies").json()["items"] == []


def test_only_the_presenter_may_use_studies(tmp_path):
    settings = Settings(
        db_path=tmp_path / "runs.sqlite3", api_token=TOKEN, audience="code", join_code=CODE
    )
    with TestClient(create_app(settings)) as client:
        assert client.get("/api/studies").status_code == 401
        client.cookies.set("swarmlab_join", CODE)
        assert client.get("/api/studies").status_code == 403
        assert client.post("/api/studies", json=tune_data()).status_code == 403
        assert client.post("/api/studies/nope/best-run").status_code == 403
        client.cookies.clear()
        presenter = {"Authorization": f"Bearer {TOKEN}"}
        assert client.get("/api/studies", headers=presenter).status_code == 200
        assert client.get("/api/studies/nope", headers=presenter).status_code == 404
        assert client.post("/api/studies/nope/best-run", headers=presenter).status_code == 404


@pytest.fixture
def dashboard_url(tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    settings = Settings(db_path=tmp_path / "runs.sqlite3", workers=1)
    live = LiveSession(load_config("classroom", {"sim.end_time": 30}), speed=1.0)
    live.start()
    app = create_app(settings, live=live)
    app.state.viewer = viewer = FakeViewer()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_config=None))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    end = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < end
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}/", live, viewer
    server.should_exit = True
    thread.join(60)
    live.stop()


@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs chromium")
def test_the_dashboard_starts_a_study_and_shows_it_live(dashboard_url, tmp_path):
    from playwright.sync_api import sync_playwright

    dashboard_url, live, viewer = dashboard_url
    spec = tune_data(trials=6, batch=3, title="Dashboard study")
    with sync_playwright() as playwright:
        browser = launch_chromium(playwright, webgl=False)
        page = browser.new_page(viewport={"width": 1300, "height": 1100})
        page.goto(f"{dashboard_url}#/studies")
        page.check("#show-keys")  # a study is written by its keys
        page.fill("#study-launch textarea", json.dumps({**spec, "trials": 0}))
        page.click("#study-button")
        page.wait_for_function(
            "document.getElementById('study-error').textContent.includes('trials')"
        )
        page.fill("#study-launch textarea", json.dumps(spec))
        page.click("#study-button")
        page.wait_for_selector("#study-charts svg[data-chart=fitness]")
        page.wait_for_function(
            "document.getElementById('study-progress')?.textContent === '6 / 6'"
            " && document.querySelector('.status').textContent === 'done'",
            timeout=120_000,
        )
        assert page.locator("svg[data-chart=fitness] circle.point").count() == 6
        assert page.locator("svg[data-chart=fitness] path[data-series='best so far']").count() == 1
        assert page.locator("#best-trials tbody tr").count() == 6
        assert "0 (base)" in page.locator("#best-trials").inner_text()
        page.click("#apply-best")
        page.wait_for_function(
            "document.getElementById('apply-note').textContent.includes('t = 0')"
        )
        assert live.config.swarm.nb_agents == 5  # the study's configuration now flies live
        page.screenshot(path=str(tmp_path / "study.png"), full_page=True)
        page.click("#best-run")
        page.wait_for_selector("#best-run-note progress, #best-run-viewer")
        page.wait_for_selector("#best-run-viewer", timeout=120_000)
        assert page.get_attribute("#best-run-viewer", "href") == "http://127.0.0.1:8080/"
        assert len(viewer.opened) == 1 and viewer.opened[0].pos.shape[1] == 5
        note = page.locator("#best-run-note").inner_text()
        assert "replays in the viewer" in note and "the run's page" in note
        page.screenshot(path=str(tmp_path / "studies_best.png"), full_page=True)
        page.click("#best-run-page")  # the run's page replaces the study's (its status too)
        page.wait_for_function(
            "document.querySelector('main').innerText.includes('best of study')", timeout=60_000
        )
        page.wait_for_selector(".status.done", timeout=60_000)
        page.goto(f"{dashboard_url}#/studies")
        page.wait_for_selector("#studies tbody tr")
        assert "Dashboard study" in page.locator("#studies").inner_text()
        browser.close()
