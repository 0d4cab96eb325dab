"""The dashboard in headless Chromium: launch a run from the form and see its charts."""

from __future__ import annotations

import shutil
import socket
import threading
import time

import pytest
import uvicorn

from server.api import create_app
from server.settings import Settings
from tests.helpers import CHROMIUM, launch_chromium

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
    assert "realism.delay" in page.inner_text("main")  # the overrides name the run
    assert not errors


def test_bad_override_shows_the_field_and_compare_two_runs(dashboard_url, page):
    page.goto(dashboard_url)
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
    page.locator("#runs tbody input[type=checkbox]").nth(0).check()
    page.locator("#runs tbody input[type=checkbox]").nth(1).check()
    page.click("text=Compare selected")
    page.wait_for_selector("svg[data-chart=speed] path.series")
    assert page.locator("svg[data-chart=distance] polygon.band").count() >= 2
    assert page.locator("svg[data-chart=order] path.series").count() == 2


def test_the_audience_sees_published_runs_and_no_launch_form(tmp_path, page):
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
        page.goto(f"http://127.0.0.1:{port}/?token=t0ken")  # the presenter's link: a cookie
        page.wait_for_selector("#launch-button", timeout=20_000)
        assert not errors
    finally:
        server.should_exit = True
        thread.join(30)
