"""Vasarhelyi's terms against hand-computed values (spec §6)."""

import math

import numpy as np
import pytest

from sim.algorithms.common import navigation_velocity, saturate
from sim.algorithms.vasarhelyi import braking_curve, vasarhelyi
from sim.world import World
from tests.helpers import cylinders, make_input

FREE = {"swarm.mode": "self_propulsion", "swarm.max_v": None, "swarm.max_a": None}


def test_braking_curve_regression_values():
    # spec §25: D(9.7, 3.02, 3.55) = 7.606859; friction threshold at 90 m = 6.116698
    assert braking_curve(9.7, 3.02, 3.55) == pytest.approx(7.606859, abs=1e-6)
    assert max(0.63, braking_curve(90 - 85.3, 4.16, 3.2)) == pytest.approx(6.116698, abs=1e-6)
    # linear branch below a/p², continuous at the crossover, 0 for r <= 0 (Q7 fixed)
    assert braking_curve(0.1, 3.02, 3.55) == pytest.approx(0.355)
    cross = 3.02 / 3.55**2
    assert braking_curve(cross * (1 - 1e-9), 3.02, 3.55) == pytest.approx(
        braking_curve(cross * (1 + 1e-9), 3.02, 3.55), rel=1e-6
    )
    assert braking_curve(0.0, 3.02, 3.55) == 0.0
    assert braking_curve(-1.0, 3.02, 3.55) == 0.0


def test_spring_pushes_inside_and_pulls_beyond_r0_rep():
    inp, _ = make_input([[0, 0, 0], [30, 0, 0]], overrides=FREE)
    cmd = vasarhelyi(inp)
    # p_rep (d - r0_rep) = 0.03 * 5 = 0.15 m/s toward each other
    np.testing.assert_allclose(cmd, [[0.15, 0, 0], [-0.15, 0, 0]], atol=1e-15)
    inp, _ = make_input([[0, 0, 0], [0, 20, 0]], overrides=FREE)
    np.testing.assert_allclose(vasarhelyi(inp), [[0, -0.15, 0], [0, 0.15, 0]], atol=1e-15)


def test_friction_sign_follows_quirk_q2():
    pos = [[0, 0, 0], [25, 0, 0]]  # at d_ref: no spring
    vel = [[0, 0, 0], [2, 0, 0]]
    inp, _ = make_input(pos, vel, overrides=FREE)
    cmd = vasarhelyi(inp)
    # v_ij = 2 > slack 0.63: C_fric (2 - 0.63) = 0.0685 along (v_i - v_j)/v_ij = (-1, 0, 0);
    # agent 1 also self-propels at v_ref = 6 along its own velocity
    np.testing.assert_allclose(cmd[0], [-0.0685, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cmd[1], [0.0685 + 6.0, 0, 0], atol=1e-12)
    inp, _ = make_input(pos, vel, overrides={**FREE, "quirks.friction": "alignment"})
    np.testing.assert_allclose(vasarhelyi(inp)[0], [0.0685, 0, 0], atol=1e-12)


def test_friction_slack_grows_beyond_r0_fric():
    # at d = 90 m the allowed difference is 6.116698 m/s: a 5 m/s difference is free
    inp, _ = make_input([[0, 0, 0], [90, 0, 0]], [[0, 0, 0], [0, 5, 0]], overrides=FREE)
    spring = 0.03 * (90 - 25)
    np.testing.assert_allclose(vasarhelyi(inp)[0], [spring, 0, 0], atol=1e-12)


def test_cylinder_shill_agent():
    # agent 5 m from the surface flying at 1 m/s toward the axis
    world = cylinders((10.0, 0.0, 5.0))
    inp, _ = make_input([[0, 0, -3]], [[1, 0, 0.5]], overrides=FREE, world=world)
    limit = math.sqrt(2 * 3.02 * 4.7 - 3.02**2 / 3.55**2)  # D(5 - 0.3) = 5.26 m/s
    v_is = 14.6  # |(1, 0) - (-13.6, 0)|, horizontal only
    expected_north = (v_is - limit) * (-13.6 - 1) / v_is
    cmd = vasarhelyi(inp)
    self_prop = 6.0 * np.array([1, 0, 0.5]) / math.hypot(1, 0.5)
    np.testing.assert_allclose(cmd[0], self_prop + [expected_north, 0, 0], atol=1e-12)
    assert limit == pytest.approx(5.26, abs=0.005)


def test_sphere_shill_agent_is_three_dimensional():
    world = World(np.zeros((0, 3)), np.zeros(0), np.array([[0.0, 0.0, 10.0, 4.0]]), None)
    inp, _ = make_input(
        [[0, 0, 0]], overrides=FREE, world=world
    )  # 10 m above the centre, 6 m from the surface
    limit = braking_curve(10 - 4 - 0.3, 3.02, 3.55)
    # shill velocity points up (-z), 13.6 m/s; agent at rest
    np.testing.assert_allclose(vasarhelyi(inp)[0], [0, 0, -(13.6 - limit)], atol=1e-12)


def test_arena_wall_pushes_inward():
    arena = np.array([[-100.0, 100.0]] * 3)
    world = World(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 4)), arena)
    inp, _ = make_input([[99.0, 0, 0]], overrides=FREE, world=world)
    cmd = vasarhelyi(inp)[0]
    near = 13.6 - braking_curve(1 - 0.3, 3.02, 3.55)  # upper wall 1 m away
    far = 13.6 - braking_curve(199 - 0.3, 3.02, 3.55)  # lower wall: limit larger, no push
    assert far < 0
    assert cmd[0] == pytest.approx(-near)
    assert cmd[1] == pytest.approx(0.0, abs=1e-12)


def test_navigation_modes():
    pos = np.array([[0.0, 0, 0], [10, 0, 0]])
    vel = np.array([[0.0, 3, 0], [0, 0, 0]])
    _, cfg = make_input(pos, vel, overrides={"swarm.u_ref": [0, 2, 0]})
    np.testing.assert_allclose(navigation_velocity(pos, vel, cfg.swarm), [[0, 6, 0]] * 2)
    _, cfg = make_input(pos, vel, overrides={"swarm.mode": "goal", "swarm.x_goal": [10, 0, 0]})
    np.testing.assert_allclose(navigation_velocity(pos, vel, cfg.swarm), [[6, 0, 0], [0, 0, 0]])
    _, cfg = make_input(pos, vel, overrides={"swarm.mode": "self_propulsion"})
    np.testing.assert_allclose(navigation_velocity(pos, vel, cfg.swarm), [[0, 6, 0], [0, 0, 0]])


def test_saturation_speed_then_acceleration():
    vel = np.array([[6.0, 0, 0], [0, 0, 0]])
    cmd = np.array([[14.0, 0, 0], [0, 0.05, 0]])
    out = saturate(cmd, vel, 7.0, 10.0, 0.01)
    # speed cap to 7, then |a| = 100 m/s² > 10: v + dt max_a = 6.1; small change untouched
    np.testing.assert_allclose(out, [[6.1, 0, 0], [0, 0.05, 0]])
    turn = saturate(np.array([[0.0, 7, 0]]), np.array([[7.0, 0, 0]]), 7.0, 10.0, 0.01)
    # the step goes 0.1 m/s from v toward the capped command, so it stays within max_v
    assert np.linalg.norm(turn - [7, 0, 0]) == pytest.approx(0.1)
    assert np.linalg.norm(turn) <= 7.0


def test_paper_defaults_cap_the_command():
    inp, _ = make_input([[0, 0, 0], [140, 0, 0]])
    cmd = vasarhelyi(inp)
    assert np.linalg.norm(cmd, axis=1).max() <= 0.1 + 1e-12  # from rest: dt * max_a


def test_noise_is_seeded_and_scaled():
    inp, _ = make_input([[0, 0, 0]], overrides={**FREE, "swarm.c_r": 0.5})
    first = vasarhelyi(inp)
    inp2, _ = make_input([[0, 0, 0]], overrides={**FREE, "swarm.c_r": 0.5})
    np.testing.assert_array_equal(first, vasarhelyi(inp2))
    assert np.abs(first).max() > 0
