"""The join page on the viewer's port: where a student given only the code types it."""

import shutil
import urllib.error
import urllib.request

import pytest

from server.access import AccessPolicy, FailureLimiter
from server.live import LiveSession
from server.viewer import Viewer
from server.viewer.join_page import PROMPT, WRONG_CODE
from sim.config import load_config
from tests.helpers import CHROMIUM, launch_chromium

TOKEN = "presenter-secret"
CODE = "ABC234"


def _viewer(policy):
    config = load_config(None, {"swarm.nb_agents": 12, "map.enabled": False, "sim.end_time": 600})
    session = LiveSession(config, speed=1.0)
    session.start()
    viewer = Viewer(session, port=0, policy=policy)
    viewer.start()
    return viewer, session


@pytest.fixture
def guarded():
    viewer, session = _viewer(AccessPolicy(TOKEN, "code", CODE))
    yield viewer
    viewer.stop()
    session.stop()


@pytest.fixture
def limited():
    """A viewer whose rate limit holds back loopback addresses too, after two wrong codes."""
    failures = FailureLimiter(burst=2, clock=lambda: 0.0, exempt=lambda address: False)
    viewer, session = _viewer(AccessPolicy(TOKEN, "code", CODE, failures=failures))
    yield viewer
    viewer.stop()
    session.stop()


def fetch(url):
    """(status, content type, body text) of a GET."""
    try:
        with urllib.request.urlopen(url) as answer:
            return answer.status, answer.headers["Content-Type"], answer.read().decode()
    except urllib.error.HTTPError as err:
        return err.code, err.headers["Content-Type"], err.read().decode()


def test_a_browser_without_a_code_gets_the_join_page_and_a_wrong_code_gets_it_with_a_message(
    guarded,
):
    status, kind, body = fetch(guarded.url + "/")
    assert status == 401 and kind.startswith("text/html")
    assert PROMPT in body and 'name="join"' in body and WRONG_CODE not in body
    assert "http" not in body.replace('"http-equiv', "")  # nothing fetched from elsewhere
    status, kind, body = fetch(guarded.url + "/?join=WRONG9")
    assert status == 403 and kind.startswith("text/html") and WRONG_CODE in body
    status, kind, body = fetch(guarded.url + "/index.html?token=guess")
    assert status == 403 and kind.startswith("text/plain")  # a wrong token: no join page


def test_too_many_wrong_codes_get_the_join_page_saying_how_long_to_wait(limited):
    for _ in range(2):
        assert fetch(limited.url + "/?join=WRONG9")[0] == 403
    status, kind, body = fetch(limited.url + "/?join=WRONG9")
    assert status == 429 and kind.startswith("text/html")
    assert "Too many wrong codes" in body and "6 seconds" in body


def test_a_server_without_join_codes_answers_in_plain_text():
    viewer, session = _viewer(AccessPolicy(TOKEN, "nobody"))
    try:
        status, kind, _ = fetch(viewer.url + "/")
        assert status == 401 and kind.startswith("text/plain")
    finally:
        viewer.stop()
        session.stop()


@pytest.mark.slow  # about 20 s: a rendering page
@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium")
def test_a_student_types_the_code_and_lands_in_the_audience_view(guarded, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(guarded.url)
            page.get_by_label(PROMPT).fill("wrong9")
            page.get_by_role("button", name="Join").click()
            page.get_by_text(WRONG_CODE).wait_for(timeout=10_000)
            page.screenshot(path=str(tmp_path / "join_page_wrong_code.png"))
            page.get_by_label(PROMPT).fill(CODE.lower())
            page.get_by_role("button", name="Join").click()
            page.get_by_text("You are watching", exact=False).wait_for(timeout=60_000)
            assert page.url == guarded.url + "/"  # the code went into a cookie
            assert page.get_by_role("button", name="Pause").count() == 0
            page.screenshot(path=str(tmp_path / "audience_view.png"))
        finally:
            browser.close()
