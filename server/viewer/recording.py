"""Export a run or a single-drone mission as a viser recording (``.viser``) or a standalone
HTML page.

The frames are replayed into a throwaway, unconnected viser server whose scene serializer
records them (viser 1.1.1's ``get_scene_serializer``), so the live server's scene is untouched.
A ``.viser`` file plays in viser's client (``index.html?playbackPath=...``); the HTML page
plays by itself, offline, with a timeline bar.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import viser

from server.viewer.gate import refuse_share_url
from server.viewer.mission import MissionReplay
from server.viewer.mission_scene import MissionScene
from server.viewer.scene import SceneOptions, SwarmScene
from server.viewer.source import Replay

MAX_FRAMES = 3000
"""Most frames written; longer runs are decimated evenly."""


def _recording_server() -> viser.ViserServer:
    """A viser server on a free loopback port for drawing a recording; like every viser server
    of this project it opens no share tunnel, whatever a client sends it."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    refuse_share_url(server)
    return server


def export_replay(
    replay: Replay, options: SceneOptions, *, fmt: Literal["viser", "html"] = "viser"
) -> bytes:
    """The recording of ``replay`` drawn with ``options``, played at the run's own pace."""
    server = _recording_server()
    try:
        scene = SwarmScene(server)
        scene.build(replay.frame(0))
        serializer = server.get_scene_serializer()
        previous = None
        for k in _frame_indices(replay.n_frames):
            frame = replay.frame(int(k))
            previous = _sleep_until(serializer, previous, frame.time)
            scene.update(frame, options, wall_time=frame.time)
        return _finish(serializer, fmt)
    finally:
        server.stop()


def export_mission(
    mission: MissionReplay, options: SceneOptions, *, fmt: Literal["viser", "html"] = "viser"
) -> bytes:
    """The recording of a flown ``mission`` (drone, plan, trail, city), at its own pace."""
    server = _recording_server()
    try:
        scene = MissionScene(server)
        scene.build(mission)
        serializer = server.get_scene_serializer()
        previous = None
        for k in _frame_indices(len(mission.time)):
            t = float(mission.time[k])
            previous = _sleep_until(serializer, previous, t)
            scene.update(mission, int(k), options, wall_time=t)
        return _finish(serializer, fmt)
    finally:
        server.stop()


def _frame_indices(n_frames: int) -> npt.NDArray[np.int64]:
    """At most ``MAX_FRAMES`` sample indices, evenly spread over ``n_frames``."""
    spread = np.linspace(0, n_frames - 1, min(n_frames, MAX_FRAMES))
    return np.unique(spread.round().astype(np.int64))


def _sleep_until(serializer: Any, previous: float | None, t: float) -> float:
    """Advance the recording's clock from ``previous`` to ``t`` [s]; returns ``t``."""
    if previous is not None:
        serializer.insert_sleep(max(t - previous, 0.0))
    return t


def _finish(serializer: Any, fmt: Literal["viser", "html"]) -> bytes:
    if fmt == "html":
        return serializer.as_html().encode("utf-8")
    return serializer.serialize()
