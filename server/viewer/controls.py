"""GUI controls generated from the configuration models, bound to the live session.

Each control edits one dotted config key (``swarm.v_ref``). Its widget comes from the pydantic
field: a slider when both ends of its range are known, a number box otherwise, a checkbox for
booleans, a dropdown for choices; an optional number (``None`` allowed) gets a checkbox before
it, labelled with the field's ``toggle`` ("Limit the neighbourhood radius"), and shows only
while the checkbox is ticked. Everything a
person reads is plain words: the label is the field's title with its unit ("Reference speed
[m/s]"), choices are words ("Point mass", "Olfati-Saber", mapped back to the registry names
when applied), refusals name the title, and the hint is the field's description in words.
Keys declared live apply at once through ``session.set_params``; the others are collected and
applied by "Apply and restart" (their labels end in ⟳).

One range per control, for the slider, its number box and the check of a typed value. It
comes from the model: the field's ``gui_range`` (``x-gui-range``) when declared, else its
bounds. We declare a GUI range in the model rather than widen the sliders to the bounds
because the bounds are validation limits for presets and the REST API (a reference speed up
to 100 m/s, a distance up to 1000 m): a slider over them would be too coarse to use, while
the range a class needs sits beside the bounds it must stay inside (``sim._params.param``
checks that). A value in force outside the GUI range (set through the REST API) widens the
control's range to include it, so the slider shows it truthfully and the box never clips it.

A value typed into a number box applies once, when it is confirmed by Enter or by leaving the
box (``server.viewer.typed_entry``): the keystrokes never reach the session. A confirmed text
that is not a number, not whole where drones are counted, or out of range is refused with a
notification in words and the box shows the value in force again, which stays as it was. A
slider dragged applies at once.
"""

from __future__ import annotations

import math
import re
import threading
import types
import typing
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from functools import cache
from typing import Any, Literal

import annotated_types
import viser
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from server.labels import OPTION_WORDS, key_titles, option_word, pretty_unit
from server.live import LiveSession
from server.viewer.typed_entry import Refused, TypedEntry, parse_number
from sim._params import gui_range_of, is_live, title_of, toggle_of, unit_of
from sim.algorithms import known_algorithms
from sim.config import Config, ConfigError, apply_overrides, validate_config
from sim.dynamics import known_dynamics

Notify = Callable[[viser.ClientHandle | None, str], None]

REGISTRY_CHOICES: dict[str, Callable[[], list[str]]] = {
    "swarm.algorithm": known_algorithms,
    "swarm.dynamics": known_dynamics,
}

SNAKE = re.compile(r"\b[a-z][a-z0-9]*(?:_[a-z0-9]+)+\b")
"""A snake_case identifier (what a visible text must not hold)."""

_DOTTED = re.compile(r"\b[a-z][a-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)+\b")
_QUOTED = re.compile(r"'([A-Za-z0-9_]+)'")


def format_number(value: float | None, unit: str = "") -> str:
    """``6.0, "m/s"`` as ``"6 m/s"``."""
    if value is None:
        return "off"
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return f"{text} {unit}".strip()


class Choices:
    """The words a dropdown shows for ``values``, and the value of each word."""

    def __init__(self, values: Iterable[Any], words: Callable[[Any], str] = option_word) -> None:
        self.values = list(values)
        self.words: list[str] = []
        for value in self.values:
            word = words(value)
            while word in self.words:  # two values, one word: tell them apart
                word += "*"
            self.words.append(word)
        self._value = dict(zip(self.words, self.values, strict=True))

    def word(self, value: Any) -> str:
        """The word shown for ``value`` (a value not among the choices: in words too)."""
        for v, w in zip(self.values, self.words, strict=True):
            if v == value or str(v) == str(value):
                return w
        return option_word(value)

    def value(self, word: str) -> Any:
        """The value of a shown ``word`` (a raw value passes through)."""
        return self._value.get(word, word)


@cache
def _sections() -> set[str]:
    """The sections of Config and MissionConfig (``"swarm"``, ``"mission"``...)."""
    return {key.split(".", 1)[0] for key in key_titles() if "." in key}


@cache
def _name_titles() -> dict[str, str]:
    """Title of every field name (the first model that has it)."""
    out: dict[str, str] = {}
    for key, title in key_titles().items():
        out.setdefault(key.rsplit(".", 1)[-1], title)
    return out


def plain_message(text: str) -> str:
    """An engine message (``"swarm.v_ref: Input should be ..."``) in words: config keys and
    field names become titles, choice values words; no snake_case word is left."""

    def key(match: re.Match[str]) -> str:
        name = match.group(0)
        section, last = name.split(".", 1)[0], name.rsplit(".", 1)[-1]
        if name in key_titles():
            return key_titles()[name]
        if section in _sections() and last in _name_titles():
            return _name_titles()[last]
        return name  # not a config key ("e.g", "config.json")

    def quoted(match: re.Match[str]) -> str:
        value = match.group(1)
        return f"'{OPTION_WORDS[value]}'" if value in OPTION_WORDS else match.group(0)

    def word(match: re.Match[str]) -> str:
        name = match.group(0)
        return OPTION_WORDS.get(name) or _name_titles().get(name) or name.replace("_", " ")

    text = _DOTTED.sub(key, text)
    text = _QUOTED.sub(quoted, text)
    return SNAKE.sub(word, text)


# --------------------------------------------------------------------------------------------
# Ranges


def field_bounds(info: FieldInfo) -> tuple[float, float, bool, bool]:
    """(low, high, low exclusive, high exclusive); +-inf when unbounded."""
    low, high, low_open, high_open = -math.inf, math.inf, False, False
    for meta in info.metadata:
        if isinstance(meta, annotated_types.Ge):
            low = float(meta.ge)
        elif isinstance(meta, annotated_types.Gt):
            low, low_open = float(meta.gt), True
        elif isinstance(meta, annotated_types.Le):
            high = float(meta.le)
        elif isinstance(meta, annotated_types.Lt):
            high, high_open = float(meta.lt), True
    return low, high, low_open, high_open


@dataclass(frozen=True)
class Range:
    """The values a control accepts: from ``low`` to ``high``, each end included unless open."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, value: object) -> bool:
        if not isinstance(value, int | float) or not math.isfinite(value):
            return False
        tol = 1e-9 * max(1.0, abs(self.low), abs(self.high) if math.isfinite(self.high) else 1.0)
        above = value > self.low if self.low_open else value >= self.low - tol
        below = value < self.high if self.high_open else value <= self.high + tol
        return above and below

    def widened(self, value: float | None) -> Range:
        """This range grown to hold ``value`` (a value in force set elsewhere)."""
        if value is None or value in self:
            return self
        if value < self.low:
            return Range(float(value), self.high, False, self.high_open)
        return Range(self.low, float(value), self.low_open, False)

    def text(self, unit: str) -> str:
        """``"from 0 to 20 m/s"``, ``"more than 0 m/s"``..."""
        u = f" {unit}" if unit else ""
        low = f"more than {self.low:g}" if self.low_open else f"at least {self.low:g}"
        high = f"less than {self.high:g}" if self.high_open else f"at most {self.high:g}"
        if math.isfinite(self.low) and math.isfinite(self.high):
            if not (self.low_open or self.high_open):
                return f"from {self.low:g} to {self.high:g}{u}"
            return f"{low} and {high}{u}"
        if math.isfinite(self.low):
            return low + u
        if math.isfinite(self.high):
            return high + u
        return "a finite number"


def _out_of_range(title: str, unit: str, accepted: Range, v: Any, current: Any) -> str | None:
    """The refusal of ``v`` for the control ``title`` (None: accepted): out of ``accepted``
    widened to hold the value in force ``current``."""
    allowed = accepted.widened(current if isinstance(current, int | float) else None)
    if v in allowed:
        return None
    was = f" It stays at {format_number(current, unit)}." if current is not None else ""
    return (
        f"{title}: {format_number(v, unit)} is out of range; it must be {allowed.text(unit)}.{was}"
    )


def _nice_step(span: float, integer: bool) -> float:
    if integer:
        return 1
    return 10.0 ** math.floor(math.log10(span / 200.0)) if span > 0 else 0.01


def number_widget(
    model: type[BaseModel], name: str, info: FieldInfo, integer: bool
) -> tuple[Range, float | None]:
    """The range of a number control and its slider step (None: a number box).

    A slider's range is closed (its ends are values it can show); an open bound moves its end
    in by one step. A number box keeps the field's bounds, open or not.
    """
    declared = gui_range_of(model, name)
    bounds = Range(*declared) if declared is not None else Range(*field_bounds(info))
    if not (math.isfinite(bounds.low) and math.isfinite(bounds.high)):
        return bounds, None
    if bounds.high - bounds.low > 1000:
        return bounds, None
    step = _nice_step(bounds.high - bounds.low, integer)
    low = bounds.low + step if bounds.low_open else bounds.low
    high = bounds.high - step if bounds.high_open else bounds.high
    return Range(low, high), step


def _base_type(annotation: Any) -> tuple[Any, bool]:
    """(type without None, optional?)."""
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return args[0], len(args) < len(typing.get_args(annotation))
    return annotation, False


def field_hint(description: str, *, live: bool = True) -> str:
    """A field's description as its tooltip, in words: config keys and identifiers become
    titles, ``None`` (an optional number off) "off"; "applied by Apply and restart" when it
    waits for a restart."""
    text = re.sub(r"\bNone\b", "off", plain_message(description))
    return text if live else f"{text} · applied by Apply and restart"


def field_label(model: type[BaseModel], name: str, *, live: bool = True) -> str:
    """The label of field ``name``: its title and unit, ⟳ when it waits for a restart."""
    title = title_of(model, name)
    unit = pretty_unit(unit_of(model, name))
    label = f"{title} [{unit}]" if unit else title
    return label if live else f"{label} ⟳"


# --------------------------------------------------------------------------------------------
# Controls


@dataclass
class Control:
    """One config key's widgets: ``read()`` the GUI value, ``show(value)`` display a value.

    ``refuse(value, current)`` says in words why a GUI value is out of range (None: in
    range); ``describe(value)`` is a value in words ("6 m/s", "Point mass", "off");
    ``fit(value)`` sets a slider's ends for the value in force. ``box`` is the widget a
    value can be typed into, and ``parse(text)`` the value a text confirmed there stands for
    (raising :class:`~server.viewer.typed_entry.Refused`).
    """

    key: str
    live: bool
    read: Callable[[], Any]
    show: Callable[[Any], None]
    handles: list[viser.GuiInputHandle[Any]] = field(default_factory=list)
    title: str = ""
    refuse: Callable[[Any, Any], str | None] = lambda value, current: None
    describe: Callable[[Any], str] = str
    fit: Callable[[Any], None] = lambda value: None
    box: viser.GuiInputHandle[Any] | None = None
    parse: Callable[[str], Any] = str


def config_value(config: BaseModel, key: str) -> Any:
    """The value of dotted ``key`` in ``config``."""
    value: Any = config
    for part in key.split("."):
        value = getattr(value, part)
    return value


class ControlSet:
    """The generated controls of the running session and the restart-only edits pending.

    Args:
        gui: where to add widgets (``server.gui``).
        session: the live session the controls change.
        notify: shows a refusal to a browser (``None``: every browser).
    """

    def __init__(self, gui: viser.GuiApi, session: LiveSession, notify: Notify) -> None:
        self._gui = gui
        self._session = session
        self._notify = notify
        self._lock = threading.RLock()
        self._typed = TypedEntry(gui)
        self._quiet = False
        self._shown: dict[str, Any] = {}
        """Each control's value as last shown or handled: a control that reads otherwise holds
        a change whose callback has not run yet, which ``sync`` must not overwrite."""
        self.controls: dict[str, Control] = {}
        self.pending: dict[str, Any] = {}
        self.last_error: str | None = None
        """The last refusal, naming the config key (for logs and tests)."""
        self.last_notice: str | None = None
        """The last refusal as the browser showed it, in words."""
        self.on_pending: Callable[[], None] = lambda: None

    @property
    def gui(self) -> viser.GuiApi:
        """Where the controls are added."""
        return self._gui

    # ---------------------------------------------------------------- building

    def add_model(
        self,
        section: str,
        model: type[BaseModel],
        *,
        only: Iterable[str] | None = None,
        skip: Iterable[str] = (),
    ) -> None:
        """A control for each plain field of ``model`` (config section ``section``) named in
        ``only`` (default: every field), in that order, except those in ``skip``."""
        names = list(model.model_fields) if only is None else list(only)
        for name in names:
            if name not in skip:
                self.add_field(f"{section}.{name}", model, name)

    def add_field(
        self, key: str, model: type[BaseModel], name: str, info: FieldInfo | None = None
    ) -> None:
        """The widget of one field; fields with no natural widget (vectors, lists) are skipped."""
        info = info or model.model_fields[name]
        live = is_live(model, name)
        label = field_label(model, name, live=live)
        title = title_of(model, name)
        hint = field_hint(info.description or title, live=live)
        value = config_value(self._session.config, key)
        kind, optional = _base_type(info.annotation)
        gui = self._gui
        if key in REGISTRY_CHOICES or typing.get_origin(kind) is Literal:
            values = REGISTRY_CHOICES[key]() if key in REGISTRY_CHOICES else typing.get_args(kind)
            self._add_choice(key, live, label, title, hint, Choices(values), value)
        elif kind is bool:
            handle = gui.add_checkbox(label, bool(value), hint=hint)
            self._register(
                Control(
                    key,
                    live,
                    lambda: handle.value,
                    _setter(handle),
                    [handle],
                    title,
                    describe=lambda v: "on" if v else "off",
                )
            )
        elif kind in (int, float):
            self._add_number(key, model, name, info, live, label, hint, kind is int, optional)

    def _add_choice(
        self,
        key: str,
        live: bool,
        label: str,
        title: str,
        hint: str,
        choices: Choices,
        value: Any,
    ) -> None:
        handle = self._gui.add_dropdown(
            label, choices.words, initial_value=choices.word(value), hint=hint
        )

        def read() -> Any:
            return choices.value(handle.value)

        def show(v: Any) -> None:
            handle.value = choices.word(v)

        control = Control(key, live, read, show, [handle], title, describe=choices.word)
        self._register(control)

    def _add_number(
        self,
        key: str,
        model: type[BaseModel],
        name: str,
        info: FieldInfo,
        live: bool,
        label: str,
        hint: str,
        integer: bool,
        optional: bool,
    ) -> None:
        value = config_value(self._session.config, key)
        unit = pretty_unit(unit_of(model, name))
        title = title_of(model, name)
        accepted, step = number_widget(model, name, info, integer)
        default = info.default if isinstance(info.default, int | float) else None
        shown = value if value is not None else (default if default is not None else 1)
        gui = self._gui
        toggle = None
        if optional:
            toggle = gui.add_checkbox(toggle_of(model, name), value is not None, hint=hint)
        number = self._number_input(label, accepted, step, shown, integer, hint)
        slider = number if step is not None else None

        def fit(v: Any) -> None:
            if slider is None or not isinstance(v, int | float):
                return
            ends = accepted.widened(v)  # the slider's ends hold the value in force
            low, high = _cast(ends.low, integer), _cast(ends.high, integer)
            if slider.min != low:
                slider.min = low
            if slider.max != high:
                slider.max = high

        def show_number(v: Any) -> None:
            if v is None:
                return
            fit(v)
            number.value = _cast(v, integer)

        def refuse(v: Any, current: Any) -> str | None:
            return None if v is None else _out_of_range(title, unit, accepted, v, current)

        def describe(v: Any) -> str:
            return format_number(v, unit)

        def parse(text: str) -> Any:
            return parse_number(text, integer=integer)

        if toggle is None:
            self._register(
                Control(
                    key,
                    live,
                    lambda: number.value,
                    show_number,
                    [number],
                    title,
                    refuse,
                    describe,
                    fit,
                    number,
                    parse,
                )
            )
            return
        number.visible = value is not None
        switch = toggle
        switch.on_update(lambda _: setattr(number, "visible", bool(switch.value)))

        def read() -> Any:
            return number.value if switch.value else None

        def show(v: Any) -> None:
            switch.value = v is not None
            number.visible = v is not None
            show_number(v)

        self._register(
            Control(
                key, live, read, show, [switch, number], title, refuse, describe, fit, number, parse
            )
        )

    def _number_input(
        self,
        label: str,
        accepted: Range,
        step: float | None,
        shown: float,
        integer: bool,
        hint: str,
    ) -> viser.GuiInputHandle[Any]:
        """A slider over ``accepted`` widened to hold ``shown`` (with a ``step``), else a
        number box bounded by ``accepted``."""
        if step is not None:
            start = accepted.widened(shown)
            return self._gui.add_slider(
                label,
                min=_cast(start.low, integer),
                max=_cast(start.high, integer),
                step=step,
                initial_value=_cast(shown, integer),
                hint=hint,
            )
        return self._gui.add_number(
            label,
            _cast(shown, integer),
            min=_cast(accepted.low, integer) if math.isfinite(accepted.low) else None,
            max=_cast(accepted.high, integer) if math.isfinite(accepted.high) else None,
            step=1 if integer else None,
            hint=hint,
        )

    def add_derived(
        self,
        key: str,
        handle: viser.GuiInputHandle[Any],
        to_value: Callable[[Any], Any],
        from_value: Callable[[Any], Any],
        *,
        live: bool,
        title: str = "",
        describe: Callable[[Any], str] = str,
    ) -> None:
        """A widget showing a transformed value of ``key`` (e.g. an orientation for u_ref);
        a number typed into a slider's or number input's box is transformed the same way."""
        typed = isinstance(handle, viser.GuiSliderHandle | viser.GuiNumberHandle)
        self._register(
            Control(
                key,
                live,
                lambda: to_value(handle.value),
                lambda v: setattr(handle, "value", from_value(v)),
                [handle],
                title,
                describe=describe,
                box=handle if typed else None,
                parse=lambda text: to_value(parse_number(text, integer=False)),
            )
        )

    def _register(self, control: Control) -> None:
        self.controls[control.key] = control
        self._shown[control.key] = control.read()
        for handle in control.handles:
            handle.on_update(lambda event, c=control: self._changed(c, event.client))
        if control.box is not None:
            self._typed.hold(
                control.box, lambda client, text, c=control: self._typed_in(c, client, text)
            )

    # ---------------------------------------------------------------- changes

    def _changed(self, control: Control, client: viser.ClientHandle | None) -> None:
        with self._lock:
            if self._quiet:
                return
            try:
                self._handle_change(control, client)
            finally:
                self._shown[control.key] = control.read()

    def _handle_change(self, control: Control, client: viser.ClientHandle | None) -> None:
        """Apply, queue or refuse the value ``control`` reads (called under the lock)."""
        value = control.read()
        if self._decide(control, value, client):
            control.fit(value)

    def _typed_in(self, control: Control, client: viser.ClientHandle | None, text: str) -> None:
        """Apply, queue or refuse a ``text`` confirmed in ``control``'s box; the box then
        shows the value in force."""
        with self._lock:
            try:
                value = control.parse(text)
            except Refused as why:
                stays = f" It stays at {control.describe(self._in_force(control))}."
                self._refuse(
                    control, client, f"{control.key}: {why}", f"{control.title}: {why}.{stays}"
                )
                return
            if self._decide(control, value, client):
                self._display(control, value)

    def _in_force(self, control: Control) -> Any:
        """The value of ``control``'s key: waiting for a restart, else the session's."""
        return self.pending.get(control.key, config_value(self._session.config, control.key))

    def _decide(self, control: Control, value: Any, client: viser.ClientHandle | None) -> bool:
        """Apply, queue or refuse ``value`` for ``control`` (under the lock): False when it
        was refused, and the control shows the value in force again."""
        current = self._in_force(control)
        if same_value(value, current):
            return True
        refusal = control.refuse(value, current)
        if refusal is not None:
            self._refuse(control, client, f"{control.key}: {value} is out of range", refusal)
            self._display(control, current)
            return False
        try:
            if control.live:
                self._session.set_params({control.key: value})
            else:
                self._check_restart({**self.pending, control.key: value})
                self.pending[control.key] = value
                self.on_pending()
        except ConfigError as err:
            self._refuse(control, client, str(err), plain_message(str(err)))
            self._display(control, current)
            return False
        return True

    def _refuse(
        self, control: Control, client: viser.ClientHandle | None, error: str, notice: str
    ) -> None:
        self.last_error, self.last_notice = error, notice
        self._notify(client, notice)

    def _check_restart(self, changes: dict[str, Any]) -> Config:
        base = self._session.config.model_dump(mode="python")
        return validate_config(apply_overrides(base, changes))

    def apply_restart(self) -> Config:
        """Restart the session with every pending restart-only change (and the live values).

        Raises:
            ConfigError: in words, when the session refuses the changes.
        """
        with self._lock:
            try:
                config = self._session.restart_with(dict(self.pending))
            except ConfigError as err:
                self.last_error, self.last_notice = str(err), plain_message(str(err))
                raise ConfigError(self.last_notice) from None
            self.pending.clear()
            self.on_pending()
            return config

    def pending_summary(self) -> str:
        """The changes waiting for "Apply and restart", in words ('' when none)."""
        with self._lock:
            items = list(self.pending.items())
        if not items:
            return ""
        parts = []
        for key, value in items:
            control = self.controls.get(key)
            title = control.title if control is not None and control.title else key
            text = control.describe(value) if control is not None else str(value)
            parts.append(f"{title}: {text}")
        return "**Waiting for Apply and restart:** " + " · ".join(parts)

    @staticmethod
    def plain(message: str) -> str:
        """An engine message in words (see :func:`plain_message`)."""
        return plain_message(message)

    def _display(self, control: Control, value: Any) -> None:
        self._quiet = True
        try:
            control.show(value)
        finally:
            self._quiet = False
            self._shown[control.key] = control.read()

    def sync(self, config: Config) -> None:
        """Show ``config``'s values (changed elsewhere, e.g. through the REST API)."""
        with self._lock:
            for key, control in self.controls.items():
                if key in self.pending:
                    continue
                shown = control.read()
                if not same_value(shown, self._shown.get(key, shown)):
                    continue  # a change on its way to _changed, which decides on it
                value = config_value(config, key)
                if not same_value(shown, value):
                    self._display(control, value)

    def handles(self) -> Iterator[viser.GuiInputHandle[Any]]:
        """Every widget of every control."""
        for control in self.controls.values():
            yield from control.handles


def _setter(handle: viser.GuiInputHandle[Any]) -> Callable[[Any], None]:
    return lambda value: setattr(handle, "value", value)


def _cast(value: float, integer: bool) -> float | int:
    return int(value) if integer else float(value)


def same_value(a: Any, b: Any) -> bool:
    """Equal values, numbers within rounding, sequences element by element."""
    if isinstance(a, float | int) and isinstance(b, float | int):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(same_value(x, y) for x, y in zip(a, b, strict=True))
    return a == b
