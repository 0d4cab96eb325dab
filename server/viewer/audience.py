"""The audience's panels: what each student's browser sees beside the shared scene.

They live on the audience's viser server (``server.viewer.viewer.Stage``), which holds no
control of the class demo: the running lesson's title, description and what to watch in it,
the status line and the metric plots, refreshed with the presenter's but less often and from
fewer samples (``server.viewer.rates.AUDIENCE``), and, while the presenter lets students open
a sandbox, the button "My own swarm".

The class's parts are built once with the server-wide GUI (``server.gui``), which viser sends
to a browser as soon as its websocket opens; viser counts a browser as connected, and calls
``on_client_connect``, only at its first camera report, which a loaded browser can send
minutes later. Only the button "My own swarm" is each browser's own (``client.gui``, built at
that connect). A student in a sandbox (``server.viewer.sandbox``) sees that sandbox's panel
instead of the class's: the class's parts are hidden in that browser alone
(:func:`show_to_one`), and the others see no change.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import viser
from viser._messages import GuiUpdateMessage

from server.viewer.plots import Plots
from server.viewer.rates import AUDIENCE, Pace, StreamRates, thin_indices
from sim.config import Config

WATCHING = "You are watching the presenter's simulation."
WATCHING_LABEL = "SwarmLab: watching"
"""The audience's panel title (a browser in its own swarm shows ``OWN_LABEL``)."""
OWN_LABEL = "SwarmLab: my own swarm"
OWN_SWARM = "My own swarm"
WHAT_TO_WATCH = "What to watch"


def lesson_text(config: Config) -> str:
    """The running lesson for students, as markdown: its title, description and what to
    watch ("" for a configuration with none of them)."""
    parts = [f"### {config.title}"] if config.title else []
    if config.description:
        parts.append(config.description)
    if config.watch:
        parts.append(f"**{WHAT_TO_WATCH}:** {config.watch}")
    return "\n\n".join(parts)


def show_to_one(client: viser.ClientHandle, handle: viser.GuiFolderHandle, shown: bool) -> None:
    """Show or hide a server-wide GUI element in one browser only.

    viser 1.1.1 keeps one visibility per server-wide element; the same update message a
    handle broadcasts, sent to ``client`` alone, changes it in that browser (until it
    reloads, when it gets the server-wide state again).
    """
    message = GuiUpdateMessage(handle._impl.uuid, {"visible": shown})
    client.gui._websock_interface.queue_message(message)


@dataclass
class AudienceView:
    """One browser's own part of the panel (the sandbox button), and whether it is shown the
    class's parts."""

    client: viser.ClientHandle
    own_swarm: viser.GuiButtonHandle
    shown: bool = True


class AudiencePanels:
    """The class panel of every audience browser on ``server``.

    Args:
        server: the audience's viser server.
        rates: how often plots refresh and from how many samples.
        on_own_swarm: called with the browser that pressed "My own swarm".
    """

    def __init__(
        self,
        server: viser.ViserServer,
        rates: StreamRates = AUDIENCE,
        on_own_swarm: Callable[[viser.ClientHandle], None] = lambda client: None,
    ) -> None:
        server.gui.configure_theme(
            titlebar_content=None, control_width="medium", show_share_button=False
        )
        self._rates = rates
        self._on_own_swarm = on_own_swarm
        self._lock = threading.Lock()  # guards the views
        self._writing = threading.RLock()  # one thread at a time writes this panel's GUI
        self._views: dict[int, AudienceView] = {}
        self._sandboxes = False
        self._plot_pace = Pace(rates.plot_period)
        self._status = ""
        gui = server.gui
        with gui.add_folder("Lesson", order=1.0, visible=False) as self.lesson_folder:
            self.lesson = gui.add_markdown("")
        with gui.add_folder("Simulation", order=2.0) as self.simulation:
            self.status = gui.add_markdown(self._status_text())
        with gui.add_folder("Plots", expand_by_default=False, order=3.0) as self.plot_folder:
            self.plots = Plots(gui)
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)

    @property
    def class_parts(self) -> tuple[viser.GuiFolderHandle, ...]:
        """The server-wide folders a browser in its own swarm does not see."""
        return (self.lesson_folder, self.simulation, self.plot_folder)

    def _connect(self, client: viser.ClientHandle) -> None:
        own = client.gui.add_button(
            OWN_SWARM,
            icon=viser.Icon.USERS,
            visible=self._sandboxes,
            hint="A private copy of the class demo that only you see and change",
            order=0.0,
        )
        own.on_click(lambda event: self._on_own_swarm(event.client or client))
        with self._lock:
            self._views[client.client_id] = AudienceView(client, own)

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._views.pop(client.client_id, None)

    def view(self, client_id: int) -> AudienceView | None:
        """The panel of browser ``client_id`` (None once it left)."""
        with self._lock:
            return self._views.get(client_id)

    def views(self) -> list[AudienceView]:
        """Every connected browser's panel."""
        with self._lock:
            return list(self._views.values())

    def allow_sandboxes(self, allowed: bool) -> None:
        """Show or hide the button "My own swarm" in every browser."""
        with self._writing:
            self._sandboxes = allowed
            for view in self.views():
                view.own_swarm.visible = allowed

    def _status_text(self) -> str:
        return f"{WATCHING}\n\n{self._status}" if self._status else WATCHING

    def update(
        self,
        status: str,
        t: npt.NDArray[np.float64],
        series: Mapping[str, npt.NDArray[np.float64]],
        config: Config,
        now: float,
    ) -> None:
        """Show the presenter's status text and the lesson of ``config`` (when they changed)
        and, at most every ``rates.plot_period`` [s of wall time ``now``], the series so far,
        thinned. (The frame loop calls it while the browsers' callbacks may call
        :meth:`show_class`: their writes to viser's message buffers take turns.)"""
        with self._writing:
            if status != self._status:
                self._status = status
                self.status.content = self._status_text()
            lesson = lesson_text(config)
            if lesson != self.lesson.content:
                self.lesson.content = lesson
                self._show_lesson(bool(lesson))
            if self._plot_pace.due(now):
                keep = thin_indices(len(t), self._rates.plot_points)
                self.plots.update(t[keep], {name: v[keep] for name, v in series.items()}, config)

    def _show_lesson(self, shown: bool) -> None:
        """Show the lesson's folder (it has a text) to every browser not in its own swarm."""
        self.lesson_folder.visible = shown
        for view in self.views():
            if not view.shown:
                show_to_one(view.client, self.lesson_folder, False)

    def show_class(self, client_id: int, shown: bool) -> None:
        """Show browser ``client_id`` the class's folders, or hide them (it is in its own
        swarm)."""
        view = self.view(client_id)
        if view is None:
            return
        with self._writing:
            view.shown = shown
            for part in self.class_parts:
                show_to_one(view.client, part, shown and part.visible)
            view.client.gui.set_panel_label(WATCHING_LABEL if shown else OWN_LABEL)
            view.own_swarm.visible = self._sandboxes and shown
