"""Initial positions and colours of the swarm (spec §9)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from sim.config import ConfigError, SwarmParams
from sim.initial import initial_positions

# spec §9: SwarmLab's first five agents for rng(5), the default cube
SWARMLAB_SEED5 = [
    (-5.560, 167.415, -45.866),
    (8.372, 159.768, -37.765),
    (5.318, 160.368, -44.064),
    (-6.246, 151.615, -35.231),
    (-1.174, 153.166, -32.401),
]


def numpy_swarm(n: int, **fields: object) -> SwarmParams:
    return SwarmParams(nb_agents=n, init_rng="numpy", **fields)


def in_cube(pos: np.ndarray, corner: tuple[float, float, float], edge: float) -> bool:
    return bool(np.all((pos >= np.asarray(corner)) & (pos <= np.asarray(corner) + edge)))


# ------------------------------------------------------------------------------------------
# SwarmLab's stream


def test_matlab_stream_gives_swarmlab_starts() -> None:
    pos, colours = initial_positions(SwarmParams(nb_agents=5), seed=5)
    assert pos.shape == (5, 3) and pos.dtype == np.float64
    np.testing.assert_allclose(pos, SWARMLAB_SEED5, atol=1e-3)
    assert colours.shape == (5,) and np.issubdtype(colours.dtype, np.integer)


@pytest.mark.parametrize("n", [5, 6, 25, 200])
def test_matlab_first_five_agents_do_not_depend_on_n(n: int) -> None:
    pos, colours = initial_positions(SwarmParams(nb_agents=n), seed=5)
    np.testing.assert_allclose(pos[:5], SWARMLAB_SEED5, atol=1e-3)
    assert in_cube(pos, (-10.0, 150.0, -50.0), 20.0)
    assert np.all((colours >= 0) & (colours <= 15))


def test_matlab_closest_pair_for_25_agents() -> None:
    pos, _ = initial_positions(SwarmParams(nb_agents=25), seed=5)
    assert pdist(pos).min() == pytest.approx(2.73, abs=5e-3)


def test_matlab_colours_follow_the_velocity_draws() -> None:
    # colours are the draws 6N .. 7N - 1 of the stream, after positions and velocities
    n = 7
    draws = np.random.RandomState(5).random_sample(7 * n)
    _, colours = initial_positions(SwarmParams(nb_agents=n), seed=5)
    np.testing.assert_array_equal(colours, np.floor(16 * draws[6 * n :]))


def test_matlab_stream_uses_corner_and_edge() -> None:
    swarm = SwarmParams(nb_agents=5, init_corner=(0.0, 0.0, 0.0), init_edge=1.0)
    pos, _ = initial_positions(swarm, seed=5)
    # the unit-cube draws behind the spec's positions: (p - P0) / P
    expected = (np.array(SWARMLAB_SEED5) - (-10.0, 150.0, -50.0)) / 20.0
    np.testing.assert_allclose(pos, expected, atol=1e-4)


# ------------------------------------------------------------------------------------------
# numpy's generator and minimum spacing


def test_numpy_stream_is_seeded() -> None:
    swarm = numpy_swarm(30)
    pos_a, col_a = initial_positions(swarm, seed=1)
    pos_b, col_b = initial_positions(swarm, seed=1)
    pos_c, _ = initial_positions(swarm, seed=2)
    np.testing.assert_array_equal(pos_a, pos_b)
    np.testing.assert_array_equal(col_a, col_b)
    assert not np.allclose(pos_a, pos_c)
    assert in_cube(pos_a, (-10.0, 150.0, -50.0), 20.0)
    assert np.all((col_a >= 0) & (col_a <= 15))


def test_numpy_stream_differs_from_matlab_stream() -> None:
    pos, _ = initial_positions(numpy_swarm(5), seed=5)
    assert not np.allclose(pos, SWARMLAB_SEED5, atol=1e-3)


@pytest.mark.parametrize(("n", "spacing", "edge"), [(25, 5.0, 20.0), (500, 1.5, 20.0)])
def test_min_spacing_is_respected(n: int, spacing: float, edge: float) -> None:
    loose, _ = initial_positions(numpy_swarm(n, init_edge=edge), seed=3)
    assert pdist(loose).min() < spacing  # the plain draw has closer pairs
    pos, _ = initial_positions(numpy_swarm(n, init_edge=edge, min_spacing=spacing), seed=3)
    assert pdist(pos).min() >= spacing
    assert in_cube(pos, (-10.0, 150.0, -50.0), edge)


def test_min_spacing_already_met_changes_nothing() -> None:
    plain, col_plain = initial_positions(numpy_swarm(25), seed=5)
    gap = pdist(plain).min()
    spaced, col_spaced = initial_positions(numpy_swarm(25, min_spacing=0.9 * gap), seed=5)
    np.testing.assert_array_equal(spaced, plain)
    np.testing.assert_array_equal(col_spaced, col_plain)


def test_min_spacing_for_a_large_swarm() -> None:
    pos, colours = initial_positions(numpy_swarm(50_000, min_spacing=0.1), seed=0)
    assert pos.shape == (50_000, 3) and colours.shape == (50_000,)
    dist, _ = cKDTree(pos).query(pos, k=2)
    assert dist[:, 1].min() >= 0.1


@pytest.mark.parametrize(
    ("n", "spacing", "edge", "reason"),
    [
        (1000, 1.0, 1.0, "cannot fit"),  # 1000 balls of 0.52 m³ in 8 m³
        (2, 2.0, 1.0, "diagonal"),  # the unit cube's diagonal is 1.73 m
        (2, 1.7, 1.0, "too crowded"),  # possible only near opposite corners
        (2, 1.0, 0.0, "diagonal"),  # every agent at the corner
    ],
)
def test_impossible_spacing_raises(n: int, spacing: float, edge: float, reason: str) -> None:
    swarm = numpy_swarm(n, init_edge=edge, min_spacing=spacing)
    with pytest.raises(ConfigError, match=rf"^swarm\.min_spacing: .*{reason}"):
        initial_positions(swarm, seed=0)


def test_single_agent_needs_no_spacing() -> None:
    pos, _ = initial_positions(numpy_swarm(1, init_edge=0.0, min_spacing=10.0), seed=0)
    np.testing.assert_array_equal(pos, [[-10.0, 150.0, -50.0]])
