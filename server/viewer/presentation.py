"""Presentation mode: the live scene alone on the projector, the presenter's panel hidden.

The panel's button **Presentation mode**, or the key P anywhere outside a text box, hides the
panel and asks the browser for full screen; P again, or the small floating button **Show
panel (P)**, brings the panel back. viser 1.1.1 lets the server choose the panel's layout for
every browser at once (``configure_theme``) but neither hides it nor binds a key in one
browser, so each presenter browser gets ``presentation.js`` when it connects, as viser's own
message for running JavaScript on its client (the one that loads plotly.js; no public call
sends it). The script is sent to each browser alone, so no recording carries it.
"""

from __future__ import annotations

from pathlib import Path

import viser
from viser import _messages

SCRIPT = Path(__file__).with_name("presentation.js").read_text(encoding="utf-8")

TOGGLE = "window.swarmlabPresentation && window.swarmlabPresentation.toggle();"
"""Switches the browser it runs in into presentation mode, or back."""

BUTTON_LABEL = "Presentation mode"

MARKER = '<div data-swarmlab-presentation=""></div>'
"""Marks the panel the script hides (its nearest positioned box)."""


def run_script(client: viser.ClientHandle, source: str) -> None:
    """Run ``source`` in ``client``'s browser only."""
    client._websock_connection.queue_message(_messages.RunJavascriptMessage(source=source))


class PresentationMode:
    """The button, the marker of the panel it hides, and the script for every presenter
    browser (sent as each connects).

    Args:
        server: the presenter's viser server.
        gui: where the button goes (the open folder of the presenter's panel).
    """

    def __init__(self, server: viser.ViserServer, gui: viser.GuiApi) -> None:
        self.button = gui.add_button(
            BUTTON_LABEL,
            icon=viser.Icon.PRESENTATION,
            hint="The scene alone, full screen. Key P, or the button Show panel, brings "
            "the panel back",
        )
        gui.add_html(MARKER)
        self.button.on_click(self._toggle)
        server.on_client_connect(lambda client: run_script(client, SCRIPT))

    def _toggle(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        if event.client is not None:
            run_script(event.client, TOGGLE)
