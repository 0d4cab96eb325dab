"""The classroom demo: its preset's figures, the lesson presets, and the camera that follows the
swarm (framing, smoothness, a user's take-over)."""

from __future__ import annotations

import asyncio
import math
import shutil

import numba
import numpy as np
import pytest

from server.viewer.scene import (
    CONTROL_PANEL_PX,
    FOLLOW_MARGIN,
    FOLLOW_MIN_DISTANCE,
    FollowCamera,
    SceneOptions,
    fit_distance,
    follow_pose,
    project,
    view_forward,
)
from sim import Simulation, load_config
from sim.config import preset_names
from sim.parallel import set_threads
from tests.helpers import CHROMIUM

LESSONS = [
    "lesson_alignment_off",
    "lesson_alignment_on",
    "lesson_obstacles",
    "lesson_repulsion",
    "lesson_side_by_side",
]
FOV = math.radians(75.0)  # viser's default vertical field of view


@pytest.fixture
def one_thread():
    """Small swarms run their kernels on one thread (no thread pool to wake on busy cores);
    results are the same for any number of threads (sim.parallel)."""
    before = numba.get_num_threads()
    set_threads(1)
    yield
    set_threads(before)


def window(record, start=30.0, stop=120.0):
    return (record.time >= start - 1e-9) & (record.time <= stop + 1e-9)


# ------------------------------------------------------------------------------------------
# The classroom preset


def test_the_classroom_runs_a_whole_lesson_on_its_course():
    config = load_config("classroom")
    assert 3600 <= config.sim.end_time <= 86_400
    assert config.course.enabled and config.swarm.mode == "migration"
    assert config.swarm.nb_agents == 40 and config.swarm.v_ref == 4.0
    assert config.map.generator == "random_forest" and config.map.width == 600.0
    assert config.title and config.description


def test_the_classroom_flocks_calmly_from_30_to_120_s(one_thread):
    config = load_config("classroom", {"sim.end_time": 120.0})
    sim = Simulation(config)
    record = sim.run()
    w = window(record)
    series = record.series
    swarm = config.swarm
    assert np.nanmean(series["speed_mean"][w]) >= 0.6 * swarm.v_ref
    assert np.nanmean(series["accel_mean"][w]) < 0.5 * swarm.max_a
    assert np.all(series["union"][w] == 1.0)
    assert np.all(series["collisions_agents"][w] == 0)
    assert np.all(series["collisions_obstacles"][w] == 0)
    assert sim.totals["agent_collision_steps"] == 0
    assert sim.totals["obstacle_collision_steps"] == 0
    low = np.array(config.map.bl_corner)
    ne = record.pos[:, :, :2]
    assert (ne >= low).all() and (ne <= low + config.map.width).all()


@pytest.mark.slow
def test_the_classroom_stays_in_its_forest_for_1200_s(one_thread):
    config = load_config("classroom", {"sim.end_time": 1200.0, "sim.sample_period": 0.5})
    sim = Simulation(config)
    record = sim.run()
    low = np.array(config.map.bl_corner)
    ne = record.pos[:, :, :2]
    assert (ne >= low).all() and (ne <= low + config.map.width).all()
    assert np.all(record.series["union"] == 1.0)
    assert sim.totals["agent_collision_steps"] == 0
    assert sim.totals["obstacle_collision_steps"] == 0
    late = record.time >= 30
    assert np.nanmean(record.series["speed_mean"][late]) >= 0.6 * config.swarm.v_ref
    assert np.nanmean(record.series["accel_mean"][late]) < 0.5 * config.swarm.max_a


# ------------------------------------------------------------------------------------------
# Lesson presets


def test_lesson_presets_are_small_and_described_in_one_line():
    assert [n for n in preset_names() if n.startswith("lesson_")] == LESSONS
    for name in LESSONS:
        config = load_config(name)
        assert config.swarm.nb_agents <= 40, name
        assert config.title.startswith("Lesson: "), name
        assert config.description and "\n" not in config.description, name
        assert config.sim.end_time >= 1800, name
        # bounded for a whole lesson: an endless course, or walls
        assert config.course.enabled or config.map.arena_enabled, name


@pytest.mark.parametrize("name", ["lesson_repulsion", "lesson_obstacles"])
def test_lessons_on_a_course_fly_calmly(name, one_thread):
    config = load_config(name, {"sim.end_time": 90.0, "sim.sample_period": 0.5})
    sim = Simulation(config)
    record = sim.run()
    w = window(record, 30.0, 90.0)
    assert np.nanmean(record.series["speed_mean"][w]) >= 0.6 * config.swarm.v_ref
    assert np.nanmean(record.series["accel_mean"][w]) < 0.5 * config.swarm.max_a
    assert np.all(record.series["union"][w] == 1.0)
    assert sim.totals["agent_collision_steps"] == sim.totals["obstacle_collision_steps"] == 0


def test_the_repulsion_lesson_spreads_a_packed_swarm(one_thread):
    config = load_config("lesson_repulsion", {"sim.end_time": 30.0, "sim.sample_period": 0.5})
    record = Simulation(config).run()
    nn = record.series["dist_nn_mean"]
    assert nn[0] < 4.0 and nn[-1] > 2 * nn[0]


def test_alignment_makes_the_boxed_swarm_a_flock(one_thread):
    order = {}
    for name in ("lesson_alignment_on", "lesson_alignment_off"):
        config = load_config(name, {"sim.end_time": 60.0, "sim.sample_period": 0.5})
        record = Simulation(config).run()
        order[name] = float(np.nanmean(record.series["order"][record.time >= 30]))
        assert np.all(record.series["collisions_agents"] == 0)
        arena = np.array(config.map.arena)
        assert (record.pos >= arena[:, 0]).all() and (record.pos <= arena[:, 1]).all()
    assert order["lesson_alignment_on"] > 0.9 > 0.5 > order["lesson_alignment_off"]


# ------------------------------------------------------------------------------------------
# Framing: a pure function, checked with numbers


def test_follow_is_on_by_default():
    assert SceneOptions().follow is True


@pytest.mark.parametrize("aspect", [16 / 9, 1.0, 0.6])
@pytest.mark.parametrize("heading", [(0.0, 1.0), (1.0, 0.0), (-1.0, -1.0), (0.3, -0.7)])
def test_every_drone_projects_inside_the_viewport_with_the_margin(heading, aspect):
    rng = np.random.default_rng(7)
    drones = rng.normal(size=(40, 3)) * [40.0, 20.0, 8.0] + [300.0, 150.0, 35.0]
    position, look_at = follow_pose(drones, heading, fov=FOV, aspect=aspect)
    xy = project(drones, position, look_at, fov=FOV, aspect=aspect)
    assert np.isfinite(xy).all()  # all in front of the camera
    assert np.abs(xy).max() <= 1.0 - FOLLOW_MARGIN + 1e-9
    # tight: the outermost drone touches the margin, unless the minimum distance holds
    distance = np.linalg.norm(look_at - position)
    assert distance == pytest.approx(FOLLOW_MIN_DISTANCE) or np.abs(xy).max() == pytest.approx(
        1.0 - FOLLOW_MARGIN
    )
    # from behind and above, looking at the centroid
    np.testing.assert_allclose(look_at, drones.mean(axis=0), atol=1e-9)
    view = look_at - position
    assert view[:2] @ np.asarray(heading) > 0 and position[2] > look_at[2]
    # the ground under the swarm is in view too (the grid, the trunks' feet)
    ground = np.array([[*look_at[:2], 0.0]])
    assert np.abs(project(ground, position, look_at, fov=FOV, aspect=aspect)).max() < 1.0


@pytest.mark.parametrize("reserve", [0.2, 0.3])
def test_the_swarm_is_framed_clear_of_the_control_panel(reserve):
    """With the right ``reserve`` share of the width kept clear, the drones fill the window
    left of it: image x in [x0 - w, x0 + w], x0 = -reserve, w = (1 - margin)(1 - reserve)."""
    rng = np.random.default_rng(11)
    drones = rng.normal(size=(40, 3)) * [50.0, 30.0, 8.0] + [100.0, -40.0, 35.0]
    for heading in ((0.0, 1.0), (1.0, 0.3), (-0.5, -1.0)):
        position, look_at = follow_pose(
            drones, heading, fov=FOV, aspect=16 / 9, reserve_right=reserve
        )
        x = project(drones, position, look_at, fov=FOV, aspect=16 / 9)[:, 0]
        half = (1.0 - FOLLOW_MARGIN) * (1.0 - reserve)
        assert x.max() <= -reserve + half + 1e-9 and x.min() >= -reserve - half - 1e-9
        centroid = project(drones.mean(axis=0), position, look_at, fov=FOV, aspect=16 / 9)
        assert centroid[0, 0] == pytest.approx(-reserve)


def test_fit_distance_by_hand():
    """Two drones 10 m either side of the target across the view, camera looking north and
    level: tan(37.5 deg) * 0.8 * aspect 1 = 0.6139, so D = 10 / 0.6139 = 16.29 m."""
    drones = np.array([[-10.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    d = fit_distance(drones, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), fov=FOV, aspect=1.0, margin=0.2)
    assert d == pytest.approx(10.0 / (0.8 * math.tan(FOV / 2)))
    # a drone 5 m nearer the camera must fit at its own depth: D - 5 >= 10 / 0.6139
    nearer = np.array([[10.0, -5.0, 0.0]])
    d2 = fit_distance(nearer, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), fov=FOV, aspect=1.0, margin=0.2)
    assert d2 == pytest.approx(d + 5.0)


def test_a_tight_swarm_is_seen_from_the_minimum_distance():
    drones = np.array([[0.0, 0.0, 30.0], [1.0, 1.0, 31.0]])
    position, look_at = follow_pose(drones, (0.0, 1.0), fov=FOV, aspect=16 / 9)
    assert np.linalg.norm(position - look_at) == pytest.approx(FOLLOW_MIN_DISTANCE)
    np.testing.assert_allclose((look_at - position) / FOLLOW_MIN_DISTANCE, view_forward((0, 1)))


# ------------------------------------------------------------------------------------------
# The following camera on fake browsers: smooth, every drone in view, take-over


class FakeCamera:
    def __init__(self, aspect: float) -> None:
        self.fov, self.aspect = FOV, aspect
        self.image_width = round(700 * aspect)  # px: the control panel takes a share
        self.position = np.array([0.0, -100.0, 50.0])
        self.look_at = np.zeros(3)
        self.callbacks = []

    def on_update(self, callback):
        self.callbacks.append(callback)
        return callback

    def report(self, position=None):
        """The browser sends its camera (its current one, or where its user dragged it)."""
        if position is not None:
            self.position = np.asarray(position, dtype=float)
        for callback in self.callbacks:
            asyncio.run(callback(self))


class FakeClient:
    def __init__(self, client_id: int, aspect: float) -> None:
        self.client_id = client_id
        self.camera = FakeCamera(aspect)


class FakeServer:
    def __init__(self, *clients: FakeClient) -> None:
        self.clients = {c.client_id: c for c in clients}

    def get_clients(self):
        return dict(self.clients)


def flying_swarm(t: float) -> tuple[np.ndarray, np.ndarray]:
    """40 drones (viewer frame) circling at 4 m/s round a 150 m turn, their spread breathing
    between 15 and 45 m, with a little per-drone wobble."""
    rng = np.random.default_rng(1)
    offsets = rng.normal(size=(40, 3)) * [1.0, 1.0, 0.3]
    angle = 4.0 * t / 150.0
    centre = np.array([150.0 * math.cos(angle), 150.0 * math.sin(angle), 35.0])
    spread = 30.0 + 15.0 * math.sin(t / 7.0)
    wobble = 0.3 * np.sin(t * 2.0 + np.arange(40))[:, None]
    pos = centre + offsets * spread + wobble
    vel = np.tile([-4.0 * math.sin(angle), 4.0 * math.cos(angle), 0.0], (40, 1))
    return pos, vel


def test_the_follow_camera_is_smooth_and_keeps_every_drone_in_view():
    wide, tall = FakeClient(1, 16 / 9), FakeClient(2, 0.7)
    camera = FollowCamera(FakeServer(wide, tall))
    steps = []
    previous = {}
    for k in range(30 * 60):  # one minute at 30 frames per second
        t = k / 30.0
        pos, vel = flying_swarm(t)
        camera.update(pos, vel, wall_time=t)
        for client in (wide, tall):
            cam = client.camera
            xy = project(pos, cam.position, cam.look_at, fov=cam.fov, aspect=cam.aspect)
            # left of the control panel where the browser is wide enough for it to matter
            wide_enough = cam.image_width >= 3 * CONTROL_PANEL_PX
            reserve = CONTROL_PANEL_PX / cam.image_width if wide_enough else 0.0
            half = (1.0 - FOLLOW_MARGIN) * (1.0 - reserve)
            assert np.abs(xy[:, 0] + reserve).max() <= half + 1e-6, (k, client.client_id)
            assert np.abs(xy[:, 1]).max() <= 1.0 - FOLLOW_MARGIN + 1e-6, (k, client.client_id)
            if client.client_id in previous:
                steps.append(np.linalg.norm(cam.position - previous[client.client_id]))
            previous[client.client_id] = np.array(cam.position, dtype=float)
    steps = np.array(steps).reshape(-1, 2)
    # the swarm moves 0.13 m a frame; its spread changes by at most 0.07 m a frame: the camera
    # never jumps, and its speed changes smoothly from frame to frame (no jitter)
    assert steps.max() < 1.5
    assert np.abs(np.diff(steps, axis=0)).max() < 0.1


def test_a_user_who_moves_the_camera_takes_it_over_until_follow_is_ticked_again():
    mine, other = FakeClient(1, 16 / 9), FakeClient(2, 16 / 9)
    camera = FollowCamera(FakeServer(mine, other))
    pos, vel = flying_swarm(0.0)
    camera.update(pos, vel, wall_time=0.0)
    # before the browser has echoed a server move, its reports (say, its start-up camera) are
    # not taken for the user's
    mine.camera.report(np.array([1.0, 2.0, 3.0]))
    assert not camera.taken(1)
    camera.update(pos, vel, wall_time=0.1)
    mine.camera.report()  # the echo of the server's move
    other.camera.report()
    stale = np.array(mine.camera.position, dtype=float)
    camera.update(*flying_swarm(0.5), wall_time=0.5)
    mine.camera.report(stale)  # a slow browser reporting an older server move
    assert not camera.taken(1)
    dragged = np.array(mine.camera.position) + [30.0, -5.0, 2.0]
    mine.camera.report(dragged)  # the user dragged the view
    assert camera.taken(1) and not camera.taken(2)
    for k in range(1, 30):
        camera.update(*flying_swarm(0.5 + k / 30), wall_time=0.5 + k / 30)
    np.testing.assert_array_equal(mine.camera.position, dragged)  # left where the user put it
    assert np.linalg.norm(other.camera.position - stale) > 1.0  # the other browser follows on
    camera.release()  # Follow ticked again
    camera.update(*flying_swarm(2.0), wall_time=2.0)
    assert not camera.taken(1)
    assert np.linalg.norm(mine.camera.position - dragged) > 1.0


# ------------------------------------------------------------------------------------------
# The same in a real browser: viser's camera reports, a mouse drag, Follow ticked again


@pytest.mark.browser
@pytest.mark.slow  # about 20 s: a headless Chromium renders this scene at about 1 frame/s
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium")
def test_a_mouse_drag_in_the_browser_takes_the_camera_over():
    playwright = pytest.importorskip("playwright.sync_api")
    from server.live import LiveSession
    from server.viewer import Viewer
    from tests.helpers import launch_chromium, wait_for

    config = load_config(
        "classroom", {"swarm.nb_agents": 12, "map.density": 0.01, "sim.end_time": 300}
    )
    session = LiveSession(config, speed=1.0)
    session.start()
    viewer = Viewer(session, port=0)
    viewer.start()
    try:
        with playwright.sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport={"width": 1000, "height": 700})
            page.goto(viewer.url)
            page.bring_to_front()  # headless: frames, and so camera messages, run in front
            assert wait_for(lambda: len(viewer.server.get_clients()) == 1, timeout=60)
            client = next(iter(viewer.server.get_clients().values()))
            follow = viewer.scene.camera
            browser_state = lambda: follow._browsers.get(client.client_id)  # noqa: E731
            assert wait_for(lambda: browser_state() is not None and browser_state().armed, 60)
            assert not follow.taken(client.client_id)  # its echoes are recognised
            # headless Chromium draws about 1 frame/s: a drag while the follow camera moves
            # races the server's next pose (6 to 9 drags of 5 s each here); paused, the swarm
            # and so the camera stay put, and the first drag shows
            session.pause()

            def drag() -> bool:
                """Drag the view a little (as a person would, over a few frames)."""
                page.mouse.move(300, 400)
                page.mouse.down()
                page.mouse.move(420, 430, steps=20)
                page.mouse.up()
                return follow.taken(client.client_id)

            assert wait_for(drag, timeout=60, poll=0.5)
            session.play()
            viewer.options.follow = False  # Follow unticked ...
            assert wait_for(lambda: viewer.scene._follow_paused, timeout=30)
            viewer.options.follow = True  # ... and ticked again
            assert wait_for(lambda: not follow.taken(client.client_id), timeout=30)
            browser.close()
    finally:
        viewer.stop()
        session.stop()
