"""The presenter's lesson picker: the classroom demo, the ``lesson_*`` presets and the teacher's
own lessons by their titles, the chosen one's one-line description below, a button that starts
it at t = 0, and "Save as lesson", which writes the live settings down as a lesson of one's own.

A lesson is one idea (repulsion, alignment on and off, obstacles); starting one replaces the
live run as a reset does, so it starts calmly at the chosen speed.

The teacher's own lessons are preset files in a folder of the user's (:func:`lessons_folder`:
``SWARMLAB_LESSONS_DIR``, else ``$XDG_DATA_HOME/swarmlab/lessons``, else
``~/.local/share/swarmlab/lessons``), never in the installed package. Each is a TOML preset
that ``swarmlab run FILE.toml`` and :func:`sim.config.load_config` read.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import viser

from server.live import LiveSession
from server.studies import toml_out
from sim.config import Config, ConfigError, load_config, preset_names, validate_config

CLASSROOM = "classroom"
"""The preset a lesson starts from: the demo ``swarmlab serve`` opens on."""

LESSONS_DIR_VARIABLE = "SWARMLAB_LESSONS_DIR"
"""The environment variable naming the folder of the teacher's own lessons."""

log = logging.getLogger(__name__)


class Refused(ValueError):
    """A lesson that cannot be saved; the message says why, in words."""


@dataclass(frozen=True)
class Lesson:
    """A lesson preset: its preset (a shipped name or a file's path), title (the picker's
    label) and description."""

    preset: str
    title: str
    description: str


def lessons_folder() -> Path:
    """The folder of the teacher's own lessons (created when the first one is saved)."""
    chosen = os.environ.get(LESSONS_DIR_VARIABLE)
    if chosen:
        return Path(chosen).expanduser()
    data_home = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(data_home) / "swarmlab" / "lessons"


def shipped_lessons() -> list[Lesson]:
    """The classroom demo first, then the ``lesson_*`` presets in name order."""
    names = [CLASSROOM] + [n for n in preset_names() if n.startswith("lesson_")]
    found = []
    for name in names:
        config = load_config(name)
        found.append(Lesson(name, config.title or name, config.description))
    return found


def own_lessons(folder: Path) -> list[Lesson]:
    """The lessons saved in ``folder``, in file-name order; a file that does not load as a
    swarm preset is left out (and logged)."""
    if not folder.is_dir():
        return []
    found = []
    for path in sorted(folder.glob("*.toml")):
        try:
            config = load_config(path)
        except ConfigError as err:
            log.warning("lesson %s left out: %s", path, err)
            continue
        found.append(Lesson(str(path), config.title or path.stem, config.description))
    return found


def lessons(folder: Path | None = None) -> list[Lesson]:
    """The shipped lessons, then those saved in ``folder`` (if given) whose titles are new."""
    found = shipped_lessons()
    titles = {lesson.title for lesson in found}
    for lesson in own_lessons(folder) if folder is not None else []:
        if lesson.title not in titles:
            titles.add(lesson.title)
            found.append(lesson)
    return found


def file_stem(title: str) -> str:
    """The file name (without ``.toml``) of a lesson titled ``title``: lower case words
    joined by ``_``."""
    return "_".join(re.findall(r"[a-z0-9]+", title.lower()))


def lesson_data(config: Config) -> dict[str, Any]:
    """``config`` as a preset's tables: its JSON form without unset values (TOML has no
    'none'; an unset value left out is its default, checked by :func:`save_lesson`)."""

    def strip(node: dict[str, Any]) -> dict[str, Any]:
        return {
            key: strip(value) if isinstance(value, dict) else value
            for key, value in node.items()
            if value is not None
        }

    return strip(config.model_dump(mode="json"))


def save_lesson(config: Config, title: str, description: str, folder: Path) -> tuple[Path, Config]:
    """Write ``config`` titled ``title`` as a lesson file in ``folder``; its path and the
    configuration it holds (``config`` with that title and description).

    A lesson saved earlier under the same title is replaced.

    Raises:
        Refused: for an empty title, a title of a shipped lesson or preset, or settings a
            preset cannot hold (nothing is left behind then).
    """
    title, description = title.strip(), description.strip()
    if not title:
        raise Refused("A lesson needs a title: type one in the box Title.")
    stem = file_stem(title)
    shipped = {lesson.title.casefold() for lesson in shipped_lessons()}
    if title.casefold() in shipped or stem in preset_names("all"):
        raise Refused(f"“{title}” is the title of a lesson that comes with SwarmLab: pick another.")
    if not stem:
        raise Refused(f"“{title}” has no letter or digit to name the lesson's file: add one.")
    data = {**config.model_dump(mode="json"), "title": title, "description": description}
    try:
        wanted = validate_config(data)
    except ConfigError as err:
        raise Refused(f"This title or description cannot be saved: {err}") from None
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{stem}.toml"
    text = "# A lesson saved from the viewer's live settings\n" + toml_out.dumps(
        lesson_data(wanted)
    )
    temporary = path.with_suffix(".toml.part")
    temporary.write_text(text, encoding="utf-8")
    try:
        written = load_config(temporary)
    except ConfigError:
        written = None
    if written != wanted:
        temporary.unlink(missing_ok=True)
        raise Refused("These settings cannot be written down as a lesson file.")
    temporary.replace(path)
    return path, wanted


class LessonPicker:
    """A dropdown of lessons, the chosen one's description and "Start this lesson", then the
    title and description of a new lesson and "Save as lesson".

    ``notify(client, message)`` shows a refusal (a lesson that cannot be built or saved) to
    the browser that pressed the button (``Viewer.notify``). ``folder`` holds the teacher's
    own lessons (default :func:`lessons_folder`).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        session: LiveSession,
        notify: Callable[[viser.ClientHandle | None, str], None],
        folder: Path | None = None,
    ) -> None:
        self._session = session
        self._notify = notify
        self.folder = lessons_folder() if folder is None else folder
        self._lessons = {lesson.title: lesson for lesson in lessons(self.folder)}
        titles = list(self._lessons)
        current = session.config.title
        self.dropdown = gui.add_dropdown(
            "Lesson",
            titles,
            initial_value=current if current in self._lessons else titles[0],
            hint="A ready scenario of one idea; Start replaces the running swarm",
        )
        self.description = gui.add_markdown(self._text())
        self.start = gui.add_button("Start this lesson", icon=viser.Icon.SCHOOL)
        self.dropdown.on_update(lambda _: self._show())
        self.start.on_click(lambda event: self.begin(event.client))
        with gui.add_folder("Save as lesson", expand_by_default=False):
            gui.add_markdown("The swarm as it flies now, as a lesson of your own in this list.")
            self.new_title = gui.add_text("Title", "", hint="The lesson's name in the list")
            self.new_description = gui.add_text(
                "Description", "", multiline=True, hint="What the class should notice"
            )
            self.save = gui.add_button("Save as lesson", icon=viser.Icon.DEVICE_FLOPPY)
            self.saved = gui.add_markdown("")
        self.save.on_click(lambda event: self.save_live(event.client))

    @property
    def chosen(self) -> Lesson:
        """The lesson the dropdown shows."""
        return self._lessons[self.dropdown.value]

    def begin(self, client: viser.ClientHandle | None = None) -> Config | None:
        """Start the chosen lesson at t = 0; the configuration started (None: refused)."""
        try:
            config = load_config(self.chosen.preset)
            self._session.reset(config)
        except ConfigError as err:
            self._notify(client, f"{self.chosen.title}: {err}")
            return None
        return config

    def save_live(self, client: viser.ClientHandle | None = None) -> Path | None:
        """Save the live settings under the typed title and description, list the lesson and
        choose it; its file (None: refused, in words, to ``client``)."""
        try:
            path, saved = save_lesson(
                self._session.config,
                str(self.new_title.value),
                str(self.new_description.value),
                self.folder,
            )
        except (Refused, OSError) as err:
            self._notify(client, f"Not saved: {err}")
            return None
        self.reload()
        self.dropdown.value = saved.title
        self.saved.content = f"Saved **{saved.title}** in `{path}`."
        return path

    def reload(self) -> None:
        """Read the lessons again (shipped and saved); the dropdown keeps its choice."""
        self._lessons = {lesson.title: lesson for lesson in lessons(self.folder)}
        self.dropdown.options = list(self._lessons)
        self._show()

    def _show(self) -> None:
        self.description.content = self._text()

    def _text(self) -> str:
        return f"*{self.chosen.description}*" if self.chosen.description else ""
