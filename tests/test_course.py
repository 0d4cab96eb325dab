"""The endless course (sim.course, an addition to SwarmLab): geometry, steering, off by default."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import ConfigError, Simulation, load_config
from sim.config import Config, MapParams, preset_names, read_preset
from sim.course import CourseParams, Loop, carrot, course_direction, course_loop
from sim.parallel import set_threads

COURSE_PRESETS = {"classroom", "lesson_repulsion", "lesson_obstacles", "lesson_side_by_side"}
MAP = MapParams(width=600.0)


@pytest.fixture
def one_thread():
    """Small swarms run their kernels on one thread (no thread pool to wake on busy cores);
    results are the same for any number of threads (sim.parallel)."""
    import numba

    before = numba.get_num_threads()
    set_threads(1)
    yield
    set_threads(before)


# ------------------------------------------------------------------------------------------
# Off by default


def test_a_default_config_has_no_course():
    config = Config()
    assert config.course == CourseParams()
    assert config.course.enabled is False


def test_only_the_course_presets_turn_it_on():
    for name in preset_names():
        config = load_config(name)
        assert config.course.enabled == (name in COURSE_PRESETS), name
        if name not in COURSE_PRESETS:  # the paper presets among them: no course at all
            assert "course" not in read_preset(name), name
            assert config.course == CourseParams(), name


@pytest.mark.parametrize("preset", ["paper_vasarhelyi", "paper_olfati_saber"])
def test_a_course_switched_off_changes_nothing(preset, one_thread):
    """Whatever its other settings, a disabled course leaves a run bit-identical."""
    plain = Simulation(load_config(preset, {"sim.end_time": 1.0})).run()
    off = Simulation(
        load_config(
            preset,
            {
                "sim.end_time": 1.0,
                "course.enabled": False,
                "course.waypoints": [[0.0, 0.0], [300.0, 0.0], [300.0, 300.0]],
                "course.lookahead": 7.0,
            },
        )
    ).run()
    np.testing.assert_array_equal(plain.pos, off.pos)
    np.testing.assert_array_equal(plain.vel, off.vel)


def test_the_course_steers_the_law_not_the_configuration(one_thread):
    """A lone point mass in the open: its command is v_ref times the course's direction for
    the positions the step starts from; the configuration keeps its own u_ref."""
    config = load_config(
        None,
        {
            "swarm.nb_agents": 1,
            "map.enabled": False,
            "swarm.init_edge": 0.0,
            "swarm.init_corner": [0.0, 0.0, -30.0],
            "course.enabled": True,
            "course.waypoints": [[0.0, 100.0], [100.0, 100.0], [100.0, 200.0]],
            "sim.end_time": 5.0,
        },
    )
    sim = Simulation(config)
    sim.step(200)  # up to speed (6 m/s after 0.6 s at the 10 m/s² cap)
    before = sim.state.pos.copy()
    sim.step(1)
    u = course_direction(config.course, config.map, before)
    np.testing.assert_allclose(sim.state.vel[0], config.swarm.v_ref * np.array(u), atol=1e-9)
    assert u[2] == 0.0 and math.hypot(u[0], u[1]) == pytest.approx(1.0)
    assert sim.config.swarm.u_ref == (1.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------------
# Validation


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"swarm.mode": "self_propulsion"}, "needs swarm.mode 'migration'"),
        ({"course.waypoints": [[0.0, 0.0], [10.0, 0.0]]}, "at least 3 waypoints"),
        ({"course.waypoints": [[0.0, 0.0], [0.0, 0.0], [10.0, 5.0]]}, "coincide"),
        ({"course.inset": 150.0}, "inset"),  # the default map is 300 m wide
        ({"course.lookahead": 0.0}, "lookahead"),
    ],
)
def test_bad_courses_are_refused_naming_the_field(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(None, {"course.enabled": True, **overrides})


# ------------------------------------------------------------------------------------------
# Geometry of the loop


def test_default_loop_is_the_map_square_inset_and_rounded():
    loop = course_loop(CourseParams(enabled=True), MAP)
    # a 400 m square (600 - 2 x 100) whose four corners are quarter circles of 60 m
    assert loop.length == pytest.approx(4 * (400 - 2 * 60) + 2 * math.pi * 60)
    np.testing.assert_allclose(loop.radius, 60.0)
    np.testing.assert_allclose(loop.turn, -math.pi / 2)  # anticlockwise seen from above
    np.testing.assert_allclose(loop.arc_start[0], [100.0, 440.0])  # along the south side, east
    np.testing.assert_allclose(loop.point_at(0.0), [100.0, 440.0])
    np.testing.assert_allclose(loop.point_at(loop.length), loop.point_at(0.0), atol=1e-9)
    half_arc = 60 * math.pi / 4  # half way round the first corner's quarter circle
    np.testing.assert_allclose(
        loop.point_at(half_arc), [160 - 60 / math.sqrt(2), 440 + 60 / math.sqrt(2)]
    )


def test_closest_point_and_arc_length_agree_with_brute_force():
    rng = np.random.default_rng(3)
    for corners, radius in (
        (course_loop(CourseParams(enabled=True), MAP), None),
        (np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 80.0]]), 30.0),  # sides too short: smaller
        (np.array([[0.0, 0.0], [0.0, 90.0], [60.0, 120.0], [120.0, 40.0]]), 0.0),  # sharp
    ):
        loop = corners if radius is None else Loop.rounded(corners, radius)
        dense = loop.polyline(0.25)
        for point in rng.uniform(-150, 750 if radius is None else 200, (200, 2)):
            s, closest = loop.closest(point)
            np.testing.assert_allclose(loop.point_at(s), closest, atol=1e-9)
            brute = np.hypot(*(dense - point).T).min()
            assert np.hypot(*(closest - point)) <= brute + 1e-6


def test_the_carrot_runs_lookahead_ahead_and_moves_continuously():
    loop = course_loop(CourseParams(enabled=True), MAP)
    s, _ = loop.closest((100.0, 300.0))
    np.testing.assert_allclose(carrot(loop, (100.0, 300.0), 50.0), loop.point_at(s + 50.0))
    np.testing.assert_allclose(carrot(loop, (100.0, 300.0), 50.0), [100.0, 350.0])
    # a centroid wandering within 40 m of the loop (less than the 60 m corner radius): a 0.5 m
    # step never moves the carrot by more than a few times that
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(20):
        s0 = rng.uniform(0, loop.length)
        base = loop.point_at(s0)
        path = base + np.cumsum(rng.normal(scale=0.5 / math.sqrt(2), size=(200, 2)), axis=0)
        path = path[np.array([np.hypot(*(loop.closest(p)[1] - p)) < 40 for p in path])]
        goals = np.array([carrot(loop, p, 50.0) for p in path])
        if len(goals) > 1:
            worst = max(worst, float(np.hypot(*np.diff(goals, axis=0).T).max()))
    assert worst < 5.0


def test_course_direction_is_a_horizontal_unit_vector_toward_the_carrot():
    course = CourseParams(enabled=True)
    pos = np.array([[100.0, 290.0, -30.0], [100.0, 310.0, -40.0]])  # centroid (100, 300)
    u = course_direction(course, MAP, pos)
    assert u == pytest.approx((0.0, 1.0, 0.0))  # along the south side, eastward
    far = course_direction(course, MAP, np.array([[300.0, 300.0, -30.0]]))  # the centre
    assert math.hypot(*far) == pytest.approx(1.0) and far[2] == 0.0


# ------------------------------------------------------------------------------------------
# The endless course keeps a swarm in its forest


def field_bounds(config):
    low = np.array(config.map.bl_corner)
    return low, low + config.map.width


def test_a_swarm_stays_in_its_forest_for_1200_s(one_thread):
    """The classroom's course and forest with a smaller swarm at a coarser step (fast): the
    agents never leave the obstacle field, and keep flying round it."""
    config = load_config(
        "classroom",
        {
            "swarm.nb_agents": 12,
            "swarm.max_neig": 6,
            "sim.dt": 0.05,
            "sim.sample_period": 1.0,
            "sim.end_time": 1200.0,
        },
    )
    record = Simulation(config).run()
    low, high = field_bounds(config)
    ne = record.pos[:, :, :2]
    assert (ne >= low).all() and (ne <= high).all()
    centroid = ne.mean(axis=1)
    # 1200 s at about 4 m/s is over three laps of the 1500 m loop: every side is visited
    centre = low + config.map.width / 2
    quadrants = {(bool(n > centre[0]), bool(e > centre[1])) for n, e in centroid}
    assert len(quadrants) == 4
    assert np.nanmean(record.series["speed_mean"][30:]) > 0.6 * config.swarm.v_ref
