"""Cylinder maps and the World of a run (spec §8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.config import MapParams
from sim.maps import build_world, random_forest, regular_grid, shifted_grid
from sim.world import World

INIT_CORNER = (-10.0, 150.0, -50.0)
INIT_EDGE = 20.0

# spec §8.2, defaults: width 300 m, 4 blocks, street share 0.5
SHIFTED_GRID_CENTRES = [
    (37.5, 37.5), (37.5, 112.5), (37.5, 187.5), (37.5, 262.5),
    (112.5, 75.0), (112.5, 150.0), (112.5, 225.0),
    (187.5, 37.5), (187.5, 112.5), (187.5, 187.5), (187.5, 262.5),
    (262.5, 75.0), (262.5, 150.0), (262.5, 225.0),
]  # fmt: skip


def world(**fields: object) -> World:
    return build_world(MapParams(**fields), seed=5, init_corner=INIT_CORNER, init_edge=INIT_EDGE)


def forest(**fields: object) -> np.ndarray:
    return world(generator="random_forest", **fields).cylinders


def surface_gaps(cyl: np.ndarray) -> np.ndarray:
    """Free distance between the surfaces of every pair of trunks [m]."""
    i, j = np.triu_indices(len(cyl), k=1)
    return np.hypot(*(cyl[i, :2] - cyl[j, :2]).T) - cyl[i, 2] - cyl[j, 2]


def clearance_to(cyl: np.ndarray, rect: tuple[float, float, float, float]) -> np.ndarray:
    """Distance of each trunk surface to the rectangle (north_low, north_high, east_low,
    east_high) [m]."""
    dn = np.maximum(np.maximum(rect[0] - cyl[:, 0], cyl[:, 0] - rect[1]), 0.0)
    de = np.maximum(np.maximum(rect[2] - cyl[:, 1], cyl[:, 1] - rect[3]), 0.0)
    return np.hypot(dn, de) - cyl[:, 2]


def covered_fraction(cyl: np.ndarray, width: float) -> float:
    return float(np.sum(np.pi * cyl[:, 2] ** 2) / width**2)


# ------------------------------------------------------------------------------------------
# Shifted grid (SwarmLab's default) and regular grid


def test_default_world_is_the_shifted_grid_of_the_spec() -> None:
    w = world()
    np.testing.assert_array_equal(w.cylinders[:, :2], SHIFTED_GRID_CENTRES)
    np.testing.assert_array_equal(w.cylinders[:, 2], np.full(14, 18.75))
    np.testing.assert_array_equal(w.cylinder_heights, np.full(14, 100.0))


def test_shifted_grid_area_fraction_and_gaps() -> None:
    cyl = shifted_grid(300.0, 4, 0.5)
    # 14 pi 18.75² / 300² = 0.1718
    assert covered_fraction(cyl, 300.0) == pytest.approx(0.172, abs=5e-4)
    gaps = surface_gaps(cyl)
    assert gaps.min() == pytest.approx(37.5)  # neighbours in a row, 75 - 2 * 18.75
    # diagonal neighbours of adjacent rows: hypot(75, 37.5) - 37.5 = 46.35
    assert np.sort(np.unique(gaps.round(2)))[1] == pytest.approx(46.35)


def test_shifted_grid_is_offset_by_the_corner() -> None:
    cyl = shifted_grid(300.0, 4, 0.5, bl_corner=(100.0, -50.0))
    np.testing.assert_allclose(cyl[:, :2], np.add(SHIFTED_GRID_CENTRES, [100.0, -50.0]))


def test_shifted_grid_other_sizes() -> None:
    cyl = shifted_grid(100.0, 2, 0.2)  # blocks of 50 m, buildings of 40 m
    np.testing.assert_allclose(cyl, [[25.0, 25.0, 20.0], [25.0, 75.0, 20.0], [75.0, 50.0, 20.0]])
    assert len(shifted_grid(300.0, 5, 0.5)) == 5 + 4 + 5 + 4 + 5


@pytest.mark.parametrize("nb_blocks", [1, 3, 4, 6])
def test_regular_grid_has_nb_blocks_squared_buildings(nb_blocks: int) -> None:
    w = world(generator="grid", nb_blocks=nb_blocks)
    assert w.cylinders.shape == (nb_blocks**2, 3)
    assert w.cylinder_heights.shape == (nb_blocks**2,)
    assert np.all((w.cylinder_heights >= 0) & (w.cylinder_heights <= 100.0))


def test_regular_grid_positions_and_heights() -> None:
    cyl, heights = regular_grid(300.0, 2, 0.5, 80.0, np.random.default_rng(3))
    np.testing.assert_allclose(
        cyl, [[75.0, 75.0, 37.5], [75.0, 225.0, 37.5], [225.0, 75.0, 37.5], [225.0, 225.0, 37.5]]
    )
    np.testing.assert_allclose(heights, 80.0 * np.random.default_rng(3).random(4))


def test_list_generator_uses_the_given_cylinders() -> None:
    cyl = [(1.0, 2.0, 3.0), (-4.0, 5.0, 0.5)]
    w = world(generator="list", cylinders=cyl, max_height=30.0)
    np.testing.assert_array_equal(w.cylinders, cyl)
    np.testing.assert_array_equal(w.cylinder_heights, [30.0, 30.0])
    assert world(generator="list").cylinders.shape == (0, 3)


@pytest.mark.parametrize("generator", ["shifted_grid", "grid", "random_forest", "list"])
def test_disabled_map_has_no_cylinders(generator: str) -> None:
    w = world(enabled=False, generator=generator, cylinders=[(1.0, 2.0, 3.0)])
    assert w.cylinders.shape == (0, 3)
    assert w.cylinder_heights.shape == (0,)
    assert w.n_obstacles == 0


def test_spheres_and_arena_switches() -> None:
    off = world()
    assert off.spheres.shape == (0, 4)
    assert off.arena is None
    on = world(spheres_enabled=True, arena_enabled=True, enabled=False)
    np.testing.assert_array_equal(
        on.spheres, [[-70.0, 50.0, 5.0, 50.0], [70.0, 50.0, 5.0, 50.0], [0.0, 200.0, 5.0, 50.0]]
    )
    np.testing.assert_array_equal(on.arena, [[-100.0, 100.0]] * 3)
    assert on.n_obstacles == 3
    custom = world(spheres_enabled=True, spheres=[(1.0, 2.0, -3.0, 4.0)])
    np.testing.assert_array_equal(custom.spheres, [[1.0, 2.0, -3.0, 4.0]])
    assert custom.n_obstacles == 14 + 1


# ------------------------------------------------------------------------------------------
# Random forest


def test_random_forest_is_reproducible_and_seeded() -> None:
    np.testing.assert_array_equal(forest(), forest())
    other = build_world(
        MapParams(generator="random_forest"), seed=6, init_corner=INIT_CORNER, init_edge=INIT_EDGE
    ).cylinders
    assert not np.array_equal(other, forest())


def test_random_forest_map_seed_overrides_the_run_seed() -> None:
    params = MapParams(generator="random_forest", seed=11)
    a = build_world(params, seed=1, init_corner=INIT_CORNER, init_edge=INIT_EDGE).cylinders
    b = build_world(params, seed=2, init_corner=INIT_CORNER, init_edge=INIT_EDGE).cylinders
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:5], forest()[:5])


@pytest.mark.parametrize("density", [0.02, 0.08, 0.17])
def test_random_forest_reaches_a_feasible_density(density: float) -> None:
    # within one smallest trunk (pi 3² / 300² = 0.0003) above the target
    fraction = covered_fraction(forest(density=density), 300.0)
    assert density - 1e-12 <= fraction <= density + math.pi * 3.0**2 / 300.0**2


def test_random_forest_constraints() -> None:
    cyl = forest(bl_corner=(50.0, -20.0), min_gap=6.0, start_clearance=15.0)
    radius = cyl[:, 2]
    assert np.all((radius >= 3.0) & (radius <= 10.0))
    assert surface_gaps(cyl).min() >= 6.0
    # whole trunks inside the square [50, 350] x [-20, 280]
    assert np.all(cyl[:, 0] - radius >= 50.0) and np.all(cyl[:, 0] + radius <= 350.0)
    assert np.all(cyl[:, 1] - radius >= -20.0) and np.all(cyl[:, 1] + radius <= 280.0)
    # surfaces at least 15 m from the start footprint [-10, 10] x [150, 170]
    assert clearance_to(cyl, (-10.0, 10.0, 150.0, 170.0)).min() >= 15.0


def test_random_forest_keeps_the_start_clear() -> None:
    # start footprint in the middle of a dense map: without clearance trunks come close to it
    args = (100.0, 0.3, 1.0, 2.0, 0.5)
    rect = (40.0, 60.0, 40.0, 60.0)
    near = random_forest(*args, np.random.default_rng(0), keep_out=rect, clearance=0.0)
    far = random_forest(*args, np.random.default_rng(0), keep_out=rect, clearance=12.0)
    assert 0.0 <= clearance_to(near, rect).min() < 1.0
    assert clearance_to(far, rect).min() >= 12.0


def test_random_forest_denser_means_more_trunks() -> None:
    counts = [len(forest(density=d)) for d in (0.03, 0.06, 0.1, 0.15)]
    assert counts == sorted(counts)
    assert len(set(counts)) == len(counts)


def test_random_forest_stops_when_full() -> None:
    with pytest.warns(RuntimeWarning, match="map.density"):
        cyl = forest(density=0.6)
    fraction = covered_fraction(cyl, 300.0)
    assert 0.1 < fraction < 0.6
    assert surface_gaps(cyl).min() >= 8.0


def test_random_forest_in_a_square_too_small_for_any_trunk() -> None:
    with pytest.warns(RuntimeWarning):
        cyl = random_forest(5.0, 0.1, 3.0, 4.0, 0.0, np.random.default_rng(0))
    assert cyl.shape == (0, 3)


def test_a_forest_of_too_many_trunks_is_refused_naming_its_parameters() -> None:
    from sim import ConfigError, load_config

    tiny = {"map.generator": "random_forest", "map.radius_min": 0.1, "map.radius_max": 0.2}
    with pytest.raises(ConfigError, match=r"map: a random forest of about 208,7\d\d trunks"):
        load_config("paper_vasarhelyi", tiny)
    assert MapParams(generator="random_forest").forest_trunks() == pytest.approx(
        0.17 * 300**2 / (math.pi * (9 + 30 + 100) / 3)
    )
    # the same radii are fine for the other generators, which plant no forest
    assert load_config("paper_vasarhelyi", {**tiny, "map.generator": "shifted_grid"})
