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
from server.viewer.typed_entry import box_id
from sim.config import load_config
from sim.simulation import run_config
from tests.helpers import CHROMIUM, launch_chromium, open_viewer_page, wait_for

playwright = pytest.importorskip("playwright.sync_api")
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium"),
]
TIMEOUT = 30_000  # ms


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as p:
        chromium = launch_chromium(p)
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
    page = open_viewer_page(browser, viewer.url, width=1000, height=700)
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


def shows_a_scene(page) -> bool:
    """Whether the page's 3D canvas shows a scene, not a blank or uniform image."""
    canvas = page.locator("canvas").first
    pixels = iio.imread(canvas.screenshot(), extension=".png")[..., :3].reshape(-1, 3)
    return pixels.std() > 10 and len(np.unique(pixels // 16, axis=0)) > 20


def test_the_page_renders_a_non_blank_scene(page_and_viewer):
    page, _ = page_and_viewer
    page.locator("canvas").first.wait_for(timeout=TIMEOUT)
    assert wait_for(lambda: shows_a_scene(page), 30, poll=0.5)


def test_pause_stops_simulated_time(page_and_viewer):
    page, viewer = page_and_viewer
    assert wait_for(lambda: viewer.session.status()["time"] > 0.2)
    page.get_by_role("button", name="Pause").click()
    assert wait_for(lambda: not viewer.session.status()["playing"])
    frozen = viewer.session.status()["time"]
    viewer.session.set_speed(1.0)  # a command round trip: the engine has looped since
    assert viewer.session.status()["time"] == frozen
    page.get_by_text("paused", exact=False).first.wait_for(timeout=TIMEOUT)


def test_a_slider_change_reaches_the_engine(page_and_viewer):
    page, viewer = page_and_viewer
    box = input_of(page, "Reference speed")
    box.fill("2.5")
    box.press("Enter")
    assert wait_for(lambda: viewer.session.snapshot().config.swarm.v_ref == 2.5, 30)


def type_keys(box, text, check):
    """Type ``text`` into ``box`` key by key over what it shows, and call ``check()`` after
    each key, once the box shows it (the browser has handled the key)."""
    box.click()
    box.press("Control+a")
    for end, key in enumerate(text, 1):
        box.press(key)
        shown = text[:end]
        assert wait_for(lambda shown=shown: box.input_value() == shown), box.input_value()
        check()


def test_a_typed_value_applies_once_when_confirmed(page_and_viewer, monkeypatch):
    page, viewer = page_and_viewer
    session, controls = viewer.session, viewer.gui.controls
    changes = []
    set_params = session.set_params

    def recorded(change):
        changes.append(change)
        return set_params(change)

    monkeypatch.setattr(session, "set_params", recorded)
    speed = controls.controls["swarm.v_ref"].box
    before = session.snapshot().config.swarm.v_ref
    box = input_of(page, "Reference speed")

    def untouched():  # no keystroke reached the server, nor the session
        assert session.snapshot().config.swarm.v_ref == before and speed.value == before

    def says(words):
        page.get_by_text(words, exact=False).first.wait_for(timeout=TIMEOUT)

    type_keys(box, "25", untouched)
    box.press("Tab")  # leaving the box confirms it
    says("Reference speed: 25 m/s is out of range; it must be from 0 to 20 m/s.")
    says(f"It stays at {before:g} m/s.")
    for text, words in (
        ("20.5", "Reference speed: 20.5 m/s is out of range"),
        ("1e9", "Reference speed: 1e+09 m/s is out of range"),
        ("abc", 'Reference speed: "abc" is not a number.'),
    ):
        type_keys(box, text, untouched)
        box.press("Enter")
        says(words)
        assert box.input_value() == f"{before:g}"
        untouched()
    type_keys(box, "9", untouched)
    box.press("Escape")  # drops what was typed
    assert box.input_value() == f"{before:g}"
    type_keys(box, "7.5", untouched)
    box.press("Enter")
    assert wait_for(lambda: session.snapshot().config.swarm.v_ref == 7.5)
    assert wait_for(lambda: box.input_value() == "7.5")
    assert changes == [{"swarm.v_ref": 7.5}]  # once, the confirmed value
    drones = page.get_by_label("Number of drones")
    type_keys(drones, "2.5", lambda: None)
    drones.press("Enter")
    says("Number of drones: 2.5 is not a whole number. It stays at 30.")
    assert controls.pending == {} and drones.input_value() == "30"
    # a slider dragged (here clicked at three quarters of 0..20 m/s) applies at once
    track = page.locator(f'[id="{box_id(speed)}"]').bounding_box()
    page.mouse.click(track["x"] + 0.75 * track["width"], track["y"] + track["height"] / 2)
    assert wait_for(lambda: abs(session.snapshot().config.swarm.v_ref - 15.0) < 1.0)
    assert changes[-1]["swarm.v_ref"] == session.snapshot().config.swarm.v_ref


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


@pytest.mark.slow  # about 15 s; tests/test_viewer_mission.py flies missions without a browser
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
    assert wait_for(lambda: shows_a_scene(page), 30, poll=0.5)
    # the flown mission downloads as a page that plays offline (viser offers a link first)
    page.get_by_role("button", name="Export mission HTML").click()
    link = page.get_by_role("link", name=re.compile(r"\.html"))
    with page.expect_download(timeout=TIMEOUT) as download:
        link.click(timeout=TIMEOUT)
    assert download.value.suggested_filename.endswith(".html")
    with open(download.value.path(), "rb") as page_file:
        assert b"<html" in page_file.read(2000).lower()


def test_reset_after_play_keeps_the_chosen_speed(page_and_viewer):
    page, viewer = page_and_viewer
    session = viewer.session
    assert wait_for(lambda: session.status()["time"] > 6.0, 60)  # played a while at 1x
    generation = session.status()["generation"]
    page.get_by_role("button", name="Reset").click()
    assert wait_for(lambda: session.status()["generation"] > generation)
    reset_seen = time.monotonic()  # within a poll of the reset, which restarted t at 0
    window = 5.0  # the measuring window of wall time [s] the speed is read over
    wait_for(lambda: time.monotonic() - reset_seen >= window, window + 5)
    speed = session.status()["time"] / (time.monotonic() - reset_seen)
    assert 0.7 < speed < 1.3  # at 1x, not fast-forwarding to the time before the reset


def drones_in_view(viewer) -> bool:
    """Whether every drone projects inside the viewport of every presenter browser's camera
    (as the browser reports it: position, look-at point, up, vertical field of view, aspect)."""
    points = np.asarray(viewer.scene.drones.batched_positions, dtype=float)
    clients = list(viewer.server.get_clients().values())
    if not clients or len(points) == 0:
        return False
    for client in clients:
        camera = client.camera
        eye = np.asarray(camera.position, dtype=float)
        forward = np.asarray(camera.look_at, dtype=float) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(camera.up_direction, dtype=float))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        rel = points - eye
        depth = rel @ forward
        if np.any(depth <= 0.0):
            return False
        tan_y = np.tan(camera.fov / 2.0)
        x = (rel @ right) / (depth * tan_y * camera.aspect)
        y = (rel @ up) / (depth * tan_y)
        if np.any(np.abs(x) > 1.0) or np.any(np.abs(y) > 1.0):
            return False
    return True


def test_the_follow_camera_keeps_every_drone_in_view(page_and_viewer):
    _, viewer = page_and_viewer
    assert viewer.options.follow  # following is the default
    assert wait_for(lambda: drones_in_view(viewer), 30)
    later = viewer.session.status()["time"] + 10.0
    assert wait_for(lambda: viewer.session.status()["time"] > later, 60)  # the swarm moved on
    assert wait_for(lambda: drones_in_view(viewer), 10)


def test_unticking_follow_leaves_the_camera_where_it_is(page_and_viewer):
    page, viewer = page_and_viewer
    assert wait_for(lambda: drones_in_view(viewer), 30)
    page.bring_to_front()
    # forced: the status lines above the tabs change height while the swarm flies, so the
    # tabs never hold still for Playwright's stability check
    page.get_by_role("tab", name="View").click(force=True)
    page.get_by_text("Follow the swarm", exact=True).click(force=True)
    assert wait_for(lambda: not viewer.options.follow, 10)
    (client,) = viewer.server.get_clients().values()

    def camera_now():
        return np.array([*client.camera.position, *client.camera.look_at], dtype=float)

    shown = [camera_now()]

    def settled() -> bool:  # 3 s of reports that agree: the last moves sent have arrived
        shown.append(camera_now())
        return len(shown) > 30 and np.allclose(shown[-30], shown[-1], atol=1e-6)

    assert wait_for(settled, 30, poll=0.1)
    resting, moved = shown[-1], viewer.scene.camera.last_move
    later = viewer.session.status()["time"] + 5.0  # the swarm flies on some 20 m
    assert wait_for(lambda: viewer.session.status()["time"] > later, 30)
    assert viewer.scene.camera.last_move == moved  # the server moved no camera
    assert np.allclose(camera_now(), resting, atol=1e-6)  # and the browser's stayed
    page.get_by_text("Follow the swarm", exact=True).click(force=True)
    assert wait_for(lambda: viewer.scene.camera.last_move > moved, 10)
    assert wait_for(lambda: not np.allclose(camera_now(), resting, atol=1e-3), 20)
