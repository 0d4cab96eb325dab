"""Initial positions and colours of the swarm (spec §9).

Agents start at rest, uniformly at random in the cube ``init_corner + init_edge * [0, 1)³``
(NED: north, east, down, metres). Two random streams are offered (``SwarmParams.init_rng``):

- ``"matlab"``: SwarmLab's exact starts. MATLAB's Mersenne Twister seeded with s gives the same
  doubles as numpy's legacy ``RandomState(s).random_sample``, so the draws are replayed in
  SwarmLab's order: 3N for the positions, 3N for the (unused) initial velocities, N for the
  colours. No spacing is enforced, as in SwarmLab.
- ``"numpy"``: ``numpy.random.default_rng(seed)``, with an optional minimum spacing between
  agents (``SwarmParams.min_spacing``).

Colours are indices 0..15 into a 16-entry colour map (SwarmLab's ⌊16 U⌋ + 1, 0-based here).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from sim.config import ConfigError, SwarmParams

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

N_COLOURS = 16
"""Size of the colour map the colour indices point into."""

SPACING_MAX_ROUNDS = 100
"""Redraw rounds allowed to separate agents closer than ``min_spacing``."""


def initial_positions(swarm: SwarmParams, seed: int) -> tuple[FloatArray, IntArray]:
    """Initial positions and colour indices of the swarm (spec §9).

    Args:
        swarm: the ``swarm`` section of the configuration (nb_agents, init_corner, init_edge,
            init_rng, min_spacing).
        seed: the run's seed (``sim.seed``).

    Returns:
        (N, 3) positions, NED [m], and (N,) colour indices in 0..15.

    Raises:
        ConfigError: ``swarm.min_spacing`` cannot be met in the initial cube.
    """
    n = swarm.nb_agents
    corner = np.asarray(swarm.init_corner, dtype=np.float64)
    if swarm.init_rng == "matlab":
        stream = np.random.RandomState(seed)
        # rand(3, N) fills column by column: agent i takes draws 3i, 3i + 1, 3i + 2
        pos = corner + swarm.init_edge * stream.random_sample(3 * n).reshape(n, 3)
        stream.random_sample(3 * n)  # Vel0 = V0 + V * rand(3, N), computed but never used
        colours = np.floor(N_COLOURS * stream.random_sample(n)).astype(np.int64)
        return pos, colours
    rng = np.random.default_rng(seed)
    pos = corner + swarm.init_edge * rng.random((n, 3))
    colours = rng.integers(0, N_COLOURS, size=n, dtype=np.int64)
    if swarm.min_spacing > 0 and n > 1:
        _check_packing(n, swarm.init_edge, swarm.min_spacing)
        _spread(pos, corner, swarm.init_edge, swarm.min_spacing, rng)
    return pos, colours


def _check_packing(n: int, edge: float, spacing: float) -> None:
    """Raise ConfigError when n points spacing apart cannot fit in a cube of side edge.

    Two necessary conditions: the cube's diagonal must reach ``spacing``, and the n disjoint
    balls of radius spacing / 2 centred on the points must fit, by volume, in the cube grown
    by spacing / 2 on every side.
    """
    if spacing > math.sqrt(3.0) * edge:
        raise ConfigError(
            f"swarm.min_spacing: {spacing} m exceeds the diagonal of the initial cube "
            f"(swarm.init_edge = {edge} m), so no two agents can be that far apart"
        )
    balls = n * math.pi / 6.0 * spacing**3
    if balls > (edge + spacing) ** 3:
        raise ConfigError(
            f"swarm.min_spacing: {n} agents {spacing} m apart cannot fit in the initial cube "
            f"of edge {edge} m (their spacing balls alone need {balls:.4g} m³ of the "
            f"{(edge + spacing) ** 3:.4g} m³ available); lower swarm.min_spacing or "
            "raise swarm.init_edge"
        )


def _spread(
    pos: FloatArray, corner: FloatArray, edge: float, spacing: float, rng: np.random.Generator
) -> None:
    """Redraw, in place, agents closer than ``spacing`` until every pair is at least that far.

    Each round finds the pairs closer than ``spacing`` with a k-d tree, picks one agent of each
    pair (the one with more close pairs) and redraws those agents uniformly in the cube; the
    agents kept are pairwise far enough, so the rounds converge unless the cube is crowded.
    Raises ConfigError after SPACING_MAX_ROUNDS rounds.
    """
    radius = np.nextafter(spacing, 0.0)  # pairs at exactly ``spacing`` are allowed
    pairs = cKDTree(pos).query_pairs(radius, output_type="ndarray")
    rounds = 0
    while len(pairs):
        if rounds == SPACING_MAX_ROUNDS:
            raise ConfigError(
                f"swarm.min_spacing: could not place {len(pos)} agents {spacing} m apart in "
                f"the initial cube of edge {edge} m after {rounds} rounds of random redraws "
                f"({np.unique(pairs).size} agents still too close); the cube is too crowded "
                "for that spacing: lower swarm.min_spacing or raise swarm.init_edge"
            )
        degree = np.bincount(pairs.ravel(), minlength=len(pos))
        first, second = pairs[:, 0], pairs[:, 1]
        redraw = np.unique(np.where(degree[first] > degree[second], first, second))
        pos[redraw] = corner + edge * rng.random((len(redraw), 3))
        pairs = cKDTree(pos).query_pairs(radius, output_type="ndarray")
        rounds += 1
