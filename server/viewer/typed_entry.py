"""Typed numbers apply once, when the person confirms them: Enter, or leaving the box.

viser 1.1.1's number boxes (a number input, the box beside a slider) send their value at every
keystroke, so typing 25 into a box showing 4 first set 2; their formatting drops what is not a
digit, so 1e9 arrived as 19; and the client reports neither Enter nor the box losing focus.
A panel therefore carries ``typed_entry.js``. For the boxes held here it keeps the keystrokes
in the browser (the box shows them, nothing is sent) and, on Enter or when the box loses
focus, sends the typed text as it stands through a hidden text input of the panel, the
channel; Escape drops it. The server reads the text (:func:`parse_number`) and applies it or
says in words why not. A slider dragged, or a box's arrows clicked, still applies at once.

The script reaches the browser as viser's own message for running JavaScript on its client
(the one that loads plotly.js); viser 1.1.1 has no public call for it. An HTML element of the
panel lists the held boxes and hides the channel.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser
from viser import _messages

CHANNEL_LABEL = "Typed value"
"""The hidden channel's label (never shown)."""

SCRIPT = Path(__file__).with_name("typed_entry.js").read_text(encoding="utf-8")

MAX_SHOWN = 24
"""Longest typed text quoted back in a refusal [characters]."""

OnTyped = Callable[[viser.ClientHandle | None, str], None]
"""Called with the browser and the text it confirmed in a box."""


class Refused(ValueError):
    """A typed text that is not a value of its box; the message says why, in words."""


def parse_number(text: str, *, integer: bool) -> float | int:
    """The number a person typed as ``text`` (``"2.5"``, ``" 7 "``, ``"1e3"``).

    Raises:
        Refused: for an empty box, a text that is not a finite number, or a fraction where
            whole numbers are counted (``integer``).
    """
    typed = text.strip()
    if not typed:
        raise Refused("the box was left empty")
    shown = typed if len(typed) <= MAX_SHOWN else typed[:MAX_SHOWN] + "…"
    try:
        value = float(typed)
    except ValueError:
        raise Refused(f'"{shown}" is not a number') from None
    if not math.isfinite(value):
        raise Refused(f'"{shown}" is not a number')
    if integer:
        if not value.is_integer():
            raise Refused(f"{shown} is not a whole number")
        return int(value)
    return value


def box_id(handle: viser.GuiInputHandle[Any]) -> str:
    """The id the browser knows ``handle`` by (viser 1.1.1 has no public accessor)."""
    return handle._impl.uuid


class TypedEntry:
    """The channel and the script of one panel, and the boxes whose typing they hold.

    Args:
        gui: where the (hidden) channel and script go.
    """

    def __init__(self, gui: viser.GuiApi) -> None:
        self._boxes: dict[str, OnTyped] = {}
        self._channel = gui.add_text(CHANNEL_LABEL, "")
        self._marker = gui.add_html(self._markup())
        self._channel.on_update(self._received)
        gui._websock_interface.queue_message(_messages.RunJavascriptMessage(source=SCRIPT))

    def hold(self, box: viser.GuiInputHandle[Any], on_typed: OnTyped) -> None:
        """Hold the typing in ``box`` (a slider or a number input) until it is confirmed,
        then call ``on_typed`` with the text."""
        self._boxes[box_id(box)] = on_typed
        self._marker.content = self._markup()

    def _markup(self) -> str:
        """The marker listing the held boxes for the script, and the rule hiding the channel."""
        channel = box_id(self._channel)
        return (
            f'<div data-typed-boxes="{" ".join(self._boxes)}" data-typed-channel="{channel}">'
            "</div>"
            f'<style>div:has(> .mantine-Flex-root > div > p > label[for="{channel}"])'
            "{display: none}</style>"
        )

    def _received(self, event: viser.GuiEvent[Any]) -> None:
        """A confirmed text: ``{"box": id, "text": "..."}`` (anything else is ignored)."""
        try:
            message = json.loads(self._channel.value)
            on_typed = self._boxes.get(message["box"])
            text = message["text"]
        except (ValueError, KeyError, TypeError, IndexError):
            return
        if on_typed is not None and isinstance(text, str):
            on_typed(event.client, text)
