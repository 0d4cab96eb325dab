"""The audience's panel: what the class sees beside the shared scene, and nothing to press.

It lives on the audience's viser server (``server.viewer.viewer.Stage``), which holds no
control of the simulation: the status line and the metric plots, refreshed with the
presenter's.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
import viser

from server.viewer.plots import Plots
from sim.config import Config

WATCHING = "You are watching the presenter's simulation."


class AudiencePanel:
    """A status line and the performance plots, on ``server``'s shared GUI."""

    def __init__(self, server: viser.ViserServer) -> None:
        gui = server.gui
        gui.configure_theme(titlebar_content=None, control_width="medium", show_share_button=False)
        with gui.add_folder("Simulation"):
            self.status = gui.add_markdown(WATCHING)
        with gui.add_folder("Plots", expand_by_default=False):
            self.plots = Plots(gui)

    def update(
        self,
        status: str,
        t: npt.NDArray[np.float64],
        series: Mapping[str, npt.NDArray[np.float64]],
        config: Config,
    ) -> None:
        """Show the presenter's status text and the series so far."""
        self.status.content = f"{WATCHING}\n\n{status}"
        self.plots.update(t, series, config)
