"""The presenter's "Class" panel: the audience's join link as text and as a QR code, who is
watching, and the switch that lets students open a sandbox (``server.viewer.sandbox``).
**Show the join code large** puts the QR code and the link, in letters read from the back of
the room, over the whole screen of the browser that pressed it (the projector's).

The QR code is drawn with segno (a well-kept QR library) into an image of whole pixels per
module, with the standard four-module quiet zone, so a phone reads it off a projector.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Callable
from urllib.parse import parse_qs, urlsplit

import numpy as np
import numpy.typing as npt
import segno
import viser

PIXELS_PER_MODULE = 8
QUIET_ZONE = 4
"""Light modules around the code [modules], the QR standard's minimum."""

SANDBOX_SWITCH = "Students may open a sandbox"

LOCAL_ONLY = (
    "This server runs for this computer only. To let students join, start it with "
    "`swarmlab serve --host 0.0.0.0`: it then prints, and shows here, a join link."
)


LARGE_VIEW_STYLE = (
    ".mantine-Modal-content:has(.swarmlab-join-large)"
    "{flex:0 0 96vw !important;max-width:96vw !important}"
)
"""Widens the modal holding the large view to the screen (viser's modals are narrow)."""


def qr_image(text: str) -> npt.NDArray[np.uint8]:
    """``text`` as a QR code: an (H, W, 3) black-on-white image."""
    modules = np.array(segno.make(text, error="m").matrix, dtype=bool)
    modules = np.pad(modules, QUIET_ZONE, constant_values=False)
    pixels = np.where(modules, 0, 255).astype(np.uint8)
    pixels = np.kron(pixels, np.ones((PIXELS_PER_MODULE, PIXELS_PER_MODULE), dtype=np.uint8))
    return np.repeat(pixels[:, :, None], 3, axis=2)


def qr_png(text: str) -> bytes:
    """``text`` as a QR code: PNG bytes of :func:`qr_image`'s modules."""
    buffer = io.BytesIO()
    segno.make(text, error="m").save(buffer, kind="png", scale=PIXELS_PER_MODULE, border=QUIET_ZONE)
    return buffer.getvalue()


def join_code(join_url: str) -> str | None:
    """The join code in ``join_url`` (its ``join`` parameter), or None for a link without."""
    codes = parse_qs(urlsplit(join_url).query).get("join")
    return codes[0] if codes else None


def large_join_html(join_url: str) -> str:
    """The large view's markup: the QR code as tall as the screen allows, the link and the
    join code below in letters a back row reads, on white."""
    image = base64.b64encode(qr_png(join_url)).decode("ascii")
    code = join_code(join_url)
    code_line = (
        f'<div style="font-size:min(9vh,6vw);font-weight:700;letter-spacing:0.15em">'
        f"{html.escape(code)}</div>"
        if code
        else ""
    )
    return (
        f"<style>{LARGE_VIEW_STYLE}</style>"
        '<div class="swarmlab-join-large" style="text-align:center;color:#000;background:#fff">'
        f'<img alt="QR code of the join link" src="data:image/png;base64,{image}" '
        'style="height:min(54vh,80vw);image-rendering:pixelated">'
        f'<div style="font-size:min(4.5vh,3vw);font-weight:600;word-break:break-all">'
        f"{html.escape(join_url)}</div>{code_line}</div>"
    )


def viewers_text(presenters: int, audience: int) -> str:
    """How many browsers are connected, in words."""
    watching = "1 viewer" if audience == 1 else f"{audience} viewers"
    showing = "1 presenter browser" if presenters == 1 else f"{presenters} presenter browsers"
    return f"**{watching}** watching · {showing}"


def sandboxes_text(enabled: bool, open_now: int, most: int) -> str:
    """How many sandboxes are open, in words."""
    if not enabled:
        return "Students see the class demo only."
    return f"{open_now} of at most {most} sandboxes open (button *My own swarm*)."


class ClassroomPanel:
    """The join link (text and QR code) and the count of connected browsers.

    Args:
        gui: the presenter's GUI.
        join_url: the audience's link, or None when no audience may join.
        on_sandboxes: called with the switch's new state.
        most_sandboxes: the limit shown beside the switch.
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        join_url: str | None,
        on_sandboxes: Callable[[bool], None] = lambda enabled: None,
        most_sandboxes: int = 30,
    ) -> None:
        with gui.add_folder("Class", expand_by_default=join_url is not None):
            if join_url is None:
                gui.add_markdown(LOCAL_ONLY)
            else:
                gui.add_markdown(f"Students join at\n\n**{join_url}**")
                gui.add_image(qr_image(join_url), label="Join link", format="png")
                self.show_large_button = gui.add_button(
                    "Show the join code large",
                    icon=viser.Icon.QRCODE,
                    hint="The QR code and the link over the whole screen, for the projector",
                )
                self.show_large_button.on_click(
                    lambda event: self.show_large(event.client.gui if event.client else gui)
                )
            self.viewers = gui.add_markdown(viewers_text(0, 0))
            self.sandbox_switch = gui.add_checkbox(
                SANDBOX_SWITCH,
                False,
                hint="Each student's button My own swarm opens a private copy of the demo",
            )
            self.sandboxes = gui.add_markdown(sandboxes_text(False, 0, most_sandboxes))
        self._join_url = join_url
        self.large_view: viser.GuiHtmlHandle | None = None
        self._most = most_sandboxes
        self._shown: tuple[int, ...] = (0, 0)
        self._sandboxes_shown = (False, 0)
        switch = self.sandbox_switch
        switch.on_update(lambda _: on_sandboxes(bool(switch.value)))

    def show_large(self, gui: viser.GuiApi) -> viser.GuiModalHandle:
        """Open the large view of the join link in ``gui`` (one browser's, or every
        presenter browser's) with a button that closes it."""
        if self._join_url is None:
            raise ValueError("no join link to show: no audience may join this viewer")
        with gui.add_modal("Join the class") as modal:
            self.large_view = gui.add_html(large_join_html(self._join_url))
            close = gui.add_button("Close", icon=viser.Icon.X)
        close.on_click(lambda _: modal.close())
        return modal

    def update(self, presenters: int, audience: int, sandboxes: int = 0) -> None:
        """Show the current counts (sent only when they change)."""
        if (presenters, audience) != self._shown:
            self._shown = (presenters, audience)
            self.viewers.content = viewers_text(presenters, audience)
        shown = (bool(self.sandbox_switch.value), sandboxes)
        if shown != self._sandboxes_shown:
            self._sandboxes_shown = shown
            self.sandboxes.content = sandboxes_text(*shown, self._most)
