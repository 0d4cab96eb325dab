"""The live browser viewer (viser): 3D scene, the paper's GUIs, live plots and replay."""

from server.viewer.source import Replay, RunStore
from server.viewer.viewer import Viewer

__all__ = ["Replay", "RunStore", "Viewer"]
