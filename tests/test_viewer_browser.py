"""The viewer in headless Chromium (Playwright, Debian's chromium; small swarms, no frame rates).

Results are checked on the engine's side, as a person's clicks would change it.
"""

import re
import shutil
import time

import imageio.v3 as iio
import numpy as np
import pytest

from server.export import write_run_folder
from server.live import LiveSession
from server.viewer import Viewer
from sim.config import load_config
from sim.simulation import run_config
from tests.helpers import wait_for

CHROMIUM = "/usr/bin/chromium"
playwright = pytest.importorskip("playwright.sync_api")
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium"),
]
TIMEOUT = 30_000  # ms


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as p:
        chromium = p.chromium.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
        )
        yield chromium
        chromium.close()


@pytest.fixture
def page_and_viewer(browser):
    config = load_config(
        "classroom", {"swarm.nb_agents": 30, "map.density": 0.03, "sim.end_time": 300}
    )
    session = LiveSession(config, speed=1.0)
    session.start()
    viewer = Viewer(session, port=0)
    viewer.start()
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    page.goto(viewer.url)
    page.get_by_role("button", name="Pause").wait_for(timeout=TIMEOUT)
    yield page, viewer
    page.close()
    viewer.stop()
    session.stop()


def input_of(page, label):
    """The text box of a viser input (a slider's number box, a text field) by its label."""
    return (
        page.locator("label", has_text=label)
        .locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]")
        .get_by_role("textbox")
    )


def test_the_page_renders_a_non_blank_scene(page_and_viewer):
    page, _ = page_and_viewer
    canvas = page.locator("canvas").first
    canvas.wait_for(timeout=TIMEOUT)
    time.sleep(3.0)
    pixels = iio.imread(canvas.screenshot(), extension=".png")[..., :3].reshape(-1, 3)
    distinct = len(np.unique(pixels // 16, axis=0))
    assert pixels.std() > 10 and distinct > 20


def test_pause_stops_simulated_time(page_and_viewer):
    page, viewer = page_and_viewer
    assert wait_for(lambda: viewer.session.status()["time"] > 0.2)
    page.get_by_role("button", name="Pause").click()
    assert wait_for(lambda: not viewer.session.status()["playing"])
    frozen = viewer.session.status()["time"]
    time.sleep(0.5)
    assert viewer.session.status()["time"] == frozen
    page.get_by_text("paused", exact=False).first.wait_for(timeout=TIMEOUT)


def test_a_slider_change_reaches_the_engine(page_and_viewer):
    page, viewer = page_and_viewer
    box = input_of(page, "Reference speed")
    box.fill("2.5")
    box.press("Enter")
    assert wait_for(lambda: viewer.session.snapshot().config.swarm.v_ref == 2.5)


def test_a_stored_run_replays(page_and_viewer, tmp_path):
    page, viewer = page_and_viewer
    record = run_config(
        load_config(None, {"swarm.nb_agents": 8, "map.enabled": False, "sim.end_time": 3})
    )
    write_run_folder(record, tmp_path)
    page.get_by_role("tab", name="Replay").click()
    folder = input_of(page, "Run folder")
    folder.fill(str(tmp_path))
    folder.press("Enter")
    page.get_by_role("button", name="Open folder").click()
    page.get_by_text("Replaying", exact=False).wait_for(timeout=TIMEOUT)
    assert viewer.replay is not None and viewer.replay.pos.shape[1] == 8
    assert wait_for(lambda: viewer.scene.drones.batched_positions.shape[0] == 8)
    start = viewer.replay_time
    # the replay loops (a few seconds here): on, or wrapped round to its start, it moved
    assert wait_for(lambda: abs(viewer.replay_time - start) > 0.5)


def test_fly_mission_shows_the_drone_and_its_time_advances(page_and_viewer):
    page, viewer = page_and_viewer
    page.get_by_role("tab", name="Drone").click()
    duration = input_of(page, "Duration")
    duration.fill("4")
    duration.press("Enter")
    assert wait_for(lambda: viewer.gui.drone.form.config.sim.end_time == 4.0)
    page.get_by_role("button", name="Fly mission").click()
    assert wait_for(lambda: viewer.mission is not None, 30)
    page.get_by_text("(RTF", exact=False).wait_for(timeout=TIMEOUT)
    start = viewer.replay_time
    # the replay loops (a few seconds here): on, or wrapped round to its start, it moved
    assert wait_for(lambda: abs(viewer.replay_time - start) > 0.5)
    time.sleep(2.0)
    canvas = page.locator("canvas").first
    pixels = iio.imread(canvas.screenshot(), extension=".png")[..., :3].reshape(-1, 3)
    assert pixels.std() > 10 and len(np.unique(pixels // 16, axis=0)) > 20
    # the flown mission downloads as a page that plays offline (viser offers a link first)
    page.get_by_role("button", name="Export mission HTML").click()
    link = page.get_by_role("link", name=re.compile(r"\.html"))
    with page.expect_download(timeout=TIMEOUT) as download:
        link.click(timeout=TIMEOUT)
    assert download.value.suggested_filename.endswith(".html")
    with open(download.value.path(), "rb") as page_file:
        assert b"<html" in page_file.read(2000).lower()
