"""Olfati-Saber's terms against hand-computed values (spec §7)."""

import math

import numpy as np
import pytest

from sim.algorithms.olfati_saber import bump, olfati_saber, pair_gain, psi, psi_prime
from sim.world import World
from tests.helpers import cylinders
from tests.helpers import make_input as _make_input


def make_input(*args, **kwargs):
    return _make_input(*args, algorithm="olfati_saber", **kwargs)


A, B, D_REF, R, DELTA, K = 1.0, 5.0, 25.0, 150.0, 0.2, 2.0


def test_scalar_functions_regression_values():
    # spec §7.1 and §25
    assert psi(D_REF, A, B, D_REF) == pytest.approx(0.0, abs=1e-15)
    assert psi_prime(D_REF, A, B, D_REF) == pytest.approx(0.0, abs=1e-15)
    assert psi_prime(30.0, A, B, D_REF) == pytest.approx(0.957738, abs=1e-6)
    assert psi_prime(20.0, A, B, D_REF) == pytest.approx(-4.914783, abs=1e-6)
    assert psi_prime(1e6, A, B, D_REF) == pytest.approx(A, abs=1e-6)
    assert psi_prime(-1e6, A, B, D_REF) == pytest.approx(-B, abs=1e-6)


def test_bump_function():
    assert bump(0.1, DELTA, K) == 1.0
    assert bump(0.6, DELTA, K) == pytest.approx(0.25)  # (½(1 + cos(π/2)))²
    assert bump(1.0, DELTA, K) == 0.0
    assert bump(2.0, DELTA, K) == 0.0


def test_pair_gain_is_the_derivative_of_bump_times_potential():
    for z in (10.0, 29.0, 60.0, 100.0, 140.0):
        h = 1e-5

        def rho_psi(x):
            return bump(x / R, DELTA, K) * psi(x, A, B, D_REF)

        numeric = (rho_psi(z + h) - rho_psi(z - h)) / (2 * h)
        assert pair_gain(z, A, B, D_REF, R, DELTA, K) == pytest.approx(numeric, rel=1e-6, abs=1e-9)
    assert pair_gain(20.0, A, B, D_REF, R, DELTA, K) == psi_prime(20.0, A, B, D_REF)
    assert pair_gain(150.0, A, B, D_REF, R, DELTA, K) == 0.0


def test_pair_term_and_migration_give_v_plus_dt_a():
    inp, _ = make_input([[0, 0, -40], [20, 0, -40]])
    cmd = olfati_saber(inp)
    # agent 0: psi'(20) toward agent 1 (repulsion) + c_vm (v_ref - 0) north, times dt
    expected = 0.01 * (psi_prime(20.0, A, B, D_REF) + 3.0 * 6.0)
    np.testing.assert_allclose(cmd[0], [expected, 0, 0], atol=1e-15)
    np.testing.assert_allclose(cmd[1], [0.01 * (-psi_prime(20.0, A, B, D_REF) + 18.0), 0, 0])


def test_vertical_pair_term_keeps_ned_sign():
    inp, _ = make_input([[0, 0, 0], [0, 0, 30]], overrides={"swarm.v_ref": 0.0})
    cmd = olfati_saber(inp)
    gain = 0.01 * psi_prime(30.0, A, B, D_REF)  # attraction: agent 0 moves down toward 1
    np.testing.assert_allclose(cmd, [[0, 0, gain], [0, 0, -gain]], atol=1e-15)


def test_unsaturated_by_default_and_capped_with_quirk_q1():
    inp, _ = make_input([[0, 0, 0]], [[20.0, 0, 0]])
    assert olfati_saber(inp)[0, 0] == pytest.approx(20 + 0.01 * 3 * (6 - 20))
    inp, _ = make_input([[0, 0, 0]], [[20.0, 0, 0]], overrides={"quirks.olfati_saturation": True})
    assert np.linalg.norm(olfati_saber(inp)[0]) == pytest.approx(20 - 0.1)  # accel cap last


def test_cylinder_beta_agent_and_gamma_point():
    # cylinder axis at (15, 0), radius 5; agent at the origin is 10 m away: no term
    world = cylinders((15.0, 0.0, 5.0))
    off = {"swarm.v_ref": 0.0}
    inp, _ = make_input([[0, 0, 0]], overrides=off, world=world)
    np.testing.assert_allclose(olfati_saber(inp), [[0, 0, 0]], atol=1e-15)
    # agent at (8, 0) moving north at 1 m/s: d = 2, q_hat - p = (2, 0), gamma point (16, 0)
    inp, _ = make_input([[8, 0, 0]], [[1, 0, 0]], overrides=off, world=world)
    cmd = olfati_saber(inp)
    phi_q = psi_prime(2 - 25, A, B, D_REF)  # double d_ref shift (Q10)
    phi_g = psi_prime(8 - 25, A, B, D_REF)
    # radial velocity projects to 0 on the surface: c_vm_obs (0 - 1)
    acc = 5.0 * (phi_q * 1.0 + phi_g * 1.0) + 3.0 * (0.0 - 1.0) - 3.0 * 1.0  # + migration
    np.testing.assert_allclose(cmd[0], [1 + 0.01 * acc, 0, 0], atol=1e-12)


def test_tangential_velocity_projected_on_cylinder():
    world = cylinders((15.0, 0.0, 5.0))
    inp, _ = make_input([[8, 0, 0]], [[0, 2, 0]], overrides={"swarm.v_ref": 0.0}, world=world)
    cmd = olfati_saber(inp)
    mu = 5.0 / 7.0
    # p_hat = mu (I - a a^T) v = (0, 2 mu); velocity term c_vm_obs (p_hat - v); migration -c_vm v
    east = 2 + 0.01 * (3.0 * (2 * mu - 2) - 3.0 * 2)
    assert cmd[0, 1] == pytest.approx(east, abs=1e-12)


def test_velocity_matching_without_migration_q3():
    pos = [[0, 0, 0], [25, 0, 0], [0, 25, 0]]
    vel = [[0, 0, 0], [1, 2, 3], [4, 5, 6]]
    base = {"swarm.mode": "self_propulsion"}
    inp, _ = make_input(pos, vel, overrides=base)
    # fixed: c_vm sum_j (v_j - v_i) for agent 0 = 3 * (5, 7, 9) plus the lattice term
    pair = olfati_saber(make_input(pos, np.zeros((3, 3)), overrides=base)[0])[0]
    np.testing.assert_allclose(olfati_saber(inp)[0], pair + 0.01 * 3 * np.array([5, 7, 9]))
    inp, _ = make_input(pos, vel, overrides={**base, "quirks.olfati_velocity_matching": "swarmlab"})
    # SwarmLab adds, for each neighbour j of agent 1, element j (0-based, column-major) of the
    # 3 x N matrix V - v_1 to all three axes. In (N, E, Up): V = [[0,0,0],[1,2,-3],[4,5,-6]];
    # j = 0 -> row 0, column 0: 0 - 1; j = 2 -> row 2, column 0: 0 - (-3). Sum 2.
    pair1 = olfati_saber(make_input(pos, vel, overrides=base)[0])[1] - 0.01 * 3 * np.array(
        [-1 + 3, -2 + 3, 3 - 3]
    )
    np.testing.assert_allclose(olfati_saber(inp)[1], pair1 + 0.01 * 3 * 2.0 * np.array([1, 1, -1]))


def test_arena_ramp_q8():
    arena = np.array([[10.0, 100.0], [-100.0, 100.0], [-100.0, 100.0]])
    world = World(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 4)), arena)
    off = {"swarm.v_ref": 0.0}
    inp, _ = make_input([[10.75, 0, 0]], overrides=off, world=world)  # mid-ramp of 1.5 m
    push = 10.0 * 0.5 * (math.sin(math.pi / 1.5 * 0.75 + math.pi / 2) + 1)
    assert olfati_saber(inp)[0, 0] == pytest.approx(0.01 * push)
    assert push == pytest.approx(5.0)
    inp, _ = make_input(
        [[10.75, 0, 0]], overrides={**off, "quirks.olfati_arena_ramp": "swarmlab"}, world=world
    )
    wrong = 10.0 * 0.5 * (math.sin(math.pi / 1.5 * 20.75 + math.pi / 2) + 1)
    assert olfati_saber(inp)[0, 0] == pytest.approx(0.01 * wrong)
    inp, _ = make_input([[5.0, 0, 0]], overrides=off, world=world)  # outside: full push
    assert olfati_saber(inp)[0, 0] == pytest.approx(0.1)
