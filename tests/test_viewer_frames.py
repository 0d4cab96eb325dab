"""The viewer's frame conversion, colours, wakes and the orientation knob (no server)."""

import numpy as np
import pytest

from server.viewer.colours import COLLISION_RED, agent_colours, drone_colours, jet
from server.viewer.frames import (
    euler_to_quaternion,
    heading_quaternions,
    ned_quaternion_to_viewer,
    ned_to_viewer,
)
from server.viewer.gui import orientation_to_u_ref, u_ref_to_orientation
from server.viewer.trails import TRAIL_POINTS, TrailBuffer


def rotate(q, v):
    """Rotate vectors v (N, 3) by unit quaternions q (N, 4), w first."""
    w, u = q[:, :1], q[:, 1:]
    t = 2 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def test_ned_maps_to_east_north_up():
    assert ned_to_viewer([10.0, 20.0, -30.0]).tolist() == [20.0, 10.0, 30.0]
    pts = np.random.default_rng(0).normal(size=(5, 4, 3))
    assert ned_to_viewer(pts).shape == (5, 4, 3)
    assert np.allclose(ned_to_viewer(ned_to_viewer(pts)), pts)  # an involution


def test_heading_quaternions_turn_x_onto_the_direction():
    dirs = np.array([[1.0, 0, 0], [0, 3, 0], [0, 0, -2], [-1, 0, 0], [1, -1, 1], [0, 0, 0]])
    q = heading_quaternions(dirs)
    assert np.allclose(np.linalg.norm(q, axis=1), 1)
    turned = rotate(q, np.tile([1.0, 0, 0], (len(dirs), 1)))
    unit = dirs[:5] / np.linalg.norm(dirs[:5], axis=1, keepdims=True)
    assert np.allclose(turned[:5], unit, atol=1e-12)
    assert np.allclose(q[5], [1, 0, 0, 0])


def test_attitude_conversion_commutes_with_the_frame_change():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v_body = rng.normal(size=(20, 3))
    in_ned = rotate(q, v_body)
    in_viewer = rotate(ned_quaternion_to_viewer(q), ned_to_viewer(v_body))
    assert np.allclose(in_viewer, ned_to_viewer(in_ned))


def test_colours():
    assert jet([0.0]).tolist() == [[0, 0, 127]]
    assert jet([1.0]).tolist() == [[127, 0, 0]]
    palette = agent_colours([0, 15, 7])
    speed = np.array([0.0, 1.0, 2.0])
    colliding = np.array([False, True, False])
    per_agent = drone_colours("per agent", palette, speed, 2.0, colliding)
    assert (per_agent[1] == COLLISION_RED).all() and (per_agent[0] == palette[0]).all()
    by_speed = drone_colours("by speed", palette, speed, 2.0, None)
    assert (by_speed == jet(speed / 2.0)).all()


def test_trails_sample_in_simulated_time_and_restart_on_rewind():
    trails = TrailBuffer(length=2.4)  # one point per 0.1 s
    pos = np.zeros((3, 3))
    for k in range(100):
        trails.add(k * 0.05, pos + k)
    assert trails.n_points == TRAIL_POINTS
    assert trails.segments().shape == (3 * (TRAIL_POINTS - 1), 2, 3)
    trails.add(0.0, pos)
    assert trails.n_points == 1


@pytest.mark.parametrize(
    ("degrees", "u_ref"), [(180, (1, 0, 0)), (270, (0, 1, 0)), (0, (-1, 0, 0))]
)
def test_orientation_knob_is_swarmlabs(degrees, u_ref):
    assert np.allclose(orientation_to_u_ref(degrees), u_ref, atol=1e-12)
    assert u_ref_to_orientation(u_ref) == pytest.approx(degrees % 360)


def test_euler_angles_follow_the_zyx_convention():
    q = euler_to_quaternion([[0.0, 0.0, np.pi / 2], [0.0, np.pi / 2, 0.0], [0.1, -0.4, 2.0]])
    assert np.allclose(rotate(q[:1], np.array([[1.0, 0, 0]])), [[0, 1, 0]])  # yaw: north -> east
    assert np.allclose(rotate(q[1:2], np.array([[1.0, 0, 0]])), [[0, 0, -1]])  # pitch up: climb
    assert np.allclose(np.linalg.norm(q, axis=1), 1)
