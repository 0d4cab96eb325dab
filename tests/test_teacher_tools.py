"""The presenter's tools for the projector: the join code shown large (its QR code holds the
join link)."""

import base64
import io
import re
import shutil

import numpy as np
import pytest
import segno
import viser
from PIL import Image

from server.access import AccessPolicy
from server.viewer.classroom import PIXELS_PER_MODULE, QUIET_ZONE, ClassroomPanel, join_code
from sim.config import load_config
from tests.helpers import CHROMIUM, launch_chromium, open_viewer_page, running_viewer, wait_for

TOKEN = "presenter-secret"
CODE = "ABC234"
JOIN_URL = f"http://192.168.1.20:8080/?join={CODE}"


def modules_of(png: bytes) -> np.ndarray:
    """The dark (True) and light modules of a QR code drawn at whole pixels per module with
    the standard quiet zone, read at each module's centre."""
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("L"))
    centre = PIXELS_PER_MODULE // 2
    sampled = pixels[centre::PIXELS_PER_MODULE, centre::PIXELS_PER_MODULE] < 128
    return sampled[QUIET_ZONE:-QUIET_ZONE, QUIET_ZONE:-QUIET_ZONE]


def shown_png(markup: str) -> bytes:
    """The PNG of the first data-URI image in ``markup``."""
    found = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', markup)
    assert found is not None, "no PNG image in the large view"
    return base64.b64decode(found.group(1))


@pytest.fixture
def server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def test_the_large_view_shows_a_qr_code_of_the_join_link_and_the_code_in_letters(server):
    class_panel = ClassroomPanel(server.gui, JOIN_URL)
    class_panel.show_large(server.gui)  # every presenter browser
    markup = class_panel.large_view.content
    expected = np.array(segno.make(JOIN_URL, error="m").matrix, dtype=bool)
    assert np.array_equal(modules_of(shown_png(markup)), expected)  # reads as the join link
    assert JOIN_URL in markup and f">{CODE}</div>" in markup


def test_the_join_code_is_read_from_the_link_and_a_link_without_one_has_none():
    assert join_code(JOIN_URL) == CODE
    assert join_code("http://192.168.1.20:8080/") is None


def test_no_large_view_without_a_join_link(server):
    panel = ClassroomPanel(server.gui, None)
    with pytest.raises(ValueError, match="no audience may join"):
        panel.show_large(server.gui)


@pytest.fixture
def guarded():
    """A viewer with a token in force and an audience admitted by join code."""
    config = load_config(None, {"swarm.nb_agents": 12, "map.enabled": False, "sim.end_time": 600})
    with running_viewer(config, AccessPolicy(TOKEN, "code", CODE)) as viewer:
        yield viewer


@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium")
def test_the_join_code_fills_the_presenters_screen_at_a_click(guarded):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        chromium = launch_chromium(p)
        try:
            page = open_viewer_page(chromium, f"{guarded.url}/?token={TOKEN}")
            page.get_by_role("button", name="Show the join code large").click(timeout=30_000)
            qr = page.get_by_role("img", name="QR code of the join link")
            qr.wait_for(timeout=30_000)
            box = qr.bounding_box()
            assert box is not None and box["height"] >= 0.5 * 800  # half the screen at least
            page.get_by_text(CODE, exact=True).wait_for(timeout=30_000)
            page.get_by_role("button", name="Close").click(timeout=30_000)
            assert wait_for(lambda: not qr.is_visible(), 30)
        finally:
            chromium.close()


@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium")
def test_presentation_mode_hides_the_panel_by_button_or_key_and_brings_it_back(viewer):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        chromium = launch_chromium(p)
        try:
            page = open_viewer_page(chromium, viewer.url)
            pause = page.get_by_role("button", name="Pause")
            show = page.get_by_role("button", name="Show panel (P)")
            page.get_by_role("button", name="Presentation mode").click(timeout=30_000)
            pause.wait_for(state="hidden", timeout=30_000)  # the panel is gone
            show.click(timeout=30_000)
            pause.wait_for(state="visible", timeout=30_000)
            assert not show.is_visible()
            page.keyboard.press("p")  # no text box has the keyboard
            pause.wait_for(state="hidden", timeout=30_000)
            show.wait_for(state="visible", timeout=30_000)
            page.keyboard.press("p")
            pause.wait_for(state="visible", timeout=30_000)
        finally:
            chromium.close()


@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium")
def test_a_short_video_of_the_scene_downloads_as_webm(viewer, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        chromium = launch_chromium(p)
        try:
            page = open_viewer_page(chromium, viewer.url)
            page.get_by_role("tab", name="Replay").click(timeout=30_000)
            recorder = page.get_by_role("button", name="Record a video (WebM)")
            recorder.wait_for(timeout=30_000)
            viewer.gui.video.length.value = 2.0
            with page.expect_download(timeout=60_000) as download:
                recorder.click()
            path = tmp_path / download.value.suggested_filename
            download.value.save_as(path)
        finally:
            chromium.close()
    data = path.read_bytes()
    assert path.suffix == ".webm" and data[:4] == b"\x1a\x45\xdf\xa3"  # a Matroska/WebM file
    assert len(data) > 1000
