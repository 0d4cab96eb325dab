"""The dashboard in headless Chromium: launch a run from the form and see its charts, every
page in words (the config keys only with "Show config keys")."""

from __future__ import annotations

import re
import shutil
import socket
import threading
import time

import httpx
import pytest
import uvicorn

from server.api import create_app
from server.settings import Settings
from tests.helpers import CHROMIUM, launch_chromium, wait_for
from tests.study_helpers import tune_data

pytestmark = pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs chromium")


@pytest.fixture
def dashboard_url(tmp_path):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    settings = Settings(db_path=tmp_path / "runs.sqlite3", viewer_url="http://viewer.test/")
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_config=None)
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.02)
    yield f"http://127.0.0.1:{port}/"
    server.should_exit = True
    thread.join(30)


@pytest.fixture
def page():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = launch_chromium(playwright, webgl=False)
        context = browser.new_page()
        yield context
        browser.close()


def test_launch_a_run_and_see_its_charts(dashboard_url, page):
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(dashboard_url)
    page.select_option("select[name=preset]", "paper_vasarhelyi")
    page.fill("input[name='swarm.nb_agents']", "6")
    page.fill("input[name='sim.end_time']", "2")
    page.fill("input[name='realism.delay']", "0.5")  # the paper's future work, from the form
    page.click("#launch-button")
    page.wait_for_url("**/#/runs/*")
    page.wait_for_selector(".status.done", timeout=60_000)
    order = page.wait_for_selector("svg[data-chart=order] path.series", timeout=20_000)
    assert order.get_attribute("d").count("L") > 5
    assert page.locator("svg[data-chart=distance] polygon.band").count() >= 1
    assert page.locator("svg[data-chart=speed] line.ref").count() == 2
    run_id = page.url.rsplit("/", 1)[1]
    link = page.locator("#viewer-link")
    assert link.get_attribute("href") == "http://viewer.test/"
    assert run_id
    assert "6" in page.inner_text("main")
    assert "Communication delay 0.5 s" in page.inner_text("main")  # the changes name the run
    assert not errors


def test_bad_override_shows_the_field_and_compare_two_runs(dashboard_url, page):
    page.goto(dashboard_url)
    page.check("#show-keys")  # the settings by key, for researchers
    page.fill("textarea[name=extra]", "sim.end_time=-3")
    page.click("#launch-button")
    error = page.wait_for_selector("#launch-error:has-text('sim.end_time')", timeout=15_000)
    assert "greater than 0" in error.inner_text()
    for agents in ("4", "5"):
        page.goto(dashboard_url)
        page.select_option("select[name=preset]", "open_sky")
        page.fill("input[name='sim.end_time']", "1")
        page.fill("input[name='swarm.nb_agents']", agents)
        page.click("#launch-button")
        page.wait_for_url("**/#/runs/*")
        page.wait_for_selector("svg[data-chart=order]", timeout=60_000)
    page.goto(dashboard_url)
    page.wait_for_selector("#runs tbody tr:nth-child(2)")
    names = page.inner_text("#runs tbody")  # runs of one preset differ by their changes
    assert "swarm.nb_agents=4" in names and "swarm.nb_agents=5" in names
    page.uncheck("#show-keys")  # the table is drawn again, in words (its rows stay meanwhile)
    page.wait_for_function(
        "document.querySelector('#runs tbody').innerText.includes('Number of drones 4')"
    )
    names = page.inner_text("#runs tbody")
    assert "Number of drones 5" in names and "Duration 1 s" in names
    assert "swarm.nb_agents" not in names
    page.locator("#runs tbody input[type=checkbox]").nth(0).check()
    page.locator("#runs tbody input[type=checkbox]").nth(1).check()
    page.click("text=Compare selected")
    page.wait_for_selector("svg[data-chart=speed] path.series")
    assert page.locator("svg[data-chart=distance] polygon.band").count() >= 2
    assert page.locator("svg[data-chart=order] path.series").count() == 2


def test_the_audience_sees_published_runs_and_no_control_or_link_it_cannot_use(tmp_path, page):
    """With a token in force, a browser without it gets the run list but no control."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    settings = Settings(db_path=tmp_path / "runs.sqlite3", api_token="t0ken", workers=1)
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_config=None)
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.02)
    try:
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_selector("#audience-note", timeout=20_000)
        page.wait_for_selector("#runs")
        assert page.locator("#launch-button").count() == 0
        for name in ("Studies", "API docs"):  # links the audience would be refused
            assert wait_for(lambda name=name: not page.get_by_role("link", name=name).count())
        page.goto(f"http://127.0.0.1:{port}/#/studies")
        page.wait_for_selector("#audience-studies", timeout=20_000)
        assert "token" not in page.locator("main").inner_text()
        page.goto(f"http://127.0.0.1:{port}/?token=t0ken")  # the presenter's link: a cookie
        page.wait_for_selector("#launch-button", timeout=20_000)
        for name in ("Studies", "API docs"):
            assert page.get_by_role("link", name=name).is_visible()
        assert not errors
    finally:
        server.should_exit = True
        thread.join(30)


SNAKE = re.compile(r"\b[a-z][a-z0-9]*(?:_[a-z0-9]+)+\b")
DOTTED = re.compile(r"\b[a-z][a-z0-9_]*\.[a-z_][a-z0-9_]*\b")
"""A snake_case identifier (``olfati_saber``) or a dotted config key (``sim.end_time``)."""


def keys_in(text: str) -> list[str]:
    """The config keys and identifiers in ``text``: what a class should not read."""
    return SNAKE.findall(text) + DOTTED.findall(text)


def shown_text(page) -> str:
    """What the page shows: its visible text (options of its lists and the charts' words
    too), the values and placeholders of its inputs, and its links' titles."""
    parts = [page.inner_text("body")]
    parts += page.locator("input:visible, textarea:visible").evaluate_all(
        "els => els.flatMap(e => [e.value, e.placeholder || ''])"
    )
    parts += page.locator("[title]:visible").evaluate_all("els => els.map(e => e.title)")
    return "\n".join(parts)


@pytest.fixture
def stored(tmp_path):
    """A dashboard holding three finished runs (two presets, with changes) and a study."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    settings = Settings(db_path=tmp_path / "runs.sqlite3", workers=1)
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_config=None)
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.02)
    url = f"http://127.0.0.1:{port}"
    runs = [
        ("classroom", {"sim.end_time": 1, "swarm.nb_agents": 4}),
        ("paper_olfati_saber", {"sim.end_time": 1, "swarm.nb_agents": 4, "swarm.max_v": None}),
        ("open_sky", {"sim.end_time": 1, "realism.delay": 0.2, "swarm.algorithm": "olfati_saber"}),
    ]
    with httpx.Client(base_url=url, timeout=30) as client:
        ids = []
        for preset, overrides in runs:
            answer = client.post("/api/runs", json={"preset": preset, "overrides": overrides})
            assert answer.status_code == 202, answer.text
            ids.append(answer.json()["id"])
        study = client.post("/api/studies", json=tune_data(trials=2, batch=2))
        assert study.status_code == 202, study.text

        def finished() -> bool:
            states = [client.get(f"/api/runs/{i}").json()["status"] for i in ids]
            state = client.get(study.json()["url"]).json()["state"]
            return all(s == "done" for s in states) and state == "done"

        assert wait_for(finished, 180, poll=0.5)
    yield url, ids, study.json()["id"]
    server.should_exit = True
    thread.join(30)


@pytest.mark.slow  # three runs and a study of two trials: about 20 s
def test_no_page_shows_a_config_key_unless_asked(stored, page):
    url, (classroom, olfati, open_sky), study = stored
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    pages = {
        "runs": ("/#/", "#runs tbody tr:nth-child(3)"),
        "a run": (f"/#/runs/{classroom}", "svg[data-chart=speed] path.series"),
        "an Olfati-Saber run": (f"/#/runs/{olfati}", "svg[data-chart=order] path.series"),
        "a run with delay": (f"/#/runs/{open_sky}", "svg[data-chart=order] path.series"),
        "two runs": (f"/#/compare/{classroom}/{olfati}", "svg[data-chart=order] path.series"),
        "studies": ("/#/studies", "#studies tbody tr"),
        "a study": (f"/#/studies/{study}", "#best-trials tbody tr"),
    }
    seen = {}
    for name, (path, ready) in pages.items():
        page.goto(url + path)
        page.wait_for_selector(ready, timeout=30_000)
        seen[name] = shown_text(page)
        assert not keys_in(seen[name]), (name, keys_in(seen[name]))
    for words in ("Classroom demo", "Duration 1 s", "Number of drones 4", "Olfati-Saber"):
        assert words in seen["runs"], words
    assert "Speed limit off" in seen["runs"] and "Communication delay 0.2 s" in seen["runs"]
    assert "Number of drones" in seen["runs"]  # the launch form's labels are the titles
    for words in ("Reference speed", "Speed limit", "Reference distance", "2 × Collision radius"):
        assert words in seen["a run"], words
    assert "Repulsion gain [1/s]" in seen["a study"] and "CMA-ES" in seen["a study"]
    # a researcher asks for the keys: they are there, and the inputs that take them
    page.goto(url + "/#/")
    page.check("#show-keys")
    page.wait_for_selector("textarea[name=extra]")
    page.wait_for_function("document.querySelector('#runs').innerText.includes('sim.end_time=1')")
    page.goto(url + "/#/studies")
    page.wait_for_selector("#study-launch textarea")
    page.goto(f"{url}/#/studies/{study}")
    page.wait_for_selector("#best-trials tbody tr")
    assert "vasarhelyi.p_rep" in page.inner_text("#best-trials")
    assert not errors
