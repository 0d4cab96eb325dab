"""Single-drone missions in the viewer: the Drone tab's form, the background run, the replay.

The Drone tab is SwarmLab's drone GUI (spec §18.2): a mission preset, then the drone type,
guidance level, path type, follower path, wind and gust levels, map, duration and seed. Every
change is validated with ``load_mission(preset, overrides)``; a refused value is reported in a
notification naming the field and the widget goes back to the old value. "Fly mission" computes
the mission in a background thread (a new request or "Cancel" stops the previous one at its next
sample) and the frame loop then shows the record as a replay: :class:`MissionReplay` adapts a
:class:`~sim.mission.MissionRecord` to what the scene and the state plots draw.

As in the other tabs, everything shown is words: the labels are the fields' titles, choices and
presets are words (a preset by its title) mapped back to their names, refusals name titles.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import viser
from pydantic import BaseModel

from server.labels import humanise
from server.viewer.controls import (
    Choices,
    Notify,
    config_value,
    field_bounds,
    field_hint,
    field_label,
    format_number,
    option_word,
    plain_message,
    pretty_unit,
    same_value,
)
from server.viewer.frames import euler_to_quaternion
from server.viewer.source import FloatArray, Timeline
from sim._params import title_of, unit_of
from sim.config import ConfigError, MapParams, preset_names
from sim.mission import MissionConfig, MissionRecord, load_mission, run_mission, validate_mission
from sim.mission.config import MissionParams, MissionSimParams
from sim.mission.guidance.chain import Plan

log = logging.getLogger(__name__)

DEFAULT_PRESET = "mission_controller"
"""The preset the Drone tab opens on (SwarmLab's GUI default: quadcopter, controller)."""

FORM_FIELDS: tuple[tuple[str, type[BaseModel], str | None], ...] = (
    ("mission.drone", MissionParams, None),
    ("mission.guidance", MissionParams, None),
    ("mission.path", MissionParams, None),
    ("mission.follower_path", MissionParams, None),
    ("mission.wind_level", MissionParams, None),
    ("mission.gust_level", MissionParams, None),
    ("map.enabled", MapParams, "City buildings"),
    ("sim.end_time", MissionSimParams, None),
    ("sim.seed", MissionSimParams, None),
)
"""The Drone tab's controls: config key, the model holding the field, the title when it is
not the field's own (None)."""

HINTS = {
    "mission.path": " (read by the path manager and the path planner)",
    "mission.follower_path": " (read by the path follower)",
}


class MissionReplay(Timeline):
    """A finished mission as the viewer draws it.

    Attributes:
        record: the mission's record; config: its validated configuration; name: shown.
        time: (T,) sample times [s]; pos: (T, 3) NED [m]; attitude: (T, 4) body-to-NED
            quaternions (w first); key: identifies this replay's scene.
    """

    _counter = 0

    def __init__(self, record: MissionRecord, name: str) -> None:
        if len(record.time) == 0:
            raise ConfigError(f"{name}: the mission has no samples")
        self.record = record
        self.name = name
        self.config: MissionConfig = validate_mission(record.config)
        self.time = np.asarray(record.time, dtype=np.float64)
        s = record.states
        self.pos: FloatArray = np.stack([s["pn"], s["pe"], s["pd"]], axis=1)
        self.attitude: FloatArray = euler_to_quaternion(
            np.stack([s["phi"], s["theta"], s["psi"]], axis=1)
        )
        MissionReplay._counter += 1
        self.key = ("mission", MissionReplay._counter)

    @property
    def drone(self) -> str:
        """The drone type: "quadcopter" or "fixed_wing"."""
        return self.config.mission.drone

    def plan_at(self, k: int) -> int | None:
        """Index of the plan in use at sample ``k`` (the last made by then), None if none."""
        made = [p.time for p in self.record.plans]
        if not made:
            return None
        return max(int(np.searchsorted(made, self.time[k], side="right")) - 1, 0)

    def plan(self, index: int) -> Plan:
        """Plan ``index`` of the record."""
        return self.record.plans[index]

    def summary(self) -> str:
        """One line in words: what was flown, for how long, how fast it was computed."""
        m = self.config.mission
        word = option_word
        path = f" ({word(m.path)})" if m.guidance in ("path_manager", "path_planner") else ""
        if m.guidance == "path_follower":
            path = f" ({word(m.follower_path)})"
        r = self.record
        return (
            f"**{self.name}**: {word(m.drone)}, {word(m.guidance).lower()}{path},"
            f" wind {m.wind_level:g} %, gusts {m.gust_level:g} %; {r.sim_seconds:.1f} s simulated"
            f" in {r.wall_seconds:.1f} s (RTF {r.rtf:.3f}), {self.n_frames} samples."
        )


# --------------------------------------------------------------------------------------------
# Computing in the background


@dataclass
class MissionJob:
    """One requested mission: its config, shown name, requesting browser, progress, cancel."""

    config: MissionConfig
    name: str
    client: viser.ClientHandle | None
    cancelled: threading.Event = field(default_factory=threading.Event)
    done: int = 0
    total: int = 1
    thread: threading.Thread | None = None


@dataclass(frozen=True)
class MissionOutcome:
    """What a finished job produced: a record, or the error that stopped it."""

    job: MissionJob
    record: MissionRecord | None
    error: str | None


class MissionRunner:
    """Computes one mission at a time in a daemon thread; outcomes queue in ``outcomes``."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._job: MissionJob | None = None
        self.outcomes: collections.deque[MissionOutcome] = collections.deque(maxlen=8)

    def start(
        self, config: MissionConfig, name: str, client: viser.ClientHandle | None = None
    ) -> MissionJob:
        """Cancel the running job, if any, and start computing ``config``."""
        job = MissionJob(config, name, client, total=config.sim.n_steps)
        job.thread = threading.Thread(
            target=self._run, args=(job,), name="viewer-mission", daemon=True
        )
        with self._lock:
            if self._job is not None:
                self._job.cancelled.set()
            self._job = job
        job.thread.start()
        return job

    def cancel(self) -> None:
        """Stop the running job at its next sample (its result is dropped)."""
        with self._lock:
            if self._job is not None:
                self._job.cancelled.set()
                self._job = None

    def stop(self, timeout: float = 5.0) -> None:
        """Cancel and wait for the running job's thread."""
        with self._lock:
            job = self._job
        self.cancel()
        if job is not None and job.thread is not None:
            job.thread.join(timeout)

    def progress(self) -> tuple[MissionJob, float] | None:
        """The running job and its fraction done, None when idle."""
        with self._lock:
            job = self._job
        return None if job is None else (job, job.done / max(job.total, 1))

    def _run(self, job: MissionJob) -> None:
        def progress(done: int, total: int) -> None:
            job.done, job.total = done, total

        record, error = None, None
        try:
            record = run_mission(job.config, progress=progress, cancel=job.cancelled.is_set)
        except ConfigError as err:
            error = str(err)
        except Exception as err:  # a failing mission must not end the viewer
            log.exception("mission failed")
            error = f"the mission failed: {err!r}"
        with self._lock:
            if job.cancelled.is_set():
                return
            if self._job is job:
                self._job = None
        self.outcomes.append(MissionOutcome(job, record, error))


# --------------------------------------------------------------------------------------------
# The form


@dataclass
class FormControl:
    """One config key's widget (``choices``: the words of a dropdown)."""

    key: str
    handle: viser.GuiInputHandle[Any]
    integer: bool = False
    choices: Choices | None = None
    title: str = ""
    unit: str = ""

    def read(self) -> Any:
        """The widget's value as the config holds it."""
        value = self.handle.value
        if self.choices is not None:
            return self.choices.value(value)
        return int(value) if self.integer else value

    def shown(self, value: Any) -> Any:
        """What the widget shows for config value ``value``."""
        return self.choices.word(value) if self.choices is not None else value

    def describe(self, value: Any) -> str:
        """``value`` in words."""
        if self.choices is not None:
            return self.choices.word(value)
        if isinstance(value, bool):
            return "on" if value else "off"
        return format_number(value, self.unit)


def preset_title(name: str) -> str:
    """A mission preset's title (its name in words when it has none)."""
    try:
        return load_mission(name).title or humanise(name)
    except ConfigError:
        return humanise(name)


class MissionForm:
    """The Drone tab's mission controls and the configuration they describe.

    Args:
        gui: where to add widgets; notify: shows a refusal to a browser (None: every browser).
    """

    def __init__(self, gui: viser.GuiApi, notify: Notify) -> None:
        self._notify = notify
        self._lock = threading.RLock()
        self._quiet = False
        self.preset = DEFAULT_PRESET
        self.overrides: dict[str, Any] = {}
        self.config = load_mission(self.preset)
        self.last_error: str | None = None
        self.presets = Choices(preset_names("mission"), preset_title)
        self.preset_box = gui.add_dropdown(
            "Mission",
            self.presets.words,
            initial_value=self.presets.word(self.preset),
            hint="A shipped mission preset; the controls below change it",
        )
        self.about = gui.add_markdown("")
        self.controls = {
            key: self._add(gui, key, model, title) for key, model, title in FORM_FIELDS
        }
        self.preset_box.on_update(
            lambda event: self.choose_preset(
                self.presets.value(self.preset_box.value), event.client
            )
        )
        for control in self.controls.values():
            control.handle.on_update(lambda event, c=control: self._changed(c, event.client))
        self._show_all()

    @property
    def name(self) -> str:
        """The mission's name: the preset's title, marked when controls changed it."""
        return self.presets.word(self.preset) + (" (modified)" if self.overrides else "")

    def _add(
        self, gui: viser.GuiApi, key: str, model: type[BaseModel], title: str | None
    ) -> FormControl:
        name = key.split(".")[-1]
        info = model.model_fields[name]
        unit = pretty_unit(unit_of(model, name))
        title = title or title_of(model, name)
        label = f"{title} [{unit}]" if unit else title
        if title == title_of(model, name):
            label = field_label(model, name)
        hint = field_hint(f"{info.description or title}{HINTS.get(key, '')}")
        value = config_value(self.config, key)
        kind = info.annotation
        if typing.get_origin(kind) is Literal:
            choices = Choices(typing.get_args(kind))
            handle = gui.add_dropdown(
                label, choices.words, initial_value=choices.word(value), hint=hint
            )
            return FormControl(key, handle, choices=choices, title=title)
        if kind is bool:
            return FormControl(key, gui.add_checkbox(label, bool(value), hint=hint), title=title)
        low, high, _, _ = field_bounds(info)
        integer = kind is int
        if high - low <= 1000:
            handle = gui.add_slider(
                label, min=low, max=high, step=1.0, initial_value=value, hint=hint
            )
            return FormControl(key, handle, title=title, unit=unit)
        number = gui.add_number(
            label,
            value,
            min=low if math.isfinite(low) else None,
            max=high if math.isfinite(high) else None,
            step=1 if integer else None,
            hint=hint,
        )
        return FormControl(key, number, integer, title=title, unit=unit)

    def choose_preset(self, name: str, client: viser.ClientHandle | None = None) -> None:
        """Start over from preset ``name``: its values are shown, the changes forgotten."""
        with self._lock:
            try:
                config = load_mission(name)
            except ConfigError as err:
                self._refuse(client, str(err))
                self._display(self.preset_box, self.presets.word(self.preset))
                return
            self.preset, self.overrides, self.config = name, {}, config
            self._show_all()

    def set(self, key: str, value: Any, client: viser.ClientHandle | None = None) -> bool:
        """Change ``key`` to ``value`` if the mission stays valid; True if accepted."""
        with self._lock:
            current = config_value(self.config, key)
            if same_value(value, current):
                return True
            changes = {**self.overrides, key: value}
            try:
                config = load_mission(self.preset, changes)
            except ConfigError as err:
                self._refuse(client, str(err))
                control = self.controls[key]
                self._display(control.handle, control.shown(current))
                return False
            self.overrides, self.config = changes, config
            self._show_all()
            return True

    def _changed(self, control: FormControl, client: viser.ClientHandle | None) -> None:
        if self._quiet:
            return
        self.set(control.key, control.read(), client)

    def _refuse(self, client: viser.ClientHandle | None, message: str) -> None:
        """Keep ``message`` (it names the config key) and show it in words."""
        self.last_error = message
        self._notify(client, plain_message(message))

    def _display(self, handle: viser.GuiInputHandle[Any], value: Any) -> None:
        self._quiet = True
        try:
            handle.value = value
        finally:
            self._quiet = False

    def _show_all(self) -> None:
        for key, control in self.controls.items():
            value = config_value(self.config, key)
            if not same_value(control.read(), value):
                self._display(control.handle, control.shown(value))
        if self.preset_box.value != self.presets.word(self.preset):
            self._display(self.preset_box, self.presets.word(self.preset))
        text = f"**{self.config.title}**" if self.config.title else ""
        if self.overrides:
            changes = []
            for key, value in self.overrides.items():
                control = self.controls.get(key)
                if control is None:
                    changes.append(plain_message(f"{key}: {value}"))
                else:
                    changes.append(f"{control.title}: {control.describe(value)}")
            text += " · changed: " + ", ".join(changes)
        self.about.content = text
