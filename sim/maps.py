"""Cylinder maps and the :class:`~sim.world.World` of a run (spec §8).

Cylinders are vertical and infinitely tall (heights are for drawing only). Horizontal
coordinates are (north, east) in metres, NED world frame; a map covers the square
``[bl_corner, bl_corner + width]`` in both axes.

Generators, picked by ``MapParams.generator``:

- ``shifted_grid``: SwarmLab's default city (spec §8.2), 14 buildings for the defaults;
- ``grid``: SwarmLab's alternative regular grid, nb_blocks² buildings of random heights (§8.2);
- ``random_forest``: the paper's forests of increasing obstacle density (its Fig. 6), drawn by
  random sequential addition of trunks;
- ``list``: the explicit ``MapParams.cylinders``.

A disabled map (SwarmLab's ``ACTIVE_ENVIRONMENT = false``) has no cylinders at all: an empty
(0, 3) array, not SwarmLab's scalar 0 (quirk Q5, fixed). Spheres and the arena have their own
switches and do not depend on ``MapParams.enabled``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import numpy.typing as npt

from sim.config import Config, MapParams
from sim.world import World

FloatArray = npt.NDArray[np.float64]

FOREST_BATCH = 64
"""Candidate trunks drawn (and checked against the accepted ones) per vectorised batch."""

FOREST_MAX_FAILURES = 5_000
"""Random forest: consecutive rejected candidates after which the map counts as full."""


def _block_centres(width: float, nb_blocks: int) -> FloatArray:
    """(nb_blocks,) base coordinates b_i = (width / nb_blocks)(i - 1/2), i = 1..nb_blocks [m]."""
    return width / nb_blocks * (np.arange(1, nb_blocks + 1) - 0.5)


def shifted_grid(
    width: float,
    nb_blocks: int,
    street_width_perc: float,
    *,
    bl_corner: tuple[float, float] = (0.0, 0.0),
) -> FloatArray:
    """SwarmLab's default city: rows of buildings, every other row shifted (spec §8.2).

    Row i (1-based, north coordinate b_i) holds, if i is odd, nb_blocks buildings at east
    b_1..b_nb, and if i is even, nb_blocks - 1 buildings at east b_1..b_(nb-1) shifted by
    (building_width + street_width) / 2. The radius is building_width / 2 with
    building_width = width / nb_blocks * (1 - street_width_perc). Defaults (300 m, 4, 0.5)
    give 14 cylinders of radius 18.75 m.

    Args:
        width: side of the square map [m].
        nb_blocks: buildings per row.
        street_width_perc: street share of a block, in (0, 1).
        bl_corner: (north, east) of the map's south-west corner [m].

    Returns:
        (M, 3) rows (north, east, radius) [m], row by row from the south.
    """
    block = width / nb_blocks
    radius = block * (1.0 - street_width_perc) / 2.0
    base = _block_centres(width, nb_blocks)
    shift = block / 2.0  # (building_width + street_width) / 2
    rows = []
    for i, north in enumerate(base):
        east = base if i % 2 == 0 else base[:-1] + shift
        rows.append(np.column_stack([np.full(east.size, north), east]))
    centres = np.concatenate(rows) + np.asarray(bl_corner, dtype=np.float64)
    return np.column_stack([centres, np.full(len(centres), radius)])


def regular_grid(
    width: float,
    nb_blocks: int,
    street_width_perc: float,
    max_height: float,
    rng: np.random.Generator,
    *,
    bl_corner: tuple[float, float] = (0.0, 0.0),
) -> tuple[FloatArray, FloatArray]:
    """SwarmLab's alternative city: nb_blocks² buildings at every (b_i, b_j) (spec §8.2).

    Args:
        width: side of the square map [m].
        nb_blocks: buildings per row.
        street_width_perc: street share of a block, in (0, 1).
        max_height: largest building height [m].
        rng: generator of the heights, max_height * U(0, 1).
        bl_corner: (north, east) of the map's south-west corner [m].

    Returns:
        (M, 3) rows (north, east, radius) [m], row by row from the south, and (M,) heights [m].
    """
    radius = width / nb_blocks * (1.0 - street_width_perc) / 2.0
    base = _block_centres(width, nb_blocks)
    north, east = np.meshgrid(base, base, indexing="ij")
    centres = np.column_stack([north.ravel(), east.ravel()]) + np.asarray(bl_corner, np.float64)
    cylinders = np.column_stack([centres, np.full(len(centres), radius)])
    return cylinders, max_height * rng.random(len(cylinders))


def random_forest(
    width: float,
    density: float,
    radius_min: float,
    radius_max: float,
    min_gap: float,
    rng: np.random.Generator,
    *,
    bl_corner: tuple[float, float] = (0.0, 0.0),
    keep_out: tuple[float, float, float, float] | None = None,
    clearance: float = 0.0,
) -> FloatArray:
    """A forest of trunks covering a given fraction of the square (the paper's Fig. 6 maps).

    Random sequential addition: a candidate trunk has a radius R ~ U(radius_min, radius_max)
    and a centre uniform among the positions where the whole disc lies inside the square. It
    is kept when its surface is at least ``min_gap`` from every kept trunk's surface and at
    least ``clearance`` from the ``keep_out`` rectangle. Trunks are added until the covered
    fraction sum(pi R²) / width² reaches ``density``; the last trunk is shrunk (never below
    radius_min) so the fraction lands on the target, or overshoots it by less than one
    smallest trunk, pi radius_min² / width².

    If the square fills up first (FOREST_MAX_FAILURES candidates rejected in a row), the
    forest keeps the trunks that fit and a RuntimeWarning gives the density reached.

    Args:
        width: side of the square [m].
        density: target covered fraction of the square's area, in (0, 1).
        radius_min, radius_max: trunk radius bounds [m].
        min_gap: smallest free distance between two trunk surfaces [m].
        rng: generator of the candidates.
        bl_corner: (north, east) of the square's south-west corner [m].
        keep_out: (north_low, north_high, east_low, east_high) rectangle [m] kept free,
            typically the initial cube's footprint; None for none.
        clearance: smallest distance between a trunk surface and ``keep_out`` [m].

    Returns:
        (M, 3) rows (north, east, radius) [m] in the order they were placed.
    """
    target = density * width * width
    corner = np.asarray(bl_corner, dtype=np.float64)
    kept = np.empty((0, 3))
    covered = 0.0
    failures = 0
    while covered < target and failures < FOREST_MAX_FAILURES:
        radius = rng.uniform(radius_min, radius_max, FOREST_BATCH)
        span = width - 2.0 * radius
        centre = corner + radius[:, None] + span[:, None] * rng.random((FOREST_BATCH, 2))
        ok = span >= 0.0
        if keep_out is not None:
            ok &= _rectangle_distance(centre, keep_out) - radius >= clearance
        if len(kept):
            gap = np.linalg.norm(centre[:, None, :] - kept[None, :, :2], axis=2)
            gap -= radius[:, None] + kept[None, :, 2]
            ok &= (gap >= min_gap).all(axis=1)
        batch: list[FloatArray] = []
        for k in range(FOREST_BATCH):
            if covered >= target or failures >= FOREST_MAX_FAILURES:
                break
            if ok[k] and all(
                math.dist(centre[k], row[:2]) - radius[k] - row[2] >= min_gap for row in batch
            ):
                fit = math.sqrt((target - covered) / math.pi)  # radius filling the rest
                r_k = max(radius_min, min(radius[k], fit))
                batch.append(np.array([centre[k, 0], centre[k, 1], r_k]))
                covered = target if r_k >= fit else covered + math.pi * r_k * r_k
                failures = 0
            else:
                failures += 1
        if batch:
            kept = np.vstack([kept, *batch])
    if covered < target:
        warnings.warn(
            f"map.density: the random forest is full at {covered / width**2:.3f} of the area, "
            f"short of the requested {density:.3f} (min_gap, start_clearance or the radii "
            "leave no room); keeping the trunks that fit",
            RuntimeWarning,
            stacklevel=2,
        )
    return kept


def _rectangle_distance(points: FloatArray, rect: tuple[float, float, float, float]) -> FloatArray:
    """(K,) horizontal distance of (K, 2) points (north, east) to a filled rectangle [m]."""
    n_low, n_high, e_low, e_high = rect
    dn = np.maximum(np.maximum(n_low - points[:, 0], points[:, 0] - n_high), 0.0)
    de = np.maximum(np.maximum(e_low - points[:, 1], points[:, 1] - e_high), 0.0)
    return np.hypot(dn, de)


def build_world(
    map_params: MapParams,
    *,
    seed: int,
    init_corner: tuple[float, float, float],
    init_edge: float,
) -> World:
    """The obstacles of a run from its map parameters (spec §8).

    Args:
        map_params: the ``map`` section of the configuration.
        seed: the run's seed (``sim.seed``); the grid's heights use it, and so does the random
            forest unless ``map_params.seed`` is set.
        init_corner: corner of the initial cube, NED [m]; with ``init_edge`` it gives the
            footprint the random forest keeps ``start_clearance`` away from.
        init_edge: edge of the initial cube [m].

    Returns:
        The :class:`World`: cylinders (north, east, radius) with their drawing heights,
        spheres (north, east, down, radius) if ``spheres_enabled``, and the (3, 2) arena
        bounds if ``arena_enabled``.
    """
    p = map_params
    heights: FloatArray | None = None
    if not p.enabled:
        cylinders = np.zeros((0, 3))
    elif p.generator == "shifted_grid":
        cylinders = shifted_grid(p.width, p.nb_blocks, p.street_width_perc, bl_corner=p.bl_corner)
    elif p.generator == "grid":
        cylinders, heights = regular_grid(
            p.width,
            p.nb_blocks,
            p.street_width_perc,
            p.max_height,
            np.random.default_rng(seed),
            bl_corner=p.bl_corner,
        )
    elif p.generator == "random_forest":
        north, east = init_corner[0], init_corner[1]
        cylinders = random_forest(
            p.width,
            p.density,
            p.radius_min,
            p.radius_max,
            p.min_gap,
            np.random.default_rng(p.seed if p.seed is not None else seed),
            bl_corner=p.bl_corner,
            keep_out=(north, north + init_edge, east, east + init_edge),
            clearance=p.start_clearance,
        )
    else:
        cylinders = np.asarray(p.cylinders, dtype=np.float64).reshape(-1, 3)
    if heights is None:
        heights = np.full(len(cylinders), p.max_height)
    spheres = (
        np.asarray(p.spheres, dtype=np.float64).reshape(-1, 4)
        if p.spheres_enabled
        else np.zeros((0, 4))
    )
    arena = np.asarray(p.arena, dtype=np.float64) if p.arena_enabled else None
    return World(cylinders, heights, spheres, arena)


def world_of(config: Config) -> World:
    """The obstacles of the run described by ``config`` (as its Simulation builds them)."""
    swarm = config.swarm
    return build_world(
        config.map, seed=config.sim.seed, init_corner=swarm.init_corner, init_edge=swarm.init_edge
    )
