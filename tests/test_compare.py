"""Two swarms side by side (``compare.algorithm``): the paper's comparison of Olfati-Saber and
Vasarhelyi in one live scene, same start, each swarm in its own lane, coloured by algorithm,
both metric series plotted."""

import math

import numpy as np
import pytest
import viser
from fastapi.testclient import TestClient

from server.api import create_app
from server.live import LiveSession
from server.settings import Settings
from server.viewer import Viewer
from server.viewer.colours import ALGORITHM_COLOURS
from server.viewer.frames import ned_to_viewer
from server.viewer.plots import SECOND_PREFIX, SIDE_BY_SIDE
from server.viewer.sandbox import SandboxLimits, fork_config
from server.viewer.scene import SceneOptions, SwarmScene
from server.viewer.source import live_frame
from server.viewer.viewer import status_text
from sim.config import ConfigError, load_config
from sim.lanes import LANE_GAP, east_of, lane_offset
from sim.simulation import Simulation, run_config
from tests.fake_browsers import FakeClient, FakeHost
from tests.helpers import wait_for

SMALL = {"swarm.nb_agents": 6}


def side_by_side(overrides=None):
    return load_config("lesson_side_by_side", {**SMALL, **(overrides or {})})


def test_the_second_swarm_is_the_same_configuration_with_the_other_algorithm():
    config = side_by_side()
    second = config.second_swarm()
    assert second is not None and second.swarm.algorithm == "olfati_saber"
    assert second.compare.algorithm is None
    first_data, second_data = config.model_dump(), second.model_dump()
    for data in (first_data, second_data):
        data["swarm"].pop("algorithm")
        data.pop("compare")
    assert first_data == second_data
    start_first, start_second = Simulation(config).state.pos, Simulation(second).state.pos
    assert np.array_equal(start_first, start_second)  # the same start
    assert load_config("classroom").second_swarm() is None


@pytest.mark.parametrize(
    ("algorithm", "words"),
    [("vasarhelyi", "first swarm already flies"), ("boids_x", "unknown algorithm")],
)
def test_a_bad_comparison_is_refused_naming_the_field(algorithm, words):
    with pytest.raises(ConfigError, match=rf"compare\.algorithm: .*{words}"):
        load_config("classroom", {"compare.algorithm": algorithm})


def test_the_live_session_steps_both_swarms_as_separate_runs_would():
    config = side_by_side()
    session = LiveSession(config, speed=math.inf, playing=False)
    session.step(150)
    state = session.state()
    assert state.second is not None and state.second_record is not None
    alone = {}
    for name, cfg in (("first", config), ("second", config.second_swarm())):
        sim = Simulation(cfg)
        sim.step(150)
        alone[name] = sim.state
    assert np.array_equal(state.snapshot.pos, alone["first"].pos)
    east = lane_offset(config.map, state.snapshot.world)
    assert np.array_equal(state.second.pos, east_of(alone["second"].pos, east))  # its lane
    assert state.second.time == state.snapshot.time == pytest.approx(1.5)
    assert state.second_record.config["swarm"]["algorithm"] == "olfati_saber"
    assert len(state.second_record.time) == len(state.record.time) > 0


def test_live_changes_and_resets_reach_both_swarms():
    session = LiveSession(side_by_side(), speed=math.inf, playing=False)
    session.set_params({"swarm.v_ref": 5.5})
    session.step(3)
    assert session.state().second.config.swarm.v_ref == 5.5
    session.reset()
    assert session.state().second.time == 0.0
    session.reset(load_config(None, SMALL))  # one swarm again
    assert session.state().second is None and session.status()["compare"] is None


def test_a_frame_holds_both_swarms_grouped_by_algorithm():
    session = LiveSession(side_by_side(), speed=math.inf, playing=False)
    session.step(20)
    state = session.state()
    frame = live_frame(state.snapshot, state.generation, state.second)
    n = len(state.snapshot.pos)
    assert frame.pos.shape == (2 * n, 3) and frame.first_swarm_size == n
    assert frame.group_names == ("vasarhelyi", "olfati_saber")
    assert list(frame.groups) == [0] * n + [1] * n
    second_links = frame.neighbours[n:]
    assert np.all((second_links == -1) | (second_links >= n))  # neighbours in its own swarm
    assert np.array_equal(frame.pos[n:], state.second.pos)


def test_the_viewer_draws_two_swarms_in_their_colours_and_plots_both(tmp_path):
    session = LiveSession(side_by_side(), speed=5.0)
    session.start()
    viewer = Viewer(session, port=0)
    viewer.start()
    try:
        side = viewer.gui.plots.side_by_side

        def plotted() -> bool:
            chart = side.charts.get(SIDE_BY_SIDE[0][0])
            return bool(side.folder.visible and chart is not None and len(chart.data[0]) > 3)

        assert wait_for(plotted, 120)
        assert viewer.scene.n_agents == 12
        colours = viewer.scene.drones.batched_colors
        assert {tuple(c) for c in colours[:6]} == {ALGORITHM_COLOURS["vasarhelyi"][0]}
        assert {tuple(c) for c in colours[6:]} == {ALGORITHM_COLOURS["olfati_saber"][0]}
        _, first, second = side.charts[SIDE_BY_SIDE[0][0]].data
        defined = np.isfinite(first) & np.isfinite(second)  # order is undefined at rest (t = 0)
        assert defined.sum() >= 3
        assert not np.array_equal(first[defined], second[defined])  # two swarms, two curves
        assert side.algorithms == ("vasarhelyi", "olfati_saber")
        assert "two swarms of 6 drones" in viewer.gui.status.content
        session.reset(load_config(None, SMALL))
        assert wait_for(lambda: viewer.scene.n_agents == 6 and not side.folder.visible, 60)
    finally:
        viewer.stop()
        session.stop()


def test_rest_reports_the_second_swarm(monkeypatch):
    session = LiveSession(side_by_side(), speed=math.inf, playing=False)
    session.step(30)
    with TestClient(create_app(Settings(), live=session)) as client:
        status = client.get("/api/live").json()
        assert status["compare"] == "olfati_saber"
        assert set(status["second_metrics"]) == set(status["metrics"])
        series = client.get("/api/live/metrics", params={"swarm": "second", "series": "order"})
        assert series.status_code == 200
        expected = session.state().second_record.series["order"]
        got = np.array(series.json()["order"], dtype=float)  # null where not finite
        assert np.array_equal(got, expected, equal_nan=True)
        session.reset(load_config(None, SMALL))
        missing = client.get("/api/live/metrics", params={"swarm": "second"})
        assert missing.status_code == 404 and "swarm" in missing.json()["detail"]
        assert client.get("/api/live").json()["second_metrics"] is None
        restarted = client.post(
            "/api/live/restart", json={"overrides": {"compare.algorithm": "olfati_saber"}}
        )
        assert restarted.status_code == 200, restarted.text
        assert session.state().second.config.swarm.algorithm == "olfati_saber"


def test_a_sandbox_forks_the_first_swarm_only():
    forked = fork_config(side_by_side(), SandboxLimits())
    assert forked.compare.algorithm is None and forked.swarm.algorithm == "vasarhelyi"


def test_the_status_line_counts_two_swarms():
    status = LiveSession(side_by_side(), playing=False).status()
    assert "two swarms of 6 drones" in status_text(status, 1.0)
    assert SECOND_PREFIX == "second."


def test_the_lesson_shows_the_papers_difference_without_collisions():
    """Over 60 s of the lesson (25 drones each): neither swarm collides or splits, and the
    difference the lesson points at is there: Olfati-Saber, with no acceleration limit in
    SwarmLab, brakes and turns several times harder than Vasarhelyi, which keeps to max_a."""
    config = load_config("lesson_side_by_side", {"sim.end_time": 60.0})
    runs = {cfg.swarm.algorithm: run_config(cfg) for cfg in (config, config.second_swarm())}
    for record in runs.values():
        assert record.totals["agent_collision_steps"] == 0
        assert record.totals["obstacle_collision_steps"] == 0
        assert np.min(record.series["union"][100:]) == 1.0
    max_a = config.swarm.max_a
    assert np.max(runs["vasarhelyi"].series["accel_max"]) <= max_a + 1e-9
    assert np.mean(runs["olfati_saber"].series["accel_max"]) > 3 * max_a


# ------------------------------------------------------------------------------------------
# Lanes: the second swarm flies its own copy of the world, shown east of the first


def test_the_second_lane_stands_east_of_the_first_world_with_a_gap():
    config = load_config("lesson_side_by_side")
    world = Simulation(config).world
    east = lane_offset(config.map, world)
    assert east == config.map.width + LANE_GAP == 650.0
    cylinders = world.cylinders
    first_east_edge = np.max(cylinders[:, 1] + cylinders[:, 2])
    second_west_edge = np.min(cylinders[:, 1] - cylinders[:, 2]) + east
    assert second_west_edge - first_east_edge >= LANE_GAP  # the two forests do not overlap
    # obstacles beyond the map square widen the lane
    wide = load_config(
        None,
        {
            "map.generator": "list",
            "map.cylinders": [[50.0, -100.0, 5.0], [50.0, 400.0, 10.0]],
            "map.width": 300.0,
        },
    )
    assert lane_offset(wide.map, Simulation(wide).world) == 410.0 + 105.0 + LANE_GAP


def test_the_second_swarm_flies_as_its_configuration_alone_bit_for_bit():
    """Translation invariance kept exactly: the second swarm's series, totals and trajectory
    are those of the same configuration (the other algorithm) flown alone; only its snapshot
    (positions, world) is shown in the lane, moved east by the lane offset."""
    config = side_by_side({"sim.end_time": 20.0, "swarm.nb_agents": 10})
    session = LiveSession(config, speed=math.inf, playing=False)
    session.step(config.sim.n_steps)
    state = session.state()
    alone = Simulation(config.second_swarm())
    record = alone.run()
    assert state.second_record.series.keys() == record.series.keys()
    for name, values in record.series.items():
        assert np.array_equal(state.second_record.series[name], values, equal_nan=True), name
    assert state.second_record.totals == record.totals
    assert np.array_equal(state.second_record.pos, record.pos)
    east = lane_offset(config.map, alone.world)
    np.testing.assert_array_equal(state.second.pos, east_of(alone.state.pos, east))
    np.testing.assert_array_equal(state.second.vel, alone.state.vel)
    lane = state.second.world
    np.testing.assert_array_equal(lane.cylinders[:, 1], alone.world.cylinders[:, 1] + east)
    np.testing.assert_array_equal(lane.cylinders[:, [0, 2]], alone.world.cylinders[:, [0, 2]])
    assert state.second.metrics == alone.snapshot().metrics


def test_a_frame_of_two_lanes_keeps_the_swarms_apart():
    session = LiveSession(side_by_side(), speed=math.inf, playing=False)
    session.step(300)
    state = session.state()
    frame = live_frame(state.snapshot, state.generation, state.second)
    n = frame.first_swarm_size
    first, second = frame.pos[:n, 1], frame.pos[n:, 1]  # east
    assert second.min() - first.max() > 500.0


@pytest.fixture
def viser_server():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def test_the_follow_camera_shows_both_lanes_apart_and_inside_the_frame(viser_server):
    """Over the first 90 s of the lesson (25 drones each), in a 1280 x 800 browser: each
    swarm's projected bounding box lies inside the frame (left of the control panel, within
    the margin), the two boxes never overlap, and the two labels stand apart."""
    config = load_config("lesson_side_by_side")
    session = LiveSession(config, speed=math.inf, playing=False)
    browser = FakeClient(1, 1280, 800)
    scene = SwarmScene(FakeHost(viser_server, browser))
    options = SceneOptions(trails=False)
    state = session.state()
    scene.build(live_frame(state.snapshot, state.generation, state.second))
    x0, half_x, half_y = browser.camera.window()
    gaps = []
    for k in range(1, 90 * 10 + 1):  # 10 frames a simulated second, wall clock = sim clock
        session.step(10)
        state = session.state()
        frame = live_frame(state.snapshot, state.generation, state.second)
        scene.update(frame, options, wall_time=k / 10)
        scene.follow(frame)
        xy = browser.camera.project(ned_to_viewer(frame.pos))
        n = frame.first_swarm_size
        boxes = [(xy[:n].min(axis=0), xy[:n].max(axis=0)), (xy[n:].min(axis=0), xy[n:].max(axis=0))]
        for low, high in boxes:
            assert low[0] >= x0 - half_x - 1e-6 and high[0] <= x0 + half_x + 1e-6, k
            assert low[1] >= -half_y - 1e-6 and high[1] <= half_y + 1e-6, k
        (low1, high1), (low2, high2) = boxes
        gap = max(low2[0] - high1[0], low1[0] - high2[0], low2[1] - high1[1], low1[1] - high2[1])
        gaps.append(gap)
        labels = browser.camera.project(np.array([lbl.position for lbl in scene.swarm_labels]))
        assert np.abs(labels[0] - labels[1]).max() > 0.3, k  # about 190 px or more apart
    assert min(gaps) > 0.0  # the boxes never overlap
