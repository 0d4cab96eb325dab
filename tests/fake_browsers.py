"""Browsers without a browser: cameras that take the follow camera's moves and report them as
viser's do, on a scene host whose scene is a real viser server's (no page connected)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from server.viewer.scene import CONTROL_PANEL_PX, FOLLOW_MARGIN, project

FOV = math.radians(75.0)
"""viser's default vertical field of view."""


class FakeCamera:
    """A browser's camera of ``width`` x ``height`` px as viser reports it."""

    def __init__(self, width: int, height: int) -> None:
        self.fov, self.aspect, self.image_width = FOV, width / height, width
        self.position = np.array([0.0, -100.0, 50.0])
        self.look_at = np.zeros(3)
        self.far = 1000.0

    def on_update(self, callback: Any) -> Any:
        return callback

    def project(self, points: Any) -> np.ndarray:
        """(N, 2) image coordinates of ``points`` (viewer frame) in this camera."""
        return project(points, self.position, self.look_at, fov=self.fov, aspect=self.aspect)

    def window(self) -> tuple[float, float, float]:
        """(x0, half-width, half-height) in image coordinates of the part of the view where
        the follow keeps the drones: left of the control panel, inside the margin."""
        reserve = CONTROL_PANEL_PX / self.image_width if self.image_width >= 3 * 345 else 0.0
        return -reserve, (1.0 - FOLLOW_MARGIN) * (1.0 - reserve), 1.0 - FOLLOW_MARGIN


class FakeClient:
    def __init__(self, client_id: int, width: int = 1280, height: int = 800) -> None:
        self.client_id = client_id
        self.camera = FakeCamera(width, height)


class FakeHost:
    """A scene host (``server.viewer.scene.SceneHost``) drawing on ``server`` whose browsers
    are ``clients``."""

    def __init__(self, server: viser.ViserServer, *clients: FakeClient) -> None:
        self._server = server
        self.clients = {c.client_id: c for c in clients}

    @property
    def scene(self) -> viser.SceneApi:
        return self._server.scene

    @property
    def initial_camera(self) -> viser.InitialCameraConfig:
        return self._server.initial_camera

    def get_clients(self) -> dict[int, Any]:
        return dict(self.clients)
