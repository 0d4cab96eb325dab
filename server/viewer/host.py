"""What the GUI panels (``server.viewer.gui``) use of the viewer that hosts them.

``server.viewer.viewer.Viewer`` is one; the panels are typed against this protocol, not the
class, so that the viewer can import the panels without the panels importing it back.
"""

from __future__ import annotations

from typing import Literal, Protocol

import viser

from server.live import LiveSession
from server.viewer.scene import SceneOptions
from server.viewer.source import StoredRuns
from sim.mission import MissionConfig


class GuiHost(Protocol):
    """The viewer as the panels see it: its server, session, options and actions.

    Attributes:
        server: the presenter's viser server, where the panels are added.
        session: the live simulation the controls drive.
        options: the View tab's choices, read by the frame loop.
        store: the run store (None: none attached; replay and save are disabled).
        replay_playing, replay_rate: the replay player's state, shared by two tabs.
    """

    replay_playing: bool
    replay_rate: float

    @property
    def server(self) -> viser.ViserServer: ...
    @property
    def session(self) -> LiveSession: ...
    @property
    def options(self) -> SceneOptions: ...
    @property
    def store(self) -> StoredRuns | None: ...

    def notify(
        self,
        client: viser.ClientHandle | None,
        message: str,
        *,
        title: str = "Refused",
        colour: str = "red",
    ) -> None:
        """Show ``message`` to ``client`` (None: to every browser)."""

    def apply_restart(self, client: viser.ClientHandle | None = None) -> None:
        """Restart the live run with the pending restart-only changes."""

    def select(self, index: int) -> None:
        """Highlight drone ``index`` and show its state plots."""

    def open_folder(self, folder: str, client: viser.ClientHandle | None = None) -> None:
        """Replay a ``swarmlab run --out`` folder."""

    def open_run(self, run_id: str, client: viser.ClientHandle | None = None) -> None:
        """Replay run ``run_id`` of the store."""

    def save_live_run(self, client: viser.ClientHandle | None = None) -> str | None:
        """Save the live run so far to the store; its run id."""

    def seek(self, t: float) -> None:
        """Move the replay to time ``t`` [s]."""

    def close_replay(self) -> None:
        """Go back to the live session."""

    def download(self, client: viser.ClientHandle | None, fmt: Literal["viser", "html"]) -> None:
        """Send the export of what is shown to ``client``'s browser."""

    def fly_mission(
        self, config: MissionConfig, name: str, client: viser.ClientHandle | None = None
    ) -> None:
        """Compute and show the single-drone mission ``config``."""

    def cancel_mission(self) -> None:
        """Stop computing the requested mission."""
