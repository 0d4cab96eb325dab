"""The presenter's lesson picker: every lesson preset by its title, a plain description, and
"Start this lesson" replacing the live run at t = 0 (also from a browser)."""

import math
import re
import shutil

import pytest
import viser

from server.live import LiveSession
from server.viewer.lessons import CLASSROOM, LessonPicker, lessons
from sim.config import ConfigError, load_config, preset_names
from tests.helpers import CHROMIUM, launch_chromium, open_viewer_page, wait_for

SNAKE = re.compile(r"\b[a-z]+_[a-z0-9_]+\b")


def test_the_picker_lists_the_classroom_then_every_lesson_preset():
    found = lessons()
    assert found[0].preset == CLASSROOM
    assert [lesson.preset for lesson in found[1:]] == [
        n for n in preset_names() if n.startswith("lesson_")
    ]
    assert len({lesson.title for lesson in found}) == len(found)  # titles pick one each


@pytest.mark.parametrize("lesson", lessons(), ids=lambda lesson: lesson.preset)
def test_a_lesson_is_described_in_plain_words(lesson):
    assert lesson.description and "\n" not in lesson.description
    assert SNAKE.findall(lesson.description) == []  # no config key on a projector


@pytest.fixture
def picker():
    config = load_config(None, {"swarm.nb_agents": 6, "map.enabled": False, "sim.end_time": 60})
    session = LiveSession(config, speed=math.inf)
    session.start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    refusals = []
    picker = LessonPicker(server.gui, session, lambda client, message: refusals.append(message))
    yield picker, session, refusals
    server.stop()
    session.stop()


def test_start_replaces_the_live_run_with_the_chosen_lesson_at_t0(picker):
    picker, session, refusals = picker
    assert picker.dropdown.value == lessons()[0].title  # the running swarm is no lesson
    assert wait_for(lambda: session.status()["time"] > 1.0, 120)  # a cold start compiles first
    picker.dropdown.value = "Lesson: repulsion"
    assert picker.description.content.strip("*") == picker.chosen.description
    started = picker.begin()
    assert started is not None and refusals == []
    assert session.config.title == "Lesson: repulsion"
    assert session.config.swarm.nb_agents == load_config("lesson_repulsion").swarm.nb_agents
    assert session.status()["generation"] == 1


def test_a_lesson_that_cannot_be_built_is_refused_in_words(picker, monkeypatch):
    picker, session, refusals = picker

    def broken(name):
        raise ConfigError("swarm.nb_agents: cannot place the agents")

    monkeypatch.setattr("server.viewer.lessons.load_config", broken)
    assert picker.begin() is None
    assert refusals and refusals[0].startswith(picker.chosen.title)
    assert session.status()["generation"] == 0  # the running swarm is untouched


@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium")
def test_a_lesson_starts_from_the_presenters_panel(viewer):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        chromium = launch_chromium(p)
        try:
            page = open_viewer_page(chromium, viewer.url)
            page.get_by_text("Lessons", exact=True).click(timeout=30_000)  # collapsed at first
            page.get_by_role("combobox", name="Lesson", exact=True).click(timeout=30_000)
            page.get_by_role("option", name="Lesson: obstacles").click(timeout=30_000)
            page.get_by_text("trunks", exact=False).wait_for(timeout=30_000)
            page.get_by_role("button", name="Start this lesson").click(timeout=30_000)
            assert wait_for(lambda: viewer.session.config.title == "Lesson: obstacles", 30)
        finally:
            chromium.close()
