"""GUI controls generated from the configuration models, bound to the live session.

Each control edits one dotted config key (``swarm.v_ref``). Its widget comes from the pydantic
field: a slider when both bounds are known, a number box otherwise, a checkbox for booleans, a
dropdown for choices; an optional number (``None`` allowed) gets an "on" checkbox beside it. The
label carries the unit, the hint the field's description. Keys declared live apply at once
through ``session.set_params``; the others are collected and applied by "Apply and restart".
A refused value (``ConfigError``) is reported in a notification and the old value is restored.
"""

from __future__ import annotations

import math
import threading
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import annotated_types
import viser
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from server.live import LiveSession
from sim._params import is_live, unit_of
from sim.algorithms import known_algorithms
from sim.config import Config, ConfigError, apply_overrides, validate_config
from sim.dynamics import known_dynamics

Notify = Callable[[viser.ClientHandle | None, str], None]

REGISTRY_CHOICES: dict[str, Callable[[], list[str]]] = {
    "swarm.algorithm": known_algorithms,
    "swarm.dynamics": known_dynamics,
}


SLIDER_RANGES: dict[str, tuple[float, float]] = {
    "swarm.d_ref": (1.0, 100.0),
    "swarm.v_ref": (0.0, 20.0),
    "swarm.max_v": (0.5, 30.0),
    "swarm.max_a": (0.5, 30.0),
    "swarm.r_coll": (0.1, 5.0),
}
"""Slider ranges narrower than the field's bounds (the model's bounds still apply)."""


@dataclass
class Control:
    """One config key's widgets: ``read()`` the GUI value, ``show(value)`` display a value."""

    key: str
    live: bool
    read: Callable[[], Any]
    show: Callable[[Any], None]
    handles: list[viser.GuiInputHandle[Any]] = field(default_factory=list)


def config_value(config: Config, key: str) -> Any:
    """The value of dotted ``key`` in ``config``."""
    value: Any = config
    for part in key.split("."):
        value = getattr(value, part)
    return value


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


def _nice_step(span: float, integer: bool) -> float:
    if integer:
        return 1
    return 10.0 ** math.floor(math.log10(span / 200.0)) if span > 0 else 0.01


def _base_type(annotation: Any) -> tuple[Any, bool]:
    """(type without None, optional?)."""
    if isinstance(annotation, types.UnionType) or typing.get_origin(annotation) is typing.Union:
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return args[0], len(args) < len(typing.get_args(annotation))
    return annotation, False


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
        self._quiet = False
        self.controls: dict[str, Control] = {}
        self.pending: dict[str, Any] = {}
        self.last_error: str | None = None
        self.on_pending: Callable[[], None] = lambda: None

    # ---------------------------------------------------------------- building

    def add_model(
        self, section: str, model: type[BaseModel], *, skip: tuple[str, ...] = ()
    ) -> None:
        """A control for every plain field of ``model`` (config section ``section``)."""
        for name, info in model.model_fields.items():
            if name not in skip:
                self.add_field(f"{section}.{name}", model, name, info)

    def add_field(self, key: str, model: type[BaseModel], name: str, info: FieldInfo) -> None:
        """The widget of one field; fields with no natural widget (vectors, lists) are skipped."""
        live = is_live(model, name)
        unit = unit_of(model, name)
        label = f"{name} [{unit}]" if unit else name
        hint = (info.description or "") + ("" if live else " (applied by Apply and restart)")
        label = label if live else f"{label} ⟳"
        value = config_value(self._session.config, key)
        kind, optional = _base_type(info.annotation)
        gui = self._gui
        if key in REGISTRY_CHOICES:
            handle = gui.add_dropdown(
                label, REGISTRY_CHOICES[key](), initial_value=value, hint=hint
            )
            self._register(Control(key, live, lambda: handle.value, _setter(handle), [handle]))
        elif kind is bool:
            handle = gui.add_checkbox(label, bool(value), hint=hint)
            self._register(Control(key, live, lambda: handle.value, _setter(handle), [handle]))
        elif typing.get_origin(kind) is Literal:
            options = [str(a) for a in typing.get_args(kind)]
            handle = gui.add_dropdown(label, options, initial_value=str(value), hint=hint)
            self._register(Control(key, live, lambda: handle.value, _setter(handle), [handle]))
        elif kind in (int, float):
            self._add_number(key, live, label, hint, info, kind is int, value, optional)

    def _add_number(
        self,
        key: str,
        live: bool,
        label: str,
        hint: str,
        info: FieldInfo,
        integer: bool,
        value: Any,
        optional: bool,
    ) -> None:
        low, high, low_open, high_open = field_bounds(info)
        if key in SLIDER_RANGES:
            (low, high), low_open, high_open = SLIDER_RANGES[key], False, False
        shown = value if value is not None else (info.default if info.default is not None else 1)
        low, high = min(low, shown), max(high, shown)
        gui = self._gui
        number: viser.GuiInputHandle[Any]
        if math.isfinite(low) and math.isfinite(high) and high - low <= 1000:
            step = _nice_step(high - low, integer)
            lo = low + step if low_open else low
            hi = high - step if high_open else high
            number = gui.add_slider(
                label,
                min=_cast(lo, integer),
                max=_cast(hi, integer),
                step=step,
                initial_value=_cast(shown, integer),
                hint=hint,
            )
        else:
            number = gui.add_number(
                label,
                _cast(shown, integer),
                min=_cast(low, integer) if math.isfinite(low) else None,
                max=_cast(high, integer) if math.isfinite(high) else None,
                step=1 if integer else None,
                hint=hint,
            )
        if not optional:
            self._register(Control(key, live, lambda: number.value, _setter(number), [number]))
            return
        toggle = gui.add_checkbox(f"{label.split(' ')[0]} on", value is not None, hint=hint)
        number.disabled = value is None

        def read() -> Any:
            return number.value if toggle.value else None

        def show(v: Any) -> None:
            toggle.value = v is not None
            number.disabled = v is None
            if v is not None:
                number.value = v

        self._register(Control(key, live, read, show, [number, toggle]))

    def add_derived(
        self,
        key: str,
        handle: viser.GuiInputHandle[Any],
        to_value: Callable[[Any], Any],
        from_value: Callable[[Any], Any],
        *,
        live: bool,
    ) -> None:
        """A widget showing a transformed value of ``key`` (e.g. an orientation for u_ref)."""
        self._register(
            Control(
                key,
                live,
                lambda: to_value(handle.value),
                lambda v: setattr(handle, "value", from_value(v)),
                [handle],
            )
        )

    def _register(self, control: Control) -> None:
        self.controls[control.key] = control
        for handle in control.handles:
            handle.on_update(lambda event, c=control: self._changed(c, event.client))

    # ---------------------------------------------------------------- changes

    def _changed(self, control: Control, client: viser.ClientHandle | None) -> None:
        with self._lock:
            if self._quiet:
                return
            value = control.read()
            current = self.pending.get(control.key, config_value(self._session.config, control.key))
            if same_value(value, current):
                return
            try:
                if control.live:
                    self._session.set_params({control.key: value})
                else:
                    self._check_restart({**self.pending, control.key: value})
                    self.pending[control.key] = value
                    self.on_pending()
            except ConfigError as err:
                self.last_error = str(err)
                self._notify(client, str(err))
                self._display(control, current)

    def _check_restart(self, changes: dict[str, Any]) -> Config:
        base = self._session.config.model_dump(mode="python")
        return validate_config(apply_overrides(base, changes))

    def apply_restart(self) -> Config:
        """Restart the session with every pending restart-only change (and the live values)."""
        with self._lock:
            config = self._session.restart_with(dict(self.pending))
            self.pending.clear()
            self.on_pending()
            return config

    def _display(self, control: Control, value: Any) -> None:
        self._quiet = True
        try:
            control.show(value)
        finally:
            self._quiet = False

    def sync(self, config: Config) -> None:
        """Show ``config``'s values (changed elsewhere, e.g. through the REST API)."""
        with self._lock:
            for key, control in self.controls.items():
                if key in self.pending:
                    continue
                value = config_value(config, key)
                if not same_value(control.read(), value):
                    self._display(control, value)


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
