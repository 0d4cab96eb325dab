"""The presenter's lesson picker: every lesson preset by its title, a plain description, and
"Start this lesson" replacing the live run at t = 0 (also from a browser); "Save as lesson"
writing the live settings as a lesson of the teacher's own folder."""

import math
import re
import shutil
from pathlib import Path

import pytest
import viser

from server.live import LiveSession
from server.viewer.lessons import (
    CLASSROOM,
    LESSONS_DIR_VARIABLE,
    LessonPicker,
    lessons,
    lessons_folder,
)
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
def panel(tmp_path):
    """A live session of 6 drones, a viser server and a maker of lesson pickers on them that
    save into ``tmp_path``; the refusals they showed."""
    config = load_config(None, {"swarm.nb_agents": 6, "map.enabled": False, "sim.end_time": 60})
    session = LiveSession(config, speed=math.inf)
    session.start()
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    refusals = []

    def make() -> LessonPicker:
        notify = lambda client, message: refusals.append(message)  # noqa: E731
        return LessonPicker(server.gui, session, notify, tmp_path)

    yield make, session, refusals
    server.stop()
    session.stop()


@pytest.fixture
def picker(panel):
    make, session, refusals = panel
    return make(), session, refusals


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


def test_the_live_settings_saved_as_a_lesson_start_the_same_swarm(panel, tmp_path):
    make, session, refusals = panel
    picker = make()
    live = session.set_params({"vasarhelyi.p_rep": 0.07})  # a live change the lesson keeps
    picker.new_title.value = "Springs, softer"
    picker.new_description.value = "A softer repulsion gain: the swarm spreads slowly."
    path = picker.save_live()
    assert refusals == [] and path is not None and path.parent == tmp_path
    wanted = live.model_copy(
        update={"title": "Springs, softer", "description": picker.new_description.value}
    )
    assert load_config(path) == wanted  # the file alone gives the live swarm back
    assert picker.dropdown.value == "Springs, softer"  # listed and chosen at once
    assert "Springs, softer" in picker.saved.content

    again = make()  # a new panel reads the folder again
    again.dropdown.value = "Springs, softer"
    assert again.description.content.strip("*") == wanted.description
    assert again.begin() == wanted and session.config == wanted
    assert session.status()["generation"] == 1


@pytest.mark.parametrize(
    ("title", "words"),
    [
        ("", "needs a title"),
        ("   ", "needs a title"),
        ("Lesson: repulsion", "comes with SwarmLab"),
        ("lesson: REPULSION", "comes with SwarmLab"),
        ("Classroom", "comes with SwarmLab"),
        ("Open sky", "comes with SwarmLab"),
        ("?!", "no letter or digit"),
    ],
)
def test_a_lesson_without_title_or_over_a_shipped_one_is_refused_in_words(
    picker, tmp_path, title, words
):
    picker, _, refusals = picker
    picker.new_title.value = title
    assert picker.save_live() is None
    assert len(refusals) == 1 and words in refusals[0]
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_a_lesson_saved_again_under_its_title_replaces_the_first(picker, tmp_path):
    picker, session, refusals = picker
    picker.new_title.value = "My swarm"
    first = picker.save_live()
    session.set_params({"vasarhelyi.p_rep": 0.09})
    assert picker.save_live() == first and refusals == []
    assert load_config(first).vasarhelyi.p_rep == 0.09
    assert list(picker.dropdown.options).count("My swarm") == 1


def test_the_lessons_folder_is_the_setting_or_the_users_data_folder(monkeypatch, tmp_path):
    monkeypatch.setenv(LESSONS_DIR_VARIABLE, str(tmp_path / "mine"))
    assert lessons_folder() == tmp_path / "mine"
    monkeypatch.delenv(LESSONS_DIR_VARIABLE)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    assert lessons_folder() == tmp_path / "swarmlab" / "lessons"
    monkeypatch.delenv("XDG_DATA_HOME")
    assert lessons_folder() == Path.home() / ".local" / "share" / "swarmlab" / "lessons"


def test_a_file_in_the_lessons_folder_that_does_not_load_is_left_out(tmp_path):
    (tmp_path / "broken.toml").write_text("[swarm]\nnb_agents = -3\n", encoding="utf-8")
    (tmp_path / "fine.toml").write_text('title = "Fine"\n', encoding="utf-8")
    titles = [lesson.title for lesson in lessons(tmp_path)]
    assert titles[-1] == "Fine" and len(titles) == len(lessons()) + 1
