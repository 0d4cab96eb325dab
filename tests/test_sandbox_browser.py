"""Students' sandboxes in headless Chromium (Playwright, Debian's chromium): the audience page
has no shared controls and, with the Class folder's switch on, the button "My own swarm"; a
sandbox changes only its owner's scene and panel (two browser contexts).

Results are checked on the engine's side and in the page's text, not in pixels. The swarm is
small and has no forest, so that two WebGL pages start on a small, busy machine. Set
``SWARMLAB_SCREENSHOTS=DIR`` to run the 40-agent classroom demo instead and keep screenshots
of the audience page and of a sandbox there.
"""

import os
import shutil
from pathlib import Path

import pytest

from server.access import AccessPolicy
from server.live import LiveSession
from server.viewer import Viewer
from server.viewer.audience import OWN_LABEL, OWN_SWARM, WATCHING
from server.viewer.sandbox_panel import BACK, OWN_ROOT
from sim.config import load_config
from tests.helpers import CHROMIUM, launch_chromium, wait_for

playwright = pytest.importorskip("playwright.sync_api")
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium"),
]
TIMEOUT = 60_000  # ms (a second WebGL page starts slowly on a busy machine)
TOKEN = "presenter-secret"
SHARED_CONTROLS = ("Play", "Pause", "Reset", "Apply and restart", "Save live run to the store")


@pytest.fixture(scope="module")
def browser():
    with playwright.sync_playwright() as p:
        chromium = launch_chromium(p)
        yield chromium
        chromium.close()


@pytest.fixture
def viewer():
    if os.environ.get("SWARMLAB_SCREENSHOTS"):
        config = load_config("classroom")
    else:
        small = {"swarm.nb_agents": 12, "map.enabled": False, "sim.end_time": 600}
        config = load_config(None, small)
    session = LiveSession(config, speed=1.0)
    session.start()
    viewer = Viewer(session, port=0, policy=AccessPolicy(TOKEN, "anyone"))
    viewer.start()
    yield viewer
    viewer.stop()
    session.stop()


def student(browser, viewer, size=(1100, 700)):
    """A new audience page (its own browser context) of ``size`` [px], once its panel shows."""
    page = browser.new_context(viewport={"width": size[0], "height": size[1]}).new_page()
    page.set_default_timeout(TIMEOUT)
    page.goto(viewer.url)
    page.get_by_text(WATCHING, exact=False).wait_for(timeout=TIMEOUT)
    return page


def screenshot(page, name: str) -> None:
    """Keep a screenshot in ``SWARMLAB_SCREENSHOTS`` (if set), once the scene is drawn."""
    folder = os.environ.get("SWARMLAB_SCREENSHOTS")
    if folder:
        page.locator("canvas").first.wait_for(timeout=TIMEOUT)
        page.screenshot(path=str(Path(folder) / name))


def input_of(page, label):
    """The text box of a viser input (a slider's number box) by its label."""
    return (
        page.locator("label", has_text=label)
        .locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]")
        .get_by_role("textbox")
    )


def test_the_audience_page_has_no_shared_controls_and_the_switch_adds_my_own_swarm(browser, viewer):
    page = student(browser, viewer)
    try:
        for name in (*SHARED_CONTROLS, OWN_SWARM):
            assert page.get_by_role("button", name=name).count() == 0, name
        viewer.classroom.sandbox_switch.value = True  # the presenter's Class folder
        page.get_by_role("button", name=OWN_SWARM).wait_for(timeout=TIMEOUT)
        for name in SHARED_CONTROLS:
            assert page.get_by_role("button", name=name).count() == 0, name
        screenshot(page, "classroom-audience.png")
        viewer.classroom.sandbox_switch.value = False
        page.get_by_role("button", name=OWN_SWARM).wait_for(state="hidden", timeout=TIMEOUT)
    finally:
        page.context.close()


def test_a_sandbox_changes_only_its_owners_scene(browser, viewer):
    viewer.classroom.sandbox_switch.value = True
    watcher = student(browser, viewer, (700, 500))  # small: two WebGL pages on a small machine
    owner = student(browser, viewer)
    try:
        owner.get_by_role("button", name=OWN_SWARM).click()
        owner.get_by_role("button", name=BACK).wait_for(timeout=TIMEOUT)
        owner.get_by_text(OWN_LABEL).wait_for(timeout=TIMEOUT)
        (box,) = viewer.sandboxes.sandboxes()
        clients = viewer.audience.server.get_clients()
        mine = clients[box.owner]
        (theirs,) = (c for cid, c in clients.items() if cid != box.owner)
        assert wait_for(lambda: mine.scene.get_handle_by_name(OWN_ROOT + "/drones") is not None)
        assert theirs.scene.get_handle_by_name(OWN_ROOT + "/drones") is None
        owner.get_by_text(WATCHING, exact=False).wait_for(state="hidden", timeout=TIMEOUT)
        assert watcher.get_by_text(WATCHING, exact=False).is_visible()
        assert watcher.get_by_role("button", name=BACK).count() == 0
        # the owner's controls change the sandbox only
        demo_speed = viewer.session.config.swarm.v_ref
        box_speed = input_of(owner, "Reference speed")
        box_speed.fill(str(demo_speed + 2.0))
        box_speed.press("Enter")
        assert wait_for(lambda: box.session.config.swarm.v_ref == demo_speed + 2.0)
        assert viewer.session.config.swarm.v_ref == demo_speed
        assert wait_for(lambda: box.session.status()["time"] > 1.0)
        screenshot(owner, "classroom-sandbox.png")
        owner.get_by_role("button", name=BACK).click()
        owner.get_by_text(WATCHING, exact=False).wait_for(timeout=TIMEOUT)
        assert wait_for(lambda: viewer.sandboxes.sandboxes() == [])
        assert mine.scene.get_handle_by_name(OWN_ROOT + "/drones") is None
    finally:
        owner.context.close()
        watcher.context.close()
