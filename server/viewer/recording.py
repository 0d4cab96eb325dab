"""Export a run as a viser recording (``.viser``) or a standalone HTML page.

The frames are replayed into a throwaway, unconnected viser server whose scene serializer
records them (viser 1.1.1's ``get_scene_serializer``), so the live server's scene is untouched.
A ``.viser`` file plays in viser's client (``index.html?playbackPath=...``); the HTML page
plays by itself, offline, with a timeline bar.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import viser

from server.viewer.scene import SceneOptions, SwarmScene
from server.viewer.source import Replay

MAX_FRAMES = 3000
"""Most frames written; longer runs are decimated evenly."""


def export_replay(
    replay: Replay, options: SceneOptions, *, fmt: Literal["viser", "html"] = "viser"
) -> bytes:
    """The recording of ``replay`` drawn with ``options``, played at the run's own pace."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = SwarmScene(server)
        scene.build(replay.frame(0))
        serializer = server.get_scene_serializer()
        indices = np.unique(
            np.linspace(0, replay.n_frames - 1, min(replay.n_frames, MAX_FRAMES))
            .round()
            .astype(int)
        )
        previous = float(replay.time[indices[0]])
        for k in indices:
            frame = replay.frame(int(k))
            serializer.insert_sleep(max(frame.time - previous, 0.0))
            previous = frame.time
            scene.update(frame, options, wall_time=frame.time)
        if fmt == "html":
            return serializer.as_html().encode("utf-8")
        return serializer.serialize()
    finally:
        server.stop()
