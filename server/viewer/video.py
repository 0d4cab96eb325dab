"""A short video of the live scene for a slide: **Record a video (WebM)** in the Replay tab.

The browser that presses it records its own 3D view (the WebGL canvas, through the browser's
MediaRecorder) for the chosen length and downloads it as a WebM file, which slide programs
play. The browser records rather than the server because the server draws nothing: the
scene is drawn by each browser, with its own camera. The panel is not in the video; the
scene as the class sees it is. ``video.js`` reaches each presenter browser as it connects
(see ``server.viewer.presentation``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import viser

from server.viewer.presentation import run_script

SCRIPT = Path(__file__).with_name("video.js").read_text(encoding="utf-8")

BUTTON_LABEL = "Record a video (WebM)"


def record_call(seconds: float, filename: str) -> str:
    """The JavaScript that records ``seconds`` [s] of the scene into ``filename``."""
    return (
        f"window.swarmlabVideo && window.swarmlabVideo.record({float(seconds)}, "
        f"{json.dumps(filename)});"
    )


def video_name(now: float | None = None) -> str:
    """The downloaded file's name: ``swarmlab-YYYYmmdd-HHMMSS.webm`` (local time)."""
    return time.strftime("swarmlab-%Y%m%d-%H%M%S.webm", time.localtime(now))


class VideoRecorder:
    """The length slider and the button; the script for every presenter browser.

    Args:
        server: the presenter's viser server.
        gui: where the controls go (the open tab or folder of the presenter's panel).
    """

    def __init__(self, server: viser.ViserServer, gui: viser.GuiApi) -> None:
        self.length = gui.add_slider(
            "Video length [s]", min=2.0, max=60.0, step=1.0, initial_value=10.0
        )
        self.button = gui.add_button(
            BUTTON_LABEL,
            icon=viser.Icon.VIDEO,
            hint="This browser records its 3D view (no panel) and downloads it, for a slide",
        )
        self.button.on_click(self._record)
        server.on_client_connect(lambda client: run_script(client, SCRIPT))

    def _record(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        if event.client is not None:
            run_script(event.client, record_call(float(self.length.value), video_name()))
