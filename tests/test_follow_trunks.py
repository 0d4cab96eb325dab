"""The follow camera keeps the trunks out of its line of sight to the swarm and every drone in
the frame: the geometry by hand, the choice of a view, and a minute of the classroom demo seen
by browsers of three sizes (server-side projections in the cameras the browsers report)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import viser

from server.live import LiveSession
from server.viewer.frames import ned_to_viewer
from server.viewer.scene import (
    FOLLOW_MAX_PITCH,
    FOLLOW_MAX_YAW,
    FOLLOW_PITCH,
    FOLLOW_PITCH_STEP,
    FOLLOW_YAW_STEP,
    SceneOptions,
    SwarmScene,
    clear_view,
    ease_view,
    sight_blocked,
    sights_of,
    trunks_of,
)
from server.viewer.source import live_frame
from sim import load_config
from tests.fake_browsers import FakeClient, FakeHost

TRUNK = np.array([[0.0, 50.0, 5.0, 100.0]])
"""One trunk 50 m north of the origin: 5 m radius, 100 m tall (x east, y north, r, height)."""


def sight(x: float, y: float, z: float, among: float = 0.0) -> np.ndarray:
    return np.array([[x, y, z, among]])


def test_a_trunk_between_the_camera_and_the_swarm_blocks_the_sight():
    swarm = sight(0.0, 100.0, 30.0)
    assert sight_blocked((0.0, 0.0, 30.0), swarm, TRUNK)  # straight through it
    assert not sight_blocked((20.0, 0.0, 30.0), swarm, TRUNK)  # passes 10 m east of its axis
    assert sight_blocked((20.0, 0.0, 30.0), swarm, TRUNK, clearance=6.0)  # kept 6 m off bark
    assert not sight_blocked((0.0, 0.0, 190.0), swarm, TRUNK)  # over its top at y = 50 (110 m)
    assert sight_blocked((0.0, 0.0, 170.0), swarm, TRUNK)  # crosses y = 50 at 100 m: its top
    assert not sight_blocked((0.0, 120.0, 30.0), swarm, TRUNK)  # from the far side
    # a trunk the swarm stands in, or stands among the drones, is round it, not in front of it
    assert not sight_blocked((0.0, 0.0, 30.0), sight(0.0, 52.0, 30.0), TRUNK)
    assert sight_blocked((0.0, 0.0, 30.0), sight(0.0, 65.0, 30.0), TRUNK)
    assert not sight_blocked((0.0, 0.0, 30.0), sight(0.0, 65.0, 30.0, among=20.0), TRUNK)
    # widening never swallows the swarm: it stops 1 m short of it
    assert not sight_blocked((30.0, 60.0, 30.0), sight(0.0, 57.0, 30.0), TRUNK, clearance=6.0)


def test_the_camera_heads_for_the_nearest_clear_view_and_settles_back():
    base = (0.0, FOLLOW_PITCH)
    assert clear_view(base, lambda yaw, pitch: True) == base  # nothing in the way
    # blocked from behind, clear 20 degrees round: one step round beats two steps up
    round_only = lambda yaw, pitch: abs(yaw) >= 2 * FOLLOW_YAW_STEP - 1e-9  # noqa: E731
    yaw, pitch = clear_view(base, round_only)
    assert abs(yaw) == pytest.approx(2 * FOLLOW_YAW_STEP) and pitch == pytest.approx(FOLLOW_PITCH)
    # only steep views clear: up; nothing clear: the steepest from behind
    steep = lambda yaw, pitch: pitch >= FOLLOW_PITCH + 3 * FOLLOW_PITCH_STEP - 1e-9  # noqa: E731
    assert clear_view(base, steep) == pytest.approx((0.0, FOLLOW_PITCH + 3 * FOLLOW_PITCH_STEP))
    assert clear_view(base, lambda yaw, pitch: False) == (0.0, FOLLOW_MAX_PITCH)
    # on the way to a clear aim it keeps heading there, even across clear views
    aim = (FOLLOW_MAX_YAW, FOLLOW_PITCH)
    assert clear_view((0.1, FOLLOW_PITCH), lambda yaw, pitch: True, aim) == aim
    # once clear and there, it comes back a step at a time: lower first, then less swung
    high = (FOLLOW_YAW_STEP, FOLLOW_PITCH + FOLLOW_PITCH_STEP)
    assert clear_view(high, lambda yaw, pitch: True, high) == pytest.approx(
        (FOLLOW_YAW_STEP, FOLLOW_PITCH)
    )
    assert clear_view((FOLLOW_YAW_STEP, FOLLOW_PITCH), lambda yaw, pitch: True) == pytest.approx(
        base
    )


def test_the_view_starts_and_stops_turning_smoothly():
    view, rate = (0.0, FOLLOW_PITCH), (0.0, 0.0)
    aim = (math.radians(30.0), FOLLOW_PITCH)
    swings = []
    for _ in range(300):  # 10 s at 30 frames a second
        before = view
        view, rate = ease_view(view, rate, aim, 1 / 30)
        swings.append(view[0] - before[0])
    assert view[0] == pytest.approx(aim[0], abs=1e-3)
    assert swings[0] < 0.3 * max(swings)  # no sudden start
    assert np.abs(np.diff(swings)).max() < math.radians(0.2)  # nor jolts


@pytest.fixture
def viser_server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def test_a_minute_of_the_classroom_in_view_and_clear_of_the_trunks(viser_server):
    """60 s of the classroom demo at 30 frames a second (a fake clock: simulated time), seen
    by browsers of 1280 x 800, 1024 x 768 and 1920 x 1080: in the camera each one reports, no
    trunk stands between it and the swarm's centroid (trunks among the drones aside, see
    sights_of), every drone is inside the frame with the margin (left of the control panel),
    and the camera glides (no jumps, no jolts)."""
    config = load_config("classroom")
    session = LiveSession(config, speed=math.inf, playing=False)
    browsers = [FakeClient(1, 1280, 800), FakeClient(2, 1024, 768), FakeClient(3, 1920, 1080)]
    scene = SwarmScene(FakeHost(viser_server, *browsers))
    state = session.state()
    first = live_frame(state.snapshot, state.generation)
    scene.build(first)
    trunks = trunks_of(first.world)
    fps = 30
    blocked = dict.fromkeys(range(1, 4), 0)
    moves = []
    previous = None
    for k in range(1, 60 * fps + 1):
        session.step(round(k / fps / config.sim.dt) - session.state().snapshot.step)
        state = session.state()
        frame = live_frame(state.snapshot, state.generation)
        scene.update(frame, SceneOptions(trails=False), wall_time=k / fps)
        scene.follow(frame)
        pos = ned_to_viewer(frame.pos)
        for browser in browsers:
            camera = browser.camera
            blocked[browser.client_id] += sight_blocked(camera.position, sights_of(pos), trunks)
            xy = camera.project(pos)
            x0, half_x, half_y = camera.window()
            assert np.isfinite(xy).all(), k
            assert np.abs(xy[:, 0] - x0).max() <= half_x + 1e-6, (k, browser.client_id)
            assert np.abs(xy[:, 1]).max() <= half_y + 1e-6, (k, browser.client_id)
        position = np.array(browsers[0].camera.position, dtype=float)
        if previous is not None:
            moves.append(np.linalg.norm(position - previous))
        previous = position
    assert blocked == dict.fromkeys(range(1, 4), 0)
    moves = np.array(moves[1:])  # after the first framing
    assert moves.max() < 2.0  # [m per frame]
    assert np.abs(np.diff(moves)).max() < 0.2
